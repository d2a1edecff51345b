//! Depth of near points from flow parallax, for MinNav's short [`super::memory`].
//!
//! With the rotation removed, a static point at normalised image position x moves by
//! d = (x T_z - T_x, y T_z - T_y) / (Z - T_z) over a frame interval in which the camera
//! translates by T (its own frame): exact for a pure translation, so
//! Z = T_z + |a|^2 / (a . d) with a = (x T_z - T_x, y T_z - T_y). It is trusted only where
//! the translation makes enough flow to tell (`min_parallax_px` at `range_m`, and
//! `min_parallax_sigmas` times the flow's sigma there), the flow is certain and points the way
//! the translation says (a moving object's flow does not).

use super::EgoMotion;
use crate::config::MemoryConfig;
use crate::flow::FlowField;
use crate::geometry::Intrinsics;
use nalgebra::Vector3;

/// Near points of one flow field, in the camera frame of its first frame (metres).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct NearPoints {
    /// Time of the flow's first frame: the camera pose the points are relative to.
    pub t: f64,
    pub points_cam: Vec<[f32; 3]>,
    /// How far the flow sees along each sampled pixel's ray, to forget remembered points it
    /// sees through (`memory.clear_margin_m` > 0).
    pub view: Option<DepthView>,
}

/// The least depth each sampled pixel's flow allows, from the same frame interval as the near
/// points: where the parallax tells, the depth for the inverse depth plus `clear_sigmas` of its
/// uncertainty; elsewhere (too little translation, uncertain flow, flow no static point makes)
/// nothing.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthView {
    pub intrinsics: Intrinsics,
    pub stride_px: usize,
    /// Samples across and down: pixel (c, r) is sample (c / stride, r / stride).
    pub cols: usize,
    pub rows: usize,
    /// The camera's translation over the interval, its own frame at the first frame (m).
    pub translation_m: Vector3<f64>,
    /// Upper bound on 1 / (Z - T_z) per sample, row-major; NaN where the flow tells nothing.
    pub max_inverse_depth: Vec<f32>,
}

impl DepthView {
    /// Whether the flow sees at least `margin_m` beyond the point `p_cam` (camera frame of the
    /// interval's first frame): false where it tells nothing.
    pub fn sees_beyond(&self, p_cam: &Vector3<f64>, margin_m: f64) -> bool {
        let Some(px) = self.intrinsics.project(p_cam) else {
            return false;
        };
        if px.x < 0.0 || px.y < 0.0 {
            return false;
        }
        let (c, r) = (px.x as usize / self.stride_px, px.y as usize / self.stride_px);
        if c >= self.cols || r >= self.rows {
            return false;
        }
        let rho = self.max_inverse_depth[r * self.cols + c] as f64;
        let beyond = p_cam.z + margin_m - self.translation_m.z;
        rho.is_finite() && beyond > 0.0 && rho < 1.0 / beyond
    }
}

