//! Free space (paper Sec. III-A): after a sideways exploratory move, flow magnitude is
//! inversely proportional to depth (Eq. 1 with V_z = 0, small rotation), so the largest
//! connected region of *low* flow is the farthest open space. Flow that the uncertainty marks
//! unreliable is not counted as free.
//!
//! The target is taken from the region's distance transform rather than its centroid (which can
//! fall outside a non-convex gap): of the pixels at least `centre_depth_fraction` as deep inside
//! the region as its deepest point, the one nearest the image centre. For a small, far gap that
//! is its middle; when the region already surrounds the optical axis (open space, or a gap the
//! vehicle is about to pass) it is the axis itself, so the vehicle does not wander.

use super::EgoMotion;
use crate::config::FreeSpaceConfig;
use crate::flow::FlowField;
use crate::geometry::Intrinsics;
use nalgebra::Vector2;
use opencv::core::{Mat, Point, Vector, CV_8U};
use opencv::imgproc;
use opencv::prelude::*;

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FreeSpace {
    /// Time of the flow it was found in.
    pub t: f64,
    /// Centre in normalised image coordinates (0, 0 = optical axis).
    pub centre: Vector2<f64>,
    /// Centre in pixels of the flow image.
    pub centre_px: [f64; 2],
    pub area_fraction: f64,
    /// Radius of the largest disc inside the region, pixels and normalised units.
    pub inner_radius_px: f64,
    pub inner_radius_norm: f64,
    /// Outer contour of the region, pixels.
    pub contour: Vec<[i32; 2]>,
    /// Flow threshold used, pixels over the frame interval.
    pub threshold_px: f64,
    /// Depth of the obstacles framing the region, from their flow and the lateral speed; None
    /// when the camera barely moved sideways.
    pub boundary_depth_m: Option<f64>,
}

#[derive(Debug, thiserror::Error)]
pub enum FreeSpaceError {
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}

/// Pixel-flow threshold below which a pixel is free: the flow a point at `clear_distance_m`
/// makes when the camera moves sideways at `lateral_speed_m_s` for one frame interval.
pub fn threshold_px(k: &Intrinsics, lateral_speed_m_s: f64, dt_s: f64, cfg: &FreeSpaceConfig) -> f64 {
    k.fx * lateral_speed_m_s.max(cfg.min_lateral_speed_m_s) * dt_s / cfg.clear_distance_m
}

/// Flow magnitude per pixel with the gyro's rotational flow removed (when `derotate`).
pub fn derotated_magnitude(flow: &FlowField, k: &Intrinsics, ego: &EgoMotion, derotate: bool) -> Vec<f64> {
    let w = flow.width;
    let rot = ego.derotator(k, flow.dt_s);
    (0..flow.width * flow.height)
        .map(|i| {
            let (u, v) = (flow.u[i] as f64, flow.v[i] as f64);
            let [u, v] = if derotate {
                rot.apply((i % w) as f64 + 0.5, (i / w) as f64 + 0.5, u, v)
            } else {
                [u, v]
            };
            (u * u + v * v).sqrt()
        })
        .collect()
}

/// The free-space mask: 255 where free. A pixel is free when its flow is below the larger of
/// the metric threshold and `relative_fraction` of the flow at `relative_percentile` (the
/// second keeps what lies well behind a near wall, seen through its gap, free) and it is either
/// certain or a thin uncertain seam inside certain free space, away from high flow.
pub fn free_mask(flow: &FlowField, mag: &[f64], thresh_px: f64, cfg: &FreeSpaceConfig) -> (Vec<u8>, f64) {
    let step = (mag.len() / 4000).max(1);
    let mut sample: Vec<f64> = mag.iter().step_by(step).copied().collect();
    let idx = ((sample.len() as f64 * cfg.relative_percentile) as usize).min(sample.len().saturating_sub(1));
    let (_, p, _) = sample.select_nth_unstable_by(idx, |a, b| a.total_cmp(b));
    let thresh = thresh_px.max(cfg.relative_fraction * *p);
    let high: Vec<bool> = mag.iter().map(|&m| m >= thresh).collect();
    let certain: Vec<bool> = (0..mag.len()).map(|i| (flow.sigma(i) as f64) < cfg.max_sigma_px).collect();
    let certain_free: Vec<bool> = (0..mag.len()).map(|i| certain[i] && !high[i]).collect();
    let r = cfg.uncertain_obstacle_reach_px as usize;
    let near_high = dilate(&high, flow.width, flow.height, r);
    let near_free = dilate(&certain_free, flow.width, flow.height, r);
    let mask = (0..mag.len())
        .map(|i| {
            // Uncertain low flow is free only as a thin seam inside reliable free space (a
            // motion boundary between two far surfaces), never next to high flow and never as
            // a wide unreliable patch.
            let seam = !certain[i] && !high[i] && near_free[i] && !near_high[i];
            if certain_free[i] || seam {
                255
            } else {
                0
            }
        })
        .collect();
    (mask, thresh)
}

