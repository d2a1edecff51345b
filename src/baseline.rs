//! The metric-depth reference (the paper's MorphEyes): potential-field obstacle avoidance in a
//! receding horizon toward the nearest free space, on ground-truth depth. Each frame it checks
//! candidate directions for a swept sphere of `safety_radius_m`, picks the one that is both
//! open and close to the goal direction, adds repulsion from points nearer than
//! `repulsion_distance_m`, and flies it. Moving objects are found by comparing the depth with
//! the previous frame moved by the known ego-motion; one on a collision course triggers the
//! same dodge manoeuvre MinNav uses, aimed away from the closest approach.

use crate::config::BaselineConfig;
use crate::control::dodge::DodgePlanner;
use crate::control::setpoint::{Setpoint, SetpointFrame, Yaw};
use crate::control::{Geofence, Goal, VehicleState};
use crate::sim::render::Frame;
use nalgebra::{Point3, Vector3};
use std::collections::HashMap;

/// Pixel stride when turning a depth image into points.
const STRIDE: usize = 3;

/// Short-term memory of the static points seen, one per voxel of this size: the camera sees 80
/// degrees, so what the vehicle passes or flies beside has left the image but is still there.
const VOXEL_M: f64 = 0.1;

/// A remembered voxel is cleared when the current depth at its pixel is this much farther (it
/// has been seen through: a moving object that left, or a mistaken point).
const SEE_THROUGH_M: f64 = 0.3;

/// Points lower than this are the floor (or what lies on it).
const FLOOR_POINT_MAX_ALT_M: f64 = 0.25;

#[derive(Default)]
struct PointMemory {
    voxels: HashMap<[i32; 3], (f64, Point3<f64>)>,
}

impl PointMemory {
    fn key(p: &Point3<f64>) -> [i32; 3] {
        [
            (p.x / VOXEL_M).floor() as i32,
            (p.y / VOXEL_M).floor() as i32,
            (p.z / VOXEL_M).floor() as i32,
        ]
    }

    /// Clear what the frame sees through, add its static points, forget what is older than
    /// `keep_s` or farther than `range_m` from `origin`.
    fn update(&mut self, frame: &Frame, pts: &[Point3<f64>], moving: &[bool], origin: &Point3<f64>, keep_s: f64, range_m: f64) {
        let k = &frame.intrinsics;
        let rot_inv = frame.pose.rot_world_from_camera().inverse();
        self.voxels.retain(|_, (t, p)| {
            if frame.t - *t > keep_s || (*p - origin).norm() > range_m {
                return false;
            }
            let pc = rot_inv * (*p - frame.pose.position_ned_m);
            let Some(px) = k.project(&pc) else { return true };
            if px.x < 0.0 || px.y < 0.0 || px.x >= k.width as f64 || px.y >= k.height as f64 {
                return true;
            }
            let z = frame.depth[px.y as usize * k.width + px.x as usize] as f64;
            // Nearer or equal: still there, or hidden behind something nearer.
            z <= pc.z + SEE_THROUGH_M || z.is_nan()
        });
        for (p, m) in pts.iter().zip(moving) {
            // The floor is left to the altitude band (and the geofence), not remembered.
            if !m && -p.z >= FLOOR_POINT_MAX_ALT_M && (p - origin).norm() <= range_m {
                self.voxels.insert(Self::key(p), (frame.t, *p));
            }
        }
    }

    fn points(&self) -> impl Iterator<Item = &Point3<f64>> {
        self.voxels.values().map(|(_, p)| p)
    }
}

pub struct DepthPlanner {
    cfg: BaselineConfig,
    goal: Goal,
    velocity: Vector3<f64>,
    planned_at: f64,
    prev: Option<Frame>,
    prev_moving: Option<(f64, Point3<f64>)>,
    memory: PointMemory,
}

impl DepthPlanner {
    pub fn new(cfg: BaselineConfig, goal: Goal) -> Self {
        Self {
            cfg,
            goal,
            velocity: Vector3::zeros(),
            planned_at: f64::NEG_INFINITY,
            prev: None,
            prev_moving: None,
            memory: PointMemory::default(),
        }
    }

    /// World points seen in a depth frame (strided).
    fn points(frame: &Frame) -> Vec<Point3<f64>> {
        let k = &frame.intrinsics;
        let rot = frame.pose.rot_world_from_camera();
        let mut out = Vec::new();
        for r in (STRIDE / 2..k.height).step_by(STRIDE) {
            for c in (STRIDE / 2..k.width).step_by(STRIDE) {
                let z = frame.depth[r * k.width + c] as f64;
                if !z.is_finite() {
                    continue;
                }
                let n = k.normalise(c as f64 + 0.5, r as f64 + 0.5);
                out.push(frame.pose.position_ned_m + rot * Vector3::new(n.x * z, n.y * z, z));
            }
        }
        out
    }

