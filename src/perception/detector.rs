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
use crate::flow::refit::{bilinear, fit_truncated, Images};
use crate::flow::{FlowField, Gray};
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
    /// Centroid, pixels.
    pub centre_px: [f64; 2],
    /// Mean flow over the blob as measured (rotation included), pixels over the interval.
    pub flow_px: [f64; 2],
    /// Length of the mean unexplained flow over the mean of its lengths: 1 when every pixel
    /// moves the same way (an object), near 0 for scattered estimation error.
    pub coherence: f64,
    pub mean_sigma_px: f64,
    /// Mean length of the unexplained flow, pixels.
    pub mean_independent_px: f64,
    /// How much worse any static surface explains the two frames over the blob's textured
    /// pixels than one motion of them does ([`static_rejection`]); None where the frames were
    /// not given or the blob has no textured pixel.
    pub static_rejection: Option<f64>,
    /// Whether the blob passed every test. False only for the less sure blobs of
    /// `moving_run_prob`, which make a run longer but raise no threat on their own.
    pub sure: bool,
}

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
    independent_of(k, vc, c, r, rot.apply(c, r, flow.u[i] as f64, flow.v[i] as f64))
}

/// The part of the derotated flow `[u, v]` at pixel centre `(c, r)` across the static
/// epipolar direction.
#[inline]
pub(crate) fn independent_of(k: &Intrinsics, vc: &nalgebra::Vector3<f64>, c: f64, r: f64, [u, v]: [f64; 2]) -> [f64; 2] {
    let n = k.normalise(c, r);
    let (ex, ey) = (n.x * vc.z - vc.x, n.y * vc.z - vc.y);
    let el2 = ex * ex + ey * ey;
    if el2 < 1e-6 {
        return [u, v];
    }
    let along = (u * ex + v * ey) / el2;
    [u - along * ex, v - along * ey]
}

/// The part of the derotated flow `[u, v]` at pixel centre `(c, r)` that no static point at
/// depth `min_depth_m` or more could make over the interval's translation `tr` (camera frame,
/// m): its distance from the segment of the flows such points make, f (x T_z - T_xy) / (Z - T_z)
/// for Z from `min_depth_m` out to infinity. Beside the flow across the static epipolar
/// direction ([`independent_of`]) it keeps flow along that direction toward the focus of
/// expansion (no static point makes it) and beyond what the nearest static point can make: a
/// small fast object near the focus of expansion, moving outward as only a point a few
/// centimetres away could.
#[inline]
pub(crate) fn beyond_static(k: &Intrinsics, tr: &nalgebra::Vector3<f64>, min_depth_m: f64, c: f64, r: f64, [u, v]: [f64; 2]) -> [f64; 2] {
    let n = k.normalise(c, r);
    let (ex, ey) = (k.fx * (n.x * tr.z - tr.x), k.fy * (n.y * tr.z - tr.y));
    let el2 = ex * ex + ey * ey;
    if el2 < 1e-12 {
        return [u, v];
    }
    // rho = 1 / (Z - T_z) runs from 0 (Z infinite) to 1 / (min_depth - T_z); with the camera
    // closing faster than that depth in one interval there is no upper bound.
    let gap = min_depth_m - tr.z;
    let rho_max = if gap > 1e-9 { 1.0 / gap } else { f64::INFINITY };
    let rho = ((u * ex + v * ey) / el2).clamp(0.0, rho_max);
    [u - rho * ex, v - rho * ey]
}

/// The part of the derotated flow `d` at pixel centre `(c, r)` that the detector counts as
/// motion: [`beyond_static`] with `min_static_depth_m`, else [`independent_of`]. `ego`'s
/// velocity `vc` and the interval's translation `tr` (camera frame).
#[inline]
pub(crate) fn unexplained(
    k: &Intrinsics,
    (vc, tr): (&nalgebra::Vector3<f64>, &nalgebra::Vector3<f64>),
    cfg: &DetectorConfig,
    c: f64,
    r: f64,
    d: [f64; 2],
) -> [f64; 2] {
    if cfg.min_static_depth_m > 0.0 {
        beyond_static(k, tr, cfg.min_static_depth_m, c, r, d)
    } else {
        independent_of(k, vc, c, r, d)
    }
}

/// Whether pixel `i` of `img` is textured: a grey-level gradient (half the central difference,
/// the larger of x and y; 0 across the image's edge) of [`MIN_GRADIENT`] or more.
pub(crate) fn textured(img: Gray, i: usize) -> bool {
    let (w, h) = (img.width, img.height);
    let (c, r) = (i % w, i / w);
    let g = |j: usize| f32::from(img.data[j]);
    let gx = if c > 0 && c + 1 < w {
        (g(i + 1) - g(i - 1)).abs() / 2.0
    } else {
        0.0
    };
    let gy = if r > 0 && r + 1 < h {
        (g(i + w) - g(i - w)).abs() / 2.0
    } else {
        0.0
    };
    gx.max(gy) >= MIN_GRADIENT
}

/// Every pixel's flow with the interval's rotation removed, pixels.
pub fn derotated(flow: &FlowField, rot: &Derotator) -> Vec<[f64; 2]> {
    let w = flow.width;
    (0..w * flow.height)
        .map(|i| rot.apply((i % w) as f64 + 0.5, (i / w) as f64 + 0.5, flow.u[i] as f64, flow.v[i] as f64))
        .collect()
}

/// Beyond this, an excess stretch is a flow discontinuity, not an object (1/s).
const MAX_LOOMING_PER_S: f64 = 20.0;

/// Pixels whose flow stretches differently from any static surface at the depth that flow
/// gives: an object thrown straight at the camera, whose image barely moves while it grows (it
/// stretches more), or one whose image runs along the static epipolar direction faster than
/// its size changes (less). Neither makes flow across that direction, so [`candidate`]'s
/// first test misses both.
///
/// With the rotation removed, a static surface's flow is d = a(x) rho(x) with
/// a = x T_z - T_xy and rho = 1 / (Z - T_z) (paper Eq. 1 over one interval of translation
/// T), so its Jacobian is J = T_z rho I + a grad(rho)^T: across the epipolar direction
/// (n perpendicular to a) it stretches by exactly n^T J n = T_z rho, whatever the slant,
/// and rho = a . d / |a|^2. An object closing at speed V_c from Z stretches by V_c dt / Z in
/// every direction. The excess n^T J n - T_z rho, per second, counts where its size exceeds
/// `min_looming_per_s`. The Jacobian is taken by central differences, only where the 3 x 3
/// neighbourhood is certain (the rim of a moving object is not) and the field is smooth (a
/// step in it is no stretch). With the camera almost still (no static surface within 0.05 m
/// could stretch that fast) the stretch is the mean of both directions; where the translation
/// makes almost no flow (the focus of expansion) nothing is decided.
/// `d`: the flow derotated ([`derotated`]).
pub fn looming(flow: &FlowField, k: &Intrinsics, ego: &EgoMotion, d: &[[f64; 2]], cfg: &DetectorConfig) -> Vec<bool> {
    if cfg.min_looming_per_s <= 0.0 {
        return vec![false; flow.width * flow.height];
    }
    looming_rate(flow, k, ego, d, cfg)
        .iter()
        .map(|s| s.abs() > cfg.min_looming_per_s && s.abs() < MAX_LOOMING_PER_S)
        .collect()
}

/// The excess stretch of [`looming`] per pixel, 1/s (positive: growing faster than a static
/// surface could); NaN where it is not decided.
pub fn looming_rate(flow: &FlowField, k: &Intrinsics, ego: &EgoMotion, d: &[[f64; 2]], cfg: &DetectorConfig) -> Vec<f64> {
    let (w, h) = (flow.width, flow.height);
    let mut out = vec![f64::NAN; w * h];
    if w < 3 || h < 3 {
        return out;
    }
    let tr = ego.velocity_cam_m_s * flow.dt_s;
    if !tr.iter().all(|v| v.is_finite()) {
        return out;
    }
    let certain: Vec<bool> = (0..w * h).map(|i| flow.sigma(i) <= cfg.min_sigma_px as f32).collect();
    let still = tr.norm() <= 0.05 * cfg.min_looming_per_s * flow.dt_s;
    // Normalised units: x = pixel / f, so du/dx (pixels over pixels) needs the f ratio.
    let (ryx, rxy) = (k.fy / k.fx, k.fx / k.fy);
    for r in 1..h - 1 {
        for c in 1..w - 1 {
            let i = r * w + c;
            if !(r - 1..=r + 1).all(|rr| certain[rr * w + c - 1..=rr * w + c + 1].iter().all(|b| *b)) {
                continue;
            }
            let (xm, xp, ym, yp) = (d[i - 1], d[i + 1], d[i - w], d[i + w]);
            // A step in the flow (a depth edge the uncertainty missed) is no stretch: the
            // one-sided differences of a smooth field agree.
            let smooth = |m: f64, o: f64, p: f64| ((p - o) - (o - m)).abs() <= 0.5 * (p - o).abs().max((o - m).abs()) + 0.02;
            if !(0..2).all(|j| smooth(xm[j], d[i][j], xp[j]) && smooth(ym[j], d[i][j], yp[j])) {
                continue;
            }
            let jxx = 0.5 * (xp[0] - xm[0]);
            let jyy = 0.5 * (yp[1] - ym[1]);
            let jxy = 0.5 * (yp[0] - ym[0]) * ryx;
            let jyx = 0.5 * (xp[1] - xm[1]) * rxy;
            let s = if still {
                0.5 * (jxx + jyy)
            } else {
                let x = k.normalise(c as f64 + 0.5, r as f64 + 0.5);
                let a = Vector2::new(x.x * tr.z - tr.x, x.y * tr.z - tr.y);
                let na = a.norm();
                if na * k.fx < 0.1 {
                    continue;
                }
                let n = Vector2::new(-a.y, a.x) / na;
                let dn = Vector2::new(d[i][0] / k.fx, d[i][1] / k.fy);
                let rho = (a.dot(&dn) / (na * na)).max(0.0);
                let stretch = n.x * (jxx * n.x + jxy * n.y) + n.y * (jyx * n.x + jyy * n.y);
                stretch - tr.z * rho
            };
            out[i] = s / flow.dt_s;
        }
    }
    out
}

