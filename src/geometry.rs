//! Frames and conversions. Every conversion between the camera frame, the body frame (FRD) and
//! the local NED world frame lives here and is tested once.
//!
//! - camera: x right, y down, z forward (optical axis); pixel (u, v) with u to the right.
//! - body FRD: x forward, y right, z down.
//! - world: local NED, x north, y east, z down. In the simulator the corridor axis is world x.

use nalgebra::{Matrix3, Point3, Rotation3, UnitQuaternion, Vector2, Vector3};

/// Standard gravity, m/s^2.
pub const GRAVITY_M_S2: f64 = 9.80665;

/// Rotation taking camera-frame vectors to body-frame vectors (camera rigidly looking forward).
pub fn rot_body_from_camera() -> Rotation3<f64> {
    // Columns: camera x (right) = body y; camera y (down) = body z; camera z (forward) = body x.
    Rotation3::from_matrix_unchecked(Matrix3::new(
        0.0, 0.0, 1.0, //
        1.0, 0.0, 0.0, //
        0.0, 1.0, 0.0,
    ))
}

/// Vehicle pose: position in local NED and attitude (body FRD to NED).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub position_ned_m: Point3<f64>,
    pub attitude: UnitQuaternion<f64>,
}

impl Pose {
    pub fn new(position_ned_m: Point3<f64>, attitude: UnitQuaternion<f64>) -> Self {
        Self { position_ned_m, attitude }
    }

    /// Rotation taking camera vectors to NED.
    pub fn rot_world_from_camera(&self) -> Rotation3<f64> {
        self.attitude.to_rotation_matrix() * rot_body_from_camera()
    }

    /// A NED point expressed in the camera frame.
    pub fn world_to_camera(&self, p_ned: &Point3<f64>) -> Vector3<f64> {
        self.rot_world_from_camera().inverse() * (p_ned - self.position_ned_m)
    }

    /// A camera-frame vector expressed in NED.
    pub fn camera_vec_to_world(&self, v_cam: &Vector3<f64>) -> Vector3<f64> {
        self.rot_world_from_camera() * v_cam
    }

    pub fn yaw_rad(&self) -> f64 {
        self.attitude.euler_angles().2
    }
}

/// Attitude of a multirotor whose thrust produces acceleration `accel_ned` (gravity excluded,
/// i.e. the kinematic acceleration) at heading `yaw_rad`: the body z axis points opposite the
/// specific force, so the airframe tilts into the acceleration.
pub fn attitude_from_accel(accel_ned: &Vector3<f64>, yaw_rad: f64) -> UnitQuaternion<f64> {
    let specific = accel_ned - Vector3::new(0.0, 0.0, GRAVITY_M_S2);
    let z_b = -specific.normalize();
    // Heading direction projected orthogonal to z_b.
    let heading = Vector3::new(yaw_rad.cos(), yaw_rad.sin(), 0.0);
    let y_b = z_b.cross(&heading).normalize();
    let x_b = y_b.cross(&z_b);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x_b, y_b, z_b])))
}

/// Pinhole intrinsics at one resolution.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    pub width: usize,
    pub height: usize,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// Square pixels from a horizontal field of view.
    pub fn from_hfov(width: usize, height: usize, hfov_deg: f64) -> Self {
        let fx = (width as f64 / 2.0) / (hfov_deg.to_radians() / 2.0).tan();
        Self {
            width,
            height,
            fx,
            fy: fx,
            cx: width as f64 / 2.0,
            cy: height as f64 / 2.0,
        }
    }

    /// Pixel centre (u, v) to normalised image coordinates (x, y) = (X/Z, Y/Z).
    pub fn normalise(&self, u: f64, v: f64) -> Vector2<f64> {
        Vector2::new((u - self.cx) / self.fx, (v - self.cy) / self.fy)
    }

    /// Camera-frame point to pixel; None behind the camera.
    pub fn project(&self, p_cam: &Vector3<f64>) -> Option<Vector2<f64>> {
        if p_cam.z <= 1e-6 {
            return None;
        }
        Some(Vector2::new(
            self.fx * p_cam.x / p_cam.z + self.cx,
            self.fy * p_cam.y / p_cam.z + self.cy,
        ))
    }

    /// Unit ray in the camera frame through pixel centre (col, row).
    pub fn ray(&self, col: usize, row: usize) -> Vector3<f64> {
        let n = self.normalise(col as f64 + 0.5, row as f64 + 0.5);
        Vector3::new(n.x, n.y, 1.0).normalize()
    }
}

