//! `SimAutopilot`: a **test double** of ArduCopter in Guided mode, for CI where no SITL exists.
//! It speaks the subset MinNav uses (HEARTBEAT, SET_MESSAGE_INTERVAL streams of
//! LOCAL_POSITION_NED / ATTITUDE / SYS_STATUS / EKF_STATUS_REPORT, COMMAND_LONG with
//! COMMAND_ACK for DO_SET_MODE, ARM_DISARM and NAV_TAKEOFF, SET_MODE, and
//! SET_POSITION_TARGET_LOCAL_NED with ArduCopter's accepted masks; not the deprecated SET_MODE), and moves the simulator's
//! vehicle model ([`super::vehicle::Vehicle`], which honours GUID_TIMEOUT).
//!
//! Faults can be scheduled: heartbeat (link) loss, a mode change by the pilot, a reboot.
//!
//! The core is pure ([`SimAutopilot::handle`], [`SimAutopilot::step`], [`SimAutopilot::poll`]
//! take `now`, autopilot seconds); [`serve`] puts it on a real socket in real time.
//!
//! Known limitations (intentional, not bugs): it is not ArduCopter. No parameters, missions,
//! failsafes of its own, GPS or EKF model beyond a fixed "position ready" delay, and LAND is a
//! constant-rate descent.

use super::vehicle::Vehicle;
use crate::config::VehicleConfig;
use crate::control::setpoint::{Setpoint, SetpointFrame, Yaw};
use crate::link::codec::{self, MavMessage};
use crate::link::{Address, CopterMode, LinkError};
use ::mavlink::dialects::ardupilotmega as mav;
use nalgebra::{Point3, Vector3};
use std::collections::BTreeMap;

/// A scheduled fault, at autopilot time `at_s`.
#[derive(Clone, Debug, PartialEq)]
pub enum Fault {
    /// Nothing is sent or received for `for_s` seconds (radio or cable cut).
    HeartbeatLoss { at_s: f64, for_s: f64 },
    /// The pilot flips the mode switch.
    ModeChange { at_s: f64, mode: CopterMode },
    /// The autopilot reboots: silent for a while, then back on the ground, disarmed, boot
    /// clock from zero, streams forgotten.
    Reboot { at_s: f64 },
}

impl Fault {
    /// `heartbeat-loss@AT+FOR`, `mode@AT=LOITER`, `reboot@AT` (seconds).
    pub fn parse(s: &str) -> Result<Self, String> {
        let help =
            "expected heartbeat-loss@AT+FOR, mode@AT=MODE or reboot@AT (seconds), e.g. heartbeat-loss@20+5, mode@25=LOITER, reboot@30";
        let (kind, rest) = s.split_once('@').ok_or_else(|| format!("fault {s:?}: {help}"))?;
        let num = |x: &str| -> Result<f64, String> {
            x.trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite() && *v >= 0.0)
                .ok_or_else(|| format!("fault {s:?}: {x:?} is not a time in seconds; {help}"))
        };
        match kind {
            "heartbeat-loss" => {
                let (at, dur) = rest.split_once('+').ok_or_else(|| format!("fault {s:?}: {help}"))?;
                Ok(Fault::HeartbeatLoss {
                    at_s: num(at)?,
                    for_s: num(dur)?,
                })
            }
            "mode" => {
                let (at, m) = rest.split_once('=').ok_or_else(|| format!("fault {s:?}: {help}"))?;
                let mode = CopterMode::parse(m).ok_or_else(|| format!("fault {s:?}: unknown mode {m:?} (e.g. LOITER, ALT_HOLD, LAND)"))?;
                Ok(Fault::ModeChange { at_s: num(at)?, mode })
            }
            "reboot" => Ok(Fault::Reboot { at_s: num(rest)? }),
            _ => Err(format!("fault {s:?}: unknown kind {kind:?}; {help}")),
        }
    }

    fn at(&self) -> f64 {
        match self {
            Fault::HeartbeatLoss { at_s, .. } | Fault::ModeChange { at_s, .. } | Fault::Reboot { at_s } => *at_s,
        }
    }
}

