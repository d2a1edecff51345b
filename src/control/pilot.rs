//! The whole navigation core behind one struct, so every driver (simulator, onboard app, replay)
//! runs the same code: flow fields in ([`Pilot::perceive`]), percepts applied when they arrive
//! ([`Pilot::on_percept`]), one checked setpoint out per control step ([`Pilot::step`]).
//! Pure: no I/O, no clock; `now` is passed in.

use super::dodge::DodgePlanner;
use super::navigator::{Navigator, Phase};
use super::supervisor::{Decision, Supervisor};
use super::{Geofence, Goal, VehicleState};
use crate::baseline::DepthPlanner;
use crate::config::{Config, FreeSpaceConfig};
use crate::flow::FlowField;
use crate::geometry::Intrinsics;
use crate::perception::detector::{DynamicDetector, Threat};
use crate::perception::free_space::{self, FreeSpace};
use crate::perception::EgoMotion;
use crate::sim::render::Frame;

/// What perception made of one flow field.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Percept {
    /// Time of the flow field (its second frame).
    pub t: f64,
    pub free: Option<FreeSpace>,
    pub threat: Option<Threat>,
}

/// What decides the non-reflex motion.
enum Planner {
    /// MinNav: explore / align / forward on free space from flow.
    MinNav(Box<Navigator>),
    /// The metric-depth reference planner.
    Depth(Box<DepthPlanner>),
}

pub struct Pilot {
    detector: DynamicDetector,
    free_cfg: FreeSpaceConfig,
    planner: Planner,
    dodge: DodgePlanner,
    supervisor: Supervisor,
    /// Newest free space not yet handed to the navigator.
    free: Option<FreeSpace>,
}

impl Pilot {
    /// MinNav, with or without the exploratory move.
    pub fn minnav(cfg: &Config, goal: Goal, fence: Geofence, explore: bool, now: f64) -> Self {
        Self::with_planner(
            cfg,
            fence,
            Planner::MinNav(Box::new(Navigator::new(cfg.navigator.clone(), goal, explore, now))),
        )
    }

    /// The depth baseline (fed with [`Pilot::observe_depth`], not flow).
    pub fn depth_baseline(cfg: &Config, goal: Goal, fence: Geofence) -> Self {
        Self::with_planner(cfg, fence, Planner::Depth(Box::new(DepthPlanner::new(cfg.baseline.clone(), goal))))
    }

    fn with_planner(cfg: &Config, fence: Geofence, planner: Planner) -> Self {
        Self {
            detector: DynamicDetector::new(cfg.detector.clone()),
            free_cfg: cfg.free_space.clone(),
            planner,
            dodge: DodgePlanner::new(cfg.dodge.clone()),
            supervisor: Supervisor::new(cfg.supervisor.clone(), fence),
            free: None,
        }
    }

    /// Perception on one flow field: the detector (which needs every field, two running) and
    /// free space. `ego` is the camera motion over the interval the flow spans.
    pub fn perceive(&mut self, flow: &FlowField, intrinsics: &Intrinsics, ego: &EgoMotion) -> Percept {
        Percept {
            t: flow.t,
            threat: self.detector.update(flow, intrinsics, ego),
            free: free_space::find(flow, intrinsics, ego, &self.free_cfg).ok().flatten(),
        }
    }

    /// The flow for a frame was invalid: it is never a percept, and the detector's streak of
    /// consecutive frames is broken.
    pub fn flow_failed(&mut self) {
        self.detector.reset();
    }

    /// Apply a percept that has arrived at `now`. Returns true when it started a dodge.
    pub fn on_percept(&mut self, now: f64, percept: &Percept, state: &VehicleState) -> bool {
        let mut dodged = false;
        if let Some(th) = &percept.threat {
            let before = self.dodge.count;
            self.dodge.on_threat(now, th, state, self.supervisor.fence());
            dodged = self.dodge.count > before;
            if dodged {
                tracing::debug!(t = now, flow_t = th.t, centre = ?th.centre, motion = ?th.image_velocity, dir = ?self.dodge.active(), "dodge");
            }
        }
        if let Some(f) = &percept.free {
            self.free = Some(f.clone());
        }
        dodged
    }

    /// Depth baseline only: a rendered frame with metric depth. Returns true when it started a
    /// dodge.
    pub fn observe_depth(&mut self, now: f64, frame: Frame, state: &VehicleState) -> bool {
        let Planner::Depth(b) = &mut self.planner else {
            return false;
        };
        let before = self.dodge.count;
        b.observe(now, frame, state, &mut self.dodge, self.supervisor.fence());
        self.dodge.count > before
    }

    /// One control step: dodge preempts the planner; the supervisor checks what leaves.
    pub fn step(&mut self, now: f64, state: &VehicleState) -> Decision {
        let dodge_sp = self.dodge.command(now);
        let free = self.free.take();
        let planned = match &mut self.planner {
            Planner::MinNav(nav) => {
                if dodge_sp.is_some() {
                    nav.interrupt(now);
                    None
                } else {
                    Some(nav.step(now, state, free.as_ref()))
                }
            }
            Planner::Depth(b) => Some(b.command(now, state)),
        };
        self.supervisor.arbitrate(now, state, planned, dodge_sp)
    }

    pub fn fence(&self) -> &Geofence {
        self.supervisor.fence()
    }

    /// The navigator's phase (None for the depth baseline).
    pub fn phase(&self) -> Option<Phase> {
        match &self.planner {
            Planner::MinNav(n) => Some(n.phase()),
            Planner::Depth(_) => None,
        }
    }

    pub fn dodges(&self) -> u32 {
        self.dodge.count
    }

    /// Explore / align / forward cycles flown (0 for the depth baseline).
    pub fn iterations(&self) -> u32 {
        match &self.planner {
            Planner::MinNav(n) => n.iterations,
            Planner::Depth(_) => 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::supervisor::Source;
    use nalgebra::{Point3, UnitQuaternion, Vector2, Vector3};

    fn state(t: f64) -> VehicleState {
        VehicleState {
            t,
            position_ned_m: Point3::new(2.0, 0.0, -1.2),
            velocity_ned_m_s: Vector3::zeros(),
            attitude: UnitQuaternion::identity(),
        }
    }

    fn pilot() -> Pilot {
        let goal = Goal {
            start: Point3::new(0.0, 0.0, -1.2),
            heading_rad: 0.0,
            distance_m: 12.0,
        };
        let fence = Geofence {
            min: Point3::new(-1.0, -2.0, -3.5),
            max: Point3::new(13.0, 2.0, -0.2),
        };
        Pilot::minnav(&Config::default_config(), goal, fence, true, 0.0)
    }

    #[test]
    fn a_threat_percept_makes_the_next_setpoints_a_dodge_until_it_ends() {
        let mut p = pilot();
        assert_eq!(p.step(0.0, &state(0.0)).source, Source::Navigator);
        let threat = Threat {
            t: 0.05,
            centre: Vector2::new(0.1, 0.0),
            image_velocity: Vector2::new(-1.0, 0.0),
            area_fraction: 0.02,
            bbox_px: [80, 50, 95, 65],
        };
        let percept = Percept {
            t: 0.05,
            free: None,
            threat: Some(threat),
        };
        assert!(p.on_percept(0.1, &percept, &state(0.1)));
        let d = p.step(0.1, &state(0.1));
        assert_eq!(d.source, Source::Dodge);
        assert_eq!(p.dodges(), 1);
        // The reflex is short; afterwards the navigator has the vehicle again.
        let after = p.step(5.0, &state(5.0));
        assert_eq!(after.source, Source::Navigator);
    }
}