/// Square dilation of a boolean image by `r` pixels: true where a true pixel lies within `r`
/// pixels in both x and y (separable: rows, then columns).
pub(crate) fn dilate(m: &[bool], w: usize, h: usize, r: usize) -> Vec<bool> {
    // Along one line: true where a true element lies within r, from the distance to the last
    // true element seen going forward, then going back.
    let line = |src: &[bool], out: &mut [bool]| {
        let mut since = usize::MAX;
        for (o, &s) in out.iter_mut().zip(src) {
            since = if s { 0 } else { since.saturating_add(1) };
            *o = since <= r;
        }
        since = usize::MAX;
        for (o, &s) in out.iter_mut().zip(src).rev() {
            since = if s { 0 } else { since.saturating_add(1) };
            *o |= since <= r;
        }
    };
    let mut rows = vec![false; m.len()];
    for (src, out) in m.chunks_exact(w).zip(rows.chunks_exact_mut(w)) {
        line(src, out);
    }
    // Columns, a whole row at a time: rows since the last true pixel of each column.
    let mut out = vec![false; m.len()];
    let mut since = vec![usize::MAX; w];
    for rr in 0..h {
        let (src, dst) = (&rows[rr * w..(rr + 1) * w], &mut out[rr * w..(rr + 1) * w]);
        for ((s, &t), o) in since.iter_mut().zip(src).zip(dst) {
            *s = if t { 0 } else { s.saturating_add(1) };
            *o = *s <= r;
        }
    }
    since.fill(usize::MAX);
    for rr in (0..h).rev() {
        let (src, dst) = (&rows[rr * w..(rr + 1) * w], &mut out[rr * w..(rr + 1) * w]);
        for ((s, &t), o) in since.iter_mut().zip(src).zip(dst) {
            *s = if t { 0 } else { s.saturating_add(1) };
            *o |= *s <= r;
        }
    }
    out
}

/// Derotated flow summed over the frames of one sustained sideways move (the exploratory
/// move): the flow across the whole move, as if from one frame pair that many frames apart.
/// Per frame, the translational flow of a point 3 m off is about half a pixel at 160 x 120 and
/// exploration speed, the size of an estimator's error; summed over `accumulate_frames` frames
/// it is several pixels, while independent errors grow only with the square root (the flow
/// network's are not independent: they repeat from frame to frame, models/MODEL_CARD.md). The
/// sum starts again when the camera's sideways velocity turns (more than 45 degrees) or drops
/// below `min_lateral_speed_m_s`, or when a frame is missing ([`Accumulator::reset`]).
#[derive(Clone, Debug, Default)]
pub struct Accumulator {
    /// Per frame: derotated flow, its sigma squared, the interval and the camera's translation
    /// over it (camera frame, m).
    frames: std::collections::VecDeque<Accumulated>,
}

#[derive(Clone, Debug)]
struct Accumulated {
    t: f64,
    dt_s: f64,
    u: Vec<f32>,
    v: Vec<f32>,
    var_u: Vec<f32>,
    var_v: Vec<f32>,
    translation_m: nalgebra::Vector3<f64>,
}

