//! Dodge planner (paper Sec. III-B, direction as in EVDodgeNet): on a threat, accelerate in the
//! camera's x-y plane across the obstacle's image motion, on the side away from where it is;
//! then brake to a hover. Directions that would leave the corridor are flipped.

use super::setpoint::{Setpoint, SetpointFrame, Yaw};
use super::{Geofence, VehicleState};
use crate::config::DodgeConfig;
use crate::geometry::heading_to_ned;
use crate::perception::detector::Threat;
use crate::perception::free_space::{sector_of, SECTORS};
use crate::perception::memory::PointMemory;
use nalgebra::{Point3, Vector2, Vector3};

/// Unit dodge direction in the image plane (camera x right, y down) for an obstacle at image
/// position `centre` moving with image velocity `motion`.
pub fn image_direction(centre: &Vector2<f64>, motion: &Vector2<f64>) -> Vector2<f64> {
    let away = if centre.norm() > 1e-6 {
        -centre.normalize()
    } else {
        Vector2::new(0.0, -1.0)
    };
    if motion.norm() < 1e-6 {
        return away;
    }
    let perp = Vector2::new(-motion.y, motion.x).normalize();
    if perp.dot(&away) >= 0.0 {
        perp
    } else {
        -perp
    }
}

/// Unit direction (local NED) in which an object seen along `ray_ned` (from the camera toward
/// it) arrives at the vehicle: along the line of sight toward the camera, falling
/// `fall_ratio` times its closing speed. An object thrown at where the vehicle will be closes
/// along its line of sight, as seen from the moving vehicle, and gravity bends its path down:
/// one thrown to arrive in 0.6 s at 4 m/s falls at 0.5 * 9.81 * 0.6 = 2.9 m/s more than it
/// rose, so 0.7 times its closing speed.
pub fn arrival_direction(ray_ned: &Vector3<f64>, fall_ratio: f64) -> Vector3<f64> {
    (-ray_ned.normalize() + Vector3::new(0.0, 0.0, fall_ratio)).normalize()
}

/// Whether `direction` (local NED) has a part against the vehicle's heading.
fn backs_off(direction: &Vector3<f64>, state: &VehicleState) -> bool {
    direction.dot(&heading_to_ned(&Vector3::x(), state.yaw())) < -1e-3
}

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Manoeuvre {
    pub start: f64,
    /// Unit direction in local NED.
    pub direction_ned: [f64; 3],
    /// The push (local NED, m/s^2): along the direction, plus what stops the motion the
    /// vehicle had across it.
    pub accel_ned: [f64; 3],
}

#[derive(Clone, Debug)]
pub struct DodgePlanner {
    cfg: DodgeConfig,
    active: Option<Manoeuvre>,
    /// Start of the last manoeuvre that backed off.
    last_backing: Option<f64>,
    /// Start of the last manoeuvre.
    last_start: Option<f64>,
    /// Dodges started so far.
    pub count: u32,
}

/// What is known around the vehicle when a dodge is planned ([`DodgePlanner::plan_ned`]).
#[derive(Clone, Copy, Debug)]
pub struct Surroundings<'a> {
    pub fence: &'a Geofence,
    /// The newest fraction of each image sector that is not free, if known.
    pub blocked: Option<&'a [f64; SECTORS]>,
    /// The near static points remembered, if any.
    pub memory: Option<&'a PointMemory>,
    /// Passing a near frame (a hole in a wall): how far ahead its plane is.
    pub frame_ahead_m: Option<f64>,
    /// Where the threat is seen, normalised image coordinates (x/z, y/z), if known.
    pub seen_at: Option<Vector2<f64>>,
}

impl<'a> Surroundings<'a> {
    /// Only the geofence known.
    pub fn new(fence: &'a Geofence) -> Self {
        Self {
            fence,
            blocked: None,
            memory: None,
            frame_ahead_m: None,
            seen_at: None,
        }
    }

    pub fn with_blocked(self, blocked: &'a [f64; SECTORS]) -> Self {
        Self {
            blocked: Some(blocked),
            ..self
        }
    }

    pub fn with_memory(self, memory: &'a PointMemory) -> Self {
        Self {
            memory: Some(memory),
            ..self
        }
    }

    pub fn with_frame_ahead(self, frame_ahead_m: Option<f64>) -> Self {
        Self { frame_ahead_m, ..self }
    }

    pub fn with_seen_at(self, seen_at: Vector2<f64>) -> Self {
        Self {
            seen_at: Some(seen_at),
            ..self
        }
    }
}

impl DodgePlanner {
    pub fn config(&self) -> &DodgeConfig {
        &self.cfg
    }

    pub fn new(cfg: DodgeConfig) -> Self {
        Self {
            cfg,
            active: None,
            count: 0,
            last_backing: None,
            last_start: None,
        }
    }

    pub fn active(&self) -> Option<Manoeuvre> {
        self.active
    }

    /// Whether a frame being passed whose plane is `frame_ahead_m` ahead is within
    /// `frame_zone_m`: the rim all around, a dodge goes straight back.
    pub fn in_frame_zone(&self, frame_ahead_m: Option<f64>) -> bool {
        frame_ahead_m.is_some_and(|f| f.abs() <= self.cfg.frame_zone_m)
    }

