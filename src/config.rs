//! Typed configuration (`config/default.toml`). Every threshold and gain has its unit in its
//! name. Unknown keys are errors, and [`Config::validate`] names the key and the fix.

use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config file {path}: {source}. Fix: pass an existing file with --config (the default is config/default.toml)")]
    Read { path: String, source: std::io::Error },
    #[error("config file {path} is not valid: {message}. Fix: compare with config/default.toml (keys are case-sensitive; unknown keys are rejected)")]
    Parse { path: String, message: String },
    #[error("config key `{key}` = {value} is invalid: {fix}")]
    Invalid { key: &'static str, value: String, fix: String },
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Config {
    pub camera: CameraConfig,
    pub vehicle: VehicleConfig,
    pub sim: SimConfig,
    pub flow: FlowConfig,
    pub free_space: FreeSpaceConfig,
    pub detector: DetectorConfig,
    pub memory: MemoryConfig,
    pub navigator: NavigatorConfig,
    pub dodge: DodgeConfig,
    pub supervisor: SupervisorConfig,
    pub baseline: BaselineConfig,
    pub link: LinkConfig,
    pub fly: FlyConfig,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// Sensor resolution (OV9281: 640 x 480).
    pub width_px: usize,
    pub height_px: usize,
    /// Horizontal field of view.
    pub hfov_deg: f64,
    /// Frame rate used by perception.
    pub rate_hz: f64,
    /// Monochrome sensor: render / capture one channel.
    pub grayscale: bool,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct VehicleConfig {
    /// Collision sphere radius: 210 mm wheelbase with props.
    pub collision_radius_m: f64,
    pub max_speed_m_s: f64,
    pub max_accel_m_s2: f64,
    /// Vertical acceleration limit. ArduCopter Guided: 1 m/s^2 with its default WPNAV_ACCEL_Z
    /// and PSC_JERK_Z; with config/arducopter-dodge.parm SITL climbs as quickly as it moves
    /// sideways (docs/ONBOARD.md), so the default equals `max_accel_m_s2`.
    pub max_accel_z_m_s2: f64,
    pub max_jerk_m_s3: f64,
    /// First-order lag between commanded and achieved acceleration.
    pub response_time_constant_s: f64,
    /// Position-error to velocity gain (ArduCopter PSC_POSXY_P).
    pub position_gain_1_s: f64,
    /// Velocity-error to acceleration gain (ArduCopter PSC_VELXY_P).
    pub velocity_gain_1_s: f64,
    /// Under velocity and acceleration targets ArduCopter Guided keeps a position target
    /// integrated from its (acceleration-limited) velocity target, re-initialised at the
    /// vehicle's state when the setpoint kind changes, and corrects toward it with this gain;
    /// 0 = no position memory (GUID_OPTIONS bit 4).
    pub velocity_position_gain_1_s: f64,
    pub max_yaw_rate_deg_s: f64,
    pub yaw_gain_1_s: f64,
    /// Velocity / acceleration targets older than this are dropped (ArduCopter GUID_TIMEOUT).
    pub guided_timeout_s: f64,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SimConfig {
    pub physics_rate_hz: f64,
    pub time_limit_s: f64,
    /// Resolution the simulator renders for perception (the flow network's input size).
    pub render_width_px: usize,
    pub render_height_px: usize,
    /// Perception runs on the flow averaged over blocks of this many pixels a side
    /// ([`crate::flow::downsample`]), as `fly.perception_downsample` has it on the vehicle: the
    /// flow at the render size, the percepts at that size divided by this. 1 (the default,
    /// and for configs written before the key): at the render size.
    #[serde(default = "one_px")]
    pub perception_downsample: usize,
    /// Modelled delay from frame capture to a percept being available (inference + transfer).
    pub perception_latency_s: f64,
    /// Ablation: the perception parts named here get the renderer's true flow (the oracle's)
    /// while the rest get the estimator's, to see which part an estimator's error breaks.
    /// Empty (the default, and for configs written before the key): none.
    #[serde(default)]
    pub oracle_for: Vec<PerceptionPart>,
    /// Ablation: the flow's motion channel (`FlowField::moving`) is the renderer's mask of the
    /// pixels on objects that moved between the two frames, 1 on them and 0 elsewhere: what a
    /// perfect motion head would give, read by the detector where `min_moving_prob` is set.
    /// False (the default, and for configs written before the key): the estimator's own.
    #[serde(default)]
    pub oracle_motion: bool,
    /// Keys that differ with one flow source, `[sim.onnx]` and so on (see
    /// [`Config::for_flow`]): the network's flow is too coarse at the size the true flow needs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub oracle: Option<SimOverride>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dis: Option<SimOverride>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub farneback: Option<SimOverride>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub onnx: Option<SimOverride>,
}

/// The three consumers of flow in MinNav's perception.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PerceptionPart {
    /// The moving-obstacle detector.
    Detector,
    /// Free space (and the blocked sectors the dodge uses).
    FreeSpace,
    /// Near points for the short memory (flow parallax).
    Memory,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FlowConfig {
    /// Oracle: sigma where nothing is wrong.
    pub oracle_base_sigma_px: f64,
    /// Oracle: sigma on occluded / out-of-view pixels.
    pub oracle_occlusion_sigma_px: f64,
    /// Oracle: sigma per pixel of flow jump to a neighbour (motion boundaries).
    pub oracle_boundary_gain: f64,
    /// DIS preset: "ultrafast", "fast" or "medium".
    pub dis_preset: String,
    /// DIS: sigma per pixel of forward-backward inconsistency.
    pub dis_fb_gain: f64,
    /// Farneback: sigma per pixel of forward-backward inconsistency.
    pub farneback_fb_gain: f64,
    /// The flow network (ONNX). A relative path is looked up under the working directory, the
    /// executable's directory and its parents, then the source tree.
    pub onnx_model_path: String,
    /// ONNX Runtime's libonnxruntime.so; empty: `ORT_DYLIB_PATH`, then the `.venv` that
    /// scripts/setup-debian.sh fills (see [`crate::flow::onnx`]).
    pub onnx_runtime_path: String,
    /// "cpu", "cuda" or "tensorrt".
    pub onnx_execution_provider: String,
    /// ONNX Runtime intra-op threads (0: its default, all cores).
    pub onnx_threads: usize,
    /// The flow sources whose flow is refit where the images say it is wrong (see
    /// `flow::refit`; empty, the value for configs written before the key: none).
    #[serde(default)]
    pub refit_sources: Vec<crate::flow::FlowKind>,
    /// Refit: a pixel is wrong where the flow carries it to a grey level this far off ...
    #[serde(default = "refit_min_residual")]
    pub refit_min_residual: f64,
    /// ... and its sigma is over this, pixels.
    #[serde(default = "refit_min_sigma_px")]
    pub refit_min_sigma_px: f64,
    /// Refit: connected regions of such pixels smaller than this fraction of the image are left.
    #[serde(default = "refit_min_area_fraction")]
    pub refit_min_area_fraction: f64,
    /// Refit: a region takes the motion found when it leaves at most this share of the flow's
    /// residual there.
    #[serde(default = "refit_max_residual_ratio")]
    pub refit_max_residual_ratio: f64,
    /// ... and at most this mean residual, grey levels (a textured surface the flow got wrong
    /// finds some poor fit among the hypotheses; a moving object's own motion fits it well) ...
    #[serde(default = "refit_max_residual")]
    pub refit_max_residual: f64,
    /// ... and is at least this many times better than any shift 3 px or more away
    /// ([`crate::flow::refit::Expansion::distinctness`]: a repeating texture fits several).
    #[serde(default = "refit_min_distinctness")]
    pub refit_min_distinctness: f64,
    /// Refit: at most this many regions a frame, the largest.
    #[serde(default = "refit_max_regions")]
    pub refit_max_regions: usize,
    /// Refit: the shifts searched reach this far either way of the region's mean flow, pixels
    /// (8, the value for configs written before the key).
    #[serde(default = "refit_search_px")]
    pub refit_search_px: f64,
}

fn refit_min_residual() -> f64 {
    50.0
}
fn refit_min_sigma_px() -> f64 {
    0.8
}
fn refit_min_area_fraction() -> f64 {
    0.0005
}
fn refit_max_residual_ratio() -> f64 {
    0.5
}
fn refit_max_residual() -> f64 {
    15.0
}
fn refit_min_distinctness() -> f64 {
    1.3
}
fn refit_max_regions() -> usize {
    8
}
fn refit_search_px() -> f64 {
    8.0
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FreeSpaceConfig {
    /// A pixel is free when its flow implies a depth beyond this, given the lateral speed.
    pub clear_distance_m: f64,
    /// Flow with sigma above this is unreliable and is not counted as free.
    pub max_sigma_px: f64,
    /// Uncertain low flow (sigma over `max_sigma_px`) still counts as free where it is a thin
    /// seam inside reliable free space: within this many pixels of reliable free flow and not
    /// within this many of flow over the threshold (a motion boundary between two far
    /// surfaces). 0 makes every uncertain pixel an obstacle.
    pub uncertain_obstacle_reach_px: u32,
    /// Smallest free region that counts, as a fraction of the image.
    pub min_area_fraction: f64,
    /// Lateral speed below which flow magnitude says nothing about depth.
    pub min_lateral_speed_m_s: f64,
    /// Remove the rotational flow the gyro predicts before thresholding.
    pub derotate: bool,
    /// Free space is found in the derotated flow summed over up to this many frames of one
    /// sideways move (`perception::free_space::Accumulator`); 1: each frame's own flow (and
    /// the value for configs written before the key, so their recordings replay the same).
    #[serde(default = "one")]
    pub accumulate_frames: u32,
    /// Free space is found in flow estimated from the frame this many frames back to the
    /// present one (1: consecutive frames, and the value for configs written before the key);
    /// onboard, frames the inference thread estimated flow on. Unlike a sum of per-frame flows,
    /// whose errors repeat from frame to frame, the estimator sees the whole displacement. The
    /// estimator then runs twice a frame; the detector and the memory keep the consecutive
    /// frames' flow.
    #[serde(default = "one")]
    pub baseline_frames: u32,
    /// Free also below this fraction of the flow at `relative_percentile` (0-1) of the image:
    /// what lies well behind the nearest structure counts as free.
    pub relative_fraction: f64,
    pub relative_percentile: f64,
    /// The target is the pixel nearest the image centre that is at least this fraction as deep
    /// inside the region as its deepest point (1 = always the deepest point).
    pub centre_depth_fraction: f64,
    /// Keys that differ with one flow source, `[free_space.onnx]` and so on (see
    /// [`Config::for_flow`]): an estimator whose error is of the order of one frame's parallax
    /// needs the longer baseline.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub oracle: Option<FreeSpaceOverride>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dis: Option<FreeSpaceOverride>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub farneback: Option<FreeSpaceOverride>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub onnx: Option<FreeSpaceOverride>,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DetectorConfig {
    /// Angular flow rate above which a pixel may belong to a moving obstacle.
    pub min_flow_rad_s: f64,
    /// Uncertainty above which a pixel may belong to a moving obstacle.
    pub min_sigma_px: f64,
    /// Smallest candidate blob, fraction of the image.
    pub min_area_fraction: f64,
    /// Consecutive frames a candidate must persist (paper: 2).
    pub consecutive_frames: u32,
    /// Candidates in consecutive frames must lie within this image distance (normalised units).
    pub max_jump_norm: f64,
    /// Pixels this close to the image edge (fraction of the width) are ignored: flow there
    /// leaves the image and its uncertainty says nothing about motion.
    pub ignore_border_fraction: f64,
    /// A certain blob whose flow stretches across the static epipolar direction by more or less
    /// than a static surface at the depth its flow gives (see `perception::detector::looming`)
    /// is a candidate too: the difference per second (for an object thrown straight at the
    /// camera, one over its time to contact). 0 turns the cue off.
    pub min_looming_per_s: f64,
    /// The flow sources the looming cue is used with. It differentiates the flow, so it needs
    /// flow whose errors are smooth: DIS's patch errors look like looming (docs/BENCHMARKS.md).
    pub looming_flow_sources: Vec<crate::flow::FlowKind>,
    /// Flow across the static epipolar direction counts only beyond this fraction of the
    /// derotated flow's length too: the share an estimator's direction error can make (0, the
    /// value for configs written before the key: off).
    #[serde(default)]
    pub relative_error: f64,
    /// ... and beyond this fraction of the flow's own length, rotation included (0, the value
    /// for configs written before the key: off): an estimator's error grows with the whole
    /// displacement it finds, and a turning camera's is mostly rotation.
    #[serde(default)]
    pub measured_relative_error: f64,
    /// Pixels whose flow ends within the ignored border or outside the image are ignored too
    /// (false, the value for configs written before the key: kept): what leaves the view has no
    /// match in the next frame, so an estimator's flow there is a guess and its uncertainty is
    /// no sign of motion.
    #[serde(default)]
    pub ignore_leaving_view: bool,
    /// Every blob of a frame is chained with the last frame's blobs, not only the largest
    /// (false, the value for configs written before the key: the largest only): with estimated
    /// flow a larger false blob elsewhere in one frame otherwise breaks a moving object's
    /// frames-running count.
    #[serde(default)]
    pub track_every_blob: bool,
    /// Flow along the static epipolar direction counts as motion too where no static point at
    /// this depth or farther makes it (0, the value for configs written before the key: off,
    /// only flow across that direction counts): toward the focus of expansion, or faster
    /// outward than a point this near (`perception::detector::beyond_static`).
    #[serde(default)]
    pub min_static_depth_m: f64,
    /// Where the two frames are at hand (the simulator), a blob counts only where any static
    /// surface explains them over its textured pixels at least this many times worse than one
    /// motion of the blob does (`perception::detector::static_rejection`; 0, the value for
    /// configs written before the key: off): estimated flow on a near wall is often a guess
    /// that a static surface fits as well.
    #[serde(default)]
    pub min_static_rejection: f64,
    /// ... only while a hole in a wall is being passed (false, the value for configs written
    /// before the key: always), where a false threat pushes the vehicle into the rim.
    #[serde(default)]
    pub static_rejection_passing_only: bool,
    /// A blob counts only where its mean flow across the static epipolar direction is at
    /// least this many times its mean sigma (0, the value for configs written before the key:
    /// off): a deviation within the estimator's own error bar is no evidence of motion. The
    /// network, fine-tuned on thrown objects, finds 4 to 9 px of such flow near the focus of
    /// expansion on far walls, at 2 to 4 px of sigma; on a ball, 8 px at 1.6.
    #[serde(default)]
    pub min_independent_sigmas: f64,
    /// A blob continues the run of a last frame's blob only where the directions of their
    /// unexplained image motion differ by at most this many degrees (0, the value for configs
    /// written before the key: off, any direction): a thrown object keeps its course from one
    /// frame to the next, an estimator's error need not.
    #[serde(default)]
    pub max_turn_deg: f64,
    /// A pixel whose sigma exceeds this many pixels is a candidate whatever its flow (0, the
    /// value for configs written before the key: off): for a network trained to be most
    /// uncertain on objects that move on their own (`scripts/train/train.py
    /// --moving-sigma-px`), whose flow on a small ball follows what lies behind it.
    #[serde(default)]
    pub min_sigma_alone_px: f64,
    /// Where the flow carries a motion head's probability of independent motion
    /// (`FlowField::moving`: a network whose output layout has `moving_logit`), the candidates
    /// are the pixels where it is at least this, in place of the flow and sigma tests (0, the
    /// value for configs written before the key: off, the flow tests). A flow without the
    /// channel keeps the flow tests.
    #[serde(default)]
    pub min_moving_prob: f64,
    /// With `min_moving_prob`, a blob is the 8-connected pixels at least this likely that hold
    /// a pixel at `min_moving_prob` (0, the value for configs written before the key: the
    /// pixels at `min_moving_prob` alone). Hysteresis: the sure pixels say that an object
    /// moves, the less sure ones around them how large it is, so a small ball's blob reaches
    /// `min_area_fraction` and its centroid stays on it.
    #[serde(default)]
    pub moving_grow_prob: f64,
    /// With `min_moving_prob`, the blobs of pixels at least this likely count toward a run of
    /// `consecutive_frames` too, and the run raises a threat once one of its frames' blobs
    /// held a pixel at `min_moving_prob` (0, the value for configs written before the key:
    /// every frame of a run sure). Hysteresis in time: a sure frame says that an object
    /// moves, a less sure one next to it that it is there. The head's probabilities on a
    /// thrown ball swing from frame to frame (over 0.99 in one pair, under it in the next),
    /// so a run of sure frames breaks where one of sure and less sure frames does not.
    #[serde(default)]
    pub moving_run_prob: f64,
    /// With `moving_run_prob`, a run that holds a less sure frame raises a threat only after
    /// this many frames more than `consecutive_frames`; a run of sure frames alone needs no
    /// more (0, the value for configs written before the key).
    #[serde(default)]
    pub moving_run_extra_frames: u32,
    /// Within `dodge.frame_zone_m` of the plane of a hole in a wall being passed, a run of
    /// this many frames raises a threat in place of `consecutive_frames` (0, the value for
    /// configs written before the key: as elsewhere). A thrower behind the wall throws once
    /// the vehicle is in sight through the hole, from a few metres: the rim all round leaves
    /// only the way back, and each frame the confirmation waits is a frame less of it. A false
    /// threat there backs the vehicle out the way it came. Once per hole: after a dodge in
    /// that zone the key rests until a forward leg through a hole is flown to its end, since
    /// the next approaches to the same hole see what the first saw.
    #[serde(default)]
    pub passing_consecutive_frames: u32,
    /// A blob that continues a last frame's blob's run takes its unexplained image motion from
    /// the track of its centroid between the two frames (gyro rotation removed, then the part
    /// along the static epipolar direction), not from the mean of its flow (false, the value
    /// for configs written before the key: the flow). The network's flow on a small thrown
    /// ball follows what lies behind it, while the blob the motion head marks moves with the
    /// ball; the dodge's direction comes from that motion.
    #[serde(default)]
    pub velocity_from_track: bool,
    /// Keys that differ with one flow source, `[detector.dis]` and so on (see
    /// [`Config::for_flow`]): each estimator's uncertainty means something else.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub oracle: Option<DetectorOverride>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dis: Option<DetectorOverride>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub farneback: Option<DetectorOverride>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub onnx: Option<DetectorOverride>,
}

fn one() -> u32 {
    1
}

fn one_px() -> usize {
    1
}

fn two() -> f64 {
    2.0
}

/// Declares `$name`, the keys of `$cfg` one flow source may set (`[detector.onnx]` and so
/// on; those left out keep the common value), and `$cfg::overridden`, which applies them.
macro_rules! flow_source_keys {
    ($(#[$doc:meta])* $name:ident for $cfg:ident { $($key:ident: $ty:ty),* $(,)? }) => {
        $(#[$doc])*
        #[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
        #[serde(deny_unknown_fields)]
        pub struct $name {
            $(pub $key: Option<$ty>,)*
        }

        impl $cfg {
            /// This configuration with the keys `o` sets.
            fn overridden(&self, o: &$name) -> $cfg {
                let mut c = self.clone();
                $(c.$key = o.$key.unwrap_or(c.$key);)*
                c
            }
        }
    };
}

flow_source_keys! {
    /// Simulator keys set for one flow source; those left out keep `[sim]`'s value.
    SimOverride for SimConfig {
        render_width_px: usize,
        render_height_px: usize,
        perception_downsample: usize,
    }
}

flow_source_keys! {
    /// Free-space keys set for one flow source; those left out keep `[free_space]`'s value.
    FreeSpaceOverride for FreeSpaceConfig {
        baseline_frames: u32,
    }
}

flow_source_keys! {
    /// Detector keys set for one flow source; those left out keep `[detector]`'s value.
    DetectorOverride for DetectorConfig {
        min_flow_rad_s: f64,
        min_sigma_px: f64,
        min_area_fraction: f64,
        consecutive_frames: u32,
        max_jump_norm: f64,
        relative_error: f64,
        measured_relative_error: f64,
        ignore_leaving_view: bool,
        track_every_blob: bool,
        min_static_depth_m: f64,
        min_static_rejection: f64,
        min_independent_sigmas: f64,
        max_turn_deg: f64,
        min_sigma_alone_px: f64,
        min_moving_prob: f64,
        moving_grow_prob: f64,
        moving_run_prob: f64,
        moving_run_extra_frames: u32,
        passing_consecutive_frames: u32,
        velocity_from_track: bool,
    }
}

/// MinNav's short memory of near static points (see `perception::memory`).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct MemoryConfig {
    /// Points nearer than this whose depth flow parallax tells are remembered.
    pub range_m: f64,
    /// ... for this long.
    pub keep_s: f64,
    /// A pixel tells depth when a point at `range_m` there moves at least this much over a
    /// frame interval, from the camera's translation alone.
    pub min_parallax_px: f64,
    /// ... and at least this many times the flow's sigma there (0: off; for configs written
    /// before the key too): the memory trusts no parallax that the flow's own error could make.
    #[serde(default)]
    pub min_parallax_sigmas: f64,
    /// Flow farther than this from the direction the translation predicts is not a static
    /// point (a moving object, or an error).
    pub max_direction_error_deg: f64,
    /// Every this many pixels in both directions.
    pub stride_px: usize,
    /// The far side of what is seen never is: this much behind each point, along its ray,
    /// is remembered as occupied too.
    pub shadow_m: f64,
    /// Depth from the flow summed over the frames of one sideways move (as free space sums
    /// it, `free_space.accumulate_frames`) rather than from each frame's: a longer baseline.
    /// Off for configs written before the key.
    #[serde(default)]
    pub from_summed_flow: bool,
    /// A voxel counts once near points fell in it on this many frames ... (1: at once; for
    /// configs written before the key too).
    #[serde(default = "one")]
    pub confirm_frames: u32,
    /// ... no more than this many seconds apart, first to last.
    #[serde(default)]
    pub confirm_window_s: f64,
    /// A remembered point the camera sees through is forgotten: where a later frame's flow
    /// says the surface on that point's ray lies at least this much farther (0: off; for
    /// configs written before the key too) ...
    #[serde(default)]
    pub clear_margin_m: f64,
    /// ... even with this many sigmas of the flow's uncertainty taken toward the point.
    #[serde(default = "two")]
    pub clear_sigmas: f64,
    /// Keys that differ with one flow source, `[memory.onnx]` and so on (see
    /// [`Config::for_flow`]): how much parallax an estimator's error can fake differs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub oracle: Option<MemoryOverride>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dis: Option<MemoryOverride>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub farneback: Option<MemoryOverride>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub onnx: Option<MemoryOverride>,
}

flow_source_keys! {
    /// Memory keys set for one flow source; those left out keep `[memory]`'s value.
    MemoryOverride for MemoryConfig {
        range_m: f64,
        min_parallax_px: f64,
        min_parallax_sigmas: f64,
        shadow_m: f64,
        confirm_frames: u32,
        confirm_window_s: f64,
        clear_margin_m: f64,
        clear_sigmas: f64,
    }
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct NavigatorConfig {
    /// Exploratory diagonal speed, camera x (right) and y (down) components (paper V^E).
    pub explore_speed_x_m_s: f64,
    pub explore_speed_y_m_s: f64,
    /// Exploration period tau_E.
    pub explore_duration_s: f64,
    /// Alignment (Eq. 4): move by gain * distance * (x_F - x0) in the image plane, toward the
    /// free region's centre, as one position target (the proportional position controller
    /// does the rest). The distance to what frames the free region comes from its flow
    /// (`align_scale_from_flow`, the exploratory move gives the scale) or else from its
    /// apparent size (a gap of about `align_reference_width_m` seen at angular size s is about
    /// width / s away). Gains are dimensionless.
    pub align_gain_x: f64,
    pub align_gain_y: f64,
    pub align_reference_width_m: f64,
    pub align_scale_from_flow: bool,
    /// Largest angle between the alignment move and the optical axis (90 = sideways only, as
    /// in the paper; less adds forward motion so the move stays in view).
    pub align_max_bearing_deg: f64,
    /// Largest alignment move, and when it counts as done: within the tolerance of its target
    /// and slower than `settle_speed_m_s`, or after the timeout.
    pub align_max_offset_m: f64,
    pub align_tolerance_m: f64,
    pub align_timeout_s: f64,
    /// ... and the timeout when the free region's frame is near enough to fly through
    /// (`forward_pass_depth_m`): a gap needs the whole alignment.
    pub align_pass_timeout_s: f64,
    /// After a sideways alignment longer than this, look again (explore and align once more)
    /// before flying forward: the forward camera never saw what lies just ahead of the new
    /// position. 0 disables. At most `align_max_rechecks` times running.
    pub align_recheck_offset_m: f64,
    pub align_max_rechecks: u32,
    /// Heading PID on the goal direction.
    pub heading_kp_1_s: f64,
    pub heading_ki_1_s2: f64,
    pub heading_kd: f64,
    pub heading_tolerance_deg: f64,
    /// Forward move toward the goal (paper: tau seconds at this speed).
    pub forward_speed_m_s: f64,
    pub forward_duration_s: f64,
    /// Forward moves sized from the depth of what frames the free region (from the exploratory
    /// move's flow): nearer than `forward_pass_depth_m`, fly through it and
    /// `forward_pass_beyond_m` past; nearer than `forward_standoff_m` plus one normal step, stop
    /// `forward_standoff_m` short of it to look again from close by. Otherwise one normal step,
    /// or, where what frames the region is farther, up to `forward_max_m`, stopping
    /// `forward_standoff_m` short of that depth.
    pub forward_pass_depth_m: f64,
    pub forward_pass_beyond_m: f64,
    pub forward_standoff_m: f64,
    /// The longest forward leg, metres (0, the value for configs written before the key: one
    /// normal step, `forward_speed_m_s` times `forward_duration_s`, always). Below one normal
    /// step it is one normal step.
    #[serde(default)]
    pub forward_max_m: f64,
    /// A forward leg ends this many seconds of the present forward speed before its distance
    /// (what the vehicle coasts while it stops).
    pub forward_coast_s: f64,
    /// Before exploring, wait until the vehicle slows below this.
    pub settle_speed_m_s: f64,
    pub settle_timeout_s: f64,
    /// Altitude band the alignment keeps to.
    pub min_altitude_m: f64,
    pub max_altitude_m: f64,
    /// Exploratory and alignment moves stop this far (centre to point) from the near points
    /// remembered (`[memory]`); an alignment cut short looks again before flying forward.
    pub memory_clearance_m: f64,
    /// An exploration that finds no free space (close in front of a wall) backs off this far
    /// along the way the vehicle came and looks again, up to `max_retreats` times in a row.
    pub retreat_m: f64,
    pub max_retreats: u32,
    /// An alignment cut short by remembered points, with no look again left and a remembered
    /// point within a forward step, backs off too (counted in `max_retreats`) rather than fly
    /// forward (false, the value for configs written before the key: forward).
    #[serde(default)]
    pub retreat_when_cut: bool,
    /// Frame depths an alignment measures nearer than this are remembered, and the depth of what
    /// frames the free region is then taken as at most the last one remembered less the way
    /// flown toward it since: a wall does not recede, and a hole that fills the view close to
    /// its wall can read as far, which makes the next leg a blind step into the wall (0, the
    /// value for configs written before the key: off, each alignment's own depth).
    #[serde(default)]
    pub frame_depth_memory_m: f64,
    /// After a dodge, the settle before the next iteration takes the vehicle back to the
    /// altitude it flew at before the dodge (within the altitude band), until within this, or
    /// `align_timeout_s`; not where a remembered near point is in the way (0, the value for
    /// configs written before the key: off, the settle stops where the dodge left it).
    #[serde(default)]
    pub resume_altitude_within_m: f64,
    /// Keys that differ with one flow source, `[navigator.onnx]` and so on (see
    /// [`Config::for_flow`]): the exploratory move makes the parallax that tells free space,
    /// and an estimator with more error needs more of it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub oracle: Option<NavigatorOverride>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dis: Option<NavigatorOverride>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub farneback: Option<NavigatorOverride>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub onnx: Option<NavigatorOverride>,
}

flow_source_keys! {
    /// Navigator keys set for one flow source; those left out keep `[navigator]`'s value.
    NavigatorOverride for NavigatorConfig {
        explore_speed_x_m_s: f64,
        explore_speed_y_m_s: f64,
        frame_depth_memory_m: f64,
        resume_altitude_within_m: f64,
    }
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DodgeConfig {
    pub accel_m_s2: f64,
    /// The push the autopilot allows vertically (see `vehicle.max_accel_z_m_s2`): the planner
    /// ranks the directions away from the obstacle by the push the autopilot gives in them.
    pub vertical_accel_m_s2: f64,
    pub duration_s: f64,
    /// After the push, brake to zero velocity for this long before navigation resumes.
    pub brake_s: f64,
    /// Keep this far from the corridor's nets, floor and ceiling when choosing the direction.
    pub boundary_margin_m: f64,
    /// Response time of the vehicle, to predict how far its present speed carries it.
    pub reaction_s: f64,
    /// A direction whose image sector is more than this fraction not free (near static
    /// things) is taken only when no other keeps the boundary margin.
    pub max_blocked_fraction: f64,
    /// Up to this fraction of `accel_m_s2` stops the motion the vehicle had across the dodge
    /// direction, within the push (0: a pure push).
    pub brake_fraction: f64,
    /// Directions whose push keeps this far from the near points remembered (`[memory]`)
    /// come first (when none does, those that keep the most).
    pub memory_clearance_m: f64,
    /// Backward part of a dodge per unit of its sideways part (1: 45 degrees back, 0: none);
    /// the part along the heading is dropped first.
    pub backward_share: f64,
    /// A dodge backs off only this long after the last one that did.
    pub backward_every_s: f64,
    /// No new dodge starts this long after one did (at least `duration_s` + `brake_s`): what
    /// is seen moving then is the same object passing.
    pub refractory_s: f64,
    /// A threat while the vehicle is within this of the plane of a near frame it is passing
    /// (a hole in a wall): straight back the way it came (0: off).
    pub frame_zone_m: f64,
    /// While a hole in a near wall is passed, a threat whose centre lies farther than this many
    /// of the hole's radii from the hole's centre (both as the navigator's alignment found them,
    /// projected into the current view) is taken as the hole's rim and not dodged: the wall
    /// hides anything beyond it, and what comes through the hole at the camera keeps its
    /// bearing, inside the hole (0, the value for configs written before the key: off).
    #[serde(default)]
    pub rim_radii: f64,
    /// ... measured against the free region's outline (grown `rim_radii` times about the disc's
    /// centre) instead of its largest inner disc (false, the value for configs written before
    /// the key: the disc).
    #[serde(default)]
    pub rim_outline: bool,
    /// A thrown object falls: it arrives along its line of sight, with this much downward
    /// speed per unit of its closing speed. With it (> 0) the dodge takes the side (the
    /// preferred image direction or its reverse) whose first push goes more across that
    /// arrival, in place of the side away from where the object is seen (0, the value for
    /// configs written before the key: off).
    #[serde(default)]
    pub arrival_fall_ratio: f64,
    /// With `arrival_fall_ratio` and where the object is seen: every candidate direction, on
    /// either side, is ranked by how much of the push it commands (the brake on the vehicle's
    /// velocity included) goes across the object's arrival, in place of the side rule and the
    /// ranking by push strength (false, the value for configs written before the key).
    #[serde(default)]
    pub arrival_rank: bool,
    /// Keys that differ with one flow source, `[dodge.onnx]` and so on (see
    /// [`Config::for_flow`]): backing off gives an object seen early longer to pass, and
    /// takes the vehicle along the path of one seen late.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub oracle: Option<DodgeOverride>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dis: Option<DodgeOverride>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub farneback: Option<DodgeOverride>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub onnx: Option<DodgeOverride>,
}

flow_source_keys! {
    /// Dodge keys set for one flow source; those left out keep `[dodge]`'s value.
    DodgeOverride for DodgeConfig {
        backward_share: f64,
        backward_every_s: f64,
        arrival_fall_ratio: f64,
        arrival_rank: bool,
    }
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SupervisorConfig {
    /// A command older than this is stale and replaced by hover.
    pub max_command_age_s: f64,
    pub max_speed_m_s: f64,
    pub max_accel_m_s2: f64,
    /// Motion toward a geofence face within this distance, plus the stopping distance, is
    /// removed; an acceleration-only target there brakes.
    pub geofence_margin_m: f64,
    /// The vehicle's response time when braking (lag and jerk limit): the stopping distance is
    /// v * this + v^2 / (2 max_accel).
    pub brake_reaction_s: f64,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BaselineConfig {
    pub cruise_speed_m_s: f64,
    /// Obstacles are inflated by this radius: a tunnel is open where a sphere of it fits.
    pub safety_radius_m: f64,
    /// Receding-horizon length: a tunnel free this far (or to the goal) is open.
    pub horizon_m: f64,
    /// Potential-field repulsion range and gain.
    pub repulsion_distance_m: f64,
    pub repulsion_gain_m2_s: f64,
    /// Cell of the tunnel map (the plane across the goal direction).
    pub tunnel_cell_m: f64,
    /// How far sideways and up or down the search for an open tunnel reaches.
    pub lateral_range_m: f64,
    /// Sideways move toward the chosen tunnel: gain on the offset and top speed.
    pub lateral_gain_per_s: f64,
    pub lateral_speed_m_s: f64,
    /// The way sideways goes only through tunnels free at least this far ahead.
    pub lateral_free_m: f64,
    /// Forward speed falls to zero this far before what blocks the vehicle's own tunnel, and
    /// reaches cruise speed this much farther.
    pub stop_distance_m: f64,
    pub slow_distance_m: f64,
    /// Among open tunnels, the one nearest by the way sideways wins, less this weight times
    /// its clearance (distance to the nearest closed tunnel, capped at `clearance_cap_m`):
    /// the middle of a gap beats its edge.
    pub clearance_weight: f64,
    pub clearance_cap_m: f64,
    /// Tunnels below this height or closer than this to the ceiling are closed.
    pub min_altitude_m: f64,
    /// Tunnels closer than this to a side of the geofence are closed (the supervisor stops
    /// motion toward a side within its own margin).
    pub fence_margin_m: f64,
    /// Depth increase (moving-object test) tolerance.
    pub motion_tolerance_m: f64,
    /// Dodge when a moving object's predicted miss distance is below this.
    pub dodge_miss_distance_m: f64,
    pub dodge_time_to_contact_s: f64,
    /// Dodge directions whose path passes a remembered static point closer than
    /// `safety_radius_m` plus this come last.
    pub dodge_clearance_m: f64,
    /// Static points seen are remembered this long (and while within the horizon plus 1 m), so
    /// what leaves the 80-degree image beside the vehicle still counts.
    pub memory_s: f64,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LinkConfig {
    /// MAVLink connection: `/dev/ttyTHS1:921600` (serial device and baud), `udpin:HOST:PORT`,
    /// `udpout:HOST:PORT`, `tcpout:HOST:PORT`.
    pub connection: String,
    /// Our MAVLink system and component ids (191 = MAV_COMP_ID_ONBOARD_COMPUTER).
    pub system_id: u8,
    pub component_id: u8,
    /// Our heartbeat rate (an onboard controller sends 1 Hz).
    pub heartbeat_rate_hz: f64,
    /// No autopilot heartbeat for this long: the link is lost.
    pub heartbeat_timeout_s: f64,
    /// Rate requested (SET_MESSAGE_INTERVAL) for LOCAL_POSITION_NED, ATTITUDE, SYS_STATUS and
    /// EKF_STATUS_REPORT.
    pub stream_rate_hz: f64,
    /// A requested stream silent for this long is requested again; telemetry older than this
    /// is not used.
    pub stream_timeout_s: f64,
    /// COMMAND_LONG: wait this long for COMMAND_ACK, then resend, up to `command_retries` times.
    pub command_timeout_s: f64,
    pub command_retries: u32,
    /// With --arm-and-takeoff: climb to this altitude, give up after the timeout.
    pub takeoff_altitude_m: f64,
    pub takeoff_timeout_s: f64,
    /// Below this altitude (above the EKF origin) the vehicle is not airborne: no control.
    pub airborne_min_altitude_m: f64,
    /// After the pilot switched out of GUIDED, take control again when they switch back.
    pub resume_after_pilot_override: bool,
    /// Reopen a lost stream connection (TCP) this often.
    pub reconnect_interval_s: f64,
}

/// What the vehicle does when it reaches the goal.
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum GoalAction {
    Hover,
    Land,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct FlyConfig {
    /// Camera: a V4L2 device index (`0`) or path (`/dev/video0`), a GStreamer pipeline ending in
    /// `appsink`, or a video file.
    pub camera_source: String,
    /// Flow estimator on real images: "dis" (the network once it lands).
    pub flow: crate::flow::FlowKind,
    /// Perception runs on the flow field averaged over blocks of this many pixels a side
    /// (640 x 480 / 4 = the 160 x 120 the core is tuned and benchmarked at).
    pub perception_downsample: usize,
    /// Control loop rate; setpoints are sent at least this often while in control (well inside
    /// GUID_TIMEOUT).
    pub control_rate_hz: f64,
    /// No valid percept (camera stall or invalid flow) for this long: hover.
    pub percept_timeout_s: f64,
    /// Still none this long after hovering began: LAND.
    pub land_after_s: f64,
    /// Goal: this far along the heading the vehicle has when control starts.
    pub goal_distance_m: f64,
    pub goal_action: GoalAction,
    /// On SIGINT / SIGTERM: hover this long, then release.
    pub shutdown_hover_s: f64,
    /// Geofence around the point where control started: horizontal distance and altitude band
    /// (above the EKF origin).
    pub geofence_radius_m: f64,
    pub geofence_min_altitude_m: f64,
    pub geofence_max_altitude_m: f64,
}

impl Config {
    pub fn from_toml_str(text: &str, path: &str) -> Result<Self, ConfigError> {
        let cfg: Config = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.to_string(),
            message: e.to_string().trim().replace('\n', " "),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// The configuration as used with flow from `flow`: the detector's looming cue is off
    /// unless `detector.looming_flow_sources` lists it, and the keys of `[sim.<flow>]`,
    /// `[detector.<flow>]`, `[memory.<flow>]`, `[navigator.<flow>]` and `[dodge.<flow>]`
    /// replace the common tables'.
    pub fn for_flow(&self, flow: crate::flow::FlowKind) -> Config {
        use crate::flow::FlowKind;
        let mut c = self.clone();
        if !c.detector.looming_flow_sources.contains(&flow) {
            c.detector.min_looming_per_s = 0.0;
        }
        let (s, d, m, n, g, f) = (&c.sim, &c.detector, &c.memory, &c.navigator, &c.dodge, &c.free_space);
        let (os, od, om, on, og, of) = match flow {
            FlowKind::Oracle => (&s.oracle, &d.oracle, &m.oracle, &n.oracle, &g.oracle, &f.oracle),
            FlowKind::Dis => (&s.dis, &d.dis, &m.dis, &n.dis, &g.dis, &f.dis),
            FlowKind::Farneback => (&s.farneback, &d.farneback, &m.farneback, &n.farneback, &g.farneback, &f.farneback),
            FlowKind::Onnx => (&s.onnx, &d.onnx, &m.onnx, &n.onnx, &g.onnx, &f.onnx),
        };
        let free_space = of.as_ref().map(|o| f.overridden(o));
        let sim = os.as_ref().map(|o| s.overridden(o));
        let detector = od.as_ref().map(|o| d.overridden(o));
        let memory = om.as_ref().map(|o| m.overridden(o));
        let navigator = on.as_ref().map(|o| n.overridden(o));
        let dodge = og.as_ref().map(|o| g.overridden(o));
        if let Some(s) = sim {
            c.sim = s;
        }
        if let Some(d) = detector {
            c.detector = d;
        }
        if let Some(m) = memory {
            c.memory = m;
        }
        if let Some(n) = navigator {
            c.navigator = n;
        }
        if let Some(g) = dodge {
            c.dodge = g;
        }
        if let Some(f) = free_space {
            c.free_space = f;
        }
        c
    }

    /// Keys only the closed-loop simulator (`minnav sim`, `bench`) implements, set away from
    /// their neutral value: what `fly`, `sitl` and `replay` refuse, naming the fix.
    pub fn simulator_only_keys(&self) -> Result<(), String> {
        if !self.sim.oracle_for.is_empty() {
            return Err("sim.oracle_for is the simulator's ablation: it needs the renderer's true flow. Fix: set it to []".into());
        }
        if self.sim.oracle_motion {
            return Err("sim.oracle_motion is the simulator's ablation: it needs the renderer's objects. Fix: set it to false".into());
        }
        let d = &self.detector;
        let rejections = [
            ("detector", Some(d.min_static_rejection)),
            ("detector.oracle", d.oracle.as_ref().and_then(|o| o.min_static_rejection)),
            ("detector.dis", d.dis.as_ref().and_then(|o| o.min_static_rejection)),
            ("detector.farneback", d.farneback.as_ref().and_then(|o| o.min_static_rejection)),
            ("detector.onnx", d.onnx.as_ref().and_then(|o| o.min_static_rejection)),
        ];
        if let Some((section, v)) = rejections.iter().find_map(|(s, v)| v.filter(|v| *v > 0.0).map(|v| (s, v))) {
            return Err(format!(
                "[{section}] min_static_rejection = {v} needs the two frames each flow field runs between, which only the simulator hands the detector (onboard and in replay it gets the flow alone). Fix: set it to 0"
            ));
        }
        Ok(())
    }

    /// The shipped defaults (`config/default.toml`, compiled in).
    pub fn default_config() -> Self {
        Self::from_toml_str(include_str!("../config/default.toml"), "config/default.toml").expect("config/default.toml is valid")
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        fn pos(key: &'static str, v: f64) -> Result<(), ConfigError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ConfigError::Invalid {
                    key,
                    value: v.to_string(),
                    fix: "must be a finite number > 0".into(),
                })
            }
        }
        fn nonneg(key: &'static str, v: f64) -> Result<(), ConfigError> {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(ConfigError::Invalid {
                    key,
                    value: v.to_string(),
                    fix: "must be a finite number >= 0".into(),
                })
            }
        }
        fn range(key: &'static str, v: f64, lo: f64, hi: f64) -> Result<(), ConfigError> {
            if v.is_finite() && (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err(ConfigError::Invalid {
                    key,
                    value: v.to_string(),
                    fix: format!("must lie in [{lo}, {hi}]"),
                })
            }
        }
        fn size(key: &'static str, v: usize) -> Result<(), ConfigError> {
            if (16..=4096).contains(&v) {
                Ok(())
            } else {
                Err(ConfigError::Invalid {
                    key,
                    value: v.to_string(),
                    fix: "must be a pixel count in [16, 4096]".into(),
                })
            }
        }
        let c = &self.camera;
        size("camera.width_px", c.width_px)?;
        size("camera.height_px", c.height_px)?;
        range("camera.hfov_deg", c.hfov_deg, 10.0, 170.0)?;
        range("camera.rate_hz", c.rate_hz, 1.0, 500.0)?;
        let v = &self.vehicle;
        range("vehicle.collision_radius_m", v.collision_radius_m, 0.01, 2.0)?;
        pos("vehicle.max_speed_m_s", v.max_speed_m_s)?;
        pos("vehicle.max_accel_m_s2", v.max_accel_m_s2)?;
        pos("vehicle.max_accel_z_m_s2", v.max_accel_z_m_s2)?;
        pos("vehicle.max_jerk_m_s3", v.max_jerk_m_s3)?;
        pos("vehicle.response_time_constant_s", v.response_time_constant_s)?;
        pos("vehicle.position_gain_1_s", v.position_gain_1_s)?;
        pos("vehicle.velocity_gain_1_s", v.velocity_gain_1_s)?;
        nonneg("vehicle.velocity_position_gain_1_s", v.velocity_position_gain_1_s)?;
        pos("vehicle.max_yaw_rate_deg_s", v.max_yaw_rate_deg_s)?;
        pos("vehicle.yaw_gain_1_s", v.yaw_gain_1_s)?;
        pos("vehicle.guided_timeout_s", v.guided_timeout_s)?;
        let s = &self.sim;
        range("sim.physics_rate_hz", s.physics_rate_hz, 20.0, 2000.0)?;
        if s.physics_rate_hz < self.camera.rate_hz {
            return Err(ConfigError::Invalid {
                key: "sim.physics_rate_hz",
                value: s.physics_rate_hz.to_string(),
                fix: format!("must be at least camera.rate_hz ({})", self.camera.rate_hz),
            });
        }
        pos("sim.time_limit_s", s.time_limit_s)?;
        // `$check`'s keys of `$t` under `$p`, and of each flow source's table (`[$p.onnx]` and so
        // on: the keys a flow source may set) under the name they were given there.
        macro_rules! per_source {
            ($check:ident, $t:expr, $p:literal) => {{
                let t = $t;
                $check!(t, $p);
                if let Some(o) = &t.oracle {
                    $check!(t.overridden(o), concat!($p, ".oracle"));
                }
                if let Some(o) = &t.dis {
                    $check!(t.overridden(o), concat!($p, ".dis"));
                }
                if let Some(o) = &t.farneback {
                    $check!(t.overridden(o), concat!($p, ".farneback"));
                }
                if let Some(o) = &t.onnx {
                    $check!(t.overridden(o), concat!($p, ".onnx"));
                }
            }};
        }
        macro_rules! sim_keys {
            ($s:expr, $p:expr) => {{
                let s = $s;
                size(concat!($p, ".render_width_px"), s.render_width_px)?;
                size(concat!($p, ".render_height_px"), s.render_height_px)?;
                let k = s.perception_downsample;
                if !(1..=8).contains(&k)
                    || s.render_width_px % k != 0
                    || s.render_height_px % k != 0
                    || s.render_width_px / k < 16
                    || s.render_height_px / k < 16
                {
                    return Err(ConfigError::Invalid {
                        key: concat!($p, ".perception_downsample"),
                        value: k.to_string(),
                        fix: format!(
                            "must lie in [1, 8] and divide the render size {}x{} into at least 16x16 pixels (e.g. 2 for 640x480)",
                            s.render_width_px, s.render_height_px
                        ),
                    });
                }
            }};
        }
        per_source!(sim_keys, s, "sim");
        for kind in crate::flow::FlowKind::ALL {
            let c = self.for_flow(kind);
            if c.sim.perception_downsample > 1 && c.detector.min_static_rejection > 0.0 {
                return Err(ConfigError::Invalid {
                    key: "sim.perception_downsample",
                    value: c.sim.perception_downsample.to_string(),
                    fix: format!(
                        "{kind:?}'s detector has min_static_rejection = {}, which checks each blob against the frames at the flow's own size: keep the flow at the render size (1) or set min_static_rejection to 0",
                        c.detector.min_static_rejection
                    ),
                });
            }
        }
        nonneg("sim.perception_latency_s", s.perception_latency_s)?;
        let f = &self.flow;
        pos("flow.oracle_base_sigma_px", f.oracle_base_sigma_px)?;
        pos("flow.oracle_occlusion_sigma_px", f.oracle_occlusion_sigma_px)?;
        nonneg("flow.oracle_boundary_gain", f.oracle_boundary_gain)?;
        pos("flow.dis_fb_gain", f.dis_fb_gain)?;
        pos("flow.farneback_fb_gain", f.farneback_fb_gain)?;
        if f.onnx_model_path.trim().is_empty() {
            return Err(ConfigError::Invalid {
                key: "flow.onnx_model_path",
                value: "\"\"".into(),
                fix: "give the model file, e.g. \"models/minnav_flow.onnx\"".into(),
            });
        }
        if !["cpu", "cuda", "tensorrt"].contains(&f.onnx_execution_provider.as_str()) {
            return Err(ConfigError::Invalid {
                key: "flow.onnx_execution_provider",
                value: format!("{:?}", f.onnx_execution_provider),
                fix: "must be \"cpu\", \"cuda\" or \"tensorrt\"".into(),
            });
        }
        range("flow.onnx_threads", f.onnx_threads as f64, 0.0, 256.0)?;
        range("flow.refit_min_residual", f.refit_min_residual, 0.0, 255.0)?;
        nonneg("flow.refit_min_sigma_px", f.refit_min_sigma_px)?;
        range("flow.refit_min_area_fraction", f.refit_min_area_fraction, 0.0, 1.0)?;
        range("flow.refit_max_residual_ratio", f.refit_max_residual_ratio, 0.0, 1.0)?;
        range("flow.refit_max_residual", f.refit_max_residual, 0.0, 255.0)?;
        range("flow.refit_min_distinctness", f.refit_min_distinctness, 1.0, 100.0)?;
        range("flow.refit_max_regions", f.refit_max_regions as f64, 0.0, 1000.0)?;
        range("flow.refit_search_px", f.refit_search_px, 0.0, 64.0)?;
        if !["ultrafast", "fast", "medium"].contains(&f.dis_preset.as_str()) {
            return Err(ConfigError::Invalid {
                key: "flow.dis_preset",
                value: format!("{:?}", f.dis_preset),
                fix: "must be \"ultrafast\", \"fast\" or \"medium\"".into(),
            });
        }
        macro_rules! free_space_keys {
            ($fs:expr, $p:expr) => {{
                let fs = $fs;
                pos(concat!($p, ".clear_distance_m"), fs.clear_distance_m)?;
                pos(concat!($p, ".max_sigma_px"), fs.max_sigma_px)?;
                range(concat!($p, ".min_area_fraction"), fs.min_area_fraction, 0.0, 1.0)?;
                pos(concat!($p, ".min_lateral_speed_m_s"), fs.min_lateral_speed_m_s)?;
                range(concat!($p, ".centre_depth_fraction"), fs.centre_depth_fraction, 0.05, 1.0)?;
                range(concat!($p, ".relative_fraction"), fs.relative_fraction, 0.0, 1.0)?;
                range(concat!($p, ".relative_percentile"), fs.relative_percentile, 0.0, 1.0)?;
                range(concat!($p, ".accumulate_frames"), fs.accumulate_frames as f64, 1.0, 100.0)?;
                range(concat!($p, ".baseline_frames"), fs.baseline_frames as f64, 1.0, 100.0)?;
            }};
        }
        per_source!(free_space_keys, &self.free_space, "free_space");
        let d = &self.detector;
        macro_rules! detector_keys {
            ($d:expr, $p:expr) => {{
                let d = $d;
                pos(concat!($p, ".min_flow_rad_s"), d.min_flow_rad_s)?;
                pos(concat!($p, ".min_sigma_px"), d.min_sigma_px)?;
                range(concat!($p, ".min_area_fraction"), d.min_area_fraction, 0.0, 1.0)?;
                range(concat!($p, ".consecutive_frames"), d.consecutive_frames as f64, 1.0, 10.0)?;
                pos(concat!($p, ".max_jump_norm"), d.max_jump_norm)?;
                range(concat!($p, ".relative_error"), d.relative_error, 0.0, 10.0)?;
                range(concat!($p, ".measured_relative_error"), d.measured_relative_error, 0.0, 10.0)?;
                range(concat!($p, ".min_static_depth_m"), d.min_static_depth_m, 0.0, 100.0)?;
                range(concat!($p, ".min_static_rejection"), d.min_static_rejection, 0.0, 1000.0)?;
                range(concat!($p, ".min_independent_sigmas"), d.min_independent_sigmas, 0.0, 100.0)?;
                range(concat!($p, ".max_turn_deg"), d.max_turn_deg, 0.0, 180.0)?;
                range(concat!($p, ".min_sigma_alone_px"), d.min_sigma_alone_px, 0.0, 1000.0)?;
                range(concat!($p, ".min_moving_prob"), d.min_moving_prob, 0.0, 1.0)?;
                range(concat!($p, ".moving_grow_prob"), d.moving_grow_prob, 0.0, 1.0)?;
                range(concat!($p, ".moving_run_prob"), d.moving_run_prob, 0.0, 1.0)?;
                range(
                    concat!($p, ".moving_run_extra_frames"),
                    f64::from(d.moving_run_extra_frames),
                    0.0,
                    10.0,
                )?;
                range(
                    concat!($p, ".passing_consecutive_frames"),
                    f64::from(d.passing_consecutive_frames),
                    0.0,
                    10.0,
                )?;
            }};
        }
        per_source!(detector_keys, d, "detector");
        range("detector.ignore_border_fraction", d.ignore_border_fraction, 0.0, 0.4)?;
        range("detector.min_looming_per_s", d.min_looming_per_s, 0.0, 20.0)?;
        let m = &self.memory;
        nonneg("memory.keep_s", m.keep_s)?;
        range("memory.max_direction_error_deg", m.max_direction_error_deg, 0.0, 90.0)?;
        range("memory.stride_px", m.stride_px as f64, 1.0, 64.0)?;
        macro_rules! memory_keys {
            ($m:expr, $p:expr) => {{
                let m = $m;
                pos(concat!($p, ".range_m"), m.range_m)?;
                pos(concat!($p, ".min_parallax_px"), m.min_parallax_px)?;
                range(concat!($p, ".min_parallax_sigmas"), m.min_parallax_sigmas, 0.0, 20.0)?;
                range(concat!($p, ".shadow_m"), m.shadow_m, 0.0, 2.0)?;
                range(concat!($p, ".confirm_frames"), m.confirm_frames as f64, 1.0, 50.0)?;
                range(concat!($p, ".confirm_window_s"), m.confirm_window_s, 0.0, m.keep_s.max(0.0))?;
                range(concat!($p, ".clear_margin_m"), m.clear_margin_m, 0.0, m.range_m.max(0.0))?;
                range(concat!($p, ".clear_sigmas"), m.clear_sigmas, 0.0, 10.0)?;
            }};
        }
        per_source!(memory_keys, m, "memory");
        nonneg("navigator.memory_clearance_m", self.navigator.memory_clearance_m)?;
        pos("navigator.align_pass_timeout_s", self.navigator.align_pass_timeout_s)?;
        range("navigator.align_max_rechecks", self.navigator.align_max_rechecks as f64, 0.0, 100.0)?;
        range("navigator.retreat_m", self.navigator.retreat_m, 0.0, 3.0)?;
        range("navigator.max_retreats", self.navigator.max_retreats as f64, 0.0, 100.0)?;
        nonneg("dodge.memory_clearance_m", self.dodge.memory_clearance_m)?;
        let n = &self.navigator;
        macro_rules! navigator_keys {
            ($n:expr, $p:expr) => {{
                let n = $n;
                nonneg(concat!($p, ".explore_speed_x_m_s"), n.explore_speed_x_m_s)?;
                nonneg(concat!($p, ".explore_speed_y_m_s"), n.explore_speed_y_m_s)?;
                range(concat!($p, ".frame_depth_memory_m"), n.frame_depth_memory_m, 0.0, 20.0)?;
                range(concat!($p, ".resume_altitude_within_m"), n.resume_altitude_within_m, 0.0, 1.0)?;
            }};
        }
        per_source!(navigator_keys, n, "navigator");
        pos("navigator.explore_duration_s", n.explore_duration_s)?;
        pos("navigator.align_gain_x", n.align_gain_x)?;
        nonneg("navigator.align_gain_y", n.align_gain_y)?;
        pos("navigator.align_reference_width_m", n.align_reference_width_m)?;
        range("navigator.align_max_bearing_deg", n.align_max_bearing_deg, 5.0, 90.0)?;
        pos("navigator.align_max_offset_m", n.align_max_offset_m)?;
        pos("navigator.align_tolerance_m", n.align_tolerance_m)?;
        pos("navigator.align_timeout_s", n.align_timeout_s)?;
        nonneg("navigator.align_recheck_offset_m", n.align_recheck_offset_m)?;
        pos("navigator.heading_kp_1_s", n.heading_kp_1_s)?;
        nonneg("navigator.heading_ki_1_s2", n.heading_ki_1_s2)?;
        nonneg("navigator.heading_kd", n.heading_kd)?;
        pos("navigator.heading_tolerance_deg", n.heading_tolerance_deg)?;
        pos("navigator.forward_speed_m_s", n.forward_speed_m_s)?;
        pos("navigator.forward_duration_s", n.forward_duration_s)?;
        nonneg("navigator.forward_pass_depth_m", n.forward_pass_depth_m)?;
        nonneg("navigator.forward_pass_beyond_m", n.forward_pass_beyond_m)?;
        nonneg("navigator.forward_standoff_m", n.forward_standoff_m)?;
        nonneg("navigator.forward_max_m", n.forward_max_m)?;
        nonneg("navigator.forward_coast_s", n.forward_coast_s)?;
        pos("navigator.settle_speed_m_s", n.settle_speed_m_s)?;
        pos("navigator.settle_timeout_s", n.settle_timeout_s)?;
        pos("navigator.min_altitude_m", n.min_altitude_m)?;
        if n.max_altitude_m <= n.min_altitude_m {
            return Err(ConfigError::Invalid {
                key: "navigator.max_altitude_m",
                value: n.max_altitude_m.to_string(),
                fix: format!("must exceed navigator.min_altitude_m ({})", n.min_altitude_m),
            });
        }
        let dg = &self.dodge;
        pos("dodge.accel_m_s2", dg.accel_m_s2)?;
        pos("dodge.vertical_accel_m_s2", dg.vertical_accel_m_s2)?;
        pos("dodge.duration_s", dg.duration_s)?;
        nonneg("dodge.brake_s", dg.brake_s)?;
        nonneg("dodge.boundary_margin_m", dg.boundary_margin_m)?;
        nonneg("dodge.reaction_s", dg.reaction_s)?;
        range("dodge.max_blocked_fraction", dg.max_blocked_fraction, 0.0, 1.0)?;
        range("dodge.brake_fraction", dg.brake_fraction, 0.0, 1.0)?;
        macro_rules! dodge_keys {
            ($g:expr, $p:expr) => {{
                let g = $g;
                range(concat!($p, ".backward_share"), g.backward_share, 0.0, 2.0)?;
                nonneg(concat!($p, ".backward_every_s"), g.backward_every_s)?;
                range(concat!($p, ".arrival_fall_ratio"), g.arrival_fall_ratio, 0.0, 5.0)?;
                if g.arrival_rank && g.arrival_fall_ratio <= 0.0 {
                    return Err(ConfigError::Invalid {
                        key: concat!($p, ".arrival_rank"),
                        value: "true".into(),
                        fix: format!(
                            "ranks by the arrival that {}.arrival_fall_ratio (0 here) gives: set that above 0 (0.7 for a throw arriving in about 0.6 s) or arrival_rank = false",
                            $p
                        ),
                    });
                }
            }};
        }
        per_source!(dodge_keys, dg, "dodge");
        nonneg("dodge.refractory_s", dg.refractory_s)?;
        nonneg("dodge.frame_zone_m", dg.frame_zone_m)?;
        nonneg("dodge.rim_radii", dg.rim_radii)?;
        let sv = &self.supervisor;
        pos("supervisor.max_command_age_s", sv.max_command_age_s)?;
        pos("supervisor.max_speed_m_s", sv.max_speed_m_s)?;
        pos("supervisor.max_accel_m_s2", sv.max_accel_m_s2)?;
        nonneg("supervisor.geofence_margin_m", sv.geofence_margin_m)?;
        nonneg("supervisor.brake_reaction_s", sv.brake_reaction_s)?;
        if dg.accel_m_s2 > sv.max_accel_m_s2 {
            return Err(ConfigError::Invalid {
                key: "dodge.accel_m_s2",
                value: dg.accel_m_s2.to_string(),
                fix: format!(
                    "must not exceed supervisor.max_accel_m_s2 ({}), or the supervisor rejects every dodge",
                    sv.max_accel_m_s2
                ),
            });
        }
        let b = &self.baseline;
        pos("baseline.cruise_speed_m_s", b.cruise_speed_m_s)?;
        pos("baseline.safety_radius_m", b.safety_radius_m)?;
        pos("baseline.horizon_m", b.horizon_m)?;
        pos("baseline.repulsion_distance_m", b.repulsion_distance_m)?;
        nonneg("baseline.repulsion_gain_m2_s", b.repulsion_gain_m2_s)?;
        range("baseline.tunnel_cell_m", b.tunnel_cell_m, 0.01, 0.5)?;
        range("baseline.lateral_range_m", b.lateral_range_m, b.tunnel_cell_m, 10.0)?;
        pos("baseline.lateral_gain_per_s", b.lateral_gain_per_s)?;
        pos("baseline.lateral_speed_m_s", b.lateral_speed_m_s)?;
        nonneg("baseline.lateral_free_m", b.lateral_free_m)?;
        nonneg("baseline.stop_distance_m", b.stop_distance_m)?;
        pos("baseline.slow_distance_m", b.slow_distance_m)?;
        nonneg("baseline.clearance_weight", b.clearance_weight)?;
        pos("baseline.clearance_cap_m", b.clearance_cap_m)?;
        nonneg("baseline.min_altitude_m", b.min_altitude_m)?;
        nonneg("baseline.fence_margin_m", b.fence_margin_m)?;
        pos("baseline.motion_tolerance_m", b.motion_tolerance_m)?;
        pos("baseline.dodge_miss_distance_m", b.dodge_miss_distance_m)?;
        pos("baseline.dodge_time_to_contact_s", b.dodge_time_to_contact_s)?;
        nonneg("baseline.dodge_clearance_m", b.dodge_clearance_m)?;
        nonneg("baseline.memory_s", b.memory_s)?;
        let l = &self.link;
        if let Err(e) = crate::link::Address::parse(&l.connection) {
            return Err(ConfigError::Invalid {
                key: "link.connection",
                value: format!("{:?}", l.connection),
                fix: e.to_string(),
            });
        }
        range("link.heartbeat_rate_hz", l.heartbeat_rate_hz, 0.2, 10.0)?;
        range("link.heartbeat_timeout_s", l.heartbeat_timeout_s, 1.0, 30.0)?;
        range("link.stream_rate_hz", l.stream_rate_hz, 1.0, 100.0)?;
        range("link.stream_timeout_s", l.stream_timeout_s, 0.1, 30.0)?;
        range("link.command_timeout_s", l.command_timeout_s, 0.05, 10.0)?;
        range("link.command_retries", l.command_retries as f64, 0.0, 10.0)?;
        range("link.takeoff_altitude_m", l.takeoff_altitude_m, 0.3, 20.0)?;
        pos("link.takeoff_timeout_s", l.takeoff_timeout_s)?;
        nonneg("link.airborne_min_altitude_m", l.airborne_min_altitude_m)?;
        if l.airborne_min_altitude_m >= l.takeoff_altitude_m {
            return Err(ConfigError::Invalid {
                key: "link.airborne_min_altitude_m",
                value: l.airborne_min_altitude_m.to_string(),
                fix: format!("must be below link.takeoff_altitude_m ({})", l.takeoff_altitude_m),
            });
        }
        pos("link.reconnect_interval_s", l.reconnect_interval_s)?;
        let fl = &self.fly;
        if fl.camera_source.trim().is_empty() {
            return Err(ConfigError::Invalid {
                key: "fly.camera_source",
                value: "\"\"".into(),
                fix: "give a V4L2 device index (0) or path (/dev/video0), a GStreamer pipeline ending in appsink, or a video file".into(),
            });
        }
        range("fly.perception_downsample", fl.perception_downsample as f64, 1.0, 8.0)?;
        if self.camera.width_px / fl.perception_downsample < 16 || self.camera.height_px / fl.perception_downsample < 16 {
            return Err(ConfigError::Invalid {
                key: "fly.perception_downsample",
                value: fl.perception_downsample.to_string(),
                fix: format!(
                    "camera.width_px / height_px ({} x {}) divided by it must stay at least 16 px",
                    self.camera.width_px, self.camera.height_px
                ),
            });
        }
        range("fly.control_rate_hz", fl.control_rate_hz, 2.0, 200.0)?;
        if 1.0 / fl.control_rate_hz >= self.vehicle.guided_timeout_s / 3.0 {
            return Err(ConfigError::Invalid {
                key: "fly.control_rate_hz",
                value: fl.control_rate_hz.to_string(),
                fix: format!(
                    "setpoints must repeat well inside GUID_TIMEOUT (vehicle.guided_timeout_s = {} s): use at least {} Hz",
                    self.vehicle.guided_timeout_s,
                    (3.0 / self.vehicle.guided_timeout_s).ceil()
                ),
            });
        }
        range("fly.percept_timeout_s", fl.percept_timeout_s, 0.05, 10.0)?;
        nonneg("fly.land_after_s", fl.land_after_s)?;
        pos("fly.goal_distance_m", fl.goal_distance_m)?;
        nonneg("fly.shutdown_hover_s", fl.shutdown_hover_s)?;
        pos("fly.geofence_radius_m", fl.geofence_radius_m)?;
        nonneg("fly.geofence_min_altitude_m", fl.geofence_min_altitude_m)?;
        if fl.geofence_max_altitude_m <= fl.geofence_min_altitude_m + 2.0 * self.supervisor.geofence_margin_m {
            return Err(ConfigError::Invalid {
                key: "fly.geofence_max_altitude_m",
                value: fl.geofence_max_altitude_m.to_string(),
                fix: format!(
                    "must exceed fly.geofence_min_altitude_m ({}) by more than twice supervisor.geofence_margin_m ({})",
                    fl.geofence_min_altitude_m, self.supervisor.geofence_margin_m
                ),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped config with `table` (a header and its keys) added: into the shipped table of
    /// that name where there is one (TOML allows a table, and a key in it, once), replacing the
    /// keys it sets, else at the end.
    fn shipped_with(table: &str) -> String {
        let base = include_str!("../config/default.toml");
        let (header, keys) = table.split_once('\n').unwrap_or((table, ""));
        let key = |l: &str| l.split('=').next().unwrap().trim().to_string();
        let set: Vec<String> = keys.lines().map(key).collect();
        let lines: Vec<&str> = base.lines().collect();
        let Some(i) = lines.iter().position(|l| l.split('#').next().unwrap().trim() == header) else {
            return format!("{base}\n{table}\n");
        };
        let end = (i + 1..lines.len()).find(|&j| lines[j].starts_with('[')).unwrap_or(lines.len());
        let kept = lines[i + 1..end].iter().filter(|l| !set.contains(&key(l)));
        let out: Vec<&str> = lines[..=i]
            .iter()
            .copied()
            .chain(keys.lines())
            .chain(kept.copied())
            .chain(lines[end..].iter().copied())
            .collect();
        out.join("\n") + "\n"
    }

    #[test]
    fn default_config_is_valid() {
        let c = Config::default_config();
        assert_eq!(c.camera.width_px, 640);
    }

    #[test]
    fn unknown_key_is_rejected_with_its_name() {
        let text = include_str!("../config/default.toml").replace("[camera]", "[camera]\nwidht_px = 3");
        let e = Config::from_toml_str(&text, "x.toml").unwrap_err().to_string();
        assert!(e.contains("widht_px"), "{e}");
    }

    #[test]
    fn invalid_value_names_key_and_fix() {
        let text = include_str!("../config/default.toml").replace("clear_distance_m = ", "clear_distance_m = -1.0 #");
        let e = Config::from_toml_str(&text, "x.toml").unwrap_err().to_string();
        assert!(e.contains("free_space.clear_distance_m") && e.contains("> 0"), "{e}");
    }

    #[test]
    fn the_corgi210_config_is_valid_and_flies_over_serial() {
        let c = Config::from_toml_str(include_str!("../config/corgi210.toml"), "config/corgi210.toml").unwrap();
        assert_eq!(
            crate::link::Address::parse(&c.link.connection).unwrap(),
            crate::link::Address::Serial {
                device: "/dev/ttyTHS1".into(),
                baud: 921600
            }
        );
        assert!(c.fly.camera_source.contains("appsink"));
        // Everything else is the shipped default's: a key that changes there changes here.
        let mut d = Config::default_config();
        (d.link, d.fly) = (c.link.clone(), c.fly.clone());
        d.flow.onnx_execution_provider = c.flow.onnx_execution_provider.clone();
        assert_eq!(
            c, d,
            "config/corgi210.toml differs from config/default.toml beyond [link], [fly] and flow.onnx_execution_provider"
        );
    }

    #[test]
    fn the_fuzz_corpus_config_is_valid_and_makes_tiny_flights() {
        let c = Config::from_toml_str(include_str!("../fuzz/small.toml"), "fuzz/small.toml").unwrap();
        assert_eq!((c.sim.render_width_px, c.sim.render_height_px, c.sim.time_limit_s), (24, 16, 0.6));
    }

    #[test]
    fn link_and_fly_keys_are_validated() {
        let text = include_str!("../config/default.toml").replace("connection = \"udpin:0.0.0.0:14550\"", "connection = \"udp:1.2.3.4\"");
        let e = Config::from_toml_str(&text, "x.toml").unwrap_err().to_string();
        assert!(e.contains("link.connection") && e.contains("Fix:"), "{e}");
        let text = include_str!("../config/default.toml").replace("control_rate_hz = 20.0", "control_rate_hz = 0.5");
        let e = Config::from_toml_str(&text, "x.toml").unwrap_err().to_string();
        assert!(e.contains("fly.control_rate_hz"), "{e}");
        let text = include_str!("../config/default.toml").replace("goal_action = \"hover\"", "goal_action = \"rtl\"");
        let e = Config::from_toml_str(&text, "x.toml").unwrap_err().to_string();
        assert!(e.contains("goal_action") || e.contains("rtl"), "{e}");
    }

    #[test]
    fn the_looming_cue_is_used_only_with_the_flow_sources_listed() {
        use crate::flow::FlowKind;
        let c = Config::default_config();
        assert!(c.detector.min_looming_per_s > 0.0);
        assert_eq!(c.for_flow(FlowKind::Oracle).detector, c.detector);
        assert_eq!(c.for_flow(FlowKind::Dis).detector.min_looming_per_s, 0.0);
        // Nothing else changes.
        let mut off = c.for_flow(FlowKind::Dis);
        off.detector.min_looming_per_s = c.detector.min_looming_per_s;
        assert_eq!(off, c);
        let text =
            include_str!("../config/default.toml").replace("looming_flow_sources = [\"oracle\"]", "looming_flow_sources = [\"dls\"]");
        let e = Config::from_toml_str(&text, "x.toml").unwrap_err().to_string();
        assert!(
            e.contains("looming_flow_sources") && e.contains("dls") && e.contains("oracle"),
            "{e}"
        );
    }

    #[test]
    fn memory_keys_of_one_flow_source_replace_the_common_ones_for_that_source_only() {
        use crate::flow::FlowKind;
        let with = |table: &str| Config::from_toml_str(&shipped_with(table), "x.toml");
        let c = with("[memory.onnx]\nmin_parallax_sigmas = 2.5\nclear_margin_m = 0.4").unwrap();
        let onnx = c.for_flow(FlowKind::Onnx).memory;
        assert_eq!((onnx.min_parallax_sigmas, onnx.clear_margin_m), (2.5, 0.4));
        assert_eq!(onnx.range_m, c.memory.range_m, "keys left out stay");
        for other in [FlowKind::Oracle, FlowKind::Dis, FlowKind::Farneback] {
            assert_eq!(c.for_flow(other).memory.clear_margin_m, c.memory.clear_margin_m);
        }
        // Checked like the key it replaces, under its own name, against the source's own keys.
        let e = with("[memory.dis]\nclear_sigmas = -1.0").unwrap_err().to_string();
        assert!(e.contains("memory.dis.clear_sigmas"), "{e}");
        let e = with("[memory.onnx]\nrange_m = 0.5\nclear_margin_m = 1.0").unwrap_err().to_string();
        assert!(e.contains("memory.onnx.clear_margin_m"), "{e}");
        let e = with("[memory.onnx]\nkeep_s = 2.0").unwrap_err().to_string();
        assert!(e.contains("keep_s"), "{e}");
    }

    #[test]
    fn sim_keys_of_one_flow_source_set_the_render_size_for_that_source_only() {
        use crate::flow::FlowKind;
        use crate::sim::runner::Method;
        let with = |table: &str| Config::from_toml_str(&shipped_with(table), "x.toml");
        let c = with("[sim.dis]\nrender_width_px = 480").unwrap();
        let dis = Method::MinNav {
            flow: FlowKind::Dis,
            explore: true,
        };
        let s = dis.sim_config(&c);
        assert_eq!(
            (s.render_width_px, s.render_height_px),
            (480, c.sim.render_height_px),
            "keys left out stay"
        );
        assert_eq!(c.for_flow(FlowKind::Dis).sim.render_width_px, 480);
        for other in [FlowKind::Oracle, FlowKind::Farneback] {
            assert_eq!(c.for_flow(other).sim.render_width_px, c.sim.render_width_px);
        }
        assert_eq!(Method::DepthBaseline.sim_config(&c).render_width_px, c.sim.render_width_px);
        // Checked like the key it replaces, under its own name; other keys are refused.
        let e = with("[sim.dis]\nrender_height_px = 8").unwrap_err().to_string();
        assert!(e.contains("sim.dis.render_height_px"), "{e}");
        let e = with("[sim.dis]\ntime_limit_s = 5.0").unwrap_err().to_string();
        assert!(e.contains("time_limit_s"), "{e}");
    }

    #[test]
    fn perception_downsample_divides_the_render_size_and_is_set_per_flow_source() {
        use crate::flow::FlowKind;
        let with = |table: &str| Config::from_toml_str(&shipped_with(table), "x.toml");
        let c = with("[sim.onnx]\nrender_width_px = 640\nrender_height_px = 480\nperception_downsample = 2").unwrap();
        assert_eq!(c.for_flow(FlowKind::Onnx).sim.perception_downsample, 2);
        assert_eq!(
            c.for_flow(FlowKind::Oracle).sim.perception_downsample,
            1,
            "the others stay at the render size"
        );
        for (table, named) in [
            (
                "[sim.onnx]\nrender_width_px = 640\nperception_downsample = 3",
                "sim.onnx.perception_downsample",
            ),
            ("[sim.onnx]\nperception_downsample = 0", "sim.onnx.perception_downsample"),
            ("[sim.onnx]\nperception_downsample = 16", "sim.onnx.perception_downsample"),
        ] {
            let e = with(table).unwrap_err().to_string();
            assert!(e.contains(named), "{table}: {e}");
        }
        // The detector's check against the frames needs the flow at their size.
        let mut c = c;
        c.detector.min_static_rejection = 1.5;
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("sim.perception_downsample") && e.contains("min_static_rejection"), "{e}");
        c.sim.onnx = None;
        assert!(c.validate().is_ok());
    }

    #[test]
    fn free_space_baseline_of_one_flow_source_replaces_the_common_one_for_that_source_only() {
        use crate::flow::FlowKind;
        let with = |table: &str| Config::from_toml_str(&shipped_with(table), "x.toml");
        let c = with("[free_space.dis]\nbaseline_frames = 3").unwrap();
        assert_eq!(c.for_flow(FlowKind::Dis).free_space.baseline_frames, 3);
        assert_eq!(
            c.for_flow(FlowKind::Dis).free_space.clear_distance_m,
            c.free_space.clear_distance_m,
            "keys left out stay"
        );
        for other in [FlowKind::Oracle, FlowKind::Farneback] {
            assert_eq!(c.for_flow(other).free_space.baseline_frames, c.free_space.baseline_frames);
        }
        let e = with("[free_space.onnx]\nbaseline_frames = 0").unwrap_err().to_string();
        assert!(e.contains("free_space.onnx.baseline_frames"), "{e}");
        let e = with("[free_space.onnx]\nclear_distance_m = 2.0").unwrap_err().to_string();
        assert!(e.contains("clear_distance_m"), "{e}");
    }

    #[test]
    fn navigator_and_dodge_keys_of_one_flow_source_replace_the_common_ones_for_that_source_only() {
        use crate::flow::FlowKind;
        let with = |table: &str| Config::from_toml_str(&shipped_with(table), "x.toml");
        let c = with("[navigator.onnx]\nexplore_speed_x_m_s = 0.75").unwrap();
        let c = Config::from_toml_str(
            &format!("{}\n[dodge.onnx]\nbackward_share = 0.25\n", toml::to_string(&c).unwrap()),
            "x.toml",
        )
        .unwrap();
        let onnx = c.for_flow(FlowKind::Onnx);
        assert_eq!((onnx.navigator.explore_speed_x_m_s, onnx.dodge.backward_share), (0.75, 0.25));
        assert_eq!(
            onnx.navigator.explore_speed_y_m_s, c.navigator.explore_speed_y_m_s,
            "keys left out stay"
        );
        assert_eq!(onnx.dodge.backward_every_s, c.dodge.backward_every_s, "keys left out stay");
        for other in [FlowKind::Oracle, FlowKind::Dis, FlowKind::Farneback] {
            let o = c.for_flow(other);
            assert_eq!(o.navigator.explore_speed_x_m_s, c.navigator.explore_speed_x_m_s);
            assert_eq!(o.dodge.backward_share, c.dodge.backward_share);
        }
        // Checked like the key it replaces, under its own name; other keys are refused.
        let e = with("[navigator.dis]\nexplore_speed_y_m_s = -0.1").unwrap_err().to_string();
        assert!(e.contains("navigator.dis.explore_speed_y_m_s"), "{e}");
        let e = with("[dodge.onnx]\nbackward_share = 3.0").unwrap_err().to_string();
        assert!(e.contains("dodge.onnx.backward_share"), "{e}");
        let e = with("[dodge.onnx]\narrival_fall_ratio = -0.5").unwrap_err().to_string();
        assert!(e.contains("dodge.onnx.arrival_fall_ratio"), "{e}");
        let e = with("[dodge.onnx]\narrival_rank = true").unwrap_err().to_string();
        assert!(e.contains("dodge.onnx.arrival_rank") && e.contains("arrival_fall_ratio"), "{e}");
        let ranked = with("[dodge.onnx]\narrival_rank = true\narrival_fall_ratio = 0.7").unwrap();
        let onnx = ranked.for_flow(FlowKind::Onnx).dodge;
        assert!(onnx.arrival_rank && !ranked.for_flow(FlowKind::Oracle).dodge.arrival_rank);
        let e = with("[dodge.onnx]\naccel_m_s2 = 2.0").unwrap_err().to_string();
        assert!(e.contains("accel_m_s2"), "{e}");
    }

    #[test]
    fn detector_keys_of_one_flow_source_replace_the_common_ones_for_that_source_only() {
        use crate::flow::FlowKind;
        let base = include_str!("../config/default.toml");
        let with = |table: &str| Config::from_toml_str(&shipped_with(table), "x.toml");
        let c = with("[detector.onnx]\nmin_sigma_px = 2.5\nrelative_error = 0.3").unwrap();
        let onnx = c.for_flow(FlowKind::Onnx).detector;
        assert_eq!((onnx.min_sigma_px, onnx.relative_error), (2.5, 0.3));
        assert_eq!(onnx.min_flow_rad_s, c.detector.min_flow_rad_s, "keys left out stay");
        let plain = Config::default_config();
        for other in [FlowKind::Oracle, FlowKind::Dis, FlowKind::Farneback] {
            assert_eq!(c.for_flow(other).detector.min_sigma_px, plain.for_flow(other).detector.min_sigma_px);
        }
        // An override is checked like the key it replaces, under its own name.
        let e = with("[detector.dis]\nmin_sigma_px = -1.0").unwrap_err().to_string();
        assert!(e.contains("detector.dis.min_sigma_px"), "{e}");
        let e = with("[detector.dis]\nmin_sigma = 2.0").unwrap_err().to_string();
        assert!(e.contains("min_sigma"), "{e}");
        // Configs written before these keys read as before.
        let newer = [
            "relative_error",
            "measured_relative_error",
            "ignore_leaving_view",
            "track_every_blob",
            "min_static_depth_m",
            "min_static_rejection",
            "min_independent_sigmas",
            "max_turn_deg",
            "min_sigma_alone_px",
            "min_moving_prob",
            "moving_grow_prob",
            "moving_run_prob",
            "moving_run_extra_frames",
            "passing_consecutive_frames",
            "velocity_from_track",
            "static_rejection_passing_only",
            "refit_",
            "retreat_when_cut",
            "forward_max_m",
            "rim_radii",
            "rim_outline",
            "arrival_fall_ratio",
            "arrival_rank",
            "resume_altitude_within_m",
            "accumulate_frames",
            "baseline_frames",
            "oracle_for",
            "oracle_motion",
            "from_summed_flow",
            "confirm_frames",
            "confirm_window_s",
            "min_parallax_sigmas",
            "clear_margin_m",
            "clear_sigmas",
        ];
        let old = base
            .lines()
            .filter(|l| !newer.iter().any(|k| l.starts_with(k)))
            .collect::<Vec<_>>()
            .join("\n");
        let o = Config::from_toml_str(&old, "old.toml").unwrap();
        assert_eq!((o.detector.relative_error, o.free_space.accumulate_frames), (0.0, 1));
        assert_eq!(o.detector.measured_relative_error, 0.0);
        assert!(!o.detector.ignore_leaving_view && !o.detector.track_every_blob);
        assert_eq!((o.detector.min_static_depth_m, o.detector.min_static_rejection), (0.0, 0.0));
        assert_eq!((o.detector.min_independent_sigmas, o.detector.max_turn_deg), (0.0, 0.0));
        assert_eq!(o.detector.min_sigma_alone_px, 0.0);
        assert_eq!((o.detector.min_moving_prob, o.detector.moving_grow_prob), (0.0, 0.0));
        assert_eq!((o.detector.moving_run_prob, o.detector.moving_run_extra_frames), (0.0, 0));
        assert_eq!(o.detector.passing_consecutive_frames, 0);
        assert!(!o.detector.velocity_from_track);
        assert!(!o.detector.static_rejection_passing_only);
        assert_eq!((o.dodge.rim_radii, o.dodge.rim_outline), (0.0, false));
        assert_eq!((o.dodge.arrival_fall_ratio, o.dodge.arrival_rank), (0.0, false));
        assert_eq!(o.navigator.resume_altitude_within_m, 0.0);
        assert!(o.flow.refit_sources.is_empty() && o.flow.refit_max_regions == 8);
        assert_eq!(o.flow.refit_search_px, 8.0);
        assert_eq!(o.free_space.baseline_frames, 1);
        assert!(o.sim.oracle_for.is_empty() && !o.memory.from_summed_flow && !o.sim.oracle_motion);
        assert_eq!((o.memory.confirm_frames, o.memory.confirm_window_s), (1, 0.0));
        assert_eq!((o.memory.clear_margin_m, o.memory.clear_sigmas), (0.0, 2.0));
        assert_eq!(o.memory.min_parallax_sigmas, 0.0);
        assert!(!o.navigator.retreat_when_cut);
        assert_eq!(o.navigator.forward_max_m, 0.0);
        let onnx = o.for_flow(FlowKind::Onnx);
        assert!(!onnx.detector.ignore_leaving_view && !onnx.detector.track_every_blob);
        assert_eq!((onnx.memory.clear_margin_m, onnx.memory.min_parallax_sigmas), (0.0, 0.0));
        // The shipped defaults are those values but for the keys the network's flow flies
        // better with (models/MODEL_CARD.md, "The network's keys as the defaults").
        let mut shipped = o.clone();
        shipped.flow.refit_sources = vec![FlowKind::Onnx];
        shipped.navigator.retreat_when_cut = true;
        (shipped.dodge.rim_radii, shipped.dodge.rim_outline) = (1.0, true);
        shipped.detector.onnx = Some(DetectorOverride {
            ignore_leaving_view: Some(true),
            track_every_blob: Some(true),
            min_moving_prob: Some(0.99),
            passing_consecutive_frames: Some(1),
            ..Default::default()
        });
        shipped.memory.onnx = Some(MemoryOverride {
            min_parallax_sigmas: Some(2.0),
            clear_margin_m: Some(0.3),
            clear_sigmas: Some(0.0),
            ..Default::default()
        });
        assert_eq!(shipped, plain);
        // The resolved keys, without the network's own tables they carry.
        let resolved = |mut c: Config| {
            (c.detector.onnx, c.memory.onnx) = (None, None);
            (c.detector, c.memory)
        };
        for kind in [FlowKind::Oracle, FlowKind::Dis, FlowKind::Farneback] {
            assert_eq!(
                resolved(o.for_flow(kind)),
                resolved(plain.for_flow(kind)),
                "{kind:?} keeps its keys"
            );
        }
    }

    #[test]
    fn keys_only_the_simulator_implements_are_named_with_their_fix() {
        let mut c = Config::default_config();
        assert_eq!(c.simulator_only_keys(), Ok(()));
        // Estimated onboard and recorded too.
        c.free_space.baseline_frames = 5;
        assert_eq!(c.simulator_only_keys(), Ok(()));
        c.sim.oracle_for = vec![PerceptionPart::Detector];
        let e = c.simulator_only_keys().unwrap_err();
        assert!(e.contains("sim.oracle_for") && e.contains("[]"), "{e}");
        c.sim.oracle_for.clear();
        c.sim.oracle_motion = true;
        let e = c.simulator_only_keys().unwrap_err();
        assert!(e.contains("sim.oracle_motion") && e.contains("false"), "{e}");
        c.sim.oracle_motion = false;
        c.detector.min_static_rejection = 1.5;
        let e = c.simulator_only_keys().unwrap_err();
        assert!(
            e.contains("[detector] min_static_rejection = 1.5") && e.contains("set it to 0"),
            "{e}"
        );
        // Set for one flow source only, it is named there.
        let c = Config::from_toml_str(&shipped_with("[detector.onnx]\nmin_static_rejection = 2.0"), "x.toml").unwrap();
        let e = c.simulator_only_keys().unwrap_err();
        assert!(e.contains("[detector.onnx] min_static_rejection = 2"), "{e}");
        let bad = include_str!("../config/default.toml").replace("oracle_for = []", "oracle_for = [\"detectr\"]");
        let e = Config::from_toml_str(&bad, "x.toml").unwrap_err().to_string();
        assert!(e.contains("detectr") && e.contains("free_space"), "{e}");
    }

    #[test]
    fn missing_file_says_how_to_fix() {
        let e = Config::load(Path::new("/nonexistent/minnav.toml")).unwrap_err().to_string();
        assert!(e.contains("--config"), "{e}");
    }
}
