//! Flight recording to MCAP and reading it back: an edge (file I/O), used by every driver.
//!
//! - [`writer`]: the [`Recorder`](writer::Recorder) handle. Drivers hand it camera frames,
//!   flow, percepts, navigator state, decisions, setpoints, vehicle state and MAVLink bytes;
//!   a writer thread encodes and writes them off the control path. Its queue is bounded for
//!   camera frames only: under overload frames are dropped and counted, never telemetry,
//!   setpoints or perception inputs.
//! - [`replay`]: recorded perception inputs and vehicle states through the same core
//!   ([`crate::control::pilot::Pilot`]), decisions compared with the recorded ones.
//! - [`schema`]: Foxglove message types and their JSON Schemas (JSON message encoding).
//! - [`reader`]: a record-by-record MCAP reader that reports the byte offset of anything it
//!   cannot read and treats a file cut off mid-write as complete up to its last whole chunk.
//! - [`flow_input`]: the exact perception input (flow field, intrinsics, ego-motion) in a
//!   compact binary encoding, so that replay feeds the core bit-identical numbers.
//!
//! # For a driver
//! Create one [`Recorder`] with [`flight_metadata`], hand [`writer::RecordHandle`] clones to
//! the tasks, and call from each: `camera_frame` (returns false when dropped),
//! `perception_inputs` (the flow field, and free space's from `free_space.baseline_frames`
//! back where there is one) and `annotations` per flow field, `json(Topic::Percept, ...)` with a
//! [`replay::PerceptRecord`] when a percept reaches the control loop, `vehicle_state` per
//! telemetry update, `decision` per control step, `setpoint` per setpoint sent, `mavlink` for every
//! MAVLink frame in ([`writer::Direction::In`]) and out. Keep the order of these calls the
//! order of the calls into the core: replay depends on it. `finish` at the end reports counts
//! and drops.
//!
//! # Channels
//! | topic | schema | encoding | dropped under overload |
//! |---|---|---|---|
//! | `/camera/image` | `foxglove.CompressedImage` (jpeg by default, png) or `foxglove.RawImage` | json | yes |
//! | `/flow/image` | `foxglove.CompressedImage` PNG (direction = hue, magnitude = brightness, at most 160 px wide) | json | no (derived from the input) |
//! | `/flow/uncertainty` | `foxglove.CompressedImage` PNG (sigma 0..4 px as black..white, at most 160 px wide) | json | no (derived from the input) |
//! | `/perception/input` | none: [`flow_input`] binary | `minnav.flow_input.v2` | no |
//! | `/perception/long_input` | none: [`flow_input`] binary (free space's flow from `free_space.baseline_frames` frames back; just before the frame's `/perception/input`) | `minnav.flow_input.v2` | no |
//! | `/perception/flow_failed` | `minnav.FlowFailed` (the estimator gave no valid flow for a frame) | json | no |
//! | `/perception/annotations` | `foxglove.ImageAnnotations` (free-space contour and centre, threat box) | json | no |
//! | `/perception/percept` | `minnav.Percept` | json | no |
//! | `/control/navigator` | `minnav.Navigator` | json | no |
//! | `/control/decision` | `minnav.Decision` | json | no |
//! | `/control/setpoint` | `minnav.Setpoint` (what left for the vehicle: onboard, after the safety guard) | json | no |
//! | `/vehicle/state` | `minnav.VehicleState` | json | no |
//! | `/vehicle/pose` | `foxglove.PoseInFrame` (frame `ned`) | json | no |
//! | `/tf` | `foxglove.FrameTransform` (`ned` -> `base_link`) | json | no |
//! | `/mavlink/in/raw`, `/mavlink/out/raw` | none: one MAVLink frame as on the wire | `mavlink` | no |
//! | `/mavlink/in`, `/mavlink/out` | `minnav.Mavlink` (decoded: header and message, `message.type` its name) | json | no |
//!
//! The file's metadata record `minnav` holds the config (TOML), its SHA-256, the flow estimator
//! and model hash, and whatever the driver adds (scenario, method, camera source). The `pilot`
//! record holds how the core was built (method, goal, fence, start time): the simulator writes
//! it first, `fly` and `sitl` when control starts.
//!
//! Drivers: `sim` ([`crate::sim::runner::run_recorded`]), `fly` and `sitl` ([`crate::app`]:
//! the control task records the core's inputs and outputs and every setpoint written, the
//! camera thread the frames, [`crate::link::mavlink`] every MAVLink frame).
//!
//! # Known limitations (intentional)
//! - Power loss: what the operating system had not yet written is lost; the file stays
//!   readable up to the last chunk that reached the disk.

pub mod bench;
pub mod flow_input;
pub mod reader;
pub mod replay;
pub mod schema;
pub mod writer;

pub use reader::{ReadError, Recording};
pub use writer::{RecordError, RecordOptions, RecordStats, Recorder};

/// A channel the recorder writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Topic {
    CameraImage,
    FlowImage,
    FlowUncertainty,
    PerceptionInput,
    LongPerceptionInput,
    FlowFailed,
    Annotations,
    Percept,
    Navigator,
    Decision,
    Setpoint,
    VehicleState,
    Pose,
    Transform,
    MavlinkInRaw,
    MavlinkOutRaw,
    MavlinkIn,
    MavlinkOut,
}

