//! The metric-depth reference (the paper's MorphEyes): potential-field obstacle avoidance in a
//! receding horizon toward the nearest free space, on ground-truth depth.
//!
//! Each frame adds the static points it sees to a short-term map. The map is projected onto
//! the plane across the goal direction as a *tunnel map*: for each cell, how far along the goal
//! direction a sphere of `safety_radius_m` centred there flies before it meets a point. The
//! planner slides sideways (and up or down) toward the nearest open tunnel, one free for the
//! horizon, preferring its middle, and flies forward as far as its own tunnel is free; a
//! repulsion from the nearest point in view is added. Moving objects are found by comparing
//! the depth with the previous frame moved by the known ego-motion; one on a collision course
//! triggers the same dodge manoeuvre MinNav uses, aimed away from the closest approach and
//! across the object's motion, in the direction that keeps clearest of the map.

use crate::config::BaselineConfig;
use crate::control::dodge::DodgePlanner;
use crate::control::setpoint::{Setpoint, SetpointFrame, Yaw};
use crate::control::{Geofence, Goal, VehicleState};
use crate::perception::memory::PointMemory;
use crate::sim::render::Frame;
use nalgebra::{Point3, Vector3};

/// Pixel stride when turning a depth image into points for the map.
const STRIDE: usize = 3;

/// ... and for finding moving objects: every pixel, since a ball a few metres away covers only
/// a few strided samples in the 160 x 120 perception image.
const MOTION_STRIDE: usize = 1;

/// A remembered point is cleared when the current depth at its pixel is this much farther (it
/// has been seen through: a moving object that left, or a mistaken point).
const SEE_THROUGH_M: f64 = 0.3;

/// Points lower than this are the floor (or what lies on it).
const FLOOR_POINT_MAX_ALT_M: f64 = 0.25;

