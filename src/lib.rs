//! MinNav: minimalist monocular navigation for tiny quadrotors (optical flow + uncertainty,
//! active exploration, dodge reflex).
//!
//! # Layout
//! - [`config`]: typed TOML configuration, units in key names, validated.
//! - [`geometry`]: camera / body FRD / local NED frames, intrinsics, the motion field (Eq. 1).
//! - [`flow`]: `FlowField` and the `FlowEstimator` trait; `oracle` (simulator truth) and `dis`;
//!   Middlebury `.flo` files (`flow::flo`).
//! - [`dataset`]: `minnav gen-data`: image pairs with exact flow from a FlyingChairs-like 2-D
//!   generator and from the simulator's 3-D scenes, augmented, in the Middlebury layout.
//! - [`perception`]: free space (largest low-flow region) and the dynamic-obstacle detector.
//! - [`control`]: navigator (explore / align / forward), dodge planner, supervisor, setpoints.
//! - [`baseline`]: the metric-depth reference planner.
//! - [`sim`]: scenarios, scene, renderer, vehicle, closed-loop runner, plots, and the autopilot
//!   test double (`sim::autopilot`).
//! - [`bench`]: the benchmark suite over seeds and methods.
//! - [`link`]: ArduCopter Guided over MAVLink 2: codec, sans-I/O session, safety guard, I/O edge.
//! - [`app`]: the real-time driver of `fly` and `sitl` (tokio; camera and inference threads).
//! - [`record`]: MCAP flight recorder (Foxglove schemas), reader and `replay --info`.
//!
//! Perception, control and the simulator core are pure: inputs and `now` in, outputs out.

pub mod app;
pub mod baseline;
pub mod bench;
pub mod config;
pub mod control;
pub mod dataset;
pub mod flow;
pub mod geometry;
pub mod link;
pub mod perception;
pub mod record;
pub mod sim;