/// How the double behaves.
#[derive(Clone, Debug)]
pub struct AutopilotOptions {
    /// Seconds from boot until the EKF has a position (SITL: about 41 s; tests use less).
    pub position_ready_s: f64,
    /// Seconds a reboot keeps the autopilot silent.
    pub reboot_silence_s: f64,
    /// Heading at boot, radians.
    pub yaw_rad: f64,
    /// LAND descent rate.
    pub land_speed_m_s: f64,
    pub faults: Vec<Fault>,
}

impl Default for AutopilotOptions {
    fn default() -> Self {
        Self {
            position_ready_s: 2.0,
            reboot_silence_s: 2.0,
            yaw_rad: 0.0,
            land_speed_m_s: 0.5,
            faults: Vec::new(),
        }
    }
}

const ACCEPTED: mav::MavResult = mav::MavResult::MAV_RESULT_ACCEPTED;
const FAILED: mav::MavResult = mav::MavResult::MAV_RESULT_FAILED;

pub struct SimAutopilot {
    vcfg: VehicleConfig,
    opts: AutopilotOptions,
    pub vehicle: Vehicle,
    pub mode: CopterMode,
    pub armed: bool,
    /// Autopilot time of the last boot.
    boot_at: f64,
    /// Message id -> (interval s, last sent).
    streams: BTreeMap<u32, (f64, f64)>,
    silent_until: f64,
    faults_done: usize,
    landed: bool,
    last_heartbeat: f64,
    outbox: Vec<MavMessage>,
    /// Setpoints accepted / rejected (bad mask or frame, or not in GUIDED).
    pub setpoints_accepted: u64,
    pub setpoints_rejected: u64,
    /// Every STATUSTEXT received.
    pub statustexts: Vec<String>,
    /// Arm commands received.
    pub arm_requests: u32,
}

impl SimAutopilot {
    pub fn new(vcfg: VehicleConfig, mut opts: AutopilotOptions) -> Self {
        opts.faults.sort_by(|a, b| a.at().total_cmp(&b.at()));
        let vehicle = Vehicle::new(vcfg.clone(), Point3::origin(), opts.yaw_rad);
        Self {
            vcfg,
            opts,
            vehicle,
            mode: CopterMode::Stabilize,
            armed: false,
            boot_at: 0.0,
            streams: BTreeMap::new(),
            silent_until: 0.0,
            faults_done: 0,
            landed: true,
            last_heartbeat: f64::NEG_INFINITY,
            outbox: Vec::new(),
            setpoints_accepted: 0,
            setpoints_rejected: 0,
            statustexts: Vec::new(),
            arm_requests: 0,
        }
    }

    fn boot_ms(&self, now: f64) -> u32 {
        ((now - self.boot_at).max(0.0) * 1e3) as u32
    }

    fn position_ready(&self, now: f64) -> bool {
        now - self.boot_at >= self.opts.position_ready_s
    }

    fn silent(&self, now: f64) -> bool {
        now < self.silent_until
    }

    fn ack(&mut self, cmd: mav::MavCmd, result: mav::MavResult) {
        self.outbox.push(MavMessage::COMMAND_ACK(mav::COMMAND_ACK_DATA {
            command: cmd,
            result,
            ..Default::default()
        }));
    }

    fn hold_here(&mut self, now: f64) {
        let p = self.vehicle.position.coords;
        let yaw = self.vehicle.yaw;
        self.vehicle.set_setpoint(
            Setpoint {
                t: now,
                frame: SetpointFrame::LocalNed,
                position_m: Some(p),
                velocity_m_s: None,
                accel_m_s2: None,
                yaw: Yaw::Angle(yaw),
            },
            now,
        );
    }

    fn set_mode(&mut self, now: f64, mode: CopterMode) -> bool {
        if !matches!(
            mode,
            CopterMode::Guided
                | CopterMode::Land
                | CopterMode::Loiter
                | CopterMode::Stabilize
                | CopterMode::AltHold
                | CopterMode::PosHold
                | CopterMode::Brake
        ) {
            return false;
        }
        if mode != self.mode {
            self.mode = mode;
            if !self.landed {
                // Every mode starts by holding where the vehicle is (LAND descends from there).
                self.hold_here(now);
            }
        }
        true
    }

