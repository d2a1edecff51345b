//! Closed-loop simulator: scenario format and generator, scene, renderer (image, depth, exact
//! flow), vehicle dynamics, the virtual-time runner, and plots. Nothing here does I/O except
//! the plot writer's caller.

pub mod autopilot;
pub mod frames;
pub mod pairs;
pub mod plot;
pub mod render;
pub mod response;
pub mod rng;
pub mod runner;
pub mod scenario;
pub mod scene;
pub mod vehicle;
