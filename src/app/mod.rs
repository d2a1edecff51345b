//! The real-time driver of `minnav fly` and `minnav sitl` (tokio):
//!
//! ```text
//! camera thread ──Latest<Captured> (newest only)──▶ inference thread (flow; free space's from further back)
//!      ──mpsc(1)──▶ control task: Pilot (detector on every field, navigator, dodge,
//!                   supervisor + geofence) → Guard → VehicleLink (MAVLink reader thread / writer)
//! ```
//! Inference runs on its own std thread, never on the async workers. The control task wakes on
//! every flow field (the dodge path is flow → detector → supervisor → link, at once) and on a
//! `fly.control_rate_hz` tick, so setpoints repeat well inside GUID_TIMEOUT even when the camera
//! stalls (then the guard sends hover, then LAND). SIGINT / SIGTERM: hover, then release.

pub mod bench;
pub mod camera;
pub mod latest;
pub mod sitl;

use crate::config::Config;
use crate::control::pilot::{Beside, Pilot};
use crate::control::setpoint::Setpoint;
use crate::control::{Geofence, Goal, VehicleState};
use crate::flow::FlowKind;
use crate::flow::{FlowEstimator, FlowField, FramePair, Gray};
use crate::geometry::{camera_angular_velocity, Intrinsics};
use crate::link::safety::{Action, Guard};
use crate::link::{LinkState, VehicleLink};
use crate::perception::EgoMotion;
use crate::record::flow_input::FlowInput;
use crate::record::replay::{PerceptRecord, PilotSetup};
use crate::record::writer::{ImageFormat, RecordHandle, RecordOptions, RecordStats, Recorder};
use crate::record::Topic;
use crate::sim::render::{true_flow, Frame};
use crate::sim::runner::Method;
use anyhow::Result;
use latest::Latest;
use nalgebra::Point3;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// One camera frame, grayscale, with the telemetry at its capture.
pub struct Captured {
    pub seq: u64,
    /// Companion clock, seconds.
    pub t: f64,
    pub width: usize,
    pub height: usize,
    pub gray: Vec<u8>,
    pub state: Option<VehicleState>,
    /// The rendered frame (sitl only): what the oracle's exact flow needs.
    pub sim: Option<Frame>,
}

/// The flow for one frame (against the previous one).
pub struct FlowOut {
    pub seq: u64,
    pub t_capture: f64,
    pub flow: Result<FlowField, String>,
    pub ego: Option<EgoMotion>,
    /// Free space's flow from `free_space.baseline_frames` frames back, with the camera's
    /// motion over that span (none with a baseline of 1, and until there is such a frame).
    pub long: Option<(FlowField, EgoMotion)>,
    pub inference_s: f64,
}

/// Camera motion between two frames from their telemetry.
pub fn ego_between(a: &VehicleState, b: &VehicleState, dt: f64) -> EgoMotion {
    let (pa, pb) = (a.pose(), b.pose());
    let v = (a.velocity_ned_m_s + b.velocity_ned_m_s) / 2.0;
    EgoMotion {
        velocity_cam_m_s: pa.rot_world_from_camera().inverse() * v,
        omega_cam_rad_s: camera_angular_velocity(&pa, &pb, dt),
    }
}

/// How the inference thread turns frames into flow.
#[derive(Clone, Copy, Debug)]
pub struct InferenceOptions {
    /// The flow is averaged over blocks this many pixels a side (`fly.perception_downsample`).
    pub downsample: usize,
    /// Free space's flow comes from the frame this many back (`free_space.baseline_frames`,
    /// of the flow source flown); 1: none beside the consecutive frames' flow.
    pub baseline_frames: usize,
}

impl InferenceOptions {
    /// Flow at the frames' size, consecutive frames only.
    pub const PLAIN: InferenceOptions = InferenceOptions {
        downsample: 1,
        baseline_frames: 1,
    };

    /// Flow from `flow` averaged over `downsample` blocks, with the free-space baseline `cfg`
    /// sets for that flow source.
    pub fn for_flow(cfg: &Config, flow: FlowKind, downsample: usize) -> Self {
        Self {
            downsample,
            baseline_frames: cfg.for_flow(flow).free_space.baseline_frames as usize,
        }
    }
}