    /// Turn an image-plane direction into NED for the current attitude, less any backward part.
    /// Candidates are its rotations by 45, 90, ... degrees in the image plane; those on the side
    /// away from the obstacle come first, the ones the autopilot pushes hardest in (horizontal
    /// before vertical) leading. The first whose image sector is open and whose manoeuvre ends
    /// inside the geofence margin wins. Reversing, toward the obstacle's side, comes last.
    /// With remembered near points, only directions whose push keeps `memory_clearance_m`
    /// from them (or, when none does, those that keep the most) count as open, and a direction
    /// that backs off without keeping it is no candidate at all.
    ///
    /// With `arrival_fall_ratio` and `arrival_rank`, where the object is seen: all candidates,
    /// on either side, are ranked instead by how much of what they command goes across the
    /// object's arrival (the openness, memory and geofence tests stay as they are).
    ///
    /// `frame_ahead_m`: passing a near frame (a hole in a wall), how far ahead its plane is.
    /// Within `frame_zone_m` of it, the rim is all around and the dodge goes straight back the
    /// way the vehicle came.
    pub fn plan_ned(&self, dir_img: Vector2<f64>, motion: &Vector2<f64>, state: &VehicleState, around: &Surroundings) -> Vector3<f64> {
        let Surroundings {
            fence,
            blocked,
            memory,
            frame_ahead_m,
            seen_at,
        } = *around;
        let ahead = heading_to_ned(&Vector3::x(), state.yaw());
        if self.in_frame_zone(frame_ahead_m) {
            tracing::debug!(?frame_ahead_m, "dodge in a frame: straight back");
            return -ahead;
        }
        let rot = state.pose().rot_world_from_camera();
        // A braking vehicle pitches up and its camera's plane leans back: no part of a
        // direction comes from that lean. Each direction is offered twice: first backing off
        // (its part along the heading dropped, `backward_share` of its sideways part added
        // backward), then without any backward part. A thrower aims where the vehicle would be
        // had it kept its velocity, and backing off gives the object longer to pass; the way
        // back is the way the vehicle came, and the remembered points below veto it where
        // something is near (a gap wall just passed).
        let unit_or = |w: Vector3<f64>, v: Vector3<f64>| if w.norm() > 1e-6 { w.normalize() } else { v };
        let forward_only = |v: Vector3<f64>| unit_or(v - ahead * v.dot(&ahead).min(0.0), v);
        let backing = |v: Vector3<f64>| {
            let side = v - ahead * v.dot(&ahead);
            unit_or(side - ahead * (self.cfg.backward_share * side.norm()), v)
        };
        // Backing off once more so soon would take the vehicle farther back than it has just
        // come (and than the memory reaches).
        let may_back = self.cfg.backward_share > 0.0 && self.last_backing.is_none_or(|t| state.t - t >= self.cfg.backward_every_s);
        // Where the object is seen and the key is on: of the preferred direction and its
        // reverse, the one whose first push (backing off if it may) goes more across the
        // object's arrival. Away from an object on a collision course, off its line of sight,
        // is along its path; its image motion is mostly its rise and fall.
        let arrival = seen_at
            .filter(|_| self.cfg.arrival_fall_ratio > 0.0)
            .map(|c| arrival_direction(&(rot * Vector3::new(c.x, c.y, 1.0)), self.cfg.arrival_fall_ratio));
        // With `arrival_rank` every direction is ranked below, either side: no side rule here.
        let dir_img = match arrival.filter(|_| !self.cfg.arrival_rank) {
            Some(w) => {
                let across = |d: Vector2<f64>| {
                    let v = rot * Vector3::new(d.x, d.y, 0.0);
                    let a = self.push_accel(&if may_back { backing(v) } else { forward_only(v) });
                    (a - w * a.dot(&w)).norm()
                };
                if across(-dir_img) > across(dir_img) {
                    -dir_img
                } else {
                    dir_img
                }
            }
            None => dir_img,
        };
        // Rotations of the preferred direction, the side that moves against the obstacle's
        // motion (toward where it came from) before the side that moves with it.
        let turn = |deg: f64| {
            let (s, c) = deg.to_radians().sin_cos();
            Vector2::new(c * dir_img.x - s * dir_img.y, s * dir_img.x + c * dir_img.y)
        };
        let against = if turn(45.0).dot(motion) <= turn(-45.0).dot(motion) {
            1.0
        } else {
            -1.0
        };
        let dirs: Vec<Vector2<f64>> = [0.0f64, 45.0, 90.0, 135.0, -45.0, -90.0, -135.0, 180.0]
            .iter()
            .map(|deg| {
                if *deg == 180.0 || *deg == 0.0 {
                    turn(*deg)
                } else {
                    turn(deg * against)
                }
            })
            .collect();
        let in_camera: Vec<Vector3<f64>> = dirs.iter().map(|d| rot * Vector3::new(d.x, d.y, 0.0)).collect();
        // Directions whose part of the image is full of near (static) things come last.
        let sector_open: Vec<bool> = dirs
            .iter()
            .map(|d| blocked.is_none_or(|b| b[sector_of(d.x, d.y)] <= self.cfg.max_blocked_fraction))
            .collect();
        let mut candidates: Vec<Vector3<f64>> = Vec::with_capacity(2 * dirs.len());
        let mut open: Vec<bool> = Vec::with_capacity(2 * dirs.len());
        if may_back {
            candidates.extend(in_camera.iter().map(|v| backing(*v)));
            open.extend(&sector_open);
        }
        candidates.extend(in_camera.iter().map(|v| forward_only(*v)));
        open.extend(&sector_open);
        // On the side away from the obstacle (within 90 degrees of the preferred direction),
        // the direction the autopilot pushes hardest in comes first: a thrown object comes from
        // ahead, any move across the line of sight leaves its path, and the largest push leaves
        // it soonest (a vertical push gets less). Ties go by agreement with the preferred
        // direction; the rest keep their order.
        // With `arrival_rank`: every direction by how much of what it commands (its push and
        // the brake on the present velocity) goes across the object's arrival, which is how
        // far, to first order, the manoeuvre takes the vehicle off the object's path.
        let preferred = candidates[0];
        let ranked_by = arrival.filter(|_| self.cfg.arrival_rank);
        let key = |v: &Vector3<f64>| {
            let agree = v.dot(&preferred);
            if let Some(w) = ranked_by {
                let a = self.push_with_brake(v, &state.velocity_ned_m_s);
                -((a - w * a.dot(&w)).norm() + 1e-3 * agree)
            } else if agree > -1e-6 {
                -(self.push_accel(v).norm() + 1e-3 * agree)
            } else {
                0.0
            }
        };
        let mut ranked: Vec<(Vector3<f64>, bool)> = candidates.iter().copied().zip(open).collect();
        ranked.sort_by(|a, b| key(&a.0).total_cmp(&key(&b.0)));
        let (mut candidates, mut open): (Vec<_>, Vec<bool>) = ranked.into_iter().unzip();
        if let Some(m) = memory.filter(|m| !m.is_empty()) {
            // Backing off goes back the way the vehicle came, through what it has just passed
            // (the hole in a wall): only where that keeps the full clearance. Where it does
            // not, it is no candidate at all, not even the last resort: the way back then runs
            // into something known to be there (seeds 113 and 126: just through a hole, a
            // fallback backed into the wall).
            let not_backing: Vec<bool> = candidates.iter().map(|c| !backs_off(c, state)).collect();
            let kept = self.clear_of_but(&candidates, &not_backing, state, m, self.cfg.memory_clearance_m);
            // (candidate, sector open, kept), less the backing ones not kept.
            let left: Vec<(Vector3<f64>, bool, bool)> = (0..candidates.len())
                .filter(|i| not_backing[*i] || kept[*i])
                .map(|i| (candidates[i], open[i], kept[i]))
                .collect();
            candidates = left.iter().map(|l| l.0).collect();
            let both: Vec<bool> = left.iter().map(|l| l.1 && l.2).collect();
            open = if both.contains(&true) {
                both
            } else {
                left.iter().map(|l| l.2).collect()
            };
        }
        tracing::debug!(?candidates, ?open, ?blocked, "dodge candidates");
        self.choose(&candidates, &open, state, fence)
    }

