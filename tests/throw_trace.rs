//! `scripts/throw-trace.py` reads what `minnav sim` logs at debug level: on scenarios/one-throw.toml
//! with the true flow it finds the one throw, the detector's first candidate, the dodge with its
//! push, and the outcome. Without python3 the test says so and passes.

use std::io::Write;
use std::path::Path;
use std::process::{Command, Stdio};

const BIN: &str = env!("CARGO_BIN_EXE_minnav");

/// Whether python3 is missing (the tests then say so and pass).
fn no_python() -> bool {
    let missing = Command::new("python3").arg("--version").output().is_err();
    if missing {
        eprintln!("SKIPPED: no python3 to run scripts/throw-trace.py");
    }
    missing
}

/// What scripts/throw-trace.py prints for `log` given on its standard input.
fn trace(log: &[u8]) -> String {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut script = Command::new("python3")
        .arg(root.join("scripts/throw-trace.py"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("running python3");
    script.stdin.take().unwrap().write_all(log).unwrap();
    let out = script.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn the_throw_trace_reads_a_simulated_throw_and_its_dodge() {
    if no_python() {
        return;
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let plot = std::env::temp_dir().join(format!("minnav-throw-trace-{}.svg", std::process::id()));
    let sim = Command::new(BIN)
        .args(["sim", "--flow", "oracle", "--scenario"])
        .arg(root.join("scenarios/one-throw.toml"))
        .arg("--plot")
        .arg(&plot)
        .env("RUST_LOG", "minnav=debug")
        .env("NO_COLOR", "1")
        .output()
        .expect("running minnav sim");
    let _ = std::fs::remove_file(&plot);
    assert!(sim.status.success(), "{}", String::from_utf8_lossy(&sim.stderr));
    let mut log = sim.stderr.clone();
    log.extend_from_slice(&sim.stdout);
    let text = trace(&log);
    assert!(text.contains("stdin: 1 throw(s)"), "{text}");
    // The detector sees the ball within a few frames of the throw, and the dodge follows.
    let after = |line: &str, key: &str| -> f64 {
        let rest = &line[line.find(key).unwrap_or_else(|| panic!("no {key:?} in {line:?}")) + key.len()..];
        rest.trim_start_matches([' ', '+'])
            .split([' ', ','])
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    let seen = text.lines().find(|l| l.contains("thrown at")).expect("a throw line");
    let candidate = after(seen, "detector's candidate");
    assert!((0.0..0.3).contains(&candidate), "{seen}");
    let dodge = text.lines().find(|l| l.contains(" s push (")).expect("a dodge line");
    let start: f64 = dodge.trim().trim_start_matches('+').split(' ').next().unwrap().parse().unwrap();
    assert!(start > candidate && start < candidate + 0.3, "{dodge}");
    // The push's parts and how much of it goes across: never more than the push itself.
    let inside = &dodge[dodge.find('(').unwrap() + 1..dodge.find(')').unwrap()];
    let push: Vec<f64> = inside.split(',').map(|v| v.trim().parse().unwrap()).collect();
    let norm = push.iter().map(|v| v * v).sum::<f64>().sqrt();
    let across = after(dodge, "across the arrival");
    assert!(norm > 5.0 && across > 0.0 && across <= norm + 0.1, "{dodge}");
    assert!(text.contains("outcome: "), "{text}");
}

#[test]
fn the_throw_trace_says_how_long_after_the_throw_and_how_far_from_its_launch_point_a_ball_hit() {
    if no_python() {
        return;
    }
    // Two throws; the ball of the second, launched at t = 10.5 from (7, 1), hits at (4, 5) at
    // t = 11.25: 0.75 s after it, 5 m from its launch point.
    let log = "DEBUG minnav::sim::scene: thrown t=2.0 x=3.0 y=0.0\n\
               DEBUG minnav::sim::scene: thrown t=10.5 x=7.0 y=1.0\n\
               outcome: failure ({\"outcome\":\"collision\",\"with\":\"dynamic\",\"motif\":\"dynamic\",\"at\":[4.0,5.0,1.5]})\n\
               time: 11.25 s\n";
    let text = trace(log.as_bytes());
    assert!(text.contains("stdin: 2 throw(s)"), "{text}");
    assert!(
        text.contains("hit 0.75 s after the throw at 10.50 s, 5.00 m from its launch point"),
        "{text}"
    );
    // A static obstacle hit after the same throws: no such line.
    let text = trace(log.replace("\"with\":\"dynamic\"", "\"with\":\"static\"").as_bytes());
    assert!(!text.contains("  hit "), "{text}");
}