/// The flow from frame `a` to frame `b`, checked and averaged over `downsample` blocks.
fn flow_between(est: &mut dyn FlowEstimator, a: &Captured, b: &Captured, downsample: usize) -> Result<FlowField, String> {
    if a.width != b.width || a.height != b.height || b.t <= a.t {
        return Err("frame size changed or time went backwards".to_string());
    }
    let truth = match (&a.sim, &b.sim) {
        (Some(x), Some(y)) => Some(true_flow(x, y)),
        _ => None,
    };
    let pair = FramePair {
        prev: Gray {
            width: a.width,
            height: a.height,
            data: &a.gray,
        },
        next: Gray {
            width: b.width,
            height: b.height,
            data: &b.gray,
        },
        t_prev: a.t,
        t_next: b.t,
        truth: truth.as_ref(),
    };
    est.estimate(&pair)
        .map_err(|e| e.to_string())
        .and_then(|f| f.check().map(|_| f).map_err(|e| e.to_string()))
        .map(|f| crate::flow::downsample(&f, downsample))
}

/// The camera's motion from `a` to `b`, where both have telemetry.
fn ego_of(a: &Captured, b: &Captured) -> Option<EgoMotion> {
    match (&a.state, &b.state) {
        (Some(x), Some(y)) => Some(ego_between(x, y, b.t - a.t)),
        _ => None,
    }
}

/// Flow on every newest frame until `frames` closes; results go to `out` (capacity 1: while
/// control is busy the camera slot keeps only the newest frame). With
/// `opts.baseline_frames` = n > 1, also the flow from the frame n back (of those this thread
/// got: frames the slot dropped do not count) for free space, once there is one and the
/// frame's own flow is valid; where that second estimate fails, free space reads the frame's
/// own flow.
pub fn spawn_inference(
    mut est: Box<dyn FlowEstimator>,
    opts: InferenceOptions,
    frames: Arc<Latest<Captured>>,
    out: tokio::sync::mpsc::Sender<FlowOut>,
) -> std::thread::JoinHandle<()> {
    let baseline = opts.baseline_frames.max(1);
    std::thread::Builder::new()
        .name("inference".into())
        .spawn(move || {
            // The last frames, newest at the back: the previous one, back to `baseline` ago.
            let mut history: std::collections::VecDeque<Captured> = std::collections::VecDeque::new();
            while let Some(next) = frames.take_blocking() {
                let t0 = Instant::now();
                let Some(p) = history.back() else {
                    history.push_back(next);
                    continue;
                };
                let flow = flow_between(est.as_mut(), p, &next, opts.downsample);
                let ego = ego_of(p, &next);
                let long = history
                    .front()
                    .filter(|_| baseline > 1 && history.len() == baseline && flow.is_ok())
                    .and_then(|far| {
                        let f = flow_between(est.as_mut(), far, &next, opts.downsample);
                        if let Err(e) = &f {
                            tracing::debug!(t = next.t, "no long-baseline flow: {e}");
                        }
                        Some((f.ok()?, ego_of(far, &next)?))
                    });
                let msg = FlowOut {
                    seq: next.seq,
                    t_capture: next.t,
                    flow,
                    ego,
                    long,
                    inference_s: t0.elapsed().as_secs_f64(),
                };
                history.push_back(next);
                while history.len() > baseline {
                    history.pop_front();
                }
                if out.blocking_send(msg).is_err() {
                    return;
                }
            }
        })
        .expect("spawning the inference thread")
}

/// Goal and geofence, chosen when control starts, from the vehicle's state then.
pub type Anchor = Box<dyn FnMut(&VehicleState) -> (Goal, Geofence) + Send>;

/// `fly`: the goal lies `goal_distance_m` along the heading at control start; the fence is a
/// box `geofence_radius_m` around that point, between the configured altitudes.
pub fn anchor_along_heading(cfg: &Config) -> Anchor {
    let f = cfg.fly.clone();
    Box::new(move |s: &VehicleState| {
        let p = s.position_ned_m;
        let goal = Goal {
            start: p,
            heading_rad: s.yaw(),
            distance_m: f.goal_distance_m,
        };
        let r = f.geofence_radius_m;
        let fence = Geofence {
            min: Point3::new(p.x - r, p.y - r, -f.geofence_max_altitude_m),
            max: Point3::new(p.x + r, p.y + r, -f.geofence_min_altitude_m),
        };
        (goal, fence)
    })
}

