//! Virtual-time closed loop: the same core (flow estimator, detector, free space, navigator,
//! dodge, supervisor) stepped by the simulator's clock, with modelled perception latency, so a
//! score does not depend on this machine's speed. Deterministic for a scenario and config.

use super::render::{true_flow, Frame, Renderer, TrueFlow};
use super::scenario::{Motif, Scenario};
use super::scene::{Category, Scene};
use super::vehicle::Vehicle;
use crate::config::Config;
use crate::control::pilot::{Percept, Pilot};
use crate::control::{Geofence, Goal, VehicleState};
use crate::flow::{FlowEstimator, FlowField, FlowKind, FramePair, Gray};
use crate::geometry::{camera_angular_velocity, Intrinsics};
use crate::perception::detector::Threat;
use crate::perception::free_space::FreeSpace;
use crate::perception::EgoMotion;
use crate::record::flow_input::FlowInput;
use crate::record::replay::{PerceptRecord, PilotSetup};
use crate::record::writer::RecordHandle;
use crate::record::Topic;
use nalgebra::Point3;
use std::collections::VecDeque;
use std::time::Instant;

/// The method flying the vehicle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Method {
    /// MinNav with a flow estimator, with or without exploration.
    MinNav { flow: FlowKind, explore: bool },
    /// Potential-field / receding-horizon planner on ground-truth metric depth.
    DepthBaseline,
}

impl Method {
    pub fn name(&self) -> String {
        match self {
            Method::DepthBaseline => "depth-baseline".into(),
            Method::MinNav { flow, explore } => {
                if *explore {
                    format!("minnav-{}", flow.name())
                } else {
                    format!("minnav-{}-no-explore", flow.name())
                }
            }
        }
    }

    /// The simulator keys this method flies with: `[sim]`'s, with `[sim.<flow>]`'s for MinNav
    /// (the size the network's flow needs is not the one the true flow does).
    pub fn sim_config(&self, cfg: &Config) -> crate::config::SimConfig {
        match self {
            Method::MinNav { flow, .. } => cfg.for_flow(*flow).sim,
            Method::DepthBaseline => cfg.sim.clone(),
        }
    }

    /// Every method: the depth baseline, then MinNav with each flow estimator, with and
    /// without exploration.
    pub fn all() -> Vec<Method> {
        let mut v = vec![Method::DepthBaseline];
        for flow in FlowKind::ALL {
            for explore in [true, false] {
                v.push(Method::MinNav { flow, explore });
            }
        }
        v
    }

    pub fn parse(s: &str) -> Option<Self> {
        Self::all().into_iter().find(|m| m.name() == s)
    }
}

#[derive(Clone, Debug, PartialEq, serde::Serialize)]
#[serde(tag = "outcome", rename_all = "snake_case")]
pub enum Outcome {
    Success,
    Collision {
        with: Category,
        motif: Option<String>,
        at: [f64; 3],
    },
    Timeout {
        motif: Option<String>,
    },
    Error {
        message: String,
    },
}

impl Outcome {
    pub fn is_success(&self) -> bool {
        matches!(self, Outcome::Success)
    }

    /// The motif kind a failure is attributed to.
    pub fn failed_motif(&self) -> Option<String> {
        match self {
            Outcome::Success => None,
            Outcome::Collision { motif, with, .. } => Some(motif.clone().unwrap_or_else(|| format!("{with:?}").to_lowercase())),
            Outcome::Timeout { motif } => Some(motif.clone().unwrap_or_else(|| "timeout".into())),
            Outcome::Error { .. } => Some("error".into()),
        }
    }
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct RunResult {
    pub scenario: String,
    pub method: String,
    pub outcome: Outcome,
    pub path_length_m: f64,
    pub time_s: f64,
    pub min_clearance_m: f64,
    pub frames: u64,
    /// Wall-clock compute per frame for perception (flow + detector + free space), ms.
    pub compute_ms_per_frame: f64,
    pub dodges: u32,
    pub iterations: u32,
    /// Top-down trajectory samples (x, y, z NED) every 0.05 s.
    #[serde(skip)]
    pub trajectory: Vec<Point3<f64>>,
    #[serde(skip)]
    pub throw_paths: Vec<Vec<Point3<f64>>>,
    #[serde(skip)]
    pub events: Vec<Event>,
}

/// Things worth marking on a plot or in a log.
#[derive(Clone, Debug, serde::Serialize)]
pub enum Event {
    Threat { t: f64, position: [f64; 3] },
    Dodge { t: f64, position: [f64; 3] },
}

/// Optional per-frame hook (for writing frames with overlays).
pub type FrameHook<'a> = dyn FnMut(&Frame, Option<&FlowField>, Option<&FreeSpace>, Option<&Threat>) + 'a;

/// A percept computed from a frame, delivered after the modelled latency.
struct Pending {
    ready_at: f64,
    percept: Percept,
    depth_frame: Option<Frame>,
}

/// Which motif covers corridor position `x`.
fn motif_at(s: &Scenario, x: f64) -> Option<String> {
    let mut best: Option<(f64, &Motif)> = None;
    for m in &s.motifs {
        let mx = match m {
            Motif::StaticObstacles { obstacles } => {
                obstacles
                    .iter()
                    .map(|o| match o {
                        super::scenario::StaticObstacle::Tree { x_m, .. } | super::scenario::StaticObstacle::Box { x_m, .. } => *x_m,
                    })
                    .sum::<f64>()
                    / obstacles.len().max(1) as f64
            }
            Motif::GapWall { x_m, .. } => *x_m,
            Motif::Dynamic { throws } => throws.iter().map(|t| t.from[0]).sum::<f64>() / throws.len().max(1) as f64,
        };
        let d = (mx - x).abs();
        if best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, m));
        }
    }
    best.map(|(_, m)| m.kind_name().to_string())
}

pub fn run(scenario: &Scenario, cfg: &Config, method: Method, hook: Option<&mut FrameHook>) -> RunResult {
    run_recorded(scenario, cfg, method, hook, None)
}

