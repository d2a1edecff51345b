//! `minnav bench-record`: the recorder under a flight's load, in real time. Synthetic camera
//! frames (a textured scene panning, so PNG has real work) at the camera rate, and at the
//! control rate the telemetry a flight records (vehicle state, decision, setpoint, navigator,
//! MAVLink in and out, raw and decoded), plus the perception input at the perception rate. The
//! file is read back and every telemetry message counted, so "no telemetry lost" is checked,
//! not assumed.

use super::flow_input::FlowInput;
use super::reader::Recording;
use super::writer::{Direction, RecordOptions, Recorder};
use super::Topic;
use crate::control::setpoint::Setpoint;
use crate::control::supervisor::{Decision, Source};
use crate::control::VehicleState;
use crate::flow::FlowField;
use crate::geometry::Intrinsics;
use crate::perception::EgoMotion;
use crate::sim::rng::Rng;
use anyhow::{bail, Context, Result};
use nalgebra::{Point3, UnitQuaternion, Vector3};
use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Clone, Debug)]
pub struct BenchRecordOptions {
    pub seconds: f64,
    pub width: usize,
    pub height: usize,
    pub fps: f64,
    pub control_hz: f64,
    pub perception_hz: f64,
    /// Perception input resolution (the flow field's size).
    pub flow_width: usize,
    pub flow_height: usize,
    pub out: PathBuf,
    pub record: RecordOptions,
    /// Push as fast as possible instead of at the real rates (an overload test).
    pub unpaced: bool,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct BenchRecordReport {
    pub seconds: f64,
    pub wall_s: f64,
    pub frames_offered: u64,
    pub frames_dropped: u64,
    pub frames_written: u64,
    pub telemetry_sent: u64,
    pub telemetry_read_back: u64,
    pub bytes: u64,
    pub bytes_per_minute: f64,
    pub per_topic_bytes: BTreeMap<String, u64>,
}

impl std::fmt::Display for BenchRecordReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "recorded {:.1} s of flight in {:.1} s wall time", self.seconds, self.wall_s)?;
        writeln!(
            f,
            "camera frames: {} offered, {} written, {} dropped",
            self.frames_offered, self.frames_written, self.frames_dropped
        )?;
        writeln!(
            f,
            "telemetry, setpoints, perception inputs: {} sent, {} read back ({} lost)",
            self.telemetry_sent,
            self.telemetry_read_back,
            self.telemetry_sent.saturating_sub(self.telemetry_read_back)
        )?;
        writeln!(
            f,
            "file: {} bytes, {:.1} MB per minute of flight",
            self.bytes,
            self.bytes_per_minute / 1e6
        )?;
        for (t, b) in &self.per_topic_bytes {
            writeln!(
                f,
                "  {t}: {:.1} MB/min (message payloads, uncompressed)",
                *b as f64 / self.seconds * 60.0 / 1e6
            )?;
        }
        Ok(())
    }
}

/// A 2x-size texture of smooth blobs plus fine grain, panned across to make frames.
fn texture(w: usize, h: usize, rng: &mut Rng) -> Vec<u8> {
    let coarse: Vec<f64> = (0..(w / 16 + 2) * (h / 16 + 2)).map(|_| rng.range(0.0, 200.0)).collect();
    let cw = w / 16 + 2;
    let mut out = vec![0u8; w * h];
    for r in 0..h {
        for c in 0..w {
            let (fx, fy) = (c as f64 / 16.0, r as f64 / 16.0);
            let (x0, y0) = (fx as usize, fy as usize);
            let (ax, ay) = (fx - x0 as f64, fy - y0 as f64);
            let g = |x: usize, y: usize| coarse[y * cw + x];
            let v = g(x0, y0) * (1.0 - ax) * (1.0 - ay)
                + g(x0 + 1, y0) * ax * (1.0 - ay)
                + g(x0, y0 + 1) * (1.0 - ax) * ay
                + g(x0 + 1, y0 + 1) * ax * ay;
            out[r * w + c] = (v + rng.range(0.0, 40.0)).min(255.0) as u8;
        }
    }
    out
}

