//! Replay: a recording's perception inputs, percept arrivals and vehicle states go through the
//! same core ([`Pilot`]) in recorded time and in recorded order, as fast as the machine runs;
//! every decision is compared with the recorded one.
//!
//! What is fed back is what the core consumed, bit for bit: the flow field with uncertainty,
//! the intrinsics and ego-motion of each frame (`/perception/input`, binary), the times the
//! percepts arrived (`/perception/percept`) and the vehicle state of every control step
//! (`/vehicle/state`, JSON with round-trip exact floats). The flow estimator is not run again:
//! the simulator's oracle needs ground truth that no recording has, and a frame-only replay
//! would test the estimator rather than the navigation. With the same config, the replayed
//! decisions are identical to the recorded ones; with another config (`--config`), the first
//! decision that differs is reported.
//!
//! Replay is open loop: the vehicle states are the recorded ones, so after a difference the
//! replayed decisions no longer steer anything.
//!
//! # Known limitations (intentional)
//! - The depth baseline cannot be replayed: it plans on rendered metric depth, which is not
//!   recorded.

use super::flow_input::{self, FlowInput};
use super::reader::{MessageView, ReadError, Recording, Truncation};
use super::writer::RecordHandle;
use super::Topic;
use crate::config::Config;
use crate::control::navigator::Phase;
use crate::control::pilot::{Beside, Percept, Pilot};
use crate::control::supervisor::Decision;
use crate::control::{Geofence, Goal, VehicleState};
use crate::sim::runner::Method;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, VecDeque};
use std::ops::ControlFlow;

/// What a `/control/decision` message holds: the step's `now` (exact) and the decision.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DecisionRecord {
    pub now: f64,
    pub decision: Decision,
}

/// A percept as it arrived at the control loop (`/perception/percept`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PerceptRecord {
    pub now: f64,
    pub percept: Percept,
}

/// `/control/navigator`: the navigator's state after a step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NavigatorRecord {
    pub now: f64,
    pub phase: Option<Phase>,
    pub phase_name: Option<String>,
    pub iterations: u32,
    pub dodges: u32,
}

/// How the core was built for the flight: the `pilot` metadata record.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PilotSetup {
    pub method: Method,
    pub goal: Goal,
    pub fence: Geofence,
    /// `now` the pilot was created at.
    pub t0: f64,
}

impl PilotSetup {
    pub fn to_metadata(&self) -> BTreeMap<String, String> {
        let json = serde_json::to_string(self).unwrap_or_default();
        BTreeMap::from([("setup".to_string(), json)])
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Read(#[from] ReadError),
    #[error("{path} has no `pilot` metadata record: it was not recorded by `minnav sim`, `sitl` or `fly` with --record, control never started in it, or it was cut off before. Fix: record the flight again with this version")]
    NoSetup { path: String },
    #[error("{path}: the `pilot` metadata record is not valid: {message}")]
    BadSetup { path: String, message: String },
    #[error("{path} cannot be replayed with this config: {message}")]
    BadConfig { path: String, message: String },
    #[error(
        "{path} records the depth baseline, which plans on rendered metric depth that is not recorded: only MinNav flights can be replayed"
    )]
    DepthBaseline { path: String },
    #[error("{path}: the {topic} message at byte offset {offset} (t = {t:.3} s) cannot be read: {what}")]
    BadMessage {
        path: String,
        topic: String,
        offset: u64,
        t: f64,
        what: String,
    },
    #[error("{path}: the decision at byte offset {offset} (t = {t:.3} s) comes before any vehicle state: the recording is not in the order the core was called")]
    NoState { path: String, offset: u64, t: f64 },
}

/// The first place where the replay does not match the recording.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Difference {
    /// `/control/decision` or `/perception/percept`.
    pub topic: String,
    /// Which message of that topic, from 0.
    pub index: u64,
    pub t: f64,
    /// Byte offset of the record holding the recorded message.
    pub offset: u64,
    pub recorded: serde_json::Value,
    pub replayed: serde_json::Value,
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct ReplayReport {
    pub decisions: u64,
    pub decisions_differing: u64,
    pub percepts: u64,
    pub percepts_differing: u64,
    pub perception_inputs: u64,
    pub first_difference: Option<Difference>,
    /// Recorded time covered, seconds.
    pub recorded_s: f64,
    /// Where a cut-off recording ended.
    pub truncated: Option<Truncation>,
    /// The config replayed with is the one recorded.
    pub same_config: bool,
}

impl ReplayReport {
    pub fn identical(&self) -> bool {
        self.first_difference.is_none()
    }
}

/// Metadata records by name.
pub type Metadata = BTreeMap<String, BTreeMap<String, String>>;