/// [`run`], recording the flight: camera frames, the exact perception inputs, percepts as they
/// arrive, every decision, setpoint and navigator state, and the vehicle state of every step.
/// The order of the messages is the order of the calls into the core, which is what
/// [`crate::record::replay`] feeds back.
pub fn run_recorded(
    scenario: &Scenario,
    cfg: &Config,
    method: Method,
    mut hook: Option<&mut FrameHook>,
    rec: Option<&RecordHandle>,
) -> RunResult {
    let c = &scenario.corridor;
    let mut scene = Scene::from_scenario(scenario);
    // Simulation runs in the corridor frame (x along the goal). The goal heading is applied to
    // what the vehicle reports; internally yaw 0 = goal direction.
    let start = Point3::new(0.0, c.start_y_m, -c.start_h_m);
    let mut vehicle = Vehicle::new(cfg.vehicle.clone(), start, c.start_yaw_offset_deg.to_radians());
    let goal = Goal {
        start,
        heading_rad: 0.0,
        distance_m: c.goal_distance_m,
    };
    let r = cfg.vehicle.collision_radius_m;
    let fence = Geofence {
        min: Point3::new(-1.0, -c.width_m / 2.0 + r, -c.height_m + r),
        max: Point3::new(c.length_m - r, c.width_m / 2.0 - r, -r),
    };
    let sim = method.sim_config(cfg);
    let intr = Intrinsics::from_hfov(sim.render_width_px, sim.render_height_px, cfg.camera.hfov_deg);
    // Perception's own size: the flow averaged over k x k blocks (`sim.perception_downsample`),
    // as the vehicle's app does with `fly.perception_downsample`.
    let k = sim.perception_downsample.max(1);
    let pintr = Intrinsics::from_hfov(sim.render_width_px / k, sim.render_height_px / k, cfg.camera.hfov_deg);
    let small = |f: FlowField| if k > 1 { crate::flow::downsample(&f, k) } else { f };
    let renderer = Renderer::new(intr);
    let mut estimator: Option<Box<dyn FlowEstimator>> = None;
    let mut pilot = match method {
        Method::MinNav { flow, explore } => {
            match crate::flow::build(flow, &cfg.flow) {
                Ok(e) => estimator = Some(e),
                Err(e) => return error_result(scenario, method, e.to_string()),
            }
            Pilot::minnav(&pilot_config(cfg, flow), goal, fence, explore, 0.0)
        }
        Method::DepthBaseline => Pilot::depth_baseline(cfg, goal, fence),
    };
    if let Some(rec) = rec {
        let setup = PilotSetup {
            method,
            goal,
            fence,
            t0: 0.0,
        };
        rec.metadata("pilot", setup.to_metadata());
    }
    let want_image = estimator.as_ref().is_some_and(|e| e.needs_images()) || hook.is_some() || rec.is_some();
    let dt = 1.0 / cfg.sim.physics_rate_hz;
    let frame_every = (cfg.sim.physics_rate_hz / cfg.camera.rate_hz).round().max(1.0) as u64;
    // The last frames, newest at the back: the previous one, and back to the one
    // `free_space.baseline_frames` ago (free space's longer baseline).
    let baseline = match method {
        Method::MinNav { flow, .. } => pilot_config(cfg, flow).free_space.baseline_frames.max(1) as usize,
        Method::DepthBaseline => 1,
    };
    let mut history: VecDeque<Frame> = VecDeque::new();
    let mut pending: VecDeque<Pending> = VecDeque::new();
    let mut path = 0.0;
    let mut min_clear = f64::INFINITY;
    let mut traj = vec![vehicle.position];
    let mut events = Vec::new();
    let mut frames = 0u64;
    let mut compute_s = 0.0;
    let steps = (cfg.sim.time_limit_s / dt).ceil() as u64;
    let mut outcome = Outcome::Timeout { motif: None };
    let mut t = 0.0;
    for step in 0..steps {
        t = step as f64 * dt;
        scene.update(t, &vehicle.position, &vehicle.velocity);
        let state = VehicleState {
            t,
            position_ned_m: vehicle.position,
            velocity_ned_m_s: vehicle.velocity,
            attitude: vehicle.pose().attitude,
        };
        if let Some(rec) = rec {
            rec.vehicle_state(&state);
        }
        // Camera.
        if step % frame_every == 0 {
            let frame = renderer.render(&scene, &vehicle.pose(), t, want_image, true);
            frames += 1;
            if let Some(rec) = rec.filter(|_| !frame.image.is_empty()) {
                rec.camera_frame(t, intr.width, intr.height, frame.channels, &frame.image);
            }
            let t0 = Instant::now();
            let mut percept = Pending {
                ready_at: t + cfg.sim.perception_latency_s,
                percept: Default::default(),
                depth_frame: None,
            };
            let mut flow_out = None;
            if let (Some(est), Some(prev)) = (estimator.as_mut(), history.back()) {
                let truth = true_flow(prev, &frame);
                let pair = FramePair {
                    prev: gray(&intr, &prev.image),
                    next: gray(&intr, &frame.image),
                    t_prev: prev.t,
                    t_next: frame.t,
                    truth: Some(&truth),
                };
                match est.estimate(&pair) {
                    Ok(mut flow) => {
                        if cfg.sim.oracle_motion {
                            flow.moving = oracle_motion(&crate::sim::render::moving_mask(prev, &frame), &intr, &flow);
                        }
                        // Mean velocity over the interval the flow spans (telemetry), in the
                        // camera frame; rotation as a gyro integrates it.
                        let ego = ego_between(prev, &frame);
                        if tracing::enabled!(tracing::Level::DEBUG) {
                            debug_dynamic(&scene, prev, &frame, &flow, &intr, &ego, cfg);
                            if let Method::MinNav { flow: kind, .. } = method {
                                if kind != FlowKind::Oracle {
                                    debug_against_truth(&pair, &flow, &intr, &ego, cfg, kind);
                                    debug_blobs(
                                        &scene,
                                        prev,
                                        &frame,
                                        &pair,
                                        &flow,
                                        &truth,
                                        &intr,
                                        &ego,
                                        &cfg.for_flow(kind).detector,
                                    );
                                }
                                debug_memory(&scene, pilot.memory(), frame.t, &vehicle.position);
                                debug_near_points(&scene, prev, &truth, &flow, &intr, &ego, cfg);
                            }
                        }
                        // What perception reads: the flow at its own size (the estimator's,
                        // at the render size, goes to the frame hook).
                        let seen = (k > 1).then(|| small(flow.clone()));
                        let pflow = seen.as_ref().unwrap_or(&flow);
                        let oracle_for = &cfg.sim.oracle_for;
                        let truth_flow = (!oracle_for.is_empty())
                            .then(|| crate::flow::oracle::OracleFlow::new(&cfg.flow).estimate(&pair).ok())
                            .flatten()
                            .map(small);
                        // Free space's flow from the frame `baseline` back, when there is one.
                        let long = history
                            .front()
                            .filter(|_| baseline > 1 && history.len() == baseline)
                            .and_then(|far| {
                                let truth = true_flow(far, &frame);
                                let pair = FramePair {
                                    prev: gray(&intr, &far.image),
                                    t_prev: far.t,
                                    truth: Some(&truth),
                                    ..pair
                                };
                                let f = if oracle_for.contains(&crate::config::PerceptionPart::FreeSpace) {
                                    crate::flow::oracle::OracleFlow::new(&cfg.flow).estimate(&pair)
                                } else {
                                    est.estimate(&pair)
                                };
                                let ego = ego_between(far, &frame);
                                if let (true, Ok(f)) = (tracing::enabled!(tracing::Level::DEBUG), &f) {
                                    debug_long_against_truth(&pair, f, &intr, &ego, cfg);
                                }
                                f.ok().map(|f| (small(f), ego))
                            });
                        if let Some(rec) = rec {
                            let input = |flow: &FlowField, ego: EgoMotion| FlowInput {
                                flow: flow.clone(),
                                intrinsics: pintr,
                                ego,
                            };
                            rec.perception_inputs(input(pflow, ego), long.as_ref().map(|(f, e)| input(f, *e)));
                        }
                        let beside = crate::control::pilot::Beside {
                            long: long.as_ref().map(|(f, e)| (f, e)),
                            // The frames at the render size: for a flow at that size only (the
                            // config refuses the one key that reads them with a smaller one).
                            images: (k == 1).then_some((pair.prev, pair.next)),
                        };
                        percept.percept = match &truth_flow {
                            Some(tf) => pilot.perceive_ablated(pflow, tf, oracle_for, beside, &pintr, &ego),
                            None => pilot.perceive_with(pflow, beside, &pintr, &ego),
                        };
                        if let Some(rec) = rec {
                            rec.annotations(flow.t, percept.percept.free.as_ref(), percept.percept.threat.as_ref());
                        }
                        flow_out = Some(flow);
                    }
                    Err(e) => {
                        if let Some(rec) = rec {
                            rec.json(Topic::FlowFailed, t, &serde_json::json!({"t": frame.t, "error": e.to_string()}));
                        }
                        pilot.flow_failed()
                    }
                }
            }
            if method == Method::DepthBaseline {
                percept.depth_frame = Some(frame.clone());
            }
            compute_s += t0.elapsed().as_secs_f64();
            if let Some(h) = hook.as_mut() {
                h(
                    &frame,
                    flow_out.as_ref(),
                    percept.percept.free.as_ref(),
                    percept.percept.threat.as_ref(),
                );
            }
            pending.push_back(percept);
            history.push_back(frame);
            while history.len() > baseline {
                history.pop_front();
            }
        }
        // Percepts whose latency has elapsed.
        while pending.front().is_some_and(|p| p.ready_at <= t + 1e-9) {
            let p = pending.pop_front().expect("front");
            let pos = [vehicle.position.x, vehicle.position.y, vehicle.position.z];
            if p.percept.threat.is_some() {
                events.push(Event::Threat { t, position: pos });
            }
            if let Some(rec) = rec {
                rec.json(
                    Topic::Percept,
                    t,
                    &PerceptRecord {
                        now: t,
                        percept: p.percept.clone(),
                    },
                );
            }
            let mut dodged = pilot.on_percept(t, &p.percept, &state);
            if let Some(df) = p.depth_frame {
                dodged |= pilot.observe_depth(t, df, &state);
            }
            if dodged {
                events.push(Event::Dodge { t, position: pos });
            }
        }
        // Control.
        let decision = pilot.step(t, &state);
        if let Some(rec) = rec {
            rec.decision(t, &decision, &pilot);
            rec.setpoint(t, &decision.setpoint);
        }
        vehicle.set_setpoint(decision.setpoint, t);
        let before = vehicle.position;
        vehicle.step(t, dt);
        path += (vehicle.position - before).norm();
        if step % ((0.05 / dt).round().max(1.0) as u64) == 0 {
            traj.push(vehicle.position);
        }
        let (dist, cat) = scene.distance(&vehicle.position);
        min_clear = min_clear.min(dist - r);
        if dist < r {
            // A collision belongs to the motif of what was hit; the nets, floor and ceiling to
            // the motif being flown through.
            let motif = match cat {
                Category::Boundary => motif_at(scenario, vehicle.position.x).map(|m| format!("boundary ({m})")),
                Category::Static => Some("static".into()),
                Category::Gap => Some("gap".into()),
                Category::Dynamic => Some("dynamic".into()),
            };
            outcome = Outcome::Collision {
                with: cat,
                motif,
                at: [vehicle.position.x, vehicle.position.y, -vehicle.position.z],
            };
            break;
        }
        if goal.reached(&vehicle.position) {
            outcome = Outcome::Success;
            break;
        }
    }
    if let Outcome::Timeout { motif } = &mut outcome {
        *motif = motif_at(scenario, vehicle.position.x + 0.5);
    }
    traj.push(vehicle.position);
    RunResult {
        scenario: scenario.name.clone(),
        method: method.name(),
        outcome,
        path_length_m: path,
        time_s: t,
        min_clearance_m: min_clear,
        frames,
        compute_ms_per_frame: 1e3 * compute_s / frames.max(1) as f64,
        dodges: pilot.dodges(),
        iterations: pilot.iterations(),
        trajectory: traj,
        throw_paths: scene.throws.iter().map(|t| t.path.clone()).collect(),
        events,
    }
}

