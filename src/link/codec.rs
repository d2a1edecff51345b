//! Pure conversions between our types and ArduPilot-dialect MAVLink messages. No I/O, no clock.

use super::CopterMode;
use crate::control::setpoint::{Setpoint, SetpointFrame, Yaw};
use ::mavlink::dialects::ardupilotmega as mav;
use nalgebra::{Point3, UnitQuaternion, Vector3};

pub use mav::MavMessage;

/// Message ids we request as streams (SET_MESSAGE_INTERVAL) and read.
pub const HEARTBEAT_ID: u32 = 0;
pub const SYS_STATUS_ID: u32 = 1;
pub const ATTITUDE_ID: u32 = 30;
pub const LOCAL_POSITION_NED_ID: u32 = 32;
pub const EKF_STATUS_REPORT_ID: u32 = 193;

/// The MAVLink address of a peer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Target {
    pub system: u8,
    pub component: u8,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CodecError {
    #[error("type_mask {mask:#06x} is not a combination ArduCopter accepts (a group is used on all three axes or ignored whole; yaw or yaw rate, not both; no position + acceleration)")]
    UnsupportedMask { mask: u16 },
    #[error("coordinate frame {0} is not accepted (use 1 LOCAL_NED, 7 LOCAL_OFFSET_NED, 8 BODY_NED or 9 BODY_OFFSET_NED)")]
    UnsupportedFrame(u8),
    #[error("setpoint has NaN or infinite values")]
    NotFinite,
}

// BODY_NED / BODY_OFFSET_NED are deprecated in MAVLink in favour of BODY_FRD, which
// ArduCopter 4.5 does not accept (the vehicle stops): the deprecated frames are the ones to use.
#[allow(deprecated)]
fn frame_of(f: SetpointFrame) -> mav::MavFrame {
    match f {
        SetpointFrame::LocalNed => mav::MavFrame::MAV_FRAME_LOCAL_NED,
        SetpointFrame::BodyNed => mav::MavFrame::MAV_FRAME_BODY_NED,
    }
}

/// SET_POSITION_TARGET_LOCAL_NED for a setpoint. Ignored groups are sent as zeros.
pub fn setpoint_message(sp: &Setpoint, time_boot_ms: u32, target: Target) -> Result<MavMessage, CodecError> {
    if !sp.is_finite() {
        return Err(CodecError::NotFinite);
    }
    let p = sp.position_m.unwrap_or_default();
    let v = sp.velocity_m_s.unwrap_or_default();
    let a = sp.accel_m_s2.unwrap_or_default();
    let (yaw, yaw_rate) = match sp.yaw {
        Yaw::Angle(y) => (y, 0.0),
        Yaw::Rate(r) => (0.0, r),
    };
    Ok(MavMessage::SET_POSITION_TARGET_LOCAL_NED(mav::SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms,
        target_system: target.system,
        target_component: target.component,
        coordinate_frame: frame_of(sp.frame),
        type_mask: mav::PositionTargetTypemask::from_bits_truncate(sp.type_mask()),
        x: p.x as f32,
        y: p.y as f32,
        z: p.z as f32,
        vx: v.x as f32,
        vy: v.y as f32,
        vz: v.z as f32,
        afx: a.x as f32,
        afy: a.y as f32,
        afz: a.z as f32,
        yaw: yaw as f32,
        yaw_rate: yaw_rate as f32,
    }))
}