impl Accumulator {
    pub fn reset(&mut self) {
        self.frames.clear();
    }

    /// Frames in the present sum.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Add one frame's flow and return the summed field (valid at this frame's time, over the
    /// summed interval, rotation removed, sigma the root of the mean variance) with the mean
    /// motion over it (no rotation). With `accumulate_frames` 1 it is this frame's flow,
    /// derotated.
    pub fn push(&mut self, flow: &FlowField, k: &Intrinsics, ego: &EgoMotion, cfg: &FreeSpaceConfig) -> (FlowField, EgoMotion) {
        let n = flow.width * flow.height;
        let lateral = |t: &nalgebra::Vector3<f64>| Vector2::new(t.x, t.y);
        let translation_m = ego.velocity_cam_m_s * flow.dt_s;
        let moving = ego.lateral_speed_m_s() >= cfg.min_lateral_speed_m_s;
        let same_size = self.frames.front().is_none_or(|f| f.u.len() == n);
        let along = self.frames.iter().map(|f| lateral(&f.translation_m)).sum::<Vector2<f64>>();
        let turned = along.norm() > 0.0 && lateral(&translation_m).angle(&along) > std::f64::consts::FRAC_PI_4;
        if !moving || !same_size || turned {
            self.frames.clear();
        }
        let rot = ego.derotator(k, flow.dt_s);
        let w = flow.width;
        let (mut u, mut v) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for i in 0..n {
            let [du, dv] = if cfg.derotate {
                rot.apply((i % w) as f64 + 0.5, (i / w) as f64 + 0.5, flow.u[i] as f64, flow.v[i] as f64)
            } else {
                [flow.u[i] as f64, flow.v[i] as f64]
            };
            u.push(du as f32);
            v.push(dv as f32);
        }
        self.frames.push_back(Accumulated {
            t: flow.t,
            dt_s: flow.dt_s,
            u,
            v,
            var_u: flow.sigma_u.iter().map(|s| s * s).collect(),
            var_v: flow.sigma_v.iter().map(|s| s * s).collect(),
            translation_m,
        });
        while self.frames.len() > cfg.accumulate_frames.max(1) as usize {
            self.frames.pop_front();
        }
        let m = self.frames.len() as f32;
        let mut out = FlowField::uniform(flow.width, flow.height, flow.t, 0.0, (0.0, 0.0), 0.0);
        let mut translation = nalgebra::Vector3::zeros();
        for f in &self.frames {
            out.dt_s += f.dt_s;
            translation += f.translation_m;
            for i in 0..n {
                out.u[i] += f.u[i];
                out.v[i] += f.v[i];
                out.sigma_u[i] += f.var_u[i] / m;
                out.sigma_v[i] += f.var_v[i] / m;
            }
        }
        debug_assert!(self.frames.back().is_some_and(|f| f.t == flow.t));
        out.sigma_u.iter_mut().chain(out.sigma_v.iter_mut()).for_each(|s| *s = s.sqrt());
        let ego = EgoMotion::translating(translation / out.dt_s);
        (out, ego)
    }
}

/// Image sectors, by direction from the image centre: sector `i` covers directions (x right,
/// y down) from -180 + 45 i to -135 + 45 i degrees.
pub const SECTORS: usize = 8;

/// The sector an image-plane direction points into.
pub fn sector_of(dx: f64, dy: f64) -> usize {
    let a = dy.atan2(dx) + std::f64::consts::PI;
    ((a / (2.0 * std::f64::consts::PI / SECTORS as f64)) as usize).min(SECTORS - 1)
}

/// Fraction of each sector (outside a small central disc) that is not free: how much near
/// stuff lies in each direction.
pub fn blocked_sectors(mask: &[u8], w: usize, h: usize) -> [f64; SECTORS] {
    let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
    let r0 = 0.1 * w as f64;
    let mut n = [0usize; SECTORS];
    let mut blocked = [0usize; SECTORS];
    for r in 0..h {
        for c in 0..w {
            let (dx, dy) = (c as f64 + 0.5 - cx, r as f64 + 0.5 - cy);
            if dx * dx + dy * dy < r0 * r0 {
                continue;
            }
            let s = sector_fast(dx, dy);
            n[s] += 1;
            blocked[s] += usize::from(mask[r * w + c] == 0);
        }
    }
    std::array::from_fn(|i| blocked[i] as f64 / n[i].max(1) as f64)
}