/// The config MinNav's pilot flies with `flow`: the keys for that flow source
/// ([`Config::for_flow`]), and, where `sim.oracle_for` gives the detector or the memory the
/// true flow, that part as it works on the true flow (the oracle's keys, and the detector's
/// looming cue), so the ablation shows what a perfect flow would do for it.
fn pilot_config(cfg: &Config, flow: FlowKind) -> Config {
    let mut c = cfg.for_flow(flow);
    let oracle = cfg.for_flow(FlowKind::Oracle);
    if cfg.sim.oracle_for.contains(&crate::config::PerceptionPart::Detector) {
        c.detector = oracle.detector;
    }
    if cfg.sim.oracle_for.contains(&crate::config::PerceptionPart::Memory) {
        c.memory = oracle.memory;
    }
    c
}

/// The camera's mean velocity (telemetry) from frame `a` to frame `b`, in `a`'s camera frame,
/// and its rotation over that span as a gyro integrates it.
/// `sim.oracle_motion`: the renderer's moving mask (at the render size) as a motion channel of
/// `flow`'s size, 1 on an object that moved and 0 elsewhere, the nearest rendered pixel each.
fn oracle_motion(mask: &[bool], intr: &Intrinsics, flow: &FlowField) -> Vec<f32> {
    let (w, h) = (flow.width, flow.height);
    let mut out = Vec::with_capacity(w * h);
    for r in 0..h {
        let rr = (r * intr.height / h.max(1)).min(intr.height.saturating_sub(1));
        for c in 0..w {
            let cc = (c * intr.width / w.max(1)).min(intr.width.saturating_sub(1));
            out.push(if mask.get(rr * intr.width + cc).copied().unwrap_or(false) {
                1.0
            } else {
                0.0
            });
        }
    }
    out
}

