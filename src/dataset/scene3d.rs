//! 3-D pairs from the simulator: a random scenario's corridor (trees, boxes, gap walls, nets,
//! floor), a camera pose inside it, and a random ego-motion over one to three camera intervals
//! like the navigator's moves: exploration (slow diagonal), alignment (sideways), forward,
//! dodge (fast, strongly tilting) and turns, with the tilt a quadrotor takes when it
//! accelerates; plus independently moving balls and boxes. Flow and occlusion are the
//! renderer's exact ones ([`crate::sim::render::true_flow`]).
//!
//! A [`Move::Creep`] pair is the closed loop's commonest interval: hover or a slow move over one
//! frame, with the little tilt change that goes with it, so most of its static flow is under a
//! pixel (at 160x120, where the simulator's perception runs, the free-space threshold at the
//! exploration's 0.3 m/s is fx * 0.3 * 0.05 / 3 m = 0.48 px). The other classes give flow of
//! several pixels and more.

use super::Sample;
use crate::geometry::{attitude_from_accel, heading_to_ned, Intrinsics, Pose, GRAVITY_M_S2};
use crate::sim::render::{true_flow, Frame, Renderer};
use crate::sim::rng::Rng;
use crate::sim::scenario::{Scenario, Texture};
use crate::sim::scene::{Category, Object, Scene, Shape};
use nalgebra::{Point3, Vector3};

/// Camera frame interval of the simulator (camera.rate_hz = 20).
const FRAME_INTERVAL_S: f64 = 0.05;
/// Largest displacement of a moving object between the two frames (9 m/s over one interval).
const MAX_OBJECT_STEP_M: f64 = 0.45;

/// The ego-motion classes, as the navigator and the dodge produce them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Move {
    Explore,
    Align,
    Forward,
    Dodge,
    Turn,
    Random,
    /// Hover or a slow move (up to 0.4 m/s) over one interval, the navigator's settle, explore
    /// and align phases between frames: static flow mostly under a pixel.
    Creep,
    /// The navigator's forward leg over one interval: 0.6 to 1.4 m/s straight ahead, level,
    /// past static scenery only (unless the pair is also an approach or far-throw pair). Far walls near the
    /// focus of expansion then make almost no flow, which an estimator must not mistake for
    /// motion.
    Cruise,
}

/// Which class a pair's motion and objects come from ([`setup`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PairKind {
    /// A [`Move::Creep`] motion.
    pub creep: bool,
    /// A [`Move::Cruise`] motion (with `creep` too: creep).
    pub cruise: bool,
    /// At least one moving object, all thrown at the camera.
    pub approach: bool,
    /// The camera before or in a gap wall's hole, looking through it, as the navigator passes
    /// one: the hole's rim, where the far scene shows behind the near wall, is static however
    /// much its flow differs from the wall's (where the scenario has a gap wall).
    pub pass: bool,
    /// At least one moving object, all thrown at the camera as the closed loop's throws come
    /// into view from afar: 0.1 to 0.15 m in radius (half an edge), 1.6 to 5 m away, at 2 to
    /// 5 m/s (with `approach` or without it). The small far objects a detector sees least.
    pub far: bool,
    /// One to three balls and boxes of the thrown objects' sizes and textures lying still on
    /// the floor, below points in the first camera's view, as the closed loop's throws lie once
    /// they land: not moving, however much they look like what is thrown.
    pub resting: bool,
}

/// A camera position before a gap wall's hole (or up to 0.3 m into it), within 0.7 of the way
/// from its centre to its rim, where the scene has a gap wall.
fn before_a_hole(rng: &mut Rng, scene: &Scene) -> Option<Point3<f64>> {
    let walls: Vec<(f64, &Vec<[f64; 2]>)> = scene
        .objects
        .iter()
        .filter_map(|o| match &o.shape {
            Shape::Wall { x, hole, .. } if !hole.is_empty() => Some((*x, hole)),
            _ => None,
        })
        .collect();
    if walls.is_empty() {
        return None;
    }
    let (x, hole) = walls[rng.index(walls.len())];
    let n = hole.len() as f64;
    let (yc, hc) = (
        hole.iter().map(|p| p[0]).sum::<f64>() / n,
        hole.iter().map(|p| p[1]).sum::<f64>() / n,
    );
    let rim = hole[rng.index(hole.len())];
    let f = rng.range(0.0, 0.7);
    Some(Point3::new(
        x - rng.range(-0.3, 2.5),
        yc + f * (rim[0] - yc),
        -(hc + f * (rim[1] - hc)),
    ))
}

