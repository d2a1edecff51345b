//! The explore -> align -> forward state machine (paper Sec. III, Eqs. 3-4).
//!
//! 1. Explore: an open-loop diagonal move in the camera's x-y plane, P_E = [Vx_E tau, Vy_E tau, 0];
//!    the signs of both components flip every iteration so exploration does not drift. Free
//!    space seen during the second half of the move is kept.
//! 2. Align: P_F = [Kpx (x_F - x0) tau, Kpy (y_F - y0) tau, 0] toward the free-space centre x_F
//!    (our sign convention: the move brings x_F toward the image centre x0).
//! 3. Turn to the goal heading (PID), then forward for tau.
//!
//! Without exploration the free space comes from the end of the forward move instead.

use super::setpoint::{Setpoint, SetpointFrame, Yaw};
use super::{Goal, VehicleState};
use crate::config::NavigatorConfig;
use crate::geometry::{heading_to_ned, wrap_pi};
use crate::perception::free_space::FreeSpace;
use crate::perception::memory::PointMemory;
use nalgebra::{Point3, Vector2, Vector3};

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Phase {
    /// Start-up: turn to face the goal direction before the first exploration.
    Face {
        since: f64,
    },
    Settle {
        since: f64,
    },
    Explore {
        since: f64,
    },
    Align {
        since: f64,
        /// Position target, local NED, and the heading held meanwhile.
        target_ned: [f64; 3],
        yaw: f64,
    },
    Turn {
        since: f64,
    },
    /// Ends once the vehicle has covered `distance_m` from `start_ned` along its heading (a
    /// lagging vehicle takes longer than the nominal time at the forward speed), or after
    /// twice that time plus a second.
    Forward {
        since: f64,
        distance_m: f64,
        start_ned: [f64; 3],
    },
    Done,
}

impl Phase {
    pub fn name(&self) -> &'static str {
        match self {
            Phase::Face { .. } => "face",
            Phase::Settle { .. } => "settle",
            Phase::Explore { .. } => "explore",
            Phase::Align { .. } => "align",
            Phase::Turn { .. } => "turn",
            Phase::Forward { .. } => "forward",
            Phase::Done => "done",
        }
    }
}

/// The free region an alignment aimed at, placed on the plane of what frames it (local NED,
/// metres): its largest inner disc and its outline.
#[derive(Clone, Debug, PartialEq)]
struct Hole {
    centre: Point3<f64>,
    radius_m: f64,
    outline: Vec<Point3<f64>>,
}

/// A hole being passed as the current view sees it, normalised image coordinates.
#[derive(Clone, Debug, PartialEq)]
pub struct HoleView {
    /// Centre and radius of the free region's largest inner disc.
    pub centre: Vector2<f64>,
    pub radius: f64,
    /// The free region's outline (points behind the camera left out).
    pub outline: Vec<Vector2<f64>>,
}

impl HoleView {
    /// Whether `p` lies inside the disc grown `scale` times.
    pub fn in_disc(&self, p: &Vector2<f64>, scale: f64) -> bool {
        (p - self.centre).norm() <= scale * self.radius
    }

    /// Whether `p` lies inside the outline grown `scale` times about the disc's centre
    /// ([`HoleView::in_disc`] where the outline has fewer than three points).
    pub fn contains(&self, p: &Vector2<f64>, scale: f64) -> bool {
        if self.outline.len() < 3 {
            return self.in_disc(p, scale);
        }
        // The point brought back toward the centre instead of the outline grown; even-odd rule.
        let q = self.centre + (p - self.centre) / scale.max(1e-9);
        let n = self.outline.len();
        (0..n).fold(false, |inside, i| {
            let (a, b) = (self.outline[i], self.outline[(i + 1) % n]);
            let crosses = (a.y > q.y) != (b.y > q.y) && q.x < a.x + (q.y - a.y) / (b.y - a.y) * (b.x - a.x);
            inside != crosses
        })
    }
}

#[derive(Clone, Debug)]
pub struct Navigator {
    cfg: NavigatorConfig,
    explore: bool,
    goal: Goal,
    phase: Phase,
    /// Signs of the next exploratory move, camera x and y.
    sign: [f64; 2],
    /// Free space kept for the next alignment.
    kept: Option<FreeSpace>,
    /// Depth of what framed the free region the last alignment aimed at.
    frame_depth_m: Option<f64>,
    /// The last near frame depth an alignment measured, where it was measured and the heading
    /// it was measured along (`frame_depth_memory_m`).
    near_frame: Option<(f64, Point3<f64>, Vector3<f64>)>,
    /// That free region on the frame's plane.
    hole: Option<Hole>,
    /// The last alignment was long: look again before forward (at most
    /// `align_max_rechecks` times running).
    recheck: bool,
    rechecks: u32,
    /// Alignments in a row that found no free space (and backed off instead).
    retreats: u32,
    integral: f64,
    last_err: Option<(f64, f64)>,
    /// The altitude flown at before the dodge that interrupted the iteration, while the
    /// settle has yet to take the vehicle back to it (`resume_altitude_within_m`).
    resume_altitude_m: Option<f64>,
    /// Completed iterations (explore/align/forward cycles).
    pub iterations: u32,
    /// Forward legs through a near frame (a hole in a wall) flown to their end, past its plane.
    frames_passed: u32,
}

/// Turn gives up waiting for the heading tolerance after this long.
const TURN_TIMEOUT_S: f64 = 3.0;
/// Largest yaw rate the heading PID asks for: keeps rotational flow small.
const MAX_TURN_RATE_RAD_S: f64 = 0.8;