    /// Which of `candidates` (NED unit vectors) push the vehicle along a path that keeps at
    /// least `radius_m` from every point of `memory`; when none does (passing close beside an
    /// obstacle), those that keep the most. Where the present speed carries the vehicle is the
    /// same for all of them, so only the push itself is compared.
    pub fn clear_of(&self, candidates: &[Vector3<f64>], state: &VehicleState, memory: &PointMemory, radius_m: f64) -> Vec<bool> {
        self.clear_of_but(candidates, &vec![true; candidates.len()], state, memory, radius_m)
    }

    /// [`Self::clear_of`], where the candidates not `relaxable` count only if they keep
    /// `radius_m` (never as the ones that keep the most).
    fn clear_of_but(
        &self,
        candidates: &[Vector3<f64>],
        relaxable: &[bool],
        state: &VehicleState,
        memory: &PointMemory,
        radius_m: f64,
    ) -> Vec<bool> {
        let clear: Vec<f64> = candidates
            .iter()
            .map(|c| {
                let (carried, end) = self.sweep(state, c);
                memory.clearance(&carried, &end)
            })
            .collect();
        tracing::debug!(?clear, "dodge clearance from remembered points");
        let best = clear
            .iter()
            .zip(relaxable)
            .filter(|(_, r)| **r)
            .map(|(c, _)| *c)
            .fold(0.0, f64::max);
        clear
            .iter()
            .zip(relaxable)
            .map(|(c, r)| *c >= radius_m || (*r && *c >= best - 0.02))
            .collect()
    }

    /// The path of a manoeuvre in `direction` (NED unit vector): where the present speed
    /// carries the vehicle while it reacts and reverses, and where the push then ends.
    pub fn sweep(&self, state: &VehicleState, direction: &Vector3<f64>) -> (Point3<f64>, Point3<f64>) {
        // Push at constant acceleration, then brake roughly linearly to rest.
        let reach = 0.5 * self.cfg.duration_s * (self.cfg.duration_s + self.cfg.brake_s);
        let speed = state.velocity_ned_m_s.norm();
        let carried = state.position_ned_m + state.velocity_ned_m_s * (self.cfg.reaction_s + speed / (2.0 * self.cfg.accel_m_s2));
        (carried, carried + self.push_accel(direction) * reach)
    }

    /// The push commanded for `direction` from `velocity`: up to `brake_fraction` of the
    /// acceleration limit stops the motion across the direction within the push (a thrower
    /// aims where the vehicle would be had it kept its velocity, and the forward part of it
    /// closes on the object), the rest pushes along it. Never more than stopping: a push does
    /// not reverse the motion it had.
    fn push_with_brake(&self, direction: &Vector3<f64>, velocity: &Vector3<f64>) -> Vector3<f64> {
        let across = velocity - direction * velocity.dot(direction);
        let mut brake = -across / self.cfg.duration_s;
        let cap = self.cfg.brake_fraction * self.cfg.accel_m_s2;
        if brake.norm() > cap {
            brake *= cap / brake.norm();
        }
        let along = (self.cfg.accel_m_s2.powi(2) - brake.norm_squared()).max(0.0).sqrt();
        let mut a = direction * along + brake;
        a.z = a.z.clamp(-self.cfg.vertical_accel_m_s2, self.cfg.vertical_accel_m_s2);
        a
    }