/// Latency of one percept: capture to setpoint written.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct LatencySample {
    pub capture_to_written_s: f64,
    pub inference_s: f64,
}

/// Recording from the control step: the handle, the flow estimator (for the replay setup)
/// and the last vehicle state recorded.
struct ControlRecording {
    rec: RecordHandle,
    flow: FlowKind,
    last_state: Option<VehicleState>,
}

/// The control step without I/O: pilot, guard and their timing.
pub struct Controller {
    cfg: Config,
    intrinsics: Intrinsics,
    anchor: Anchor,
    pilot: Option<Pilot>,
    goal: Option<Goal>,
    pub guard: Guard,
    pub dodges: u32,
    rec: Option<ControlRecording>,
}

impl Controller {
    pub fn new(cfg: &Config, intrinsics: Intrinsics, anchor: Anchor, now: f64) -> Self {
        Self {
            cfg: cfg.clone(),
            intrinsics,
            anchor,
            pilot: None,
            goal: None,
            guard: Guard::new(cfg.fly.clone(), now),
            dodges: 0,
            rec: None,
        }
    }

    /// Record every call into the core (in the order [`crate::record::replay`] feeds them
    /// back), the vehicle state before each, and the pilot's setup when control starts.
    /// `flow`: the estimator the flow comes from.
    pub fn record_to(&mut self, rec: RecordHandle, flow: FlowKind) {
        self.rec = Some(ControlRecording {
            rec,
            flow,
            last_state: None,
        });
    }

    pub fn recorder(&self) -> Option<&RecordHandle> {
        self.rec.as_ref().map(|r| &r.rec)
    }

    /// Records `state` unless it is the one recorded last.
    fn record_state(&mut self, state: Option<&VehicleState>) {
        if let (Some(r), Some(s)) = (self.rec.as_mut(), state) {
            if r.last_state.as_ref() != Some(s) {
                r.rec.vehicle_state(s);
                r.last_state = Some(*s);
            }
        }
    }

    pub fn goal(&self) -> Option<&Goal> {
        self.goal.as_ref()
    }

    pub fn pilot(&self) -> Option<&Pilot> {
        self.pilot.as_ref()
    }

    /// A frame was captured at `t`.
    pub fn on_frame(&mut self, t: f64) {
        self.guard.on_frame(t);
    }

    /// Perception on one flow field (the detector runs on every one). Returns true when it
    /// started a dodge.
    pub fn on_flow(&mut self, now: f64, f: &FlowOut, state: Option<&VehicleState>) -> bool {
        self.record_state(state);
        let (Ok(flow), Some(ego)) = (&f.flow, f.ego) else {
            if let Err(e) = &f.flow {
                tracing::debug!(now, "invalid flow: {e}");
            }
            self.guard.on_flow(now, false);
            if let Some(p) = self.pilot.as_mut() {
                if let Some(r) = &self.rec {
                    let error = f.flow.as_ref().err().map_or("no telemetry for the ego-motion", |e| e.as_str());
                    r.rec
                        .json(Topic::FlowFailed, now, &serde_json::json!({"t": f.t_capture, "error": error}));
                }
                p.flow_failed();
            }
            return false;
        };
        self.guard.on_flow(now, true);
        let (Some(p), Some(s)) = (self.pilot.as_mut(), state) else {
            return false;
        };
        if let Some(r) = &self.rec {
            let input = |flow: &FlowField, ego: EgoMotion| FlowInput {
                flow: flow.clone(),
                intrinsics: self.intrinsics,
                ego,
            };
            r.rec
                .perception_inputs(input(flow, ego), f.long.as_ref().map(|(lf, le)| input(lf, *le)));
        }
        let beside = Beside {
            long: f.long.as_ref().map(|(lf, le)| (lf, le)),
            images: None,
        };
        let percept = p.perceive_with(flow, beside, &self.intrinsics, &ego);
        if let Some(r) = &self.rec {
            r.rec.annotations(flow.t, percept.free.as_ref(), percept.threat.as_ref());
            r.rec.json(
                Topic::Percept,
                now,
                &PerceptRecord {
                    now,
                    percept: percept.clone(),
                },
            );
        }
        let dodged = p.on_percept(now, &percept, s);
        self.dodges += dodged as u32;
        dodged
    }