fn ego_between(a: &Frame, b: &Frame) -> EgoMotion {
    let dt = b.t - a.t;
    EgoMotion {
        velocity_cam_m_s: a.pose.rot_world_from_camera().inverse() * ((b.pose.position_ned_m - a.pose.position_ned_m) / dt),
        omega_cam_rad_s: camera_angular_velocity(&a.pose, &b.pose, dt),
    }
}

/// A rendered frame's image as the estimators take it.
fn gray<'a>(k: &Intrinsics, data: &'a [u8]) -> Gray<'a> {
    Gray {
        width: k.width,
        height: k.height,
        data,
    }
}

fn error_result(s: &Scenario, m: Method, message: String) -> RunResult {
    RunResult {
        scenario: s.name.clone(),
        method: m.name(),
        outcome: Outcome::Error { message },
        path_length_m: 0.0,
        time_s: 0.0,
        min_clearance_m: 0.0,
        frames: 0,
        compute_ms_per_frame: 0.0,
        dodges: 0,
        iterations: 0,
        trajectory: vec![],
        throw_paths: vec![],
        events: vec![],
    }
}

/// Debug log: an estimated flow field against the renderer's truth over the same interval (EPE,
/// the median true magnitude beside the free-space threshold) and the free space and detector
/// candidate each gives (each with the detector settings its flow source gets), to see where an
/// estimator's percepts part from the oracle's. `scripts/against-truth.py` summarises a log.
fn debug_against_truth(pair: &FramePair, flow: &FlowField, k: &Intrinsics, ego: &EgoMotion, cfg: &Config, kind: FlowKind) {
    use crate::flow::oracle::OracleFlow;
    use crate::perception::{detector, free_space};
    let Ok(truth) = OracleFlow::new(&cfg.flow).estimate(pair) else {
        return;
    };
    let n = flow.width * flow.height;
    let errs: Vec<f32> = (0..n).map(|i| (flow.u[i] - truth.u[i]).hypot(flow.v[i] - truth.v[i])).collect();
    let epe = errs.iter().map(|e| *e as f64).sum::<f64>() / n.max(1) as f64;
    let mag_true = crate::perception::median(
        free_space::derotated_magnitude(&truth, k, ego, true)
            .iter()
            .map(|m| *m as f32)
            .collect(),
    );
    let thresh = free_space::threshold_px(k, ego.lateral_speed_m_s(), flow.dt_s, &cfg.free_space);
    let sigma = crate::perception::median((0..n).map(|i| flow.sigma(i)).collect());
    let free = |f: &FlowField| free_centre_and_area(f, k, ego, cfg);
    let (det_est, det_true) = (cfg.for_flow(kind).detector, cfg.for_flow(FlowKind::Oracle).detector);
    let cand = |f: &FlowField, d| detector::candidate(f, k, ego, d).map(|c| (c.centre, c.area_fraction));
    tracing::debug!(
        t = flow.t,
        epe,
        median_error = crate::perception::median(errs),
        median_true_px = mag_true,
        free_threshold_px = thresh,
        median_sigma = sigma,
        free_est = ?free(flow),
        free_true = ?free(&truth),
        candidate_est = ?cand(flow, &det_est),
        candidate_true = ?cand(&truth, &det_true),
        "against truth"
    );
}

/// Debug log: free space from the longer-baseline flow against free space from the truth over
/// the same span, with the flow's EPE there.
fn debug_long_against_truth(pair: &FramePair, flow: &FlowField, k: &Intrinsics, ego: &EgoMotion, cfg: &Config) {
    let Ok(truth) = crate::flow::oracle::OracleFlow::new(&cfg.flow).estimate(pair) else {
        return;
    };
    let free = |f: &FlowField| free_centre_and_area(f, k, ego, cfg);
    let n = (flow.width * flow.height).max(1) as f32;
    let epe = (0..flow.u.len())
        .map(|i| (flow.u[i] - truth.u[i]).hypot(flow.v[i] - truth.v[i]))
        .sum::<f32>()
        / n;
    tracing::debug!(t = flow.t, span_s = flow.dt_s, epe, free_est = ?free(flow), free_true = ?free(&truth), "long baseline against truth");
}

/// Centre and area fraction of the free region `flow` gives, for the debug logs.
fn free_centre_and_area(flow: &FlowField, k: &Intrinsics, ego: &EgoMotion, cfg: &Config) -> Option<(nalgebra::Vector2<f64>, f64)> {
    crate::perception::free_space::analyse(flow, k, ego, &cfg.free_space)
        .ok()
        .and_then(|(f, _)| f)
        .map(|f| (f.centre, f.area_fraction))
}

/// How many of the remembered near points lie on something (within two voxels of a surface;
/// a shadow point lies inside it) and how many are phantoms (nowhere near one).
fn debug_memory(scene: &Scene, memory: &crate::perception::memory::PointMemory, t: f64, at: &Point3<f64>) {
    let off: Vec<(f64, f64)> = memory.points().map(|p| (scene.distance(p).0.abs(), (p - at).norm())).collect();
    let is_real = |d: f64| d <= 2.0 * crate::perception::memory::VOXEL_M;
    let real = off.iter().filter(|d| is_real(d.0)).count();
    // Within 0.6 m of the vehicle: what its next moves are checked against.
    let near: Vec<_> = off.iter().filter(|d| d.1 <= 0.6).collect();
    let near_real = near.iter().filter(|d| is_real(d.0)).count();
    tracing::debug!(
        t,
        points = off.len(),
        real,
        phantom = off.len() - real,
        near = near.len(),
        near_real,
        "memory against truth"
    );
}