    /// The acceleration a push in `direction` (NED unit vector) gets from the autopilot: its
    /// vertical part is capped at `vertical_accel_m_s2`.
    fn push_accel(&self, direction: &Vector3<f64>) -> Vector3<f64> {
        let mut a = direction * self.cfg.accel_m_s2;
        a.z = a.z.clamp(-self.cfg.vertical_accel_m_s2, self.cfg.vertical_accel_m_s2);
        a
    }

    /// The first of `candidates` (in preference order, NED unit vectors) marked `open` whose
    /// manoeuvre ends at least `boundary_margin_m` inside the geofence; else the first open one
    /// that ends half that inside; else the first that keeps the margin; if none does, the one
    /// ending deepest inside.
    pub fn choose(&self, candidates: &[Vector3<f64>], open: &[bool], state: &VehicleState, fence: &Geofence) -> Vector3<f64> {
        let margin = |v: &Vector3<f64>| fence.margin(&self.sweep(state, v).1);
        let keeps = |c: &Vector3<f64>| margin(c) >= self.cfg.boundary_margin_m;
        if let Some((c, _)) = candidates.iter().zip(open).find(|(c, o)| **o && keeps(c)) {
            return *c;
        }
        // An open direction that ends inside half the fence margin, if short of all of it,
        // before one into what is seen or remembered. (Any end inside the fence was not enough:
        // the end is an estimate, and with DIS flow, whose noise leaves few directions open,
        // dodges ran into the floor and ceiling nets.)
        if let Some((c, _)) = candidates
            .iter()
            .zip(open)
            .find(|(c, o)| **o && margin(c) >= 0.5 * self.cfg.boundary_margin_m)
        {
            return *c;
        }
        if let Some(c) = candidates.iter().find(|c| keeps(c)) {
            return *c;
        }
        *candidates
            .iter()
            .max_by(|a, b| margin(a).total_cmp(&margin(b)))
            .expect("at least one candidate")
    }

    /// A new threat starts a manoeuvre ([`Self::plan_ned`]) unless one started less than
    /// `refractory_s` ago.
    pub fn on_threat(&mut self, now: f64, threat: &Threat, state: &VehicleState, around: &Surroundings) {
        let refractory = self.cfg.refractory_s.max(self.cfg.duration_s + self.cfg.brake_s);
        if self.last_start.is_some_and(|t| now - t < refractory) {
            // Pushing or braking: the vehicle lags its setpoints by a few tenths of a second,
            // so a second push (the obstacle is still in view as it passes) would add to the
            // first one's speed, and one in another direction would first have to undo it.
            // Just after: what is seen moving is the object passing, and a second push goes
            // sideways into space the camera has not seen (seeds 14, 16 and 28: into an
            // obstacle beside the vehicle).
            return;
        }
        let d = self.plan_ned(
            image_direction(&threat.centre, &threat.image_velocity),
            &threat.image_velocity,
            state,
            &around.with_seen_at(threat.centre),
        );
        self.start_ned(now, d, state);
    }

    /// Start a manoeuvre in a given NED direction (used by the depth baseline too).
    pub fn start_ned(&mut self, now: f64, direction: Vector3<f64>, state: &VehicleState) {
        let a = self.push_with_brake(&direction, &state.velocity_ned_m_s);
        self.active = Some(Manoeuvre {
            start: now,
            direction_ned: [direction.x, direction.y, direction.z],
            accel_ned: [a.x, a.y, a.z],
        });
        self.count += 1;
        self.last_start = Some(now);
        if backs_off(&direction, state) {
            self.last_backing = Some(now);
        }
    }

