//! Depth of near points from flow parallax, for MinNav's short [`super::memory`].
//!
//! With the rotation removed, a static point at normalised image position x moves by
//! d = (x T_z - T_x, y T_z - T_y) / (Z - T_z) over a frame interval in which the camera
//! translates by T (its own frame): exact for a pure translation, so
//! Z = T_z + |a|^2 / (a . d) with a = (x T_z - T_x, y T_z - T_y). It is trusted only where
//! the translation makes enough flow to tell (`min_parallax_px` at `range_m`), the flow is
//! certain and points the way the translation says (a moving object's flow does not).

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
        return NearPoints { t, points_cam };
    }
    let rot = ego.derotator(k, flow.dt_s);
    let min_cos = cfg.max_direction_error_deg.to_radians().cos();
    let stride = cfg.stride_px.max(1);
    for r in (0..flow.height).step_by(stride) {
        for c in (0..flow.width).step_by(stride) {
            if exclude_px.iter().any(|b| c >= b[0] && c <= b[2] && r >= b[1] && r <= b[3]) {
                continue;
            }
            let i = r * flow.width + c;
            if flow.sigma(i) as f64 > max_sigma_px {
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
            if na * k.fx / cfg.range_m < cfg.min_parallax_px || nd < 1e-9 {
                continue;
            }
            let ad = a.dot(&d);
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
    NearPoints { t, points_cam }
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
