//! Record a simulated flight to MCAP, replay it through the same core, compare decisions; cut
//! the file and replay up to the cut; feed the CLI bad files.

use minnav::config::Config;
use minnav::flow::FlowKind;
use minnav::record::reader::{info, Recording};
use minnav::record::replay::replay;
use minnav::record::writer::{RecordOptions, Recorder};
use minnav::record::{flight_metadata, Topic};
use minnav::sim::rng::Rng;
use minnav::sim::runner::{run, run_recorded, Method};
use minnav::sim::scenario::Scenario;
use std::path::{Path, PathBuf};

fn one_tree() -> Scenario {
    Scenario::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/one-tree.toml")).expect("scenarios/one-tree.toml")
}

fn scratch(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("minnav-it-{}-{name}", std::process::id()))
}

const METHOD: Method = Method::MinNav {
    flow: FlowKind::Oracle,
    explore: true,
};

/// Flies one-tree with recording; returns the file's bytes, the number of control steps and
/// the run's result.
fn record(cfg: &Config, path: &Path) -> (Vec<u8>, minnav::sim::runner::RunResult) {
    let opts = RecordOptions {
        wait_when_full: true,
        ..RecordOptions::default()
    };
    let rec = Recorder::create(path, opts, flight_metadata(cfg, "test", "oracle", None)).unwrap();
    let h = rec.handle();
    let r = run_recorded(&one_tree(), cfg, METHOD, None, Some(&h));
    drop(h);
    let stats = rec.finish().unwrap();
    assert_eq!(stats.frames_dropped, 0);
    (std::fs::read(path).unwrap(), r)
}

#[test]
fn a_recorded_flight_replays_with_identical_decisions_and_survives_cuts() {
    let cfg = Config::default_config();
    let path = scratch("flight.mcap");
    let (bytes, result) = record(&cfg, &path);
    // Recording does not change the flight.
    let plain = run(&one_tree(), &cfg, METHOD, None);
    assert_eq!(plain.outcome, result.outcome);
    assert_eq!(plain.trajectory, result.trajectory);

    let rec = Recording::from_bytes("flight.mcap", bytes.clone());
    let summary = info(&rec).unwrap();
    assert!(summary.truncated.is_none());
    let count = |t: Topic| summary.channels.iter().find(|c| c.topic == t.name()).map_or(0, |c| c.messages);
    let steps = count(Topic::Decision);
    assert!(steps > 100, "{steps} decisions");
    assert_eq!(count(Topic::VehicleState), steps);
    assert_eq!(count(Topic::Setpoint), steps);
    assert_eq!(count(Topic::CameraImage), result.frames);
    assert_eq!(count(Topic::PerceptionInput), result.frames - 1);
    assert!(
        (summary.duration_s() - result.time_s).abs() < 1e-6,
        "{} vs {}",
        summary.duration_s(),
        result.time_s
    );

    let report = replay(&rec, &cfg, None).unwrap();
    assert!(report.identical(), "{:?}", report.first_difference);
    assert_eq!(report.decisions, steps);
    assert_eq!(report.perception_inputs, result.frames - 1);
    assert!(report.same_config);

    // Another config changes decisions, and the first change is reported where it happens.
    let mut other = cfg.clone();
    other.navigator.explore_speed_x_m_s *= 1.5;
    let diff = replay(&rec, &other, None).unwrap();
    let first = diff.first_difference.clone().expect("a faster exploration must change a decision");
    assert_eq!(first.topic, Topic::Decision.name());
    assert!(first.recorded != first.replayed);
    assert!(diff.decisions_differing > 0 && !diff.same_config);
    assert!(first.offset > 0 && first.offset < bytes.len() as u64);

    // A key only the simulator implements is refused, naming the key and its fix.
    let mut sim_only = cfg.clone();
    sim_only.detector.min_static_rejection = 2.0;
    let e = replay(&rec, &sim_only, None).unwrap_err().to_string();
    assert!(e.contains("min_static_rejection = 2") && e.contains("set it to 0"), "{e}");

    // Cut at random offsets: replay reads up to the cut, and what it replays still matches.
    let mut rng = Rng::new(11);
    let mut cuts: Vec<usize> = (0..4).map(|_| 64 + rng.index(bytes.len() - 64)).collect();
    cuts.sort();
    let mut last = 0;
    for cut in cuts {
        let part = Recording::from_bytes("cut.mcap", bytes[..cut].to_vec());
        let r = replay(&part, &cfg, None).unwrap_or_else(|e| panic!("cut at {cut}: {e}"));
        let t = r.truncated.clone().unwrap_or_else(|| panic!("cut at {cut} not reported"));
        assert!(t.offset <= cut as u64);
        assert!(r.identical(), "cut at {cut}: {:?}", r.first_difference);
        // A cut after the last message (in the summary section) loses none of them.
        assert!(
            r.decisions >= last && r.decisions <= steps,
            "cut at {cut} of {}: {} decisions (before it {last}, in all {steps})",
            bytes.len(),
            r.decisions
        );
        last = r.decisions;
    }
    assert!(last > 0);

    // --out: the replayed flight is itself a recording that replays identically.
    let out_path = scratch("replayed.mcap");
    let opts = RecordOptions {
        wait_when_full: true,
        ..RecordOptions::default()
    };
    let out = Recorder::create(&out_path, opts, flight_metadata(&cfg, "replay", "oracle", None)).unwrap();
    let h = out.handle();
    assert!(replay(&rec, &cfg, Some(&h)).unwrap().identical());
    drop(h);
    out.finish().unwrap();
    let again = Recording::open(&out_path).unwrap();
    let r = replay(&again, &cfg, None).unwrap();
    assert!(r.identical());
    assert_eq!(r.decisions, steps);
    assert_eq!(info(&again).unwrap().channels.len(), summary.channels.len());
    std::fs::remove_file(&path).unwrap();
    std::fs::remove_file(&out_path).unwrap();
}

