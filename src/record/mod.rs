//! Flight recording to MCAP and reading it back: an edge (file I/O), used by every driver.
//!
//! - [`writer`]: the [`Recorder`](writer::Recorder) handle. Drivers hand it camera frames,
//!   flow, percepts, navigator state, decisions, setpoints, vehicle state and MAVLink bytes;
//!   a writer thread encodes and writes them off the control path. Its queue is bounded for
//!   camera frames only: under overload frames are dropped and counted, never telemetry,
//!   setpoints or perception inputs.
//! - [`schema`]: Foxglove message types and their JSON Schemas (JSON message encoding).
//! - [`reader`]: a record-by-record MCAP reader that reports the byte offset of anything it
//!   cannot read and treats a file cut off mid-write as complete up to its last whole chunk.
//! - [`flow_input`]: the exact perception input (flow field, intrinsics, ego-motion) in a
//!   compact binary encoding, so that replay feeds the core bit-identical numbers.
//!
//! # Channels
//! | topic | schema | encoding | dropped under overload |
//! |---|---|---|---|
//! | `/camera/image` | `foxglove.CompressedImage` (png, jpeg) or `foxglove.RawImage` | json | yes |
//! | `/flow/image` | `foxglove.RawImage` rgb8 (direction = hue, magnitude = brightness, downsampled) | json | yes |
//! | `/flow/uncertainty` | `foxglove.RawImage` mono8 (sigma, 0..4 px -> 0..255, downsampled) | json | yes |
//! | `/perception/input` | none: [`flow_input`] binary | `minnav.flow_input.v1` | no |
//! | `/perception/annotations` | `foxglove.ImageAnnotations` (free-space contour and centre, threat box) | json | no |
//! | `/perception/percept` | `minnav.Percept` | json | no |
//! | `/control/navigator` | `minnav.Navigator` | json | no |
//! | `/control/decision` | `minnav.Decision` | json | no |
//! | `/control/setpoint` | `minnav.Setpoint` | json | no |
//! | `/vehicle/state` | `minnav.VehicleState` | json | no |
//! | `/vehicle/pose` | `foxglove.PoseInFrame` (frame `ned`) | json | no |
//! | `/tf` | `foxglove.FrameTransform` (`ned` -> `base_link`) | json | no |
//! | `/mavlink/in/raw`, `/mavlink/out/raw` | none: one MAVLink frame as on the wire | `mavlink` | no |
//! | `/mavlink/in`, `/mavlink/out` | `minnav.Mavlink` (decoded) | json | no |
//!
//! The file's metadata record `minnav` holds the config (TOML), its SHA-256, the flow estimator
//! and model hash, and whatever the driver adds (scenario, method).
//!
//! # Known limitations (intentional)
//! - Power loss: what the operating system had not yet written is lost; the file stays
//!   readable up to the last chunk that reached the disk.

pub mod flow_input;
pub mod reader;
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
    pub const ALL: [Topic; 16] = [
        Topic::CameraImage,
        Topic::FlowImage,
        Topic::FlowUncertainty,
        Topic::PerceptionInput,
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
            Topic::FlowImage | Topic::FlowUncertainty => "foxglove.RawImage",
            Topic::PerceptionInput | Topic::MavlinkInRaw | Topic::MavlinkOutRaw => return None,
            Topic::Annotations => "foxglove.ImageAnnotations",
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
            Topic::PerceptionInput => flow_input::ENCODING,
            Topic::MavlinkInRaw | Topic::MavlinkOutRaw => "mavlink",
            _ => "json",
        }
    }

    /// Camera frames and their derived images may be dropped under overload; nothing else is.
    pub fn droppable(self) -> bool {
        matches!(self, Topic::CameraImage | Topic::FlowImage | Topic::FlowUncertainty)
    }
}