    /// The action for this step.
    pub fn decide(&mut self, now: f64, in_control: bool, state: Option<&VehicleState>) -> Action {
        self.record_state(state);
        if in_control && self.pilot.is_none() {
            if let Some(s) = state {
                let (goal, fence) = (self.anchor)(s);
                tracing::info!(now, ?goal, ?fence, "control starts");
                const EXPLORE: bool = true;
                self.pilot = Some(Pilot::minnav(&self.cfg, goal, fence, EXPLORE, now));
                self.goal = Some(goal);
                if let Some(r) = &self.rec {
                    let setup = PilotSetup {
                        method: Method::MinNav {
                            flow: r.flow,
                            explore: EXPLORE,
                        },
                        goal,
                        fence,
                        t0: now,
                    };
                    r.rec.metadata("pilot", setup.to_metadata());
                }
            }
        }
        let (decision, reached) = match (self.pilot.as_mut(), state) {
            (Some(p), Some(s)) => {
                let d = p.step(now, s);
                if let Some(r) = &self.rec {
                    r.rec.decision(now, &d, p);
                }
                (d.setpoint, self.goal.as_ref().is_some_and(|g| g.reached(&s.position_ned_m)))
            }
            _ => (Setpoint::hover(now), false),
        };
        self.guard.step(now, in_control, reached, decision)
    }
}

/// `--record` of `fly` and `sitl`.
#[derive(Clone, Debug)]
pub struct RecordTo {
    pub path: PathBuf,
    pub image_format: ImageFormat,
    /// The `minnav` metadata record (see [`crate::record::flight_metadata`]).
    pub metadata: BTreeMap<String, String>,
}

impl RecordTo {
    /// Starts the recorder. Real time: a camera frame over the queue's bound is dropped and
    /// counted; the control path never waits for the writer.
    fn start(&self) -> Result<Recorder> {
        let opts = RecordOptions {
            image_format: self.image_format,
            wait_when_full: false,
            ..RecordOptions::default()
        };
        Ok(Recorder::create(&self.path, opts, self.metadata.clone())?)
    }
}

/// Closes the recording and adds what it wrote to the summary.
fn finish_recording(recorder: Option<Recorder>, to: Option<&RecordTo>, summary: &mut Summary) -> Result<()> {
    if let (Some(r), Some(to)) = (recorder, to) {
        summary.recording = Some((to.path.clone(), r.finish()?));
    }
    Ok(())
}

/// How a run ended.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Summary {
    pub end: String,
    pub link_state: LinkState,
    pub setpoints_sent: u64,
    pub dodges: u32,
    pub frames_dropped: u64,
    pub latency: Vec<LatencySample>,
    /// With `--record`: the file and what was written to it.
    pub recording: Option<(PathBuf, RecordStats)>,
}

impl Summary {
    /// Mean and 95th percentile (ms) of capture -> written and of inference.
    pub fn latency_ms(&self) -> Option<[f64; 4]> {
        if self.latency.is_empty() {
            return None;
        }
        let stat = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            let mean = v.iter().sum::<f64>() / v.len() as f64;
            (mean * 1e3, v[(v.len() * 95 / 100).min(v.len() - 1)] * 1e3)
        };
        let (a, b) = stat(self.latency.iter().map(|l| l.capture_to_written_s).collect());
        let (c, d) = stat(self.latency.iter().map(|l| l.inference_s).collect());
        Some([a, b, c, d])
    }
}

/// Something outside the loop that can end it (the sitl monitor, a time limit): returns why.
pub type StopCheck<'a> = dyn FnMut(f64, Option<&VehicleState>) -> Option<String> + Send + 'a;