/// `mask` grown by `radius` pixels (a square neighbourhood).
fn dilate(mask: &[bool], w: usize, h: usize, radius: usize) -> Vec<bool> {
    let mut rows = vec![false; w * h];
    for r in 0..h {
        for c in 0..w {
            if mask[r * w + c] {
                let (c0, c1) = (c.saturating_sub(radius), (c + radius).min(w - 1));
                rows[r * w + c0..=r * w + c1].iter_mut().for_each(|b| *b = true);
            }
        }
    }
    let mut out = vec![false; w * h];
    for r in 0..h {
        for c in 0..w {
            if rows[r * w + c] {
                for rr in r.saturating_sub(radius)..=(r + radius).min(h - 1) {
                    out[rr * w + c] = true;
                }
            }
        }
    }
    out
}

/// The connected blobs of moving-object pixels in one flow field, largest first: flow across
/// the static epipolar direction (with `min_static_depth_m`, flow no static point that near or
/// farther makes: [`beyond_static`]) over `min_flow_rad_s` where the flow is uncertain, looming
/// pixels ([`looming`]) and the uncertain rim around those; blobs covering less than
/// `min_area_fraction` of the image are left out.
pub fn blobs(flow: &FlowField, k: &Intrinsics, ego: &EgoMotion, cfg: &DetectorConfig) -> Vec<Candidate> {
    blobs_seen(flow, None, k, ego, cfg)
}

/// Pixels whose grey level changes less than this per pixel (half the central difference, the
/// larger of x and y) tell nothing of how they moved: within a textureless surface any
/// displacement fits.
const MIN_GRADIENT: f32 = 8.0;

/// Grey-level differences count at most this much in [`static_rejection`]: a blob's rim is
/// partly what the object uncovers, which no motion of the blob explains.
const REJECTION_TRUNCATE: f32 = 30.0;

/// Inverse depths [`static_rejection`] tries, from 0 (infinitely far) to that of the nearest
/// static point.
const REJECTION_DEPTHS: u32 = 64;

/// How far (px, both ways, in steps of half a pixel) [`static_rejection`] lets a static
/// surface's flow miss: the error of the camera's motion from telemetry.
const REJECTION_SLACK_PX: f64 = 1.0;

/// Without `min_static_depth_m`, the nearest static point [`static_rejection`] allows, m.
const NEAREST_STATIC_M: f64 = 0.1;

/// How much worse any static surface explains the images over the textured ones of `pixels`
/// (a grey-level gradient of [`MIN_GRADIENT`] or more) than the best single motion of them
/// does. The static side: each pixel displaced as a static point at one depth would be (the
/// flow's rotation, `flow` less its derotation `d`, plus the translation's flow at that depth;
/// depths from `nearest_m` out to infinity; each within [`REJECTION_SLACK_PX`]), the best
/// one's mean residual (differences capped at [`REJECTION_TRUNCATE`]); the moving side: the scale and shift
/// [`crate::flow::refit::fit_truncated`] finds near the flow's mean; each plus one, the static
/// over the moving. Well over 1 where the pixels moved together as no static surface could (a
/// moving object's texture and rim); near 1 where a static surface fits them as well (a wall
/// whose estimated flow is off, a repeating texture the flow matched a period off). None where
/// no textured pixel is in the blob or no motion keeps it in view: a textureless surface, whose
/// estimated flow is a guess.
#[allow(clippy::too_many_arguments)]
pub fn static_rejection(
    images: &Images,
    flow: &FlowField,
    d: &[[f64; 2]],
    k: &Intrinsics,
    tr: &nalgebra::Vector3<f64>,
    nearest_m: f64,
    pixels: &[usize],
) -> Option<f64> {
    let w = flow.width;
    let (prev, next) = (images.prev, images.next);
    let g = |j: usize| f32::from(prev.data[j]);
    let textured: Vec<usize> = pixels.iter().copied().filter(|&i| textured(prev, i)).collect();
    if textured.is_empty() {
        return None;
    }
    let m = textured.len() as f64;
    let mean_flow = |c: &[f32]| textured.iter().map(|&i| f64::from(c[i])).sum::<f64>() / m;
    let moved = fit_truncated(images, &textured, [mean_flow(&flow.u), mean_flow(&flow.v)], REJECTION_TRUNCATE)?;
    // Each sampled pixel: where it is, its grey level, its rotation's flow, its translation's
    // flow per unit inverse depth.
    struct Sample {
        x: f64,
        y: f64,
        grey: f32,
        rot: [f64; 2],
        e: [f64; 2],
    }
    let picked: Vec<Sample> = textured
        .iter()
        .step_by(textured.len().div_ceil(200))
        .map(|&i| {
            let (x, y) = ((i % w) as f64, (i / w) as f64);
            let n = k.normalise(x + 0.5, y + 0.5);
            let e = [k.fx * (n.x * tr.z - tr.x), k.fy * (n.y * tr.z - tr.y)];
            Sample {
                x,
                y,
                grey: g(i),
                rot: [f64::from(flow.u[i]) - d[i][0], f64::from(flow.v[i]) - d[i][1]],
                e,
            }
        })
        .collect();
    let gap = nearest_m - tr.z;
    let rho_max = if gap > 1e-9 { 1.0 / gap } else { 1.0 / nearest_m };
    // The camera's motion from telemetry is not exact: each depth's flow is tried shifted by
    // up to REJECTION_SLACK_PX either way too.
    let k_slack = (REJECTION_SLACK_PX / 0.5).round() as i32;
    let slack: Vec<[f64; 2]> = (-k_slack..=k_slack)
        .flat_map(|a| (-k_slack..=k_slack).map(move |b| [0.5 * f64::from(a), 0.5 * f64::from(b)]))
        .collect();
    let best_static = (0..=REJECTION_DEPTHS)
        .flat_map(|j| slack.iter().map(move |o| (j, *o)))
        .filter_map(|(j, o)| {
            let rho = rho_max * f64::from(j) / f64::from(REJECTION_DEPTHS);
            let (mut n, mut sum) = (0usize, 0.0f64);
            for p in &picked {
                if let Some(q) = bilinear(next, p.x + p.rot[0] + rho * p.e[0] + o[0], p.y + p.rot[1] + rho * p.e[1] + o[1]) {
                    n += 1;
                    sum += f64::from((q - p.grey).abs().min(REJECTION_TRUNCATE));
                }
            }
            (2 * n >= picked.len()).then(|| sum / n as f64)
        })
        .min_by(f64::total_cmp)?;
    Some((best_static + 1.0) / (moved.residual + 1.0))
}

/// [`blobs`] with each blob's [`static_rejection`] where the two frames the flow runs between
/// are given, and where `min_static_rejection` is over 0 too only the blobs whose
/// [`static_rejection`] is at least that (it is none where no pixel of the blob is textured:
/// those are left out).
pub fn blobs_seen(flow: &FlowField, images: Option<(Gray, Gray)>, k: &Intrinsics, ego: &EgoMotion, cfg: &DetectorConfig) -> Vec<Candidate> {
    blobs_at(flow, images, k, ego, cfg, &[(cfg.min_moving_prob, cfg.moving_grow_prob)])
        .pop()
        .unwrap_or_default()
}