    /// Take in one message at autopilot time `now`.
    pub fn handle(&mut self, now: f64, msg: &MavMessage) {
        if self.silent(now) {
            return;
        }
        match msg {
            MavMessage::COMMAND_LONG(c) => self.command(now, c),
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) => {
                if self.mode != CopterMode::Guided || !self.armed || self.landed {
                    self.setpoints_rejected += 1;
                    return;
                }
                match codec::setpoint_from_message(m, now) {
                    Ok(sp) => {
                        self.setpoints_accepted += 1;
                        self.vehicle.set_setpoint(sp, now);
                    }
                    Err(_) => {
                        // ArduCopter stops and holds on a combination it does not accept.
                        self.setpoints_rejected += 1;
                        self.hold_here(now);
                    }
                }
            }
            MavMessage::STATUSTEXT(s) => self.statustexts.push(s.text.to_str().unwrap_or("?").to_string()),
            _ => {}
        }
    }

    fn command(&mut self, now: f64, c: &mav::COMMAND_LONG_DATA) {
        use mav::MavCmd::*;
        match c.command {
            MAV_CMD_SET_MESSAGE_INTERVAL => {
                let id = c.param1 as u32;
                if c.param2 > 0.0 {
                    self.streams.insert(id, (c.param2 as f64 * 1e-6, f64::NEG_INFINITY));
                } else {
                    self.streams.remove(&id);
                }
                self.ack(c.command, ACCEPTED);
            }
            MAV_CMD_DO_SET_MODE => {
                let ok = self.set_mode(now, CopterMode::from_custom_mode(c.param2 as u32));
                self.ack(c.command, if ok { ACCEPTED } else { FAILED });
            }
            MAV_CMD_COMPONENT_ARM_DISARM => {
                if c.param1 >= 0.5 {
                    self.arm_requests += 1;
                    if !self.position_ready(now) && self.mode == CopterMode::Guided {
                        // "Need Position Estimate".
                        self.ack(c.command, FAILED);
                    } else {
                        self.armed = true;
                        self.ack(c.command, ACCEPTED);
                    }
                } else {
                    self.armed = false;
                    self.ack(c.command, ACCEPTED);
                }
            }
            MAV_CMD_NAV_TAKEOFF => {
                if self.mode != CopterMode::Guided || !self.armed || !self.landed {
                    self.ack(c.command, FAILED);
                    return;
                }
                self.landed = false;
                let p = self.vehicle.position;
                let yaw = self.vehicle.yaw;
                self.vehicle.set_setpoint(
                    Setpoint {
                        t: now,
                        frame: SetpointFrame::LocalNed,
                        position_m: Some(Vector3::new(p.x, p.y, -(c.param7 as f64))),
                        velocity_m_s: None,
                        accel_m_s2: None,
                        yaw: Yaw::Angle(yaw),
                    },
                    now,
                );
                self.ack(c.command, ACCEPTED);
            }
            _ => self.ack(c.command, mav::MavResult::MAV_RESULT_UNSUPPORTED),
        }
    }

    fn apply_faults(&mut self, now: f64) {
        while let Some(f) = self.opts.faults.get(self.faults_done).cloned() {
            if f.at() > now {
                break;
            }
            self.faults_done += 1;
            tracing::info!(now, ?f, "autopilot double: fault");
            match f {
                Fault::HeartbeatLoss { for_s, .. } => self.silent_until = now + for_s,
                Fault::ModeChange { mode, .. } => {
                    self.set_mode(now, mode);
                }
                Fault::Reboot { .. } => {
                    self.silent_until = now + self.opts.reboot_silence_s;
                    self.boot_at = now + self.opts.reboot_silence_s;
                    let p = self.vehicle.position;
                    self.vehicle = Vehicle::new(self.vcfg.clone(), Point3::new(p.x, p.y, 0.0), self.vehicle.yaw);
                    self.mode = CopterMode::Stabilize;
                    self.armed = false;
                    self.landed = true;
                    self.streams.clear();
                }
            }
        }
    }

    /// Advance the physics by `dt` at `now`.
    pub fn step(&mut self, now: f64, dt: f64) {
        self.apply_faults(now);
        if self.landed {
            self.vehicle.velocity = Vector3::zeros();
            self.vehicle.accel = Vector3::zeros();
            return;
        }
        if self.mode == CopterMode::Land {
            let yaw = self.vehicle.yaw;
            self.vehicle.set_setpoint(
                Setpoint::velocity(
                    now,
                    SetpointFrame::LocalNed,
                    Vector3::new(0.0, 0.0, self.opts.land_speed_m_s),
                    Yaw::Angle(yaw),
                ),
                now,
            );
        }
        self.vehicle.step(now, dt);
        if self.vehicle.position.z >= 0.0 {
            // Touch down: on the ground, ArduCopter disarms after landing in LAND.
            self.vehicle.position.z = 0.0;
            self.vehicle.velocity = Vector3::zeros();
            self.landed = true;
            if self.mode == CopterMode::Land {
                self.armed = false;
            }
        }
    }

    pub fn landed(&self) -> bool {
        self.landed
    }

    /// Messages due at `now`: heartbeat at 1 Hz, requested streams, acks.
    pub fn poll(&mut self, now: f64) -> Vec<MavMessage> {
        self.apply_faults(now);
        if self.silent(now) {
            self.outbox.clear();
            return Vec::new();
        }
        let mut out = std::mem::take(&mut self.outbox);
        if now - self.last_heartbeat >= 1.0 {
            self.last_heartbeat = now;
            let status = if self.landed {
                mav::MavState::MAV_STATE_STANDBY
            } else {
                mav::MavState::MAV_STATE_ACTIVE
            };
            out.push(codec::autopilot_heartbeat(self.mode, self.armed, status));
        }
        let ready = self.position_ready(now);
        let boot_ms = self.boot_ms(now);
        let due: Vec<u32> = self
            .streams
            .iter()
            .filter(|(_, (iv, last))| now - last >= *iv - 1e-6)
            .map(|(id, _)| *id)
            .collect();
        for id in due {
            if let Some(s) = self.streams.get_mut(&id) {
                s.1 = now;
            }
            let v = &self.vehicle;
            match id {
                codec::LOCAL_POSITION_NED_ID if ready => out.push(MavMessage::LOCAL_POSITION_NED(mav::LOCAL_POSITION_NED_DATA {
                    time_boot_ms: boot_ms,
                    x: v.position.x as f32,
                    y: v.position.y as f32,
                    z: v.position.z as f32,
                    vx: v.velocity.x as f32,
                    vy: v.velocity.y as f32,
                    vz: v.velocity.z as f32,
                })),
                codec::ATTITUDE_ID => {
                    let (roll, pitch, yaw) = v.pose().attitude.euler_angles();
                    out.push(MavMessage::ATTITUDE(mav::ATTITUDE_DATA {
                        time_boot_ms: boot_ms,
                        roll: roll as f32,
                        pitch: pitch as f32,
                        yaw: yaw as f32,
                        yawspeed: v.yaw_rate as f32,
                        ..Default::default()
                    }));
                }
                codec::EKF_STATUS_REPORT_ID => {
                    let flags = if ready {
                        mav::EkfStatusFlags::from_bits_truncate(0x33f)
                    } else {
                        mav::EkfStatusFlags::EKF_ATTITUDE
                    };
                    out.push(MavMessage::EKF_STATUS_REPORT(mav::EKF_STATUS_REPORT_DATA {
                        flags,
                        ..Default::default()
                    }));
                }
                codec::SYS_STATUS_ID => out.push(MavMessage::SYS_STATUS(mav::SYS_STATUS_DATA::default())),
                _ => {}
            }
        }
        out
    }
}