/// Reads the `pilot` setup, with the metadata records read on the way.
pub fn setup(rec: &Recording) -> Result<(PilotSetup, Metadata), ReplayError> {
    // The simulator writes the pilot's setup before any message; `fly` and `sitl` when control
    // starts, after the takeoff's telemetry: then the whole file is read for it.
    let mut scan = rec.scan(|_| ControlFlow::Break(()))?;
    if !scan.metadata.contains_key("pilot") {
        scan = rec.scan(|_| ControlFlow::Continue(()))?;
    }
    let entry = scan
        .metadata
        .get("pilot")
        .and_then(|m| m.get("setup"))
        .ok_or_else(|| ReplayError::NoSetup { path: rec.path.clone() })?;
    let s: PilotSetup = serde_json::from_str(entry).map_err(|e| ReplayError::BadSetup {
        path: rec.path.clone(),
        message: e.to_string(),
    })?;
    Ok((s, scan.metadata))
}

/// Replays `rec` with `cfg`; with `out`, writes the replayed flight (recorded inputs, new
/// percepts and decisions) there.
pub fn replay(rec: &Recording, cfg: &Config, out: Option<&RecordHandle>) -> Result<ReplayReport, ReplayError> {
    let (setup, metadata) = setup(rec)?;
    let (flow, explore) = match setup.method {
        Method::MinNav { flow, explore } => (flow, explore),
        Method::DepthBaseline => return Err(ReplayError::DepthBaseline { path: rec.path.clone() }),
    };
    cfg.simulator_only_keys().map_err(|message| ReplayError::BadConfig {
        path: rec.path.clone(),
        message,
    })?;
    let recorded_config = metadata.get("minnav").and_then(|m| m.get("config"));
    let mut report = ReplayReport {
        same_config: recorded_config.is_some_and(|c| toml::from_str::<Config>(c).is_ok_and(|rc| rc == *cfg)),
        ..ReplayReport::default()
    };
    if let Some(out) = out {
        // `minnav` (config, command) is the caller's to write when it creates `out`.
        for (name, entries) in metadata.iter().filter(|(n, _)| n.as_str() != "minnav") {
            out.metadata(name, entries.clone());
        }
    }
    let mut pilot = Pilot::minnav(&cfg.for_flow(flow), setup.goal, setup.fence, explore, setup.t0);
    let mut state: Option<VehicleState> = None;
    let mut replayed: VecDeque<Percept> = VecDeque::new();
    let mut long: Option<FlowInput> = None;
    let mut error: Option<ReplayError> = None;
    let path = rec.path.clone();
    let mut last_t = 0.0f64;
    let scan = rec.scan(|m| {
        last_t = last_t.max(m.log_time_s());
        match step(m, &mut pilot, &mut state, &mut long, &mut replayed, &mut report, out, &path) {
            Ok(()) => ControlFlow::Continue(()),
            Err(e) => {
                error = Some(e);
                ControlFlow::Break(())
            }
        }
    })?;
    if let Some(e) = error {
        return Err(e);
    }
    report.recorded_s = last_t;
    report.truncated = scan.truncated;
    Ok(report)
}

fn bad(path: &str, m: &MessageView, what: impl std::fmt::Display) -> ReplayError {
    ReplayError::BadMessage {
        path: path.to_string(),
        topic: m.channel.topic.clone(),
        offset: m.offset,
        t: m.log_time_s(),
        what: what.to_string(),
    }
}

fn json<T: for<'de> Deserialize<'de>>(path: &str, m: &MessageView) -> Result<T, ReplayError> {
    serde_json::from_slice(m.data).map_err(|e| bad(path, m, e))
}

fn note_difference(
    report: &mut ReplayReport,
    topic: Topic,
    index: u64,
    t: f64,
    offset: u64,
    recorded: &impl Serialize,
    replayed: &impl Serialize,
) {
    if report.first_difference.is_none() {
        report.first_difference = Some(Difference {
            topic: topic.name().to_string(),
            index,
            t,
            offset,
            recorded: serde_json::to_value(recorded).unwrap_or_default(),
            replayed: serde_json::to_value(replayed).unwrap_or_default(),
        });
    }
}