impl Navigator {
    pub fn new(cfg: NavigatorConfig, goal: Goal, explore: bool, now: f64) -> Self {
        Self {
            cfg,
            explore,
            goal,
            phase: Phase::Settle { since: now },
            sign: [1.0, 1.0],
            kept: None,
            frame_depth_m: None,
            near_frame: None,
            hole: None,
            recheck: false,
            rechecks: 0,
            retreats: 0,
            integral: 0.0,
            last_err: None,
            resume_altitude_m: None,
            iterations: 0,
            frames_passed: 0,
        }
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// A higher-priority task (dodge) took over: start a fresh iteration afterwards. With
    /// `resume_altitude_within_m`, the settle then goes back to the altitude of `state` at the
    /// first step of the interruption (of the first of several dodges in a row).
    pub fn interrupt(&mut self, now: f64, state: &VehicleState) {
        if self.phase != Phase::Done {
            self.phase = Phase::Settle { since: now };
            if self.cfg.resume_altitude_within_m > 0.0 && self.resume_altitude_m.is_none() {
                self.resume_altitude_m = Some(state.altitude_m());
            }
        }
        self.kept = None;
        self.last_err = None;
    }

    /// In a forward move through a near frame (a hole in a wall, `forward_pass_depth_m`): how
    /// far ahead along the heading the frame's plane still is (negative once past it).
    pub fn frame_ahead_m(&self, state: &VehicleState) -> Option<f64> {
        let Phase::Forward { start_ned, .. } = self.phase else {
            return None;
        };
        let d = self.pass_depth_m()?;
        let heading = heading_to_ned(&Vector3::x(), state.yaw());
        Some(d - (state.position_ned_m.coords - Vector3::from(start_ned)).dot(&heading))
    }

    /// In a forward move through a near frame (a hole in a wall), the hole as the current view
    /// sees it: the free region the alignment aimed at (its largest inner disc and its outline),
    /// placed on the frame's plane from where it was found. None otherwise, and once the
    /// disc's centre is at or behind the camera.
    pub fn hole_in_view(&self, state: &VehicleState) -> Option<HoleView> {
        if !self.passing_frame() {
            return None;
        }
        let hole = self.hole.as_ref()?;
        let pose = state.pose();
        let seen = |p: &Point3<f64>| {
            let c = pose.world_to_camera(p);
            (c.z > 1e-3).then(|| (Vector2::new(c.x / c.z, c.y / c.z), c.z))
        };
        let (centre, z) = seen(&hole.centre)?;
        Some(HoleView {
            centre,
            radius: hole.radius_m / z,
            outline: hole.outline.iter().filter_map(|p| seen(p).map(|(n, _)| n)).collect(),
        })
    }

    /// How many forward legs through a near frame (a hole in a wall) were flown to their end,
    /// past its plane (not cut short by a dodge or a timeout).
    pub fn frames_passed(&self) -> u32 {
        self.frames_passed
    }

    /// Whether a forward move through a near frame (a hole in a wall) is under way.
    pub fn passing_frame(&self) -> bool {
        matches!(self.phase, Phase::Forward { .. }) && self.pass_depth_m().is_some()
    }

    /// The depth of the frame around the free region, where it is near enough to pass through
    /// (`forward_pass_depth_m`).
    fn pass_depth_m(&self) -> Option<f64> {
        self.frame_depth_m.filter(|d| *d <= self.cfg.forward_pass_depth_m)
    }

    /// Whether free space found in flow valid at `t` is what the navigator is waiting for.
    fn wants_percept(&self, t: f64) -> bool {
        match self.phase {
            Phase::Explore { since } if self.explore => t >= since + 0.5 * self.cfg.explore_duration_s,
            Phase::Forward { since, distance_m, .. } if !self.explore => t >= since + 0.5 * distance_m / self.cfg.forward_speed_m_s,
            _ => false,
        }
    }

    /// One control step at `now`. `free` is the newest free-space percept, if any arrived.
    pub fn step(&mut self, now: f64, state: &VehicleState, free: Option<&FreeSpace>) -> Setpoint {
        self.step_near(now, state, free, &PointMemory::default())
    }

    /// [`Navigator::step`] with the near static points remembered (that may have left the
    /// view): exploratory and alignment moves keep `memory_clearance_m` from them.
    pub fn step_near(&mut self, now: f64, state: &VehicleState, free: Option<&FreeSpace>, memory: &PointMemory) -> Setpoint {
        if let Some(f) = free {
            if self.wants_percept(f.t) {
                self.kept = Some(f.clone());
            }
        }
        if self.phase != Phase::Done && self.goal.reached(&state.position_ned_m) {
            self.phase = Phase::Done;
        }
        let c = self.cfg.clone();
        let hold_yaw = Yaw::Rate(0.0);
        loop {
            match self.phase {
                Phase::Done => return Setpoint::hover(now),
                Phase::Settle { since } => {
                    // After a dodge: back to the altitude flown before it, where no remembered
                    // point is in the way (the dodge has just flown about that height).
                    let mut target = state.position_ned_m.coords;
                    let back_to = self
                        .resume_altitude_m
                        .map(|h| h.clamp(c.min_altitude_m, c.max_altitude_m))
                        .filter(|h| {
                            let drop = Vector3::new(0.0, 0.0, state.altitude_m() - h);
                            memory.reach(&state.position_ned_m, &drop, c.memory_clearance_m) >= 1.0
                        });
                    let (at_height, timeout_s) = match back_to {
                        Some(h) => {
                            target.z = -h;
                            ((state.altitude_m() - h).abs() <= c.resume_altitude_within_m, c.align_timeout_s)
                        }
                        None => (true, c.settle_timeout_s),
                    };
                    if (at_height && state.velocity_ned_m_s.norm() < c.settle_speed_m_s) || now - since > timeout_s {
                        if let Some(h) = self.resume_altitude_m.take() {
                            tracing::debug!(
                                t = now,
                                h = state.altitude_m(),
                                before = h,
                                reached = at_height,
                                "settled after a dodge"
                            );
                        }
                        self.phase = if self.explore {
                            self.choose_explore_signs(state, memory);
                            Phase::Explore { since: now }
                        } else {
                            self.align_phase(now, state, memory)
                        };
                        continue;
                    }
                    // Stop where the vehicle is: a position target that follows it, not a zero
                    // velocity, so ArduCopter drops the position its velocity control has been
                    // integrating (a stale one, after a dodge, pulls the vehicle across).
                    return Setpoint::position(now, SetpointFrame::LocalNed, target, hold_yaw);
                }
                Phase::Explore { since } => {
                    let v = Vector3::new(0.0, self.sign[0] * c.explore_speed_x_m_s, self.sign[1] * c.explore_speed_y_m_s);
                    // Ends early where it would come near a remembered point (what it coasts
                    // included).
                    let ahead = heading_to_ned(&v, state.yaw()) * c.forward_coast_s;
                    let blocked = memory.reach(&state.position_ned_m, &ahead, c.memory_clearance_m) < 1.0;
                    if now - since >= c.explore_duration_s || blocked {
                        if blocked {
                            tracing::debug!(t = now, "explore stopped short of a remembered point");
                        }
                        self.sign = [-self.sign[0], -self.sign[1]];
                        self.phase = self.align_phase(now, state, memory);
                        continue;
                    }
                    return Setpoint::velocity(now, SetpointFrame::BodyNed, self.limit_altitude(v, state), hold_yaw);
                }
                Phase::Align { since, target_ned, yaw } => {
                    let target = Vector3::from(target_ned);
                    let arrived = (target - state.position_ned_m.coords).norm() < c.align_tolerance_m
                        && state.velocity_ned_m_s.norm() < c.settle_speed_m_s;
                    // Before a move through a near frame (a gap) the alignment may take longer:
                    // the position controller closes the last centimetres slowly.
                    let passing = self.pass_depth_m().is_some();
                    let timeout_s = if passing { c.align_pass_timeout_s } else { c.align_timeout_s };
                    if arrived || now - since >= timeout_s {
                        self.phase = Phase::Turn { since: now };
                        self.integral = 0.0;
                        self.last_err = None;
                        continue;
                    }
                    return Setpoint::position(now, SetpointFrame::LocalNed, target, Yaw::Angle(yaw));
                }
                Phase::Face { since } | Phase::Turn { since } => {
                    let err = wrap_pi(self.goal.heading_rad - state.yaw());
                    // Facing the goal and at rest (the alignment's sideways speed gone, or the
                    // forward move would carry it on).
                    let settled = state.velocity_ned_m_s.norm() < c.settle_speed_m_s;
                    if (err.abs() < c.heading_tolerance_deg.to_radians() && settled) || now - since > TURN_TIMEOUT_S {
                        self.phase = match self.phase {
                            Phase::Face { .. } => Phase::Settle { since: now },
                            _ if self.recheck => {
                                tracing::debug!(t = now, y = state.position_ned_m.y, h = state.altitude_m(), "recheck");
                                // A look again after backing off does not count among those
                                // after a long alignment.
                                if self.retreats == 0 {
                                    self.rechecks += 1;
                                }
                                Phase::Settle { since: now }
                            }
                            _ => {
                                self.rechecks = 0;
                                let distance_m = self.forward_distance_m();
                                tracing::debug!(t = now, y = state.position_ned_m.y, h = state.altitude_m(), distance_m, yaw_deg = state.yaw().to_degrees(), v = ?state.velocity_ned_m_s, "forward");
                                let p = state.position_ned_m;
                                Phase::Forward {
                                    since: now,
                                    distance_m,
                                    start_ned: [p.x, p.y, p.z],
                                }
                            }
                        };
                        continue;
                    }
                    let rate = self.heading_pid(err, now);
                    return Setpoint::velocity(now, SetpointFrame::BodyNed, Vector3::zeros(), Yaw::Rate(rate));
                }
                Phase::Forward {
                    since,
                    distance_m,
                    start_ned,
                } => {
                    let heading = heading_to_ned(&Vector3::x(), state.yaw());
                    let covered = (state.position_ned_m.coords - Vector3::from(start_ned)).dot(&heading);
                    // What the vehicle still coasts once it is told to stop.
                    let coast = state.velocity_ned_m_s.dot(&heading).max(0.0) * c.forward_coast_s;
                    let timeout_s = 2.0 * distance_m / c.forward_speed_m_s + 1.0;
                    if covered + coast >= distance_m || now - since >= timeout_s {
                        let past_plane = self.pass_depth_m().is_some_and(|d| covered > d);
                        if covered + coast >= distance_m && past_plane {
                            self.frames_passed += 1;
                        }
                        self.iterations += 1;
                        self.phase = Phase::Settle { since: now };
                        continue;
                    }
                    let v = Vector3::new(c.forward_speed_m_s, 0.0, 0.0);
                    // Straight along the axis the alignment was measured in: no heading change.
                    return Setpoint::velocity(now, SetpointFrame::BodyNed, v, Yaw::Rate(0.0));
                }
            }
        }
    }

    /// The signs of the next exploratory move: the alternating ones, unless that move (and its
    /// coast) would come within `memory_clearance_m` of a remembered point and another sign pair would
    /// not; then the pair that gets farthest.
    fn choose_explore_signs(&mut self, state: &VehicleState, memory: &PointMemory) {
        let c = &self.cfg;
        let [sx, sy] = self.sign;
        let reach = |sign: [f64; 2]| {
            let v = Vector3::new(0.0, sign[0] * c.explore_speed_x_m_s, sign[1] * c.explore_speed_y_m_s);
            let d = heading_to_ned(&v, state.yaw()) * (c.explore_duration_s + c.forward_coast_s);
            memory.reach(&state.position_ned_m, &d, c.memory_clearance_m)
        };
        let options = [[sx, sy], [-sx, sy], [sx, -sy], [-sx, -sy]];
        let reaches: Vec<f64> = options.iter().map(|o| reach(*o)).collect();
        let best = (0..options.len())
            .find(|&i| reaches[i] >= 1.0)
            .unwrap_or_else(|| (0..options.len()).max_by(|&a, &b| reaches[a].total_cmp(&reaches[b])).unwrap_or(0));
        if best != 0 {
            tracing::debug!(y = state.position_ned_m.y, sign = ?options[best], "explore turned away from a remembered point");
        }
        self.sign = options[best];
    }

    /// Alignment toward the kept free-space centre (Eq. 4); none kept: no sideways move. The
    /// move stops `memory_clearance_m` short of any remembered point on its way; a move cut short
    /// looks again before flying forward.
    fn align_phase(&mut self, now: f64, state: &VehicleState, memory: &PointMemory) -> Phase {
        let kept = self.kept.take();
        // Distance to what frames the free region: from its flow when the exploratory move gave
        // scale, else from its apparent size (a gap of the reference width seen that large).
        self.frame_depth_m = kept.as_ref().and_then(|f| f.boundary_depth_m);
        if self.cfg.frame_depth_memory_m > 0.0 && kept.is_some() {
            self.frame_depth_m = self.remembered_frame_depth(state);
        }
        let c = &self.cfg;
        let centre = kept.as_ref().map(|f| f.centre).unwrap_or(Vector2::zeros());
        tracing::debug!(
            t = now,
            x = state.position_ned_m.x,
            y = state.position_ned_m.y,
            h = state.altitude_m(),
            cx = centre.x,
            cy = centre.y,
            found = kept.is_some(),
            depth = ?kept.as_ref().and_then(|f| f.boundary_depth_m),
            "align"
        );
        // The free region on the frame's plane, seen from here (the exploratory move that
        // found it was small).
        self.hole = kept.as_ref().zip(self.frame_depth_m).map(|(f, d)| {
            let pose = state.pose();
            let on_plane = |n: Vector2<f64>| pose.position_ned_m + pose.camera_vec_to_world(&Vector3::new(n.x * d, n.y * d, d));
            // The outline's pixels in normalised units, from the disc's two sizes.
            let per_px = (f.inner_radius_px > 0.0).then(|| f.inner_radius_norm / f.inner_radius_px);
            let outline = per_px.map_or(Vec::new(), |s| {
                f.contour
                    .iter()
                    .map(|p| {
                        let px = Vector2::new(f64::from(p[0]) + 0.5 - f.centre_px[0], f64::from(p[1]) + 0.5 - f.centre_px[1]);
                        on_plane(f.centre + px * s)
                    })
                    .collect()
            });
            Hole {
                centre: on_plane(f.centre),
                radius_m: f.inner_radius_norm * d,
                outline,
            }
        });
        let size = kept.as_ref().map_or(1.0, |f| (2.0 * f.inner_radius_norm).max(1e-3));
        let distance = self
            .frame_depth_m
            .filter(|_| c.align_scale_from_flow)
            .unwrap_or(c.align_reference_width_m / size)
            .clamp(0.2, 4.0);
        let mut d = Vector3::new(0.0, c.align_gain_x * distance * centre.x, c.align_gain_y * distance * centre.y);
        // No free space in view and a remembered point within a forward step (close in front
        // of a wall): back off along the way the vehicle came and look again, rather than fly
        // forward blind; after `max_retreats` in a row, forward as before.
        let step = heading_to_ned(&Vector3::new(c.forward_speed_m_s * c.forward_duration_s, 0.0, 0.0), state.yaw());
        let may_retreat =
            self.retreats < c.max_retreats && c.retreat_m > 0.0 && memory.reach(&state.position_ned_m, &step, c.memory_clearance_m) < 1.0;
        let mut retreat = kept.is_none() && may_retreat;
        let back = Vector3::new(-c.retreat_m, 0.0, 0.0);
        // Keep the move inside the camera's view: a purely sideways move can run into what the
        // forward camera cannot see; some forward motion keeps its direction within
        // `align_max_bearing_deg` of the optical axis.
        if c.align_max_bearing_deg < 90.0 {
            d.x = d.y.hypot(d.z) / c.align_max_bearing_deg.to_radians().tan();
        }
        let n = d.norm();
        if n > c.align_max_offset_m {
            d *= c.align_max_offset_m / n;
        }
        if retreat {
            d = back;
        }
        let yaw = state.yaw();
        // Inside the altitude band, and how much of the move keeps clear of remembered points.
        let fit = |mut d: Vector3<f64>| {
            let alt = state.altitude_m() - d.z;
            d.z -= (c.min_altitude_m - alt).max(0.0) - (alt - c.max_altitude_m).max(0.0);
            (
                d,
                memory.reach(&state.position_ned_m, &heading_to_ned(&d, yaw), c.memory_clearance_m),
            )
        };
        let (mut d, reach) = fit(d);
        let cut = reach < 1.0 && d.norm() * (1.0 - reach) > c.align_tolerance_m;
        if cut {
            tracing::debug!(t = now, reach, d = ?d, "alignment cut short by a remembered point");
            d *= reach;
        }
        let recheck = self.explore
            && c.align_recheck_offset_m > 0.0
            && (d.y.hypot(d.z) > c.align_recheck_offset_m || cut)
            && self.rechecks < c.align_max_rechecks;
        // Cut short with no look again left and a remembered point within a forward step: the
        // forward leg would start off the free region's axis with the wall close ahead. With
        // `retreat_when_cut`, back off and look again instead, as when no free space is found.
        if c.retreat_when_cut && cut && !recheck && !retreat && may_retreat {
            retreat = true;
            let (b, r) = fit(back);
            d = b * r.min(1.0);
        }
        self.retreats = if retreat { self.retreats + 1 } else { 0 };
        self.recheck = retreat || recheck;
        if retreat {
            tracing::debug!(t = now, retreats = self.retreats, d = ?d, "no free space: backing off");
        }
        let target = state.position_ned_m.coords + heading_to_ned(&d, yaw);
        Phase::Align {
            since: now,
            target_ned: [target.x, target.y, target.z],
            yaw,
        }
    }

    /// `frame_depth_m` (this alignment's own) or the last near frame depth measured less the way
    /// flown toward it since, whichever is nearer; the memory is renewed by a near measurement
    /// and dropped once the vehicle is past the frame.
    fn remembered_frame_depth(&mut self, state: &VehicleState) -> Option<f64> {
        let measured = self.frame_depth_m;
        let predicted = self.near_frame.map(|(d, p, h)| d - (state.position_ned_m - p).dot(&h));
        if predicted.is_some_and(|d| d <= 0.0) {
            self.near_frame = None;
        }
        let predicted = predicted.filter(|d| *d > 0.0);
        let depth = match (measured, predicted) {
            (Some(m), Some(p)) => Some(m.min(p)),
            (m, p) => m.or(p),
        };
        if let Some(m) = measured.filter(|m| *m < self.cfg.frame_depth_memory_m) {
            self.near_frame = Some((m, state.position_ned_m, heading_to_ned(&Vector3::x(), state.yaw())));
        }
        if depth != measured {
            tracing::debug!(t = state.t, measured = ?measured, depth = ?depth, "frame depth from memory");
        }
        depth
    }

    /// How far the next forward move goes, from the depth of what framed the free region.
    fn forward_distance_m(&self) -> f64 {
        let c = &self.cfg;
        let step = c.forward_speed_m_s * c.forward_duration_s;
        match self.frame_depth_m {
            Some(d) if d <= c.forward_pass_depth_m => d + c.forward_pass_beyond_m,
            Some(d) if d < c.forward_standoff_m + step => (d - c.forward_standoff_m).max(0.25 * step),
            Some(d) => (d - c.forward_standoff_m).min(c.forward_max_m).max(step),
            None => step,
        }
    }

    /// Remove vertical motion that would leave the altitude band.
    fn limit_altitude(&self, mut v: Vector3<f64>, state: &VehicleState) -> Vector3<f64> {
        let alt = state.altitude_m();
        if (alt <= self.cfg.min_altitude_m && v.z > 0.0) || (alt >= self.cfg.max_altitude_m && v.z < 0.0) {
            v.z = 0.0;
        }
        v
    }

    fn heading_pid(&mut self, err: f64, now: f64) -> f64 {
        let c = &self.cfg;
        let d = match self.last_err {
            Some((e0, t0)) if now > t0 => (err - e0) / (now - t0),
            _ => 0.0,
        };
        let dt = self.last_err.map_or(0.0, |(_, t0)| now - t0);
        self.integral = (self.integral + err * dt).clamp(-0.5, 0.5);
        self.last_err = Some((err, now));
        (c.heading_kp_1_s * err + c.heading_ki_1_s2 * self.integral + c.heading_kd * d).clamp(-MAX_TURN_RATE_RAD_S, MAX_TURN_RATE_RAD_S)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::geometry::attitude_from_accel;

    fn state(t: f64, yaw: f64) -> VehicleState {
        VehicleState {
            t,
            position_ned_m: Point3::new(0.0, 0.0, -1.2),
            velocity_ned_m_s: Vector3::zeros(),
            attitude: attitude_from_accel(&Vector3::zeros(), yaw),
        }
    }

    fn goal() -> Goal {
        Goal {
            start: Point3::new(0.0, 0.0, -1.2),
            heading_rad: 0.0,
            distance_m: 10.0,
        }
    }

    fn free_at(t: f64, x: f64, y: f64) -> FreeSpace {
        FreeSpace {
            t,
            centre: Vector2::new(x, y),
            centre_px: [0.0, 0.0],
            area_fraction: 0.3,
            inner_radius_px: 10.0,
            inner_radius_norm: 0.35,
            boundary_depth_m: None,
            contour: vec![],
            threshold_px: 1.0,
        }
    }

    #[test]
    fn explore_align_turn_forward_with_alternating_signs() {
        let cfg = Config::default_config().navigator;
        let mut nav = Navigator::new(cfg.clone(), goal(), true, 0.0);
        let dt = 0.02;
        let mut t = 0.0;
        let mut seen = Vec::new();
        let mut explore_dirs = Vec::new();
        let mut align_target = None;
        while t < 12.0 && nav.iterations < 2 {
            // Free space to the right of centre, seen during exploration.
            let f = free_at(t, 0.3, 0.0);
            let sp = nav.step(t, &state(t, 0.0), Some(&f));
            let name = nav.phase().name();
            if seen.last() != Some(&name) {
                seen.push(name);
            }
            match nav.phase() {
                Phase::Explore { .. } => {
                    let v = sp.velocity_m_s.unwrap();
                    if explore_dirs.last() != Some(&(v.y.signum(), v.z.signum())) {
                        explore_dirs.push((v.y.signum(), v.z.signum()));
                    }
                }
                Phase::Align { target_ned, .. } => {
                    assert_eq!(sp.position_m, Some(Vector3::from(target_ned)), "aligns with a position target");
                    align_target = Some(target_ned);
                }
                _ => {}
            }
            t += dt;
        }
        // Settling passes at once for a vehicle at rest.
        assert_eq!(&seen[..4], &["explore", "align", "forward", "explore"][..], "{seen:?}");
        assert_eq!(
            explore_dirs[..3],
            [(1.0, 1.0), (-1.0, -1.0), (1.0, 1.0)],
            "signs alternate every iteration"
        );
        let target = align_target.unwrap();
        // Free region of apparent size 0.7 (normalised) and no depth from flow: about
        // 0.7 m / 0.7 = 1 m away, so a centre 0.3 to the right is 0.3 m to the right.
        let expected = cfg.align_gain_x * cfg.align_reference_width_m / 0.7 * 0.3;
        assert!(
            (target[1] - expected).abs() < 1e-9 && target[0].abs() < 1e-9 && (target[2] + 1.2).abs() < 1e-9,
            "aligns toward free space: {target:?}"
        );
    }

    /// A post of remembered points 0.35 m to the right of the vehicle (east, facing north).
    fn post_on_the_right() -> PointMemory {
        let mut m = PointMemory::default();
        for i in 0..10 {
            m.insert(0.0, Point3::new(0.0, 0.35, -0.8 - 0.1 * i as f64));
        }
        m
    }

    #[test]
    fn exploration_and_alignment_keep_clear_of_remembered_points() {
        let cfg = Config::default_config().navigator;
        let memory = post_on_the_right();
        let mut nav = Navigator::new(cfg.clone(), goal(), true, 0.0);
        let (mut t, mut first_explore, mut target, mut after_align) = (0.0, None, None, None);
        while t < 8.0 && after_align.is_none() {
            // Free space far to the right, behind the post.
            let sp = nav.step_near(t, &state(t, 0.0), Some(&free_at(t, 0.6, 0.0)), &memory);
            match nav.phase() {
                Phase::Explore { .. } if first_explore.is_none() => first_explore = sp.velocity_m_s,
                Phase::Align { target_ned, .. } => target = Some(target_ned),
                p if target.is_some() && !matches!(p, Phase::Turn { .. }) => after_align = Some(p.name()),
                _ => {}
            }
            t += 0.02;
        }
        // The alternating signs would start to the right: this exploration goes left.
        assert!(first_explore.unwrap().y < 0.0, "{first_explore:?}");
        // The alignment (0.6 m right) stops the clearance short of the post, and the vehicle
        // looks again instead of flying forward from there.
        let y = target.unwrap()[1];
        assert!(y <= 0.35 - cfg.memory_clearance_m + 0.02 && y > -0.01, "target y {y}");
        assert_eq!(after_align, Some("explore"));
        // Without the memory the same alignment goes the whole way.
        let mut nav = Navigator::new(cfg.clone(), goal(), true, 0.0);
        let mut t = 0.0;
        while t < 3.0 && !matches!(nav.phase(), Phase::Align { .. }) {
            nav.step(t, &state(t, 0.0), Some(&free_at(t, 0.6, 0.0)));
            t += 0.02;
        }
        let Phase::Align { target_ned, .. } = nav.phase() else {
            panic!("aligns")
        };
        assert!(target_ned[1] > 0.5, "{target_ned:?}");
    }

    #[test]
    fn no_free_space_in_view_close_to_a_wall_backs_off_and_looks_again_a_few_times() {
        let cfg = Config::default_config().navigator;
        // Nothing remembered ahead: forward at once, as without free space before.
        let mut nav = Navigator::new(cfg.clone(), goal(), true, 0.0);
        let mut t = 0.0;
        while t < 10.0 && !matches!(nav.phase(), Phase::Forward { .. } | Phase::Align { .. }) {
            nav.step(t, &state(t, 0.0), None);
            t += 0.02;
        }
        assert!(matches!(nav.phase(), Phase::Forward { .. }), "{:?}", nav.phase());
        // A wall remembered 0.5 m ahead.
        let mut wall = PointMemory::default();
        for i in -5..=5 {
            wall.insert(0.0, Point3::new(0.5, 0.1 * i as f64, -1.2));
        }
        let mut nav = Navigator::new(cfg.clone(), goal(), true, 0.0);
        let (mut t, mut targets, mut last) = (0.0, Vec::new(), None);
        while t < 40.0 && !matches!(nav.phase(), Phase::Forward { .. }) {
            nav.step_near(t, &state(t, 0.0), None, &wall);
            if let Phase::Align { target_ned, since, .. } = nav.phase() {
                if last != Some(since) {
                    targets.push(target_ned);
                    last = Some(since);
                }
            }
            t += 0.02;
        }
        // `max_retreats` times back, then (the next alignment has nothing to move to) forward.
        assert!(matches!(nav.phase(), Phase::Forward { .. }), "flies on in the end");
        assert_eq!(targets.len() as u32, cfg.max_retreats, "{targets:?}");
        for tg in &targets {
            assert!((tg[0] + cfg.retreat_m).abs() < 1e-9 && tg[1].abs() < 1e-9, "backs off: {tg:?}");
        }
    }

    #[test]
    fn an_alignment_cut_short_by_a_wall_backs_off_with_retreat_when_cut() {
        // Free space to the right, a wall remembered 0.5 m ahead and another 0.6 m to the right:
        // every alignment toward the free space is cut short by the second.
        let mut wall = PointMemory::default();
        for i in -10..=5 {
            wall.insert(0.0, Point3::new(0.5, 0.1 * i as f64, -1.2));
        }
        for i in 0..=5 {
            wall.insert(0.0, Point3::new(0.1 * i as f64, 0.6, -1.2));
        }
        let run = |retreat_when_cut: bool| {
            let mut cfg = Config::default_config().navigator;
            cfg.retreat_when_cut = retreat_when_cut;
            let mut nav = Navigator::new(cfg, goal(), true, 0.0);
            let (mut t, mut targets, mut last) = (0.0, Vec::new(), None);
            while t < 60.0 && !matches!(nav.phase(), Phase::Forward { .. }) {
                nav.step_near(t, &state(t, 0.0), Some(&free_at(t, 0.8, 0.0)), &wall);
                if let Phase::Align { target_ned, since, .. } = nav.phase() {
                    if last != Some(since) {
                        targets.push(target_ned);
                        last = Some(since);
                    }
                }
                t += 0.02;
            }
            (nav.phase(), targets)
        };
        let cfg = Config::default_config().navigator;
        assert!(cfg.retreat_when_cut, "on by default");
        let (phase, targets) = run(false);
        assert!(matches!(phase, Phase::Forward { .. }), "{phase:?}");
        assert!(
            targets.iter().all(|tg| tg[0] >= 0.0 && tg[1] > 0.0),
            "aligns right, never backs: {targets:?}"
        );
        let (phase, with) = run(true);
        assert!(matches!(phase, Phase::Forward { .. }), "flies on in the end: {phase:?}");
        let backs = with
            .iter()
            .filter(|tg| (tg[0] + cfg.retreat_m).abs() < 1e-9 && tg[1].abs() < 1e-9)
            .count();
        assert_eq!(backs as u32, cfg.max_retreats, "{with:?}");
        assert_eq!(
            with.len(),
            targets.len() + backs,
            "each back-off comes in place of a forward leg: {with:?} against {targets:?}"
        );
    }

    #[test]
    fn the_hole_being_passed_is_seen_where_the_alignment_put_it() {
        let cfg = Config::default_config().navigator;
        let depth = 1.2;
        let mut nav = Navigator::new(cfg.clone(), goal(), true, 0.0);
        let mut t = 0.0;
        while t < 6.0 && !matches!(nav.phase(), Phase::Forward { .. }) {
            let mut f = free_at(t, 0.0, 0.0);
            f.boundary_depth_m = Some(depth);
            f.centre_px = [0.5, 0.5];
            f.contour = vec![[-20, -20], [20, -20], [20, 20], [-20, 20]];
            assert_eq!(nav.hole_in_view(&state(t, 0.0)), None, "not passing yet: {:?}", nav.phase());
            nav.step(t, &state(t, 0.0), Some(&f));
            t += 0.02;
        }
        assert!(nav.passing_frame(), "{:?}", nav.phase());
        // 0.6 m on and 0.1 m to the right: the hole (radius 0.35 x 1.2 m on its plane, 0.6 m
        // ahead now) is twice as large as it was found, and 0.1 / 0.6 to the left.
        let mut moved = state(t, 0.0);
        moved.position_ned_m.x += 0.6;
        moved.position_ned_m.y += 0.1;
        let view = nav.hole_in_view(&moved).expect("in view");
        let (c, r) = (view.centre, view.radius);
        assert!((c - Vector2::new(-0.1 / 0.6, 0.0)).norm() < 1e-9, "{c:?}");
        assert!((r - 0.35 * depth / 0.6).abs() < 1e-9, "{r}");
        // The outline (a square of half side 2 x 10 px, 0.7 normalised, around the disc when
        // found) is twice as large too, and about the same centre.
        let corners = [[-1.4, -1.4], [1.4, -1.4], [1.4, 1.4], [-1.4, 1.4]];
        assert_eq!(view.outline.len(), 4);
        for (o, k) in view.outline.iter().zip(corners) {
            assert!((o - c - Vector2::new(k[0], k[1])).norm() < 1e-9, "{o:?} against {k:?}");
        }
        // Inside the outline but outside the disc; outside both; and with the outline grown.
        assert!(view.contains(&(c + Vector2::new(1.2, 1.2)), 1.0));
        assert!(!view.contains(&(c + Vector2::new(1.6, 0.0)), 1.0));
        assert!(view.contains(&(c + Vector2::new(1.6, 0.0)), 1.2));
        let disc = HoleView {
            outline: vec![],
            ..view.clone()
        };
        assert!(!disc.contains(&(c + Vector2::new(1.2, 1.2)), 1.0) && disc.contains(&(c + Vector2::new(0.6, 0.0)), 1.0));
        // Past the plane: nothing in view.
        moved.position_ned_m.x += 0.7;
        assert_eq!(nav.hole_in_view(&moved), None);
    }

    #[test]
    fn forward_moves_are_sized_from_the_depth_of_what_frames_the_free_region() {
        let cfg = Config::default_config().navigator;
        assert!(!Navigator::new(cfg.clone(), goal(), true, 0.0).passing_frame(), "no move yet");
        let step = cfg.forward_speed_m_s * cfg.forward_duration_s;
        assert_eq!(cfg.forward_max_m, 0.0, "one normal step at most by default");
        // (longest leg, depth of the frame, expected forward distance)
        let cases = [
            (0.0, None, step),
            (0.0, Some(4.0), step),
            (0.0, Some(cfg.forward_standoff_m + 0.8 * step), 0.8 * step),
            (0.0, Some(1.2), 1.2 + cfg.forward_pass_beyond_m),
            // Longer legs where the frame is far: `forward_standoff_m` short of it, at most
            // `forward_max_m`, never with the frame's depth unknown.
            (2.0, None, step),
            (2.0, Some(4.0), 2.0),
            (2.0, Some(cfg.forward_standoff_m + 1.5 * step), 1.5 * step),
            (2.0, Some(cfg.forward_standoff_m + 0.8 * step), 0.8 * step),
            (2.0, Some(1.2), 1.2 + cfg.forward_pass_beyond_m),
            (0.5 * step, Some(4.0), step),
        ];
        for (forward_max_m, depth, expected) in cases {
            let cfg = NavigatorConfig {
                forward_max_m,
                ..cfg.clone()
            };
            let mut nav = Navigator::new(cfg.clone(), goal(), true, 0.0);
            let mut t = 0.0;
            let mut forward = None;
            while t < 6.0 && forward.is_none() {
                let mut f = free_at(t, 0.0, 0.0);
                f.boundary_depth_m = depth;
                nav.step(t, &state(t, 0.0), Some(&f));
                if let Phase::Forward { distance_m, .. } = nav.phase() {
                    forward = Some(distance_m);
                }
                t += 0.02;
            }
            let got = forward.expect("reaches forward");
            assert!(
                (got - expected).abs() < 1e-9,
                "depth {depth:?}, forward_max_m {forward_max_m}: forward {got} m, expected {expected} m"
            );
            // Only a move through a near frame knows where the frame's plane is, and it comes
            // nearer as the vehicle moves on.
            let mut moved = state(t, 0.0);
            moved.position_ned_m.x += 1.0;
            let ahead = (nav.frame_ahead_m(&state(t, 0.0)), nav.frame_ahead_m(&moved));
            assert_eq!(
                nav.passing_frame(),
                depth.is_some_and(|d| d <= cfg.forward_pass_depth_m),
                "depth {depth:?}"
            );
            match depth.filter(|d| *d <= cfg.forward_pass_depth_m) {
                Some(d) => assert!(
                    ahead.0.is_some_and(|a| (a - d).abs() < 1e-9) && ahead.1.is_some_and(|a| (a - (d - 1.0)).abs() < 1e-9),
                    "depth {d}: {ahead:?}"
                ),
                None => assert_eq!(ahead, (None, None), "depth {depth:?}"),
            }
        }
    }

    #[test]
    fn with_frame_depth_memory_m_a_near_frame_read_as_far_after_a_leg_toward_it_is_still_near() {
        let base = Config::default_config().navigator;
        assert_eq!(base.frame_depth_memory_m, 0.0, "off by default");
        // The first alignment measures the frame 1.4 m ahead; after 0.5 m forward the next one
        // reads it as far (2.9 m). Returns both forward legs.
        let legs = |memory_m: f64| {
            let cfg = NavigatorConfig {
                frame_depth_memory_m: memory_m,
                ..base.clone()
            };
            let mut nav = Navigator::new(cfg, goal(), true, 0.0);
            let mut s = state(0.0, 0.0);
            let mut legs = vec![];
            let mut t = 0.0;
            while t < 20.0 && legs.len() < 2 {
                s.t = t;
                let mut f = free_at(t, 0.0, 0.0);
                f.boundary_depth_m = Some(if legs.is_empty() { 1.4 } else { 2.9 });
                nav.step(t, &s, Some(&f));
                if let Phase::Forward { distance_m, .. } = nav.phase() {
                    if (legs.is_empty() || s.position_ned_m.x > 0.25) && legs.len() < 2 && legs.last() != Some(&distance_m) {
                        legs.push(distance_m);
                    }
                    // The leg flown: 0.5 m along the heading, then the vehicle stops.
                    s.position_ned_m.x = 0.5;
                }
                t += 0.02;
            }
            legs
        };
        let pass = |d: f64| d + base.forward_pass_beyond_m;
        let off = legs(0.0);
        let on = legs(2.5);
        assert_eq!(off.len(), 2, "{off:?}");
        assert!(
            (off[0] - pass(1.4)).abs() < 1e-9 && (on[0] - pass(1.4)).abs() < 1e-9,
            "{off:?} {on:?}"
        );
        let step = base.forward_speed_m_s * base.forward_duration_s;
        assert!((off[1] - step).abs() < 1e-9, "without the memory: a blind step, {off:?}");
        assert!((on[1] - pass(0.9)).abs() < 1e-9, "with it: a pass at 1.4 - 0.5 m, {on:?}");
        // Not remembered: a frame measured at or beyond the key's depth.
        let far = legs(1.4);
        assert!((far[1] - step).abs() < 1e-9, "{far:?}");
    }

    #[test]
    fn a_forward_leg_ends_on_distance_covered_not_on_time() {
        let cfg = Config::default_config().navigator;
        let mut nav = Navigator::new(cfg.clone(), goal(), true, 0.0);
        let mut t = 0.0;
        while t < 6.0 && !matches!(nav.phase(), Phase::Forward { .. }) {
            nav.step(t, &state(t, 0.0), Some(&free_at(t, 0.0, 0.0)));
            t += 0.02;
        }
        let Phase::Forward { distance_m, .. } = nav.phase() else {
            panic!("reaches forward");
        };
        let duration_s = distance_m / cfg.forward_speed_m_s;
        // A vehicle that lags (here: has not moved at all) is still commanded forward after the
        // nominal time.
        let late = t + duration_s + 0.1;
        let sp = nav.step(late, &state(late, 0.0), None);
        assert!(sp.velocity_m_s.is_some_and(|v| v.x > 0.0), "still forward: {sp:?}");
        // Moving at the forward speed, it stops once covered + coast reaches the distance.
        let speed = cfg.forward_speed_m_s;
        let mut at = |covered: f64| {
            let mut s = state(late, 0.0);
            s.position_ned_m.x += covered;
            s.velocity_ned_m_s.x = speed;
            nav.step(late, &s, None);
            matches!(nav.phase(), Phase::Forward { .. })
        };
        assert!(at(distance_m - speed * cfg.forward_coast_s - 0.05), "short of the distance");
        assert!(!at(distance_m - speed * cfg.forward_coast_s + 0.01), "leg over");
    }

    #[test]
    fn a_long_sideways_alignment_looks_again_before_flying_forward() {
        let cfg = Config::default_config().navigator;
        let mut nav = Navigator::new(cfg.clone(), goal(), true, 0.0);
        let mut t = 0.0;
        let mut seen = Vec::new();
        while t < 12.0 && nav.iterations < 1 {
            // Free space far to the right: a 0.8 m move, longer than the recheck offset.
            nav.step(t, &state(t, 0.0), Some(&free_at(t, 0.8, 0.0)));
            let name = nav.phase().name();
            if seen.last() != Some(&name) {
                seen.push(name);
            }
            t += 0.02;
        }
        // Looks again `align_max_rechecks` times, then flies forward.
        let mut expected = vec!["explore", "align"];
        for _ in 0..cfg.align_max_rechecks {
            expected.extend(["explore", "align"]);
        }
        expected.push("forward");
        assert_eq!(&seen[..expected.len()], &expected[..], "{seen:?}");
    }

    #[test]
    fn turns_to_the_goal_heading_before_forward() {
        let cfg = Config::default_config().navigator;
        let mut nav = Navigator::new(cfg, goal(), true, 0.0);
        let mut t = 0.0;
        let mut turned = false;
        while t < 5.0 {
            let sp = nav.step(t, &state(t, 0.5), None);
            if let Phase::Turn { .. } = nav.phase() {
                let Yaw::Rate(r) = sp.yaw else { panic!("turn uses yaw rate") };
                assert!(r < 0.0, "turns toward heading 0 from 0.5 rad");
                turned = true;
            }
            t += 0.02;
        }
        assert!(turned);
    }

    #[test]
    fn done_at_goal_hovers() {
        let cfg = Config::default_config().navigator;
        let mut nav = Navigator::new(cfg, goal(), true, 0.0);
        let mut s = state(0.0, 0.0);
        s.position_ned_m.x = 10.5;
        let sp = nav.step(0.0, &s, None);
        assert_eq!(nav.phase(), Phase::Done);
        assert_eq!(sp.velocity_m_s, Some(Vector3::zeros()));
    }

    #[test]
    fn settling_after_an_interrupt_holds_the_present_position_not_a_zero_velocity() {
        let cfg = Config::default_config().navigator;
        let mut nav = Navigator::new(cfg.clone(), goal(), true, 0.0);
        nav.interrupt(0.0, &state(0.0, 0.0));
        let mut s = state(0.0, 0.0);
        s.position_ned_m = Point3::new(2.0, 0.7, -1.4);
        s.velocity_ned_m_s = Vector3::new(0.0, 1.5, 0.0);
        let sp = nav.step(0.05, &s, None);
        assert!(matches!(nav.phase(), Phase::Settle { .. }));
        assert_eq!(sp.position_m, Some(s.position_ned_m.coords), "{sp:?}");
        assert_eq!(sp.frame, SetpointFrame::LocalNed);
        assert!(sp.velocity_m_s.is_none() && sp.accel_m_s2.is_none());
        // The target follows the vehicle while it slows.
        s.position_ned_m.y += 0.07;
        let sp = nav.step(0.1, &s, None);
        assert_eq!(sp.position_m, Some(s.position_ned_m.coords));
    }

    #[test]
    fn with_resume_altitude_within_m_the_settle_after_a_dodge_goes_back_to_the_altitude_before_it() {
        let cfg = NavigatorConfig {
            resume_altitude_within_m: 0.1,
            ..Config::default_config().navigator
        };
        let before = state(0.0, 0.0); // at 1.2 m
                                      // The dodge pushes up: interrupted at every step while it runs, from 1.2 m to 2.3 m.
        let mut nav = Navigator::new(cfg.clone(), goal(), true, 0.0);
        let mut s = before;
        for (i, h) in [1.2, 1.5, 2.0, 2.3].iter().enumerate() {
            s.position_ned_m.z = -h;
            nav.interrupt(0.1 * i as f64, &s);
        }
        s.position_ned_m = Point3::new(0.5, 0.3, -2.3);
        let sp = nav.step(0.5, &s, None);
        assert!(matches!(nav.phase(), Phase::Settle { .. }));
        let p = sp.position_m.expect("a position target");
        assert!(
            (p.z + 1.2).abs() < 1e-9 && p.x == 0.5 && p.y == 0.3,
            "back down to 1.2 m where it is: {p:?}"
        );
        // At rest but not yet down: still settling; within 0.1 m of it: on to the exploration.
        let sp = nav.step(0.6, &s, None);
        assert!(matches!(nav.phase(), Phase::Settle { .. }) && sp.position_m.unwrap().z == -1.2);
        s.position_ned_m.z = -1.25;
        nav.step(0.7, &s, None);
        assert!(matches!(nav.phase(), Phase::Explore { .. }), "{:?}", nav.phase());
        // The next dodge starts from where that one left off: no altitude of before kept.
        s.position_ned_m.z = -1.9;
        nav.interrupt(1.0, &s);
        s.position_ned_m.z = -2.4;
        let sp = nav.step(1.1, &s, None);
        assert_eq!(sp.position_m.unwrap().z, -1.9);
        // Not past the altitude band: the band's top.
        let mut high = Navigator::new(cfg.clone(), goal(), true, 0.0);
        let mut top = before;
        top.position_ned_m.z = -(cfg.max_altitude_m + 0.3);
        high.interrupt(0.0, &top);
        top.position_ned_m.z = -(cfg.max_altitude_m + 0.6);
        assert_eq!(high.step(0.5, &top, None).position_m.unwrap().z, -cfg.max_altitude_m);
        // Something remembered below: the settle stays where it is, as without the key.
        let mut blocked = Navigator::new(cfg.clone(), goal(), true, 0.0);
        blocked.interrupt(0.0, &before);
        s.position_ned_m = Point3::new(0.5, 0.3, -2.3);
        s.velocity_ned_m_s = Vector3::new(0.0, 0.0, 0.5); // still slowing: settling
        let mut memory = PointMemory::default();
        memory.insert(0.0, Point3::new(0.5, 0.3, -1.7));
        let sp = blocked.step_near(0.5, &s, None, &memory);
        assert_eq!(sp.position_m, Some(s.position_ned_m.coords));
        // Off: the settle stops where the dodge left the vehicle.
        let mut off = Navigator::new(Config::default_config().navigator, goal(), true, 0.0);
        off.interrupt(0.0, &before);
        assert_eq!(off.step(0.5, &s, None).position_m, Some(s.position_ned_m.coords));
    }
}
