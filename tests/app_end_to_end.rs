//! End to end: the real `minnav` binary (`fly`, `sitl`) against the autopilot test double
//! (`minnav autopilot-double`) over real UDP sockets, in real time; recorded runs read back
//! and replayed.

use mavlink::Message;
use minnav::link::codec::MavMessage;
use minnav::record::{Recording, Topic};
use opencv::core::{Mat, Scalar, Size, CV_8UC3};
use opencv::prelude::*;
use opencv::videoio;
use std::collections::BTreeMap;
use std::io::Read;
use std::net::UdpSocket;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{RwLock, RwLockReadGuard, RwLockWriteGuard};
use std::time::{Duration, Instant};

/// These tests fly in real time. `sitl` renders the scene for every frame and must fly a course
/// without touching the tree, so it runs alone; the `fly` runs (cheap video frames) share the
/// machine with each other.
static REAL_TIME: RwLock<()> = RwLock::new(());

fn alone() -> RwLockWriteGuard<'static, ()> {
    REAL_TIME.write().unwrap_or_else(|e| e.into_inner())
}

fn shared() -> RwLockReadGuard<'static, ()> {
    REAL_TIME.read().unwrap_or_else(|e| e.into_inner())
}

const BIN: &str = env!("CARGO_BIN_EXE_minnav");

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("minnav-e2e-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

fn double(port: u16, duration_s: f64, extra: &[&str]) -> Child {
    Command::new(BIN)
        .args([
            "autopilot-double",
            "--listen",
            &format!("udpin:127.0.0.1:{port}"),
            "--position-ready-s",
            "1",
        ])
        .args(["--duration-s", &duration_s.to_string()])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

fn output(mut c: Child) -> (bool, String) {
    let mut s = String::new();
    c.stdout.take().unwrap().read_to_string(&mut s).unwrap();
    let ok = c.wait().unwrap().success();
    (ok, s)
}

fn sigterm(c: &Child) {
    let ok = Command::new("kill")
        .args(["-TERM", &c.id().to_string()])
        .status()
        .unwrap()
        .success();
    assert!(ok, "kill -TERM");
}

/// A test config: small camera, fast DIS, short stall-to-LAND, free space on flow from two
/// frames back (so the inference thread's second estimate runs in every fly test).
fn test_config(dir: &Path) -> PathBuf {
    let text = include_str!("../config/default.toml")
        .replace("baseline_frames = 1 ", "baseline_frames = 2 ")
        .replace("width_px = 640", "width_px = 160")
        .replace("height_px = 480", "height_px = 120")
        .replace("dis_preset = \"medium\"", "dis_preset = \"ultrafast\"")
        .replace("land_after_s = 5.0", "land_after_s = 2.0")
        .replace("perception_downsample = 4", "perception_downsample = 1");
    let p = dir.join("test.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// A textured video that pans right: `frames` frames of 160x120 at 20 fps, MJPG.
fn video(dir: &Path, frames: usize) -> PathBuf {
    let p = dir.join("pan.avi");
    let fourcc = videoio::VideoWriter::fourcc('M', 'J', 'P', 'G').unwrap();
    let mut w = videoio::VideoWriter::new(p.to_str().unwrap(), fourcc, 20.0, Size::new(160, 120), true).unwrap();
    assert!(w.is_opened().unwrap(), "VideoWriter (MJPG) must open");
    for k in 0..frames {
        let mut m = Mat::new_rows_cols_with_default(120, 160, CV_8UC3, Scalar::all(0.0)).unwrap();
        for r in 0..120i32 {
            for c in 0..160i32 {
                let x = c as u64 + 2 * k as u64;
                let h = (x.wrapping_mul(2654435761) ^ (r as u64).wrapping_mul(40503)) % 7;
                let v = (((x / 6 + r as u64 / 6) % 2) * 150 + h * 15) as u8;
                *m.at_2d_mut::<opencv::core::Vec3b>(r, c).unwrap() = opencv::core::Vec3b::from([v, v, v]);
            }
        }
        w.write(&m).unwrap();
    }
    w.release().unwrap();
    p
}

#[test]
fn sitl_against_the_double_flies_past_a_tree_to_success() {
    let _alone = alone();
    let dir = tmp("sitl");
    let scenario = dir.join("short-tree.toml");
    std::fs::write(
        &scenario,
        "name = \"short-tree\"\n[corridor]\nlength_m = 7.0\nwidth_m = 4.5\nheight_m = 3.65\ngoal_heading_deg = 0.0\ngoal_distance_m = 4.5\n\
         start_y_m = 0.0\nstart_h_m = 1.2\nstart_yaw_offset_deg = 0.0\ntexture_seed = 3\n[[motif]]\nkind = \"static_obstacles\"\n\
         obstacles = [ { shape = \"tree\", x_m = 2.5, y_m = 0.1, radius_m = 0.25, height_m = 3.65, texture = \"bark\" } ]\n",
    )
    .unwrap();
    let recording = dir.join("sitl.mcap");
    let port = free_udp_port();
    let d = double(port, 90.0, &[]);
    std::thread::sleep(Duration::from_millis(300));
    let t0 = Instant::now();
    let out = Command::new(BIN)
        .args([
            "sitl",
            "--scenario",
            scenario.to_str().unwrap(),
            "--arm-and-takeoff",
            "--wait-s",
            "30",
            "--record",
            recording.to_str().unwrap(),
        ])
        .args(["--connection", &format!("udpout:127.0.0.1:{port}")])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    let mut d = d;
    let _ = d.kill();
    let _ = d.wait();
    assert!(out.status.success(), "sitl failed after {:?}: {stdout}", t0.elapsed());
    assert!(stdout.lines().any(|l| l == "success"), "{stdout}");
    assert!(stdout.contains("latency capture->setpoint written"), "{stdout}");
    let r = check_recording(&recording, &stdout);
    assert!(
        r.metadata["minnav"]["scenario"].contains("short-tree"),
        "the scenario is in the metadata"
    );
    replays_identically(&recording);
}

/// A number after `prefix` in one of `out`'s lines (up to the next comma or space).
fn number_after(out: &str, prefix: &str) -> u64 {
    out.lines()
        .find_map(|l| l.split(prefix).nth(1))
        .and_then(|l| l.split([',', ' ']).next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no {prefix:?} in {out}"))
}

/// One recorded MAVLink frame: exactly one CRC-valid frame, decoded.
fn decode_frame(data: &[u8]) -> MavMessage {
    let len = match data.first() {
        Some(0xFD) => 12 + usize::from(data[1]) + if data[2] & 1 == 1 { 13 } else { 0 },
        Some(0xFE) => 8 + usize::from(data[1]),
        other => panic!("not a MAVLink frame: starts with {other:?}"),
    };
    assert_eq!(data.len(), len, "one whole frame");
    let (_, msg) = mavlink::MavlinkReader::new(data)
        .read_any_message::<MavMessage>()
        .expect("a CRC-valid MAVLink frame");
    msg
}

struct Recorded {
    counts: BTreeMap<String, u64>,
    metadata: BTreeMap<String, BTreeMap<String, String>>,
}

/// Reads a recording of `fly` or `sitl` back: every channel the issue asks for is there, the
/// setpoints recorded are the ones the link sent, every MAVLink frame in and out decodes, and
/// its decoded twin names the same message.
fn check_recording(path: &Path, stdout: &str) -> Recorded {
    let rec = Recording::open(path).expect("the recording opens");
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let mut raw_names: BTreeMap<String, Vec<String>> = BTreeMap::new();
    let mut decoded_names: BTreeMap<String, Vec<String>> = BTreeMap::new();
    let mut setpoint_frames = 0u64;
    let scan = rec
        .scan(|m| {
            *counts.entry(m.channel.topic.clone()).or_insert(0) += 1;
            match m.channel.topic.as_str() {
                "/mavlink/in/raw" | "/mavlink/out/raw" => {
                    let msg = decode_frame(m.data);
                    if m.channel.topic == "/mavlink/out/raw" && matches!(msg, MavMessage::SET_POSITION_TARGET_LOCAL_NED(_)) {
                        setpoint_frames += 1;
                    }
                    raw_names
                        .entry(m.channel.topic.replace("/raw", ""))
                        .or_default()
                        .push(msg.message_name().to_string());
                }
                "/mavlink/in" | "/mavlink/out" => {
                    let v: serde_json::Value = serde_json::from_slice(m.data).expect("decoded MAVLink is JSON");
                    let name = v["message"]["type"].as_str().expect("message.type").to_string();
                    decoded_names.entry(m.channel.topic.clone()).or_default().push(name);
                }
                _ => {}
            }
            ControlFlow::Continue(())
        })
        .expect("the recording reads");
    assert!(scan.truncated.is_none(), "closed properly: {:?}", scan.truncated);
    // Long-baseline flow only with `free_space.baseline_frames` > 1 (the fly tests' config).
    for t in Topic::ALL
        .iter()
        .filter(|t| **t != Topic::FlowFailed && **t != Topic::LongPerceptionInput)
    {
        assert!(counts.get(t.name()).is_some_and(|&n| n > 0), "no {} in {counts:?}", t.name());
    }
    let sent = number_after(stdout, "setpoints sent: ");
    assert!(sent > 20, "{stdout}");
    assert_eq!(counts["/control/setpoint"], sent, "every setpoint sent is recorded, nothing else");
    assert_eq!(
        setpoint_frames, sent,
        "every setpoint sent is a recorded SET_POSITION_TARGET_LOCAL_NED frame"
    );
    assert_eq!(raw_names, decoded_names, "raw and decoded frames in the same order");
    assert!(
        raw_names["/mavlink/in"].iter().any(|n| n == "HEARTBEAT"),
        "the autopilot's heartbeats"
    );
    assert!(
        raw_names["/mavlink/out"].iter().any(|n| n == "COMMAND_LONG"),
        "our arm and takeoff commands"
    );
    // "recording: FILE (B bytes, M messages, D camera frames dropped)"
    let line = stdout.lines().find(|l| l.starts_with("recording: ")).expect("a recording line");
    assert!(
        line.contains(&format!(" {} messages", scan.messages)),
        "every message written is read back: {line}"
    );
    assert!(line.ends_with(", 0 camera frames dropped)"), "no frame lost at 160x120: {line}");
    let minnav = &scan.metadata["minnav"];
    assert_eq!(minnav["config_sha256"], minnav::record::sha256_hex(minnav["config"].as_bytes()));
    assert!(minnav.contains_key("model_sha256"));
    assert!(
        scan.metadata.contains_key("pilot"),
        "the pilot's setup, written when control started"
    );
    Recorded {
        counts,
        metadata: scan.metadata,
    }
}

/// `minnav replay` feeds the recording through the core: every decision is the recorded one.
fn replays_identically(path: &Path) {
    let out = Command::new(BIN).arg("replay").arg(path).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("identical: every decision matches the recording"), "{stdout}");
    assert!(number_after(&stdout, "decisions: ") > 20, "{stdout}");
    assert!(number_after(&stdout, "percepts: ") > 5, "{stdout}");
}

/// Start the double and `minnav fly` with a video camera; stop fly with SIGTERM after
/// `fly_s` seconds; return fly's stdout and the double's final line.
fn fly_with_video(name: &str, frames: usize, loop_video: bool, fly_s: f64, faults: &[&str]) -> (String, String) {
    fly_with_video_args(name, frames, loop_video, fly_s, faults, &[])
}

fn fly_with_video_args(name: &str, frames: usize, loop_video: bool, fly_s: f64, faults: &[&str], extra: &[String]) -> (String, String) {
    let _shared = shared();
    let dir = tmp(name);
    let cfg = test_config(&dir);
    let vid = video(&dir, frames);
    let port = free_udp_port();
    let d = double(port, fly_s + 3.0, faults);
    std::thread::sleep(Duration::from_millis(300));
    let mut args = vec![
        "--config".to_string(),
        cfg.to_str().unwrap().into(),
        "fly".into(),
        "--arm-and-takeoff".into(),
    ];
    args.extend(["--camera".into(), vid.to_str().unwrap().into()]);
    args.extend(["--connection".into(), format!("udpout:127.0.0.1:{port}")]);
    if loop_video {
        args.push("--loop-video".into());
    }
    args.extend(extra.iter().cloned());
    let fly = Command::new(BIN)
        .args(&args)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs_f64(fly_s));
    sigterm(&fly);
    let (ok, fly_out) = output(fly);
    assert!(ok, "fly exits cleanly on SIGTERM: {fly_out}");
    let (_, dbl) = output(d);
    (fly_out, dbl)
}

#[test]
fn fly_takes_off_flies_on_camera_flow_and_sigterm_ends_in_hover() {
    let (fly, dbl) = fly_with_video("fly", 60, true, 10.0, &[]);
    assert!(fly.contains("end: SIGTERM"), "{fly}");
    let sent: u64 = fly
        .lines()
        .find_map(|l| l.strip_prefix("setpoints sent: "))
        .and_then(|l| l.split(',').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert!(sent > 50, "setpoints streamed while in control: {sent}; {fly}");
    assert!(
        dbl.contains("mode GUIDED armed true landed false"),
        "hovering in GUIDED after release: {dbl}"
    );
}

#[test]
fn fly_recording_holds_every_setpoint_and_mavlink_frame_and_replays_identically() {
    let path = tmp("fly-rec").join("fly.mcap");
    let extra = ["--record".to_string(), path.to_str().unwrap().to_string()];
    let (fly, _) = fly_with_video_args("fly-rec", 60, true, 10.0, &[], &extra);
    assert!(fly.contains("end: SIGTERM"), "{fly}");
    let r = check_recording(&path, &fly);
    // The camera ran at its rate from start to SIGTERM; frames were recorded all along.
    assert!(r.counts["/camera/image"] > 100, "{:?}", r.counts);
    assert_eq!(r.metadata["minnav"]["flow_estimator"], "dis");
    // Free space's flow from two frames back, beside each frame's own once there is such a
    // frame (inputs are recorded from control start, frames before it too).
    let (long, input) = (r.counts["/perception/long_input"], r.counts["/perception/input"]);
    assert!(long > 50 && long <= input, "{:?}", r.counts);
    replays_identically(&path);
}

#[test]
fn fly_camera_stall_hovers_then_lands() {
    // A 1 s video: over before takeoff ends, so perception is stalled when control starts.
    let (fly, dbl) = fly_with_video("stall", 20, false, 13.0, &[]);
    assert!(fly.contains("end: SIGTERM"), "{fly}");
    assert!(dbl.contains("mode LAND armed false landed true"), "landed and disarmed: {dbl}");
}

#[test]
fn fly_pilot_mode_change_stops_commanding() {
    // The pilot flips to LOITER 8 s after boot (control starts about 4-5 s after boot).
    let (fly, dbl) = fly_with_video("override", 60, true, 12.0, &["--fault", "mode@8=LOITER"]);
    assert!(fly.contains("end: SIGTERM"), "{fly}");
    assert!(dbl.contains("mode LOITER armed true landed false"), "{dbl}");
    let rejected: u64 = dbl.rsplit("rejected ").next().and_then(|n| n.trim().parse().ok()).unwrap();
    assert!(
        rejected <= 25,
        "at most one heartbeat period of setpoints after the switch: {rejected}"
    );
}

#[test]
fn fly_through_heartbeat_loss_then_reboot_never_rearms() {
    // Control starts about 4-5 s after boot; the link drops at 7 s for 4 s (lost, then back in
    // control), the autopilot reboots at 14 s: never armed or commanded again.
    let (fly, dbl) = fly_with_video("reboot", 60, true, 20.0, &["--fault", "heartbeat-loss@7+4", "--fault", "reboot@14"]);
    assert!(fly.contains("end: SIGTERM"), "{fly}");
    assert!(dbl.contains("armed false landed true"), "rebooted on the ground: {dbl}");
    assert!(dbl.contains("arm requests 1 "), "armed once, at the start: {dbl}");
}

#[test]
fn sim_refuses_a_plot_name_it_would_not_write_as_named() {
    let out = Command::new(BIN)
        .args(["sim", "--seed", "0", "--plot"])
        .arg(tmp("plot").join("trajectory.png"))
        .output()
        .expect("running minnav");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("--plot") && err.contains(".svg"), "{err}");
}