    /// Which points were not there in the previous frame (moved into view), and their
    /// centroid when there are enough of them.
    fn moving_points(&self, pts: &[Point3<f64>]) -> (Vec<bool>, Option<Point3<f64>>) {
        let mut mask = vec![false; pts.len()];
        let Some(prev) = self.prev.as_ref() else {
            return (mask, None);
        };
        let k = &prev.intrinsics;
        let rot_inv = prev.pose.rot_world_from_camera().inverse();
        let mut sum = Vector3::zeros();
        let mut n = 0usize;
        for (q, m) in pts.iter().zip(mask.iter_mut()) {
            let pc = rot_inv * (q - prev.pose.position_ned_m);
            let Some(px) = k.project(&pc) else { continue };
            if px.x < 0.0 || px.y < 0.0 || px.x >= k.width as f64 || px.y >= k.height as f64 {
                continue;
            }
            // Nearest previous depth around where the point was: edges of static objects move
            // by a pixel between frames, a moving object by much more.
            let (pc0, pr0) = (px.x as usize, px.y as usize);
            let mut zp = f64::INFINITY;
            for r in pr0.saturating_sub(1)..(pr0 + 2).min(k.height) {
                for c in pc0.saturating_sub(1)..(pc0 + 2).min(k.width) {
                    zp = zp.min(prev.depth[r * k.width + c] as f64);
                }
            }
            if zp > pc.z + self.cfg.motion_tolerance_m + 0.05 * pc.z {
                sum += q.coords;
                n += 1;
                *m = true;
            }
        }
        let centroid = (n >= 3).then(|| Point3::from(sum / n as f64));
        (mask, centroid)
    }