/// Everything needed to render and check one pair.
pub struct Setup {
    pub scene_a: Scene,
    pub scene_b: Scene,
    pub pose_a: Pose,
    pub pose_b: Pose,
    pub dt_s: f64,
    pub movement: Move,
}

fn gauss(rng: &mut Rng) -> f64 {
    // Irwin-Hall approximation (deterministic, cheap).
    (0..6).map(|_| rng.unit()).sum::<f64>() - 3.0
}

/// A moving ball or box somewhere in the first camera's view, and its displacement;
/// `approach`: thrown at the camera (within about 8 degrees of the line of sight), as the
/// closed loop's throws come, whose image grows where it is; `far`: thrown so, and the size,
/// distance and speed of the closed loop's throws seen from afar ([`PairKind::far`]). Each
/// draws as many numbers either way, so the pairs that are not far stay as they were.
fn moving_object(rng: &mut Rng, pose: &Pose, k: &Intrinsics, dt: f64, approach: bool, far: bool) -> (Object, Vector3<f64>) {
    let approach = approach || far;
    let (c, r) = (rng.range(0.1, 0.9) * k.width as f64, rng.range(0.1, 0.9) * k.height as f64);
    let n = k.normalise(c, r);
    let z = if far { rng.range(1.6, 5.0) } else { rng.range(0.7, 5.0) };
    let p = pose.position_ned_m + pose.camera_vec_to_world(&Vector3::new(n.x * z, n.y * z, z));
    let size = if far { rng.range(0.1, 0.15) } else { rng.range(0.08, 0.3) };
    let random = Vector3::new(gauss(rng), gauss(rng), gauss(rng) * 0.5).normalize();
    let dir = if approach {
        ((pose.position_ned_m - p).normalize() + random * 0.15).normalize()
    } else {
        random
    };
    let speed = if far { rng.range(2.0, 5.0) } else { rng.range(1.0, 9.0) };
    let g = Vector3::new(0.0, 0.0, GRAVITY_M_S2);
    // At most MAX_OBJECT_STEP_M between the frames: faster objects over skipped frames would
    // leave the image and only add flow no estimator can match.
    let disp = dir * (speed * dt).min(MAX_OBJECT_STEP_M) + 0.5 * g * dt * dt;
    let texture = [Texture::Leather, Texture::Cardboard, Texture::Rock, Texture::Bark][rng.index(4)];
    let shape = if rng.unit() < 0.5 {
        Shape::Sphere { centre: p, r: size }
    } else {
        Shape::Obb {
            centre: p,
            half: Vector3::new(size, size * rng.range(0.6, 1.4), size * rng.range(0.6, 1.4)),
            yaw: rng.range(-3.1, 3.1),
        }
    };
    let h = Vector3::repeat(size * 1.5);
    (
        Object {
            shape,
            texture,
            category: Category::Dynamic,
            origin: p,
            bounds: Some((p - h, p + h)),
        },
        disp,
    )
}

/// A ball or box as [`moving_object`] draws one, lying still on the floor where the ray of a
/// point in the lower part of the first camera's view meets it within 5 m, inside the corridor and in
/// sight of the camera (of up to four such points, the first; else the last on the floor, else below
/// where it was drawn: `PairKind::resting`).
fn resting_object(rng: &mut Rng, pose: &Pose, k: &Intrinsics, scene: &Scene) -> Object {
    let (o, _) = moving_object(rng, pose, k, FRAME_INTERVAL_S, false, false);
    let half_h = o.shape.half_height();
    let cam = pose.position_ned_m;
    // NED: the floor is z = 0, so the centre lies half its height above it.
    let mut at = Point3::new(o.origin.x, o.origin.y, -half_h);
    for _ in 0..4 {
        let n = k.normalise(rng.range(0.1, 0.9) * k.width as f64, rng.range(0.6, 0.95) * k.height as f64);
        let ray = pose.camera_vec_to_world(&Vector3::new(n.x, n.y, 1.0));
        let t = (-half_h - cam.z) / ray.z;
        if ray.z > 1e-6 && t * ray.norm() <= 5.0 {
            at = cam + ray * t;
            // Inside the corridor (not behind its walls) and in sight.
            if scene.distance(&at).0 > 0.5 * half_h && scene.line_of_sight(&cam, &at) {
                break;
            }
        }
    }
    shifted(&o, at - o.origin)
}

