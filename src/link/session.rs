//! The link state machine, sans I/O: what arrived goes into [`Session::handle`], what is due
//! comes out of [`Session::poll`], both at a `now` the caller reads once (companion monotonic
//! seconds). Setpoints pass [`Session::setpoint`] only while the vehicle is in GUIDED, armed
//! and airborne, and only while we have not lost it to the pilot, a lost link or a reboot.
//!
//! ```text
//! WaitingForAutopilot -> WaitingForPosition -> Ready -> (TakingOff) -> InControl
//!   InControl -- pilot leaves GUIDED --> PilotOverride (-> InControl only if configured)
//!   any -- heartbeat silent --> Lost -- heartbeat back --> WaitingForPosition (or Rebooted)
//!   InControl -- land() --> Landing;  release() --> Released
//! ```
//! Arming and takeoff are only ever sent with `arm_and_takeoff`, once per run, and never
//! after a reboot.

use super::codec::{self, AutopilotHeartbeat, Command, MavMessage, Target};
use super::CopterMode;
use crate::config::LinkConfig;
use crate::control::setpoint::Setpoint;
use crate::control::VehicleState;
use ::mavlink::dialects::ardupilotmega as mav;
use nalgebra::{Point3, UnitQuaternion, Vector3};
use std::collections::VecDeque;

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum LinkState {
    /// No autopilot heartbeat yet.
    WaitingForAutopilot,
    /// Heartbeat seen; waiting for the EKF's position (LOCAL_POSITION_NED, EKF flags).
    WaitingForPosition,
    /// Ready, waiting for GUIDED + armed + airborne.
    Ready,
    /// Our own arm and takeoff sequence (only with --arm-and-takeoff).
    TakingOff,
    /// We command the vehicle.
    InControl,
    /// The pilot switched out of GUIDED while we were in control.
    PilotOverride,
    /// The autopilot's heartbeat stopped: nothing is sent but our heartbeat; reconnecting.
    Lost,
    /// The autopilot rebooted after we had commanded it: we never command again in this run.
    Rebooted,
    /// We commanded LAND.
    Landing,
    /// We stopped commanding for good.
    Released,
}

impl LinkState {
    /// Whether setpoints go out.
    pub fn in_control(self) -> bool {
        self == LinkState::InControl
    }
}

/// A command's end.
#[derive(Clone, Debug, PartialEq)]
pub enum CommandOutcome {
    Accepted,
    /// COMMAND_ACK with this MAV_RESULT.
    Rejected {
        result: u8,
    },
    /// No acknowledgement after every retry.
    TimedOut,
}

/// The link's state and latest telemetry, for logs and the app.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct LinkStatus {
    pub state: LinkState,
    pub mode: Option<CopterMode>,
    pub armed: bool,
    pub flying: bool,
    pub altitude_m: Option<f64>,
    pub heartbeat_age_s: Option<f64>,
    pub setpoints_sent: u64,
    pub commands_failed: u32,
    /// Why the last transition happened.
    pub reason: String,
}

#[derive(Clone, Debug)]
struct InFlight {
    cmd: Command,
    sent_at: f64,
    tries: u32,
}

/// A state change, with the time and why.
#[derive(Clone, Debug, PartialEq)]
pub struct Transition {
    pub t: f64,
    pub from: LinkState,
    pub to: LinkState,
    pub reason: String,
}

#[derive(Clone, Debug)]
pub struct Session {
    cfg: LinkConfig,
    arm_and_takeoff: bool,
    takeoff_attempted: bool,
    state: LinkState,
    reason: String,
    target: Option<Target>,
    /// Autopilot heartbeat: when (companion time) and what.
    heartbeat: Option<(f64, AutopilotHeartbeat)>,
    ever_heartbeat: bool,
    /// Latest autopilot boot time seen (ms), to detect a reboot.
    boot_ms: Option<u32>,
    rebooted: bool,
    /// We had commanded the vehicle (or were arming it) in this run.
    ever_commanded: bool,
    local: Option<(f64, Point3<f64>, Vector3<f64>)>,
    attitude: Option<(f64, UnitQuaternion<f64>)>,
    /// EKF_STATUS_REPORT: when and whether position is usable; `None` until one arrives.
    ekf_ok: Option<(f64, bool)>,
    last_heartbeat_sent: Option<f64>,
    last_stream_request: Option<f64>,
    /// Request the streams at the next poll (autopilot appeared, came back or rebooted).
    streams_needed: bool,
    queue: VecDeque<Command>,
    in_flight: Option<InFlight>,
    outcomes: Vec<(Command, CommandOutcome)>,
    /// We asked for LAND (a mode change of our own, not the pilot's).
    land_requested: bool,
    takeoff_started: f64,
    /// A heartbeat has shown GUIDED since our takeoff sequence began.
    guided_seen_in_takeoff: bool,
    /// The pilot took over at some point: control returns only if configured.
    overridden: bool,
    setpoints_sent: u64,
    commands_failed: u32,
    outbox: Vec<MavMessage>,
    transitions: Vec<Transition>,
    /// Companion clock at construction, for time_boot_ms in our messages.
    t0: f64,
}