/// [`sector_of`] without the arctangent, by comparisons; on or within rounding of a sector
/// boundary it defers to [`sector_of`], so the two always agree.
fn sector_fast(dx: f64, dy: f64) -> usize {
    let (ax, ay) = (dx.abs(), dy.abs());
    let tol = 1e-9 * (ax + ay);
    if ax <= tol || ay <= tol || (ax - ay).abs() <= tol {
        return sector_of(dx, dy);
    }
    // Sectors 0..3 have y < 0 (directions -180..0 deg), 4..7 have y > 0.
    let steep = dy.abs() > dx.abs();
    match (dy > 0.0, dx > 0.0, steep) {
        (false, false, false) => 0,
        (false, false, true) => 1,
        (false, true, true) => 2,
        (false, true, false) => 3,
        (true, true, false) => 4,
        (true, true, true) => 5,
        (true, false, true) => 6,
        (true, false, false) => 7,
    }
}

/// Find the largest free region. `lateral_speed_m_s` is the camera's speed in its own x-y
/// plane during the frame interval (from telemetry).
pub fn find(flow: &FlowField, k: &Intrinsics, ego: &EgoMotion, cfg: &FreeSpaceConfig) -> Result<Option<FreeSpace>, FreeSpaceError> {
    analyse(flow, k, ego, cfg).map(|(f, _)| f)
}

/// [`find`], and the fraction of each image sector that is not free ([`blocked_sectors`]).
pub fn analyse(
    flow: &FlowField,
    k: &Intrinsics,
    ego: &EgoMotion,
    cfg: &FreeSpaceConfig,
) -> Result<(Option<FreeSpace>, [f64; SECTORS]), FreeSpaceError> {
    let mag = derotated_magnitude(flow, k, ego, cfg.derotate);
    let (mask, thresh) = free_mask(flow, &mag, threshold_px(k, ego.lateral_speed_m_s(), flow.dt_s, cfg), cfg);
    let sectors = blocked_sectors(&mask, flow.width, flow.height);
    Ok((region(flow, k, ego, cfg, &mask, &mag, thresh)?, sectors))
}

