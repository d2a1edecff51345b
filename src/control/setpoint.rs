//! Setpoints map 1:1 to MAVLink SET_POSITION_TARGET_LOCAL_NED as ArduCopter Guided accepts it:
//! a group (position, velocity, acceleration) is used on all three axes or ignored whole, and
//! yaw or yaw rate is always given (the WP_YAW_BEHAVIOR trap otherwise turns the camera).

use nalgebra::Vector3;

/// MAV_FRAME values used.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum SetpointFrame {
    /// MAV_FRAME_LOCAL_NED (1).
    LocalNed,
    /// MAV_FRAME_BODY_NED (8): axes rotated by heading only, origin at the EKF origin.
    BodyNed,
}

impl SetpointFrame {
    pub fn mav_frame(self) -> u8 {
        match self {
            SetpointFrame::LocalNed => 1,
            SetpointFrame::BodyNed => 8,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Yaw {
    /// Absolute heading, radians from north.
    Angle(f64),
    /// Rate, rad/s.
    Rate(f64),
}

/// One setpoint, stamped with the time (companion clock, seconds) it was computed for.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Setpoint {
    pub t: f64,
    pub frame: SetpointFrame,
    pub position_m: Option<Vector3<f64>>,
    pub velocity_m_s: Option<Vector3<f64>>,
    pub accel_m_s2: Option<Vector3<f64>>,
    pub yaw: Yaw,
}

// SET_POSITION_TARGET type_mask bits (a set bit means "ignore").
const IGNORE_POS: u16 = 0b111;
const IGNORE_VEL: u16 = 0b111 << 3;
const IGNORE_ACC: u16 = 0b111 << 6;
const IGNORE_YAW: u16 = 1 << 10;
const IGNORE_YAW_RATE: u16 = 1 << 11;

impl Setpoint {
    /// Hold still: zero velocity, zero yaw rate.
    pub fn hover(t: f64) -> Self {
        Self::velocity(t, SetpointFrame::LocalNed, Vector3::zeros(), Yaw::Rate(0.0))
    }

    pub fn velocity(t: f64, frame: SetpointFrame, v: Vector3<f64>, yaw: Yaw) -> Self {
        Self {
            t,
            frame,
            position_m: None,
            velocity_m_s: Some(v),
            accel_m_s2: None,
            yaw,
        }
    }

    /// Go to a position (LOCAL_NED: absolute; body offset frames: relative), e.g. with an
    /// explicit yaw so the nose does not turn toward the direction of travel.
    pub fn position(t: f64, frame: SetpointFrame, p: Vector3<f64>, yaw: Yaw) -> Self {
        Self {
            t,
            frame,
            position_m: Some(p),
            velocity_m_s: None,
            accel_m_s2: None,
            yaw,
        }
    }

    pub fn acceleration(t: f64, frame: SetpointFrame, a: Vector3<f64>, yaw: Yaw) -> Self {
        Self {
            t,
            frame,
            position_m: None,
            velocity_m_s: None,
            accel_m_s2: Some(a),
            yaw,
        }
    }

    /// The MAVLink type_mask for this setpoint (ArduCopter-accepted combinations only).
    pub fn type_mask(&self) -> u16 {
        let mut m = 0;
        if self.position_m.is_none() {
            m |= IGNORE_POS;
        }
        if self.velocity_m_s.is_none() {
            m |= IGNORE_VEL;
        }
        if self.accel_m_s2.is_none() {
            m |= IGNORE_ACC;
        }
        match self.yaw {
            Yaw::Angle(_) => m |= IGNORE_YAW_RATE,
            Yaw::Rate(_) => m |= IGNORE_YAW,
        }
        m
    }

    /// Every number finite.
    pub fn is_finite(&self) -> bool {
        let v_ok = |v: &Option<Vector3<f64>>| v.is_none_or(|v| v.iter().all(|x| x.is_finite()));
        let yaw_ok = match self.yaw {
            Yaw::Angle(a) | Yaw::Rate(a) => a.is_finite(),
        };
        self.t.is_finite() && v_ok(&self.position_m) && v_ok(&self.velocity_m_s) && v_ok(&self.accel_m_s2) && yaw_ok
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_masks_match_ardupilot_accepted_values() {
        // Values measured against ArduCopter SITL (docs/ARDUPILOT_NOTES.md).
        let v = Setpoint::velocity(0.0, SetpointFrame::LocalNed, Vector3::x(), Yaw::Rate(0.0));
        assert_eq!(v.type_mask(), 1479);
        let v = Setpoint::velocity(0.0, SetpointFrame::LocalNed, Vector3::zeros(), Yaw::Angle(0.0));
        assert_eq!(v.type_mask(), 2503);
        let a = Setpoint::acceleration(0.0, SetpointFrame::LocalNed, Vector3::x(), Yaw::Rate(0.0));
        // 3135 (acceleration only, yaw and yaw rate ignored) with yaw rate used: 3135 - 2048.
        assert_eq!(a.type_mask(), 1087);
        let p = Setpoint::position(0.0, SetpointFrame::LocalNed, Vector3::x(), Yaw::Angle(0.0));
        assert_eq!(p.type_mask(), 2552);
        assert_eq!(SetpointFrame::BodyNed.mav_frame(), 8);
    }
}
