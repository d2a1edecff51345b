//! Motif classification from flow + uncertainty, pure (no I/O, time passed in):
//! [`free_space`] (largest low-flow region after an exploratory move) and [`detector`]
//! (high flow AND high uncertainty on consecutive frames = moving obstacle).

pub mod detector;
pub mod free_space;

use nalgebra::Vector3;

/// The camera's motion over a flow interval, from telemetry (velocity) and the gyro.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EgoMotion {
    /// Mean camera velocity over the interval, camera frame, m/s.
    pub velocity_cam_m_s: Vector3<f64>,
    /// Mean angular velocity, camera frame, rad/s.
    pub omega_cam_rad_s: Vector3<f64>,
}

impl EgoMotion {
    /// Pixel `(c, r)` displaced by `(du, dv)` pixels over `dt_s`, with the camera's rotation over
    /// that interval removed exactly (the second frame's ray turned back into the first frame's
    /// orientation): what is left is the translational displacement, in pixels.
    pub fn derotate(&self, k: &crate::geometry::Intrinsics, c: f64, r: f64, du: f64, dv: f64, dt_s: f64) -> [f64; 2] {
        let rot = nalgebra::Rotation3::new(self.omega_cam_rad_s * dt_s);
        let xb = k.normalise(c + du, r + dv);
        let ray = rot * Vector3::new(xb.x, xb.y, 1.0);
        if ray.z <= 1e-6 {
            return [du, dv];
        }
        let xa = k.normalise(c, r);
        [(ray.x / ray.z - xa.x) * k.fx, (ray.y / ray.z - xa.y) * k.fy]
    }

    /// Speed in the camera's x-y plane: what makes flow proportional to inverse depth.
    pub fn lateral_speed_m_s(&self) -> f64 {
        self.velocity_cam_m_s.x.hypot(self.velocity_cam_m_s.y)
    }
}

/// Median of a sample (NaN-free input).
pub(crate) fn median(mut xs: Vec<f32>) -> f32 {
    if xs.is_empty() {
        return 0.0;
    }
    let mid = xs.len() / 2;
    xs.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    xs[mid]
}