/// The largest free region of `mask`, its target and the depth of what frames it.
fn region(
    flow: &FlowField,
    k: &Intrinsics,
    ego: &EgoMotion,
    cfg: &FreeSpaceConfig,
    mask: &[u8],
    mag: &[f64],
    thresh: f64,
) -> Result<Option<FreeSpace>, FreeSpaceError> {
    let (w, h) = (flow.width as i32, flow.height as i32);
    let m = Mat::new_rows_cols_with_data(h, w, mask)?;
    // Remove speckle: open with a 3x3 kernel.
    let kernel = imgproc::get_structuring_element(imgproc::MORPH_RECT, opencv::core::Size::new(3, 3), Point::new(-1, -1))?;
    let mut opened = Mat::default();
    imgproc::morphology_ex(
        &m,
        &mut opened,
        imgproc::MORPH_OPEN,
        &kernel,
        Point::new(-1, -1),
        1,
        opencv::core::BORDER_CONSTANT,
        opencv::core::Scalar::all(0.0),
    )?;
    let mut labels = Mat::default();
    let mut stats = Mat::default();
    let mut centroids = Mat::default();
    let n = imgproc::connected_components_with_stats(&opened, &mut labels, &mut stats, &mut centroids, 8, opencv::core::CV_32S)?;
    let mut best = None;
    for l in 1..n {
        let area = *stats.at_2d::<i32>(l, imgproc::CC_STAT_AREA)?;
        if best.is_none_or(|(_, a)| area > a) {
            best = Some((l, area));
        }
    }
    let Some((label, area)) = best else { return Ok(None) };
    let area_fraction = area as f64 / (w * h) as f64;
    if area_fraction < cfg.min_area_fraction {
        return Ok(None);
    }
    // Region mask padded by one pixel of obstacle, so the image border counts as a boundary.
    let lab = labels.data_typed::<i32>()?;
    let (pw, ph) = (w + 2, h + 2);
    let mut region = vec![0u8; (pw * ph) as usize];
    for r in 0..h {
        for c in 0..w {
            if lab[(r * w + c) as usize] == label {
                region[((r + 1) * pw + c + 1) as usize] = 255;
            }
        }
    }
    // Depth of what frames the region, from the flow just outside it and the known lateral
    // speed (the scale the exploratory move buys): the median over a 2-pixel ring.
    let in_region: Vec<bool> = lab.iter().map(|&l| l == label).collect();
    let near_region = dilate(&in_region, w as usize, h as usize, 2);
    let ring: Vec<f32> = (0..(w * h) as usize)
        .filter(|&i| !in_region[i] && mask[i] == 0 && near_region[i] && mag[i] > 0.0)
        .map(|i| mag[i] as f32)
        .collect();
    let lateral = ego.lateral_speed_m_s();
    let boundary_depth_m =
        (!ring.is_empty() && lateral >= cfg.min_lateral_speed_m_s).then(|| k.fx * lateral * flow.dt_s / super::median(ring) as f64);
    let rm = Mat::new_rows_cols_with_data(ph, pw, &region)?;
    let mut dist = Mat::default();
    imgproc::distance_transform(&rm, &mut dist, imgproc::DIST_L2, 3, opencv::core::CV_32F)?;
    let d = dist.data_typed::<f32>()?;
    let bd = d.iter().copied().fold(0f32, f32::max);
    // Nearest sufficiently deep pixel to the image centre.
    let need = bd * cfg.centre_depth_fraction as f32;
    let (icx, icy) = (k.cx - 0.5 + 1.0, k.cy - 0.5 + 1.0);
    let (mut ti, mut td) = (0usize, f64::INFINITY);
    for (i, &v) in d.iter().enumerate() {
        if v >= need {
            let (x, y) = ((i as i32 % pw) as f64, (i as i32 / pw) as f64);
            let dd = (x - icx).powi(2) + (y - icy).powi(2);
            if dd < td {
                td = dd;
                ti = i;
            }
        }
    }
    let (cc, cr) = ((ti as i32 % pw) - 1, (ti as i32 / pw) - 1);
    let mut contours: Vector<Vector<Point>> = Vector::new();
    let mut rm8 = Mat::default();
    rm.convert_to(&mut rm8, CV_8U, 1.0, 0.0)?;
    imgproc::find_contours(
        &rm8,
        &mut contours,
        imgproc::RETR_EXTERNAL,
        imgproc::CHAIN_APPROX_SIMPLE,
        Point::new(-1, -1),
    )?;
    let contour = contours
        .iter()
        .max_by(|a, b| a.len().cmp(&b.len()))
        .map(|c| c.iter().map(|p| [p.x, p.y]).collect())
        .unwrap_or_default();
    let centre_px = [cc as f64 + 0.5, cr as f64 + 0.5];
    Ok(Some(FreeSpace {
        t: flow.t,
        centre: k.normalise(centre_px[0], centre_px[1]),
        centre_px,
        area_fraction,
        inner_radius_px: bd as f64,
        inner_radius_norm: bd as f64 / k.fx,
        contour,
        threshold_px: thresh,
        boundary_depth_m,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use nalgebra::Vector3;

    #[test]
    fn fast_sectors_agree_with_the_arctangent_everywhere() {
        // The perception grid, a larger one with diagonal ties, and off-grid directions.
        for (w, h) in [(160usize, 120usize), (64, 64)] {
            for r in 0..h {
                for c in 0..w {
                    let (dx, dy) = (c as f64 + 0.5 - w as f64 / 2.0, r as f64 + 0.5 - h as f64 / 2.0);
                    assert_eq!(sector_fast(dx, dy), sector_of(dx, dy), "({dx}, {dy})");
                }
            }
        }
        for i in 0..3600 {
            let a = (i as f64 * 0.1).to_radians();
            let (dx, dy) = (a.cos() * 7.3, a.sin() * 7.3);
            assert_eq!(sector_fast(dx, dy), sector_of(dx, dy), "{} deg", i as f64 * 0.1);
        }
        assert_eq!(sector_fast(0.0, 0.0), sector_of(0.0, 0.0));
    }

    #[test]
    fn dilation_marks_exactly_the_pixels_within_r_of_a_true_one() {
        let (w, h) = (23, 17);
        // A deterministic scatter of true pixels, some at the borders.
        let m: Vec<bool> = (0..w * h).map(|i| (i * 7919 + 13) % 37 == 0 || i == 0 || i == w * h - 1).collect();
        for r in [0usize, 1, 2, 5] {
            let got = dilate(&m, w, h, r);
            for y in 0..h {
                for x in 0..w {
                    let want = (0..h).any(|yy| (0..w).any(|xx| m[yy * w + xx] && xx.abs_diff(x) <= r && yy.abs_diff(y) <= r));
                    assert_eq!(got[y * w + x], want, "r {r} at ({x}, {y})");
                }
            }
        }
        assert!(dilate(&vec![false; w * h], w, h, 3).iter().all(|&b| !b));
    }

    /// Synthetic flow: everything near (large flow) except a free disc at (cx, cy) and a smaller
    /// one elsewhere; one region of unreliable low flow that must not count.
    fn synthetic(w: usize, h: usize) -> FlowField {
        let n = w * h;
        let mut f = FlowField {
            width: w,
            height: h,
            t: 1.0,
            dt_s: 0.1,
            u: vec![5.0; n],
            v: vec![0.0; n],
            sigma_u: vec![0.1; n],
            sigma_v: vec![0.1; n],
            moving: Vec::new(),
        };
        for r in 0..h {
            for c in 0..w {
                let i = r * w + c;
                let d = |x: f64, y: f64| ((c as f64 - x).powi(2) + (r as f64 - y).powi(2)).sqrt();
                if d(110.0, 40.0) < 25.0 || d(30.0, 90.0) < 12.0 {
                    f.u[i] = 0.2;
                }
                // Low flow but unreliable: the biggest low-flow area, yet not free.
                if c < 60 && r < 50 {
                    f.u[i] = 0.1;
                    f.sigma_u[i] = 5.0;
                }
            }
        }
        f
    }

    #[test]
    fn picks_the_largest_reliable_low_flow_region() {
        let cfg = Config::default_config();
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let f = synthetic(160, 120);
        let fs = find(
            &f,
            &k,
            &EgoMotion {
                velocity_cam_m_s: Vector3::new(0.4, 0.0, 0.0),
                omega_cam_rad_s: Vector3::zeros(),
            },
            &cfg.free_space,
        )
        .unwrap()
        .expect("found");
        // Inside the big disc (radius 25 at (110.5, 40.5)), within the deep core (30 % of the
        // radius), on the side toward the image centre.
        let off = (fs.centre_px[0] - 110.5).hypot(fs.centre_px[1] - 40.5);
        assert!(off <= 0.3 * 25.0 + 1.5, "{:?}", fs.centre_px);
        assert!(fs.centre_px[0] < 110.5 && fs.centre_px[1] > 40.5, "{:?}", fs.centre_px);
        assert!(fs.centre.x > 0.0 && fs.centre.y < 0.0, "right of and above the optical axis");
        assert!(fs.inner_radius_px > 20.0);
        assert!(!fs.contour.is_empty());
    }

    #[test]
    fn a_thin_uncertain_seam_between_far_surfaces_stays_free_but_not_next_to_near_ones() {
        let cfg = Config::default_config().free_space;
        let (w, h) = (160, 120);
        let mut f = near_everywhere();
        // A free rectangle with a 2-pixel uncertain seam down its middle (low flow both sides).
        for r in 20..100 {
            for c in 40..120 {
                f.u[r * w + c] = 0.1;
                if c == 79 || c == 80 {
                    f.sigma_u[r * w + c] = 5.0;
                }
            }
            // The rectangle's left rim is uncertain too, next to the near (9 px) flow.
            f.u[r * w + 40] = 0.1;
            f.sigma_u[r * w + 40] = 5.0;
        }
        let mag: Vec<f64> = (0..w * h).map(|i| f.magnitude(i) as f64).collect();
        let (mask, _) = free_mask(&f, &mag, 1.0, &cfg);
        assert_eq!(mask[50 * w + 79], 255, "seam between far surfaces is free");
        assert_eq!(mask[50 * w + 40], 0, "uncertain rim next to near flow is an obstacle");
        assert_eq!(mask[50 * w + 60], 255);
        assert_eq!(mask[50 * w + 10], 0);
        let strict = FreeSpaceConfig {
            uncertain_obstacle_reach_px: 0,
            ..cfg
        };
        let (mask, _) = free_mask(&f, &mag, 1.0, &strict);
        assert_eq!(mask[50 * w + 79], 0, "reach 0: every uncertain pixel is an obstacle");
    }

    /// 160x120 flow of 9 px everywhere, reliable: everything is near.
    fn near_everywhere() -> FlowField {
        let n = 160 * 120;
        FlowField {
            width: 160,
            height: 120,
            t: 0.0,
            dt_s: 0.1,
            u: vec![9.0; n],
            v: vec![0.0; n],
            sigma_u: vec![0.1; n],
            sigma_v: vec![0.1; n],
            moving: Vec::new(),
        }
    }

    #[test]
    fn target_is_the_optical_axis_when_the_region_surrounds_it() {
        let cfg = Config::default_config();
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let mut f = near_everywhere();
        for r in 10..110 {
            for c in 20..150 {
                f.u[r * 160 + c] = 0.1;
            }
        }
        let ego = EgoMotion {
            velocity_cam_m_s: Vector3::new(0.4, 0.0, 0.0),
            omega_cam_rad_s: Vector3::zeros(),
        };
        let fs = find(&f, &k, &ego, &cfg.free_space).unwrap().expect("found");
        assert!(fs.centre.norm() < 0.02, "{:?}", fs.centre);
    }

    #[test]
    fn no_free_space_when_everything_is_near() {
        let cfg = Config::default_config();
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let f = near_everywhere();
        assert!(find(
            &f,
            &k,
            &EgoMotion {
                velocity_cam_m_s: Vector3::new(0.4, 0.0, 0.0),
                omega_cam_rad_s: Vector3::zeros()
            },
            &cfg.free_space
        )
        .unwrap()
        .is_none());
    }

    /// One frame of a camera moving sideways at `vx` m/s for `dt` s past a near wall (left
    /// half, 1 m) and far background (right half, 10 m), with independent noise of `noise` px.
    fn wall_and_far(k: &Intrinsics, vx: f64, dt: f64, noise: f64, rng: &mut crate::sim::rng::Rng, t: f64) -> FlowField {
        let (w, h) = (k.width, k.height);
        let mut f = FlowField::uniform(w, h, t, dt, (0.0, 0.0), 0.1);
        for i in 0..w * h {
            let z = if i % w < w / 2 { 1.0 } else { 10.0 };
            // Static flow of a sideways move: -fx vx dt / Z (paper Eq. 1, no rotation).
            f.u[i] = (-k.fx * vx * dt / z + noise * rng.range(-1.7, 1.7)) as f32;
            f.v[i] = (noise * rng.range(-1.7, 1.7)) as f32;
        }
        f
    }

    #[test]
    fn summed_flow_spans_the_whole_move_and_restarts_when_the_move_turns_or_stops() {
        let k = Intrinsics::from_hfov(40, 30, 80.0);
        let mut cfg = Config::default_config().free_space;
        cfg.accumulate_frames = 4;
        let mut rng = crate::sim::rng::Rng::new(3);
        let ego = |vx: f64| EgoMotion::translating(Vector3::new(vx, 0.0, 0.0));
        let mut acc = Accumulator::default();
        let dt = 0.05;
        let mut sum_u0 = 0.0;
        for n in 1..=6 {
            let f = wall_and_far(&k, 0.3, dt, 0.0, &mut rng, n as f64 * dt);
            let (s, e) = acc.push(&f, &k, &ego(0.3), &cfg);
            let frames = n.min(4);
            assert_eq!(acc.len(), frames);
            assert!((s.dt_s - frames as f64 * dt).abs() < 1e-12, "{}", s.dt_s);
            assert_eq!(s.t, f.t);
            assert!((e.velocity_cam_m_s.x - 0.3).abs() < 1e-12);
            // The near wall's flow, summed: frames times one frame's.
            sum_u0 = s.u[0];
            assert!((s.u[0] - frames as f32 * f.u[0]).abs() < 1e-5, "{} against {}", s.u[0], f.u[0]);
            assert!((s.sigma(0) - 0.1).abs() < 1e-6, "root mean variance of equal sigmas");
        }
        assert!(sum_u0 < -1.4, "four frames of 0.36 px: {sum_u0}");
        // The move reverses: the sum starts again.
        let f = wall_and_far(&k, -0.3, dt, 0.0, &mut rng, 0.4);
        let (s, _) = acc.push(&f, &k, &ego(-0.3), &cfg);
        assert_eq!(acc.len(), 1);
        assert_eq!(s.u, f.u);
        // Too slow to tell depth: starts again too.
        acc.push(&f, &k, &ego(-0.3), &cfg);
        assert_eq!(acc.len(), 2);
        acc.push(&f, &k, &ego(-0.01), &cfg);
        assert_eq!(acc.len(), 1);
        // A field of another size starts again.
        let small = FlowField::uniform(20, 15, 0.5, dt, (0.0, 0.0), 0.1);
        acc.push(&small, &Intrinsics::from_hfov(20, 15, 80.0), &ego(-0.3), &cfg);
        assert_eq!(acc.len(), 1);
        acc.reset();
        assert!(acc.is_empty());
    }

    #[test]
    fn summed_flow_finds_the_far_half_that_one_noisy_frame_loses() {
        // Per frame the far half moves 0.07 px and the wall 0.7 px, with noise of 0.3 px a
        // component (an estimator's per-frame error at sub-pixel flow).
        let k = Intrinsics::from_hfov(80, 60, 80.0);
        let cfg_for = |n: u32| {
            let mut c = Config::default_config().free_space;
            c.accumulate_frames = n;
            c
        };
        let far_share = |cfg: &FreeSpaceConfig| {
            let mut rng = crate::sim::rng::Rng::new(11);
            let mut acc = Accumulator::default();
            let ego = EgoMotion::translating(Vector3::new(0.3, 0.0, 0.0));
            let mut last = None;
            for n in 0..8 {
                let f = wall_and_far(&k, 0.3, 0.05, 0.3, &mut rng, n as f64 * 0.05);
                let (s, e) = acc.push(&f, &k, &ego, cfg);
                let mag = derotated_magnitude(&s, &k, &e, false);
                let (mask, _) = free_mask(&s, &mag, threshold_px(&k, e.lateral_speed_m_s(), s.dt_s, cfg), cfg);
                last = Some(mask);
            }
            let mask = last.unwrap();
            let (w, h) = (k.width, k.height);
            let right = (0..w * h).filter(|&i| i % w >= w / 2 && mask[i] == 255).count() as f64 / (w * h / 2) as f64;
            let left = (0..w * h).filter(|&i| i % w < w / 2 && mask[i] == 255).count() as f64 / (w * h / 2) as f64;
            (right, left)
        };
        let (right8, left8) = far_share(&cfg_for(8));
        let (right1, left1) = far_share(&cfg_for(1));
        assert!(right8 > 0.9 && left8 < 0.05, "summed over 8 frames: far {right8}, wall {left8}");
        assert!(
            right1 < 0.9 && left1 > 0.1,
            "one frame is lost in its noise: far {right1}, wall {left1}"
        );
    }
}