/// The motion field of paper Eq. 1: image velocity of the point at normalised (x, y) with depth
/// `z_m` for camera linear velocity `v` and angular velocity `omega` (both camera frame), in
/// normalised units per second.
pub fn motion_field(x: f64, y: f64, z_m: f64, v: &Vector3<f64>, omega: &Vector3<f64>) -> Vector2<f64> {
    let trans = Vector2::new(x * v.z - v.x, y * v.z - v.y) / z_m;
    trans + rotational_flow(x, y, omega)
}

/// The depth-independent (rotational) part of Eq. 1.
pub fn rotational_flow(x: f64, y: f64, omega: &Vector3<f64>) -> Vector2<f64> {
    Vector2::new(
        x * y * omega.x - (1.0 + x * x) * omega.y + y * omega.z,
        (1.0 + y * y) * omega.x - x * y * omega.y - x * omega.z,
    )
}

/// Mean camera angular velocity (camera frame, rad/s) between two camera poses `dt_s` apart:
/// what a gyro integrates over a frame interval.
pub fn camera_angular_velocity(a: &Pose, b: &Pose, dt_s: f64) -> Vector3<f64> {
    let rel = a.rot_world_from_camera().inverse() * b.rot_world_from_camera();
    rel.scaled_axis() / dt_s
}

/// Wrap an angle to (-pi, pi].
pub fn wrap_pi(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    } else if a <= -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    }
    a
}

/// Rotate a body-frame (heading-only, like MAVLink BODY_NED) vector into NED.
pub fn heading_to_ned(v_body: &Vector3<f64>, yaw_rad: f64) -> Vector3<f64> {
    let (s, c) = yaw_rad.sin_cos();
    Vector3::new(c * v_body.x - s * v_body.y, s * v_body.x + c * v_body.y, v_body.z)
}

/// Inverse of [`heading_to_ned`].
pub fn ned_to_heading(v_ned: &Vector3<f64>, yaw_rad: f64) -> Vector3<f64> {
    heading_to_ned(v_ned, -yaw_rad)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn frame_conventions_camera_body_ned() {
        // Level vehicle heading east (yaw 90 deg): camera forward must be NED east, camera right
        // NED south, camera down NED down.
        let pose = Pose::new(Point3::origin(), attitude_from_accel(&Vector3::zeros(), 90f64.to_radians()));
        let fwd = pose.camera_vec_to_world(&Vector3::z());
        let right = pose.camera_vec_to_world(&Vector3::x());
        let down = pose.camera_vec_to_world(&Vector3::y());
        assert_relative_eq!(fwd, Vector3::new(0.0, 1.0, 0.0), epsilon = 1e-9);
        assert_relative_eq!(right, Vector3::new(-1.0, 0.0, 0.0), epsilon = 1e-9);
        assert_relative_eq!(down, Vector3::new(0.0, 0.0, 1.0), epsilon = 1e-9);
        assert_relative_eq!(pose.yaw_rad(), 90f64.to_radians(), epsilon = 1e-9);
        // A point 2 m north of a vehicle heading north at 1 m altitude projects to image centre.
        let pose = Pose::new(Point3::new(0.0, 0.0, -1.0), attitude_from_accel(&Vector3::zeros(), 0.0));
        let k = Intrinsics::from_hfov(640, 480, 90.0);
        let px = k.project(&pose.world_to_camera(&Point3::new(2.0, 0.0, -1.0))).unwrap();
        assert_relative_eq!(px, Vector2::new(320.0, 240.0), epsilon = 1e-9);
        // East of it is right in the image, below it is down.
        let px = k.project(&pose.world_to_camera(&Point3::new(2.0, 0.5, -0.5))).unwrap();
        assert!(px.x > 320.0 && px.y > 240.0);
        // Heading-frame conversion.
        let v = heading_to_ned(&Vector3::new(1.0, 0.0, 0.0), 90f64.to_radians());
        assert_relative_eq!(v, Vector3::new(0.0, 1.0, 0.0), epsilon = 1e-9);
        assert_relative_eq!(ned_to_heading(&v, 90f64.to_radians()), Vector3::x(), epsilon = 1e-9);
    }

    #[test]
    fn accelerating_forward_pitches_nose_down() {
        let q = attitude_from_accel(&Vector3::new(3.0, 0.0, 0.0), 0.0);
        let (roll, pitch, _) = q.euler_angles();
        assert!(pitch < -0.2, "pitch {pitch}");
        assert!(roll.abs() < 1e-9);
        // Accelerating right rolls right (positive roll in FRD).
        let (roll, _, _) = attitude_from_accel(&Vector3::new(0.0, 3.0, 0.0), 0.0).euler_angles();
        assert!(roll > 0.2);
    }

    #[test]
    fn wrap_pi_wraps() {
        assert_relative_eq!(wrap_pi(3.0 * std::f64::consts::PI), std::f64::consts::PI, epsilon = 1e-12);
        assert_relative_eq!(wrap_pi(-0.5), -0.5);
    }
}
