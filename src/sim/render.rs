//! Ray-cast pinhole renderer: per frame the image, metric depth (along the optical axis) and
//! what each pixel sees; between two frames the exact optical flow (moving objects included)
//! and an occlusion mask.

use super::scene::Scene;
use crate::geometry::{Intrinsics, Pose};
use nalgebra::{Point3, Vector3};

/// One rendered frame.
#[derive(Clone, Debug)]
pub struct Frame {
    pub t: f64,
    pub pose: Pose,
    pub intrinsics: Intrinsics,
    /// Row-major, `channels` bytes a pixel (1 = grayscale, 3 = RGB); empty when not requested.
    pub image: Vec<u8>,
    pub channels: usize,
    /// Depth Z along the optical axis, metres (f32::INFINITY where nothing is hit).
    pub depth: Vec<f32>,
    /// Object index each pixel sees (u16::MAX = none) and the hit in that object's coordinates.
    pub object: Vec<u16>,
    pub local: Vec<[f32; 3]>,
    /// Each object's texture origin at render time (moving objects move it).
    pub origins: Vec<Point3<f64>>,
}

/// Exact flow from one frame to the next, pixels over the frame interval.
#[derive(Clone, Debug)]
pub struct TrueFlow {
    pub width: usize,
    pub height: usize,
    pub u: Vec<f32>,
    pub v: Vec<f32>,
    /// The point is hidden behind something nearer in the second frame.
    pub occluded: Vec<bool>,
    /// The point leaves the image (or has no surface) in the second frame.
    pub out_of_view: Vec<bool>,
    /// The flow is defined: the pixel sees a surface, and that point lies in front of the
    /// second camera (u, v are 0 where it is not).
    pub known: Vec<bool>,
}

/// Precomputed camera rays for one intrinsics.
#[derive(Clone, Debug)]
pub struct Renderer {
    pub intrinsics: Intrinsics,
    rays: Vec<Vector3<f64>>,
}

impl Renderer {
    pub fn new(intrinsics: Intrinsics) -> Self {
        let mut rays = Vec::with_capacity(intrinsics.width * intrinsics.height);
        for r in 0..intrinsics.height {
            for c in 0..intrinsics.width {
                rays.push(intrinsics.ray(c, r));
            }
        }
        Self { intrinsics, rays }
    }

    /// Screen rectangle (c0, r0, c1, r1), exclusive ends, that can contain the object.
    fn screen_rect(&self, pose: &Pose, bounds: Option<(Point3<f64>, Point3<f64>)>) -> (usize, usize, usize, usize) {
        let k = &self.intrinsics;
        let full = (0, 0, k.width, k.height);
        let Some((lo, hi)) = bounds else { return full };
        let (mut umin, mut umax, mut vmin, mut vmax) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for i in 0..8 {
            let p = Point3::new(
                if i & 1 == 0 { lo.x } else { hi.x },
                if i & 2 == 0 { lo.y } else { hi.y },
                if i & 4 == 0 { lo.z } else { hi.z },
            );
            let c = pose.world_to_camera(&p);
            if c.z < 0.05 {
                // Straddles the image plane: if the whole box is behind, skip it.
                let all_behind = (0..8).all(|j| {
                    let q = Point3::new(
                        if j & 1 == 0 { lo.x } else { hi.x },
                        if j & 2 == 0 { lo.y } else { hi.y },
                        if j & 4 == 0 { lo.z } else { hi.z },
                    );
                    pose.world_to_camera(&q).z < 0.0
                });
                return if all_behind { (0, 0, 0, 0) } else { full };
            }
            let px = k.project(&c).expect("in front");
            umin = umin.min(px.x);
            umax = umax.max(px.x);
            vmin = vmin.min(px.y);
            vmax = vmax.max(px.y);
        }
        let cl = |v: f64, n: usize| v.floor().clamp(0.0, n as f64) as usize;
        (
            cl(umin - 1.0, k.width),
            cl(vmin - 1.0, k.height),
            cl(umax + 2.0, k.width),
            cl(vmax + 2.0, k.height),
        )
    }