/// Serve the double on `listen` (`udpin:` or `tcpin:`) in real time for `duration_s` (or
/// forever), stepping physics at `physics_rate_hz`. Returns the double at the end.
pub fn serve(
    listen: &str,
    vcfg: VehicleConfig,
    opts: AutopilotOptions,
    physics_rate_hz: f64,
    duration_s: Option<f64>,
) -> Result<SimAutopilot, LinkError> {
    use ::mavlink::MavHeader;
    let addr = Address::parse(listen)?;
    if !matches!(
        addr,
        Address::UdpIn { .. } | Address::TcpIn { .. } | Address::UdpOut { .. } | Address::TcpOut { .. }
    ) {
        return Err(LinkError::BadAddress {
            given: listen.into(),
            problem: "the autopilot double listens on udpin:HOST:PORT or tcpin:HOST:PORT".into(),
        });
    }
    let conn = crate::link::mavlink::open(&addr)?;
    let (tx, rx) = std::sync::mpsc::channel::<MavMessage>();
    {
        let conn = conn.clone();
        std::thread::Builder::new()
            .name("double-rx".into())
            .spawn(move || loop {
                match conn.recv() {
                    Ok((_, m)) => {
                        if tx.send(m).is_err() {
                            return;
                        }
                    }
                    Err(::mavlink::error::MessageReadError::Io(e))
                        if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
                    Err(::mavlink::error::MessageReadError::Io(_)) => return,
                    Err(_) => {}
                }
            })
            .expect("spawning the double's reader");
    }
    let header = MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: 0,
    };
    let mut ap = SimAutopilot::new(vcfg, opts);
    let dt = 1.0 / physics_rate_hz;
    let start = std::time::Instant::now();
    let mut next = 0.0;
    loop {
        let now = start.elapsed().as_secs_f64();
        if duration_s.is_some_and(|d| now >= d) {
            return Ok(ap);
        }
        while let Ok(m) = rx.try_recv() {
            ap.handle(now, &m);
        }
        while next <= now {
            ap.step(next, dt);
            next += dt;
        }
        for m in ap.poll(now) {
            // Before a UDP client has spoken there is nobody to send to: the crate skips it.
            if let Err(e) = conn.send(&header, &m) {
                tracing::debug!("double: send failed: {e}");
            }
        }
        std::thread::sleep(std::time::Duration::from_secs_f64(
            (next - start.elapsed().as_secs_f64()).clamp(0.0, dt),
        ));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::link::session::{LinkState, Session};

    fn double(faults: Vec<Fault>) -> SimAutopilot {
        SimAutopilot::new(
            Config::default_config().vehicle,
            AutopilotOptions {
                position_ready_s: 1.0,
                faults,
                ..Default::default()
            },
        )
    }

    /// Session and double wired back to back at 100 Hz from `t0` for `secs`; `sp` makes the
    /// setpoint sent each step (when the session is in control).
    fn fly(s: &mut Session, ap: &mut SimAutopilot, t0: f64, secs: f64, sp: &dyn Fn(f64) -> Setpoint) -> f64 {
        let dt = 0.01;
        let mut t = t0;
        while t < t0 + secs {
            for m in ap.poll(t) {
                s.handle(t, 1, 1, &m);
            }
            let mut out = s.poll(t);
            if let Some(m) = s.setpoint(t, &sp(t)) {
                out.push(m);
            }
            for m in out {
                ap.handle(t, &m);
            }
            ap.step(t, dt);
            t += dt;
        }
        t
    }

    fn forward(t: f64) -> Setpoint {
        Setpoint::velocity(t, SetpointFrame::BodyNed, Vector3::new(1.0, 0.0, 0.0), Yaw::Rate(0.0))
    }

    fn takeoff() -> (Session, SimAutopilot, f64) {
        let mut s = Session::new(Config::default_config().link, true, 0.0);
        let mut ap = double(Vec::new());
        let t = fly(&mut s, &mut ap, 0.0, 8.0, &forward);
        (s, ap, t)
    }

    #[test]
    fn arm_takeoff_and_velocity_control_through_the_double() {
        let (mut s, mut ap, t) = takeoff();
        assert_eq!(s.state(), LinkState::InControl, "{:?}", s.transitions());
        assert!(ap.armed && !ap.landed());
        let x0 = ap.vehicle.position.x;
        let t = fly(&mut s, &mut ap, t, 2.0, &forward);
        assert!(ap.vehicle.position.x - x0 > 1.2, "moved forward {}", ap.vehicle.position.x - x0);
        assert!(
            (ap.vehicle.position.z + 1.2).abs() < 0.15,
            "held altitude {}",
            ap.vehicle.position.z
        );
        assert!(ap.statustexts.iter().any(|t| t.contains("InControl")), "{:?}", ap.statustexts);
        // Stop streaming: GUID_TIMEOUT brings the vehicle to a stop.
        let dt = 0.01;
        let mut tt = t;
        while tt < t + 8.0 {
            ap.step(tt, dt);
            tt += dt;
        }
        assert!(ap.vehicle.velocity.norm() < 0.2, "{:?}", ap.vehicle.velocity);
        assert!(ap.vehicle.velocity.norm() < 0.2 && !ap.landed(), "hovering");
    }

    #[test]
    fn no_arming_without_the_flag_and_none_before_position() {
        let mut s = Session::new(Config::default_config().link, false, 0.0);
        let mut ap = double(Vec::new());
        fly(&mut s, &mut ap, 0.0, 5.0, &forward);
        assert_eq!(ap.arm_requests, 0);
        assert!(ap.landed() && !ap.armed);
        assert_eq!(s.state(), LinkState::Ready);
        // The double refuses to arm in GUIDED before its position is ready, as SITL does.
        let mut ap = double(Vec::new());
        ap.handle(
            0.0,
            &codec::Command::SetMode(CopterMode::Guided).message(codec::Target { system: 1, component: 1 }, 0),
        );
        ap.handle(0.1, &codec::Command::Arm.message(codec::Target { system: 1, component: 1 }, 0));
        assert!(!ap.armed);
    }

    #[test]
    fn faults_end_safely() {
        // Heartbeat loss: the session stops commanding; the vehicle stops by GUID_TIMEOUT.
        let mut s = Session::new(Config::default_config().link, true, 0.0);
        let mut ap = double(vec![Fault::HeartbeatLoss { at_s: 9.0, for_s: 8.0 }]);
        let t = fly(&mut s, &mut ap, 0.0, 12.5, &forward);
        assert_eq!(s.state(), LinkState::Lost);
        let t = fly(&mut s, &mut ap, t, 4.0, &forward);
        assert!(ap.vehicle.velocity.norm() < 0.2, "stopped: {:?}", ap.vehicle.velocity);
        fly(&mut s, &mut ap, t, 3.0, &forward);
        assert_eq!(s.state(), LinkState::InControl, "reconnected: {:?}", s.transitions());

        // The pilot switches to LOITER: from the first heartbeat that says so (1 Hz), not one
        // more setpoint goes out.
        let mut s = Session::new(Config::default_config().link, true, 0.0);
        let mut ap = double(vec![Fault::ModeChange {
            at_s: 9.0,
            mode: CopterMode::Loiter,
        }]);
        let mut t = fly(&mut s, &mut ap, 0.0, 9.0, &forward);
        while s.state() != LinkState::PilotOverride {
            t = fly(&mut s, &mut ap, t, 0.01, &forward);
            assert!(t < 10.1, "override noticed within one heartbeat period");
        }
        let (accepted, rejected) = (ap.setpoints_accepted, ap.setpoints_rejected);
        fly(&mut s, &mut ap, t, 3.0, &forward);
        assert_eq!(
            (ap.setpoints_accepted, ap.setpoints_rejected),
            (accepted, rejected),
            "nothing sent after the override"
        );
        assert_eq!(ap.mode, CopterMode::Loiter);

        // Reboot: never commanded or armed again.
        let mut s = Session::new(Config::default_config().link, true, 0.0);
        let mut ap = double(vec![Fault::Reboot { at_s: 9.0 }]);
        fly(&mut s, &mut ap, 0.0, 20.0, &forward);
        assert_eq!(s.state(), LinkState::Rebooted, "{:?}", s.transitions());
        assert_eq!(ap.arm_requests, 1, "armed once, at the start");
        assert!(ap.landed() && !ap.armed);
    }

    #[test]
    fn fault_specs_parse_or_explain() {
        assert_eq!(
            Fault::parse("heartbeat-loss@20+5").unwrap(),
            Fault::HeartbeatLoss { at_s: 20.0, for_s: 5.0 }
        );
        assert_eq!(
            Fault::parse("mode@3.5=loiter").unwrap(),
            Fault::ModeChange {
                at_s: 3.5,
                mode: CopterMode::Loiter
            }
        );
        assert_eq!(Fault::parse("reboot@30").unwrap(), Fault::Reboot { at_s: 30.0 });
        for bad in ["reboot", "mode@3=FLYING", "explode@3", "heartbeat-loss@x+1"] {
            assert!(Fault::parse(bad).unwrap_err().contains("e.g."), "{bad}");
        }
    }
}