fn shifted(o: &Object, d: Vector3<f64>) -> Object {
    let mut o = o.clone();
    match &mut o.shape {
        Shape::Sphere { centre, .. } | Shape::Obb { centre, .. } => *centre += d,
        _ => {}
    }
    o.origin += d;
    o.bounds = o.bounds.map(|(a, b)| (a + d, b + d));
    o
}

/// A random pose, motion and set of moving objects, of the class `kind` names (else one of the
/// ego-motion classes other than creep and cruise).
pub fn setup(rng: &mut Rng, k: &Intrinsics, kind: PairKind) -> Setup {
    let PairKind {
        creep,
        cruise,
        approach,
        pass,
        far,
        resting,
    } = kind;
    let cruise = cruise && !creep;
    let scenario = Scenario::generate(rng.next_u64());
    let mut scene = Scene::from_scenario(&scenario);
    // The scenario's thrown objects stay parked; ours move.
    let c = &scenario.corridor;
    let clear = |s: &Scene, p: &Point3<f64>| s.distance(p).0 > 0.2;
    let mut pos = Point3::new(0.0, 0.0, -1.2);
    for _ in 0..200 {
        let p = Point3::new(
            rng.range(-1.0, c.length_m - 1.0),
            rng.range(-c.width_m / 2.0 + 0.3, c.width_m / 2.0 - 0.3),
            -rng.range(0.35, c.height_m - 0.35),
        );
        if clear(&scene, &p) {
            pos = p;
            break;
        }
    }
    let at_hole = pass.then(|| before_a_hole(rng, &scene)).flatten().filter(|p| clear(&scene, p));
    if let Some(p) = at_hole {
        pos = p;
    }
    let yaw = if at_hole.is_some() {
        // Looking through the hole, as the navigator does once aligned.
        gauss(rng) * 0.15
    } else if rng.unit() < 0.7 {
        gauss(rng) * 0.45
    } else {
        rng.range(-std::f64::consts::PI, std::f64::consts::PI)
    };
    let skip = if creep {
        1.0
    } else {
        [1.0, 1.0, 1.0, 1.0, 2.0, 2.0, 3.0][rng.index(7)]
    };
    let dt = skip * FRAME_INTERVAL_S;
    let movement = if creep {
        Move::Creep
    } else if cruise {
        Move::Cruise
    } else {
        [
            Move::Explore,
            Move::Explore,
            Move::Align,
            Move::Align,
            Move::Forward,
            Move::Forward,
            Move::Forward,
            Move::Dodge,
            Move::Turn,
            Move::Random,
        ][rng.index(10)]
    };
    let pm = |rng: &mut Rng| rng.sign();
    // Body-heading frame (forward, right, down): velocity, acceleration, jerk; yaw rate.
    let (v, a, j, yaw_rate) = match movement {
        Move::Explore => {
            let s = rng.range(0.7, 1.6);
            (
                Vector3::new(rng.range(-0.05, 0.05), 0.3 * s * pm(rng), 0.12 * s * pm(rng)),
                Vector3::new(0.0, rng.range(-1.5, 1.5), rng.range(-0.5, 0.5)),
                Vector3::new(0.0, rng.range(-10.0, 10.0), 0.0),
                rng.range(-0.05, 0.05),
            )
        }
        Move::Align => (
            Vector3::new(rng.range(0.0, 0.6), rng.range(-1.2, 1.2), rng.range(-0.5, 0.5)),
            Vector3::new(rng.range(-1.0, 1.0), rng.range(-3.0, 3.0), rng.range(-1.0, 1.0)),
            Vector3::new(rng.range(-10.0, 10.0), rng.range(-20.0, 20.0), 0.0),
            rng.range(-0.2, 0.2),
        ),
        Move::Forward => (
            Vector3::new(rng.range(0.3, 2.2), rng.range(-0.3, 0.3), rng.range(-0.2, 0.2)),
            Vector3::new(rng.range(-2.5, 2.5), rng.range(-1.0, 1.0), rng.range(-0.5, 0.5)),
            Vector3::new(rng.range(-20.0, 20.0), rng.range(-10.0, 10.0), 0.0),
            rng.range(-0.3, 0.3),
        ),
        Move::Dodge => (
            Vector3::new(rng.range(0.0, 1.5), rng.range(0.5, 3.0) * pm(rng), rng.range(-1.0, 1.0)),
            Vector3::new(rng.range(-3.0, 3.0), rng.range(4.0, 10.0) * pm(rng), rng.range(-3.0, 3.0)),
            Vector3::new(rng.range(-40.0, 40.0), rng.range(-80.0, 80.0), rng.range(-20.0, 20.0)),
            rng.range(-0.3, 0.3),
        ),
        Move::Turn => (
            Vector3::new(rng.range(-0.1, 0.3), rng.range(-0.1, 0.1), rng.range(-0.1, 0.1)),
            Vector3::new(rng.range(-0.5, 0.5), rng.range(-0.5, 0.5), 0.0),
            Vector3::zeros(),
            rng.range(0.4, 1.6) * pm(rng),
        ),
        Move::Creep => {
            // Squared: many pairs near hover, some at explore and align speeds.
            let s = rng.unit().powi(2);
            (
                Vector3::new(rng.range(-0.15, 0.3) * s, rng.range(-0.4, 0.4) * s, rng.range(-0.15, 0.15) * s),
                Vector3::new(rng.range(-0.5, 0.5), rng.range(-0.8, 0.8), rng.range(-0.3, 0.3)),
                Vector3::new(rng.range(-2.0, 2.0), rng.range(-2.0, 2.0), 0.0),
                rng.range(-0.05, 0.05),
            )
        }
        Move::Cruise => (
            Vector3::new(rng.range(0.6, 1.4), rng.range(-0.1, 0.1), rng.range(-0.1, 0.1)),
            Vector3::new(rng.range(-0.5, 0.5), rng.range(-0.3, 0.3), rng.range(-0.2, 0.2)),
            Vector3::new(rng.range(-2.0, 2.0), rng.range(-2.0, 2.0), 0.0),
            rng.range(-0.05, 0.05),
        ),
        Move::Random => (
            Vector3::new(rng.range(-0.5, 2.0), rng.range(-1.5, 1.5), rng.range(-0.8, 0.8)),
            Vector3::new(rng.range(-5.0, 5.0), rng.range(-5.0, 5.0), rng.range(-2.0, 2.0)),
            Vector3::new(rng.range(-40.0, 40.0), rng.range(-40.0, 40.0), rng.range(-20.0, 20.0)),
            rng.range(-1.2, 1.2),
        ),
    };
    let to_ned = |b: &Vector3<f64>, yaw: f64| heading_to_ned(b, yaw);
    let att_a = attitude_from_accel(&to_ned(&a, yaw), yaw);
    let yaw_b = yaw + yaw_rate * dt;
    let a_b = a + j * dt;
    let att_b = attitude_from_accel(&to_ned(&a_b, yaw_b), yaw_b);
    let mut pos_b = pos + to_ned(&(v * dt + 0.5 * a * dt * dt), yaw);
    if !clear(&scene, &pos_b) {
        pos_b = pos;
    }
    let pose_a = Pose::new(pos, att_a);
    let pose_b = Pose::new(pos_b, att_b);
    let thrown = approach || far;
    let n_moving = if cruise {
        usize::from(thrown)
    } else {
        [0usize, 0, 0, 0, 1, 1, 1, 2, 2, 3][rng.index(10)].max(usize::from(thrown))
    };
    let mut moving = Vec::new();
    for _ in 0..n_moving {
        let (o, d) = moving_object(rng, &pose_a, k, dt, approach, far);
        // Keep clear of the camera in both frames.
        let o_b = shifted(&o, d);
        if o.shape.distance(&pos) > 0.3 && o_b.shape.distance(&pos_b) > 0.3 {
            moving.push((o, o_b));
        }
    }
    // Drawn last: the pairs that are not resting stay as they were.
    if resting {
        for _ in 0..1 + rng.index(3) {
            let o = resting_object(rng, &pose_a, k, &scene);
            if o.shape.distance(&pos) > 0.3 && o.shape.distance(&pos_b) > 0.3 {
                scene.objects.push(o);
            }
        }
    }
    let mut scene_b = scene.clone();
    for (o, o_b) in moving {
        scene.objects.push(o);
        scene_b.objects.push(o_b);
    }
    Setup {
        scene_a: scene,
        scene_b,
        pose_a,
        pose_b,
        dt_s: dt,
        movement,
    }
}

