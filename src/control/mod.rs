//! Control, pure (inputs and `now` in, setpoints out): the explore / align / forward
//! [`navigator`], the [`dodge`] planner and the [`supervisor`] that arbitrates and checks every
//! setpoint before it leaves.

pub mod dodge;
pub mod navigator;
pub mod pilot;
pub mod setpoint;
pub mod supervisor;

use crate::geometry::Pose;
use nalgebra::{Point3, UnitQuaternion, Vector3};

/// What the autopilot (or the simulator) reports, valid at `t`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VehicleState {
    pub t: f64,
    pub position_ned_m: Point3<f64>,
    pub velocity_ned_m_s: Vector3<f64>,
    pub attitude: UnitQuaternion<f64>,
}

impl VehicleState {
    pub fn yaw(&self) -> f64 {
        self.attitude.euler_angles().2
    }

    pub fn altitude_m(&self) -> f64 {
        -self.position_ned_m.z
    }

    pub fn pose(&self) -> Pose {
        Pose::new(self.position_ned_m, self.attitude)
    }
}

/// The goal: fly `distance_m` from `start` along heading `heading_rad`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Goal {
    pub start: Point3<f64>,
    pub heading_rad: f64,
    pub distance_m: f64,
}

impl Goal {
    pub fn progress_m(&self, p: &Point3<f64>) -> f64 {
        let d = p - self.start;
        d.x * self.heading_rad.cos() + d.y * self.heading_rad.sin()
    }

    pub fn reached(&self, p: &Point3<f64>) -> bool {
        self.progress_m(p) >= self.distance_m
    }
}

/// Axis-aligned box in local NED that setpoints must keep the vehicle inside.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Geofence {
    pub min: Point3<f64>,
    pub max: Point3<f64>,
}

impl Geofence {
    /// Distance to the nearest face (negative outside).
    pub fn margin(&self, p: &Point3<f64>) -> f64 {
        (0..3)
            .map(|i| (p[i] - self.min[i]).min(self.max[i] - p[i]))
            .fold(f64::INFINITY, f64::min)
    }
}