impl Session {
    pub fn new(cfg: LinkConfig, arm_and_takeoff: bool, now: f64) -> Self {
        Self {
            cfg,
            arm_and_takeoff,
            takeoff_attempted: false,
            state: LinkState::WaitingForAutopilot,
            reason: "started".into(),
            target: None,
            heartbeat: None,
            ever_heartbeat: false,
            boot_ms: None,
            rebooted: false,
            ever_commanded: false,
            local: None,
            attitude: None,
            ekf_ok: None,
            last_heartbeat_sent: None,
            last_stream_request: None,
            streams_needed: true,
            queue: VecDeque::new(),
            in_flight: None,
            outcomes: Vec::new(),
            land_requested: false,
            takeoff_started: 0.0,
            guided_seen_in_takeoff: false,
            overridden: false,
            setpoints_sent: 0,
            commands_failed: 0,
            outbox: Vec::new(),
            transitions: Vec::new(),
            t0: now,
        }
    }

    pub fn state(&self) -> LinkState {
        self.state
    }

    pub fn transitions(&self) -> &[Transition] {
        &self.transitions
    }

    /// Commands that ended, in order.
    pub fn command_outcomes(&self) -> &[(Command, CommandOutcome)] {
        &self.outcomes
    }

    fn fresh(&self, t: f64, now: f64) -> bool {
        now - t <= self.cfg.stream_timeout_s
    }

    pub fn status(&self, now: f64) -> LinkStatus {
        let hb = self.heartbeat.map(|(_, h)| h);
        LinkStatus {
            state: self.state,
            mode: hb.map(|h| h.mode),
            armed: hb.is_some_and(|h| h.armed),
            flying: hb.is_some_and(|h| h.flying()),
            altitude_m: self.local.map(|(_, p, _)| -p.z),
            heartbeat_age_s: self.heartbeat.map(|(t, _)| now - t),
            setpoints_sent: self.setpoints_sent,
            commands_failed: self.commands_failed,
            reason: self.reason.clone(),
        }
    }

    /// The vehicle's state when position and attitude are fresh.
    pub fn vehicle_state(&self, now: f64) -> Option<VehicleState> {
        let (tl, p, v) = self.local?;
        let (ta, q) = self.attitude?;
        (self.fresh(tl, now) && self.fresh(ta, now)).then_some(VehicleState {
            t: tl,
            position_ned_m: p,
            velocity_ned_m_s: v,
            attitude: q,
        })
    }

    fn note_boot(&mut self, boot_ms: u32) {
        if let Some(prev) = self.boot_ms {
            // Boot time running backwards by more than reordering could explain: a reboot.
            if boot_ms + 2000 < prev {
                self.rebooted = true;
            }
        }
        self.boot_ms = Some(boot_ms);
    }

    /// Take in one message from system `sysid`, component `compid`.
    pub fn handle(&mut self, now: f64, sysid: u8, compid: u8, msg: &MavMessage) {
        if let Some(t) = self.target {
            if sysid != t.system {
                return;
            }
        }
        match msg {
            MavMessage::HEARTBEAT(h) => {
                if let Some(hb) = codec::decode_heartbeat(h) {
                    if self.target.is_none() {
                        self.target = Some(Target {
                            system: sysid,
                            component: compid,
                        });
                    }
                    self.heartbeat = Some((now, hb));
                    self.ever_heartbeat = true;
                }
            }
            MavMessage::LOCAL_POSITION_NED(m) => {
                let (boot, p, v) = codec::decode_local_position(m);
                self.note_boot(boot);
                if p.iter().chain(v.iter()).all(|x| x.is_finite()) {
                    self.local = Some((now, p, v));
                }
            }
            MavMessage::ATTITUDE(m) => {
                let (boot, q, _) = codec::decode_attitude(m);
                self.note_boot(boot);
                if q.coords.iter().all(|x| x.is_finite()) {
                    self.attitude = Some((now, q));
                }
            }
            MavMessage::EKF_STATUS_REPORT(m) => self.ekf_ok = Some((now, codec::ekf_position_ok(m))),
            MavMessage::COMMAND_ACK(a) => self.on_ack(now, a),
            _ => {}
        }
    }