/// Render at `ss` times the resolution and average `ss` x `ss` blocks (anti-aliasing); the
/// block centres are the low-resolution pixel centres, so the flow stays exact.
fn render_image(scene: &Scene, pose: &Pose, k: &Intrinsics, hfov_deg: f64, ss: usize) -> Vec<f32> {
    let hi = Intrinsics::from_hfov(k.width * ss, k.height * ss, hfov_deg);
    let f = Renderer::new(hi).render(scene, pose, 0.0, true, true);
    let mut out = vec![0f32; k.width * k.height];
    let norm = 1.0 / (255.0 * (ss * ss) as f32);
    for r in 0..k.height * ss {
        for c in 0..k.width * ss {
            out[(r / ss) * k.width + c / ss] += f.image[r * hi.width + c] as f32 * norm;
        }
    }
    out
}

/// Geometry-only render (depth, object, local point) for the exact flow.
fn geometry(scene: &Scene, pose: &Pose, k: &Intrinsics, t: f64) -> Frame {
    Renderer::new(*k).render(scene, pose, t, false, true)
}

/// A clean pair at `width` x `height` with the given horizontal field of view. Images are
/// point-sampled like the simulator's camera (`supersample` 1) or anti-aliased.
pub fn sample(rng: &mut Rng, width: usize, height: usize, hfov_deg: f64, supersample: usize, kind: PairKind) -> (Sample, Move) {
    let k = Intrinsics::from_hfov(width, height, hfov_deg);
    let s = setup(rng, &k, kind);
    let ga = geometry(&s.scene_a, &s.pose_a, &k, 0.0);
    let gb = geometry(&s.scene_b, &s.pose_b, &k, s.dt_s);
    let tf = true_flow(&ga, &gb);
    let ss = supersample.max(1);
    let frame1 = render_image(&s.scene_a, &s.pose_a, &k, hfov_deg, ss);
    let frame2 = render_image(&s.scene_b, &s.pose_b, &k, hfov_deg, ss);
    let n = width * height;
    let mut u = tf.u;
    let mut v = tf.v;
    // A point that leaves the image for a target more than a frame away is near the second
    // camera's image plane: its flow is ill-conditioned, so it counts as unknown.
    let far = width.max(height) as f32;
    for i in 0..n {
        if !tf.known[i] || (tf.out_of_view[i] && u[i].hypot(v[i]) > far) {
            u[i] = crate::flow::flo::UNKNOWN;
            v[i] = crate::flow::flo::UNKNOWN;
        }
    }
    let occluded = (0..n).map(|i| tf.occluded[i] || tf.out_of_view[i]).collect();
    // On an object that moved between the frames: its own motion, not the camera's.
    let moved: Vec<bool> = s
        .scene_a
        .objects
        .iter()
        .zip(&s.scene_b.objects)
        .map(|(a, b)| a.origin != b.origin)
        .collect();
    let moving = ga.object.iter().map(|&o| o != u16::MAX && moved[o as usize]).collect();
    (
        Sample {
            width,
            height,
            frame1,
            frame2,
            u,
            v,
            occluded,
            moving,
        },
        s.movement,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    const APPROACH: PairKind = PairKind {
        creep: false,
        cruise: false,
        approach: true,
        pass: false,
        far: false,
        resting: false,
    };

    /// Nearest hit of the ray from `o` along `d` in `scene`: (ray parameter, object index).
    fn first_hit(scene: &Scene, o: &Point3<f64>, d: &Vector3<f64>) -> Option<(f64, usize)> {
        scene
            .objects
            .iter()
            .enumerate()
            .filter_map(|(i, ob)| ob.shape.intersect(o, d).map(|t| (t, i)))
            .min_by(|a, b| a.0.total_cmp(&b.0))
    }

    #[test]
    fn flow_lands_on_the_same_surface_point_where_it_is_visible() {
        // Cast a ray from the second camera through each visible pixel's flow target: it must
        // hit the same object at the same (moved) surface point the first camera saw.
        let k = Intrinsics::from_hfov(64, 48, 80.0);
        let (mut checked, mut bad) = (0usize, 0usize);
        let mut moves = std::collections::BTreeSet::new();
        for seed in 0..16 {
            let mut rng = Rng::new(seed);
            let s = setup(
                &mut rng,
                &k,
                PairKind {
                    creep: seed % 4 == 3,
                    ..PairKind::default()
                },
            );
            moves.insert(format!("{:?}", s.movement));
            let ga = geometry(&s.scene_a, &s.pose_a, &k, 0.0);
            let gb = geometry(&s.scene_b, &s.pose_b, &k, s.dt_s);
            let tf = true_flow(&ga, &gb);
            let rot_a = s.pose_a.rot_world_from_camera();
            let rot_b = s.pose_b.rot_world_from_camera();
            for r in (0..k.height).step_by(2) {
                for c in (0..k.width).step_by(2) {
                    let i = r * k.width + c;
                    if !tf.known[i] || tf.occluded[i] || tf.out_of_view[i] {
                        continue;
                    }
                    let da = rot_a * k.ray(c, r);
                    let (ta, oa) = first_hit(&s.scene_a, &s.pose_a.position_ned_m, &da).expect("seen");
                    assert_eq!(oa, ga.object[i] as usize);
                    let pa = s.pose_a.position_ned_m + da * ta;
                    let moved = pa + (s.scene_b.objects[oa].origin - s.scene_a.objects[oa].origin);
                    let n = k.normalise(c as f64 + 0.5 + tf.u[i] as f64, r as f64 + 0.5 + tf.v[i] as f64);
                    let db = rot_b * Vector3::new(n.x, n.y, 1.0).normalize();
                    let Some((tb, ob)) = first_hit(&s.scene_b, &s.pose_b.position_ned_m, &db) else {
                        bad += 1;
                        continue;
                    };
                    let pb = s.pose_b.position_ned_m + db * tb;
                    checked += 1;
                    if ob != oa || (pb - moved).norm() > 1e-3 * (1.0 + tb) {
                        bad += 1;
                    }
                }
            }
        }
        assert!(checked > 3000, "{checked}");
        // Misses are pixels whose target lies within a fraction of a pixel of an occluding
        // edge (the occlusion test samples the second depth map at the target's pixel).
        assert!((bad as f64) < 0.01 * checked as f64, "{bad} of {checked} off the surface");
        assert!(moves.len() >= 4, "varied motions: {moves:?}");
    }

    /// For each object that moves between the frames of `s`: the share of its displacement
    /// that closes its distance to the first camera (1: straight at it).
    fn closing_shares(s: &Setup) -> Vec<f64> {
        let cam = s.pose_a.position_ned_m;
        s.scene_a
            .objects
            .iter()
            .zip(&s.scene_b.objects)
            .filter_map(|(a, b)| {
                let d = b.origin - a.origin;
                (d.norm() > 1e-9).then(|| ((a.origin - cam).norm() - (b.origin - cam).norm()) / d.norm())
            })
            .collect()
    }

    #[test]
    fn approach_pairs_throw_every_moving_object_at_the_camera() {
        let k = Intrinsics::from_hfov(64, 48, 80.0);
        let (mut with_moving, mut random_shares) = (0, Vec::new());
        for seed in 0..16 {
            let s = setup(&mut Rng::new(seed), &k, APPROACH);
            let shares = closing_shares(&s);
            with_moving += usize::from(!shares.is_empty());
            assert!(shares.iter().all(|c| *c > 0.85), "seed {seed}: {shares:?}");
            random_shares.extend(closing_shares(&setup(&mut Rng::new(seed), &k, PairKind::default())));
        }
        // Objects that would come within 0.3 m of the camera are left out, so not every pair
        // keeps one.
        assert!(with_moving >= 12, "{with_moving} of 16 pairs with a moving object");
        // Without it the directions are random: some objects move away.
        assert!(random_shares.iter().any(|c| *c < 0.0), "{random_shares:?}");
    }

    #[test]
    fn far_throw_pairs_throw_small_objects_at_the_camera_from_afar_at_the_closed_loops_speeds() {
        let k = Intrinsics::from_hfov(64, 48, 80.0);
        let far = PairKind {
            far: true,
            ..PairKind::default()
        };
        let (mut objects, mut plain_near_or_big) = (0, 0);
        for seed in 0..24 {
            let s = setup(&mut Rng::new(seed), &k, far);
            assert!(
                closing_shares(&s).iter().all(|c| *c > 0.85),
                "seed {seed}: {:?}",
                closing_shares(&s)
            );
            let cam = s.pose_a.position_ned_m;
            let statics = s.scene_a.objects.len() - closing_shares(&s).len();
            for (a, b) in s.scene_a.objects.iter().zip(&s.scene_b.objects).skip(statics) {
                let r = match &a.shape {
                    Shape::Sphere { r, .. } => *r,
                    Shape::Obb { half, .. } => half.x,
                    other => panic!("seed {seed}: a moving {other:?}"),
                };
                assert!((0.1..=0.15).contains(&r), "seed {seed}: radius {r}");
                let range = (a.origin - cam).norm();
                // 1.6 to 5 m along the optical axis, up to about 1.6 times that off it.
                assert!((1.6..=8.5).contains(&range), "seed {seed}: {range} m away");
                let fall = 0.5 * GRAVITY_M_S2 * s.dt_s * s.dt_s;
                let speed = (b.origin - a.origin - Vector3::new(0.0, 0.0, fall)).norm() / s.dt_s;
                assert!((1.99..=5.01).contains(&speed), "seed {seed}: {speed} m/s");
                objects += 1;
            }
            // Without it, objects come as large as 0.3 m and as near as 0.7 m.
            let plain = setup(&mut Rng::new(seed), &k, PairKind::default());
            let n = plain.scene_a.objects.len() - closing_shares(&plain).len();
            plain_near_or_big += plain.scene_a.objects[n..]
                .iter()
                .filter(|o| match &o.shape {
                    Shape::Sphere { r, .. } => *r > 0.15,
                    Shape::Obb { half, .. } => half.x > 0.15,
                    _ => false,
                })
                .count();
        }
        assert!(objects >= 20, "{objects} far thrown objects in 24 pairs");
        assert!(plain_near_or_big > 0, "no plain pair has an object over 0.15 m");
    }

    #[test]
    fn pass_pairs_look_through_a_gap_walls_hole_from_before_it() {
        let k = Intrinsics::from_hfov(64, 48, 80.0);
        let (mut walled, mut through) = (0, 0);
        for seed in 0..24 {
            let plain = setup(&mut Rng::new(seed), &k, PairKind::default());
            let s = setup(
                &mut Rng::new(seed),
                &k,
                PairKind {
                    pass: true,
                    ..PairKind::default()
                },
            );
            let walls: Vec<(f64, Vec<[f64; 2]>)> = s
                .scene_a
                .objects
                .iter()
                .filter_map(|o| match &o.shape {
                    Shape::Wall { x, hole, .. } => Some((*x, hole.clone())),
                    _ => None,
                })
                .collect();
            let p = s.pose_a.position_ned_m;
            let Some((x, hole)) = walls.iter().find(|(x, _)| (x - 2.5..=x + 0.3).contains(&p.x)) else {
                // Without a gap wall (or without room clear of obstacles there) a pair is as before.
                assert_eq!(p, plain.pose_a.position_ned_m, "seed {seed}");
                continue;
            };
            walled += 1;
            // The optical axis goes through the hole where it meets the wall's plane.
            let ahead = s.pose_a.camera_vec_to_world(&Vector3::z());
            assert!(ahead.x > 0.8, "seed {seed}: looking along {ahead:?}");
            let at = p + ahead * ((x - p.x) / ahead.x);
            through += usize::from(crate::sim::scene::point_in_polygon(at.y, -at.z, hole));
        }
        assert!(walled >= 12, "{walled} of 24 pairs before a hole");
        assert!(through * 10 >= walled * 7, "{through} of {walled} look through the hole");
    }

    #[test]
    fn resting_pairs_add_still_balls_and_boxes_on_the_floor_that_are_not_moving() {
        // At 160x120: at 64x48 a far small object covers no pixel centre.
        let k = Intrinsics::from_hfov(160, 120, 80.0);
        // Cruise: no moving object, so every object added is a resting one.
        let plain = PairKind {
            cruise: true,
            ..PairKind::default()
        };
        let resting = PairKind { resting: true, ..plain };
        let (mut added, mut seen) = (0, 0);
        for seed in 0..16 {
            let s = setup(&mut Rng::new(seed), &k, resting);
            let base = setup(&mut Rng::new(seed), &k, plain);
            assert_eq!(s.pose_a.position_ned_m, base.pose_a.position_ned_m, "seed {seed}: the same pose");
            let n = base.scene_a.objects.len();
            let extra = &s.scene_a.objects[n..];
            assert!(extra.len() <= 3, "seed {seed}: {} added", extra.len());
            added += extra.len();
            for o in extra {
                assert!(
                    matches!(o.shape, Shape::Sphere { .. } | Shape::Obb { .. }),
                    "seed {seed}: a resting {:?}",
                    o.shape
                );
                let half_h = o.shape.half_height();
                assert!((o.origin.z + half_h).abs() < 1e-9, "seed {seed}: on the floor ({})", o.origin.z);
                assert_eq!(o.category, Category::Dynamic, "as a landed throw is");
            }
            assert!(closing_shares(&s).is_empty(), "seed {seed}: nothing moves");
            let (sample, _) = super::sample(&mut Rng::new(seed), 160, 120, 80.0, 1, resting);
            assert!(sample.moving.iter().all(|m| !m), "seed {seed}: no pixel is moving");
            let g = geometry(&s.scene_a, &s.pose_a, &k, 0.0);
            seen += usize::from(g.object.iter().any(|&o| o != u16::MAX && o as usize >= n));
        }
        assert!(added >= 16, "{added} objects over 16 pairs");
        assert!(seen >= 8, "a resting object in view in {seen} of 16 pairs");
    }

    #[test]
    fn cruise_pairs_fly_ahead_past_static_scenery_unless_they_are_approach_pairs_too() {
        let k = Intrinsics::from_hfov(64, 48, 80.0);
        let cruise = PairKind {
            cruise: true,
            ..PairKind::default()
        };
        let (mut ahead, mut thrown) = (0, 0);
        for seed in 0..16 {
            let s = setup(&mut Rng::new(seed), &k, cruise);
            assert_eq!(s.movement, Move::Cruise);
            assert!(closing_shares(&s).is_empty(), "seed {seed}: no moving object");
            // Along the heading (the camera's optical axis at zero tilt) at 0.6 to 1.4 m/s,
            // with the acceleration's small share; a move into an obstacle is left out.
            let step = s.pose_b.position_ned_m - s.pose_a.position_ned_m;
            let forward = s.pose_a.camera_vec_to_world(&Vector3::z());
            let along = step.dot(&forward) / s.dt_s;
            if step.norm() > 0.0 {
                assert!((0.5..1.5).contains(&along), "seed {seed}: {along} m/s ahead");
                assert!(
                    (step - forward * step.dot(&forward)).norm() / s.dt_s < 0.25,
                    "seed {seed}: {step:?}"
                );
                ahead += 1;
            }
            let both = setup(&mut Rng::new(seed), &k, PairKind { approach: true, ..cruise });
            assert_eq!(both.movement, Move::Cruise);
            thrown += usize::from(!closing_shares(&both).is_empty());
            // Creep wins over cruise.
            let creep = setup(&mut Rng::new(seed), &k, PairKind { creep: true, ..cruise });
            assert_eq!(creep.movement, Move::Creep);
        }
        assert!(ahead >= 12, "{ahead} of 16 pairs moved");
        assert!(thrown >= 12, "{thrown} of 16 cruise + approach pairs with a thrown object");
    }

    #[test]
    fn the_moving_mask_marks_the_pixels_whose_flow_the_camera_alone_does_not_explain() {
        // Flow with every object left where it was in the first frame is the camera's alone:
        // the marked pixels' true flow differs from it, the others' equals it.
        let (w, h) = (64, 48);
        let k = Intrinsics::from_hfov(w, h, 80.0);
        let (mut marked, mut marked_differ, mut unmarked, mut unmarked_differ) = (0, 0, 0, 0);
        for seed in 0..8 {
            let (sample, _) = self::sample(&mut Rng::new(seed), w, h, 80.0, 1, APPROACH);
            let s = setup(&mut Rng::new(seed), &k, APPROACH);
            let ga = geometry(&s.scene_a, &s.pose_a, &k, 0.0);
            let camera_only = true_flow(&ga, &geometry(&s.scene_a, &s.pose_b, &k, s.dt_s));
            for i in 0..w * h {
                if !crate::flow::flo::is_known(sample.u[i], sample.v[i]) || !camera_only.known[i] {
                    continue;
                }
                let differs = (sample.u[i] - camera_only.u[i]).hypot(sample.v[i] - camera_only.v[i]) > 0.05;
                if sample.moving[i] {
                    marked += 1;
                    marked_differ += usize::from(differs);
                } else {
                    unmarked += 1;
                    unmarked_differ += usize::from(differs);
                }
            }
        }
        assert!(marked > 100, "{marked} marked pixels over 8 approach pairs");
        assert!(
            marked_differ as f64 > 0.95 * marked as f64,
            "{marked_differ} of {marked} marked pixels move on their own"
        );
        assert_eq!(unmarked_differ, 0, "of {unmarked} unmarked pixels");
    }

    #[test]
    fn supersampled_images_keep_pixel_centres() {
        // A 2x2 block average of a fronto-parallel plane's render must equal the low
        // resolution render where the texture is smooth: mean difference small.
        let k = Intrinsics::from_hfov(48, 36, 80.0);
        let mut rng = Rng::new(5);
        let s = setup(&mut rng, &k, PairKind::default());
        let a = render_image(&s.scene_a, &s.pose_a, &k, 80.0, 1);
        let b = render_image(&s.scene_a, &s.pose_a, &k, 80.0, 2);
        let mad = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).sum::<f32>() / a.len() as f32;
        // Shifting by one pixel is much worse than supersampling.
        let shifted = a.iter().skip(1).zip(&b).map(|(x, y)| (x - y).abs()).sum::<f32>() / (a.len() - 1) as f32;
        assert!(mad < 0.7 * shifted, "{mad} vs shifted {shifted}");
    }
}
