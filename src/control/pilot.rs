//! The whole navigation core behind one struct, so every driver (simulator, onboard app, replay)
//! runs the same code: flow fields in ([`Pilot::perceive`]), percepts applied when they arrive
//! ([`Pilot::on_percept`]), one checked setpoint out per control step ([`Pilot::step`]).
//! Pure: no I/O, no clock; `now` is passed in.

use super::dodge::{DodgePlanner, Surroundings};
use super::navigator::{HoleView, Navigator, Phase};
use super::supervisor::{Decision, Supervisor};
use super::{Geofence, Goal, VehicleState};
use crate::baseline::DepthPlanner;
use crate::config::{Config, FreeSpaceConfig, MemoryConfig, PerceptionPart};
use crate::flow::{FlowField, Gray};
use crate::geometry::Intrinsics;
use crate::perception::detector::{DynamicDetector, Threat};
use crate::perception::free_space::{self, FreeSpace};
use crate::perception::memory::{PointMemory, VOXEL_M};
use crate::perception::parallax::{self, NearPoints};
use crate::perception::EgoMotion;
use crate::sim::render::Frame;
use std::collections::VecDeque;

/// What perception made of one flow field.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Percept {
    /// Time of the flow field (its second frame).
    pub t: f64,
    pub free: Option<FreeSpace>,
    pub threat: Option<Threat>,
    /// Fraction of each image sector that is not free (see [`free_space::blocked_sectors`]):
    /// the dodge keeps out of directions full of near things.
    #[serde(default)]
    pub blocked_sectors: Option<[f64; free_space::SECTORS]>,
    /// Near static points flow parallax gave depth to (MinNav's memory). Not recorded: a
    /// recorded flight's flow inputs give them again.
    #[serde(skip)]
    pub near: NearPoints,
}

/// What a frame's perception may get beside its flow field.
#[derive(Clone, Copy, Default)]
pub struct Beside<'a> {
    /// Flow from a frame `free_space.baseline_frames` back to this one, with the camera's
    /// motion over that span: free space is found in it.
    pub long: Option<(&'a FlowField, &'a EgoMotion)>,
    /// The two frames the flow runs between, for the detector where its
    /// `min_static_rejection` asks for them.
    pub images: Option<(Gray<'a>, Gray<'a>)>,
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
    /// Flow summed over the frames of one sideways move, for free space.
    accumulator: free_space::Accumulator,
    /// The same for the memory's flow (`memory.from_summed_flow`) when free space's sum is not
    /// it: the ablation gave the two other flows, or free space does not sum.
    memory_accumulator: free_space::Accumulator,
    planner: Planner,
    dodge: DodgePlanner,
    supervisor: Supervisor,
    /// Newest free space not yet handed to the navigator.
    free: Option<FreeSpace>,
    /// Newest per-sector nearness.
    blocked_sectors: Option<[f64; free_space::SECTORS]>,
    memory_cfg: MemoryConfig,
    /// Near static points that left the view (MinNav only).
    memory: PointMemory,
    /// Recent vehicle states, to place near points with the pose their flow was seen from.
    history: VecDeque<VehicleState>,
    /// A dodge was made in the plane of a hole being passed, with the navigator's
    /// `frames_passed` then: `passing_consecutive_frames` rests until a hole is passed (once
    /// per hole).
    dodged_in_hole: Option<u32>,
}

/// How much vehicle state history the pilot keeps: more than a percept's latency.
const HISTORY_S: f64 = 1.0;

