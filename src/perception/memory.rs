//! A short memory of near static points, in local NED, one per 10 cm voxel.
//!
//! A forward camera with an 80 degree field of view loses what the vehicle flies beside: a tree
//! 0.35 m to the side leaves the image while it is still 0.4 m ahead. MinNav remembers the near
//! points its exploratory moves gave depth to ([`super::parallax`]) for a few seconds, and keeps
//! its sideways moves and dodges clear of them; the depth baseline remembers its depth frames'
//! points the same way. Pure: points and times in, distances out.
//!
//! Estimated flow makes phantom near points: a flow error reads as parallax. Many land in a
//! different voxel each frame, where a real surface lands in the same ones frame after frame,
//! so a voxel can be required to be seen on several frames within a short window before it
//! counts ([`PointMemory::confirming`]). The flow network's errors repeat from frame to frame,
//! and so do some of its phantoms (models/MODEL_CARD.md).

use nalgebra::{Point3, Vector3};
use std::collections::HashMap;

/// Voxel edge: one remembered point per cube.
pub const VOXEL_M: f64 = 0.1;

#[derive(Clone, Debug)]
pub struct PointMemory {
    voxels: HashMap<[i32; 3], Voxel>,
    /// A voxel counts once seen on this many frames ...
    confirm_frames: usize,
    /// ... within this many seconds.
    confirm_window_s: f64,
}

/// The newest point of a voxel, when it was seen, and whether it counts yet.
#[derive(Clone, Debug)]
struct Voxel {
    t: f64,
    p: Point3<f64>,
    /// Times of the distinct frames it was seen on, newest last, at most `confirm_frames`.
    seen: Vec<f64>,
    confirmed: bool,
}

impl Default for PointMemory {
    /// Every point counts as soon as it is seen.
    fn default() -> Self {
        Self::confirming(1, 0.0)
    }
}

impl PointMemory {
    /// A memory in which a voxel counts once points fell in it on `frames` distinct frames
    /// (times) no more than `window_s` apart, first to last; from then on until forgotten. One
    /// frame (or 0): every point counts at once.
    pub fn confirming(frames: usize, window_s: f64) -> Self {
        Self {
            voxels: HashMap::new(),
            confirm_frames: frames.max(1),
            confirm_window_s: window_s,
        }
    }

    fn key(p: &Point3<f64>) -> [i32; 3] {
        [
            (p.x / VOXEL_M).floor() as i32,
            (p.y / VOXEL_M).floor() as i32,
            (p.z / VOXEL_M).floor() as i32,
        ]
    }

    /// Remember `p`, seen at `t` (the newest point of a voxel replaces the older one). Points
    /// of one frame share its `t`: several in a voxel count as one sighting.
    pub fn insert(&mut self, t: f64, p: Point3<f64>) {
        let (n, window) = (self.confirm_frames, self.confirm_window_s);
        let v = self.voxels.entry(Self::key(&p)).or_insert_with(|| Voxel {
            t,
            p,
            seen: Vec::with_capacity(n),
            confirmed: false,
        });
        (v.t, v.p) = (t, p);
        if v.confirmed {
            return;
        }
        if v.seen.last() != Some(&t) {
            if v.seen.len() == n {
                v.seen.remove(0);
            }
            v.seen.push(t);
        }
        v.confirmed = v.seen.len() == n && v.seen[n - 1] - v.seen[0] <= window;
    }

    /// Keep only the points for which `keep(t_seen, point)` holds (unconfirmed ones too).
    pub fn retain(&mut self, mut keep: impl FnMut(f64, &Point3<f64>) -> bool) {
        self.voxels.retain(|_, v| keep(v.t, &v.p));
    }

    /// Forget what was seen before `now - keep_s` or lies farther than `range_m` from `origin`.
    pub fn forget(&mut self, now: f64, keep_s: f64, origin: &Point3<f64>, range_m: f64) {
        self.retain(|t, p| now - t <= keep_s && (p - origin).norm() <= range_m);
    }

    /// Points that count (confirmed).
    pub fn len(&self) -> usize {
        self.points().count()
    }

    pub fn is_empty(&self) -> bool {
        self.points().next().is_none()
    }

    /// The points that count: one per confirmed voxel.
    pub fn points(&self) -> impl Iterator<Item = &Point3<f64>> {
        self.voxels.values().filter(|v| v.confirmed).map(|v| &v.p)
    }

    /// Distance from the segment `a`-`b` to the nearest remembered point (infinite when none).
    pub fn clearance(&self, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
        self.points().map(|q| segment_distance(q, a, b)).fold(f64::INFINITY, f64::min)
    }