    /// The dodge setpoint at `now`, or None when no manoeuvre is running.
    pub fn command(&mut self, now: f64) -> Option<Setpoint> {
        let m = self.active?;
        let age = now - m.start;
        if age < self.cfg.duration_s {
            let a = Vector3::from(m.accel_ned);
            Some(Setpoint::acceleration(now, SetpointFrame::LocalNed, a, Yaw::Rate(0.0)))
        } else if age < self.cfg.duration_s + self.cfg.brake_s {
            Some(Setpoint::hover(now))
        } else {
            self.active = None;
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// At rest, facing north, far from any fence.
    fn hovering_north_in_open_space() -> (VehicleState, Geofence) {
        use nalgebra::UnitQuaternion;
        let state = VehicleState {
            t: 0.0,
            position_ned_m: Point3::new(5.0, 0.0, -1.5),
            velocity_ned_m_s: Vector3::zeros(),
            attitude: UnitQuaternion::identity(),
        };
        let fence = Geofence {
            min: Point3::new(-10.0, -10.0, -10.0),
            max: Point3::new(10.0, 10.0, 10.0),
        };
        (state, fence)
    }

    /// The default config with dodges that never back off.
    fn sideways_only() -> DodgeConfig {
        DodgeConfig {
            backward_share: 0.0,
            ..crate::config::Config::default_config().dodge
        }
    }

    #[test]
    fn dodges_across_the_motion_and_away_from_the_obstacle() {
        // Obstacle right of centre moving left: dodge vertically (across its motion).
        let d = image_direction(&Vector2::new(0.3, -0.05), &Vector2::new(-2.0, 0.0));
        assert!(d.x.abs() < 1e-9 && d.y.abs() > 0.99);
        // Above the centre, so go down (image +y).
        assert!(d.y > 0.0);
        // Obstacle moving down on the left: move right.
        let d = image_direction(&Vector2::new(-0.2, 0.0), &Vector2::new(0.0, 1.0));
        assert!(d.x > 0.99);
    }

    #[test]
    fn with_an_arrival_fall_ratio_a_dodge_goes_across_a_thrown_objects_arrival() {
        // An object seen ahead and to the left, its image motion upward (a throw's rise): the
        // side away from it is right, and backing off right runs along its path, which comes
        // from ahead-left.
        let (state, fence) = hovering_north_in_open_space();
        let seen = Vector2::new(-0.4, 0.0);
        let motion = Vector2::new(0.0, -1.0);
        let around = Surroundings::new(&fence).with_seen_at(seen);
        let ray = state.pose().rot_world_from_camera() * Vector3::new(seen.x, seen.y, 1.0);
        let w = arrival_direction(&ray, 0.7);
        // It arrives from ahead-left (north-west), toward the vehicle (south-east), falling.
        assert!(w.x < 0.0 && w.y > 0.0 && w.z > 0.0, "{w:?}");
        let cfg = crate::config::Config::default_config().dodge;
        let off = DodgePlanner::new(DodgeConfig {
            arrival_fall_ratio: 0.0,
            ..cfg.clone()
        });
        let before = off.plan_ned(image_direction(&seen, &motion), &motion, &state, &around);
        assert!(before.y > 0.5 && before.x < -0.5, "away and back: {before:?}");
        assert!(before.dot(&w) > 0.5, "mostly along the arrival: {before:?}");
        let on = DodgePlanner::new(DodgeConfig {
            arrival_fall_ratio: 0.7,
            ..cfg
        });
        let after = on.plan_ned(image_direction(&seen, &motion), &motion, &state, &around);
        // Backing off to the object's side instead: more across its arrival.
        assert!(after.y < -0.5 && after.x < -0.5, "toward its side and back: {after:?}");
        assert!(after.dot(&w) < 0.4, "more across the arrival: {after:?}");
        // Unknown where the object is seen: as without the key.
        let unseen = on.plan_ned(image_direction(&seen, &motion), &motion, &state, &Surroundings::new(&fence));
        assert!((unseen - before).norm() < 1e-9, "{unseen:?}");
    }

    #[test]
    fn with_arrival_rank_the_dodge_is_the_direction_whose_push_goes_most_across_the_arrival() {
        let cfg = DodgeConfig {
            arrival_fall_ratio: 0.7,
            ..crate::config::Config::default_config().dodge
        };
        let flip = DodgePlanner::new(cfg.clone());
        let ranked = DodgePlanner::new(DodgeConfig {
            arrival_rank: true,
            ..cfg.clone()
        });
        let (hover, fence) = hovering_north_in_open_space();
        // Flying north at 1.5 m/s as well: the brake takes part of the push.
        let cruising = VehicleState {
            velocity_ned_m_s: Vector3::new(1.5, 0.0, 0.0),
            ..hover
        };
        let motion = Vector2::new(0.0, -1.0);
        // Seen ahead-left at 27 degrees, straight ahead, and ahead-right and high.
        for (state, seen) in [(hover, -0.5), (cruising, -0.5), (cruising, 0.0), (hover, 0.4)]
            .map(|(s, x): (VehicleState, f64)| (s, Vector2::new(x, -0.1 * x.abs())))
        {
            let around = Surroundings::new(&fence).with_seen_at(seen);
            let w = arrival_direction(&(state.pose().rot_world_from_camera() * Vector3::new(seen.x, seen.y, 1.0)), 0.7);
            let across = |d: &Vector3<f64>| {
                let a = ranked.push_with_brake(d, &state.velocity_ned_m_s);
                (a - w * a.dot(&w)).norm()
            };
            let img = image_direction(&seen, &motion);
            let (r, f) = (
                ranked.plan_ned(img, &motion, &state, &around),
                flip.plan_ned(img, &motion, &state, &around),
            );
            assert!(
                across(&r) >= across(&f) - 1e-9,
                "{seen:?}: ranked {r:?} ({}) against {f:?} ({})",
                across(&r),
                across(&f)
            );
            assert!(across(&r) > 0.9 * cfg.accel_m_s2, "{seen:?}: {r:?} only {}", across(&r));
            // Unknown where the object is seen: as without either key.
            let unseen = ranked.plan_ned(img, &motion, &state, &Surroundings::new(&fence));
            let off = DodgePlanner::new(DodgeConfig {
                arrival_fall_ratio: 0.0,
                ..cfg.clone()
            });
            assert!((unseen - off.plan_ned(img, &motion, &state, &Surroundings::new(&fence))).norm() < 1e-9);
        }
        // Ahead-left and hovering: backing off to the object's side (the side rule's pick too),
        // not away from it along its path.
        let seen = Vector2::new(-0.5, 0.05);
        let r = ranked.plan_ned(
            image_direction(&seen, &motion),
            &motion,
            &hover,
            &Surroundings::new(&fence).with_seen_at(seen),
        );
        assert!(r.y < -0.3 && r.x < -0.3, "{r:?}");
        // The best side's end outside the fence margin: the next best that keeps it.
        let near_west = Geofence {
            min: Point3::new(-10.0, -0.3, -10.0),
            ..fence
        };
        let r = ranked.plan_ned(
            image_direction(&seen, &motion),
            &motion,
            &hover,
            &Surroundings::new(&near_west).with_seen_at(seen),
        );
        assert!(r.y > -0.3, "kept inside the fence: {r:?}");
    }

    #[test]
    fn keeps_out_of_image_directions_full_of_near_things() {
        let planner = DodgePlanner::new(sideways_only());
        let (state, fence) = hovering_north_in_open_space();
        let right = Vector2::new(1.0, 0.0);
        let motion = Vector2::new(0.0, 1.0);
        // Nothing known: straight to the right of the image, east for a north-facing camera.
        let d = planner.plan_ned(right, &motion, &state, &Surroundings::new(&fence));
        assert!(d.y > 0.99, "{d:?}");
        // The right of the image is full of near things: the nearest rotation that is not.
        let mut blocked = [0.0; SECTORS];
        blocked[sector_of(1.0, 0.0)] = 0.9;
        let d = planner.plan_ned(right, &motion, &state, &Surroundings::new(&fence).with_blocked(&blocked));
        assert!(d.y > 0.5 && d.y < 0.8 && d.z.abs() > 0.5, "45 degrees off: {d:?}");
        let d2 = planner.plan_ned(right, &motion, &state, &Surroundings::new(&fence).with_blocked(&[0.9; SECTORS]));
        assert!(d2.y > 0.99, "all blocked: the preferred direction after all: {d2:?}");
    }

    #[test]
    fn a_vertical_push_gives_way_to_a_sideways_one_and_none_goes_backward() {
        use nalgebra::UnitQuaternion;
        let cfg = sideways_only();
        let (mut state, fence) = hovering_north_in_open_space();
        let up = Vector2::new(0.0, -1.0);
        let motion = Vector2::new(-1.0, 0.0);
        // An autopilot as quick vertically as sideways: straight up.
        let same = DodgePlanner::new(DodgeConfig {
            vertical_accel_m_s2: cfg.accel_m_s2,
            ..cfg.clone()
        });
        let d = same.plan_ned(up, &motion, &state, &Surroundings::new(&fence));
        assert!(d.z < -0.99, "{d:?}");
        // Half as quick vertically: sideways (a quarter turn, still not toward the obstacle),
        // with the autopilot's whole push.
        let cfg = DodgeConfig {
            vertical_accel_m_s2: 0.5 * cfg.accel_m_s2,
            ..cfg
        };
        let planner = DodgePlanner::new(cfg.clone());
        let d = planner.plan_ned(up, &motion, &state, &Surroundings::new(&fence));
        assert!(d.z.abs() < 1e-9 && d.y.abs() > 0.99, "{d:?}");
        assert!((planner.push_accel(&d).norm() - cfg.accel_m_s2).abs() < 1e-9);
        assert!(planner.push_accel(&-Vector3::z()).norm() < cfg.accel_m_s2);
        // Pitched nose-up 15 degrees (braking): the camera's up leans back, the push does not.
        state.attitude = UnitQuaternion::from_euler_angles(0.0, 15f64.to_radians(), 0.0);
        let tilted_up = (state.pose().rot_world_from_camera() * Vector3::new(0.0, -1.0, 0.0)).x;
        assert!(tilted_up < -0.2, "the camera's up leans back: {tilted_up}");
        let d = same.plan_ned(up, &motion, &state, &Surroundings::new(&fence));
        assert!(d.x.abs() < 1e-9 && d.z < -0.99, "{d:?}");
    }

    #[test]
    fn a_dodge_stops_the_motion_across_it_and_never_reverses_it() {
        use crate::config::Config;
        let cfg = Config::default_config().dodge;
        let mut planner = DodgePlanner::new(cfg.clone());
        let (mut state, _) = hovering_north_in_open_space();
        // Flying north at 1 m/s, dodging east.
        state.velocity_ned_m_s = Vector3::new(1.0, 0.0, 0.0);
        planner.start_ned(0.0, Vector3::y(), &state);
        let a = planner.command(0.1).and_then(|sp| sp.accel_m_s2).expect("a push");
        // Within the limit, mostly east, and north of it exactly what stops 1 m/s within the
        // push (less than the brake share of the limit).
        assert!((a.norm() - cfg.accel_m_s2).abs() < 1e-9, "{a:?}");
        assert!((a.x + 1.0 / cfg.duration_s).abs() < 1e-9, "{a:?}");
        assert!(a.y > 0.9 * cfg.accel_m_s2 && a.z.abs() < 1e-12, "{a:?}");
        // Much faster: the brake takes only its share, and the push keeps the rest.
        state.velocity_ned_m_s = Vector3::new(10.0, 0.0, 0.0);
        planner.start_ned(1.0, Vector3::y(), &state);
        let a = planner.command(1.1).and_then(|sp| sp.accel_m_s2).expect("a push");
        assert!((a.x + cfg.brake_fraction * cfg.accel_m_s2).abs() < 1e-9, "{a:?}");
        // Motion along the dodge direction is left alone; with a brake share of 0, nothing
        // but the push.
        let mut pure = DodgePlanner::new(DodgeConfig {
            brake_fraction: 0.0,
            ..cfg.clone()
        });
        pure.start_ned(2.0, Vector3::y(), &state);
        let a = pure.command(2.1).and_then(|sp| sp.accel_m_s2).expect("a push");
        assert!((a - Vector3::y() * cfg.accel_m_s2).norm() < 1e-9, "{a:?}");
    }

    #[test]
    fn in_the_plane_of_a_hole_being_passed_the_dodge_goes_straight_back() {
        let cfg = DodgeConfig {
            frame_zone_m: 0.5,
            ..crate::config::Config::default_config().dodge
        };
        let planner = DodgePlanner::new(cfg.clone());
        let (state, fence) = hovering_north_in_open_space();
        let (right, motion) = (Vector2::new(1.0, 0.0), Vector2::new(0.0, 1.0));
        // Just before the wall's plane and just past it: back (south) the way it came.
        for f in [0.4, -0.2] {
            let d = planner.plan_ned(right, &motion, &state, &Surroundings::new(&fence).with_frame_ahead(Some(f)));
            assert!((d + Vector3::x()).norm() < 1e-9, "{f}: {d:?}");
        }
        // Farther from it, or not passing a frame: away from the obstacle, as ever.
        for f in [Some(0.8), None] {
            let d = planner.plan_ned(right, &motion, &state, &Surroundings::new(&fence).with_frame_ahead(f));
            assert!(d.y > 0.5, "{f:?}: {d:?}");
        }
        // Off: never.
        let off = DodgePlanner::new(DodgeConfig { frame_zone_m: 0.0, ..cfg });
        let d = off.plan_ned(right, &motion, &state, &Surroundings::new(&fence).with_frame_ahead(Some(0.1)));
        assert!(d.y > 0.5, "{d:?}");
    }

    #[test]
    fn a_threat_seen_while_the_manoeuvre_runs_or_just_after_does_not_push_again() {
        let cfg = sideways_only();
        let mut planner = DodgePlanner::new(cfg.clone());
        let (state, fence) = hovering_north_in_open_space();
        let threat = |t: f64, x: f64| Threat {
            t,
            centre: Vector2::new(x, 0.0),
            image_velocity: Vector2::new(0.0, 1.0),
            area_fraction: 0.01,
            bbox_px: [0, 0, 1, 1],
        };
        // Obstacle on the left: push right (east for a north-facing camera).
        planner.on_threat(0.0, &threat(0.0, -0.2), &state, &Surroundings::new(&fence));
        let first = planner.active().expect("a manoeuvre");
        assert!(first.direction_ned[1] > 0.9);
        // While braking, the obstacle passes to the right: no second push, no reversal.
        let braking = cfg.duration_s + 0.5 * cfg.brake_s;
        assert!(planner.command(braking).is_some_and(|sp| sp.accel_m_s2.is_none()), "braking");
        planner.on_threat(braking, &threat(braking, 0.2), &state, &Surroundings::new(&fence));
        assert_eq!(planner.active(), Some(first));
        assert_eq!(planner.count, 1);
        // Ended, but still within the refractory time: the same object passing, no new push.
        let ended = cfg.duration_s + cfg.brake_s + 0.01;
        assert!(ended < cfg.refractory_s);
        assert!(planner.command(ended).is_none());
        planner.on_threat(ended, &threat(ended, 0.2), &state, &Surroundings::new(&fence));
        assert_eq!(planner.count, 1);
        assert!(planner.command(ended).is_none(), "hover, not a stale push");
        // After it, a new threat starts a new manoeuvre.
        let after = cfg.refractory_s;
        planner.on_threat(after, &threat(after, 0.2), &state, &Surroundings::new(&fence));
        assert_eq!(planner.count, 2);
        assert!(planner.active().expect("a second manoeuvre").direction_ned[1] < -0.9);
    }

    #[test]
    fn a_dodge_backs_off_unless_it_just_did_or_something_is_remembered_behind() {
        use crate::config::Config;
        use crate::perception::memory::PointMemory;
        let cfg = Config::default_config().dodge;
        assert!(cfg.backward_share > 0.0);
        let mut planner = DodgePlanner::new(cfg.clone());
        let (mut state, fence) = hovering_north_in_open_space();
        let threat = |t: f64| Threat {
            t,
            centre: Vector2::new(-0.2, 0.0),
            image_velocity: Vector2::new(0.0, 1.0),
            area_fraction: 0.01,
            bbox_px: [0, 0, 1, 1],
        };
        // Obstacle on the left, moving down: right (east) and back (south), in the share asked.
        planner.on_threat(0.0, &threat(0.0), &state, &Surroundings::new(&fence));
        let d = Vector3::from(planner.active().expect("a manoeuvre").direction_ned);
        assert!(d.y > 0.5 && d.x < -0.5, "{d:?}");
        assert!((-d.x / d.y - cfg.backward_share).abs() < 1e-6, "{d:?}");
        // Once it is over, another threat soon after: sideways only.
        let soon = cfg.refractory_s + 0.01;
        assert!(soon < cfg.backward_every_s);
        planner.command(soon);
        state.t = soon;
        planner.on_threat(soon, &threat(soon), &state, &Surroundings::new(&fence));
        let d = Vector3::from(planner.active().expect("a second manoeuvre").direction_ned);
        assert!(d.y > 0.99 && d.x.abs() < 1e-6, "{d:?}");
        // Long after, but with a wall remembered just behind: sideways again.
        let later = soon + cfg.backward_every_s;
        planner.command(later);
        state.t = later;
        let mut memory = PointMemory::default();
        for y in -10..=10 {
            for z in -10..=10 {
                memory.insert(later, Point3::new(4.6, y as f64 * 0.1, -1.5 + z as f64 * 0.1));
            }
        }
        planner.on_threat(later, &threat(later), &state, &Surroundings::new(&fence).with_memory(&memory));
        let d = Vector3::from(planner.active().expect("a third manoeuvre").direction_ned);
        assert!(d.x > -1e-6 && d.y > 0.7, "{d:?}");
        // And with nothing remembered, back off again.
        let last = later + cfg.backward_every_s;
        planner.command(last);
        state.t = last;
        planner.on_threat(last, &threat(last), &state, &Surroundings::new(&fence));
        assert!(planner.active().expect("a fourth").direction_ned[0] < -0.5);
    }

    #[test]
    fn in_a_tight_spot_the_least_bad_direction_never_backs_off() {
        use crate::config::Config;
        use crate::perception::memory::PointMemory;
        let cfg = Config::default_config().dodge;
        let planner = DodgePlanner::new(cfg.clone());
        let (state, fence) = hovering_north_in_open_space();
        // In the hole of a wall just passed: its rim 0.25 m around, the wall ahead-facing half
        // of a shell. Every direction comes nearer than memory_clearance_m; backing off (away
        // from the rim's plane) least near, sideways through the rim nearest.
        let mut memory = PointMemory::default();
        let r = 0.25;
        assert!(r < cfg.memory_clearance_m);
        for i in 0..72 {
            let a = (i as f64 * 5.0).to_radians();
            for k in 0..4 {
                let x = k as f64 * 0.05;
                let rr = (r * r - x * x).max(0.0).sqrt();
                memory.insert(0.0, state.position_ned_m + Vector3::new(x, rr * a.cos(), rr * a.sin()));
            }
        }
        let back = |d: &Vector3<f64>| d.x < -1e-3;
        // Without the memory, this threat gets a backing dodge.
        let d = planner.plan_ned(Vector2::new(1.0, 0.0), &Vector2::new(0.0, 1.0), &state, &Surroundings::new(&fence));
        assert!(back(&d), "{d:?}");
        // The backing directions keep the most from the rim...
        let ahead = Vector3::x();
        let side = Vector3::y();
        let (backing, sideways) = ((side - ahead).normalize(), side);
        let clearance = |d: &Vector3<f64>| {
            let (carried, end) = planner.sweep(&state, d);
            memory.clearance(&carried, &end)
        };
        let (c_back, c_side) = (clearance(&backing), clearance(&sideways));
        assert!(c_back > c_side + 0.02 && c_back < cfg.memory_clearance_m, "{c_back} {c_side}");
        // ... but short of the clearance, the way back is no way out.
        let d = planner.plan_ned(
            Vector2::new(1.0, 0.0),
            &Vector2::new(0.0, 1.0),
            &state,
            &Surroundings::new(&fence).with_memory(&memory),
        );
        assert!(!back(&d), "{d:?}");
    }

    #[test]
    fn an_open_direction_short_of_the_fence_margin_beats_one_into_what_is_near() {
        let planner = DodgePlanner::new(crate::config::Config::default_config().dodge);
        let (state, mut fence) = hovering_north_in_open_space();
        let (east, west) = (Vector3::y(), -Vector3::y());
        // Pushing east ends inside the fence, short of its margin but by less than half.
        let end = planner.sweep(&state, &east).1;
        let m = planner.cfg.boundary_margin_m;
        fence.max.y = end.y + 0.75 * m;
        assert!(fence.margin(&end) > 0.5 * m && fence.margin(&end) < m);
        assert_eq!(planner.choose(&[east, west], &[true, false], &state, &fence), east);
        // Nearer the fence than that (the push's end is only an estimate), it does not.
        fence.max.y = end.y + 0.25 * m;
        assert_eq!(planner.choose(&[east, west], &[true, false], &state, &fence), west);
    }

    #[test]
    fn the_way_back_through_a_hole_just_passed_is_no_last_resort() {
        use crate::config::Config;
        use crate::perception::memory::PointMemory;
        let planner = DodgePlanner::new(Config::default_config().dodge);
        let (state, mut fence) = hovering_north_in_open_space();
        // Boxed in sideways and vertically: no push keeps the fence margin, and one 45 degrees
        // back, whose sideways part is the smallest, ends deepest inside.
        let p = state.position_ned_m;
        let h = 0.9;
        fence.min = Point3::new(p.x - 10.0, p.y - h, p.z - h);
        fence.max = Point3::new(p.x + 10.0, p.y + h, p.z + h);
        let (centre, motion) = (Vector2::new(-0.2, 0.0), Vector2::new(0.0, 1.0));
        let d = planner.plan_ned(image_direction(&centre, &motion), &motion, &state, &Surroundings::new(&fence));
        assert!(backs_off(&d, &state), "{d:?}");
        // Just through the hole of a wall: its rim 0.3 m around, 0.1 m behind. Every way is
        // near something, the way back through the rim too: not that one.
        let mut memory = PointMemory::default();
        for ring in 0..8 {
            let r = 0.3 + 0.1 * ring as f64;
            for i in 0..72 {
                let (s, c) = (i as f64 * 5.0).to_radians().sin_cos();
                memory.insert(0.0, p + Vector3::new(-0.1, r * c, r * s));
            }
        }
        let d = planner.plan_ned(
            image_direction(&centre, &motion),
            &motion,
            &state,
            &Surroundings::new(&fence).with_memory(&memory),
        );
        assert!(!backs_off(&d, &state), "{d:?}");
    }
}
