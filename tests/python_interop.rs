//! An independent reader parses our recordings: Python's `mcap` package reads every message
//! and checks each Foxglove message against Foxglove's own schema definitions
//! (`tests/interop/read_mcap.py`). `scripts/setup-debian.sh` installs both packages into
//! `.venv`; without python3 at all the test says so and passes.

use minnav::config::Config;
use minnav::flow::FlowKind;
use minnav::record::flight_metadata;
use minnav::record::reader::{info, Recording};
use minnav::record::writer::{ImageFormat, RecordOptions, Recorder};
use minnav::sim::runner::{run_recorded, Method};
use minnav::sim::scenario::Scenario;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn python() -> Option<PathBuf> {
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    if venv.exists() {
        return Some(venv);
    }
    Command::new("python3")
        .arg("--version")
        .output()
        .ok()
        .map(|_| PathBuf::from("python3"))
}

fn record(format: ImageFormat, path: &Path) {
    let mut cfg = Config::default_config();
    cfg.sim.time_limit_s = 1.5;
    let scenario = Scenario::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/one-tree.toml")).unwrap();
    let opts = RecordOptions {
        image_format: format,
        wait_when_full: true,
        ..RecordOptions::default()
    };
    let rec = Recorder::create(path, opts, flight_metadata(&cfg, "test", "oracle", None)).unwrap();
    let h = rec.handle();
    let method = Method::MinNav {
        flow: FlowKind::Oracle,
        explore: true,
    };
    run_recorded(&scenario, &cfg, method, None, Some(&h));
    drop(h);
    rec.finish().unwrap();
}

#[test]
fn pythons_mcap_reader_parses_our_files_and_foxglove_fields_match() {
    let Some(py) = python() else {
        eprintln!("SKIPPED: python3 is not installed, so the independent MCAP reader cannot run (scripts/setup-debian.sh installs it)");
        return;
    };
    let probe = Command::new(&py)
        .args(["-c", "import mcap, foxglove_schemas_protobuf"])
        .output()
        .unwrap();
    assert!(
        probe.status.success(),
        "{} lacks the `mcap` or `foxglove-schemas-protobuf` package: run scripts/setup-debian.sh (it installs them into .venv). {}",
        py.display(),
        String::from_utf8_lossy(&probe.stderr)
    );
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/interop/read_mcap.py");
    for format in [ImageFormat::Png, ImageFormat::Raw, ImageFormat::Jpeg] {
        let path = std::env::temp_dir().join(format!("minnav-py-{}-{format:?}.mcap", std::process::id()));
        record(format, &path);
        let out = Command::new(&py).arg(&script).arg(&path).output().unwrap();
        assert!(
            out.status.success(),
            "{format:?}: the Python reader rejected the file: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let theirs: BTreeMap<String, u64> = serde_json::from_slice(&out.stdout).unwrap();
        let ours: BTreeMap<String, u64> = info(&Recording::open(&path).unwrap())
            .unwrap()
            .channels
            .iter()
            .map(|c| (c.topic.clone(), c.messages))
            .collect();
        assert_eq!(theirs, ours, "{format:?}");
        for topic in ["/camera/image", "/perception/annotations", "/vehicle/pose", "/tf", "/flow/image"] {
            assert!(ours.get(topic).is_some_and(|&n| n > 0), "{format:?}: no {topic}");
        }
        std::fs::remove_file(&path).unwrap();
    }
}