/// Debug log: this frame's near points (the memory's input) against the rendered depth at
/// their pixels. Real: true depth within 0.3 m of the estimate; of the phantoms, those read
/// nearer than 0.7 m (`close`), in the lower third of the image (the floor, mostly), with the
/// median true depth and flow error there.
fn debug_near_points(scene: &Scene, prev: &Frame, truth: &TrueFlow, flow: &FlowField, k: &Intrinsics, ego: &EgoMotion, cfg: &Config) {
    let near = crate::perception::parallax::near_points(flow, k, ego, &cfg.memory, cfg.free_space.max_sigma_px, &[]);
    let (mut real, mut dynamic) = (0usize, 0usize);
    // Phantoms: estimated depth, true depth, row (0-1), flow error (px).
    let mut phantoms: Vec<[f64; 4]> = Vec::new();
    for p in &near.points_cam {
        let pc = nalgebra::Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        let Some(px) = k.project(&pc) else { continue };
        let (c, r) = (
            (px.x.max(0.0) as usize).min(k.width - 1),
            (px.y.max(0.0) as usize).min(k.height - 1),
        );
        let i = r * k.width + c;
        if on_moving(scene, prev, i) {
            dynamic += 1;
        } else if (prev.depth[i] as f64 - pc.z).abs() <= 0.3 {
            real += 1;
        } else {
            let err = (flow.u[i] - truth.u[i]).hypot(flow.v[i] - truth.v[i]) as f64;
            phantoms.push([pc.z, (prev.depth[i] as f64).min(99.0), r as f64 / k.height as f64, err]);
        }
    }
    let close: Vec<&[f64; 4]> = phantoms.iter().filter(|x| x[0] < 0.7).collect();
    let med = |j: usize| crate::perception::median(close.iter().map(|x| x[j] as f32).collect());
    tracing::debug!(
        t = flow.t,
        points = near.points_cam.len(),
        real,
        dynamic,
        phantom = phantoms.len(),
        close = near.points_cam.iter().filter(|p| p[2] < 0.7).count(),
        close_phantom = close.len(),
        close_phantom_lower_third = close.iter().filter(|x| x[2] > 2.0 / 3.0).count(),
        close_phantom_true_depth = med(1),
        close_phantom_error_px = med(3),
        "near points against truth"
    );
}