/// The short-term memory of static points (the camera sees 80 degrees, so what the vehicle
/// passes or flies beside has left the image but is still there): clear what the frame sees
/// through, add its static points, forget what is older than `keep_s` or farther than
/// `range_m` from `origin`.
fn update_memory(
    memory: &mut PointMemory,
    frame: &Frame,
    pts: &[Point3<f64>],
    moving: &[bool],
    origin: &Point3<f64>,
    keep_s: f64,
    range_m: f64,
) {
    let k = &frame.intrinsics;
    let rot_inv = frame.pose.rot_world_from_camera().inverse();
    memory.retain(|t, p| {
        if frame.t - t > keep_s || (p - origin).norm() > range_m {
            return false;
        }
        let pc = rot_inv * (p - frame.pose.position_ned_m);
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
            memory.insert(frame.t, *p);
        }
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

    /// World points seen in a depth frame, every `stride`-th pixel in both directions.
    fn points(frame: &Frame, stride: usize) -> Vec<Point3<f64>> {
        let k = &frame.intrinsics;
        let rot = frame.pose.rot_world_from_camera();
        let mut out = Vec::new();
        for r in (stride / 2..k.height).step_by(stride) {
            for c in (stride / 2..k.width).step_by(stride) {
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
        tracing::trace!(t = prev.t, n, "baseline moving points");
        let centroid = (n >= 3).then(|| Point3::from(sum / n as f64));
        (mask, centroid)
    }

    /// Plan from a new depth frame (delivered after the perception latency).
    pub fn observe(&mut self, now: f64, frame: Frame, state: &VehicleState, dodge: &mut DodgePlanner, fence: &Geofence) {
        let pts = Self::points(&frame, STRIDE);
        let o = state.position_ned_m;
        // Moving obstacles: found on every pixel, kept out of the map on the strided ones.
        let (_, moving) = self.moving_points(&Self::points(&frame, MOTION_STRIDE));
        let (moving_mask, _) = self.moving_points(&pts);
        update_memory(
            &mut self.memory,
            &frame,
            &pts,
            &moving_mask,
            &o,
            self.cfg.memory_s,
            self.cfg.horizon_m + 1.0,
        );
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
                    // Twelve directions around the motion, nearest to straight away first.
                    let cands: Vec<Vector3<f64>> = [0.0, 30.0, -30.0, 60.0, -60.0, 90.0, -90.0, 120.0, -120.0, 150.0, -150.0, 180.0]
                        .iter()
                        .map(|a: &f64| {
                            let (s, c) = a.to_radians().sin_cos();
                            e1 * c + e2 * s
                        })
                        .collect();
                    // Directions whose push keeps clear of the remembered static points first.
                    let r = self.cfg.safety_radius_m + self.cfg.dodge_clearance_m;
                    let open = dodge.clear_of(&cands, state, &self.memory, r);
                    let d = dodge.choose(&cands, &open, state, fence);
                    tracing::debug!(t = now, tca, miss = miss.norm(), ?open, ?d, "baseline dodge");
                    dodge.start_ned(now, d, state);
                }
            }
        }
        if let Some(c) = moving {
            tracing::debug!(t = now, x = c.x, y = c.y, z = c.z, "baseline moving object");
        }
        self.prev_moving = moving.map(|c| (frame.t, c));
        // Receding horizon: the nearest open tunnel along the goal direction.
        let c = &self.cfg;
        let goal_dir = Vector3::new(self.goal.heading_rad.cos(), self.goal.heading_rad.sin(), 0.0);
        let across = Vector3::new(-goal_dir.y, goal_dir.x, 0.0);
        let down = Vector3::z();
        // Inside the altitude band (this far from floor and ceiling) and this far from the
        // geofence's sides.
        let in_band = |p: &Point3<f64>, alt_margin: f64, side: f64| {
            let alt = -p.z;
            alt >= alt_margin && alt <= fence_height(fence) - alt_margin && side_margin(fence, p) >= side
        };
        let tunnels = TunnelMap::build(
            map.iter().map(|q| {
                let r = q - o;
                (r.dot(&goal_dir), r.dot(&across), r.z)
            }),
            c.safety_radius_m,
            c.horizon_m,
            c.tunnel_cell_m,
            c.lateral_range_m,
            |u, v| in_band(&(o + across * u + down * v), c.min_altitude_m, c.fence_margin_m),
            |u, v| {
                // As far out of the band as the vehicle is, no farther.
                let alt = -o.z;
                in_band(
                    &(o + across * u + down * v),
                    c.min_altitude_m.min(alt).min(fence_height(fence) - alt),
                    c.fence_margin_m.min(side_margin(fence, &o)),
                )
            },
        );
        let remaining = self.goal.distance_m - self.goal.progress_m(&o);
        let need = c.horizon_m.min(remaining.max(c.stop_distance_m + c.slow_distance_m));
        // The way sideways keeps clear of what is nearer than `lateral_free_m` ahead (not in
        // front of a tree the vehicle is passing), unless the vehicle itself is that close to
        // something (sliding along a wall to its hole).
        let own = tunnels.own_free_m;
        let way_free = c.lateral_free_m.min((own - 0.05).max(0.15));
        let plan = tunnels.choose(need, way_free, c.clearance_weight, c.clearance_cap_m);
        tracing::trace!(
            t = now,
            u = plan.offset.0,
            v = plan.offset.1,
            own_free = plan.own_free_m,
            "baseline tunnel"
        );
        let forward = c.cruise_speed_m_s * ((plan.own_free_m - c.stop_distance_m) / c.slow_distance_m).clamp(-0.5, 1.0);
        let mut lateral = (across * plan.offset.0 + down * plan.offset.1) * c.lateral_gain_per_s;
        if lateral.norm() > c.lateral_speed_m_s {
            lateral *= c.lateral_speed_m_s / lateral.norm();
        }
        let mut v = goal_dir * forward + lateral;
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
        let top = self.cfg.cruise_speed_m_s.max(self.cfg.lateral_speed_m_s) * 1.5;
        if n > top {
            v *= top / n;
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

/// The plane across the goal direction, in square cells centred on the vehicle: for each cell,
/// how far ahead along the goal direction a sphere of the safety radius centred there flies
/// before it meets a point. A cell free for the horizon is an open tunnel.
struct TunnelMap {
    cell: f64,
    /// Cells from the centre to an edge; the grid is (2n+1) x (2n+1), index `j * side + i`
    /// for the cell `u = (i - n) cell` across and `v = (j - n) cell` down.
    n: usize,
    free: Vec<f64>,
    /// The same, where the way sideways may pass: the band relaxed to the vehicle's own place.
    way_free: Vec<f64>,
    /// How far the vehicle's own tunnel is free of obstacles.
    own_free_m: f64,
}

/// A chosen tunnel: its offset (across, down) from the vehicle, and how far the vehicle's own
/// tunnel is free.
struct TunnelPlan {
    offset: (f64, f64),
    own_free_m: f64,
}

impl TunnelMap {
    /// From points given as (along, across, down) relative to the vehicle; `allowed(u, v)`
    /// closes cells outside the altitude band or the geofence, `passable(u, v)` those the way
    /// sideways may not cross.
    fn build(
        points: impl Iterator<Item = (f64, f64, f64)>,
        radius: f64,
        horizon: f64,
        cell: f64,
        range: f64,
        allowed: impl Fn(f64, f64) -> bool,
        passable: impl Fn(f64, f64) -> bool,
    ) -> Self {
        let n = (range / cell).ceil() as usize;
        let side = 2 * n + 1;
        let at = |k: usize| (k as f64 - n as f64) * cell;
        let mut free = vec![horizon; side * side];
        let reach = (radius / cell).ceil() as i64;
        for (s, u, v) in points {
            if s < -radius || s > horizon + radius {
                continue;
            }
            let (ci, cj) = ((u / cell).round() as i64 + n as i64, (v / cell).round() as i64 + n as i64);
            for j in (cj - reach).max(0)..=(cj + reach).min(side as i64 - 1) {
                for i in (ci - reach).max(0)..=(ci + reach).min(side as i64 - 1) {
                    let (du, dv) = (at(i as usize) - u, at(j as usize) - v);
                    let d2 = du * du + dv * dv;
                    if d2 < radius * radius {
                        let along = (s - (radius * radius - d2).sqrt()).max(0.0);
                        let f = &mut free[j as usize * side + i as usize];
                        *f = f.min(along);
                    }
                }
            }
        }
        // What blocks the vehicle's own tunnel is an obstacle, not the altitude band: below
        // the band it climbs back while it flies on. The way sideways may leave the band (and
        // the geofence's margin) only as far as the vehicle is out of it.
        let own_free_m = free[n * side + n];
        let mut way_free = free.clone();
        for j in 0..side {
            for i in 0..side {
                if !allowed(at(i), at(j)) {
                    free[j * side + i] = 0.0;
                }
                if !passable(at(i), at(j)) {
                    way_free[j * side + i] = 0.0;
                }
            }
        }
        Self {
            cell,
            n,
            free,
            way_free,
            own_free_m,
        }
    }

    /// The open tunnel (free at least `need`) nearest by a way sideways through cells free at
    /// least `way_free`, less `clearance_weight` times its clearance (capped at `cap`). With
    /// none in reach, the reachable tunnel that is free farthest.
    fn choose(&self, need: f64, way_free: f64, clearance_weight: f64, cap: f64) -> TunnelPlan {
        use std::cmp::Reverse;
        use std::collections::BinaryHeap;
        let side = 2 * self.n + 1;
        let centre = self.n * side + self.n;
        let open: Vec<bool> = self.free.iter().map(|f| *f >= need - 1e-9).collect();
        // Clearance: distance to the nearest closed cell (two-pass chamfer, in cells).
        let big = f64::INFINITY;
        let mut clear: Vec<f64> = open.iter().map(|o| if *o { big } else { 0.0 }).collect();
        let d1 = 1.0;
        let d2 = std::f64::consts::SQRT_2;
        for j in 0..side {
            for i in 0..side {
                let k = j * side + i;
                let mut m = clear[k];
                if i > 0 {
                    m = m.min(clear[k - 1] + d1);
                }
                if j > 0 {
                    m = m.min(clear[k - side] + d1);
                    if i > 0 {
                        m = m.min(clear[k - side - 1] + d2);
                    }
                    if i + 1 < side {
                        m = m.min(clear[k - side + 1] + d2);
                    }
                }
                clear[k] = m;
            }
        }
        for j in (0..side).rev() {
            for i in (0..side).rev() {
                let k = j * side + i;
                let mut m = clear[k];
                if i + 1 < side {
                    m = m.min(clear[k + 1] + d1);
                }
                if j + 1 < side {
                    m = m.min(clear[k + side] + d1);
                    if i + 1 < side {
                        m = m.min(clear[k + side + 1] + d2);
                    }
                    if i > 0 {
                        m = m.min(clear[k + side - 1] + d2);
                    }
                }
                clear[k] = m;
            }
        }
        // The way sideways: Dijkstra over passable cells (in metres).
        let mut dist = vec![big; side * side];
        let mut heap = BinaryHeap::new();
        dist[centre] = 0.0;
        heap.push((Reverse(0u64), centre));
        let key = |d: f64| (d * 1e6) as u64;
        while let Some((Reverse(dk), k)) = heap.pop() {
            if dk > key(dist[k]) {
                continue;
            }
            let (i, j) = ((k % side) as i64, (k / side) as i64);
            for (di, dj) in [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (1, -1), (-1, 1), (1, 1)] {
                let (ni, nj) = (i + di, j + dj);
                if ni < 0 || nj < 0 || ni >= side as i64 || nj >= side as i64 {
                    continue;
                }
                let nk = nj as usize * side + ni as usize;
                if self.way_free[nk] < way_free {
                    continue;
                }
                let step = if di != 0 && dj != 0 { d2 } else { d1 } * self.cell;
                let nd = dist[k] + step;
                if nd < dist[nk] {
                    dist[nk] = nd;
                    heap.push((Reverse(key(nd)), nk));
                }
            }
        }
        let best_open = (0..side * side)
            .filter(|k| open[*k] && dist[*k].is_finite())
            .map(|k| (dist[k] - clearance_weight * (clear[k] * self.cell).min(cap), k))
            .min_by(|a, b| a.0.total_cmp(&b.0));
        let k = best_open.map(|(_, k)| k).unwrap_or_else(|| {
            (0..side * side)
                .filter(|k| dist[*k].is_finite())
                .max_by(|a, b| self.free[*a].total_cmp(&self.free[*b]).then(dist[*b].total_cmp(&dist[*a])))
                .unwrap_or(centre)
        });
        let at = |c: usize| (c as f64 - self.n as f64) * self.cell;
        TunnelPlan {
            offset: (at(k % side), at(k / side)),
            own_free_m: self.own_free_m,
        }
    }
}

/// Distance from `p` to the nearest side face of the geofence (not floor or ceiling).
fn side_margin(f: &Geofence, p: &Point3<f64>) -> f64 {
    (0..2).map(|i| (p[i] - f.min[i]).min(f.max[i] - p[i])).fold(f64::INFINITY, f64::min)
}

fn fence_height(f: &Geofence) -> f64 {
    -f.min.z
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points of a wall 0.6 m ahead, 4 m wide and 3 m high (relative to the vehicle, which
    /// flies 1.5 m up), every 2 cm, with a round hole of `hole_r` centred `hole` (across, down)
    /// from the vehicle.
    fn wall(hole: (f64, f64), hole_r: f64) -> Vec<(f64, f64, f64)> {
        let mut pts = Vec::new();
        for i in -100..=100 {
            for j in -75..=75 {
                let (u, v) = (i as f64 * 0.02, j as f64 * 0.02);
                if (u - hole.0).hypot(v - hole.1) > hole_r {
                    pts.push((0.6, u, v));
                }
            }
        }
        pts
    }

    fn map(points: Vec<(f64, f64, f64)>, allowed: impl Fn(f64, f64) -> bool + Copy) -> TunnelMap {
        TunnelMap::build(points.into_iter(), 0.2, 3.0, 0.05, 2.5, allowed, allowed)
    }

    #[test]
    fn the_nearest_open_tunnel_is_through_the_hole_and_near_its_middle() {
        // The wall fills the space the vehicle may use.
        let inside = |u: f64, v: f64| u.abs() <= 1.9 && v.abs() <= 1.4;
        let m = map(wall((0.9, -0.3), 0.27), inside);
        let plan = m.choose(3.0, 0.3, 2.0, 0.15);
        // Blocked 0.6 m ahead, less the safety radius.
        assert!((plan.own_free_m - 0.4).abs() < 1e-9, "{}", plan.own_free_m);
        // Only 0.07 m of the hole's 0.27 m radius leaves room for the 0.2 m sphere.
        let (u, v) = plan.offset;
        assert!((u - 0.9).hypot(v + 0.3) <= 0.07 + 1e-9, "({u}, {v})");
        // With the hole too small for the sphere, no tunnel through the wall is open: the
        // one chosen is the freest in reach, which the wall blocks for every cell.
        let m = map(wall((0.9, -0.3), 0.15), inside);
        let plan = m.choose(3.0, 0.3, 2.0, 0.15);
        let (u, v) = plan.offset;
        let k = ((v / 0.05).round() as i64 + 50) as usize * 101 + ((u / 0.05).round() as i64 + 50) as usize;
        assert!(m.free[k] < 3.0, "an open cell through a hole too small: ({u}, {v})");
    }

    #[test]
    fn below_the_altitude_band_the_vehicle_climbs_and_flies_on() {
        // Nothing in the way; every cell less than 0.3 m above the vehicle is below the band.
        let m = TunnelMap::build(std::iter::empty(), 0.2, 3.0, 0.05, 2.5, |_, v| v <= -0.3, |_, _| true);
        let plan = m.choose(3.0, 0.3, 2.0, 0.15);
        // Its own tunnel is free (the band is not an obstacle to stop for) ...
        assert_eq!(plan.own_free_m, 3.0);
        // ... and it rises into the band, through the closed cells between.
        let (u, v) = plan.offset;
        assert!(u.abs() < 1e-9 && (-0.5..=-0.3).contains(&v), "({u}, {v})");
    }
}