impl Topic {
    pub const ALL: [Topic; 18] = [
        Topic::CameraImage,
        Topic::FlowImage,
        Topic::FlowUncertainty,
        Topic::PerceptionInput,
        Topic::LongPerceptionInput,
        Topic::FlowFailed,
        Topic::Annotations,
        Topic::Percept,
        Topic::Navigator,
        Topic::Decision,
        Topic::Setpoint,
        Topic::VehicleState,
        Topic::Pose,
        Topic::Transform,
        Topic::MavlinkInRaw,
        Topic::MavlinkOutRaw,
        Topic::MavlinkIn,
        Topic::MavlinkOut,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Topic::CameraImage => "/camera/image",
            Topic::FlowImage => "/flow/image",
            Topic::FlowUncertainty => "/flow/uncertainty",
            Topic::PerceptionInput => "/perception/input",
            Topic::LongPerceptionInput => "/perception/long_input",
            Topic::FlowFailed => "/perception/flow_failed",
            Topic::Annotations => "/perception/annotations",
            Topic::Percept => "/perception/percept",
            Topic::Navigator => "/control/navigator",
            Topic::Decision => "/control/decision",
            Topic::Setpoint => "/control/setpoint",
            Topic::VehicleState => "/vehicle/state",
            Topic::Pose => "/vehicle/pose",
            Topic::Transform => "/tf",
            Topic::MavlinkInRaw => "/mavlink/in/raw",
            Topic::MavlinkOutRaw => "/mavlink/out/raw",
            Topic::MavlinkIn => "/mavlink/in",
            Topic::MavlinkOut => "/mavlink/out",
        }
    }

    pub fn from_name(name: &str) -> Option<Topic> {
        Topic::ALL.into_iter().find(|t| t.name() == name)
    }

    /// Schema name, or None for a channel without a schema (binary encodings). The camera's
    /// schema depends on the image format chosen, see [`RecordOptions`].
    pub fn schema_name(self, image: writer::ImageFormat) -> Option<&'static str> {
        Some(match self {
            Topic::CameraImage => match image {
                writer::ImageFormat::Raw => "foxglove.RawImage",
                _ => "foxglove.CompressedImage",
            },
            Topic::FlowImage | Topic::FlowUncertainty => "foxglove.CompressedImage",
            Topic::PerceptionInput | Topic::LongPerceptionInput | Topic::MavlinkInRaw | Topic::MavlinkOutRaw => return None,
            Topic::Annotations => "foxglove.ImageAnnotations",
            Topic::FlowFailed => "minnav.FlowFailed",
            Topic::Percept => "minnav.Percept",
            Topic::Navigator => "minnav.Navigator",
            Topic::Decision => "minnav.Decision",
            Topic::Setpoint => "minnav.Setpoint",
            Topic::VehicleState => "minnav.VehicleState",
            Topic::Pose => "foxglove.PoseInFrame",
            Topic::Transform => "foxglove.FrameTransform",
            Topic::MavlinkIn | Topic::MavlinkOut => "minnav.Mavlink",
        })
    }

    pub fn message_encoding(self) -> &'static str {
        match self {
            Topic::PerceptionInput | Topic::LongPerceptionInput => flow_input::ENCODING,
            Topic::MavlinkInRaw | Topic::MavlinkOutRaw => "mavlink",
            _ => "json",
        }
    }

    /// Camera frames may be dropped under overload; nothing else is.
    pub fn droppable(self) -> bool {
        self == Topic::CameraImage
    }
}

/// SHA-256 of bytes, lower-case hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// The `minnav` metadata record every driver writes: version, command line, the config as
/// TOML and its SHA-256, the flow estimator, and the SHA-256 of its model file (`none` for
/// estimators without one).
pub fn flight_metadata(
    cfg: &crate::config::Config,
    command: &str,
    flow_estimator: &str,
    model: Option<&[u8]>,
) -> std::collections::BTreeMap<String, String> {
    let config = toml::to_string(cfg).unwrap_or_default();
    std::collections::BTreeMap::from([
        ("version".to_string(), env!("CARGO_PKG_VERSION").to_string()),
        ("command".to_string(), command.to_string()),
        ("config_sha256".to_string(), sha256_hex(config.as_bytes())),
        ("config".to_string(), config),
        ("flow_estimator".to_string(), flow_estimator.to_string()),
        ("model_sha256".to_string(), model.map_or_else(|| "none".to_string(), sha256_hex)),
    ])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topics_have_unique_names_and_foxglove_schemas_where_claimed() {
        let names: std::collections::BTreeSet<_> = Topic::ALL.iter().map(|t| t.name()).collect();
        assert_eq!(names.len(), Topic::ALL.len());
        for t in Topic::ALL {
            assert_eq!(Topic::from_name(t.name()), Some(t));
            if let Some(s) = t.schema_name(writer::ImageFormat::Png) {
                assert_eq!(t.message_encoding(), "json", "{s}");
                if s.starts_with("foxglove.") {
                    assert!(schema::foxglove_json_schema(s).is_some(), "{s}");
                }
            }
        }
        assert_eq!(Topic::CameraImage.schema_name(writer::ImageFormat::Raw), Some("foxglove.RawImage"));
    }

    #[test]
    fn metadata_carries_the_config_and_its_hash() {
        let cfg = crate::config::Config::default_config();
        let m = flight_metadata(&cfg, "minnav sim", "oracle", None);
        let back: crate::config::Config = toml::from_str(&m["config"]).unwrap();
        assert_eq!(back, cfg);
        assert_eq!(m["config_sha256"], sha256_hex(m["config"].as_bytes()));
        assert_eq!(m["model_sha256"], "none");
        // Known SHA-256 of "abc".
        assert_eq!(
            sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }
}