/// [`blobs_seen`] once for each `(min_moving_prob, moving_grow_prob)` of `heads`, in order, the
/// per-pixel work (rotation, unexplained flow, looming) done once for all.
fn blobs_at(
    flow: &FlowField,
    images: Option<(Gray, Gray)>,
    k: &Intrinsics,
    ego: &EgoMotion,
    cfg: &DetectorConfig,
    heads: &[(f64, f64)],
) -> Vec<Vec<Candidate>> {
    let (w, h) = (flow.width, flow.height);
    let images = images.filter(|(a, b)| [a, b].iter().all(|g| g.width == w && g.height == h && g.data.len() == w * h));
    // The smoothed frames the motion search needs, built once, at the first blob.
    let searched: std::cell::OnceCell<Option<Images>> = std::cell::OnceCell::new();
    let nearest = if cfg.min_static_depth_m > 0.0 {
        cfg.min_static_depth_m
    } else {
        NEAREST_STATIC_M
    };
    let thresh_px = cfg.min_flow_rad_s * k.fx * flow.dt_s;
    let border = (cfg.ignore_border_fraction * w as f64).round() as usize;
    let d = derotated(flow, &ego.derotator(k, flow.dt_s));
    let tr = ego.velocity_cam_m_s * flow.dt_s;
    let indep: Vec<[f64; 2]> = (0..w * h)
        .map(|i| {
            unexplained(
                k,
                (&ego.velocity_cam_m_s, &tr),
                cfg,
                (i % w) as f64 + 0.5,
                (i / w) as f64 + 0.5,
                d[i],
            )
        })
        .collect();
    let thresh2 = thresh_px * thresh_px;
    let rel2 = cfg.relative_error * cfg.relative_error;
    let measured_rel2 = cfg.measured_relative_error * cfg.measured_relative_error;
    let loom = looming(flow, k, ego, &d, cfg);
    if tracing::enabled!(tracing::Level::TRACE) {
        tracing::trace!(t = flow.t, pixels = loom.iter().filter(|b| **b).count(), "looming");
    }
    // The uncertain rim of a looming object (within 2 px of a looming pixel) belongs to it. A
    // ball a few metres off has only a few pixels whose 3 x 3 neighbourhood is certain, too few
    // to be a candidate on their own, and on a collision course it makes little flow across
    // the epipolar lines, so its rim fails the first test too (seeds 132 and 148: the threat
    // was confirmed 0.35 and 0.4 s sooner with the rim).
    let near_loom = loom.contains(&true).then(|| dilate(&loom, w, h, 2));
    // With a motion head's probabilities and `min_moving_prob`, those replace the flow tests:
    // (sure, grow), a blob being the pixels at `grow` or more that hold one at `sure` or more
    // (`moving_grow_prob`, hysteresis; without it both are `min_moving_prob`).
    let head_of = |prob: f64, grow: f64| {
        (prob > 0.0 && flow.moving.len() == w * h).then(|| {
            let sure = prob as f32;
            let grow = if grow > 0.0 { sure.min(grow as f32) } else { sure };
            (sure, grow)
        })
    };
    let min_px = (cfg.min_area_fraction * (w * h) as f64).ceil().max(1.0) as usize;
    // The pixels inside the ignored border whose flow stays there too, the same for every head.
    let kept: Vec<bool> = (0..w * h)
        .map(|i| {
            let (c, r) = (i % w, i / w);
            let inside = c >= border && r >= border && c + border < w && r + border < h;
            inside
                && (!cfg.ignore_leaving_view || {
                    let (x, y) = (c as f32 + 0.5 + flow.u[i], r as f32 + 0.5 + flow.v[i]);
                    let b = border as f32;
                    x >= b && y >= b && x < (w - border) as f32 && y < (h - border) as f32
                })
        })
        .collect();
    heads
        .iter()
        .map(|&(prob, grow)| {
            let head = head_of(prob, grow);
            let hot: Vec<bool> = (0..w * h)
                .map(|i| {
                    if !kept[i] {
                        return false;
                    }
                    if let Some((_, grow)) = head {
                        return flow.moving[i] >= grow;
                    }
                    let [a, b] = indep[i];
                    let sigma = flow.sigma(i);
                    let uncertain = sigma > cfg.min_sigma_px as f32;
                    let joins = near_loom.as_ref().is_some_and(|n| n[i]);
                    let d2 = d[i][0] * d[i][0] + d[i][1] * d[i][1];
                    let m2 = (flow.u[i] * flow.u[i] + flow.v[i] * flow.v[i]) as f64;
                    let allowed2 = thresh2.max(rel2 * d2).max(measured_rel2 * m2);
                    let alone = cfg.min_sigma_alone_px > 0.0 && sigma > cfg.min_sigma_alone_px as f32;
                    loom[i] || alone || (uncertain && (joins || a * a + b * b > allowed2))
                })
                .collect();
            let mut out = Vec::new();
            // 8-neighbours: the uncertain rim of a small moving object is a thin ring.
            for_each_region(&hot, w, h, |region| {
                let (mut n, mut sx, mut sy, mut su, mut sv, mut sm) = (0usize, 0.0, 0.0, 0.0, 0.0, 0.0);
                let (mut fu, mut fv, mut ss) = (0.0, 0.0, 0.0);
                let mut bb = [usize::MAX, usize::MAX, 0, 0];
                for &i in region {
                    let (c, r) = (i % w, i / w);
                    n += 1;
                    sx += c as f64 + 0.5;
                    sy += r as f64 + 0.5;
                    su += indep[i][0];
                    sv += indep[i][1];
                    sm += indep[i][0].hypot(indep[i][1]);
                    fu += flow.u[i] as f64;
                    fv += flow.v[i] as f64;
                    ss += flow.sigma(i) as f64;
                    bb = [bb[0].min(c), bb[1].min(r), bb[2].max(c + 1), bb[3].max(r + 1)];
                }
                if n < min_px || sm < cfg.min_independent_sigmas * ss {
                    return;
                }
                if head.is_some_and(|(sure, grow)| sure > grow && !region.iter().any(|&i| flow.moving[i] >= sure)) {
                    return;
                }
                let rejection = images
                    .and_then(|(a, b)| searched.get_or_init(|| Images::new(a, b)).as_ref())
                    .and_then(|im| static_rejection(im, flow, &d, k, &tr, nearest, region));
                if cfg.min_static_rejection > 0.0 && images.is_some() && rejection.is_none_or(|r| r < cfg.min_static_rejection) {
                    return;
                }
                let nf = n as f64;
                out.push(Candidate {
                    centre: k.normalise(sx / nf, sy / nf),
                    image_velocity: Vector2::new(su / nf / k.fx / flow.dt_s, sv / nf / k.fy / flow.dt_s),
                    area_fraction: nf / (w * h) as f64,
                    bbox_px: bb,
                    centre_px: [sx / nf, sy / nf],
                    flow_px: [fu / nf, fv / nf],
                    coherence: (su.hypot(sv) / sm.max(1e-12)).min(1.0),
                    mean_sigma_px: ss / nf,
                    mean_independent_px: sm / nf,
                    static_rejection: rejection,
                    sure: true,
                });
            });
            out.sort_by(|a, b| b.area_fraction.total_cmp(&a.area_fraction));
            out
        })
        .collect()
}