    fn on_ack(&mut self, now: f64, a: &mav::COMMAND_ACK_DATA) {
        let Some(f) = &self.in_flight else { return };
        if a.command != f.cmd.mav_cmd() {
            return;
        }
        match codec::ack_result(a) {
            0 => {
                let f = self.in_flight.take().expect("in flight");
                self.outcomes.push((f.cmd, CommandOutcome::Accepted));
            }
            // IN_PROGRESS: keep waiting from now.
            5 => {
                if let Some(f) = self.in_flight.as_mut() {
                    f.sent_at = now;
                }
            }
            result => {
                let f = self.in_flight.take().expect("in flight");
                self.fail_command(now, f.cmd, CommandOutcome::Rejected { result });
            }
        }
    }

    fn fail_command(&mut self, now: f64, cmd: Command, outcome: CommandOutcome) {
        self.commands_failed += 1;
        let text = format!("MinNav: {} failed ({outcome:?})", cmd.describe());
        self.statustext(mav::MavSeverity::MAV_SEVERITY_WARNING, &text);
        tracing::warn!(now, "{text}");
        self.outcomes.push((cmd, outcome));
        // Later commands of a sequence make no sense without this one.
        self.queue.clear();
    }

    fn statustext(&mut self, sev: mav::MavSeverity, text: &str) {
        self.outbox.push(codec::statustext(sev, text));
    }

    fn send_command(&mut self, cmd: Command) {
        self.queue.push_back(cmd);
    }

    fn set_state(&mut self, now: f64, to: LinkState, reason: String) {
        if to == self.state {
            return;
        }
        let sev = match to {
            LinkState::PilotOverride | LinkState::Lost | LinkState::Landing => mav::MavSeverity::MAV_SEVERITY_WARNING,
            LinkState::Rebooted => mav::MavSeverity::MAV_SEVERITY_CRITICAL,
            _ => mav::MavSeverity::MAV_SEVERITY_INFO,
        };
        let text = format!("MinNav: {to:?} ({reason})");
        tracing::info!(now, from = ?self.state, to = ?to, %reason, "link state");
        self.transitions.push(Transition {
            t: now,
            from: self.state,
            to,
            reason: reason.clone(),
        });
        self.state = to;
        self.reason = reason;
        if to == LinkState::InControl {
            self.ever_commanded = true;
        }
        if to == LinkState::PilotOverride {
            self.overridden = true;
        }
        self.statustext(sev, &text);
    }

    /// GUIDED, armed, flying and above the airborne altitude, with fresh telemetry.
    fn controllable(&self, now: f64) -> Result<(), String> {
        let Some((_, hb)) = self.heartbeat else {
            return Err("no heartbeat".into());
        };
        if hb.mode != CopterMode::Guided {
            return Err(format!("mode {}", hb.mode.name()));
        }
        if !hb.armed {
            return Err("disarmed".into());
        }
        let Some(vs) = self.vehicle_state(now) else {
            return Err("no fresh position".into());
        };
        if !hb.flying() || vs.altitude_m() < self.cfg.airborne_min_altitude_m {
            return Err(format!("not airborne ({:.2} m)", vs.altitude_m()));
        }
        Ok(())
    }

    fn position_ok(&self, now: f64) -> bool {
        let local = self.local.is_some_and(|(t, _, _)| self.fresh(t, now));
        // When the autopilot reports EKF status, it must say position is usable.
        let ekf = self.ekf_ok.is_none_or(|(t, ok)| ok || !self.fresh(t, now));
        local && ekf
    }

