//! `minnav bench-latency`: what the onboard app adds beyond inference, per frame at the camera
//! resolution (640 x 480): the capture's grayscale conversion, then perception on the flow
//! field (detector on every frame, free space), navigator, supervisor, guard, MAVLink encoding
//! and the UDP write; and the dodge path alone (the frame that confirms a moving object to the
//! dodge setpoint written). Inference itself is replaced by a precomputed flow field.

use super::{Controller, FlowOut};
use crate::config::Config;
use crate::control::VehicleState;
use crate::flow::{FlowEstimator, FlowField, FramePair, Gray};
use crate::geometry::{Intrinsics, Pose};
use crate::link::codec::{self, MavMessage};
use crate::link::safety::Action;
use crate::link::session::Session;
use crate::link::CopterMode;
use crate::sim::render::{true_flow, Renderer};
use crate::sim::scenario::Scenario;
use crate::sim::scene::Scene;
use ::mavlink::dialects::ardupilotmega as mav;
use ::mavlink::MavConnection;
use anyhow::{Context, Result};
use nalgebra::{Point3, UnitQuaternion, Vector3};
use std::time::Instant;

/// Timing statistics, milliseconds.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Stats {
    pub mean_ms: f64,
    pub p50_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
}

fn stats(mut v: Vec<f64>) -> Stats {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize] * 1e3;
    Stats {
        mean_ms: v.iter().sum::<f64>() / v.len() as f64 * 1e3,
        p50_ms: at(0.5),
        p99_ms: at(0.99),
        max_ms: at(1.0),
    }
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct LatencyReport {
    pub width_px: usize,
    pub height_px: usize,
    pub iterations: usize,
    /// Camera frame (BGR) to grayscale at the configured size.
    pub capture_conversion: Stats,
    /// Flow field ready -> setpoint written to the link (perception, navigator, supervisor,
    /// guard, encode, UDP send).
    pub flow_to_setpoint: Stats,
    /// Of which: block-averaging the flow to the perception resolution.
    pub downsampling: Stats,
    /// Of which: perception (detector + free space) at the perception resolution.
    pub perception: Stats,
    /// Of which: navigator, supervisor, guard, MAVLink encoding and the UDP write.
    pub control_and_link: Stats,
    /// The detector alone at the perception resolution (it runs on every frame).
    pub detector: Stats,
    /// For comparison: perception on the full-resolution flow field (not what the app does).
    pub full_resolution_perception: Stats,
    pub perception_width_px: usize,
    pub perception_height_px: usize,
    /// The dodge path: the flow field that confirms a moving object -> dodge setpoint written.
    pub dodge_flow_to_setpoint: Stats,
    /// Detector confirmation needs this many frames running, at the camera rate.
    pub detector_frames: u32,
    pub camera_rate_hz: f64,
}

fn in_control_session(cfg: &Config) -> Session {
    let mut s = Session::new(cfg.link.clone(), false, 0.0);
    for k in 0..3 {
        let t = k as f64 * 0.1;
        s.handle(
            t,
            1,
            1,
            &codec::autopilot_heartbeat(CopterMode::Guided, true, mav::MavState::MAV_STATE_ACTIVE),
        );
        s.handle(
            t,
            1,
            1,
            &MavMessage::LOCAL_POSITION_NED(mav::LOCAL_POSITION_NED_DATA {
                time_boot_ms: 1000 + k * 100,
                z: -1.2,
                vy: 0.3,
                ..Default::default()
            }),
        );
        s.handle(
            t,
            1,
            1,
            &MavMessage::ATTITUDE(mav::ATTITUDE_DATA {
                time_boot_ms: 1000 + k * 100,
                ..Default::default()
            }),
        );
        let _ = s.poll(t);
    }
    s
}