/// Near points lower than this are the floor, not remembered.
const FLOOR_POINT_MAX_ALT_M: f64 = 0.25;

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
            accumulator: Default::default(),
            memory_accumulator: Default::default(),
            planner,
            dodge: DodgePlanner::new(cfg.dodge.clone()),
            supervisor: Supervisor::new(cfg.supervisor.clone(), fence),
            free: None,
            blocked_sectors: None,
            memory_cfg: cfg.memory.clone(),
            memory: PointMemory::confirming(cfg.memory.confirm_frames as usize, cfg.memory.confirm_window_s),
            history: VecDeque::new(),
            dodged_in_hole: None,
        }
    }

    fn remember_state(&mut self, state: &VehicleState) {
        if self.history.back().is_some_and(|b| state.t <= b.t) {
            return;
        }
        self.history.push_back(*state);
        while self.history.front().is_some_and(|f| state.t - f.t > HISTORY_S) {
            self.history.pop_front();
        }
    }

    /// The vehicle state at `t`, interpolated from the history; None outside it.
    fn state_at(&self, t: f64) -> Option<VehicleState> {
        let i = self.history.iter().position(|s| s.t >= t)?;
        let b = self.history[i];
        if i == 0 {
            return (b.t - t < 1e-6).then_some(b);
        }
        let a = self.history[i - 1];
        let f = (t - a.t) / (b.t - a.t).max(1e-9);
        Some(VehicleState {
            t,
            position_ned_m: a.position_ned_m + (b.position_ned_m - a.position_ned_m) * f,
            velocity_ned_m_s: a.velocity_ned_m_s.lerp(&b.velocity_ned_m_s, f),
            attitude: a.attitude.slerp(&b.attitude, f),
        })
    }

    /// The near static points remembered now (MinNav).
    pub fn memory(&self) -> &PointMemory {
        &self.memory
    }

    /// Add a percept's near points to the memory, placed with the pose they were seen from, and
    /// forget what is old or far, or what the percept's flow sees beyond.
    fn remember_points(&mut self, now: f64, near: &NearPoints, state: &VehicleState) {
        let c = &self.memory_cfg;
        let seen = self.state_at(near.t).filter(|_| !near.points_cam.is_empty() || near.view.is_some());
        if let Some(seen) = seen {
            let pose = seen.pose();
            // Forget what the camera now sees through (a phantom point of a flow error, most
            // often), before this frame's points go in.
            if let Some(view) = &near.view {
                self.memory
                    .retain(|_, p| !view.sees_beyond(&pose.world_to_camera(p), c.clear_margin_m));
            }
            // What lies behind a seen point is never seen: it is taken as occupied for
            // `shadow_m` along the point's ray, in steps of a voxel.
            let steps = (c.shadow_m / VOXEL_M).round() as usize;
            for p in &near.points_cam {
                let pc = nalgebra::Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
                let ray = pc.normalize();
                for k in 0..=steps {
                    let w = pose.position_ned_m + pose.camera_vec_to_world(&(pc + ray * (k as f64 * VOXEL_M)));
                    // The floor is the altitude band's business.
                    if -w.z >= FLOOR_POINT_MAX_ALT_M {
                        self.memory.insert(near.t, w);
                    }
                }
            }
        }
        self.memory.forget(now, c.keep_s, &state.position_ned_m, c.range_m + 1.0);
    }

    /// Perception on one flow field: the detector (which needs every field, two running) and
    /// free space. `ego` is the camera motion over the interval the flow spans.
    pub fn perceive(&mut self, flow: &FlowField, intrinsics: &Intrinsics, ego: &EgoMotion) -> Percept {
        self.perceive_from([flow, flow, flow], Beside::default(), intrinsics, ego)
    }

    /// [`Pilot::perceive`] with what is at hand beside the flow ([`Beside`]).
    pub fn perceive_with(&mut self, flow: &FlowField, beside: Beside, intrinsics: &Intrinsics, ego: &EgoMotion) -> Percept {
        self.perceive_from([flow, flow, flow], beside, intrinsics, ego)
    }

    /// [`Pilot::perceive_with`] with the parts in `oracle_for` fed `truth` instead of `flow`
    /// (the simulator's ablation, `sim.oracle_for`; the caller picks `long` the same way).
    pub fn perceive_ablated(
        &mut self,
        flow: &FlowField,
        truth: &FlowField,
        oracle_for: &[PerceptionPart],
        beside: Beside,
        intrinsics: &Intrinsics,
        ego: &EgoMotion,
    ) -> Percept {
        let pick = |p| if oracle_for.contains(&p) { truth } else { flow };
        let parts = [
            pick(PerceptionPart::Detector),
            pick(PerceptionPart::FreeSpace),
            pick(PerceptionPart::Memory),
        ];
        self.perceive_from(parts, beside, intrinsics, ego)
    }

    /// Percept from the flow each part gets: detector, free space, memory; free space from
    /// `long` where given; the detector's images where given.
    fn perceive_from(
        &mut self,
        [for_detector, for_free, flow]: [&FlowField; 3],
        Beside { long, images }: Beside,
        intrinsics: &Intrinsics,
        ego: &EgoMotion,
    ) -> Percept {
        // With `static_rejection_passing_only` the frames go to the detector only while a hole
        // is being passed.
        let passing = matches!(&self.planner, Planner::MinNav(n) if n.passing_frame());
        let images = images.filter(|_| passing || !self.detector.config().static_rejection_passing_only);
        // Near the plane of a hole being passed, where a dodge goes straight back
        // (`dodge.frame_zone_m`), a thrower behind the wall has just seen the vehicle.
        // Once per hole: after a dodge there, the next approaches to the same hole see what
        // the first saw, and a false frame would back the vehicle out again and again.
        let in_hole = match (&self.planner, self.history.back()) {
            (Planner::MinNav(n), Some(s)) => self.dodge.in_frame_zone(n.frame_ahead_m(s)) && self.dodged_in_hole != Some(n.frames_passed()),
            _ => false,
        };
        self.detector.set_in_hole(in_hole);
        let threat = self.detector.update_seen(for_detector, images, intrinsics, ego);
        // One frame: its own flow, derotated inside (the sum of one frame rounds the derotated
        // flow to f32 first).
        let summed_free = (long.is_none() && self.free_cfg.accumulate_frames > 1)
            .then(|| self.accumulator.push(for_free, intrinsics, ego, &self.free_cfg));
        let analysed = match (long, &summed_free) {
            (Some((f, e)), _) => free_space::analyse(f, intrinsics, e, &self.free_cfg),
            (None, Some((f, e))) => free_space::analyse(f, intrinsics, e, &self.free_cfg),
            (None, None) => free_space::analyse(for_free, intrinsics, ego, &self.free_cfg),
        };
        let (free, blocked_sectors) = match analysed {
            Ok((f, s)) => (f, Some(s)),
            Err(_) => (None, None),
        };
        let near = match self.planner {
            Planner::MinNav(_) => {
                // A moving object's box, grown by a tenth of the image: its flow is no static
                // point (its rim, uncertain, is left out by sigma anyway).
                let grow = flow.width / 10;
                let exclude: Vec<[usize; 4]> = self
                    .detector
                    .candidate_bbox()
                    .iter()
                    .map(|b| [b[0].saturating_sub(grow), b[1].saturating_sub(grow), b[2] + grow, b[3] + grow])
                    .collect();
                let sigma = self.free_cfg.max_sigma_px;
                match &summed_free {
                    _ if !self.memory_cfg.from_summed_flow => {
                        parallax::near_points(flow, intrinsics, ego, &self.memory_cfg, sigma, &exclude)
                    }
                    // Free space's sum, when it sums the same flow every frame.
                    Some((f, e)) if std::ptr::eq(for_free, flow) && self.free_cfg.baseline_frames <= 1 => {
                        parallax::near_points(f, intrinsics, e, &self.memory_cfg, sigma, &exclude)
                    }
                    _ => {
                        let (f, e) = self.memory_accumulator.push(flow, intrinsics, ego, &self.free_cfg);
                        parallax::near_points(&f, intrinsics, &e, &self.memory_cfg, sigma, &exclude)
                    }
                }
            }
            Planner::Depth(_) => NearPoints::default(),
        };
        Percept {
            t: flow.t,
            free,
            threat,
            blocked_sectors,
            near,
        }
    }

    /// The flow for a frame was invalid: it is never a percept, and the detector's streak of
    /// consecutive frames is broken.
    pub fn flow_failed(&mut self) {
        self.detector.reset();
        self.accumulator.reset();
        self.memory_accumulator.reset();
    }

    /// Apply a percept that has arrived at `now`. Returns true when it started a dodge.
    pub fn on_percept(&mut self, now: f64, percept: &Percept, state: &VehicleState) -> bool {
        let mut dodged = false;
        self.remember_state(state);
        self.remember_points(now, &percept.near, state);
        if percept.blocked_sectors.is_some() {
            self.blocked_sectors = percept.blocked_sectors;
        }
        if let Some(th) = &percept.threat {
            // Passing a hole with `rim_radii`: a threat well outside the hole is its rim. The
            // hole is projected only where the key or the debug lines use it.
            let (radii, outline) = (self.dodge.config().rim_radii, self.dodge.config().rim_outline);
            let want_hole = radii > 0.0 || tracing::enabled!(tracing::Level::DEBUG);
            let (frame_ahead_m, hole) = match &self.planner {
                Planner::MinNav(n) => (n.frame_ahead_m(state), want_hole.then(|| n.hole_in_view(state)).flatten()),
                Planner::Depth(_) => (None, None),
            };
            let on_rim = |h: &HoleView| {
                if outline {
                    !h.contains(&th.centre, radii)
                } else {
                    !h.in_disc(&th.centre, radii)
                }
            };
            if radii > 0.0 && hole.as_ref().is_some_and(on_rim) {
                tracing::debug!(t = now, flow_t = th.t, centre = ?th.centre, ?hole, "threat on the rim of the hole being passed: not dodged");
            } else {
                let before = self.dodge.count;
                let around = Surroundings {
                    fence: self.supervisor.fence(),
                    blocked: self.blocked_sectors.as_ref(),
                    memory: Some(&self.memory),
                    frame_ahead_m,
                    seen_at: None,
                };
                self.dodge.on_threat(now, th, state, &around);
                dodged = self.dodge.count > before;
                if dodged && self.dodge.in_frame_zone(frame_ahead_m) {
                    if let Planner::MinNav(n) = &self.planner {
                        self.dodged_in_hole = Some(n.frames_passed());
                    }
                }
                if dodged {
                    tracing::debug!(t = now, flow_t = th.t, centre = ?th.centre, motion = ?th.image_velocity, ?hole, dir = ?self.dodge.active(), "dodge");
                } else {
                    // Within the refractory time of the last dodge (or its push and brake).
                    tracing::debug!(t = now, flow_t = th.t, centre = ?th.centre, "threat during refractory time");
                }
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
        self.remember_state(state);
        let dodge_sp = self.dodge.command(now);
        let free = self.free.take();
        let planned = match &mut self.planner {
            Planner::MinNav(nav) => {
                if dodge_sp.is_some() {
                    nav.interrupt(now, state);
                    None
                } else {
                    Some(nav.step_near(now, state, free.as_ref(), &self.memory))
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
        pilot_with(&Config::default_config())
    }

    fn pilot_with(cfg: &Config) -> Pilot {
        let goal = Goal {
            start: Point3::new(0.0, 0.0, -1.2),
            heading_rad: 0.0,
            distance_m: 12.0,
        };
        let fence = Geofence {
            min: Point3::new(-1.0, -2.0, -3.5),
            max: Point3::new(13.0, 2.0, -0.2),
        };
        Pilot::minnav(cfg, goal, fence, true, 0.0)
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
            blocked_sectors: None,
            near: NearPoints::default(),
        };
        assert!(p.on_percept(0.1, &percept, &state(0.1)));
        let d = p.step(0.1, &state(0.1));
        assert_eq!(d.source, Source::Dodge);
        assert_eq!(p.dodges(), 1);
        // The reflex is short; afterwards the navigator has the vehicle again.
        let after = p.step(5.0, &state(5.0));
        assert_eq!(after.source, Source::Navigator);
    }

    /// A pilot with `cfg` that has aligned to free space 1.2 m ahead framed by a wall (a hole
    /// of radius 0.35 x 1.2 m) and flies forward through it, and the time it started to.
    fn passing_a_hole(cfg: &Config) -> (Pilot, f64) {
        let mut p = pilot_with(cfg);
        let t = approach_the_hole(&mut p, 0.0);
        (p, t)
    }

    /// From `t` on, the pilot sees a hole ahead until its forward leg through it begins;
    /// returns the time it began.
    fn approach_the_hole(p: &mut Pilot, mut t: f64) -> f64 {
        let hole = FreeSpace {
            t,
            centre: Vector2::zeros(),
            centre_px: [80.0, 60.0],
            area_fraction: 0.2,
            inner_radius_px: 30.0,
            inner_radius_norm: 0.35,
            contour: vec![[20, 0], [140, 0], [140, 120], [20, 120]],
            threshold_px: 1.0,
            boundary_depth_m: Some(1.2),
        };
        let until = t + 10.0;
        while t < until && !matches!(p.phase(), Some(Phase::Forward { .. })) {
            let free = FreeSpace { t, ..hole.clone() };
            p.on_percept(
                t,
                &Percept {
                    t,
                    free: Some(free),
                    ..Default::default()
                },
                &state(t),
            );
            p.step(t, &state(t));
            t += 0.02;
        }
        assert!(matches!(p.phase(), Some(Phase::Forward { .. })), "{:?}", p.phase());
        t
    }

    #[test]
    fn passing_a_hole_a_threat_on_its_rim_is_not_dodged_with_rim_radii() {
        let passing = |radii: f64, outline: bool| {
            let mut cfg = Config::default_config();
            cfg.dodge.rim_radii = radii;
            cfg.dodge.rim_outline = outline;
            passing_a_hole(&cfg)
        };
        let threat_at = |t: f64, x: f64, y: f64| Percept {
            t,
            threat: Some(Threat {
                t,
                centre: Vector2::new(x, y),
                image_velocity: Vector2::new(1.0, 0.0),
                area_fraction: 0.01,
                bbox_px: [0, 0, 4, 4],
            }),
            ..Default::default()
        };
        // On the wall beside the hole (0.6 from its centre, 1.7 radii): no dodge with 1.5 radii,
        // a dodge without the key; inside the hole, a dodge either way.
        // The region's outline is a square of half side 60 px (0.7) about it: with
        // `rim_outline` the threat at 0.6 is inside, and one at 0.8 is outside.
        let cases = [
            (1.5, false, 0.6, false),
            (0.0, false, 0.6, true),
            (1.5, false, 0.3, true),
            (1.0, true, 0.6, true),
            (1.0, true, 0.8, false),
        ];
        for (radii, outline, x, dodged) in cases {
            let (mut p, t) = passing(radii, outline);
            assert_eq!(
                p.on_percept(t, &threat_at(t, x, 0.0), &state(t)),
                dodged,
                "radii {radii}, outline {outline}, threat at {x}"
            );
        }
    }

    /// 160x120 flow at `t` with a moving blob: flow across the static direction, uncertain.
    fn moving_blob(t: f64) -> FlowField {
        let mut f = FlowField::uniform(160, 120, t, 0.05, (0.0, 0.0), 0.1);
        for r in 55..65 {
            for c in 95..105 {
                f.v[r * 160 + c] = -12.0;
                f.sigma_u[r * 160 + c] = 3.0;
            }
        }
        f
    }

    #[test]
    fn in_the_plane_of_a_hole_one_frame_of_motion_is_a_threat_with_passing_consecutive_frames() {
        // A moving blob (flow across the static direction, uncertain) on one frame, seen with
        // the wall's plane 1.2 m ahead (where the forward leg starts) or 0.3 m ahead.
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let ego = EgoMotion::translating(Vector3::new(0.0, 0.0, 1.0));
        let first_frame_threat = |frames: u32, flown_m: f64| {
            let mut cfg = Config::default_config();
            cfg.detector.passing_consecutive_frames = frames;
            let (mut p, t) = passing_a_hole(&cfg);
            let at = VehicleState {
                position_ned_m: Point3::new(2.0 + flown_m, 0.0, -1.2),
                ..state(t)
            };
            p.step(t, &at);
            p.perceive(&moving_blob(t), &k, &ego).threat.is_some()
        };
        assert!(first_frame_threat(1, 0.9), "0.3 m from the plane: one frame");
        assert!(!first_frame_threat(1, 0.0), "1.2 m from it: two frames, as elsewhere");
        assert!(!first_frame_threat(0, 0.9), "the key off: two frames");
    }

    #[test]
    fn passing_consecutive_frames_rests_after_a_dodge_in_the_plane_until_a_plane_is_passed() {
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let ego = EgoMotion::translating(Vector3::new(0.0, 0.0, 1.0));
        let mut cfg = Config::default_config();
        cfg.detector.passing_consecutive_frames = 1;
        let (mut p, t) = passing_a_hole(&cfg);
        // The plane 0.3 m ahead (the leg starts 1.2 m before it).
        let at = |t: f64, flown_m: f64| VehicleState {
            position_ned_m: Point3::new(2.0 + flown_m, 0.0, -1.2),
            ..state(t)
        };
        p.step(t, &at(t, 0.9));
        let seen = p.perceive(&moving_blob(t), &k, &ego);
        assert!(seen.threat.is_some(), "the first approach: one frame");
        assert!(p.on_percept(t, &seen, &at(t, 0.9)), "dodged straight back");
        // The dodge ends; the same hole is approached again.
        let mut t = t;
        while p.dodge.active().is_some() {
            t += 0.02;
            p.step(t, &state(t));
        }
        let t = approach_the_hole(&mut p, t);
        // A frame without the blob first, so that each is a first frame.
        let first_frame = |p: &mut Pilot, t: f64, flown_m: f64| {
            let still = FlowField::uniform(160, 120, t - 0.05, 0.05, (0.0, 0.0), 0.1);
            p.step(t - 0.05, &at(t - 0.05, flown_m));
            assert!(p.perceive(&still, &k, &ego).threat.is_none());
            p.step(t, &at(t, flown_m));
            p.perceive(&moving_blob(t), &k, &ego).threat.is_some()
        };
        assert!(!first_frame(&mut p, t, 0.9), "after the dodge, in the same hole: two frames");
        // This time the leg is flown to its end, past the plane; the next hole's plane: one
        // frame again.
        let end = 1.2 + cfg.navigator.forward_pass_beyond_m + 0.05;
        p.step(t + 1.0, &at(t + 1.0, end));
        assert!(!matches!(p.phase(), Some(Phase::Forward { .. })), "the leg is over");
        let t = approach_the_hole(&mut p, t + 1.0);
        assert!(first_frame(&mut p, t, 0.9), "a hole passed: one frame again");
    }

    #[test]
    fn near_points_are_remembered_where_they_were_seen_from_and_forgotten_later() {
        let mut p = pilot();
        // The vehicle moves north at 1 m/s; the points were seen from where it was at t = 1.
        let at = |t: f64| VehicleState {
            position_ned_m: Point3::new(t, 0.0, -1.2),
            velocity_ned_m_s: Vector3::new(1.0, 0.0, 0.0),
            ..state(t)
        };
        for i in 0..=20 {
            p.step(0.1 * i as f64, &at(0.1 * i as f64));
        }
        // One point 1 m ahead of the camera (north), one 0.5 m to its right (east) and the
        // floor below.
        let near = NearPoints {
            t: 1.0,
            points_cam: vec![[0.0, 0.0, 1.0], [0.5, 0.0, 1.0], [0.0, 1.15, 1.0]],
            ..Default::default()
        };
        let percept = Percept {
            t: 1.05,
            near,
            ..Default::default()
        };
        p.on_percept(2.0, &percept, &at(2.0));
        let pts: Vec<_> = p.memory().points().copied().collect();
        let cfg = Config::default_config().memory;
        // Each remembered point lies on the ray of one seen point (from the camera at x = 1),
        // at it or up to the shadow behind it; the floor point is left out.
        let seen = [Point3::new(2.0, 0.0, -1.2), Point3::new(2.0, 0.5, -1.2)];
        let camera = Point3::new(1.0, 0.0, -1.2);
        let on_a_ray = |q: &Point3<f64>| {
            seen.iter().any(|s| {
                let ray = (s - camera).normalize();
                let along = (q - s).dot(&ray);
                (q - s - ray * along).norm() < 1e-9 && along > -1e-9 && along <= cfg.shadow_m + 1e-9
            })
        };
        assert!(!pts.is_empty() && pts.iter().all(on_a_ray), "{pts:?}");
        for s in &seen {
            assert!(pts.iter().any(|q| (q - s).norm() <= VOXEL_M), "{s:?} remembered: {pts:?}");
        }
        // Long after: gone.
        let later = cfg.keep_s + 3.0;
        p.on_percept(later, &Percept::default(), &at(later));
        assert!(p.memory().is_empty());
    }

    #[test]
    fn remembered_points_the_flow_sees_beyond_are_forgotten_and_those_out_of_view_kept() {
        use crate::perception::parallax::DepthView;
        for margin in [0.0, 0.3] {
            let mut cfg = Config::default_config();
            cfg.memory.clear_margin_m = margin;
            let mut p = pilot_with(&cfg);
            let at = |t: f64| VehicleState {
                position_ned_m: Point3::new(0.0, 0.0, -1.2),
                ..state(t)
            };
            for i in 0..=20 {
                p.step(0.1 * i as f64, &at(0.1 * i as f64));
            }
            // One point 1 m ahead, one 1 m to the right (out of the 80 degree view).
            let seen = NearPoints {
                t: 1.0,
                points_cam: vec![[0.0, 0.0, 1.0], [1.0, 0.0, 0.05]],
                ..Default::default()
            };
            let percept = |t: f64, near| Percept {
                t,
                near,
                ..Default::default()
            };
            p.on_percept(1.05, &percept(1.05, seen), &at(1.05));
            let ahead = |p: &Pilot| p.memory().points().filter(|q| q.x > 0.5).count();
            let right = |p: &Pilot| p.memory().points().filter(|q| q.y > 0.5 && q.x < 0.5).count();
            assert!(ahead(&p) > 0 && right(&p) > 0);
            // A later frame's flow says everything in view is at least 10 m away.
            let k = crate::geometry::Intrinsics::from_hfov(16, 12, 80.0);
            let view = DepthView {
                intrinsics: k,
                stride_px: 2,
                cols: 8,
                rows: 6,
                translation_m: Vector3::zeros(),
                max_inverse_depth: vec![0.1; 48],
            };
            let far = NearPoints {
                t: 1.5,
                points_cam: vec![],
                view: (margin > 0.0).then_some(view),
            };
            p.on_percept(1.55, &percept(1.55, far), &at(1.55));
            assert_eq!(ahead(&p) == 0, margin > 0.0, "margin {margin}: {} ahead", ahead(&p));
            assert!(right(&p) > 0, "margin {margin}: out of view, kept");
        }
    }

    #[test]
    fn the_ablation_feeds_the_true_flow_only_to_the_parts_named() {
        // The estimate sees nothing; the truth has a moving blob (flow across the static
        // direction, uncertain) two frames running.
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let ego = EgoMotion::translating(Vector3::new(0.3, 0.0, 0.0));
        let quiet = |t| FlowField::uniform(160, 120, t, 0.05, (-0.3, 0.0), 0.1);
        let blob = |t| {
            let mut f = quiet(t);
            for r in 55..65 {
                for c in 95..105 {
                    f.v[r * 160 + c] = -12.0;
                    f.sigma_u[r * 160 + c] = 3.0;
                }
            }
            f
        };
        let threats = |parts: &[PerceptionPart]| {
            let mut p = pilot();
            (0..2)
                .filter(|&i| {
                    let t = 0.05 * (i + 1) as f64;
                    p.perceive_ablated(&quiet(t), &blob(t), parts, Beside::default(), &k, &ego)
                        .threat
                        .is_some()
                })
                .count()
        };
        assert_eq!(threats(&[PerceptionPart::Detector]), 1, "the second frame running is a threat");
        assert_eq!(threats(&[PerceptionPart::FreeSpace, PerceptionPart::Memory]), 0);
        assert_eq!(threats(&[]), 0);
        // Free space follows the flow it is given too: the estimate's uniform flow is all free.
        let mut p = pilot();
        let truth_wall = FlowField::uniform(160, 120, 0.05, 0.05, (-8.0, 0.0), 0.1);
        let free_est = p
            .perceive_ablated(&quiet(0.05), &truth_wall, &[PerceptionPart::Detector], Beside::default(), &k, &ego)
            .free;
        assert!(free_est.is_some_and(|f| f.area_fraction > 0.9));
        let mut p = pilot();
        let free_true = p
            .perceive_ablated(&quiet(0.05), &truth_wall, &[PerceptionPart::FreeSpace], Beside::default(), &k, &ego)
            .free;
        assert!(free_true.is_none(), "a near wall everywhere: {free_true:?}");
    }

    #[test]
    fn memory_depth_from_summed_flow_spans_the_sideways_move() {
        // A fronto-parallel wall 1.2 m ahead, the camera moving right at 0.3 m/s: each frame's
        // exact flow is -fx 0.3 dt / 1.2 px.
        let k = Intrinsics::from_hfov(80, 60, 80.0);
        let ego = EgoMotion::translating(Vector3::new(0.3, 0.0, 0.0));
        let dt = 0.05;
        let frame = |i: usize| FlowField::uniform(80, 60, 1.0 + dt * i as f64, dt, ((-k.fx * 0.3 * dt / 1.2) as f32, 0.0), 0.05);
        let near_after = |summed: bool| {
            let mut cfg = Config::default_config();
            cfg.memory.from_summed_flow = summed;
            cfg.free_space.accumulate_frames = 4;
            let mut p = pilot_with(&cfg);
            (1..=4).map(|i| p.perceive(&frame(i), &k, &ego).near).last().unwrap()
        };
        let (one, four) = (near_after(false), near_after(true));
        // Seen from the first frame of what each used: the last frame's, or the first of four.
        assert!((one.t - (1.0 + 3.0 * dt)).abs() < 1e-9, "{}", one.t);
        assert!((four.t - 1.0).abs() < 1e-9, "{}", four.t);
        for n in [&one, &four] {
            assert!(!n.points_cam.is_empty());
            assert!(n.points_cam.iter().all(|p| (p[2] - 1.2).abs() < 0.01), "{:?}", &n.points_cam[..3]);
        }
    }
}