/// One recorded message: feed the core, compare, pass through to `out`. `long`: the long
/// baseline's flow recorded for the frame whose input comes next.
#[allow(clippy::too_many_arguments)]
fn step(
    m: MessageView,
    pilot: &mut Pilot,
    state: &mut Option<VehicleState>,
    long: &mut Option<FlowInput>,
    replayed: &mut VecDeque<Percept>,
    report: &mut ReplayReport,
    out: Option<&RecordHandle>,
    path: &str,
) -> Result<(), ReplayError> {
    let Some(topic) = Topic::from_name(&m.channel.topic) else {
        return Ok(()); // another tool's channel: not ours to replay
    };
    let t = m.log_time_s();
    match topic {
        Topic::VehicleState => {
            let s: VehicleState = json(path, &m)?;
            if let Some(out) = out {
                out.vehicle_state(&s);
            }
            *state = Some(s);
        }
        Topic::LongPerceptionInput => {
            *long = Some(flow_input::decode(m.data).map_err(|e| bad(path, &m, e))?);
        }
        Topic::PerceptionInput => {
            let input = flow_input::decode(m.data).map_err(|e| bad(path, &m, e))?;
            report.perception_inputs += 1;
            // The long baseline's flow of this frame only (one left from a frame whose input
            // was cut off belongs to no other).
            let long = long.take().filter(|l| l.flow.t == input.flow.t);
            let beside = Beside {
                long: long.as_ref().map(|l| (&l.flow, &l.ego)),
                images: None,
            };
            let p = pilot.perceive_with(&input.flow, beside, &input.intrinsics, &input.ego);
            if let Some(out) = out {
                out.annotations(input.flow.t, p.free.as_ref(), p.threat.as_ref());
                out.perception_inputs(input, long);
            }
            replayed.push_back(p);
        }
        Topic::FlowFailed => {
            pilot.flow_failed();
            if let Some(out) = out {
                out.raw(topic, t, m.data);
            }
        }
        Topic::Percept => {
            let rec: PerceptRecord = json(path, &m)?;
            let s = state.ok_or(ReplayError::NoState {
                path: path.to_string(),
                offset: m.offset,
                t,
            })?;
            // A frame without flow (the first, or one the estimator failed on) arrives as an
            // empty percept; any other arrival is the oldest percept not yet delivered.
            let percept = if rec.percept == Percept::default() {
                Percept::default()
            } else {
                replayed.pop_front().unwrap_or_default()
            };
            // Near points are not recorded (the flow inputs give them again): compared without.
            let as_recorded = Percept {
                near: Default::default(),
                ..percept.clone()
            };
            if as_recorded != rec.percept {
                report.percepts_differing += 1;
                note_difference(report, topic, report.percepts, rec.now, m.offset, &rec.percept, &percept);
            }
            report.percepts += 1;
            pilot.on_percept(rec.now, &percept, &s);
            if let Some(out) = out {
                out.json(topic, rec.now, &PerceptRecord { now: rec.now, percept });
            }
        }
        Topic::Decision => {
            let rec: DecisionRecord = json(path, &m)?;
            let s = state.ok_or(ReplayError::NoState {
                path: path.to_string(),
                offset: m.offset,
                t,
            })?;
            let d = pilot.step(rec.now, &s);
            if d != rec.decision {
                report.decisions_differing += 1;
                note_difference(report, topic, report.decisions, rec.now, m.offset, &rec.decision, &d);
            }
            report.decisions += 1;
            if let Some(out) = out {
                out.decision(rec.now, &d, pilot);
                out.setpoint(rec.now, &d.setpoint);
            }
        }
        Topic::CameraImage | Topic::MavlinkInRaw | Topic::MavlinkOutRaw | Topic::MavlinkIn | Topic::MavlinkOut => {
            if let Some(out) = out {
                out.raw(topic, t, m.data);
            }
        }
        // Derived from what is replayed, and written anew.
        Topic::FlowImage
        | Topic::FlowUncertainty
        | Topic::Annotations
        | Topic::Setpoint
        | Topic::Navigator
        | Topic::Pose
        | Topic::Transform => {}
    }
    Ok(())
}

/// The config recorded in the file's metadata, validated.
pub fn recorded_config(rec: &Recording) -> Result<Config, ReplayError> {
    let (_, metadata) = setup(rec)?;
    let text = metadata
        .get("minnav")
        .and_then(|m| m.get("config"))
        .ok_or_else(|| ReplayError::BadConfig {
            path: rec.path.clone(),
            message: "its `minnav` metadata record has no config. Fix: pass one with --config".into(),
        })?;
    Config::from_toml_str(text, &format!("{} (recorded config)", rec.path)).map_err(|e| ReplayError::BadConfig {
        path: rec.path.clone(),
        message: format!("{e}; or pass another with --config"),
    })
}

/// How the recording stores camera frames (so `--out` keeps the same schema).
pub fn image_format(rec: &Recording) -> Result<super::writer::ImageFormat, ReplayError> {
    let mut format = super::writer::ImageFormat::Png;
    rec.scan(|m| {
        if m.channel.topic == Topic::CameraImage.name() {
            if m.channel.schema_name == "foxglove.RawImage" {
                format = super::writer::ImageFormat::Raw;
            }
            return ControlFlow::Break(());
        }
        ControlFlow::Continue(())
    })?;
    Ok(format)
}