/// Debug log: every detector blob of the estimated flow with its features (its
/// `static_rejection` too, whatever `min_static_rejection` says), how many pixels of a moving
/// object (in either frame) its box, grown by 3 px, holds, and over the box itself the true
/// flow's mean, the mean length of its part no static point explains, the mean true depth and
/// the share of textured pixels (`detector::textured`): to tune the detector against
/// estimation error.
#[allow(clippy::too_many_arguments)]
fn debug_blobs(
    scene: &Scene,
    prev: &Frame,
    frame: &Frame,
    pair: &FramePair,
    flow: &FlowField,
    truth: &TrueFlow,
    k: &Intrinsics,
    ego: &EgoMotion,
    cfg: &crate::config::DetectorConfig,
) {
    let w = flow.width;
    let any_dyn = (0..w * flow.height)
        .filter(|&i| on_moving(scene, prev, i) || on_moving(scene, frame, i))
        .count();
    let rot = ego.derotator(k, flow.dt_s);
    let tr = ego.velocity_cam_m_s * flow.dt_s;
    // Every blob, those `min_static_rejection` and `min_independent_sigmas` leave out too.
    let all = crate::config::DetectorConfig {
        min_static_rejection: 0.0,
        min_independent_sigmas: 0.0,
        ..cfg.clone()
    };
    for b in crate::perception::detector::blobs_seen(flow, Some((pair.prev, pair.next)), k, ego, &all) {
        let [c0, r0, c1, r1] = b.bbox_px;
        let inside: Vec<usize> = (r0..r1)
            .flat_map(|r| (c0..c1).map(move |c| r * w + c))
            .filter(|&i| truth.known[i])
            .collect();
        let m = inside.len().max(1) as f64;
        let mean = |f: &dyn Fn(usize) -> f64| inside.iter().map(|&i| f(i)).sum::<f64>() / m;
        let true_indep = mean(&|i| {
            let (c, r) = ((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
            let d = rot.apply(c, r, f64::from(truth.u[i]), f64::from(truth.v[i]));
            let [a, b] = crate::perception::detector::unexplained(k, (&ego.velocity_cam_m_s, &tr), cfg, c, r, d);
            a.hypot(b)
        });
        let (tu, tv) = (mean(&|i| f64::from(truth.u[i])), mean(&|i| f64::from(truth.v[i])));
        let true_depth_m = mean(&|i| f64::from(prev.depth[i]).min(99.0));
        // Share of the box's pixels that are textured (the rows and columns inside the image's
        // edge).
        let textured = (r0.max(1)..r1.min(flow.height - 1))
            .flat_map(|r| (c0.max(1)..c1.min(w - 1)).map(move |c| r * w + c))
            .filter(|&i| crate::perception::detector::textured(pair.prev, i))
            .count() as f64
            / ((r1 - r0) * (c1 - c0)).max(1) as f64;
        let (c0, r0, c1, r1) = (
            c0.saturating_sub(3),
            r0.saturating_sub(3),
            (c1 + 3).min(w),
            (r1 + 3).min(flow.height),
        );
        let dyn_px = (r0..r1)
            .flat_map(|r| (c0..c1).map(move |c| r * w + c))
            .filter(|&i| on_moving(scene, prev, i) || on_moving(scene, frame, i))
            .count();
        tracing::debug!(
            t = flow.t,
            cx = b.centre_px[0],
            cy = b.centre_px[1],
            fu = b.flow_px[0],
            fv = b.flow_px[1],
            area = b.area_fraction,
            coherence = b.coherence,
            sigma = b.mean_sigma_px,
            indep = b.mean_independent_px,
            tu,
            tv,
            true_indep,
            true_depth_m,
            static_rejection = b.static_rejection,
            textured,
            dyn_px,
            any_dyn,
            "blob"
        );
    }
}

/// Whether pixel `i` of `frame` shows a moving object (debug logs).
fn on_moving(scene: &Scene, frame: &Frame, i: usize) -> bool {
    let o = frame.object[i];
    o != u16::MAX && scene.objects[o as usize].category == Category::Dynamic
}

/// Whether pixel `i` of a `w` x `h` image lies off the detector's ignored border (debug logs).
fn off_border(cfg: &crate::config::DetectorConfig, w: usize, h: usize) -> impl Fn(usize) -> bool {
    let border = (cfg.ignore_border_fraction * w as f64).round() as usize;
    move |i| {
        let (c, r) = (i % w, i / w);
        c >= border && r >= border && c + border < w && r + border < h
    }
}

/// Debug log for [`debug_residual_regions`]: the `expansion` line of one region.
#[allow(clippy::too_many_arguments)]
fn debug_expansion(
    frame: &Frame,
    flow: &FlowField,
    residual: &[Option<f32>],
    ego: &EgoMotion,
    images: &crate::flow::refit::Images,
    region: &[usize],
    share: f64,
    sigma: f64,
) {
    let (w, m) = (flow.width, region.len() as f64);
    let mean = |f: &dyn Fn(usize) -> f64| region.iter().map(|&i| f(i)).sum::<f64>() / m;
    let shift = [mean(&|i| f64::from(flow.u[i])), mean(&|i| f64::from(flow.v[i]))];
    let net = region.iter().filter_map(|&i| residual[i]).map(f64::from).sum::<f64>() / m;
    let (cx, cy) = (mean(&|i| (i % w) as f64), mean(&|i| (i / w) as f64));
    let Some(e) = crate::flow::refit::fit(images, region, shift) else {
        return;
    };
    let robust = crate::flow::refit::fit_truncated(images, region, shift, 30.0);
    let unscaled = crate::flow::refit::shift_residual(images, region, shift);
    let d = ego
        .derotator(&frame.intrinsics, flow.dt_s)
        .apply(cx + 0.5, cy + 0.5, e.shift_px[0], e.shift_px[1]);
    let [a, b] = crate::perception::detector::independent_of(&frame.intrinsics, &ego.velocity_cam_m_s, cx + 0.5, cy + 0.5, d);
    tracing::debug!(
        t = frame.t,
        n = region.len(),
        cx,
        cy,
        share,
        sigma,
        net,
        scale = e.scale,
        tx = e.shift_px[0],
        ty = e.shift_px[1],
        fx0 = shift[0],
        fy0 = shift[1],
        residual = e.residual,
        unscaled = unscaled.unwrap_or(f64::INFINITY),
        vz = ego.velocity_cam_m_s.z,
        distinct = e.distinctness,
        robust_residual = robust.map_or(f64::NAN, |r| r.residual),
        robust_distinct = robust.map_or(f64::NAN, |r| r.distinctness),
        robust_tx = robust.map_or(f64::NAN, |r| r.shift_px[0]),
        robust_ty = robust.map_or(f64::NAN, |r| r.shift_px[1]),
        indep = a.hypot(b),
        "expansion"
    );
}

/// Debug log: the 8-connected regions of residual over 50 grey levels where sigma is over
/// `min_sigma_px` (off the detector's border): the largest and its share of moving-object
/// pixels, the largest with under 30 % of them (its box and mean sigma), and the largest with
/// more (its mean sigma); and for each of at least `min_area_fraction` of the image an
/// `expansion` line: its share of moving-object pixels, the flow's mean residual there, the
/// motion `flow::refit::fit` finds (scale, shift, residual, distinctness; shifts searched
/// as far as `flow.refit_search_px` says) and the part of that shift no
/// static point makes (`indep`, px).
fn debug_residual_regions(
    scene: &Scene,
    frame: &Frame,
    next: &Frame,
    flow: &FlowField,
    residual: &[Option<f32>],
    ego: &EgoMotion,
    config: &Config,
) {
    let cfg = &config.detector;
    let (w, h) = (flow.width, flow.height);
    let inside = off_border(cfg, w, h);
    let hot: Vec<bool> = (0..w * h)
        .map(|i| inside(i) && flow.sigma(i) > cfg.min_sigma_px as f32 && residual[i].is_some_and(|e| e > 50.0))
        .collect();
    let (mut best, mut best_dyn, mut best_static) = (0usize, 0.0f64, 0usize);
    let (mut static_bb, mut static_sigma, mut best_ball, mut ball_sigma) = ([0usize; 4], 0.0f64, 0usize, 0.0f64);
    let min_px = (cfg.min_area_fraction * (w * h) as f64).ceil().max(1.0) as usize;
    let images = (frame.channels == 1)
        .then(|| crate::flow::refit::Images::new(gray(&frame.intrinsics, &frame.image), gray(&next.intrinsics, &next.image)))
        .flatten()
        .map(|i| i.searching(config.flow.refit_search_px));
    crate::perception::detector::for_each_region(&hot, w, h, |region| {
        let n = region.len();
        let (mut nd, mut sg, mut bb) = (0usize, 0.0f64, [usize::MAX, usize::MAX, 0, 0]);
        for &i in region {
            sg += f64::from(flow.sigma(i));
            bb = [bb[0].min(i % w), bb[1].min(i / w), bb[2].max(i % w), bb[3].max(i / w)];
            nd += usize::from(on_moving(scene, frame, i));
        }
        let share = nd as f64 / n as f64;
        if let Some(im) = images.as_ref().filter(|_| n >= min_px) {
            debug_expansion(frame, flow, residual, ego, im, region, share, sg / n as f64);
        }
        if n > best {
            (best, best_dyn) = (n, share);
        }
        if share < 0.3 && n > best_static {
            (best_static, static_bb, static_sigma) = (n, bb, sg / n as f64);
        }
        if share >= 0.3 && n > best_ball {
            (best_ball, ball_sigma) = (n, sg / n as f64);
        }
    });
    tracing::debug!(
        t = frame.t,
        largest = best,
        largest_dyn_share = best_dyn,
        largest_static = best_static,
        ?static_bb,
        static_sigma,
        best_ball,
        ball_sigma,
        "residual regions"
    );
}

/// Debug log: the 8-connected regions (off the detector's border, of at least
/// `min_area_fraction` of the image) of pixels whose sigma is over `times` the frame's own 99th
/// percentile of sigma, for `times` 1 and 1.5: a `sigma region` line each with its share of
/// moving-object pixels, centroid, median sigma and mean flow length (px). A cue on sigma
/// alone would look at these.
fn debug_sigma_regions(scene: &Scene, frame: &Frame, flow: &FlowField, config: &Config) {
    let cfg = &config.detector;
    let (w, h) = (flow.width, flow.height);
    let inside = off_border(cfg, w, h);
    let mut all: Vec<f32> = (0..w * h).filter(|&i| inside(i)).map(|i| flow.sigma(i)).collect();
    all.sort_by(f32::total_cmp);
    let Some(&p99) = all.get(all.len() * 99 / 100) else {
        return;
    };
    let min_px = (cfg.min_area_fraction * (w * h) as f64).ceil().max(1.0) as usize;
    for times in [1.0f32, 1.5] {
        let hot: Vec<bool> = (0..w * h).map(|i| inside(i) && flow.sigma(i) > times * p99).collect();
        crate::perception::detector::for_each_region(&hot, w, h, |region| {
            if region.len() < min_px {
                return;
            }
            let m = region.len() as f64;
            let moving = region.iter().filter(|&&i| on_moving(scene, frame, i)).count();
            let mut sig: Vec<f32> = region.iter().map(|&i| flow.sigma(i)).collect();
            sig.sort_by(f32::total_cmp);
            tracing::debug!(
                t = frame.t,
                times,
                p99,
                n = region.len(),
                share = moving as f64 / m,
                cx = region.iter().map(|&i| (i % w) as f64).sum::<f64>() / m,
                cy = region.iter().map(|&i| (i / w) as f64).sum::<f64>() / m,
                sigma_p50 = sig[sig.len() / 2],
                flow_px = region.iter().map(|&i| f64::from(flow.u[i].hypot(flow.v[i]))).sum::<f64>() / m,
                "sigma region"
            );
        });
    }
}

/// Debug log: how moving and static objects look to the detector (flow the static scene cannot
/// explain, rad/s, and uncertainty; the excess stretch of `detector::looming`, 1/s), to tune
/// its thresholds.
fn debug_dynamic(scene: &Scene, frame: &Frame, next: &Frame, flow: &FlowField, k: &Intrinsics, ego: &EgoMotion, config: &Config) {
    let cfg = &config.detector;
    // The true flow needs no rendered images: without them there is no photometric residual.
    let n = flow.width * flow.height;
    let residual = if frame.image.len() == n && next.image.len() == n {
        let r = crate::flow::refit::photometric_residual(gray(&frame.intrinsics, &frame.image), gray(&next.intrinsics, &next.image), flow);
        debug_residual_regions(scene, frame, next, flow, &r, ego, config);
        r
    } else {
        vec![None; n]
    };
    debug_sigma_regions(scene, frame, flow, config);
    let mut resid = [Vec::new(), Vec::new()];
    let mut stats = [(0usize, 0.0, 0f64, 0.0); 2];
    let d = crate::perception::detector::derotated(flow, &ego.derotator(k, flow.dt_s));
    let rate = crate::perception::detector::looming_rate(flow, k, ego, &d, cfg);
    let (mut dyn_certain, mut dyn_loom, mut dyn_rated) = (0usize, 0usize, 0usize);
    let (mut dyn_max_rate, mut dyn_min_rate, mut static_abs_rate) = (0f64, 0f64, Vec::new());
    let mut sigmas = [Vec::new(), Vec::new()];
    // The motion head's probabilities on moving and static pixels: [max, count >= 0.9, >= 0.99].
    let mut moving = [(0f32, 0usize, 0usize); 2];
    for (i, &o) in frame.object.iter().enumerate() {
        if o == u16::MAX {
            continue;
        }
        let j = usize::from(scene.objects[o as usize].category == Category::Dynamic);
        let r = crate::perception::detector::independent_flow(flow, k, ego, i);
        let m = r[0].hypot(r[1]) / k.fx / flow.dt_s;
        if j == 1 {
            dyn_certain += usize::from(flow.sigma(i) <= cfg.min_sigma_px as f32);
            dyn_loom += usize::from(rate[i].abs() > cfg.min_looming_per_s);
            if rate[i].is_finite() {
                dyn_rated += 1;
                dyn_max_rate = dyn_max_rate.max(rate[i]);
                dyn_min_rate = dyn_min_rate.min(rate[i]);
            }
        } else if rate[i].is_finite() {
            static_abs_rate.push(rate[i].abs());
        }
        sigmas[j].push(flow.sigma(i));
        if let Some(&p) = flow.moving.get(i) {
            let m = &mut moving[j];
            *m = (m.0.max(p), m.1 + usize::from(p >= 0.9), m.2 + usize::from(p >= 0.99));
        }
        if let Some(e) = residual[i] {
            resid[j].push(e);
        }
        let s = &mut stats[j];
        s.0 += 1;
        s.1 += m;
        if flow.sigma(i) > 0.8 {
            s.2 = s.2.max(m);
        }
        s.3 += flow.sigma(i) as f64;
    }
    let [st, dy] = stats;
    static_abs_rate.sort_by(f64::total_cmp);
    sigmas.iter_mut().for_each(|v| v.sort_by(f32::total_cmp));
    resid.iter_mut().for_each(|v| v.sort_by(f32::total_cmp));
    let pct = |v: &Vec<f32>, p: usize| v.get(v.len() * p / 100).copied().unwrap_or(0.0);
    tracing::debug!(
        t = frame.t,
        dyn_px = dy.0,
        dyn_mean_rad_s = dy.1 / dy.0.max(1) as f64,
        dyn_max_uncertain_rad_s = dy.2,
        static_max_uncertain_rad_s = st.2,
        dyn_certain,
        dyn_loom,
        dyn_rated,
        dyn_max_rate,
        dyn_min_rate,
        static_rate_p999 = static_abs_rate.get(static_abs_rate.len() * 999 / 1000).copied().unwrap_or(0.0),
        static_rate_max = static_abs_rate.last().copied().unwrap_or(0.0),
        dyn_sigma_p50 = pct(&sigmas[1], 50),
        static_sigma_p50 = pct(&sigmas[0], 50),
        static_sigma_p90 = pct(&sigmas[0], 90),
        static_sigma_p99 = pct(&sigmas[0], 99),
        dyn_resid_p50 = pct(&resid[1], 50),
        dyn_resid_p90 = pct(&resid[1], 90),
        static_resid_p50 = pct(&resid[0], 50),
        static_resid_p90 = pct(&resid[0], 90),
        static_resid_p99 = pct(&resid[0], 99),
        dyn_moving = ?moving[1],
        static_moving = ?moving[0],
        "detector view"
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The free-space thresholds of the first `seconds` of seed 0, oracle flow, with free space
    /// found over `baseline` frames.
    fn thresholds(baseline: u32, seconds: f64) -> Vec<f64> {
        let mut cfg = Config::default_config();
        cfg.sim.time_limit_s = seconds;
        cfg.free_space.baseline_frames = baseline;
        let s = Scenario::generate(0);
        let mut out = Vec::new();
        let mut hook = |_: &Frame, _: Option<&FlowField>, free: Option<&FreeSpace>, _: Option<&Threat>| {
            out.extend(free.map(|f| f.threshold_px));
        };
        let r = run(
            &s,
            &cfg,
            Method::MinNav {
                flow: FlowKind::Oracle,
                explore: true,
            },
            Some(&mut hook),
        );
        assert!(r.frames > 20, "{r:?}");
        out
    }

    #[test]
    fn the_oracle_motion_channel_is_the_renderers_mask_at_the_flows_size() {
        let intr = Intrinsics::from_hfov(4, 2, 90.0);
        // Rendered 4x2, moving at (2, 0) and (1, 1).
        let mask = [false, false, true, false, false, true, false, false];
        let same = FlowField::uniform(4, 2, 0.0, 0.05, (0.0, 0.0), 1.0);
        let m = oracle_motion(&mask, &intr, &same);
        assert_eq!(m, vec![0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0]);
        let mut with = same.clone();
        with.moving = m;
        assert!(with.check().is_ok(), "a valid motion channel");
        // A flow of half the size takes the nearest rendered pixel: columns 0 and 2 of row 0.
        let half = FlowField::uniform(2, 1, 0.0, 0.05, (0.0, 0.0), 1.0);
        assert_eq!(oracle_motion(&mask, &intr, &half), vec![0.0, 1.0]);
    }

    #[test]
    fn the_detector_given_the_true_flow_works_as_on_the_true_flow() {
        let mut cfg = Config::default_config();
        let oracle = cfg.for_flow(FlowKind::Oracle).detector;
        assert!(oracle.min_looming_per_s > 0.0, "the oracle's detector has the looming cue");
        assert_eq!(pilot_config(&cfg, FlowKind::Onnx).detector.min_looming_per_s, 0.0);
        cfg.sim.oracle_for = vec![crate::config::PerceptionPart::Detector];
        assert_eq!(pilot_config(&cfg, FlowKind::Onnx).detector, oracle);
        // Only the detector's keys: the rest stay the estimator's.
        cfg.sim.oracle_for = vec![crate::config::PerceptionPart::FreeSpace];
        assert_eq!(pilot_config(&cfg, FlowKind::Onnx).detector.min_looming_per_s, 0.0);
        // The memory given the true flow takes the oracle's memory keys likewise.
        cfg.memory.onnx = Some(crate::config::MemoryOverride {
            clear_margin_m: Some(0.3),
            ..Default::default()
        });
        assert_eq!(pilot_config(&cfg, FlowKind::Onnx).memory.clear_margin_m, 0.3);
        cfg.sim.oracle_for = vec![crate::config::PerceptionPart::Memory];
        assert_eq!(pilot_config(&cfg, FlowKind::Onnx).memory, cfg.for_flow(FlowKind::Oracle).memory);
        assert_eq!(pilot_config(&cfg, FlowKind::Onnx).memory.clear_margin_m, 0.0);
    }

    #[test]
    fn debug_logging_with_the_true_flow_flies_as_without_it() {
        // The true flow renders no images: the debug log's photometric statistics must do
        // without them, not index an empty image.
        let mut cfg = Config::default_config();
        cfg.sim.time_limit_s = 2.0;
        let s = Scenario::generate(0);
        let method = Method::MinNav {
            flow: FlowKind::Oracle,
            explore: true,
        };
        let plain = run(&s, &cfg, method, None);
        let subscriber = tracing_subscriber::fmt()
            .with_max_level(tracing::Level::DEBUG)
            .with_writer(std::io::sink)
            .finish();
        let logged = tracing::subscriber::with_default(subscriber, || run(&s, &cfg, method, None));
        assert!(plain.frames > 20, "{plain:?}");
        assert_eq!((logged.frames, logged.time_s), (plain.frames, plain.time_s));
    }

    #[test]
    fn free_space_over_a_longer_baseline_uses_flow_across_that_many_frames() {
        // The threshold is the flow a point at clear_distance_m makes over the interval the
        // flow spans: five frames' worth of the exploratory move, not one.
        let max = |v: Vec<f64>| v.into_iter().fold(0.0, f64::max);
        let (one, five) = (max(thresholds(1, 2.0)), max(thresholds(5, 2.0)));
        assert!(one > 0.0 && five > 3.0 * one, "one frame {one} px, five frames {five} px");
    }

    #[test]
    fn with_perception_downsample_perception_reads_the_flow_at_its_own_size() {
        // Seed 0's first second, true flow, rendered at (w, h) and perceived at 1/k of it:
        // the largest free-space threshold (pixels of perception's image) and the flow sizes
        // the frame hook saw.
        let flown = |w: usize, h: usize, k: usize| {
            let mut cfg = Config::default_config();
            cfg.sim.time_limit_s = 1.0;
            (cfg.sim.render_width_px, cfg.sim.render_height_px, cfg.sim.perception_downsample) = (w, h, k);
            cfg.sim.oracle = None;
            cfg.validate().expect("valid");
            let (mut threshold, mut sizes) = (0.0f64, std::collections::BTreeSet::new());
            let mut hook = |_: &Frame, flow: Option<&FlowField>, free: Option<&FreeSpace>, _: Option<&Threat>| {
                threshold = threshold.max(free.map_or(0.0, |f| f.threshold_px));
                sizes.extend(flow.map(|f| (f.width, f.height)));
            };
            let method = Method::MinNav {
                flow: FlowKind::Oracle,
                explore: true,
            };
            let r = run(&Scenario::generate(0), &cfg, method, Some(&mut hook));
            assert!(r.frames > 10, "{r:?}");
            (threshold, sizes)
        };
        let (big, big_sizes) = flown(320, 240, 1);
        let (halved, halved_sizes) = flown(320, 240, 2);
        let (rendered_small, _) = flown(160, 120, 1);
        assert_eq!(big_sizes, [(320, 240)].into(), "the hook sees the render size");
        assert_eq!(halved_sizes, big_sizes, "... with the key too");
        // A point at clear_distance_m moves half as many pixels in an image of half the size.
        assert!(
            big > 0.0 && (halved / big - 0.5).abs() < 0.05,
            "{big} px at 320x240, {halved} px perceived at 160x120"
        );
        assert!(
            (halved / rendered_small - 1.0).abs() < 0.05,
            "{halved} px against {rendered_small} px rendered at 160x120"
        );
    }
}
