//! What reaches the vehicle, pure: the core's decision passes only while the link is in
//! control and perception is alive. Every failure path ends in hover or LAND, never in a
//! stale setpoint:
//!
//! | condition | action |
//! |---|---|
//! | link not in control (pilot override, lost, rebooted, not GUIDED) | send nothing (the pilot's mode wins; the autopilot's GUID_TIMEOUT stops a velocity target) |
//! | no valid percept (camera stall, invalid flow) for `percept_timeout_s` | hover |
//! | ... still none `land_after_s` after hovering began | LAND |
//! | goal reached | hover or LAND (`fly.goal_action`) |
//! | shutdown (SIGINT / SIGTERM) | hover `shutdown_hover_s`, then release |
//!
//! The geofence is applied before this, by the core's supervisor, to every setpoint.

use crate::config::{FlyConfig, GoalAction};
use crate::control::setpoint::Setpoint;

#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub enum Reason {
    CameraStall { age_s: f64 },
    InvalidFlow { age_s: f64 },
    GoalReached,
    Shutdown,
}

impl std::fmt::Display for Reason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Reason::CameraStall { age_s } => write!(f, "camera stall ({age_s:.1} s)"),
            Reason::InvalidFlow { age_s } => write!(f, "no valid flow ({age_s:.1} s)"),
            Reason::GoalReached => write!(f, "goal reached"),
            Reason::Shutdown => write!(f, "shutdown"),
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub enum Action {
    /// Not in control: send nothing.
    Silent,
    /// Send the core's setpoint.
    Send(Setpoint),
    /// Send hover (zero velocity, zero yaw rate) instead.
    Hover(Reason),
    /// Command LAND; send no more setpoints.
    Land(Reason),
    /// Stop commanding for good.
    Release(Reason),
}

#[derive(Clone, Debug)]
pub struct Guard {
    cfg: FlyConfig,
    started: f64,
    /// When the link last came into control; None while it is not.
    control_since: Option<f64>,
    last_frame: Option<f64>,
    last_valid: Option<f64>,
    hover_since: Option<f64>,
    latched: Option<Action>,
    shutdown_at: Option<f64>,
}

impl Guard {
    pub fn new(cfg: FlyConfig, now: f64) -> Self {
        Self {
            cfg,
            started: now,
            control_since: None,
            last_frame: None,
            last_valid: None,
            hover_since: None,
            latched: None,
            shutdown_at: None,
        }
    }

    /// A frame arrived from the camera at `now`.
    pub fn on_frame(&mut self, now: f64) {
        self.last_frame = Some(now);
    }

    /// A flow field was computed at `now`; `valid`: finite, right shape, estimator succeeded.
    pub fn on_flow(&mut self, now: f64, valid: bool) {
        if valid {
            self.last_valid = Some(now);
        }
    }

    /// SIGINT / SIGTERM.
    pub fn shutdown(&mut self, now: f64) {
        self.shutdown_at.get_or_insert(now);
    }

    /// Perception counts as dead after `percept_timeout_s` without a valid percept, timed from
    /// the later of that percept and the moment control began: what happened before we were in
    /// control (waiting on the ground, a camera that starts with the flight) is not held
    /// against the flight.
    fn degraded(&self, now: f64) -> Option<Reason> {
        let from = self.control_since.unwrap_or(self.started);
        let since_valid = now - self.last_valid.unwrap_or(self.started).max(from);
        if since_valid <= self.cfg.percept_timeout_s {
            return None;
        }
        let frame_age = now - self.last_frame.unwrap_or(self.started).max(from);
        Some(if frame_age > self.cfg.percept_timeout_s {
            Reason::CameraStall { age_s: frame_age }
        } else {
            Reason::InvalidFlow { age_s: since_valid }
        })
    }

