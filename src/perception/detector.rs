//! Dynamic-obstacle detector (paper Sec. III-B): a moving obstacle makes flow that is both
//! large and uncertain (it occludes as it moves). A blob of such pixels that persists for
//! `consecutive_frames` frames running raises a threat.
//!
//! "Large" is measured on the part of the flow that no static point can make: the gyro's
//! rotational flow is removed, and so is the component along the epipolar direction that the
//! camera's own translation (from telemetry) gives every static point (paper Eq. 1: static
//! translational flow at x is parallel to (x Vz - Vx, y Vz - Vy), of either length). A near
//! static obstacle then does not look like a moving one, however fast the vehicle flies.

use super::{Derotator, EgoMotion};
use crate::config::DetectorConfig;
use crate::flow::FlowField;
use crate::geometry::Intrinsics;
use nalgebra::Vector2;

/// A moving obstacle, in the image.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Threat {
    pub t: f64,
    /// Blob centroid, normalised image coordinates.
    pub centre: Vector2<f64>,
    /// Blob mean image motion not explained by the static scene, normalised units per second.
    pub image_velocity: Vector2<f64>,
    pub area_fraction: f64,
    /// Bounding box in pixels (c0, r0, c1, r1).
    pub bbox_px: [usize; 4],
}

/// Candidate found in one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Candidate {
    pub centre: Vector2<f64>,
    pub image_velocity: Vector2<f64>,
    pub area_fraction: f64,
    pub bbox_px: [usize; 4],
}

/// Find the largest blob of high-flow, high-uncertainty pixels in one flow field.
/// The flow at pixel `i` that the static scene cannot explain, pixels: gyro rotation removed,
/// then the component along the static epipolar direction.
pub fn independent_flow(flow: &FlowField, k: &Intrinsics, ego: &EgoMotion, i: usize) -> [f64; 2] {
    independent_at(flow, k, &ego.velocity_cam_m_s, &ego.derotator(k, flow.dt_s), i)
}