/// Points nearer than `cfg.range_m` whose depth the flow tells, every `stride_px`-th pixel;
/// pixels inside `exclude_px` boxes (`[c0, r0, c1, r1]`, a moving object) are left out, and so
/// is flow with sigma over `max_sigma_px`.
pub fn near_points(
    flow: &FlowField,
    k: &Intrinsics,
    ego: &EgoMotion,
    cfg: &MemoryConfig,
    max_sigma_px: f64,
    exclude_px: &[[usize; 4]],
) -> NearPoints {
    let t = flow.t - flow.dt_s;
    let tr = ego.velocity_cam_m_s * flow.dt_s;
    let mut points_cam = Vec::new();
    if !tr.iter().all(|v| v.is_finite()) {
        return NearPoints { t, points_cam, view: None };
    }
    let rot = ego.derotator(k, flow.dt_s);
    let min_cos = cfg.max_direction_error_deg.to_radians().cos();
    let stride = cfg.stride_px.max(1);
    let (cols, rows) = (flow.width.div_ceil(stride), flow.height.div_ceil(stride));
    let mut view = (cfg.clear_margin_m > 0.0).then(|| DepthView {
        intrinsics: *k,
        stride_px: stride,
        cols,
        rows,
        translation_m: tr,
        max_inverse_depth: vec![f32::NAN; cols * rows],
    });
    let tan_dir = cfg.max_direction_error_deg.to_radians().tan();
    for r in (0..flow.height).step_by(stride) {
        for c in (0..flow.width).step_by(stride) {
            if exclude_px.iter().any(|b| c >= b[0] && c <= b[2] && r >= b[1] && r <= b[3]) {
                continue;
            }
            let i = r * flow.width + c;
            let sigma = flow.sigma(i) as f64;
            if sigma > max_sigma_px {
                continue;
            }
            let (u, v) = (c as f64 + 0.5, r as f64 + 0.5);
            let [du, dv] = rot.apply(u, v, flow.u[i] as f64, flow.v[i] as f64);
            let x = k.normalise(u, v);
            // Expected displacement direction (normalised units, times depth).
            let a = nalgebra::Vector2::new(x.x * tr.z - tr.x, x.y * tr.z - tr.y);
            let d = nalgebra::Vector2::new(du / k.fx, dv / k.fy);
            let (na, nd) = (a.norm(), d.norm());
            // Too little translation here to tell a point at range_m from one at infinity.
            if na * k.fx / cfg.range_m < cfg.min_parallax_px.max(cfg.min_parallax_sigmas * sigma) {
                continue;
            }
            let ad = a.dot(&d);
            if let Some(v) = view.as_mut() {
                // Along the translation's direction, the inverse depth and its uncertainty; flow
                // across it beyond what that uncertainty and the direction allowance explain is
                // no static point (a far one's flow is all noise: its direction says nothing).
                let (along, across) = (ad / na, (a.x * d.y - a.y * d.x).abs() / na);
                let s = cfg.clear_sigmas * sigma / k.fx;
                if across <= s + tan_dir * along.abs() {
                    v.max_inverse_depth[(r / stride) * cols + c / stride] = ((along.max(0.0) + s) / na) as f32;
                }
            }
            if nd < 1e-9 {
                continue;
            }
            if ad <= 0.0 || ad < min_cos * na * nd {
                continue;
            }
            let z = tr.z + na * na / ad;
            if z > 0.05 && z < cfg.range_m {
                let p = Vector3::new(x.x * z, x.y * z, z);
                points_cam.push([p.x as f32, p.y as f32, p.z as f32]);
            }
        }
    }
    NearPoints { t, points_cam, view }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    fn zeros(w: usize, h: usize, dt: f64) -> FlowField {
        FlowField::uniform(w, h, 1.0, dt, (0.0, 0.0), 0.05)
    }

    /// Flow of a fronto-parallel plane at `z_m` for camera translation `v` (m/s), exact.
    fn plane_flow(k: &Intrinsics, z_m: f64, v: Vector3<f64>, dt: f64) -> FlowField {
        let (w, h) = (k.width, k.height);
        let mut f = zeros(w, h, dt);
        let tr = v * dt;
        for r in 0..h {
            for c in 0..w {
                let x = k.normalise(c as f64 + 0.5, r as f64 + 0.5);
                let p = Vector3::new(x.x * z_m, x.y * z_m, z_m) - tr;
                let i = r * w + c;
                f.u[i] = ((p.x / p.z - x.x) * k.fx) as f32;
                f.v[i] = ((p.y / p.z - x.y) * k.fy) as f32;
            }
        }
        f
    }

    #[test]
    fn a_plane_seen_while_moving_sideways_or_forward_is_at_its_depth() {
        let cfg = Config::default_config().memory;
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        for v in [
            Vector3::new(0.3, 0.1, 0.0),
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(0.3, 0.0, 1.0),
        ] {
            let ego = EgoMotion::translating(v);
            let near = near_points(&plane_flow(&k, 1.2, v, 0.05), &k, &ego, &cfg, 1.5, &[]);
            assert!(near.points_cam.len() > 100, "{v:?}: {} points", near.points_cam.len());
            assert!(near.points_cam.iter().all(|p| (p[2] - 1.2).abs() < 1e-3), "{v:?}");
            // Beyond range: nothing.
            let far = near_points(&plane_flow(&k, 3.0, v, 0.05), &k, &ego, &cfg, 1.5, &[]);
            assert!(far.points_cam.is_empty(), "{v:?}");
        }
    }

    #[test]
    fn the_depth_view_sees_beyond_points_in_front_of_the_surface_only() {
        let mut cfg = Config::default_config().memory;
        cfg.clear_margin_m = 0.3;
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let v = Vector3::new(0.3, 0.1, 0.0);
        let ego = EgoMotion::translating(v);
        let near = near_points(&plane_flow(&k, 3.0, v, 0.05), &k, &ego, &cfg, 1.5, &[]);
        let view = near.view.expect("a view when clear_margin_m > 0");
        let on_axis = |z: f64| Vector3::new(0.1 * z, -0.05 * z, z);
        assert!(view.sees_beyond(&on_axis(1.0), cfg.clear_margin_m));
        assert!(view.sees_beyond(&on_axis(2.0), cfg.clear_margin_m));
        // Within the margin of the surface, or of its sigmas (0.5 px of parallax here, and
        // 2 x 0.05 px: at least 2.5 m), or behind it: kept.
        assert!(!view.sees_beyond(&on_axis(2.3), cfg.clear_margin_m));
        assert!(!view.sees_beyond(&on_axis(2.9), cfg.clear_margin_m));
        assert!(!view.sees_beyond(&on_axis(4.0), cfg.clear_margin_m));
        // Behind the camera or outside the image: nothing told.
        assert!(!view.sees_beyond(&Vector3::new(0.0, 0.0, -1.0), 0.3));
        assert!(!view.sees_beyond(&Vector3::new(3.0, 0.0, 1.0), 0.3));
        // With a 0.5 px sigma the flow allows the surface as near as 1 m (0.5 + 2 x 0.5 px):
        // a 2 m point is no longer seen beyond, a 0.5 m one still is.
        let mut unsure = plane_flow(&k, 3.0, v, 0.05);
        unsure.sigma_u.iter_mut().for_each(|s| *s = 0.5);
        unsure.sigma_v.iter_mut().for_each(|s| *s = 0.5);
        let view = near_points(&unsure, &k, &ego, &cfg, 1.5, &[]).view.unwrap();
        assert!(!view.sees_beyond(&on_axis(2.0), cfg.clear_margin_m));
        assert!(view.sees_beyond(&on_axis(0.5), cfg.clear_margin_m));
        // Flow no static point makes (across the translation), or no translation: nothing told.
        let mut across = plane_flow(&k, 3.0, v, 0.05);
        across.v.iter_mut().for_each(|x| *x += 3.0);
        let view = near_points(&across, &k, &ego, &cfg, 1.5, &[]).view.unwrap();
        assert!(!view.sees_beyond(&on_axis(1.0), cfg.clear_margin_m));
        let still = EgoMotion::translating(Vector3::zeros());
        let view = near_points(&zeros(160, 120, 0.05), &k, &still, &cfg, 1.5, &[]).view.unwrap();
        assert!(view.max_inverse_depth.iter().all(|r| r.is_nan()));
        // Off by default: no view.
        let plain = Config::default_config().memory;
        assert!(near_points(&plane_flow(&k, 3.0, v, 0.05), &k, &ego, &plain, 1.5, &[])
            .view
            .is_none());
    }

    #[test]
    fn flow_against_the_ego_motion_or_uncertain_or_excluded_is_no_point() {
        let cfg = Config::default_config().memory;
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        let v = Vector3::new(0.3, 0.0, 0.0);
        let ego = EgoMotion::translating(v);
        // An object moving with the camera's motion (its flow points the other way).
        let mut f = plane_flow(&k, 1.0, v, 0.05);
        f.u.iter_mut().for_each(|u| *u = -*u);
        assert!(near_points(&f, &k, &ego, &cfg, 1.5, &[]).points_cam.is_empty());
        let mut f = plane_flow(&k, 1.0, v, 0.05);
        f.sigma_u.iter_mut().for_each(|s| *s = 3.0);
        assert!(near_points(&f, &k, &ego, &cfg, 1.5, &[]).points_cam.is_empty());
        let f = plane_flow(&k, 1.0, v, 0.05);
        assert!(near_points(&f, &k, &ego, &cfg, 1.5, &[[0, 0, 159, 119]]).points_cam.is_empty());
        // Hovering: no parallax, no points.
        let still = EgoMotion::translating(Vector3::zeros());
        assert!(near_points(&zeros(160, 120, 0.05), &k, &still, &cfg, 1.5, &[])
            .points_cam
            .is_empty());
    }
}