    /// Render the scene as seen from `pose` (the camera pose is derived from the body pose).
    pub fn render(&self, scene: &Scene, pose: &Pose, t: f64, want_image: bool, grayscale: bool) -> Frame {
        let k = &self.intrinsics;
        let n = k.width * k.height;
        let rot = pose.rot_world_from_camera();
        let fwd = rot * Vector3::z();
        let o = pose.position_ned_m;
        let world_rays: Vec<Vector3<f64>> = self.rays.iter().map(|r| rot * r).collect();
        let mut tbuf = vec![f64::INFINITY; n];
        let mut obj = vec![u16::MAX; n];
        for (oi, ob) in scene.objects.iter().enumerate() {
            let (c0, r0, c1, r1) = self.screen_rect(pose, ob.bounds);
            for r in r0..r1 {
                for c in c0..c1 {
                    let i = r * k.width + c;
                    if let Some(t) = ob.shape.intersect(&o, &world_rays[i]) {
                        if t < tbuf[i] {
                            tbuf[i] = t;
                            obj[i] = oi as u16;
                        }
                    }
                }
            }
        }
        let channels = if grayscale { 1 } else { 3 };
        let mut image = if want_image { vec![0u8; n * channels] } else { Vec::new() };
        let mut depth = vec![f32::INFINITY; n];
        let mut local = vec![[0f32; 3]; n];
        for i in 0..n {
            if obj[i] == u16::MAX {
                continue;
            }
            let ob = &scene.objects[obj[i] as usize];
            let p = o + world_rays[i] * tbuf[i];
            depth[i] = (tbuf[i] * world_rays[i].dot(&fwd)) as f32;
            let l = p - ob.origin;
            local[i] = [l.x as f32, l.y as f32, l.z as f32];
            if want_image {
                let seed = scene.texture_seed.wrapping_add(obj[i] as u64 * 104_729);
                let val = ob.texture.intensity(l, seed);
                if grayscale {
                    image[i] = (val * 255.0) as u8;
                } else {
                    let tint = ob.texture.tint();
                    for ch in 0..3 {
                        image[i * 3 + ch] = (val * tint[ch] * 255.0 / 0.95).min(255.0) as u8;
                    }
                }
            }
        }
        Frame {
            t,
            pose: *pose,
            intrinsics: *k,
            image,
            channels,
            depth,
            object: obj,
            local,
            origins: scene.objects.iter().map(|o| o.origin).collect(),
        }
    }
}

/// Exact flow of every pixel of `a` into frame `b`: each surface point seen in `a` is moved
/// with its object to `b`'s time and projected with `b`'s pose. Pixels whose point is out of
/// view are marked out of view; those hidden behind something nearer in `b`, occluded.
pub fn true_flow(a: &Frame, b: &Frame) -> TrueFlow {
    let k = &a.intrinsics;
    let n = k.width * k.height;
    let mut u = vec![0f32; n];
    let mut v = vec![0f32; n];
    let mut occluded = vec![false; n];
    let mut out_of_view = vec![true; n];
    let mut known = vec![false; n];
    let rot_b = b.pose.rot_world_from_camera().inverse();
    for r in 0..k.height {
        for c in 0..k.width {
            let i = r * k.width + c;
            let oi = a.object[i];
            if oi == u16::MAX {
                continue;
            }
            let l = a.local[i];
            let pw = b.origins[oi as usize] + Vector3::new(l[0] as f64, l[1] as f64, l[2] as f64);
            let pc = rot_b * (pw - b.pose.position_ned_m);
            let Some(px) = k.project(&pc) else { continue };
            known[i] = true;
            u[i] = (px.x - (c as f64 + 0.5)) as f32;
            v[i] = (px.y - (r as f64 + 0.5)) as f32;
            let (cb, rb) = (px.x.floor(), px.y.floor());
            if cb < 0.0 || rb < 0.0 || cb >= k.width as f64 || rb >= k.height as f64 {
                continue;
            }
            out_of_view[i] = false;
            let j = rb as usize * k.width + cb as usize;
            let zb = b.depth[j] as f64;
            occluded[i] = zb < pc.z - (0.03 * pc.z + 0.03);
        }
    }
    TrueFlow {
        width: k.width,
        height: k.height,
        u,
        v,
        occluded,
        out_of_view,
        known,
    }
}