/// [`independent_flow`] with the interval's rotation computed once ([`EgoMotion::derotator`]).
#[inline]
fn independent_at(flow: &FlowField, k: &Intrinsics, vc: &nalgebra::Vector3<f64>, rot: &Derotator, i: usize) -> [f64; 2] {
    let w = flow.width;
    let (c, r) = ((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
    let [u, v] = rot.apply(c, r, flow.u[i] as f64, flow.v[i] as f64);
    let n = k.normalise(c, r);
    let (ex, ey) = (n.x * vc.z - vc.x, n.y * vc.z - vc.y);
    let el2 = ex * ex + ey * ey;
    if el2 < 1e-6 {
        return [u, v];
    }
    let along = (u * ex + v * ey) / el2;
    [u - along * ex, v - along * ey]
}

pub fn candidate(flow: &FlowField, k: &Intrinsics, ego: &EgoMotion, cfg: &DetectorConfig) -> Option<Candidate> {
    let (w, h) = (flow.width, flow.height);
    let thresh_px = cfg.min_flow_rad_s * k.fx * flow.dt_s;
    let border = (cfg.ignore_border_fraction * w as f64).round() as usize;
    let rot = ego.derotator(k, flow.dt_s);
    let indep: Vec<[f64; 2]> = (0..w * h)
        .map(|i| independent_at(flow, k, &ego.velocity_cam_m_s, &rot, i))
        .collect();
    let thresh2 = thresh_px * thresh_px;
    let hot: Vec<bool> = (0..w * h)
        .map(|i| {
            let (c, r) = (i % w, i / w);
            let inside = c >= border && r >= border && c + border < w && r + border < h;
            let [a, b] = indep[i];
            inside && a * a + b * b > thresh2 && flow.sigma(i) > cfg.min_sigma_px as f32
        })
        .collect();
    // Connected components (8-neighbour flood fill) on the hot mask.
    let mut seen = vec![false; w * h];
    let mut best: Option<(usize, f64, f64, f64, f64, [usize; 4])> = None;
    let mut stack = Vec::new();
    for start in 0..w * h {
        if !hot[start] || seen[start] {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        let (mut n, mut sx, mut sy, mut su, mut sv) = (0usize, 0.0, 0.0, 0.0, 0.0);
        let mut bb = [usize::MAX, usize::MAX, 0, 0];
        while let Some(i) = stack.pop() {
            let (c, r) = (i % w, i / w);
            n += 1;
            sx += c as f64 + 0.5;
            sy += r as f64 + 0.5;
            su += indep[i][0];
            sv += indep[i][1];
            bb = [bb[0].min(c), bb[1].min(r), bb[2].max(c + 1), bb[3].max(r + 1)];
            let mut push = |j: usize| {
                if hot[j] && !seen[j] {
                    seen[j] = true;
                    stack.push(j);
                }
            };
            // 8-neighbours: the uncertain rim of a small moving object is a thin ring.
            for dr in -1i64..=1 {
                for dc in -1i64..=1 {
                    let (rr, cc) = (r as i64 + dr, c as i64 + dc);
                    if (dr, dc) != (0, 0) && rr >= 0 && cc >= 0 && rr < h as i64 && cc < w as i64 {
                        push(rr as usize * w + cc as usize);
                    }
                }
            }
        }
        if best.as_ref().is_none_or(|b| n > b.0) {
            best = Some((n, sx, sy, su, sv, bb));
        }
    }
    let (n, sx, sy, su, sv, bb) = best?;
    let area_fraction = n as f64 / (w * h) as f64;
    if area_fraction < cfg.min_area_fraction {
        return None;
    }
    let nf = n as f64;
    Some(Candidate {
        centre: k.normalise(sx / nf, sy / nf),
        image_velocity: Vector2::new(su / nf / k.fx / flow.dt_s, sv / nf / k.fy / flow.dt_s),
        area_fraction,
        bbox_px: bb,
    })
}

/// Stateful two-frames-running filter over [`candidate`].
#[derive(Clone, Debug)]
pub struct DynamicDetector {
    cfg: DetectorConfig,
    streak: u32,
    last: Option<Vector2<f64>>,
    /// Bounding box of the newest frame's candidate, confirmed or not.
    last_bbox: Option<[usize; 4]>,
}

impl DynamicDetector {
    pub fn new(cfg: DetectorConfig) -> Self {
        Self {
            cfg,
            streak: 0,
            last: None,
            last_bbox: None,
        }
    }

    /// Bounding box (c0, r0, c1, r1) of the newest frame's candidate, before it is confirmed
    /// too: what may be a moving object is not a static point.
    pub fn candidate_bbox(&self) -> Option<[usize; 4]> {
        self.last_bbox
    }

    pub fn reset(&mut self) {
        self.streak = 0;
        self.last = None;
        self.last_bbox = None;
    }

    /// Feed the flow of one frame pair; a threat once the candidate has persisted.
    pub fn update(&mut self, flow: &FlowField, k: &Intrinsics, ego: &EgoMotion) -> Option<Threat> {
        let c = candidate(flow, k, ego, &self.cfg);
        if let Some(c) = &c {
            tracing::debug!(t = flow.t, area = c.area_fraction, centre = ?c.centre, "candidate");
        }
        self.update_with(c, flow.t)
    }

    /// Same, from an already-computed candidate (for tests and replay).
    pub fn update_with(&mut self, cand: Option<Candidate>, t: f64) -> Option<Threat> {
        let Some(c) = cand else {
            self.reset();
            return None;
        };
        let near_last = self.last.is_none_or(|p| (p - c.centre).norm() <= self.cfg.max_jump_norm);
        self.streak = if near_last { self.streak + 1 } else { 1 };
        self.last = Some(c.centre);
        self.last_bbox = Some(c.bbox_px);
        (self.streak >= self.cfg.consecutive_frames).then_some(Threat {
            t,
            centre: c.centre,
            image_velocity: c.image_velocity,
            area_fraction: c.area_fraction,
            bbox_px: c.bbox_px,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use nalgebra::Vector3;

    /// Camera moving right at 0.3 m/s (static flow points left, along -x).
    const EGO: EgoMotion = EgoMotion {
        velocity_cam_m_s: Vector3::new(0.3, 0.0, 0.0),
        omega_cam_rad_s: Vector3::new(0.0, 0.0, 0.0),
    };

    fn flow_with_blob(t: f64, at: Option<(usize, usize)>) -> FlowField {
        let (w, h) = (160, 120);
        let n = w * h;
        let mut f = FlowField {
            width: w,
            height: h,
            t,
            dt_s: 1.0 / 15.0,
            u: vec![0.3; n],
            v: vec![0.0; n],
            sigma_u: vec![0.1; n],
            sigma_v: vec![0.1; n],
        };
        if let Some((cx, cy)) = at {
            for r in cy - 5..cy + 5 {
                for c in cx - 5..cx + 5 {
                    f.v[r * w + c] = -12.0;
                    f.sigma_u[r * w + c] = 3.0;
                }
            }
        }
        f
    }

    #[test]
    fn fires_on_two_consecutive_frames_not_on_one() {
        let cfg = Config::default_config();
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let mut d = DynamicDetector::new(cfg.detector.clone());
        assert!(
            d.update(&flow_with_blob(0.0, Some((100, 60))), &k, &EGO).is_none(),
            "one frame is not enough"
        );
        let th = d
            .update(&flow_with_blob(0.07, Some((98, 60))), &k, &EGO)
            .expect("second frame running fires");
        assert!(th.centre.x > 0.0 && th.image_velocity.y < 0.0);
        // A gap in the run resets it.
        let mut d = DynamicDetector::new(cfg.detector.clone());
        assert!(d.update(&flow_with_blob(0.0, Some((100, 60))), &k, &EGO).is_none());
        assert!(d.update(&flow_with_blob(0.07, None), &k, &EGO).is_none());
        assert_eq!(d.candidate_bbox(), None, "no candidate, no box");
        assert!(d.update(&flow_with_blob(0.13, Some((100, 60))), &k, &EGO).is_none());
        // Not a threat yet, but its box is known (the memory leaves it out).
        let b = d.candidate_bbox().expect("a candidate's box");
        assert!(b[0] <= 95 && b[2] >= 104 && b[1] <= 55 && b[3] >= 64, "{b:?}");
    }

    #[test]
    fn a_near_static_obstacle_is_not_a_threat() {
        // Large, uncertain flow, but along the direction the camera's own motion gives static
        // points: a near tree seen during a sideways move.
        let cfg = Config::default_config();
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let mut f = flow_with_blob(0.0, None);
        for r in 55..65 {
            for c in 95..105 {
                f.u[r * 160 + c] = -15.0;
                f.sigma_u[r * 160 + c] = 3.0;
            }
        }
        assert!(candidate(&f, &k, &EGO, &cfg.detector).is_none());
        // The same blob with the camera at rest is unexplained motion.
        let still = EgoMotion {
            velocity_cam_m_s: Vector3::zeros(),
            ..EGO
        };
        assert!(candidate(&f, &k, &still, &cfg.detector).is_some());
    }

    #[test]
    fn high_flow_without_uncertainty_is_not_a_threat() {
        let cfg = Config::default_config();
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let mut f = flow_with_blob(0.0, Some((100, 60)));
        f.sigma_u.iter_mut().for_each(|s| *s = 0.1);
        assert!(candidate(&f, &k, &EGO, &cfg.detector).is_none());
        // Uncertain but slow (textureless) is not a threat either.
        let mut f = flow_with_blob(0.0, None);
        f.sigma_u.iter_mut().for_each(|s| *s = 3.0);
        assert!(candidate(&f, &k, &EGO, &cfg.detector).is_none());
    }
}
