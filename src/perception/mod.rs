//! Motif classification from flow + uncertainty, pure (no I/O, time passed in):
//! [`free_space`] (largest low-flow region after an exploratory move) and [`detector`]
//! (high flow AND high uncertainty on consecutive frames = moving obstacle), and the near
//! points flow parallax gives depth to ([`parallax`]), for a short [`memory`] of what left the view.

pub mod detector;
pub mod free_space;
pub mod memory;
pub mod parallax;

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
    /// A camera translating at `velocity_cam_m_s` (its own frame) without turning.
    pub fn translating(velocity_cam_m_s: nalgebra::Vector3<f64>) -> Self {
        Self {
            velocity_cam_m_s,
            omega_cam_rad_s: nalgebra::Vector3::zeros(),
        }
    }

    /// Pixel `(c, r)` displaced by `(du, dv)` pixels over `dt_s`, with the camera's rotation over
    /// that interval removed exactly (the second frame's ray turned back into the first frame's
    /// orientation): what is left is the translational displacement, in pixels.
    pub fn derotate(&self, k: &crate::geometry::Intrinsics, c: f64, r: f64, du: f64, dv: f64, dt_s: f64) -> [f64; 2] {
        self.derotator(k, dt_s).apply(c, r, du, dv)
    }

    /// [`EgoMotion::derotate`] for many pixels of one flow interval: the rotation is computed
    /// once.
    pub fn derotator(&self, k: &crate::geometry::Intrinsics, dt_s: f64) -> Derotator {
        Derotator {
            rot: *nalgebra::Rotation3::new(self.omega_cam_rad_s * dt_s).matrix(),
            k: *k,
        }
    }

    /// Speed in the camera's x-y plane: what makes flow proportional to inverse depth.
    pub fn lateral_speed_m_s(&self) -> f64 {
        self.velocity_cam_m_s.x.hypot(self.velocity_cam_m_s.y)
    }
}

/// The camera's rotation over one flow interval, ready to remove from many pixels.
#[derive(Clone, Copy, Debug)]
pub struct Derotator {
    rot: nalgebra::Matrix3<f64>,
    k: crate::geometry::Intrinsics,
}

impl Derotator {
    /// See [`EgoMotion::derotate`].
    #[inline]
    pub fn apply(&self, c: f64, r: f64, du: f64, dv: f64) -> [f64; 2] {
        let (k, m) = (&self.k, &self.rot);
        let xb = k.normalise(c + du, r + dv);
        let rz = m[(2, 0)] * xb.x + m[(2, 1)] * xb.y + m[(2, 2)];
        if rz <= 1e-6 {
            return [du, dv];
        }
        let rx = m[(0, 0)] * xb.x + m[(0, 1)] * xb.y + m[(0, 2)];
        let ry = m[(1, 0)] * xb.x + m[(1, 1)] * xb.y + m[(1, 2)];
        let xa = k.normalise(c, r);
        [(rx / rz - xa.x) * k.fx, (ry / rz - xa.y) * k.fy]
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Intrinsics;

    #[test]
    fn derotator_removes_a_pure_rotation() {
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let ego = EgoMotion {
            velocity_cam_m_s: Vector3::zeros(),
            omega_cam_rad_s: Vector3::new(0.4, -1.1, 0.7),
        };
        let dt = 0.05;
        let rot = nalgebra::Rotation3::new(ego.omega_cam_rad_s * dt);
        let d = ego.derotator(&k, dt);
        for (c, r) in [(10.5, 7.5), (80.0, 60.0), (150.5, 110.5)] {
            // Where a static, infinitely far point at pixel (c, r) appears after the rotation:
            // the first frame's ray seen from the rotated camera.
            let x = k.normalise(c, r);
            let ray = rot.inverse() * Vector3::new(x.x, x.y, 1.0);
            let p = k.project(&ray).unwrap();
            let [u, v] = d.apply(c, r, p.x - c, p.y - r);
            assert!(u.abs() < 1e-9 && v.abs() < 1e-9, "({c}, {r}): left ({u}, {v})");
            // The one-pixel form gives the same.
            let [u2, v2] = ego.derotate(&k, c, r, p.x - c, p.y - r, dt);
            assert!((u2 - u).abs() < 1e-12 && (v2 - v).abs() < 1e-12);
        }
    }
}