/// Per pixel of `a`, whether it sees an object that moved between `a` and `b` (its texture
/// origin differs): the independent motion a perfect motion head would mark, as the dataset's
/// `moving.png` does. The simulator's `sim.oracle_motion` ablation feeds it to the detector.
pub fn moving_mask(a: &Frame, b: &Frame) -> Vec<bool> {
    a.object
        .iter()
        .map(|&o| o != u16::MAX && a.origins.get(o as usize) != b.origins.get(o as usize))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{attitude_from_accel, camera_angular_velocity, motion_field, rot_body_from_camera};
    use crate::sim::scenario::Texture;
    use crate::sim::scene::{Category, Object, Shape};
    use nalgebra::{Rotation3, UnitQuaternion};

    fn plane_scene() -> Scene {
        Scene {
            objects: vec![Object {
                shape: Shape::Plane {
                    normal: Vector3::new(-1.0, 0.0, 0.0),
                    offset: -5.0,
                },
                texture: Texture::Rock,
                category: Category::Boundary,
                origin: Point3::origin(),
                bounds: None,
            }],
            throws: vec![],
            texture_seed: 1,
            length_m: 10.0,
            width_m: 10.0,
            height_m: 10.0,
        }
    }

    #[test]
    fn renderer_flow_equals_the_analytic_motion_field_on_a_plane() {
        let k = Intrinsics::from_hfov(80, 60, 80.0);
        let r = Renderer::new(k);
        let scene = plane_scene();
        let a = Pose::new(Point3::new(0.0, 0.0, -1.0), attitude_from_accel(&Vector3::zeros(), 0.0));
        let dt = 1e-3;
        let v_cam = Vector3::new(0.4, -0.2, 1.0);
        let w_cam = Vector3::new(0.3, -0.5, 0.2);
        let rwc_a = a.rot_world_from_camera();
        let rwc_b = rwc_a * Rotation3::new(w_cam * dt);
        let b = Pose::new(
            a.position_ned_m + rwc_a * (v_cam * dt),
            UnitQuaternion::from_rotation_matrix(&(rwc_b * rot_body_from_camera().inverse())),
        );
        let wc = camera_angular_velocity(&a, &b, dt);
        assert!((wc - w_cam).norm() < 1e-9, "gyro helper recovers the rate: {wc:?}");
        let fa = r.render(&scene, &a, 0.0, false, true);
        let fb = r.render(&scene, &b, dt, false, true);
        let tf = true_flow(&fa, &fb);
        let mut checked = 0;
        for row in (0..k.height).step_by(7) {
            for col in (0..k.width).step_by(7) {
                let i = row * k.width + col;
                let n = k.normalise(col as f64 + 0.5, row as f64 + 0.5);
                let m = motion_field(n.x, n.y, fa.depth[i] as f64, &v_cam, &w_cam);
                let (eu, ev) = (m.x * k.fx * dt, m.y * k.fy * dt);
                let err = (tf.u[i] as f64 - eu).hypot(tf.v[i] as f64 - ev);
                assert!(
                    err < 0.02 * eu.hypot(ev) + 1e-4,
                    "pixel ({col},{row}): {} {} vs {eu} {ev}",
                    tf.u[i],
                    tf.v[i]
                );
                assert!(!tf.occluded[i] && !tf.out_of_view[i]);
                checked += 1;
            }
        }
        assert!(checked > 50);
    }

    #[test]
    fn the_moving_mask_marks_the_pixels_of_an_object_that_moved_and_nothing_else() {
        let k = Intrinsics::from_hfov(64, 48, 90.0);
        let r = Renderer::new(k);
        let mut scene = plane_scene();
        let ball = |c: Point3<f64>| Object {
            shape: Shape::Sphere { centre: c, r: 0.5 },
            texture: Texture::Leather,
            category: Category::Dynamic,
            origin: c,
            bounds: Some((c - Vector3::repeat(0.5), c + Vector3::repeat(0.5))),
        };
        scene.objects.push(ball(Point3::new(3.0, 0.0, -1.0)));
        let pose = Pose::new(Point3::new(0.0, 0.0, -1.0), attitude_from_accel(&Vector3::zeros(), 0.0));
        let fa = r.render(&scene, &pose, 0.0, false, true);
        let still = r.render(&scene, &pose, 0.05, false, true);
        assert!(moving_mask(&fa, &still).iter().all(|m| !m), "nothing moved");
        scene.objects[1] = ball(Point3::new(2.9, 0.1, -1.0));
        let fb = r.render(&scene, &pose, 0.05, false, true);
        let mask = moving_mask(&fa, &fb);
        let on_ball = fa.object.iter().filter(|&&o| o == 1).count();
        assert!(on_ball > 20, "the ball is in view: {on_ball} px");
        for (i, &m) in mask.iter().enumerate() {
            assert_eq!(m, fa.object[i] == 1, "pixel {i}");
        }
    }

    #[test]
    fn depth_is_along_the_optical_axis() {
        let k = Intrinsics::from_hfov(64, 48, 90.0);
        let f = Renderer::new(k).render(
            &plane_scene(),
            &Pose::new(Point3::new(0.0, 0.0, -1.0), attitude_from_accel(&Vector3::zeros(), 0.0)),
            0.0,
            true,
            true,
        );
        // A fronto-parallel plane 5 m ahead: depth 5 everywhere.
        assert!(f.depth.iter().all(|z| (z - 5.0).abs() < 1e-4));
        assert!(f.image.iter().any(|&p| p > 128) && f.image.iter().any(|&p| p < 128), "textured");
    }
}
