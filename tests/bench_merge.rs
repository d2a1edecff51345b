//! `scripts/bench-merge.py` joins reports flown in parts into the report one run over every
//! seed writes: the same runs in the same order and the same summaries. Without python3 the
//! test says so and passes.

use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_minnav");

fn dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("minnav-bench-merge-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn bench(cfg: &Path, seeds: &str, out: &Path) {
    let st = Command::new(BIN)
        .args([
            "bench",
            "--seeds",
            seeds,
            "--methods",
            "depth-baseline,minnav-oracle",
            "--threads",
            "1",
        ])
        .arg("--config")
        .arg(cfg)
        .arg("--json")
        .arg(out)
        .output()
        .expect("running minnav bench");
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
}

/// The report without what the machine's speed sets (wall time, compute per frame): the rest
/// is the same for the same flights.
fn flown(path: &Path) -> serde_json::Value {
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let o = v.as_object_mut().unwrap();
    o.remove("wall_time_s");
    for m in o["methods"].as_array_mut().unwrap() {
        m.as_object_mut().unwrap().remove("mean_compute_ms_per_frame");
    }
    for r in o["runs"].as_array_mut().unwrap() {
        r.as_object_mut().unwrap().remove("compute_ms_per_frame");
    }
    v
}

#[test]
fn reports_flown_in_parts_merge_into_the_report_of_one_run() {
    if Command::new("python3").arg("--version").output().is_err() {
        eprintln!("SKIPPED: no python3 to run scripts/bench-merge.py");
        return;
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let d = dir();
    // Short flights: the summaries still hold successes and failures of both methods.
    let cfg = d.join("short.toml");
    let base = std::fs::read_to_string(root.join("config/default.toml")).unwrap();
    let short = base.replace("time_limit_s = 90.0", "time_limit_s = 12.0");
    assert_ne!(short, base, "config/default.toml's sim.time_limit_s changed: update this test");
    std::fs::write(&cfg, short).unwrap();
    let (whole, a, b, merged) = (d.join("whole.json"), d.join("a.json"), d.join("b.json"), d.join("merged.json"));
    bench(&cfg, "0..3", &whole);
    bench(&cfg, "0..2", &a);
    bench(&cfg, "2..3", &b);
    let script = |name: &str, args: &[&Path]| {
        Command::new("python3")
            .arg(root.join("scripts").join(name))
            .args(args)
            .output()
            .expect("running python3")
    };
    let merge = |args: &[&Path]| script("bench-merge.py", args);
    let out = merge(&[&merged, &b, &a]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(flown(&merged), flown(&whole));
    // Each method's mean compute is that of its runs in the parts.
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&merged).unwrap()).unwrap();
    for method in m["methods"].as_array().unwrap() {
        let name = method["name"].as_str().unwrap();
        let own: Vec<f64> = m["runs"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|r| r["method"] == name)
            .map(|r| r["compute_ms_per_frame"].as_f64().unwrap())
            .collect();
        let mean = own.iter().sum::<f64>() / own.len() as f64;
        assert!(
            (method["mean_compute_ms_per_frame"].as_f64().unwrap() - mean).abs() < 1e-9,
            "{name}"
        );
    }
    assert!(String::from_utf8_lossy(&out.stdout).contains("| minnav-oracle |"));
    // A flight in two parts, or a seed in none, is refused.
    let out = merge(&[&merged, &a, &a]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("in two parts"));
    let out = merge(&[&merged, &b]);
    assert!(out.status.success(), "one part alone is a report of its seeds");
    // scripts/bench-diff.py takes the parts together: the same flights as the whole.
    let diff = |args: &[&Path]| script("bench-diff.py", args);
    let out = diff(&[&whole, &a, &b]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        said.contains("minnav-oracle: 3 flights in both") && said.contains("the same flight 3 of 3"),
        "{said}"
    );
    let out = diff(&[&whole, &a, &a]);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("give each flight once"));
    // scripts/bench-seeds.sh flies each seed as a part and joins them: the same flights.
    let seeds = |out: &Path, seeds: &[&str]| {
        Command::new(root.join("scripts/bench-seeds.sh"))
            .arg(&cfg)
            .arg("minnav-oracle")
            .arg(out)
            .args(seeds)
            .env("MINNAV", BIN)
            .env("JOBS", "2")
            .output()
            .expect("running scripts/bench-seeds.sh")
    };
    let parts = d.join("parts");
    let out = seeds(&parts, &["0..2", "2"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let oracle = |v: serde_json::Value| -> Vec<serde_json::Value> {
        v["runs"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|r| r["method"] == "minnav-oracle")
            .cloned()
            .collect()
    };
    assert_eq!(oracle(flown(&parts.join("merged.json"))), oracle(flown(&whole)));
    // Again: every seed has its part, so none is flown.
    let out = seeds(&parts, &["0..3"]);
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("3 seeds, 0 to fly"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Seeds that are not one range are flown and left as parts; a bad seed is refused.
    std::fs::remove_file(parts.join("merged.json")).unwrap();
    let out = seeds(&parts, &["0", "2"]);
    assert!(out.status.success() && !parts.join("merged.json").exists());
    let out = seeds(&parts, &["0..x"]);
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("bad seed '0..x'"));
    std::fs::remove_dir_all(&d).ok();
}
