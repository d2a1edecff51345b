//! Free space (paper Sec. III-A): after a sideways exploratory move, flow magnitude is
//! inversely proportional to depth (Eq. 1 with V_z = 0, small rotation), so the largest
//! connected region of *low* flow is the farthest open space. Flow that the uncertainty marks
//! unreliable is not counted as free. The region's centre is its deepest interior point (the
//! maximum of its distance transform), which stays inside non-convex gaps where a centroid
//! might not.

use crate::config::FreeSpaceConfig;
use crate::flow::FlowField;
use crate::geometry::Intrinsics;
use nalgebra::Vector2;
use opencv::core::{Mat, Point, Vector, CV_8U};
use opencv::imgproc;
use opencv::prelude::*;

#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct FreeSpace {
    /// Time of the flow it was found in.
    pub t: f64,
    /// Centre in normalised image coordinates (0, 0 = optical axis).
    pub centre: Vector2<f64>,
    /// Centre in pixels of the flow image.
    pub centre_px: [f64; 2],
    pub area_fraction: f64,
    /// Radius of the largest disc inside the region, pixels.
    pub inner_radius_px: f64,
    /// Outer contour of the region, pixels.
    pub contour: Vec<[i32; 2]>,
    /// Flow threshold used, pixels over the frame interval.
    pub threshold_px: f64,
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

/// The free-space mask: 255 where free.
pub fn free_mask(flow: &FlowField, thresh_px: f64, cfg: &FreeSpaceConfig) -> Vec<u8> {
    (0..flow.width * flow.height)
        .map(|i| {
            let free = (flow.magnitude(i) as f64) < thresh_px && (flow.sigma(i) as f64) < cfg.max_sigma_px;
            if free {
                255
            } else {
                0
            }
        })
        .collect()
}

/// Find the largest free region. `lateral_speed_m_s` is the camera's speed in its own x-y
/// plane during the frame interval (from telemetry).
pub fn find(flow: &FlowField, k: &Intrinsics, lateral_speed_m_s: f64, cfg: &FreeSpaceConfig) -> Result<Option<FreeSpace>, FreeSpaceError> {
    let thresh = threshold_px(k, lateral_speed_m_s, flow.dt_s, cfg);
    let mask = free_mask(flow, thresh, cfg);
    let (w, h) = (flow.width as i32, flow.height as i32);
    let m = Mat::new_rows_cols_with_data(h, w, &mask)?;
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
    let rm = Mat::new_rows_cols_with_data(ph, pw, &region)?;
    let mut dist = Mat::default();
    imgproc::distance_transform(&rm, &mut dist, imgproc::DIST_L2, 3, opencv::core::CV_32F)?;
    let d = dist.data_typed::<f32>()?;
    let (mut bi, mut bd) = (0usize, -1f32);
    for (i, &v) in d.iter().enumerate() {
        if v > bd {
            bd = v;
            bi = i;
        }
    }
    let (cc, cr) = ((bi as i32 % pw) - 1, (bi as i32 / pw) - 1);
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
        contour,
        threshold_px: thresh,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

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
        let fs = find(&f, &k, 0.4, &cfg.free_space).unwrap().expect("found");
        assert!(
            (fs.centre_px[0] - 110.5).abs() <= 2.0 && (fs.centre_px[1] - 40.5).abs() <= 2.0,
            "{:?}",
            fs.centre_px
        );
        assert!(fs.centre.x > 0.0 && fs.centre.y < 0.0, "right of and above the optical axis");
        assert!(fs.inner_radius_px > 20.0);
        assert!(!fs.contour.is_empty());
    }

    #[test]
    fn no_free_space_when_everything_is_near() {
        let cfg = Config::default_config();
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let n = 160 * 120;
        let f = FlowField {
            width: 160,
            height: 120,
            t: 0.0,
            dt_s: 0.1,
            u: vec![9.0; n],
            v: vec![0.0; n],
            sigma_u: vec![0.1; n],
            sigma_v: vec![0.1; n],
        };
        assert!(find(&f, &k, 0.4, &cfg.free_space).unwrap().is_none());
    }
}