/// The control task. Ends after the guard releases the vehicle (shutdown signal or `stop`).
pub async fn drive(
    link: &mut dyn VehicleLink,
    ctl: &mut Controller,
    flows: &mut tokio::sync::mpsc::Receiver<FlowOut>,
    frames: &Latest<Captured>,
    telemetry: &Mutex<Option<VehicleState>>,
    epoch: Instant,
    stop: &mut StopCheck<'_>,
) -> Result<Summary> {
    use tokio::signal::unix::{signal, SignalKind};
    let mut sigint = signal(SignalKind::interrupt())?;
    let mut sigterm = signal(SignalKind::terminate())?;
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / ctl.cfg.fly.control_rate_hz));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut latency = Vec::new();
    let mut end = String::from("released");
    let mut stopping = false;
    loop {
        let mut fresh: Option<(f64, f64)> = None;
        let mut signalled = None;
        tokio::select! {
            f = flows.recv() => match f {
                Some(f) => {
                    let now = epoch.elapsed().as_secs_f64();
                    link.poll(now)?;
                    let st = link.vehicle_state();
                    ctl.on_flow(now, &f, st.as_ref());
                    fresh = Some((f.t_capture, f.inference_s));
                }
                None => tokio::time::sleep(Duration::from_millis(5)).await,
            },
            _ = tick.tick() => {}
            _ = sigint.recv() => signalled = Some("SIGINT"),
            _ = sigterm.recv() => signalled = Some("SIGTERM"),
        }
        let now = epoch.elapsed().as_secs_f64();
        link.poll(now)?;
        let state = link.vehicle_state();
        *telemetry.lock().unwrap_or_else(|e| e.into_inner()) = state;
        if let Some(t) = frames.last_put_t() {
            ctl.on_frame(t);
        }
        if let Some(sig) = signalled {
            tracing::info!(now, "{sig}: hover, then release");
            end = sig.to_string();
            ctl.guard.shutdown(now);
        }
        if !stopping {
            if let Some(why) = stop(now, state.as_ref()) {
                stopping = true;
                end = why;
                ctl.guard.shutdown(now);
            }
        }
        let status = link.status();
        if matches!(status.state, LinkState::Released) {
            break;
        }
        let written = match ctl.decide(now, status.state.in_control(), state.as_ref()) {
            Action::Send(sp) => send_setpoint(link, ctl.recorder(), now, &sp)?,
            Action::Hover(r) => {
                tracing::debug!(now, %r, "hover");
                send_setpoint(link, ctl.recorder(), now, &Setpoint::hover(now))?
            }
            Action::Land(r) => {
                if status.state != LinkState::Landing {
                    tracing::warn!(now, %r, "LAND");
                }
                link.land(now)?;
                false
            }
            Action::Release(r) => {
                link.release(now, &r.to_string())?;
                break;
            }
            Action::Silent => false,
        };
        if let (true, Some((t_capture, inference_s))) = (written, fresh) {
            latency.push(LatencySample {
                capture_to_written_s: epoch.elapsed().as_secs_f64() - t_capture,
                inference_s,
            });
        }
    }
    let status = link.status();
    Ok(Summary {
        end,
        link_state: status.state,
        setpoints_sent: status.setpoints_sent,
        dodges: ctl.dodges,
        frames_dropped: frames.dropped(),
        latency,
        recording: None,
    })
}

/// Sends `sp`; records it when the link wrote it.
fn send_setpoint(link: &mut dyn VehicleLink, rec: Option<&RecordHandle>, now: f64, sp: &Setpoint) -> Result<bool> {
    let written = link.send_setpoint(now, sp)?;
    if let (true, Some(rec)) = (written, rec) {
        rec.setpoint(now, sp);
    }
    Ok(written)
}

/// Print the run's summary lines.
pub fn report(s: &Summary) {
    println!("end: {} (link {:?})", s.end, s.link_state);
    println!(
        "setpoints sent: {}, dodges: {}, frames dropped: {}",
        s.setpoints_sent, s.dodges, s.frames_dropped
    );
    if let Some([a, b, c, d]) = s.latency_ms() {
        println!("latency capture->setpoint written: mean {a:.1} ms, p95 {b:.1} ms; inference mean {c:.1} ms, p95 {d:.1} ms; overhead beyond inference (mean) {:.1} ms", a - c);
    }
    if let Some((path, st)) = &s.recording {
        println!("{}", st.describe(path));
    }
}

/// Options of `minnav fly`.
pub struct FlyOptions {
    pub arm_and_takeoff: bool,
    pub loop_video: bool,
    pub record: Option<RecordTo>,
}