/// Run the benchmark.
pub fn run(cfg: &Config, iterations: usize) -> Result<LatencyReport> {
    let (w, h) = (cfg.camera.width_px, cfg.camera.height_px);
    let intr = Intrinsics::from_hfov(w, h, cfg.camera.hfov_deg);
    // A flow field at full resolution: the one-tree scene seen while moving sideways.
    let sc = Scenario::load(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/one-tree.toml"))
        .context("scenarios/one-tree.toml")?;
    let scene = Scene::from_scenario(&sc);
    let renderer = Renderer::new(intr);
    let q = UnitQuaternion::identity();
    let a = renderer.render(&scene, &Pose::new(Point3::new(0.0, 0.0, -1.2), q), 0.0, true, true);
    let b = renderer.render(&scene, &Pose::new(Point3::new(0.0, 0.015, -1.2), q), 0.05, true, true);
    let truth = true_flow(&a, &b);
    let mut oracle = crate::flow::oracle::OracleFlow::new(&cfg.flow);
    fn g(d: &[u8], width: usize, height: usize) -> Gray<'_> {
        Gray { width, height, data: d }
    }
    let flow = oracle.estimate(&FramePair {
        prev: g(&a.image, w, h),
        next: g(&b.image, w, h),
        t_prev: 0.0,
        t_next: 0.05,
        truth: Some(&truth),
    })?;
    // The same with a fast, uncertain blob near the centre: a thrown object.
    let mut threat = flow.clone();
    for r in h * 2 / 5..h * 3 / 5 {
        for c in w * 2 / 5..w * 3 / 5 {
            let i = r * w + c;
            // Vertical: across the sideways motion's epipolar lines, so the static scene
            // cannot explain it.
            threat.v[i] = 25.0;
            threat.sigma_u[i] = 4.0;
            threat.sigma_v[i] = 4.0;
        }
    }
    let state = VehicleState {
        t: 0.25,
        position_ned_m: Point3::new(0.0, 0.0, -1.2),
        velocity_ned_m_s: Vector3::new(0.0, 0.3, 0.0),
        attitude: q,
    };
    let ego = super::ego_between(&state, &state, 0.05);
    let out = |f: &FlowField, t: f64| FlowOut {
        seq: 0,
        t_capture: t,
        flow: Ok(f.clone()),
        ego: Some(ego),
        long: None,
        inference_s: 0.0,
    };
    // A real UDP link to a local sink.
    let sink = std::net::UdpSocket::bind("127.0.0.1:0")?;
    let conn = ::mavlink::connect::<MavMessage>(&format!("udpout:127.0.0.1:{}", sink.local_addr()?.port()))?;
    let header = ::mavlink::MavHeader {
        system_id: cfg.link.system_id as u32,
        component_id: cfg.link.component_id,
        sequence: 0,
    };
    let bgr = opencv::core::Mat::new_rows_cols_with_default(h as i32, w as i32, opencv::core::CV_8UC3, opencv::core::Scalar::all(90.0))?;

    let mut conv = Vec::with_capacity(iterations);
    let mut full = Vec::with_capacity(iterations);
    let mut dodge = Vec::with_capacity(iterations);
    let fence = crate::control::Geofence {
        min: Point3::new(-5.0, -5.0, -3.0),
        max: Point3::new(15.0, 5.0, -0.3),
    };
    let anchor = move || -> super::Anchor {
        Box::new(move |s: &VehicleState| {
            (
                crate::control::Goal {
                    start: s.position_ned_m,
                    heading_rad: 0.0,
                    distance_m: 12.0,
                },
                fence,
            )
        })
    };
    let mut perception = Vec::with_capacity(iterations);
    let mut downsampling = Vec::with_capacity(iterations);
    let mut control = Vec::with_capacity(iterations);
    let mut full_res_perception = Vec::with_capacity(iterations);
    let mut detector = Vec::with_capacity(iterations);
    let mut pilot = crate::control::pilot::Pilot::minnav(
        cfg,
        crate::control::Goal {
            start: state.position_ned_m,
            heading_rad: 0.0,
            distance_m: 12.0,
        },
        fence,
        true,
        0.0,
    );
    let mut det = crate::perception::detector::DynamicDetector::new(cfg.detector.clone());
    let mut session = in_control_session(cfg);
    let k = cfg.fly.perception_downsample;
    let pintr = Intrinsics::from_hfov(w / k, h / k, cfg.camera.hfov_deg);
    let mut ctl = Controller::new(cfg, pintr, anchor(), 0.0);
    ctl.decide(0.25, true, Some(&state));
    for i in 0..iterations {
        let now = 0.3 + i as f64 * 1e-3;
        let t0 = Instant::now();
        let _gray = super::camera::to_gray(&bgr, w, h)?;
        conv.push(t0.elapsed().as_secs_f64());

        let t0 = Instant::now();
        let small = crate::flow::downsample(&flow, k);
        let t1 = Instant::now();
        ctl.on_flow(now, &out(&small, now), Some(&state));
        let t2 = Instant::now();
        let sp = match ctl.decide(now, true, Some(&state)) {
            Action::Send(sp) => sp,
            other => anyhow::bail!("benchmark expected a setpoint, got {other:?}"),
        };
        let m = session.setpoint(now.min(0.35), &sp).context("session not in control")?;
        conn.send(&header, &m)?;
        let t3 = Instant::now();
        full.push((t3 - t0).as_secs_f64());
        downsampling.push((t1 - t0).as_secs_f64());
        perception.push((t2 - t1).as_secs_f64());
        control.push((t3 - t2).as_secs_f64());

        let t0 = Instant::now();
        std::hint::black_box(pilot.perceive(&flow, &intr, &ego));
        full_res_perception.push(t0.elapsed().as_secs_f64());
        let t0 = Instant::now();
        std::hint::black_box(det.update(&small, &pintr, &ego));
        detector.push(t0.elapsed().as_secs_f64());

        // Dodge: a fresh controller, one frame of the object already seen; time the second.
        let mut c = Controller::new(cfg, pintr, anchor(), now);
        c.decide(now, true, Some(&state));
        c.on_flow(now, &out(&crate::flow::downsample(&threat, k), now), Some(&state));
        let t0 = Instant::now();
        let small_threat = crate::flow::downsample(&threat, k);
        let started = c.on_flow(now, &out(&small_threat, now), Some(&state));
        let sp = match c.decide(now, true, Some(&state)) {
            Action::Send(sp) => sp,
            other => anyhow::bail!("benchmark expected a dodge setpoint, got {other:?}"),
        };
        let m = session.setpoint(now.min(0.35), &sp).context("session not in control")?;
        conn.send(&header, &m)?;
        dodge.push(t0.elapsed().as_secs_f64());
        if !started {
            anyhow::bail!("the synthetic object did not start a dodge: the benchmark's threat flow no longer passes the detector");
        }
    }
    Ok(LatencyReport {
        width_px: w,
        height_px: h,
        iterations,
        capture_conversion: stats(conv),
        flow_to_setpoint: stats(full),
        downsampling: stats(downsampling),
        perception: stats(perception),
        control_and_link: stats(control),
        detector: stats(detector),
        full_resolution_perception: stats(full_res_perception),
        perception_width_px: w / k,
        perception_height_px: h / k,
        dodge_flow_to_setpoint: stats(dodge),
        detector_frames: cfg.detector.consecutive_frames,
        camera_rate_hz: cfg.camera.rate_hz,
    })
}