    /// The action for this control step. `decision`: the core's (already checked and fenced)
    /// setpoint; `in_control`: the link says we command the vehicle.
    pub fn step(&mut self, now: f64, in_control: bool, goal_reached: bool, decision: Setpoint) -> Action {
        if !in_control {
            // The hover-then-LAND clock runs only while we command the vehicle.
            self.control_since = None;
            self.hover_since = None;
        } else if self.control_since.is_none() {
            self.control_since = Some(now);
        }
        if let Some(t) = self.shutdown_at {
            if matches!(self.latched, Some(Action::Land(_))) {
                return Action::Release(Reason::Shutdown);
            }
            return if in_control && now - t < self.cfg.shutdown_hover_s {
                Action::Hover(Reason::Shutdown)
            } else {
                Action::Release(Reason::Shutdown)
            };
        }
        if let Some(a) = &self.latched {
            return match a {
                Action::Land(_) => a.clone(),
                _ if !in_control => Action::Silent,
                _ => a.clone(),
            };
        }
        if goal_reached {
            let a = match self.cfg.goal_action {
                GoalAction::Hover => Action::Hover(Reason::GoalReached),
                GoalAction::Land => Action::Land(Reason::GoalReached),
            };
            self.latched = Some(a.clone());
            return if in_control || matches!(a, Action::Land(_)) {
                a
            } else {
                Action::Silent
            };
        }
        if !in_control {
            return Action::Silent;
        }
        match self.degraded(now) {
            Some(r) => {
                let since = *self.hover_since.get_or_insert(now);
                if now - since >= self.cfg.land_after_s {
                    self.latched = Some(Action::Land(r.clone()));
                    return Action::Land(r);
                }
                Action::Hover(r)
            }
            None => {
                self.hover_since = None;
                Action::Send(decision)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::control::setpoint::{SetpointFrame, Yaw};
    use nalgebra::Vector3;

    fn fwd(t: f64) -> Setpoint {
        Setpoint::velocity(t, SetpointFrame::BodyNed, Vector3::x(), Yaw::Rate(0.0))
    }

    fn guard() -> (Guard, FlyConfig) {
        let c = Config::default_config().fly;
        (Guard::new(c.clone(), 0.0), c)
    }

    #[test]
    fn healthy_perception_passes_the_decision_only_in_control() {
        let (mut g, _) = guard();
        g.on_frame(0.1);
        g.on_flow(0.1, true);
        assert_eq!(g.step(0.1, true, false, fwd(0.1)), Action::Send(fwd(0.1)));
        assert_eq!(g.step(0.1, false, false, fwd(0.1)), Action::Silent);
    }

    /// Step at 20 Hz from `t0` to `t1`, feeding frames / flow as told; the last action and the
    /// time of the first hover and first LAND.
    fn run(g: &mut Guard, t0: f64, t1: f64, frames: bool, valid: bool) -> (Action, Option<f64>, Option<f64>) {
        let (mut first_hover, mut first_land, mut last) = (None, None, Action::Silent);
        let mut t = t0;
        while t < t1 {
            if frames {
                g.on_frame(t);
                g.on_flow(t, valid);
            }
            last = g.step(t, true, false, fwd(t));
            match &last {
                Action::Hover(_) => {
                    first_hover.get_or_insert(t);
                }
                Action::Land(_) => {
                    first_land.get_or_insert(t);
                }
                _ => {}
            }
            t += 0.05;
        }
        (last, first_hover, first_land)
    }

    #[test]
    fn camera_stall_hovers_then_lands_after_the_timeout() {
        let (mut g, c) = guard();
        run(&mut g, 0.0, 1.0, true, true);
        let (last, hover, land) = run(&mut g, 1.0, 1.0 + c.percept_timeout_s + c.land_after_s + 1.0, false, true);
        let hover = hover.expect("hovered");
        assert!((hover - 1.0 - c.percept_timeout_s).abs() < 0.11, "hover at {hover}");
        let land = land.expect("landed");
        assert!((land - hover - c.land_after_s).abs() < 0.11, "land at {land}");
        assert!(matches!(last, Action::Land(Reason::CameraStall { .. })), "{last:?}");
        // Frames coming back do not undo LAND.
        let (last, _, _) = run(&mut g, 10.0, 11.0, true, true);
        assert!(matches!(last, Action::Land(_)));
    }

    #[test]
    fn nan_flow_hovers_then_lands_and_recovery_before_the_timeout_resumes() {
        let (mut g, c) = guard();
        run(&mut g, 0.0, 1.0, true, true);
        let (last, hover, land) = run(&mut g, 1.0, 1.0 + c.percept_timeout_s + 0.5, true, false);
        assert!(hover.is_some() && land.is_none());
        assert!(matches!(last, Action::Hover(Reason::InvalidFlow { .. })), "{last:?}");
        let (last, _, _) = run(&mut g, 2.0, 2.5, true, true);
        assert!(matches!(last, Action::Send(_)), "recovered: {last:?}");
        let (last, _, land) = run(&mut g, 2.5, 2.5 + c.percept_timeout_s + c.land_after_s + 0.2, true, false);
        assert!(
            land.is_some() && matches!(last, Action::Land(Reason::InvalidFlow { .. })),
            "{last:?}"
        );
    }

    #[test]
    fn time_before_control_is_not_held_against_the_flight() {
        // Waiting on the ground for 40 s with no camera frames (the SITL camera draws the
        // scene only once the corridor is laid out at control start), then control begins.
        let (mut g, c) = guard();
        let mut t = 0.0;
        while t < 40.0 {
            assert_eq!(g.step(t, false, false, fwd(t)), Action::Silent);
            t += 0.05;
        }
        // The first step in control passes the decision, not a LAND for a 40 s "stall".
        assert_eq!(g.step(t, true, false, fwd(t)), Action::Send(fwd(t)));
        // Frames then arrive and keep perception alive.
        let (last, hover, land) = run(&mut g, t + 0.05, t + 5.0, true, true);
        assert_eq!((hover, land), (None, None));
        assert!(matches!(last, Action::Send(_)));
        // A camera that never starts still hovers after the timeout and lands after that.
        let (mut g, _) = guard();
        for i in 0..800 {
            g.step(i as f64 * 0.05, false, false, fwd(0.0));
        }
        let (_, hover, land) = run(&mut g, 40.0, 40.0 + c.percept_timeout_s + c.land_after_s + 1.0, false, false);
        let (hover, land) = (hover.expect("hovers"), land.expect("lands"));
        assert!(
            hover - 40.0 > c.percept_timeout_s - 0.06 && hover - 40.0 <= c.percept_timeout_s + 0.06,
            "hover at {hover}"
        );
        assert!((land - hover - c.land_after_s).abs() <= 0.06, "land at {land}");
    }

    #[test]
    fn goal_reached_hovers_or_lands_as_configured() {
        for (action, want_land) in [(GoalAction::Hover, false), (GoalAction::Land, true)] {
            let (_, mut c) = guard();
            c.goal_action = action;
            let mut g = Guard::new(c, 0.0);
            g.on_frame(0.0);
            g.on_flow(0.0, true);
            let a = g.step(0.0, true, true, fwd(0.0));
            assert_eq!(matches!(a, Action::Land(Reason::GoalReached)), want_land, "{a:?}");
            assert_eq!(matches!(a, Action::Hover(Reason::GoalReached)), !want_land, "{a:?}");
            // Latched: the goal stays reached.
            g.on_flow(0.1, true);
            assert_eq!(g.step(0.1, true, false, fwd(0.1)), a);
        }
    }

    #[test]
    fn shutdown_hovers_then_releases() {
        let (mut g, c) = guard();
        g.on_frame(0.0);
        g.on_flow(0.0, true);
        g.shutdown(1.0);
        assert_eq!(g.step(1.0, true, false, fwd(1.0)), Action::Hover(Reason::Shutdown));
        assert_eq!(
            g.step(1.0 + c.shutdown_hover_s + 0.01, true, false, fwd(1.0)),
            Action::Release(Reason::Shutdown)
        );
        let (mut g, _) = guard();
        g.shutdown(0.0);
        assert_eq!(
            g.step(0.0, false, false, fwd(0.0)),
            Action::Release(Reason::Shutdown),
            "nothing to hover"
        );
    }
}