pub fn run(o: &BenchRecordOptions) -> Result<BenchRecordReport> {
    if !(o.seconds > 0.0 && o.fps > 0.0 && o.control_hz > 0.0 && o.perception_hz > 0.0) || o.width == 0 || o.height == 0 {
        bail!("bench-record: --seconds, --fps, sizes and rates must be positive");
    }
    let mut rng = Rng::new(7);
    let (tw, th) = (2 * o.width, 2 * o.height);
    let tex = texture(tw, th, &mut rng);
    let meta = BTreeMap::from([("command".to_string(), "minnav bench-record".to_string())]);
    let rec = Recorder::create(&o.out, o.record.clone(), meta)?;
    let n = (o.flow_width * o.flow_height).max(1);
    let flow_template = FlowField {
        width: o.flow_width,
        height: o.flow_height,
        t: 0.0,
        dt_s: 1.0 / o.perception_hz,
        u: (0..n).map(|i| (i as f32 * 0.013).sin()).collect(),
        v: (0..n).map(|i| (i as f32 * 0.007).cos()).collect(),
        sigma_u: vec![0.05; n],
        sigma_v: vec![0.05; n],
        moving: Vec::new(),
    };
    let intr = Intrinsics::from_hfov(o.flow_width, o.flow_height, 80.0);
    // Events on one virtual clock, run in order; paced against the wall clock.
    let dt_ctrl = 1.0 / o.control_hz;
    let steps = (o.seconds * o.control_hz).round() as u64;
    let mut next_frame = 0.0;
    let mut next_flow = 0.0;
    let mut frame = vec![0u8; o.width * o.height];
    let (mut offered, mut telemetry) = (0u64, 0u64);
    let mavlink_in = [0xFDu8; 44]; // a LOCAL_POSITION_NED-sized frame
    let mavlink_out = [0xFDu8; 65]; // a SET_POSITION_TARGET_LOCAL_NED-sized frame
    let start = Instant::now();
    for k in 0..steps {
        let t = k as f64 * dt_ctrl;
        if !o.unpaced {
            let due = Duration::from_secs_f64(t);
            if let Some(wait) = due.checked_sub(start.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        let state = VehicleState {
            t,
            position_ned_m: Point3::new(0.5 * t, (0.3 * t).sin(), -1.2),
            velocity_ned_m_s: Vector3::new(0.5, 0.3 * (0.3 * t).cos(), 0.0),
            attitude: UnitQuaternion::from_euler_angles(0.0, -0.05, 0.1 * t),
        };
        rec.vehicle_state(&state);
        rec.mavlink(
            Direction::In,
            t,
            &mavlink_in,
            &serde_json::json!({"LOCAL_POSITION_NED": {"time_boot_ms": (t * 1e3) as u32}}),
        );
        telemetry += 5;
        while next_frame <= t + 1e-9 {
            let (ox, oy) = (((next_frame * 40.0) as usize) % o.width, ((next_frame * 15.0) as usize) % o.height);
            for r in 0..o.height {
                let src = (r + oy) * tw + ox;
                frame[r * o.width..(r + 1) * o.width].copy_from_slice(&tex[src..src + o.width]);
            }
            rec.camera_frame(next_frame, o.width, o.height, 1, &frame);
            offered += 1;
            next_frame += 1.0 / o.fps;
        }
        while next_flow <= t + 1e-9 {
            let mut flow = flow_template.clone();
            flow.t = next_flow;
            rec.perception_input(FlowInput {
                flow,
                intrinsics: intr,
                ego: EgoMotion {
                    velocity_cam_m_s: Vector3::new(0.3, 0.0, 0.5),
                    omega_cam_rad_s: Vector3::zeros(),
                },
            });
            rec.annotations(next_flow, None, None);
            telemetry += 4; // input, flow image, uncertainty image, annotations
            next_flow += 1.0 / o.perception_hz;
        }
        let decision = Decision {
            setpoint: Setpoint::hover(t),
            source: Source::Navigator,
            rejected: None,
            fenced: false,
        };
        rec.json(
            Topic::Decision,
            t,
            &super::replay::DecisionRecord {
                now: t,
                decision: decision.clone(),
            },
        );
        rec.json(Topic::Setpoint, t, &decision.setpoint);
        rec.mavlink(
            Direction::Out,
            t,
            &mavlink_out,
            &serde_json::json!({"SET_POSITION_TARGET_LOCAL_NED": {"type_mask": decision.setpoint.type_mask()}}),
        );
        telemetry += 4;
    }
    let stats = rec.finish()?;
    let wall_s = start.elapsed().as_secs_f64();
    // Read back and count.
    let file = Recording::open(&o.out).with_context(|| format!("reading back {}", o.out.display()))?;
    let mut per_topic_bytes: BTreeMap<String, u64> = BTreeMap::new();
    let (mut read_telemetry, mut read_frames) = (0u64, 0u64);
    let scan = file.scan(|m| {
        *per_topic_bytes.entry(m.channel.topic.clone()).or_insert(0) += m.data.len() as u64;
        if m.channel.topic == Topic::CameraImage.name() {
            read_frames += 1;
        } else {
            read_telemetry += 1;
        }
        ControlFlow::Continue(())
    })?;
    if let Some(t) = scan.truncated {
        bail!("the recording just written is incomplete at byte offset {}: {}", t.offset, t.what);
    }
    let recorded_s = steps as f64 * dt_ctrl;
    Ok(BenchRecordReport {
        seconds: recorded_s,
        wall_s,
        frames_offered: offered,
        frames_dropped: stats.frames_dropped,
        frames_written: read_frames,
        telemetry_sent: telemetry,
        telemetry_read_back: read_telemetry,
        bytes: stats.bytes,
        bytes_per_minute: stats.bytes as f64 / recorded_s * 60.0,
        per_topic_bytes,
    })
}