    /// Plan from a new depth frame (delivered after the perception latency).
    pub fn observe(&mut self, now: f64, frame: Frame, state: &VehicleState, dodge: &mut DodgePlanner, fence: &Geofence) {
        let pts = Self::points(&frame);
        let o = state.position_ned_m;
        // Moving obstacles.
        let (moving_mask, moving) = self.moving_points(&pts);
        self.memory
            .update(&frame, &pts, &moving_mask, &o, self.cfg.memory_s, self.cfg.horizon_m + 1.0);
        let map: Vec<Point3<f64>> = self.memory.points().copied().collect();
        tracing::trace!(t = now, points = pts.len(), remembered = map.len(), "baseline map");
        if let (Some(c), Some((t0, c0))) = (moving, self.prev_moving) {
            let dtm = frame.t - t0;
            if dtm > 1e-6 {
                let v_obj = (c - c0) / dtm;
                let r = c - o;
                let w = v_obj - state.velocity_ned_m_s;
                // Thrown objects fall: predict the relative motion ballistically and find the
                // closest approach within the reaction horizon.
                let g = Vector3::new(0.0, 0.0, crate::geometry::GRAVITY_M_S2);
                let (mut tca, mut miss) = (0.0, r);
                let mut s = 0.0;
                while s <= self.cfg.dodge_time_to_contact_s {
                    let d = r + w * s + 0.5 * g * s * s;
                    if d.norm() < miss.norm() {
                        tca = s;
                        miss = d;
                    }
                    s += 0.02;
                }
                let closing = w.dot(&r) < 0.0;
                tracing::debug!(t = now, tca, miss = miss.norm(), "baseline threat check");
                if closing && tca > 0.0 && miss.norm() < self.cfg.dodge_miss_distance_m && dodge.active().is_none() {
                    let vel_at = w + g * tca;
                    let mut dir = -miss;
                    if dir.norm() < 0.05 {
                        dir = Vector3::new(0.0, 0.0, -1.0);
                    }
                    // Only across the obstacle's motion.
                    let e1 = (dir - vel_at * (dir.dot(&vel_at) / vel_at.norm_squared().max(1e-9))).normalize();
                    let e2 = vel_at.cross(&e1).normalize();
                    let h = std::f64::consts::FRAC_1_SQRT_2;
                    let cands = [e1, (e1 + e2) * h, (e1 - e2) * h, e2, -e2, -e1];
                    // Directions whose path keeps clear of the remembered static points first.
                    let clear = |c: &Vector3<f64>| {
                        let (carried, end) = dodge.sweep(state, c);
                        let r = self.cfg.safety_radius_m + self.cfg.dodge_clearance_m;
                        map.iter()
                            .all(|q| segment_distance(q, &o, &carried) > r && segment_distance(q, &carried, &end) > r)
                    };
                    let open: Vec<bool> = cands.iter().map(clear).collect();
                    let d = dodge.choose(&cands, &open, state, fence);
                    tracing::debug!(t = now, tca, miss = miss.norm(), "baseline dodge");
                    dodge.start_ned(now, d);
                }
            }
        }
        if let Some(c) = moving {
            tracing::debug!(t = now, x = c.x, y = c.y, z = c.z, "baseline moving object");
        }
        self.prev_moving = moving.map(|c| (frame.t, c));
        // Receding horizon: best open direction near the goal direction.
        let h = self.cfg.horizon_m;
        let rs = self.cfg.safety_radius_m;
        let goal_dir = Vector3::new(self.goal.heading_rad.cos(), self.goal.heading_rad.sin(), 0.0);
        let mut best: Option<(f64, Vector3<f64>, f64)> = None;
        let c = &self.cfg;
        // What the swept sphere can meet within the horizon, relative to the vehicle.
        let reach = h.max(c.clearance_length_m) + rs;
        let near: Vec<(Vector3<f64>, f64)> = map
            .iter()
            .map(|q| q - o)
            .map(|r| (r, r.norm_squared()))
            .filter(|(_, n2)| *n2 <= reach * reach)
            .collect();
        let steps = |span: f64| (span / c.search_step_deg).floor() as i32;
        let (ny, np) = (steps(c.search_yaw_deg), steps(c.search_pitch_deg));
        for iy in -ny..=ny {
            for ip in -np..=np {
                let yaw = (iy as f64 * c.search_step_deg).to_radians();
                let pitch = (ip as f64 * c.search_step_deg).to_radians();
                let hd = nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), self.goal.heading_rad + yaw) * Vector3::x();
                let d = Vector3::new(hd.x * pitch.cos(), hd.y * pitch.cos(), -pitch.sin());
                let mut free = h;
                let mut clearance = c.clearance_cap_m;
                for (rel, n2) in &near {
                    let s = rel.dot(&d);
                    if s <= 0.0 || (s - rs > free && s > c.clearance_length_m) {
                        continue;
                    }
                    let perp2 = (n2 - s * s).max(0.0);
                    if s <= c.clearance_length_m {
                        clearance = clearance.min(perp2.sqrt());
                    }
                    if perp2 < rs * rs {
                        free = free.min((s - (rs * rs - perp2).sqrt()).max(0.0));
                    }
                }
                // Stay in the altitude band the corridor leaves.
                let end_alt = -(o.z + d.z * free.min(1.5));
                let alt_pen = if !(0.6..=fence_height(fence) - 0.6).contains(&end_alt) {
                    0.5
                } else {
                    0.0
                };
                let ang = d.dot(&goal_dir).clamp(-1.0, 1.0).acos();
                let score = free / h + c.clearance_weight * clearance / c.clearance_cap_m - c.heading_cost_per_rad * ang - alt_pen;
                if best.is_none_or(|b| score > b.0) {
                    best = Some((score, d, free));
                }
            }
        }
        let (_, d, free) = best.expect("candidates");
        let speed = self.cfg.cruise_speed_m_s * ((free - 0.2) / 1.0).clamp(0.15, 1.0);
        let mut v = d * speed;
        // Potential-field repulsion from the nearest point in view, if it is close. (Not from
        // remembered points: in a narrow gap the edge beside the vehicle would push it into the
        // other; the swept-sphere search above keeps it between them.)
        let d0 = self.cfg.repulsion_distance_m;
        if let Some(q) = pts
            .iter()
            .min_by(|a, b| (*a - o).norm_squared().total_cmp(&(*b - o).norm_squared()))
        {
            let rel = o - q;
            let dist = rel.norm();
            if dist < d0 && dist > 1e-3 {
                v += rel / dist * self.cfg.repulsion_gain_m2_s * (1.0 / dist - 1.0 / d0) / (dist * dist);
            }
        }
        let n = v.norm();
        if n > self.cfg.cruise_speed_m_s * 1.5 {
            v *= self.cfg.cruise_speed_m_s * 1.5 / n;
        }
        self.velocity = v;
        self.planned_at = now;
        self.prev = Some(frame);
    }

    /// The current setpoint: the planned velocity, facing the goal; hover if the plan is old.
    pub fn command(&mut self, now: f64, state: &VehicleState) -> Setpoint {
        if self.goal.reached(&state.position_ned_m) || now - self.planned_at > 0.5 {
            return Setpoint::hover(now);
        }
        Setpoint::velocity(now, SetpointFrame::LocalNed, self.velocity, Yaw::Angle(self.goal.heading_rad))
    }
}

/// Distance from `q` to the segment from `a` to `b`.
fn segment_distance(q: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
    let ab = b - a;
    let t = ((q - a).dot(&ab) / ab.norm_squared().max(1e-12)).clamp(0.0, 1.0);
    (q - (a + ab * t)).norm()
}

fn fence_height(f: &Geofence) -> f64 {
    -f.min.z
}