    fn update_state(&mut self, now: f64) {
        use LinkState::*;
        let hb_fresh = self.heartbeat.is_some_and(|(t, _)| now - t <= self.cfg.heartbeat_timeout_s);
        if self.rebooted {
            self.rebooted = false;
            if self.ever_commanded || matches!(self.state, TakingOff | InControl | PilotOverride | Landing) {
                self.set_state(now, Rebooted, "autopilot boot time went backwards".into());
            } else {
                self.set_state(now, WaitingForPosition, "autopilot rebooted before we took control".into());
                self.local = None;
                self.attitude = None;
                self.streams_needed = true;
            }
        }
        if matches!(self.state, Rebooted | Released) {
            return;
        }
        if self.ever_heartbeat && !hb_fresh && self.state != Lost {
            let age = self.heartbeat.map_or(0.0, |(t, _)| now - t);
            if self.state == Landing {
                // LAND continues on the autopilot; nothing more for us to do.
                self.set_state(now, Released, format!("heartbeat lost {age:.1} s while landing"));
                return;
            }
            self.set_state(now, Lost, format!("no heartbeat for {age:.1} s"));
            self.queue.clear();
            self.in_flight = None;
            return;
        }
        let hb = self.heartbeat.map(|(_, h)| h);
        match self.state {
            WaitingForAutopilot if hb_fresh => self.set_state(now, WaitingForPosition, "autopilot heartbeat".into()),
            Lost if hb_fresh => {
                self.streams_needed = true;
                self.set_state(now, WaitingForPosition, "heartbeat back".into());
            }
            WaitingForPosition if self.position_ok(now) => self.set_state(now, Ready, "position estimate".into()),
            Ready => {
                if !self.position_ok(now) {
                    self.set_state(now, WaitingForPosition, "position estimate lost".into());
                } else if self.controllable(now).is_ok() {
                    if self.overridden && !self.cfg.resume_after_pilot_override {
                        self.set_state(
                            now,
                            PilotOverride,
                            "the pilot took over earlier; resume_after_pilot_override is off".into(),
                        );
                    } else {
                        self.set_state(now, InControl, "GUIDED, armed, airborne".into());
                    }
                } else if self.arm_and_takeoff && !self.takeoff_attempted && !self.ever_commanded {
                    self.takeoff_attempted = true;
                    self.takeoff_started = now;
                    self.ever_commanded = true;
                    if hb.is_none_or(|h| h.mode != CopterMode::Guided) {
                        self.send_command(Command::SetMode(CopterMode::Guided));
                    }
                    if hb.is_none_or(|h| !h.armed) {
                        self.send_command(Command::Arm);
                    }
                    self.send_command(Command::Takeoff {
                        altitude_m: self.cfg.takeoff_altitude_m as f32,
                    });
                    self.set_state(now, TakingOff, "--arm-and-takeoff".into());
                }
            }
            TakingOff => {
                if hb.is_some_and(|h| h.mode == CopterMode::Guided) {
                    self.guided_seen_in_takeoff = true;
                }
                let alt = self.local.map_or(0.0, |(_, p, _)| -p.z);
                let sequence_failed = self.queue.is_empty()
                    && self.in_flight.is_none()
                    && self.outcomes.last().is_some_and(|(_, o)| *o != CommandOutcome::Accepted);
                if sequence_failed {
                    self.set_state(now, Ready, "arm / takeoff refused; not retried".into());
                } else if self.controllable(now).is_ok() && alt >= 0.9 * self.cfg.takeoff_altitude_m {
                    self.set_state(now, InControl, format!("takeoff complete at {alt:.2} m"));
                } else if now - self.takeoff_started > self.cfg.takeoff_timeout_s {
                    self.queue.clear();
                    self.set_state(now, Ready, "takeoff timed out; not retried".into());
                } else if self.guided_seen_in_takeoff && hb.is_some_and(|h| h.mode != CopterMode::Guided) {
                    // The vehicle was in GUIDED and is in something else now: the pilot.
                    self.queue.clear();
                    self.set_state(
                        now,
                        PilotOverride,
                        format!("pilot switched to {} during takeoff", hb.map_or("?".into(), |h| h.mode.name())),
                    );
                }
            }
            InControl => match self.controllable(now) {
                Ok(()) => {}
                Err(why) => {
                    let mode = hb.map(|h| h.mode);
                    if mode.is_some_and(|m| m != CopterMode::Guided) {
                        if self.land_requested && mode == Some(CopterMode::Land) {
                            self.set_state(now, Landing, "LAND".into());
                        } else {
                            self.set_state(
                                now,
                                PilotOverride,
                                format!("pilot switched to {}", mode.map_or("?".into(), |m| m.name())),
                            );
                        }
                    } else {
                        self.set_state(now, Ready, why);
                    }
                }
            },
            PilotOverride if self.cfg.resume_after_pilot_override && self.controllable(now).is_ok() => {
                self.set_state(now, InControl, "pilot switched back to GUIDED".into());
            }
            _ => {}
        }
    }