/// Decode a SET_POSITION_TARGET_LOCAL_NED as ArduCopter Guided would (the autopilot test
/// double uses this): masks it rejects are errors. Body-offset frames become [`SetpointFrame::BodyNed`].
#[allow(deprecated)]
pub fn setpoint_from_message(m: &mav::SET_POSITION_TARGET_LOCAL_NED_DATA, t: f64) -> Result<Setpoint, CodecError> {
    let mask = m.type_mask.bits();
    let group = |shift: u16| -> Result<bool, CodecError> {
        match (mask >> shift) & 0b111 {
            0 => Ok(true),
            0b111 => Ok(false),
            _ => Err(CodecError::UnsupportedMask { mask }),
        }
    };
    let (use_p, use_v, use_a) = (group(0)?, group(3)?, group(6)?);
    let ignore_yaw = mask & (1 << 10) != 0;
    let ignore_rate = mask & (1 << 11) != 0;
    let nothing = !use_p && !use_v && !use_a;
    let pos_acc = use_p && use_a && !use_v;
    if nothing || pos_acc {
        return Err(CodecError::UnsupportedMask { mask });
    }
    let frame = match m.coordinate_frame {
        mav::MavFrame::MAV_FRAME_LOCAL_NED => SetpointFrame::LocalNed,
        mav::MavFrame::MAV_FRAME_BODY_NED | mav::MavFrame::MAV_FRAME_BODY_OFFSET_NED => SetpointFrame::BodyNed,
        other => return Err(CodecError::UnsupportedFrame(other as u8)),
    };
    let yaw = match (ignore_yaw, ignore_rate) {
        (false, _) => Yaw::Angle(m.yaw as f64),
        (true, false) => Yaw::Rate(m.yaw_rate as f64),
        // Neither: WP_YAW_BEHAVIOR turns the nose; the double holds heading (rate 0) and the
        // encoder never produces it.
        (true, true) => Yaw::Rate(0.0),
    };
    let v3 = |x: f32, y: f32, z: f32| Vector3::new(x as f64, y as f64, z as f64);
    let sp = Setpoint {
        t,
        frame,
        position_m: use_p.then(|| v3(m.x, m.y, m.z)),
        velocity_m_s: use_v.then(|| v3(m.vx, m.vy, m.vz)),
        accel_m_s2: use_a.then(|| v3(m.afx, m.afy, m.afz)),
        yaw,
    };
    if !sp.is_finite() {
        return Err(CodecError::NotFinite);
    }
    Ok(sp)
}