    /// How much of the move `offset` from `a` (0-1) can be flown before it comes nearer than
    /// `radius_m` to a remembered point. Starting nearer than that already (beside a wall), the
    /// move may go on as long as it does not come nearer than it started.
    pub fn reach(&self, a: &Point3<f64>, offset: &Vector3<f64>, radius_m: f64) -> f64 {
        if self.is_empty() || offset.norm() < 1e-9 {
            return 1.0;
        }
        let near = |p: &Point3<f64>| self.points().map(|q| (q - p).norm()).fold(f64::INFINITY, f64::min);
        let need = radius_m.min(near(a) - 1e-3);
        // Steps of at most 2 cm: a point cannot slip between two samples.
        let n = ((offset.norm() / 0.02).ceil() as usize).max(1);
        for i in 1..=n {
            let s = i as f64 / n as f64;
            if near(&(a + offset * s)) < need {
                return (i - 1) as f64 / n as f64;
            }
        }
        1.0
    }
}

/// Distance from `q` to the segment from `a` to `b`.
fn segment_distance(q: &Point3<f64>, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
    let ab = b - a;
    let t = ((q - a).dot(&ab) / ab.norm_squared().max(1e-12)).clamp(0.0, 1.0);
    (q - (a + ab * t)).norm()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A vertical post of points at (1, 0.5), from the floor to 2 m up.
    fn post() -> PointMemory {
        let mut m = PointMemory::default();
        for i in 0..20 {
            m.insert(0.0, Point3::new(1.0, 0.5, -0.1 * i as f64));
        }
        m
    }

    #[test]
    fn a_move_stops_short_of_a_remembered_post_and_a_move_away_is_free() {
        let m = post();
        let a = Point3::new(1.0, 0.0, -1.0);
        // Toward the post (0.5 m away), keeping 0.3: at most 0.2 m of the 0.4 m move.
        let s = m.reach(&a, &Vector3::new(0.0, 0.4, 0.0), 0.3);
        assert!((0.4 * s - 0.2).abs() <= 0.021, "reach {s}");
        // Away from it, or past it along x at a safe distance: all of it.
        assert_eq!(m.reach(&a, &Vector3::new(0.0, -0.4, 0.0), 0.3), 1.0);
        assert_eq!(m.reach(&a, &Vector3::new(1.0, 0.0, 0.0), 0.3), 1.0);
        // Already 0.2 m from it: sliding along keeps going, closing in does not.
        let beside = Point3::new(1.0, 0.3, -1.0);
        assert_eq!(m.reach(&beside, &Vector3::new(-0.4, 0.0, 0.0), 0.3), 1.0);
        assert_eq!(m.reach(&beside, &Vector3::new(0.0, 0.1, 0.0), 0.3), 0.0);
        assert!((m.clearance(&a, &beside) - 0.2).abs() < 1e-9);
    }

    #[test]
    fn a_voxel_counts_once_seen_on_enough_frames_within_the_window() {
        let p = Point3::new(1.0, 0.5, -1.0);
        let mut m = PointMemory::confirming(3, 0.2);
        // Three points of one frame are one sighting.
        for d in [0.0, 0.01, 0.02] {
            m.insert(1.0, p + Vector3::new(d, 0.0, 0.0));
        }
        assert!(m.is_empty());
        m.insert(1.05, p);
        assert!(m.is_empty(), "two frames of three");
        // The third sighting too late: the first two are out of the window.
        m.insert(1.3, p);
        assert!(m.is_empty(), "1.0 to 1.3 s is over 0.2 s");
        m.insert(1.35, p);
        m.insert(1.4, p);
        assert_eq!(m.len(), 1, "1.3, 1.35 and 1.4 s");
        assert_eq!(m.reach(&Point3::new(1.0, 0.0, -1.0), &Vector3::new(0.0, 0.4, 0.0), 0.3), 0.5);
        // A voxel seen once beside it does not count; confirmed ones stay until forgotten.
        m.insert(1.4, Point3::new(1.0, -0.5, -1.0));
        assert_eq!(m.len(), 1);
        m.forget(3.0, 2.0, &p, 10.0);
        assert_eq!(m.len(), 1, "last seen 1.4 s, kept 2 s");
        m.forget(3.5, 2.0, &p, 10.0);
        assert!(m.is_empty());
        // One frame (the default) counts every point at once.
        let mut one = PointMemory::confirming(1, 0.0);
        one.insert(0.0, p);
        assert_eq!(one.len(), 1);
        assert_eq!(PointMemory::default().confirm_frames, 1);
    }

    #[test]
    fn old_and_far_points_are_forgotten() {
        let mut m = post();
        m.insert(5.0, Point3::new(4.0, 0.0, -1.0));
        m.forget(5.0, 2.0, &Point3::new(4.0, 0.0, -1.0), 10.0);
        assert_eq!(m.len(), 1);
        m.forget(5.0, 2.0, &Point3::new(0.0, 0.0, -1.0), 3.0);
        assert!(m.is_empty());
    }
}