    /// What is due at `now`: heartbeat, stream requests, commands and their retries, state
    /// changes (with STATUSTEXT). Returns the messages to send, in order.
    pub fn poll(&mut self, now: f64) -> Vec<MavMessage> {
        self.update_state(now);
        if self.last_heartbeat_sent.is_none_or(|t| now - t >= 1.0 / self.cfg.heartbeat_rate_hz) {
            self.last_heartbeat_sent = Some(now);
            self.outbox.push(codec::companion_heartbeat());
        }
        let hb_fresh = self.heartbeat.is_some_and(|(t, _)| now - t <= self.cfg.heartbeat_timeout_s);
        if let (Some(target), true) = (self.target, hb_fresh) {
            // Streams: requested when the autopilot appears and whenever one goes silent
            // (requests can be lost; a rebooted autopilot forgets them).
            let silent = !self.local.is_some_and(|(t, _, _)| self.fresh(t, now)) || !self.attitude.is_some_and(|(t, _)| self.fresh(t, now));
            if self.streams_needed || (silent && self.last_stream_request.is_none_or(|t| now - t >= self.cfg.stream_timeout_s)) {
                self.last_stream_request = Some(now);
                self.streams_needed = false;
                for (id, rate) in [
                    (codec::LOCAL_POSITION_NED_ID, self.cfg.stream_rate_hz),
                    (codec::ATTITUDE_ID, self.cfg.stream_rate_hz),
                    (codec::EKF_STATUS_REPORT_ID, 2.0),
                    (codec::SYS_STATUS_ID, 2.0),
                    (codec::HEARTBEAT_ID, 1.0),
                ] {
                    let c = Command::SetMessageInterval {
                        message_id: id,
                        rate_hz: rate as f32,
                    };
                    self.outbox.push(c.message(target, 0));
                }
            }
            self.pump_commands(now, target);
        }
        std::mem::take(&mut self.outbox)
    }

    fn pump_commands(&mut self, now: f64, target: Target) {
        if let Some(f) = self.in_flight.clone() {
            if now - f.sent_at < self.cfg.command_timeout_s {
                return;
            }
            if f.tries > self.cfg.command_retries {
                self.in_flight = None;
                self.fail_command(now, f.cmd, CommandOutcome::TimedOut);
            } else {
                // Retries carry an increasing confirmation number.
                self.outbox.push(f.cmd.message(target, f.tries.min(255) as u8));
                self.in_flight = Some(InFlight {
                    cmd: f.cmd,
                    sent_at: now,
                    tries: f.tries + 1,
                });
                return;
            }
        }
        if self.in_flight.is_none() {
            if let Some(cmd) = self.queue.pop_front() {
                self.outbox.push(cmd.message(target, 0));
                self.in_flight = Some(InFlight {
                    cmd,
                    sent_at: now,
                    tries: 1,
                });
            }
        }
    }

    /// SET_POSITION_TARGET_LOCAL_NED for `sp`, only while in control. `None` otherwise (or
    /// when the setpoint cannot be encoded).
    pub fn setpoint(&mut self, now: f64, sp: &Setpoint) -> Option<MavMessage> {
        self.update_state(now);
        if !self.state.in_control() {
            return None;
        }
        let target = self.target?;
        let ms = ((now - self.t0).max(0.0) * 1e3) as u32;
        match codec::setpoint_message(sp, ms, target) {
            Ok(m) => {
                self.setpoints_sent += 1;
                Some(m)
            }
            Err(e) => {
                tracing::warn!(now, "setpoint not sent: {e}");
                None
            }
        }
    }

    /// Command LAND (idempotent). Only while we command the vehicle (or are taking off).
    pub fn land(&mut self, now: f64, why: &str) {
        if self.land_requested || !matches!(self.state, LinkState::InControl | LinkState::TakingOff) {
            return;
        }
        self.land_requested = true;
        self.queue.clear();
        self.send_command(Command::SetMode(CopterMode::Land));
        self.set_state(now, LinkState::Landing, why.to_string());
    }