/// Our heartbeat: an onboard controller, not an autopilot.
pub fn companion_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(mav::HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: mav::MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: mav::MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: mav::MavModeFlag::empty(),
        system_status: mav::MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// An ArduCopter-like autopilot heartbeat (the test double sends these).
pub fn autopilot_heartbeat(mode: CopterMode, armed: bool, status: mav::MavState) -> MavMessage {
    let mut base = mav::MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav::MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
    if mode == CopterMode::Guided {
        base |= mav::MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED;
    }
    if armed {
        base |= mav::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    MavMessage::HEARTBEAT(mav::HEARTBEAT_DATA {
        custom_mode: mode.custom_mode(),
        mavtype: mav::MavType::MAV_TYPE_QUADROTOR,
        autopilot: mav::MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode: base,
        system_status: status,
        mavlink_version: 3,
    })
}

/// What an autopilot's heartbeat says.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct AutopilotHeartbeat {
    pub mode: CopterMode,
    pub armed: bool,
    /// MAV_STATE: ACTIVE (4) when flying, STANDBY (3) when landed, CRITICAL (5) in a failsafe.
    pub system_status: u8,
}

impl AutopilotHeartbeat {
    /// ArduCopter reports STANDBY while landed, ACTIVE or CRITICAL once flying.
    pub fn flying(&self) -> bool {
        self.armed && matches!(self.system_status, 4 | 5)
    }
}

/// Decode an autopilot heartbeat; `None` for heartbeats of other kinds of node (ground
/// stations, cameras, companions).
pub fn decode_heartbeat(h: &mav::HEARTBEAT_DATA) -> Option<AutopilotHeartbeat> {
    if h.autopilot == mav::MavAutopilot::MAV_AUTOPILOT_INVALID
        || matches!(h.mavtype, mav::MavType::MAV_TYPE_GCS | mav::MavType::MAV_TYPE_ONBOARD_CONTROLLER)
    {
        return None;
    }
    Some(AutopilotHeartbeat {
        mode: CopterMode::from_custom_mode(h.custom_mode),
        armed: h.base_mode.contains(mav::MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
        system_status: h.system_status as u8,
    })
}

/// COMMAND_LONG.
pub fn command_long(target: Target, cmd: mav::MavCmd, params: [f32; 7], confirmation: u8) -> MavMessage {
    MavMessage::COMMAND_LONG(mav::COMMAND_LONG_DATA {
        target_system: target.system,
        target_component: target.component,
        command: cmd,
        confirmation,
        param1: params[0],
        param2: params[1],
        param3: params[2],
        param4: params[3],
        param5: params[4],
        param6: params[5],
        param7: params[6],
    })
}

/// The commands the link sends, with their parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Command {
    SetMode(CopterMode),
    Arm,
    Takeoff { altitude_m: f32 },
    SetMessageInterval { message_id: u32, rate_hz: f32 },
}

impl Command {
    pub fn mav_cmd(&self) -> mav::MavCmd {
        match self {
            Command::SetMode(_) => mav::MavCmd::MAV_CMD_DO_SET_MODE,
            Command::Arm => mav::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            Command::Takeoff { .. } => mav::MavCmd::MAV_CMD_NAV_TAKEOFF,
            Command::SetMessageInterval { .. } => mav::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        }
    }

    pub fn params(&self) -> [f32; 7] {
        match *self {
            // param1: MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2: the custom mode.
            Command::SetMode(m) => [1.0, m.custom_mode() as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
            Command::Arm => [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            Command::Takeoff { altitude_m } => [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, altitude_m],
            Command::SetMessageInterval { message_id, rate_hz } => [message_id as f32, 1e6 / rate_hz, 0.0, 0.0, 0.0, 0.0, 0.0],
        }
    }

    pub fn message(&self, target: Target, confirmation: u8) -> MavMessage {
        command_long(target, self.mav_cmd(), self.params(), confirmation)
    }

    pub fn describe(&self) -> String {
        match self {
            Command::SetMode(m) => format!("set mode {}", m.name()),
            Command::Arm => "arm".into(),
            Command::Takeoff { altitude_m } => format!("takeoff to {altitude_m} m"),
            Command::SetMessageInterval { message_id, rate_hz } => format!("stream message {message_id} at {rate_hz} Hz"),
        }
    }
}

/// STATUSTEXT (text cut to the 50 bytes the message holds).
pub fn statustext(severity: mav::MavSeverity, text: &str) -> MavMessage {
    let mut t = text.to_string();
    while t.len() > 50 {
        t.pop();
    }
    MavMessage::STATUSTEXT(mav::STATUSTEXT_DATA {
        severity,
        text: t.as_str().into(),
        ..Default::default()
    })
}

/// Local position and velocity from LOCAL_POSITION_NED.
pub fn decode_local_position(m: &mav::LOCAL_POSITION_NED_DATA) -> (u32, Point3<f64>, Vector3<f64>) {
    (
        m.time_boot_ms,
        Point3::new(m.x as f64, m.y as f64, m.z as f64),
        Vector3::new(m.vx as f64, m.vy as f64, m.vz as f64),
    )
}

/// Attitude (body FRD to local NED) and body rates from ATTITUDE.
pub fn decode_attitude(m: &mav::ATTITUDE_DATA) -> (u32, UnitQuaternion<f64>, Vector3<f64>) {
    (
        m.time_boot_ms,
        UnitQuaternion::from_euler_angles(m.roll as f64, m.pitch as f64, m.yaw as f64),
        Vector3::new(m.rollspeed as f64, m.pitchspeed as f64, m.yawspeed as f64),
    )
}

/// The EKF has an absolute horizontal position and vertical position (what Guided needs).
pub fn ekf_position_ok(m: &mav::EKF_STATUS_REPORT_DATA) -> bool {
    let need = mav::EkfStatusFlags::EKF_POS_HORIZ_ABS | mav::EkfStatusFlags::EKF_POS_VERT_ABS | mav::EkfStatusFlags::EKF_VELOCITY_HORIZ;
    m.flags.contains(need) && !m.flags.contains(mav::EkfStatusFlags::EKF_UNINITIALIZED)
}

/// MAV_RESULT as a number (0 accepted, 4 failed, 5 in progress ...).
pub fn ack_result(a: &mav::COMMAND_ACK_DATA) -> u8 {
    a.result as u8
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: Target = Target { system: 1, component: 1 };

    fn encode(sp: &Setpoint) -> mav::SET_POSITION_TARGET_LOCAL_NED_DATA {
        match setpoint_message(sp, 1234, T).unwrap() {
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(d) => d,
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn setpoints_encode_with_accepted_masks_and_round_trip() {
        let cases = [
            Setpoint::hover(0.0),
            Setpoint::velocity(0.0, SetpointFrame::BodyNed, Vector3::new(0.5, -0.25, 0.125), Yaw::Rate(0.25)),
            Setpoint::velocity(0.0, SetpointFrame::LocalNed, Vector3::zeros(), Yaw::Angle(1.0)),
            Setpoint::acceleration(0.0, SetpointFrame::LocalNed, Vector3::new(0.0, 5.0, -1.0), Yaw::Rate(0.0)),
            Setpoint {
                t: 0.0,
                frame: SetpointFrame::LocalNed,
                position_m: Some(Vector3::new(1.0, 2.0, -1.5)),
                velocity_m_s: Some(Vector3::new(0.5, 0.0, 0.0)),
                accel_m_s2: None,
                yaw: Yaw::Angle(0.5),
            },
        ];
        for sp in cases {
            let d = encode(&sp);
            assert_eq!(d.type_mask.bits(), sp.type_mask());
            assert_eq!(d.coordinate_frame as u8, sp.frame.mav_frame());
            assert_eq!((d.target_system, d.target_component, d.time_boot_ms), (1, 1, 1234));
            let back = setpoint_from_message(&d, 0.0).unwrap();
            assert_eq!(back, sp);
        }
        let d = encode(&Setpoint::velocity(0.0, SetpointFrame::LocalNed, Vector3::x(), Yaw::Rate(0.0)));
        assert_eq!(d.type_mask.bits(), 1479);
        assert_eq!(d.vx, 1.0);
    }

    #[test]
    fn non_finite_setpoints_are_never_encoded() {
        let sp = Setpoint::velocity(0.0, SetpointFrame::LocalNed, Vector3::new(f64::NAN, 0.0, 0.0), Yaw::Rate(0.0));
        assert_eq!(setpoint_message(&sp, 0, T).unwrap_err(), CodecError::NotFinite);
    }

    #[test]
    fn decoder_rejects_what_ardupilot_rejects() {
        let mut d = encode(&Setpoint::hover(0.0));
        for mask in [2559u16, 0b110 | (0b111 << 3) | (0b111 << 6), 0b111 << 3] {
            // yaw alone; a partial position group; position + acceleration.
            d.type_mask = mav::PositionTargetTypemask::from_bits_truncate(mask);
            assert!(
                matches!(setpoint_from_message(&d, 0.0), Err(CodecError::UnsupportedMask { .. })),
                "{mask}"
            );
        }
        let mut d = encode(&Setpoint::hover(0.0));
        d.coordinate_frame = mav::MavFrame::MAV_FRAME_BODY_FRD;
        assert_eq!(setpoint_from_message(&d, 0.0).unwrap_err(), CodecError::UnsupportedFrame(12));
    }

    #[test]
    fn heartbeats_decode_mode_armed_and_kind() {
        let MavMessage::HEARTBEAT(h) = autopilot_heartbeat(CopterMode::Guided, true, mav::MavState::MAV_STATE_ACTIVE) else {
            unreachable!()
        };
        let d = decode_heartbeat(&h).unwrap();
        assert_eq!(d.mode, CopterMode::Guided);
        assert!(d.armed && d.flying());
        let MavMessage::HEARTBEAT(h) = autopilot_heartbeat(CopterMode::Loiter, false, mav::MavState::MAV_STATE_STANDBY) else {
            unreachable!()
        };
        let d = decode_heartbeat(&h).unwrap();
        assert_eq!(d.mode, CopterMode::Loiter);
        assert!(!d.armed && !d.flying());
        let MavMessage::HEARTBEAT(h) = companion_heartbeat() else {
            unreachable!()
        };
        assert_eq!(decode_heartbeat(&h), None, "our own kind is not an autopilot");
    }

    #[test]
    fn commands_carry_their_parameters() {
        let MavMessage::COMMAND_LONG(c) = Command::SetMode(CopterMode::Guided).message(T, 2) else {
            unreachable!()
        };
        assert_eq!(
            (c.command, c.param1, c.param2, c.confirmation),
            (mav::MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 4.0, 2)
        );
        let MavMessage::COMMAND_LONG(c) = Command::Takeoff { altitude_m: 1.5 }.message(T, 0) else {
            unreachable!()
        };
        assert_eq!((c.command, c.param7), (mav::MavCmd::MAV_CMD_NAV_TAKEOFF, 1.5));
        let MavMessage::COMMAND_LONG(c) = Command::SetMessageInterval {
            message_id: LOCAL_POSITION_NED_ID,
            rate_hz: 20.0,
        }
        .message(T, 0) else {
            unreachable!()
        };
        assert_eq!((c.param1, c.param2), (32.0, 50_000.0));
        let MavMessage::STATUSTEXT(s) = statustext(mav::MavSeverity::MAV_SEVERITY_INFO, &"x".repeat(80)) else {
            unreachable!()
        };
        assert_eq!(s.text.to_str().unwrap().len(), 50);
    }
}