/// `minnav fly`: camera, flow, core, guard and the MAVLink link, until released.
pub fn fly(cfg: &Config, opts: FlyOptions) -> Result<Summary> {
    use anyhow::Context;
    let epoch = Instant::now();
    let source = camera::CameraSource::parse(&cfg.fly.camera_source);
    let cap = source
        .open()
        .with_context(|| format!("fly.camera_source = {:?}", cfg.fly.camera_source))?;
    let est = crate::flow::build(cfg.fly.flow, &cfg.flow).context("building the flow estimator")?;
    cfg.simulator_only_keys().map_err(anyhow::Error::msg)?;
    if cfg.fly.flow == crate::flow::FlowKind::Oracle {
        anyhow::bail!("fly.flow = \"oracle\" needs the simulator's ground truth; use \"dis\" on a real camera (or minnav sitl)");
    }
    let recorder = opts.record.as_ref().map(RecordTo::start).transpose()?;
    let rec = recorder.as_ref().map(|r| r.handle());
    let mut link = crate::link::mavlink::MavlinkLink::open_patiently(&cfg.link, opts.arm_and_takeoff, epoch, 30.0, rec.clone())?;
    let telemetry = Arc::new(Mutex::new(None));
    let frames = Arc::new(Latest::new());
    let (tx, mut rx) = tokio::sync::mpsc::channel(1);
    let cam = camera::spawn(
        source,
        cap,
        camera::CaptureOptions {
            width: cfg.camera.width_px,
            height: cfg.camera.height_px,
            rate_hz: cfg.camera.rate_hz,
            loop_file: opts.loop_video,
        },
        epoch,
        telemetry.clone(),
        frames.clone(),
        rec.clone(),
    );
    let k = cfg.fly.perception_downsample;
    let inf = spawn_inference(est, InferenceOptions::for_flow(cfg, cfg.fly.flow, k), frames.clone(), tx);
    let intr = Intrinsics::from_hfov(cfg.camera.width_px / k, cfg.camera.height_px / k, cfg.camera.hfov_deg);
    let mut ctl = Controller::new(
        &cfg.for_flow(cfg.fly.flow),
        intr,
        anchor_along_heading(cfg),
        epoch.elapsed().as_secs_f64(),
    );
    if let Some(rec) = rec {
        ctl.record_to(rec, cfg.fly.flow);
    }
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
    let summary = rt.block_on(drive(&mut link, &mut ctl, &mut rx, &frames, &telemetry, epoch, &mut |_, _| None));
    frames.close();
    drop(rx);
    let _ = cam.join();
    let _ = inf.join();
    let mut summary = summary?;
    finish_recording(recorder, opts.record.as_ref(), &mut summary)?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A uniform grey 32x24 frame with telemetry.
    fn blank_frame(seq: u64, t: f64, state: VehicleState) -> Captured {
        Captured {
            seq,
            t,
            width: 32,
            height: 24,
            gray: vec![128; 32 * 24],
            state: Some(state),
            sim: None,
        }
    }

    /// An estimator whose flow across the image is the function of the pair's time span.
    struct SpanFlow(fn(f64) -> f32);

    /// Flow that is NaN.
    const NAN_FLOW: SpanFlow = SpanFlow(|_| f32::NAN);
    /// Flow of 1 px per second of the pair's span.
    const ONE_PX_PER_S: SpanFlow = SpanFlow(|dt| dt as f32);

    impl FlowEstimator for SpanFlow {
        fn name(&self) -> &'static str {
            "span"
        }
        fn needs_images(&self) -> bool {
            true
        }
        fn estimate(&mut self, pair: &FramePair) -> Result<FlowField, crate::flow::FlowError> {
            let n = pair.next.width * pair.next.height;
            let dt = pair.t_next - pair.t_prev;
            Ok(FlowField {
                width: pair.next.width,
                height: pair.next.height,
                t: pair.t_next,
                dt_s: dt,
                u: vec![(self.0)(dt); n],
                v: vec![0.0; n],
                sigma_u: vec![0.1; n],
                sigma_v: vec![0.1; n],
                moving: Vec::new(),
            })
        }
    }

    #[test]
    fn with_a_baseline_of_three_frames_the_inference_thread_adds_the_flow_from_three_frames_back() {
        let frames = Arc::new(Latest::new());
        let (tx, mut rx) = tokio::sync::mpsc::channel(1);
        let opts = InferenceOptions {
            downsample: 2,
            baseline_frames: 3,
        };
        let h = spawn_inference(Box::new(ONE_PX_PER_S), opts, frames.clone(), tx);
        let state = |t: f64| VehicleState {
            t,
            position_ned_m: Point3::new(0.0, 0.5 * t, -1.2),
            velocity_ned_m_s: nalgebra::Vector3::new(0.0, 0.5, 0.0),
            attitude: nalgebra::UnitQuaternion::identity(),
        };
        let frame = |seq: u64, t: f64| blank_frame(seq, t, state(t));
        let mut outs = Vec::new();
        frames.put(0.0, frame(0, 0.0));
        // Each frame is put once the thread has taken the last (its result came back; the
        // first has none, so it gets time).
        std::thread::sleep(Duration::from_millis(100));
        for seq in 1..5u64 {
            let t = 0.05 * seq as f64;
            frames.put(t, frame(seq, t));
            outs.push(rx.blocking_recv().expect("a flow result"));
        }
        frames.close();
        h.join().unwrap();
        for (i, out) in outs.iter().enumerate() {
            let flow = out.flow.as_ref().expect("valid flow");
            assert_eq!((flow.width, flow.height), (16, 12), "averaged over 2 x 2 blocks");
            assert!((flow.dt_s - 0.05).abs() < 1e-9, "the consecutive frames' flow");
            match (i, &out.long) {
                // Frames 1 and 2 have no frame three back.
                (0 | 1, None) => {}
                (_, Some((long, ego))) => {
                    assert_eq!((long.width, long.height), (16, 12));
                    assert!((long.dt_s - 0.15).abs() < 1e-9, "{}: from three frames back", long.dt_s);
                    assert!((long.u[0] - 0.15 / 2.0).abs() < 1e-6, "{}: in the small image's pixels", long.u[0]);
                    assert!((long.t - flow.t).abs() < 1e-12, "at the frame's own time");
                    assert!((ego.velocity_cam_m_s.norm() - 0.5).abs() < 1e-9);
                }
                (i, long) => panic!("frame {}: long flow {:?}", i + 1, long.as_ref().map(|l| l.0.dt_s)),
            }
        }
    }

    #[test]
    fn nan_flow_never_reaches_the_pilot_and_ends_in_hover_then_land() {
        let frames = Arc::new(Latest::new());
        let (tx, mut rx) = tokio::sync::mpsc::channel(1);
        let h = spawn_inference(Box::new(NAN_FLOW), InferenceOptions::PLAIN, frames.clone(), tx);
        let state = VehicleState {
            t: 0.0,
            position_ned_m: Point3::new(0.0, 0.0, -1.2),
            velocity_ned_m_s: nalgebra::Vector3::zeros(),
            attitude: nalgebra::UnitQuaternion::identity(),
        };
        let frame = |seq: u64, t: f64| blank_frame(seq, t, state);
        frames.put(0.0, frame(1, 0.0));
        std::thread::sleep(Duration::from_millis(50));
        frames.put(0.05, frame(2, 0.05));
        let out = rx.blocking_recv().expect("a flow result");
        assert!(out.flow.is_err(), "NaN flow is reported as invalid");
        frames.close();
        h.join().unwrap();

        let cfg = Config::default_config();
        let intr = Intrinsics::from_hfov(32, 24, cfg.camera.hfov_deg);
        let mut ctl = Controller::new(&cfg, intr, anchor_along_heading(&cfg), 0.0);
        let mut t = 0.0;
        let (mut hovered, mut landed) = (None, None);
        while t < cfg.fly.percept_timeout_s + cfg.fly.land_after_s + 1.0 {
            ctl.on_frame(t);
            ctl.on_flow(t, &out, Some(&state));
            match ctl.decide(t, true, Some(&state)) {
                Action::Hover(_) => {
                    hovered.get_or_insert(t);
                }
                Action::Land(_) => {
                    landed.get_or_insert(t);
                }
                Action::Send(sp) => assert!(
                    t <= cfg.fly.percept_timeout_s + 1e-9,
                    "navigator setpoint {sp:?} at {t} with only NaN flow"
                ),
                other => panic!("{other:?}"),
            }
            t += 0.05;
        }
        assert!(hovered.is_some() && landed.is_some(), "hover then LAND: {hovered:?} {landed:?}");
    }
}