    /// Stop commanding for good.
    pub fn release(&mut self, now: f64, why: &str) {
        self.queue.clear();
        self.set_state(now, LinkState::Released, why.to_string());
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::config::Config;
    use crate::control::setpoint::{SetpointFrame, Yaw};

    pub(crate) fn cfg() -> LinkConfig {
        Config::default_config().link
    }

    /// A scripted autopilot on the other side of a session.
    pub(crate) struct Fake {
        pub mode: CopterMode,
        pub armed: bool,
        pub alt: f64,
        pub boot_ms: u32,
    }

    impl Fake {
        pub fn flying() -> Self {
            Self {
                mode: CopterMode::Guided,
                armed: true,
                alt: 1.2,
                boot_ms: 60_000,
            }
        }

        pub fn feed(&mut self, s: &mut Session, now: f64, heartbeat: bool) {
            self.boot_ms += 100;
            if heartbeat {
                let status = if self.armed && self.alt > 0.05 {
                    mav::MavState::MAV_STATE_ACTIVE
                } else {
                    mav::MavState::MAV_STATE_STANDBY
                };
                s.handle(now, 1, 1, &codec::autopilot_heartbeat(self.mode, self.armed, status));
                s.handle(
                    now,
                    1,
                    1,
                    &MavMessage::LOCAL_POSITION_NED(mav::LOCAL_POSITION_NED_DATA {
                        time_boot_ms: self.boot_ms,
                        z: -self.alt as f32,
                        ..Default::default()
                    }),
                );
                s.handle(
                    now,
                    1,
                    1,
                    &MavMessage::ATTITUDE(mav::ATTITUDE_DATA {
                        time_boot_ms: self.boot_ms,
                        ..Default::default()
                    }),
                );
            }
        }
    }

    fn hover() -> Setpoint {
        Setpoint::velocity(0.0, SetpointFrame::LocalNed, Vector3::zeros(), Yaw::Rate(0.0))
    }

    /// Run the session against the fake for `secs` at 10 Hz from `t`; returns the end time and
    /// every message sent.
    pub(crate) fn run(s: &mut Session, f: &mut Fake, t: f64, secs: f64, heartbeat: bool) -> (f64, Vec<MavMessage>) {
        let mut out = Vec::new();
        let mut now = t;
        while now < t + secs - 1e-9 {
            now += 0.1;
            f.feed(s, now, heartbeat);
            out.extend(s.poll(now));
        }
        (now, out)
    }

    fn count(msgs: &[MavMessage], pred: impl Fn(&MavMessage) -> bool) -> usize {
        msgs.iter().filter(|m| pred(m)).count()
    }

    fn is_cmd(m: &MavMessage, c: mav::MavCmd) -> bool {
        matches!(m, MavMessage::COMMAND_LONG(x) if x.command == c)
    }

    #[test]
    fn takes_control_only_in_guided_armed_airborne_and_never_arms_without_the_flag() {
        let mut s = Session::new(cfg(), false, 0.0);
        assert!(s.setpoint(0.0, &hover()).is_none());
        let mut f = Fake {
            mode: CopterMode::Loiter,
            armed: false,
            alt: 0.0,
            boot_ms: 50_000,
        };
        let (t, out) = run(&mut s, &mut f, 0.0, 3.0, true);
        assert_eq!(s.state(), LinkState::Ready);
        assert!(
            count(&out, |m| is_cmd(m, mav::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL)) >= 4,
            "streams requested"
        );
        assert_eq!(count(&out, |m| is_cmd(m, mav::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM)), 0);
        assert_eq!(count(&out, |m| is_cmd(m, mav::MavCmd::MAV_CMD_NAV_TAKEOFF)), 0);
        assert_eq!(count(&out, |m| matches!(m, MavMessage::HEARTBEAT(_))), 3, "1 Hz heartbeat");
        assert!(s.setpoint(t, &hover()).is_none(), "no setpoints when not in control");
        // The pilot arms and takes off in GUIDED: we take control.
        f.mode = CopterMode::Guided;
        f.armed = true;
        f.alt = 1.0;
        let (t, out) = run(&mut s, &mut f, t, 0.3, true);
        assert_eq!(s.state(), LinkState::InControl);
        assert!(
            count(&out, |m| matches!(m, MavMessage::STATUSTEXT(_))) >= 1,
            "state change announced"
        );
        assert!(matches!(
            s.setpoint(t, &hover()),
            Some(MavMessage::SET_POSITION_TARGET_LOCAL_NED(_))
        ));
    }

    #[test]
    fn arm_and_takeoff_sequence_with_acks_and_retries() {
        let mut s = Session::new(cfg(), true, 0.0);
        let mut f = Fake {
            mode: CopterMode::Stabilize,
            armed: false,
            alt: 0.0,
            boot_ms: 50_000,
        };
        let (t, out) = run(&mut s, &mut f, 0.0, 1.0, true);
        assert_eq!(s.state(), LinkState::TakingOff);
        assert_eq!(count(&out, |m| is_cmd(m, mav::MavCmd::MAV_CMD_DO_SET_MODE)), 1);
        // No ack: resent every command_timeout_s with a rising confirmation, then given up.
        let (t, out) = run(
            &mut s,
            &mut f,
            t,
            1.0 + cfg().command_timeout_s * (cfg().command_retries as f64 + 1.0),
            true,
        );
        let confirmations: Vec<u8> = out
            .iter()
            .filter_map(|m| match m {
                MavMessage::COMMAND_LONG(c) if c.command == mav::MavCmd::MAV_CMD_DO_SET_MODE => Some(c.confirmation),
                _ => None,
            })
            .collect();
        assert_eq!(confirmations, (1..=cfg().command_retries as u8).collect::<Vec<_>>());
        assert_eq!(s.command_outcomes().last().unwrap().1, CommandOutcome::TimedOut);
        assert_eq!(
            count(&out, |m| is_cmd(m, mav::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM)),
            0,
            "no arming after a failed mode change"
        );
        let (_, _) = run(&mut s, &mut f, t, 0.2, true);
        assert_eq!(s.state(), LinkState::Ready, "sequence abandoned, never retried");
        let (_, out) = run(&mut s, &mut f, t + 0.2, 5.0, true);
        assert_eq!(
            count(
                &out,
                |m| matches!(m, MavMessage::COMMAND_LONG(c) if c.command != mav::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL)
            ),
            0
        );
    }

    fn ack(s: &mut Session, now: f64, cmd: mav::MavCmd, result: mav::MavResult) {
        s.handle(
            now,
            1,
            1,
            &MavMessage::COMMAND_ACK(mav::COMMAND_ACK_DATA {
                command: cmd,
                result,
                ..Default::default()
            }),
        );
    }

    #[test]
    fn acknowledged_takeoff_hands_over_control_and_a_rejection_stops_the_sequence() {
        let mut s = Session::new(cfg(), true, 0.0);
        let mut f = Fake {
            mode: CopterMode::Guided,
            armed: false,
            alt: 0.0,
            boot_ms: 50_000,
        };
        let (t, out) = run(&mut s, &mut f, 0.0, 1.0, true);
        assert_eq!(count(&out, |m| is_cmd(m, mav::MavCmd::MAV_CMD_DO_SET_MODE)), 0, "already GUIDED");
        assert_eq!(count(&out, |m| is_cmd(m, mav::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM)), 1);
        ack(
            &mut s,
            t,
            mav::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            mav::MavResult::MAV_RESULT_ACCEPTED,
        );
        f.armed = true;
        let (t, out) = run(&mut s, &mut f, t, 0.2, true);
        assert_eq!(count(&out, |m| is_cmd(m, mav::MavCmd::MAV_CMD_NAV_TAKEOFF)), 1);
        ack(&mut s, t, mav::MavCmd::MAV_CMD_NAV_TAKEOFF, mav::MavResult::MAV_RESULT_ACCEPTED);
        f.alt = 0.5;
        run(&mut s, &mut f, t, 0.2, true);
        assert_eq!(s.state(), LinkState::TakingOff, "still climbing");
        f.alt = 1.15;
        run(&mut s, &mut f, t + 0.2, 0.2, true);
        assert_eq!(s.state(), LinkState::InControl);

        // A refused arm ("Need Position Estimate", MAV_RESULT_FAILED) ends the sequence.
        let mut s = Session::new(cfg(), true, 0.0);
        let mut f = Fake {
            mode: CopterMode::Guided,
            armed: false,
            alt: 0.0,
            boot_ms: 50_000,
        };
        let (t, _) = run(&mut s, &mut f, 0.0, 1.0, true);
        ack(
            &mut s,
            t,
            mav::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            mav::MavResult::MAV_RESULT_FAILED,
        );
        let (_, out) = run(&mut s, &mut f, t, 3.0, true);
        assert_eq!(s.command_outcomes().last().unwrap().1, CommandOutcome::Rejected { result: 4 });
        assert_eq!(count(&out, |m| is_cmd(m, mav::MavCmd::MAV_CMD_NAV_TAKEOFF)), 0);
        assert_eq!(s.state(), LinkState::Ready);
    }

    #[test]
    fn heartbeat_loss_stops_commanding_and_reconnects() {
        let mut s = Session::new(cfg(), false, 0.0);
        let mut f = Fake::flying();
        let (t, _) = run(&mut s, &mut f, 0.0, 1.0, true);
        assert_eq!(s.state(), LinkState::InControl);
        let (t, _) = run(&mut s, &mut f, t, cfg().heartbeat_timeout_s + 0.2, false);
        assert_eq!(s.state(), LinkState::Lost);
        assert!(s.setpoint(t, &hover()).is_none(), "nothing commanded while lost");
        let (t, out) = run(&mut s, &mut f, t, 1.0, true);
        assert!(
            count(&out, |m| is_cmd(m, mav::MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL)) >= 4,
            "streams requested again"
        );
        assert_eq!(s.state(), LinkState::InControl, "reconnected, still GUIDED and flying");
        assert!(s.setpoint(t, &hover()).is_some());
    }

    #[test]
    fn pilot_mode_change_wins_at_once_and_resume_is_opt_in() {
        for resume in [false, true] {
            let mut c = cfg();
            c.resume_after_pilot_override = resume;
            let mut s = Session::new(c, false, 0.0);
            let mut f = Fake::flying();
            let (t, _) = run(&mut s, &mut f, 0.0, 1.0, true);
            assert!(s.setpoint(t, &hover()).is_some());
            f.mode = CopterMode::Loiter;
            f.feed(&mut s, t + 0.01, true);
            assert!(s.setpoint(t + 0.01, &hover()).is_none(), "the very next setpoint is withheld");
            assert_eq!(s.state(), LinkState::PilotOverride);
            f.mode = CopterMode::Guided;
            let (t, _) = run(&mut s, &mut f, t + 0.01, 1.0, true);
            assert_eq!(s.setpoint(t, &hover()).is_some(), resume, "resume = {resume}");
        }
    }

    #[test]
    fn autopilot_reboot_ends_control_for_good() {
        let mut s = Session::new(cfg(), true, 0.0);
        let mut f = Fake::flying();
        let (t, _) = run(&mut s, &mut f, 0.0, 1.0, true);
        assert_eq!(s.state(), LinkState::InControl);
        // Reboot: boot time restarts, disarmed on the ground, GUIDED again (say).
        f.boot_ms = 0;
        f.armed = false;
        f.alt = 0.0;
        let (t, out) = run(&mut s, &mut f, t, 1.0, true);
        assert_eq!(s.state(), LinkState::Rebooted);
        f.armed = true;
        f.alt = 1.2;
        let (t, out2) = run(&mut s, &mut f, t, 2.0, true);
        assert_eq!(s.state(), LinkState::Rebooted);
        assert!(s.setpoint(t, &hover()).is_none());
        for m in out.iter().chain(&out2) {
            assert!(
                !is_cmd(m, mav::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM),
                "never re-armed after a reboot"
            );
        }
    }

    #[test]
    fn land_is_ours_not_a_pilot_override() {
        let mut s = Session::new(cfg(), false, 0.0);
        let mut f = Fake::flying();
        let (t, _) = run(&mut s, &mut f, 0.0, 1.0, true);
        s.land(t, "camera stall");
        s.land(t, "again");
        let out = s.poll(t);
        assert_eq!(count(&out, |m| is_cmd(m, mav::MavCmd::MAV_CMD_DO_SET_MODE)), 1);
        assert_eq!(s.state(), LinkState::Landing);
        assert!(s.setpoint(t, &hover()).is_none());
        f.mode = CopterMode::Land;
        run(&mut s, &mut f, t, 1.0, true);
        assert_eq!(s.state(), LinkState::Landing);
    }
}