#[test]
fn a_flight_with_free_space_on_a_longer_baseline_records_that_flow_and_replays_identically() {
    let mut cfg = Config::default_config();
    cfg.free_space.baseline_frames = 3;
    let path = scratch("long.mcap");
    let (bytes, result) = record(&cfg, &path);
    let rec = Recording::from_bytes("long.mcap", bytes);
    let summary = info(&rec).unwrap();
    let count = |t: Topic| summary.channels.iter().find(|c| c.topic == t.name()).map_or(0, |c| c.messages);
    // Every frame but the first has its own flow; from the fourth on, flow from three back too.
    assert_eq!(count(Topic::PerceptionInput), result.frames - 1);
    assert_eq!(count(Topic::LongPerceptionInput), result.frames - 3);
    let report = replay(&rec, &cfg, None).unwrap();
    assert!(report.identical(), "{:?}", report.first_difference);
    assert!(report.same_config);
    // The free space it replays is the long baseline's: the same flight flown on consecutive
    // frames perceives otherwise.
    let plain = run(&one_tree(), &Config::default_config(), METHOD, None);
    assert_ne!(plain.trajectory, result.trajectory);
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn overload_drops_frames_but_never_telemetry() {
    let path = scratch("overload.mcap");
    let opts = RecordOptions {
        max_queued_frames: 1,
        ..RecordOptions::default()
    };
    let rec = Recorder::create(&path, opts, Default::default()).unwrap();
    let mut rng = Rng::new(3);
    let frame: Vec<u8> = (0..640 * 480).map(|_| rng.index(256) as u8).collect();
    let mut accepted = 0;
    for i in 0..200 {
        let t = f64::from(i) * 0.001;
        if rec.camera_frame(t, 640, 480, 1, &frame) {
            accepted += 1;
        }
        rec.json(Topic::Setpoint, t, &serde_json::json!({ "i": i }));
    }
    let stats = rec.finish().unwrap();
    assert!(
        stats.frames_dropped > 0,
        "200 PNG frames offered within milliseconds, one queue slot"
    );
    assert_eq!(stats.frames_dropped + accepted, 200);
    let s = info(&Recording::open(&path).unwrap()).unwrap();
    let n = |t: Topic| s.channels.iter().find(|c| c.topic == t.name()).map_or(0, |c| c.messages);
    assert_eq!(n(Topic::Setpoint), 200);
    assert_eq!(n(Topic::CameraImage), accepted);
    std::fs::remove_file(&path).unwrap();
}

fn minnav(args: &[&str]) -> (bool, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_minnav"))
        .args(args)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert!(!text.contains("panicked"), "{args:?}: {text}");
    (out.status.success(), text)
}

#[test]
fn bad_files_give_clear_errors_not_panics() {
    let (ok, text) = minnav(&["replay", "--info", "/nonexistent/flight.mcap"]);
    assert!(!ok && text.contains("cannot read recording"), "{text}");
    let junk = scratch("junk.mcap");
    std::fs::write(&junk, b"GIF89a not a recording at all").unwrap();
    let (ok, text) = minnav(&["replay", &junk.display().to_string()]);
    assert!(!ok && text.contains("not an MCAP file") && text.contains("byte offset 0"), "{text}");
    // A recording without the pilot setup (bench-record's) cannot be replayed, and says why.
    let bench = scratch("bench.mcap");
    let (ok, text) = minnav(&[
        "bench-record",
        "--seconds",
        "0.5",
        "--unpaced",
        "--out",
        &bench.display().to_string(),
    ]);
    assert!(ok, "{text}");
    assert!(text.contains("0 lost"), "{text}");
    let (ok, text) = minnav(&["replay", &bench.display().to_string()]);
    assert!(!ok && text.contains("no `pilot` metadata"), "{text}");
    // Corrupt a byte in the middle: an error with the byte offset, or a cut, never a panic.
    let mut b = std::fs::read(&bench).unwrap();
    let mut pos = 8;
    let chunk = loop {
        let len = u64::from_le_bytes(b[pos + 1..pos + 9].try_into().unwrap()) as usize;
        if b[pos] == 0x06 {
            break (pos, len);
        }
        pos += 9 + len;
    };
    b[chunk.0 + 9 + chunk.1 / 2] ^= 0xff;
    std::fs::write(&junk, &b).unwrap();
    let (ok, text) = minnav(&["replay", "--info", &junk.display().to_string()]);
    assert!(!ok && text.contains(&format!("corrupt at byte offset {}", chunk.0)), "{text}");
    std::fs::remove_file(&junk).unwrap();
    std::fs::remove_file(&bench).unwrap();
}