/// Calls `visit` with the pixel indices of each 8-connected region of `mask` (`w` x `h`, row
/// major), in the order a depth-first flood fill reaches them.
pub fn for_each_region(mask: &[bool], w: usize, h: usize, mut visit: impl FnMut(&[usize])) {
    let mut seen = vec![false; w * h];
    let (mut stack, mut region) = (Vec::new(), Vec::new());
    for start in 0..w * h {
        if !mask[start] || seen[start] {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        region.clear();
        while let Some(i) = stack.pop() {
            region.push(i);
            let (c, r) = (i % w, i / w);
            for dr in -1i64..=1 {
                for dc in -1i64..=1 {
                    let (rr, cc) = (r as i64 + dr, c as i64 + dc);
                    if (dr, dc) != (0, 0) && rr >= 0 && cc >= 0 && rr < h as i64 && cc < w as i64 {
                        let j = rr as usize * w + cc as usize;
                        if mask[j] && !seen[j] {
                            seen[j] = true;
                            stack.push(j);
                        }
                    }
                }
            }
        }
        visit(&region);
    }
}

/// The largest of [`blobs`], if any.
pub fn candidate(flow: &FlowField, k: &Intrinsics, ego: &EgoMotion, cfg: &DetectorConfig) -> Option<Candidate> {
    blobs(flow, k, ego, cfg).into_iter().next()
}

/// Stateful frames-running filter over [`blobs`]: the largest blob of each frame, or every
/// blob with `track_every_blob`, chained with the last frame's within `max_jump_norm`.
#[derive(Clone, Debug)]
pub struct DynamicDetector {
    cfg: DetectorConfig,
    /// The last frame's tracked blobs.
    last: Vec<Tracked>,
    /// The time of the flow they came from.
    last_t: Option<f64>,
    /// Bounding box of the newest frame's largest blob, confirmed or not.
    last_bbox: Option<[usize; 4]>,
    /// Whether the vehicle is in the plane of a hole in a wall it is passing
    /// (`passing_consecutive_frames`).
    in_hole: bool,
}

impl DynamicDetector {
    pub fn new(cfg: DetectorConfig) -> Self {
        Self {
            cfg,
            last: Vec::new(),
            last_t: None,
            last_bbox: None,
            in_hole: false,
        }
    }

    /// Whether the vehicle is in the plane of a hole in a wall it is passing, from now on
    /// (within `dodge.frame_zone_m` of it): runs then need `passing_consecutive_frames` frames,
    /// where that is set.
    pub fn set_in_hole(&mut self, in_hole: bool) {
        self.in_hole = in_hole;
    }

    /// Bounding box (c0, r0, c1, r1) of the newest frame's candidate, before it is confirmed
    /// too: what may be a moving object is not a static point.
    pub fn candidate_bbox(&self) -> Option<[usize; 4]> {
        self.last_bbox
    }

    pub fn config(&self) -> &DetectorConfig {
        &self.cfg
    }

    pub fn reset(&mut self) {
        self.last.clear();
        self.last_t = None;
        self.last_bbox = None;
    }

    /// Feed the flow of one frame pair; a threat once a candidate has persisted.
    pub fn update(&mut self, flow: &FlowField, k: &Intrinsics, ego: &EgoMotion) -> Option<Threat> {
        self.update_seen(flow, None, k, ego)
    }

    /// [`DynamicDetector::update`] with the two frames the flow runs between, where they are at
    /// hand (`min_static_rejection`, [`blobs_seen`]).
    pub fn update_seen(&mut self, flow: &FlowField, images: Option<(Gray, Gray)>, k: &Intrinsics, ego: &EgoMotion) -> Option<Threat> {
        // The frames cost a motion search per blob: only where the key asks for them.
        let images = images.filter(|_| self.cfg.min_static_rejection > 0.0);
        let mut all = self.sure_and_less_sure_blobs(flow, images, k, ego);
        if !self.cfg.track_every_blob {
            all.truncate(1);
        }
        if let Some(c) = all.first() {
            tracing::debug!(t = flow.t, area = c.area_fraction, centre = ?c.centre, sure = c.sure, blobs = all.len(), sure_blobs = all.iter().filter(|b| b.sure).count(), "candidate");
        }
        self.update_tracked(all, flow.t, Some((k, ego)))
    }

    /// [`blobs_seen`]'s blobs and, with `moving_run_prob`, the blobs of pixels at least that
    /// likely that hold none of those (marked not sure), largest first.
    fn sure_and_less_sure_blobs(&self, flow: &FlowField, images: Option<(Gray, Gray)>, k: &Intrinsics, ego: &EgoMotion) -> Vec<Candidate> {
        let c = &self.cfg;
        let on = c.moving_run_prob > 0.0 && c.moving_run_prob < c.min_moving_prob && flow.moving.len() == flow.width * flow.height;
        if !on {
            return blobs_seen(flow, images, k, ego, c);
        }
        let heads = [(c.min_moving_prob, c.moving_grow_prob), (c.moving_run_prob, c.moving_grow_prob)];
        let mut lists = blobs_at(flow, images, k, ego, c, &heads).into_iter();
        let (mut sure, relaxed) = (lists.next().unwrap_or_default(), lists.next().unwrap_or_default());
        let holds = |b: &Candidate, p: [f64; 2]| {
            let [c0, r0, c1, r1] = b.bbox_px;
            p[0] >= c0 as f64 && p[0] <= c1 as f64 && p[1] >= r0 as f64 && p[1] <= r1 as f64
        };
        let less_sure: Vec<Candidate> = relaxed
            .into_iter()
            .filter(|b| !sure.iter().any(|s| holds(b, s.centre_px)))
            .map(|b| Candidate { sure: false, ..b })
            .collect();
        if !less_sure.is_empty() {
            sure.extend(less_sure);
            sure.sort_by(|a, b| b.area_fraction.total_cmp(&a.area_fraction));
        }
        sure
    }

    /// Same, from one frame's candidates, largest first: each continues the longest run of the
    /// last frame's within `max_jump_norm` (and `max_turn_deg`); the threat is the largest whose
    /// run is long enough. (No camera motion is given here: `velocity_from_track` needs
    /// [`DynamicDetector::update_seen`].)
    pub fn update_all(&mut self, cands: Vec<Candidate>, t: f64) -> Option<Threat> {
        self.update_tracked(cands, t, None)
    }

    fn update_tracked(&mut self, cands: Vec<Candidate>, t: f64, camera: Option<(&Intrinsics, &EgoMotion)>) -> Option<Threat> {
        // Each candidate's run and the last frame's blob it continues (the longest run).
        // A run holds a sure frame or not, and a less sure one or not (`moving_run_prob`).
        let runs: Vec<(u32, Option<usize>, bool, bool)> = cands
            .iter()
            .map(|c| {
                let before = self.last.iter().enumerate().filter(|(_, p)| {
                    (p.centre - c.centre).norm() <= self.cfg.max_jump_norm
                        && turns_within(&p.velocity, &c.image_velocity, self.cfg.max_turn_deg)
                });
                match before.max_by_key(|(_, p)| (p.run, p.sure)) {
                    Some((i, p)) => (1 + p.run, Some(i), c.sure || p.sure, !c.sure || p.less_sure),
                    None => (1, None, c.sure, !c.sure),
                }
            })
            .collect();
        let frames = match self.cfg.passing_consecutive_frames {
            n if n > 0 && self.in_hole => n,
            _ => self.cfg.consecutive_frames,
        };
        let needed = |less_sure: bool| frames + if less_sure { self.cfg.moving_run_extra_frames } else { 0 };
        let dt = self.last_t.map(|t0| t - t0).filter(|dt| *dt > 1e-6);
        let velocity = |c: &Candidate, from: Option<usize>| match (self.cfg.velocity_from_track, from, dt, camera) {
            (true, Some(i), Some(dt), Some((k, ego))) => track_velocity(k, ego, self.last[i].centre_px, c.centre_px, dt),
            _ => c.image_velocity,
        };
        let threat = cands
            .iter()
            .zip(&runs)
            .find(|(_, (n, _, sure, less_sure))| *sure && *n >= needed(*less_sure))
            .map(|(c, (_, from, _, _))| Threat {
                t,
                centre: c.centre,
                image_velocity: velocity(c, *from),
                area_fraction: c.area_fraction,
                bbox_px: c.bbox_px,
            });
        self.last = cands
            .iter()
            .zip(&runs)
            .map(|(c, (n, _, sure, less_sure))| Tracked {
                centre: c.centre,
                centre_px: c.centre_px,
                velocity: c.image_velocity,
                run: *n,
                sure: *sure,
                less_sure: *less_sure,
            })
            .collect();
        self.last_t = Some(t);
        self.last_bbox = cands.first().map(|c| c.bbox_px);
        threat
    }
}

/// One blob of the last frame, as [`DynamicDetector`] chains it.
#[derive(Clone, Debug)]
struct Tracked {
    centre: Vector2<f64>,
    centre_px: [f64; 2],
    /// Its unexplained image motion from the flow.
    velocity: Vector2<f64>,
    /// How many frames running it has been seen.
    run: u32,
    /// Whether a frame of the run was sure ([`Candidate::sure`]).
    sure: bool,
    /// Whether a frame of the run was less sure (`moving_run_extra_frames`).
    less_sure: bool,
}

/// The unexplained image motion (normalised units per second) of a centroid that moved from
/// `from_px` to `to_px` over `dt_s`: the camera's rotation over that interval removed, then
/// the part along the static epipolar direction ([`independent_of`]), as the flow's is.
fn track_velocity(k: &Intrinsics, ego: &EgoMotion, from_px: [f64; 2], to_px: [f64; 2], dt_s: f64) -> Vector2<f64> {
    let [c, r] = from_px;
    let d = ego.derotator(k, dt_s).apply(c, r, to_px[0] - c, to_px[1] - r);
    let [u, v] = independent_of(k, &ego.velocity_cam_m_s, c, r, d);
    Vector2::new(u / k.fx / dt_s, v / k.fy / dt_s)
}

/// Whether the direction of `b` lies within `max_deg` of `a`'s (always with `max_deg` 0; never
/// where either has no direction).
fn turns_within(a: &Vector2<f64>, b: &Vector2<f64>, max_deg: f64) -> bool {
    if max_deg <= 0.0 {
        return true;
    }
    if a.norm() < 1e-12 || b.norm() < 1e-12 {
        return false;
    }
    a.perp(b).atan2(a.dot(b)).abs() <= max_deg.to_radians()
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
            moving: Vec::new(),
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

    /// `f` with flow `(u, v)` (None: kept) and sigma 3 px over rows `rs`, columns `cs`.
    fn paint(f: &mut FlowField, rs: std::ops::Range<usize>, cs: std::ops::Range<usize>, (u, v): (Option<f32>, Option<f32>)) {
        for r in rs {
            for c in cs.clone() {
                let i = r * f.width + c;
                f.u[i] = u.unwrap_or(f.u[i]);
                f.v[i] = v.unwrap_or(f.v[i]);
                f.sigma_u[i] = 3.0;
            }
        }
    }

    /// Add `(du, dv)` to the flow in a box and make it uncertain.
    fn paint_add(f: &mut FlowField, rs: std::ops::Range<usize>, cs: std::ops::Range<usize>, (du, dv): (f32, f32)) {
        for r in rs {
            for c in cs.clone() {
                let i = r * f.width + c;
                f.u[i] += du;
                f.v[i] += dv;
                f.sigma_u[i] = 3.0;
            }
        }
    }

    #[test]
    fn with_velocity_from_track_a_threat_moves_as_its_blob_does_not_as_its_flow() {
        let cfg = Config::default_config();
        assert!(!cfg.detector.velocity_from_track, "off by default");
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let dt = 1.0 / 15.0;
        // The blob's flow says down (v = +12 px), as the network's on a ball follows the wall
        // behind it; the blob itself climbs 6 px a frame.
        let frame = |i: usize| {
            let mut f = flow_with_blob(i as f64 * dt, None);
            let cy = 60 - 6 * i;
            paint(&mut f, cy - 5..cy + 5, 95..105, (None, Some(12.0)));
            f
        };
        let threat = |track: bool| {
            let mut d = cfg.detector.clone();
            d.velocity_from_track = track;
            let mut det = DynamicDetector::new(d);
            assert!(det.update(&frame(0), &k, &EGO).is_none());
            det.update(&frame(1), &k, &EGO).expect("second frame running fires")
        };
        let from_flow = threat(false).image_velocity;
        assert!(from_flow.y > 0.0, "the flow's: {from_flow:?}");
        let tracked = threat(true).image_velocity;
        let expect = -6.0 / k.fy / dt;
        assert!((tracked.y - expect).abs() < 0.02 * expect.abs(), "{tracked:?} against {expect}");
        assert!(tracked.x.abs() < 0.02 * expect.abs(), "{tracked:?}");
        // Candidates given without the camera's motion keep the flow's.
        let mut d = cfg.detector.clone();
        d.velocity_from_track = true;
        let mut det = DynamicDetector::new(d.clone());
        for i in 0..2 {
            let got = det.update_all(blobs(&frame(i), &k, &EGO, &d), i as f64 * dt);
            assert_eq!(got.map(|t| t.image_velocity.y > 0.0), (i == 1).then_some(true));
        }
    }

    #[test]
    fn with_passing_consecutive_frames_one_frame_fires_only_while_a_hole_is_passed() {
        let cfg = Config::default_config();
        assert_eq!(cfg.detector.passing_consecutive_frames, 0, "off by default");
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let mut one = cfg.detector.clone();
        one.passing_consecutive_frames = 1;
        let first = |d: &mut DynamicDetector| d.update(&flow_with_blob(0.0, Some((100, 60))), &k, &EGO);
        // Passing a hole: the first frame fires.
        let mut d = DynamicDetector::new(one.clone());
        d.set_in_hole(true);
        assert!(first(&mut d).is_some(), "one frame while passing");
        // Not passing: two frames, as consecutive_frames says.
        let mut d = DynamicDetector::new(one.clone());
        assert!(first(&mut d).is_none(), "one frame elsewhere is not enough");
        d.set_in_hole(true);
        assert!(d.update(&flow_with_blob(0.05, Some((98, 60))), &k, &EGO).is_some());
        // Off: passing changes nothing.
        let mut d = DynamicDetector::new(cfg.detector.clone());
        d.set_in_hole(true);
        assert!(first(&mut d).is_none(), "the key off: two frames while passing too");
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
    fn a_larger_false_blob_elsewhere_breaks_the_run_unless_every_blob_is_tracked() {
        // An object (10 x 10 px) moving left across two frames, and in each frame a larger false
        // blob (14 x 14 px) somewhere else: the first frame's lower left, the second's upper right.
        let cfg = Config::default_config();
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let frame = |t: f64, obj_c: usize, false_at: (usize, usize)| {
            let mut f = flow_with_blob(t, Some((obj_c, 60)));
            let (r, c) = false_at;
            paint(&mut f, r..r + 14, c..c + 14, (None, Some(10.0)));
            f
        };
        let (a, b) = (frame(0.0, 100, (90, 20)), frame(0.07, 98, (10, 130)));
        let first = blobs(&a, &k, &EGO, &cfg.detector);
        assert_eq!(first.len(), 2);
        assert!(first[0].centre_px[0] < 40.0, "the false blob is the largest");
        assert!(!cfg.detector.track_every_blob, "off by default (the network's flow turns it on)");
        assert!(cfg.for_flow(crate::flow::FlowKind::Onnx).detector.track_every_blob);
        let mut d = DynamicDetector::new(cfg.detector.clone());
        assert!(d.update(&a, &k, &EGO).is_none());
        assert!(d.update(&b, &k, &EGO).is_none(), "the largest blobs jump: no run");
        let mut every = cfg.detector.clone();
        every.track_every_blob = true;
        let mut d = DynamicDetector::new(every);
        assert!(d.update(&a, &k, &EGO).is_none(), "one frame is not enough");
        let th = d.update(&b, &k, &EGO).expect("the object's second frame running fires");
        assert!(
            (th.centre.x - k.normalise(98.5, 60.5).x).abs() < 0.05,
            "the object, not the false blob: {:?}",
            th.centre
        );
        // The false blobs alone never chain: each is one frame's.
        let mut d = DynamicDetector::new(d.cfg.clone());
        assert!(d.update(&frame(0.0, 100, (90, 20)), &k, &EGO).is_none());
        assert!(
            d.update(&frame(0.07, 40, (10, 130)), &k, &EGO).is_none(),
            "the object jumped 58 px, the false blob 110 px"
        );
    }

    #[test]
    fn a_blob_that_turns_back_breaks_its_run_with_max_turn_deg() {
        // The same blob in two frames, its unexplained flow upward, then downward (a flicker of
        // estimation error), or upward again, with or without flow along the static direction
        // beside it (an object on its course).
        let cfg = Config::default_config();
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let frame = |t: f64, (du, dv): (f32, f32)| {
            let mut f = flow_with_blob(t, None);
            paint_add(&mut f, 55..65, 95..105, (du, dv));
            f
        };
        let run = |d: &DetectorConfig, second: (f32, f32)| {
            let mut det = DynamicDetector::new(d.clone());
            assert!(det.update(&frame(0.0, (0.0, -12.0)), &k, &EGO).is_none());
            det.update(&frame(0.07, second), &k, &EGO)
        };
        assert_eq!(cfg.detector.max_turn_deg, 0.0, "off by default");
        assert!(run(&cfg.detector, (0.0, 12.0)).is_some(), "off: any direction continues the run");
        let mut d = cfg.detector.clone();
        d.max_turn_deg = 60.0;
        assert!(run(&d, (0.0, 12.0)).is_none(), "turned back 180 degrees");
        // The static flow here is along x: 4 px of x adds 4 px along it, unexplained stays up.
        assert!(run(&d, (4.0, -12.0)).is_some(), "along the static direction: no turn");
        let th = run(&d, (0.0, -10.0)).expect("the same course");
        assert!(th.image_velocity.y < 0.0);
        d.max_turn_deg = 1.0;
        assert!(run(&d, (0.0, -10.0)).is_some(), "no turn at all passes the tightest gate");
    }

    #[test]
    fn a_very_uncertain_region_is_a_blob_whatever_its_flow_with_min_sigma_alone_px() {
        // A region whose flow is the static scene's, with a sigma of 6 px: no blob by flow, one
        // by its sigma alone where that gate is below 6 px.
        let cfg = Config::default_config();
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let mut f = flow_with_blob(0.0, None);
        for r in 40..52 {
            for c in 60..72 {
                f.sigma_v[r * f.width + c] = 6.0;
            }
        }
        assert_eq!(cfg.detector.min_sigma_alone_px, 0.0, "off by default");
        assert!(blobs(&f, &k, &EGO, &cfg.detector).is_empty(), "its flow is the scene's");
        let mut d = cfg.detector.clone();
        d.min_sigma_alone_px = 5.0;
        let got = blobs(&f, &k, &EGO, &d);
        assert_eq!(got.len(), 1, "{got:?}");
        assert_eq!(got[0].bbox_px, [60, 40, 72, 52]);
        d.min_sigma_alone_px = 6.5;
        assert!(blobs(&f, &k, &EGO, &d).is_empty(), "sigma under the gate");
    }

    #[test]
    fn with_min_moving_prob_the_motion_heads_pixels_are_the_candidates_in_place_of_the_flow_tests() {
        // Two regions: one the flow tests find (flow across the epipolar direction, uncertain)
        // but the motion head calls static, one whose flow is the scene's but the head calls
        // moving.
        let cfg = Config::default_config();
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let mut f = flow_with_blob(0.0, Some((100, 60)));
        f.moving = vec![0.02; f.width * f.height];
        for r in 30..40 {
            for c in 40..52 {
                f.moving[r * f.width + c] = 0.9;
            }
        }
        assert_eq!(cfg.detector.min_moving_prob, 0.0, "off by default");
        let got = blobs(&f, &k, &EGO, &cfg.detector);
        assert_eq!(got.len(), 1, "off: the flow tests' blob alone, {got:?}");
        assert_eq!(got[0].bbox_px, [95, 55, 105, 65]);
        let mut d = cfg.detector.clone();
        d.min_moving_prob = 0.5;
        let got = blobs(&f, &k, &EGO, &d);
        assert_eq!(got.len(), 1, "{got:?}");
        assert_eq!(got[0].bbox_px, [40, 30, 52, 40], "the head's region, not the flow's");
        d.min_moving_prob = 0.95;
        assert!(blobs(&f, &k, &EGO, &d).is_empty(), "the head not that sure");
        // A flow without the channel keeps the flow tests.
        f.moving.clear();
        assert_eq!(blobs(&f, &k, &EGO, &d)[0].bbox_px, [95, 55, 105, 65]);
    }

    #[test]
    fn with_moving_grow_prob_a_sure_core_takes_in_its_less_sure_rim_and_a_rim_alone_is_nothing() {
        // A 4 x 4 core at 0.995 inside a 12 x 10 region at 0.6, and elsewhere a 12 x 10 region
        // at 0.6 with no sure pixel.
        let cfg = Config::default_config();
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let mut f = flow_with_blob(0.0, None);
        f.moving = vec![0.02; f.width * f.height];
        for (rows, cols) in [(30..40, 40..52), (70..80, 100..112)] {
            for r in rows {
                for c in cols.clone() {
                    f.moving[r * f.width + c] = 0.6;
                }
            }
        }
        for r in 33..37 {
            for c in 44..48 {
                f.moving[r * f.width + c] = 0.995;
            }
        }
        let mut d = cfg.detector.clone();
        d.min_moving_prob = 0.99;
        d.min_area_fraction = 10.0 / (160.0 * 120.0);
        assert_eq!(cfg.detector.moving_grow_prob, 0.0, "off by default");
        let got = blobs(&f, &k, &EGO, &d);
        assert_eq!(got.len(), 1, "{got:?}");
        assert_eq!(got[0].bbox_px, [44, 33, 48, 37], "off: the sure core alone");
        d.moving_grow_prob = 0.5;
        let got = blobs(&f, &k, &EGO, &d);
        assert_eq!(got.len(), 1, "the rim without a sure pixel is no blob: {got:?}");
        assert_eq!(got[0].bbox_px, [40, 30, 52, 40], "the core with its rim");
        // A core too small for min_area_fraction on its own counts with its rim.
        d.min_area_fraction = 50.0 / (160.0 * 120.0);
        assert_eq!(blobs(&f, &k, &EGO, &d).len(), 1);
        d.moving_grow_prob = 0.0;
        assert!(blobs(&f, &k, &EGO, &d).is_empty(), "16 sure pixels are under 50");
    }

    #[test]
    fn with_moving_run_prob_a_less_sure_blob_next_to_a_sure_one_makes_a_run_and_alone_none_and_extra_frames_lengthen_it() {
        // Frames of a 12 x 10 region of the head's probability `p` at column `c`; the flow is
        // the scene's everywhere.
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let frame = |t: f64, regions: &[(usize, f32)]| {
            let mut f = flow_with_blob(t, None);
            f.moving = vec![0.02; f.width * f.height];
            for &(c0, p) in regions {
                for r in 30..40 {
                    for c in c0..c0 + 12 {
                        f.moving[r * f.width + c] = p;
                    }
                }
            }
            f
        };
        let mut cfg = Config::default_config().detector;
        cfg.min_moving_prob = 0.99;
        cfg.min_area_fraction = 50.0 / (160.0 * 120.0);
        assert_eq!(cfg.moving_run_prob, 0.0, "off by default");
        let run = |cfg: &DetectorConfig, frames: &[Vec<(usize, f32)>]| {
            let mut d = DynamicDetector::new(cfg.clone());
            frames
                .iter()
                .enumerate()
                .map(|(i, r)| d.update(&frame(0.05 * i as f64, r), &k, &EGO))
                .collect::<Vec<_>>()
        };
        let sure_then_less = [vec![(40, 0.995)], vec![(42, 0.95)]];
        assert!(run(&cfg, &sure_then_less).iter().all(Option::is_none), "off: the run breaks");
        let mut on = cfg.clone();
        on.moving_run_prob = 0.9;
        let got = run(&on, &sure_then_less);
        assert!(got[0].is_none(), "one frame is not enough");
        let th = got[1].as_ref().expect("the less sure blob continues the sure one's run");
        assert_eq!(th.bbox_px, [42, 30, 54, 40]);
        // A less sure frame before a sure one runs too.
        let got = run(&on, &[vec![(40, 0.95)], vec![(42, 0.995)]]);
        assert_eq!(got[1].as_ref().map(|t| t.bbox_px), Some([42, 30, 54, 40]));
        // Less sure in every frame: no threat, however long the run.
        let less = [vec![(40, 0.95)], vec![(42, 0.95)], vec![(44, 0.95)]];
        assert!(run(&on, &less).iter().all(Option::is_none));
        // Under the key's probability, or farther than max_jump_norm (0.3 is 27 px here): none.
        assert!(run(&on, &[vec![(40, 0.995)], vec![(42, 0.8)]]).iter().all(Option::is_none));
        assert!(run(&on, &[vec![(40, 0.995)], vec![(100, 0.95)]]).iter().all(Option::is_none));
        // A sure blob with a less sure one beside it: the sure one continues, counted once.
        let got = run(&on, &[vec![(40, 0.995)], vec![(42, 0.995), (60, 0.95)]]);
        assert_eq!(got[1].as_ref().map(|t| t.bbox_px), Some([42, 30, 54, 40]));
        // With moving_run_extra_frames, a run with a less sure frame needs that many more;
        // a run of sure frames does not.
        assert_eq!(on.moving_run_extra_frames, 0, "off by default");
        let mut longer = on.clone();
        longer.moving_run_extra_frames = 1;
        let got = run(&longer, &[vec![(40, 0.995)], vec![(42, 0.95)], vec![(44, 0.95)]]);
        assert!(got[1].is_none(), "sure then less sure: one frame more");
        assert_eq!(got[2].as_ref().map(|t| t.bbox_px), Some([44, 30, 56, 40]));
        let got = run(&longer, &[vec![(40, 0.95)], vec![(42, 0.95)], vec![(44, 0.995)]]);
        assert!(got[1].is_none());
        assert_eq!(got[2].as_ref().map(|t| t.bbox_px), Some([44, 30, 56, 40]));
        let got = run(&longer, &[vec![(40, 0.995)], vec![(42, 0.995)]]);
        assert_eq!(got[1].as_ref().map(|t| t.bbox_px), Some([42, 30, 54, 40]), "sure only: as before");
    }

    #[test]
    fn a_blob_whose_flow_is_within_a_few_of_its_sigmas_is_left_out_with_min_independent_sigmas() {
        // Two blobs with the same flow across the epipolar direction, one far more uncertain:
        // a gate between their ratios keeps the certain one only.
        let cfg = Config::default_config();
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let mut f = flow_with_blob(0.0, None);
        paint(&mut f, 20..32, 20..32, (None, Some(6.0)));
        paint(&mut f, 80..92, 120..132, (None, Some(6.0)));
        for r in 20..32 {
            for c in 20..32 {
                f.sigma_u[r * f.width + c] = 1.2;
            }
        }
        let ratio = |b: &Candidate| b.mean_independent_px / b.mean_sigma_px;
        let both = blobs(&f, &k, &EGO, &cfg.detector);
        assert_eq!(both.len(), 2, "off by default: {both:?}");
        let (certain, uncertain) = if both[0].centre_px[0] < 80.0 {
            (&both[0], &both[1])
        } else {
            (&both[1], &both[0])
        };
        assert!(
            ratio(certain) > 1.5 * ratio(uncertain),
            "{} vs {}",
            ratio(certain),
            ratio(uncertain)
        );
        let mut d = cfg.detector.clone();
        d.min_independent_sigmas = 0.5 * (ratio(certain) + ratio(uncertain));
        let kept = blobs(&f, &k, &EGO, &d);
        assert_eq!(kept.len(), 1);
        assert!(kept[0].centre_px[0] < 80.0, "the certain blob: {:?}", kept[0].centre_px);
        d.min_independent_sigmas = 1.01 * ratio(certain);
        assert!(blobs(&f, &k, &EGO, &d).is_empty());
    }

    #[test]
    fn flow_off_the_epipolar_direction_by_a_share_of_its_length_is_estimation_error_with_relative_error() {
        // A near static surface whose estimated flow (15 px along the static direction) is off
        // by 3 px across it: 20 % of its length, more than `min_flow_rad_s` makes at 15 Hz.
        let cfg = Config::default_config();
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let mut f = flow_with_blob(0.0, None);
        paint(&mut f, 55..65, 95..105, (Some(-15.0), Some(3.0)));
        let mut d = cfg.detector.clone();
        assert!(candidate(&f, &k, &EGO, &d).is_some(), "without the allowance it is motion");
        d.relative_error = 0.3;
        assert!(candidate(&f, &k, &EGO, &d).is_none(), "20 % of the length is within 30 %");
        // A thrown ball's flow runs across the epipolar direction: the allowance keeps it.
        let ball = flow_with_blob(0.0, Some((100, 60)));
        assert!(candidate(&ball, &k, &EGO, &d).is_some());
    }

    #[test]
    fn flow_off_by_a_share_of_the_measured_flow_is_estimation_error_with_measured_relative_error() {
        // A turning camera: 20 px of flow, nearly all rotation, off by 4 px across the static
        // direction once the rotation is taken out. Against the derotated flow's length 4 px is
        // motion; against the 20 px the estimator had to find, it is within 30 %.
        let cfg = Config::default_config();
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let dt = 1.0 / 15.0;
        let ego = EgoMotion {
            velocity_cam_m_s: EGO.velocity_cam_m_s,
            omega_cam_rad_s: Vector3::new(0.0, -20.0 / (k.fx * dt), 0.0),
        };
        let mut f = flow_with_blob(0.0, None);
        let rot = |c: f64, r: f64| {
            let [du, dv] = ego.derotate(&k, c + 0.5, r + 0.5, 0.0, 0.0, dt);
            (-du, -dv)
        };
        for r in 0..f.height {
            for c in 0..f.width {
                let i = r * f.width + c;
                let (ru, rv) = rot(c as f64, r as f64);
                f.u[i] += ru as f32;
                f.v[i] += rv as f32;
            }
        }
        paint_add(&mut f, 55..65, 95..105, (0.0, 4.0));
        // The looming cue is off for estimated flow (and the rotation's flow varies across the
        // image).
        let mut d = cfg.for_flow(crate::flow::FlowKind::Onnx).detector;
        d.relative_error = 0.3;
        assert!(candidate(&f, &k, &ego, &d).is_some(), "against the derotated length it is motion");
        d.measured_relative_error = 0.3;
        assert!(candidate(&f, &k, &ego, &d).is_none(), "4 px of 20 px measured is within 30 %");
        // Without the rotation the same 4 px stay motion: the measured flow is short.
        let mut still = flow_with_blob(0.0, None);
        paint_add(&mut still, 55..65, 95..105, (0.0, 4.0));
        assert!(candidate(&still, &k, &EGO, &d).is_some());
    }

    #[test]
    fn flow_that_leaves_the_view_is_ignored_with_ignore_leaving_view() {
        // Near the bottom edge, 12 px of uncertain flow downward: it ends past the ignored
        // border, where the next frame holds no match for it.
        let cfg = Config::default_config();
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let mut leaving = flow_with_blob(0.0, None);
        paint(&mut leaving, 104..114, 75..85, (None, Some(12.0)));
        let mut d = cfg.detector.clone();
        assert!(!d.ignore_leaving_view, "off by default (the network's flow turns it on)");
        assert!(candidate(&leaving, &k, &EGO, &d).is_some(), "without the key it is motion");
        d.ignore_leaving_view = true;
        assert!(candidate(&leaving, &k, &EGO, &d).is_none(), "it leaves the view");
        // The same flow where it stays in view, and flow coming into view at the edge, remain.
        let mut inside = flow_with_blob(0.0, None);
        paint(&mut inside, 55..65, 75..85, (None, Some(12.0)));
        assert!(candidate(&inside, &k, &EGO, &d).is_some());
        let mut entering = flow_with_blob(0.0, None);
        paint(&mut entering, 104..114, 75..85, (None, Some(-12.0)));
        assert!(candidate(&entering, &k, &EGO, &d).is_some());
    }

    #[test]
    fn every_blob_is_reported_largest_first() {
        let cfg = Config::default_config();
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let mut f = flow_with_blob(0.0, Some((100, 60)));
        paint(&mut f, 20..24, 30..34, (None, Some(10.0)));
        let b = blobs(&f, &k, &EGO, &cfg.detector);
        assert_eq!(b.len(), 2, "{b:?}");
        assert_eq!(b[0].bbox_px, [95, 55, 105, 65]);
        assert_eq!(b[1].bbox_px, [30, 20, 34, 24]);
        assert!((b[0].area_fraction - 100.0 / 19200.0).abs() < 1e-12);
        assert!((b[0].centre_px[0] - 100.0).abs() < 1e-9 && (b[0].centre_px[1] - 60.0).abs() < 1e-9);
        assert!((b[0].flow_px[1] + 12.0).abs() < 1e-9 && (b[1].flow_px[1] - 10.0).abs() < 1e-9);
        assert!(b[0].coherence > 0.999 && (b[0].mean_sigma_px - 3.0).abs() < 1e-6);
        assert_eq!(candidate(&f, &k, &EGO, &cfg.detector), Some(b[0].clone()));
    }

    #[test]
    fn a_near_static_obstacle_is_not_a_threat() {
        // Large, uncertain flow, but along the direction the camera's own motion gives static
        // points: a near tree seen during a sideways move.
        let cfg = Config::default_config();
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let mut f = flow_with_blob(0.0, None);
        paint(&mut f, 55..65, 95..105, (Some(-15.0), None));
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

    /// Exact flow over `dt` for a camera translating at `v` (its own frame, no rotation)
    /// through a scene given by `hit`: for a normalised ray, the point it meets and that
    /// point's own velocity and an object id (2: moving). The moving object's rim gets sigma 3.
    fn exact_flow(k: &Intrinsics, v: Vector3<f64>, dt: f64, hit: impl Fn(Vector2<f64>) -> (Vector3<f64>, Vector3<f64>, u32)) -> FlowField {
        let (w, h) = (k.width, k.height);
        let mut f = FlowField::uniform(w, h, 1.0, dt, (0.0, 0.0), 0.1);
        let ids: Vec<u32> = (0..w * h)
            .map(|i| {
                let x = k.normalise((i % w) as f64 + 0.5, (i / w) as f64 + 0.5);
                let (p, vel, id) = hit(x);
                let q = p + (vel - v) * dt;
                f.u[i] = ((q.x / q.z - x.x) * k.fx) as f32;
                f.v[i] = ((q.y / q.z - x.y) * k.fy) as f32;
                id
            })
            .collect();
        // The rim of what moves (an occlusion boundary) is uncertain, as every flow source
        // marks it.
        for i in 0..w * h {
            let (c, r) = (i % w, i / w);
            let near: Vec<u32> = (r.saturating_sub(1)..(r + 2).min(h))
                .flat_map(|rr| (c.saturating_sub(1)..(c + 2).min(w)).map(move |cc| rr * w + cc))
                .map(|j| ids[j])
                .collect();
            if near.contains(&2) && near.iter().any(|id| *id != ids[i]) {
                f.sigma_u[i] = 3.0;
            }
        }
        f
    }

    /// A wall 4 m ahead, a floor 1 m below and a box face 1.2 m ahead on the left: static, with
    /// steps in depth (and flow) that are all certain. Id 0 far, 1 near.
    fn static_scene(x: Vector2<f64>) -> (Vector3<f64>, Vector3<f64>, u32) {
        let ray = Vector3::new(x.x, x.y, 1.0);
        let mut z = 4.0;
        let mut id = 0;
        if x.y > 0.0 && 1.0 / x.y < z {
            z = 1.0 / x.y;
        }
        if (-0.6..-0.2).contains(&x.x) && (-0.3..0.1).contains(&x.y) {
            z = 1.2;
            id = 1;
        }
        (ray * z, Vector3::zeros(), id)
    }

    /// A ball (id 2) of `radius` at `centre` moving at `velocity` (camera frame) in front of
    /// [`static_scene`].
    fn ball_before_static_scene(
        centre: Vector3<f64>,
        velocity: Vector3<f64>,
        radius: f64,
    ) -> impl Fn(Vector2<f64>) -> (Vector3<f64>, Vector3<f64>, u32) {
        move |x: Vector2<f64>| {
            let ray = Vector3::new(x.x, x.y, 1.0).normalize();
            let b = ray.dot(&centre);
            let disc = b * b - (centre.norm_squared() - radius * radius);
            if disc > 0.0 {
                (ray * (b - disc.sqrt()), velocity, 2)
            } else {
                static_scene(x)
            }
        }
    }

    #[test]
    fn flow_along_the_epipolar_direction_no_static_point_makes_is_motion_with_min_static_depth_m() {
        // Flying forward at 1 m/s; estimated flow, uncertain everywhere, without the looming
        // cue. A ball 3 m ahead above the focus of expansion rises at 3 m/s while it closes at
        // 4 m/s: its image runs up, along the static epipolar direction there, about 9.5 px a
        // frame, where a static point 0.3 m away would make 5.4 px.
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let v = Vector3::new(0.0, 0.0, 1.0);
        let ego = EgoMotion::translating(v);
        let dt = 1.0 / 15.0;
        let uncertain = |mut f: FlowField| {
            f.sigma_u.iter_mut().for_each(|s| *s = 3.0);
            f
        };
        let mut cfg = Config::default_config().for_flow(crate::flow::FlowKind::Onnx).detector;
        cfg.min_looming_per_s = 0.0;
        let scene = uncertain(exact_flow(&k, v, dt, static_scene));
        let rising = uncertain(exact_flow(
            &k,
            v,
            dt,
            ball_before_static_scene(Vector3::new(0.0, -0.6, 3.0), Vector3::new(0.0, -3.0, -4.0), 0.1),
        ));
        assert!(candidate(&scene, &k, &ego, &cfg).is_none(), "the static scene alone");
        assert!(
            candidate(&rising, &k, &ego, &cfg).is_none(),
            "no flow across the epipolar direction: missed"
        );
        cfg.min_static_depth_m = 0.3;
        assert!(candidate(&scene, &k, &ego, &cfg).is_none(), "nothing static is nearer than 1 m");
        let c = candidate(&rising, &k, &ego, &cfg).expect("faster outward than any static point");
        assert!(c.centre.x.abs() < 0.1 && (-0.25..-0.05).contains(&c.centre.y), "{:?}", c.centre);
        assert!(
            c.image_velocity.y < -0.3 && c.image_velocity.x.abs() < 0.3 * -c.image_velocity.y,
            "{:?}",
            c.image_velocity
        );
        // Below the focus of expansion the same rise runs toward it: no static point does that.
        let below = uncertain(exact_flow(
            &k,
            v,
            dt,
            ball_before_static_scene(Vector3::new(0.0, 0.3, 2.0), Vector3::new(0.0, -1.5, -4.0), 0.15),
        ));
        let c = candidate(&below, &k, &ego, &cfg).expect("flow toward the focus of expansion");
        assert!(c.centre.y > 0.05 && c.image_velocity.y < 0.0, "{c:?}");
        cfg.min_static_depth_m = 0.0;
        assert!(candidate(&below, &k, &ego, &cfg).is_none(), "without the key it is static");
    }

    #[test]
    fn a_blob_the_static_flow_explains_as_well_is_left_out_with_min_static_rejection() {
        // Camera moving right (static flow along -x): the textured background moves 2 px left.
        // A textured object moves 12 px up and its flow says so; elsewhere a textureless patch
        // has the same uncertain 12 px upward flow, a guess no image can check, and so has a
        // patch of the textured background, where the images fit it no better than the
        // nearest static flow (none).
        let (w, h) = (160, 120);
        let k = Intrinsics::from_hfov(w, h, 80.0);
        // Value noise: random grey levels every 3 px, interpolated in between.
        let cell = |i: usize, j: usize, salt: u64| {
            let mut z = (i as u64) << 32 ^ (j as u64) << 8 ^ salt;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            ((z ^ (z >> 31)) & 0xff) as f64
        };
        let texture = |x: usize, y: usize, salt: u64| {
            let (fx, fy) = (x as f64 / 3.0, y as f64 / 3.0);
            let (i, j) = (fx as usize, fy as usize);
            let (a, b) = (fx - i as f64, fy - j as f64);
            let top = cell(i, j, salt) * (1.0 - a) + cell(i + 1, j, salt) * a;
            let bottom = cell(i, j + 1, salt) * (1.0 - a) + cell(i + 1, j + 1, salt) * a;
            (top * (1.0 - b) + bottom * b) as u8
        };
        let object = |r: usize, c: usize| (55..65).contains(&r) && (95..105).contains(&c);
        let flat = |r: usize, c: usize| (25..95).contains(&r) && (10..60).contains(&c);
        let mut prev = vec![0u8; w * h];
        let mut next = vec![0u8; w * h];
        for r in 0..h {
            for c in 0..w {
                prev[r * w + c] = if object(r, c) { texture(c, r, 1) } else { texture(c, r, 0) };
                next[r * w + c] = texture(c + 2, r, 0);
                if flat(r, c) {
                    (prev[r * w + c], next[r * w + c]) = (128, 128);
                }
            }
        }
        for r in 55..65 {
            for c in 95..105 {
                next[(r - 12) * w + c] = texture(c, r, 1);
            }
        }
        let mut f = FlowField::uniform(w, h, 0.0, 1.0 / 15.0, (-2.0, 0.0), 0.1);
        paint(&mut f, 55..65, 95..105, (Some(0.0), Some(-12.0)));
        paint(&mut f, 50..60, 30..40, (Some(0.0), Some(-12.0)));
        paint(&mut f, 80..90, 130..140, (Some(0.0), Some(-12.0)));
        fn gray(d: &[u8], w: usize) -> Gray<'_> {
            Gray {
                width: w,
                height: d.len() / w,
                data: d,
            }
        }
        let images = Some((gray(&prev, w), gray(&next, w)));
        let mut cfg = Config::default_config().for_flow(crate::flow::FlowKind::Onnx).detector;
        let centres = |cfg: &DetectorConfig, images| {
            blobs_seen(&f, images, &k, &EGO, cfg)
                .iter()
                .map(|b| b.centre_px)
                .collect::<Vec<_>>()
        };
        assert_eq!(centres(&cfg, images).len(), 3, "off: all three are motion");
        let seen = blobs_seen(&f, images, &k, &EGO, &cfg);
        let rejection = |cx: f64| {
            seen.iter()
                .find(|b| (b.centre_px[0] - cx).abs() < 6.0)
                .map(|b| b.static_rejection)
                .unwrap()
        };
        let (moving, textureless, wrong) = (rejection(100.0), rejection(35.0), rejection(135.0));
        assert!(
            moving.unwrap() > 5.0 && textureless.is_none() && wrong.unwrap() < 1.5,
            "{moving:?} {textureless:?} {wrong:?}"
        );
        cfg.min_static_rejection = 2.0;
        let kept = centres(&cfg, images);
        assert_eq!(kept.len(), 1, "{kept:?}");
        assert!((kept[0][0] - 100.0).abs() < 1.0 && (kept[0][1] - 60.0).abs() < 1.0, "{kept:?}");
        assert_eq!(
            centres(&cfg, None).len(),
            3,
            "without the frames the key cannot judge and keeps all"
        );
    }

    #[test]
    fn an_object_thrown_straight_at_the_camera_is_a_candidate_though_its_image_barely_moves() {
        let cfg = Config::default_config().detector;
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        // Flying forward and a little right at 1 m/s.
        let v = Vector3::new(0.3, 0.0, 1.0);
        let ego = EgoMotion::translating(v);
        let dt = 0.05;
        // Static scenery alone, slanted floor and certain depth steps included: nothing.
        let still_scene = exact_flow(&k, v, dt, static_scene);
        let rate = looming_rate(&still_scene, &k, &ego, &derotated(&still_scene, &ego.derotator(&k, dt)), &cfg);
        let worst = rate.iter().filter(|r| r.is_finite()).fold(0.0f64, |m, r| m.max(r.abs()));
        assert!(
            worst < 0.1 * cfg.min_looming_per_s,
            "a static surface stretches as its depth says: {worst}"
        );
        assert!(candidate(&still_scene, &k, &ego, &cfg).is_none());
        // A ball 0.15 m in radius, 2 m away up and right, flying at the camera at 4 m/s along
        // its line of sight: its image stays put (its flow is as small as the scene's) but grows.
        let centre = Vector3::new(0.5, -0.3, 2.0);
        let flow = exact_flow(&k, v, dt, ball_before_static_scene(centre, v - centre.normalize() * 4.0, 0.15));
        let c = candidate(&flow, &k, &ego, &cfg).expect("the ball is a candidate");
        let seen = centre.xy() / centre.z;
        assert!((c.centre - seen).norm() < 0.05, "{:?} vs {seen:?}", c.centre);
        // Without the stretch test it is missed: its flow across the epipolar lines is small.
        let off = DetectorConfig {
            min_looming_per_s: 0.0,
            ..cfg.clone()
        };
        assert!(candidate(&flow, &k, &ego, &off).is_none());
    }

    #[test]
    fn a_far_looming_object_counts_with_its_uncertain_rim() {
        let cfg = Config::default_config().detector;
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let v = Vector3::new(0.0, 0.0, 1.0);
        let ego = EgoMotion::translating(v);
        let dt = 0.05;
        // A ball 0.11 m in radius, 3 m away up and right, flying at the camera at 4 m/s: a few
        // pixels across, its certain interior too small to be a candidate on its own.
        let centre = Vector3::new(0.6, -0.6, 3.0);
        let flow = exact_flow(&k, v, dt, ball_before_static_scene(centre, v - centre.normalize() * 4.0, 0.11));
        let d = derotated(&flow, &ego.derotator(&k, dt));
        let looming_px = looming(&flow, &k, &ego, &d, &cfg).iter().filter(|b| **b).count();
        let min_px = cfg.min_area_fraction * (k.width * k.height) as f64;
        assert!(looming_px > 0 && (looming_px as f64) < min_px, "{looming_px} looming pixels");
        // Its flow across the epipolar lines is too small to find it either.
        let off = DetectorConfig {
            min_looming_per_s: 0.0,
            ..cfg.clone()
        };
        assert!(candidate(&flow, &k, &ego, &off).is_none());
        // With the uncertain rim around the looming pixels, it is one.
        let uncertain = (0..k.width * k.height).filter(|i| flow.sigma(*i) > cfg.min_sigma_px as f32).count();
        let c = candidate(&flow, &k, &ego, &cfg)
            .unwrap_or_else(|| panic!("not a candidate: {looming_px} looming, {uncertain} uncertain pixels"));
        let seen = centre.xy() / centre.z;
        assert!((c.centre - seen).norm() < 0.03, "{:?} vs {seen:?}", c.centre);
        // The rim of a static depth step is not looming: nothing joins it.
        assert!(candidate(&exact_flow(&k, v, dt, static_scene), &k, &ego, &cfg).is_none());
    }
}
