//! The scene at one instant: shapes with ray intersection, signed distance and procedural
//! solid textures. Built from a [`Scenario`]; thrown objects move under gravity once triggered.
//! World frame: local NED aligned with the corridor (x along, y right, z down, floor at z = 0).

use super::scenario::{Motif, Scenario, StaticObstacle, Texture, ThrownObject};
use crate::geometry::GRAVITY_M_S2;
use nalgebra::{Point3, Vector3};

#[derive(Clone, Debug)]
pub enum Shape {
    /// Inward-facing plane: points with `normal . p > offset` are inside the corridor.
    Plane {
        normal: Vector3<f64>,
        offset: f64,
    },
    /// Vertical cylinder standing on the floor, top at height `height_m`.
    Cylinder {
        cx: f64,
        cy: f64,
        r: f64,
        height_m: f64,
    },
    /// Box rotated about the vertical axis.
    Obb {
        centre: Point3<f64>,
        half: Vector3<f64>,
        yaw: f64,
    },
    Sphere {
        centre: Point3<f64>,
        r: f64,
    },
    /// Thin wall across the corridor with a polygonal hole of [y, h] vertices.
    Wall {
        x: f64,
        half_thickness: f64,
        hole: Vec<[f64; 2]>,
    },
}

/// What a collision or clearance is attributed to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Category {
    Boundary,
    Static,
    Gap,
    Dynamic,
}

#[derive(Clone, Debug)]
pub struct Object {
    pub shape: Shape,
    pub texture: Texture,
    pub category: Category,
    /// Texture coordinates are relative to this point; it moves with the object.
    pub origin: Point3<f64>,
    /// Axis-aligned bounds for screen-space culling; None = unbounded (planes, walls).
    pub bounds: Option<(Point3<f64>, Point3<f64>)>,
}

#[derive(Clone, Debug)]
pub struct ThrowState {
    pub spec: super::scenario::Throw,
    /// (launch time, launch velocity) once thrown.
    pub launched: Option<(f64, Vector3<f64>)>,
    pub object_index: usize,
    /// Positions sampled in flight, for plots.
    pub path: Vec<Point3<f64>>,
}

#[derive(Clone, Debug)]
pub struct Scene {
    pub objects: Vec<Object>,
    pub throws: Vec<ThrowState>,
    pub texture_seed: u64,
    pub length_m: f64,
    pub width_m: f64,
    pub height_m: f64,
}

const PARKED: f64 = -1.0e4;

/// A thrower throws when the vehicle comes within the trigger distance, or earlier, when the
/// launch point is about to leave the view of a camera facing along the corridor: as people
/// throw at a drone flying toward them, never from beside it.
pub const THROW_LATEST_BEARING_DEG: f64 = 30.0;
/// ... but not from farther than this.
pub const THROW_MAX_DISTANCE_M: f64 = 6.0;

/// Whether a throw from `offset` (launch point minus vehicle position, corridor frame, x along
/// the corridor) is due.
fn throw_due(offset: &Vector3<f64>, trigger_distance_m: f64) -> bool {
    let d = offset.norm();
    if d <= trigger_distance_m {
        return true;
    }
    let bearing = (offset.x / d.max(1e-9)).clamp(-1.0, 1.0).acos().to_degrees();
    d <= THROW_MAX_DISTANCE_M && bearing >= THROW_LATEST_BEARING_DEG
}

impl Scene {
    /// Whether nothing static (obstacles, gap walls) stands on the straight line from `a` to
    /// `b`: a thrower throws only at a vehicle they can see, never through a wall or a tree.
    pub fn line_of_sight(&self, a: &Point3<f64>, b: &Point3<f64>) -> bool {
        let ab = b - a;
        let len = ab.norm();
        if len < 1e-9 {
            return true;
        }
        let d = ab / len;
        !self
            .objects
            .iter()
            .filter(|o| matches!(o.category, Category::Static | Category::Gap))
            .any(|o| o.shape.intersect(a, &d).is_some_and(|t| t < len))
    }

    pub fn from_scenario(s: &Scenario) -> Self {
        let c = &s.corridor;
        let mut objects = Vec::new();
        let plane = |n: Vector3<f64>, offset: f64, tex: Texture| Object {
            shape: Shape::Plane { normal: n, offset },
            texture: tex,
            category: Category::Boundary,
            origin: Point3::origin(),
            bounds: None,
        };
        objects.push(plane(Vector3::new(0.0, 0.0, -1.0), 0.0, Texture::Grass));
        objects.push(plane(Vector3::new(0.0, 0.0, 1.0), -c.height_m, Texture::Net));
        objects.push(plane(Vector3::new(0.0, 1.0, 0.0), -c.width_m / 2.0, Texture::Net));
        objects.push(plane(Vector3::new(0.0, -1.0, 0.0), -c.width_m / 2.0, Texture::Net));
        objects.push(plane(Vector3::new(-1.0, 0.0, 0.0), -c.length_m, Texture::Net));
        objects.push(plane(Vector3::new(1.0, 0.0, 0.0), -1.5, Texture::Net));
        let mut throws = Vec::new();
        for m in &s.motifs {
            match m {
                Motif::StaticObstacles { obstacles } => {
                    for o in obstacles {
                        objects.push(match *o {
                            StaticObstacle::Tree {
                                x_m,
                                y_m,
                                radius_m,
                                height_m,
                                texture,
                            } => Object {
                                shape: Shape::Cylinder {
                                    cx: x_m,
                                    cy: y_m,
                                    r: radius_m,
                                    height_m,
                                },
                                texture,
                                category: Category::Static,
                                origin: Point3::origin(),
                                bounds: Some((
                                    Point3::new(x_m - radius_m, y_m - radius_m, -height_m),
                                    Point3::new(x_m + radius_m, y_m + radius_m, 0.0),
                                )),
                            },
                            StaticObstacle::Box {
                                x_m,
                                y_m,
                                length_m,
                                width_m,
                                height_m,
                                yaw_deg,
                                texture,
                            } => {
                                let half = Vector3::new(length_m / 2.0, width_m / 2.0, height_m / 2.0);
                                let rr = half.x.hypot(half.y);
                                Object {
                                    shape: Shape::Obb {
                                        centre: Point3::new(x_m, y_m, -height_m / 2.0),
                                        half,
                                        yaw: yaw_deg.to_radians(),
                                    },
                                    texture,
                                    category: Category::Static,
                                    origin: Point3::origin(),
                                    bounds: Some((Point3::new(x_m - rr, y_m - rr, -height_m), Point3::new(x_m + rr, y_m + rr, 0.0))),
                                }
                            }
                        });
                    }
                }
                Motif::GapWall {
                    x_m, thickness_m, texture, ..
                } => objects.push(Object {
                    shape: Shape::Wall {
                        x: *x_m,
                        half_thickness: thickness_m / 2.0,
                        hole: m.hole().expect("gap wall"),
                    },
                    texture: *texture,
                    category: Category::Gap,
                    origin: Point3::origin(),
                    bounds: None,
                }),
                Motif::Dynamic { throws: ts } => {
                    for t in ts {
                        let parked = Point3::new(PARKED, PARKED, PARKED);
                        let shape = match t.object {
                            ThrownObject::Ball => Shape::Sphere {
                                centre: parked,
                                r: t.size_m / 2.0,
                            },
                            ThrownObject::Box => Shape::Obb {
                                centre: parked,
                                half: Vector3::repeat(t.size_m / 2.0),
                                yaw: 0.0,
                            },
                        };
                        throws.push(ThrowState {
                            spec: t.clone(),
                            launched: None,
                            object_index: objects.len(),
                            path: Vec::new(),
                        });
                        objects.push(Object {
                            shape,
                            texture: t.texture,
                            category: Category::Dynamic,
                            origin: parked,
                            bounds: Some((parked, parked)),
                        });
                    }
                }
            }
        }
        Scene {
            objects,
            throws,
            texture_seed: c.texture_seed,
            length_m: c.length_m,
            width_m: c.width_m,
            height_m: c.height_m,
        }
    }

    /// Advance thrown objects to time `t`; launch those whose trigger the vehicle has reached
    /// and whose thrower can see it, aimed at where the vehicle will be (constant-velocity
    /// prediction).
    pub fn update(&mut self, t: f64, vehicle_p: &Point3<f64>, vehicle_v: &Vector3<f64>) {
        let g = Vector3::new(0.0, 0.0, GRAVITY_M_S2);
        let due: Vec<bool> = self
            .throws
            .iter()
            .map(|th| {
                let from = Point3::new(th.spec.from[0], th.spec.from[1], -th.spec.from[2]);
                th.launched.is_none()
                    && vehicle_p.x < from.x
                    && throw_due(&(from - vehicle_p), th.spec.trigger_distance_m)
                    && self.line_of_sight(&from, vehicle_p)
            })
            .collect();
        for (th, due) in self.throws.iter_mut().zip(due) {
            let from = Point3::new(th.spec.from[0], th.spec.from[1], -th.spec.from[2]);
            if due {
                let mut target = *vehicle_p;
                let mut flight = (target - from).norm() / th.spec.speed_m_s;
                for _ in 0..3 {
                    target = vehicle_p + vehicle_v * flight;
                    flight = (target - from).norm() / th.spec.speed_m_s;
                }
                let v0 = (target - from) / flight - 0.5 * g * flight;
                tracing::debug!(t, x = from.x, y = from.y, "thrown");
                th.launched = Some((t, v0));
            }
            let obj = &mut self.objects[th.object_index];
            let Some((t0, v0)) = th.launched else { continue };
            let half_h = obj.shape.half_height();
            // Ballistic until it lands, then it rests on the floor.
            let tt_land = {
                // Solve from.z + v0.z s + g/2 s^2 = -half_h for s > 0.
                let (a, b, cc) = (0.5 * GRAVITY_M_S2, v0.z, from.z + half_h);
                let disc = (b * b - 4.0 * a * cc).max(0.0);
                (-b + disc.sqrt()) / (2.0 * a)
            };
            let s = (t - t0).clamp(0.0, tt_land.max(0.0));
            let p = from + v0 * s + 0.5 * g * s * s;
            match &mut obj.shape {
                Shape::Sphere { centre, .. } | Shape::Obb { centre, .. } => *centre = p,
                _ => {}
            }
            obj.origin = p;
            let h = Vector3::repeat(half_h);
            obj.bounds = Some((p - h, p + h));
            if th.path.last().is_none_or(|q| (q - p).norm() > 0.05) {
                th.path.push(p);
            }
        }
    }

    /// Signed distance from `p` to the nearest surface (positive in free space) and what it is.
    pub fn distance(&self, p: &Point3<f64>) -> (f64, Category) {
        self.objects
            .iter()
            .map(|o| (o.shape.distance(p), o.category))
            .fold((f64::INFINITY, Category::Boundary), |a, b| if b.0 < a.0 { b } else { a })
    }
}

impl Shape {
    /// Half the height of a ball or box (a thrown object): how far its centre lies above the
    /// floor it rests on. 0 for the other shapes.
    pub fn half_height(&self) -> f64 {
        match *self {
            Shape::Sphere { r, .. } => r,
            Shape::Obb { half, .. } => half.z,
            _ => 0.0,
        }
    }

    /// Nearest ray parameter `t > 0` of `o + t d` (d unit) hitting the surface.
    pub fn intersect(&self, o: &Point3<f64>, d: &Vector3<f64>) -> Option<f64> {
        const EPS: f64 = 1e-6;
        match self {
            Shape::Plane { normal, offset } => {
                let den = normal.dot(d);
                if den >= -EPS {
                    return None;
                }
                let t = (offset - normal.dot(&o.coords)) / den;
                (t > EPS).then_some(t)
            }
            Shape::Cylinder { cx, cy, r, height_m } => {
                let (ox, oy) = (o.x - cx, o.y - cy);
                let a = d.x * d.x + d.y * d.y;
                if a < 1e-12 {
                    return None;
                }
                let b = 2.0 * (ox * d.x + oy * d.y);
                let c = ox * ox + oy * oy - r * r;
                let disc = b * b - 4.0 * a * c;
                if disc < 0.0 {
                    return None;
                }
                let sq = disc.sqrt();
                for t in [(-b - sq) / (2.0 * a), (-b + sq) / (2.0 * a)] {
                    let z = o.z + t * d.z;
                    if t > EPS && z <= 0.0 && z >= -height_m {
                        return Some(t);
                    }
                }
                None
            }
            Shape::Obb { centre, half, yaw } => {
                let (s, c) = yaw.sin_cos();
                let rel = o - centre;
                let lo = Vector3::new(c * rel.x + s * rel.y, -s * rel.x + c * rel.y, rel.z);
                let ld = Vector3::new(c * d.x + s * d.y, -s * d.x + c * d.y, d.z);
                let (mut tmin, mut tmax) = (f64::NEG_INFINITY, f64::INFINITY);
                for i in 0..3 {
                    if ld[i].abs() < 1e-12 {
                        if lo[i].abs() > half[i] {
                            return None;
                        }
                    } else {
                        let t1 = (-half[i] - lo[i]) / ld[i];
                        let t2 = (half[i] - lo[i]) / ld[i];
                        tmin = tmin.max(t1.min(t2));
                        tmax = tmax.min(t1.max(t2));
                    }
                }
                if tmax < tmin.max(EPS) {
                    return None;
                }
                Some(if tmin > EPS { tmin } else { tmax })
            }
            Shape::Sphere { centre, r } => {
                let oc = o - centre;
                let b = oc.dot(d);
                let c = oc.norm_squared() - r * r;
                let disc = b * b - c;
                if disc < 0.0 {
                    return None;
                }
                let sq = disc.sqrt();
                [-b - sq, -b + sq].into_iter().find(|t| *t > EPS)
            }
            Shape::Wall { x, half_thickness, hole } => {
                if d.x.abs() < 1e-12 {
                    return None;
                }
                let face = if d.x > 0.0 { x - half_thickness } else { x + half_thickness };
                let t = (face - o.x) / d.x;
                if t <= EPS {
                    return None;
                }
                let p = o + d * t;
                (!point_in_polygon(p.y, -p.z, hole)).then_some(t)
            }
        }
    }

    /// Distance from `p` to the surface (the shape's material); positive outside it.
    pub fn distance(&self, p: &Point3<f64>) -> f64 {
        match self {
            Shape::Plane { normal, offset } => normal.dot(&p.coords) - offset,
            Shape::Cylinder { cx, cy, r, height_m } => {
                let radial = (p.x - cx).hypot(p.y - cy) - r;
                let above = -p.z - height_m;
                if above > 0.0 {
                    radial.max(0.0).hypot(above)
                } else {
                    radial
                }
            }
            Shape::Obb { centre, half, yaw } => {
                let (s, c) = yaw.sin_cos();
                let rel = p - centre;
                let l = Vector3::new((c * rel.x + s * rel.y).abs(), (-s * rel.x + c * rel.y).abs(), rel.z.abs());
                let q = l - half;
                let outside = Vector3::new(q.x.max(0.0), q.y.max(0.0), q.z.max(0.0)).norm();
                outside + q.x.max(q.y).max(q.z).min(0.0)
            }
            Shape::Sphere { centre, r } => (p - centre).norm() - r,
            Shape::Wall { x, half_thickness, hole } => {
                let dx = ((p.x - x).abs() - half_thickness).max(0.0);
                if point_in_polygon(p.y, -p.z, hole) {
                    dx.hypot(distance_to_polygon(p.y, -p.z, hole))
                } else {
                    dx
                }
            }
        }
    }
}

/// Even-odd rule.
pub fn point_in_polygon(x: f64, y: f64, poly: &[[f64; 2]]) -> bool {
    let mut inside = false;
    let n = poly.len();
    let mut j = n - 1;
    for i in 0..n {
        let (xi, yi) = (poly[i][0], poly[i][1]);
        let (xj, yj) = (poly[j][0], poly[j][1]);
        if (yi > y) != (yj > y) && x < (xj - xi) * (y - yi) / (yj - yi) + xi {
            inside = !inside;
        }
        j = i;
    }
    inside
}

pub fn distance_to_polygon(x: f64, y: f64, poly: &[[f64; 2]]) -> f64 {
    let n = poly.len();
    (0..n)
        .map(|i| {
            let a = poly[i];
            let b = poly[(i + 1) % n];
            let (abx, aby) = (b[0] - a[0], b[1] - a[1]);
            let t = (((x - a[0]) * abx + (y - a[1]) * aby) / (abx * abx + aby * aby).max(1e-12)).clamp(0.0, 1.0);
            (x - a[0] - t * abx).hypot(y - a[1] - t * aby)
        })
        .fold(f64::INFINITY, f64::min)
}

// ---- procedural solid textures ----

fn hash3(x: i64, y: i64, z: i64, seed: u64) -> f64 {
    let mut h = (x as u64).wrapping_mul(0x9E37_79B1_85EB_CA87)
        ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (z as u64).wrapping_mul(0x1656_67B1_9E37_79F9)
        ^ seed.wrapping_mul(0x27D4_EB2F_1656_67C5);
    h ^= h >> 33;
    h = h.wrapping_mul(0xFF51_AFD7_ED55_8CCD);
    h ^= h >> 33;
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// `v.floor()` as an integer, for |v| < 2^62 (texture coordinates): without SSE4.1, `floor`
/// is a library call, and the textures take most of a rendered frame.
fn floor_i64(v: f64) -> i64 {
    let i = v as i64;
    if (i as f64) > v {
        i - 1
    } else {
        i
    }
}

fn value_noise(p: Vector3<f64>, seed: u64) -> f64 {
    let (ix, iy, iz) = (floor_i64(p.x), floor_i64(p.y), floor_i64(p.z));
    let f = Vector3::new(ix as f64, iy as f64, iz as f64);
    let t = p - f;
    let s = t.map(|v| v * v * (3.0 - 2.0 * v));
    let mut acc = 0.0;
    for dz in 0..2 {
        for dy in 0..2 {
            for dx in 0..2 {
                let w = (if dx == 1 { s.x } else { 1.0 - s.x })
                    * (if dy == 1 { s.y } else { 1.0 - s.y })
                    * (if dz == 1 { s.z } else { 1.0 - s.z });
                acc += w * hash3(ix + dx, iy + dy, iz + dz, seed);
            }
        }
    }
    acc
}

fn fractal(p: Vector3<f64>, base_freq: f64, octaves: u32, seed: u64) -> f64 {
    let (mut sum, mut amp, mut freq, mut norm) = (0.0, 1.0, base_freq, 0.0);
    for o in 0..octaves {
        sum += amp * value_noise(p * freq, seed.wrapping_add(o as u64 * 7919));
        norm += amp;
        amp *= 0.55;
        freq *= 2.0;
    }
    sum / norm
}

impl Texture {
    /// RGB tint of the material.
    pub fn tint(self) -> [f64; 3] {
        match self {
            Texture::Bark => [0.55, 0.42, 0.3],
            Texture::Rock => [0.6, 0.58, 0.55],
            Texture::Moss => [0.35, 0.55, 0.3],
            Texture::Grass => [0.4, 0.6, 0.3],
            Texture::Net => [0.7, 0.7, 0.75],
            Texture::Leather => [0.95, 0.95, 0.95],
            Texture::Cardboard => [0.75, 0.6, 0.4],
        }
    }

    /// Intensity in [0, 1] at a point in the object's own coordinates (metres).
    pub fn intensity(self, local: Vector3<f64>, seed: u64) -> f64 {
        let v = match self {
            Texture::Bark => {
                let q = Vector3::new(local.x * 2.5, local.y * 2.5, local.z * 0.6);
                0.6 * fractal(q, 2.0, 3, seed) + 0.4 * fractal(local, 3.0, 3, seed ^ 5)
            }
            Texture::Rock => fractal(local, 2.0, 5, seed),
            Texture::Moss => 0.5 * fractal(local, 2.0, 4, seed) + 0.5 * fractal(local, 5.0, 2, seed ^ 9),
            Texture::Grass => fractal(local, 2.0, 5, seed),
            Texture::Net => {
                // The fractional part (`rem_euclid(1.0)` is a library call too).
                let g = |a: f64| {
                    let x = a * 4.0;
                    (x - floor_i64(x) as f64 - 0.5).abs() < 0.12
                };
                let line = g(local.x) || g(local.y) || g(local.z);
                0.55 * fractal(local, 1.5, 4, seed) + if line { 0.35 } else { 0.0 }
            }
            Texture::Leather => {
                let n = fractal(local, 12.0, 2, seed);
                if n > 0.5 {
                    0.95
                } else {
                    0.2
                }
            }
            Texture::Cardboard => 0.4 + 0.6 * fractal(local, 10.0, 2, seed),
        };
        // Stretch contrast around the mean.
        (0.5 + (v - 0.5) * 2.2).clamp(0.03, 0.97)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_texture_floor_is_floor() {
        for v in [
            -3.5,
            -3.0,
            -2.999_999,
            -0.5,
            -1e-12,
            0.0,
            1e-12,
            0.5,
            2.0,
            2.000_001,
            1e12 + 0.5,
            -1e12 - 0.5,
        ] {
            assert_eq!(floor_i64(v) as f64, v.floor(), "{v}");
        }
    }

    #[test]
    fn throws_come_from_in_front_of_the_vehicle() {
        // Ahead on the axis: only at the trigger distance.
        assert!(!throw_due(&Vector3::new(2.0, 0.0, 0.0), 1.5));
        assert!(throw_due(&Vector3::new(1.4, 0.0, 0.0), 1.5));
        // 1.2 m to the side: thrown once 30 degrees off the axis, well before the vehicle is
        // within 1.5 m (when the launch point would be 50 degrees off, out of the image).
        assert!(!throw_due(&Vector3::new(2.2, 1.2, 0.0), 1.5), "28.6 degrees");
        assert!(throw_due(&Vector3::new(2.0, 1.2, 0.0), 1.5), "31 degrees");
        // Not from farther than the maximum distance.
        assert!(!throw_due(&Vector3::new(5.0, 4.0, 0.0), 1.5));
    }

    #[test]
    fn a_thrower_behind_a_wall_waits_until_the_vehicle_is_through_the_hole() {
        use crate::sim::scenario::{Corridor, Motif, Scenario, Texture, Throw, ThrownObject};
        let throw = Throw {
            object: ThrownObject::Ball,
            size_m: 0.22,
            from: [7.0, 1.0, 1.5],
            speed_m_s: 4.0,
            trigger_distance_m: 4.5,
            texture: Texture::Leather,
        };
        let scenario = Scenario {
            name: "wall-then-throw".into(),
            corridor: Corridor {
                length_m: 14.0,
                width_m: 4.5,
                height_m: 3.65,
                goal_heading_deg: 0.0,
                goal_distance_m: 12.0,
                start_y_m: 0.0,
                start_h_m: 1.2,
                start_yaw_offset_deg: 0.0,
                texture_seed: 1,
            },
            motifs: vec![
                Motif::GapWall {
                    x_m: 4.0,
                    thickness_m: 0.05,
                    texture: Texture::Rock,
                    hole_y_m: vec![-0.3, 0.3, 0.3, -0.3],
                    hole_h_m: vec![0.9, 0.9, 1.5, 1.5],
                },
                Motif::Dynamic { throws: vec![throw] },
            ],
        };
        let mut scene = Scene::from_scenario(&scenario);
        let v = Vector3::new(0.4, 0.0, 0.0);
        // 4.0 m away, within the trigger distance, but the wall hides the vehicle.
        scene.update(0.0, &Point3::new(3.5, -1.0, -1.2), &v);
        assert!(scene.throws[0].launched.is_none(), "thrown through the wall");
        assert!(!scene.line_of_sight(&Point3::new(7.0, 1.0, -1.5), &Point3::new(3.5, -1.0, -1.2)));
        // The same distance, but in line with the hole: thrown through it.
        assert!(scene.line_of_sight(&Point3::new(7.0, 1.0, -1.5), &Point3::new(3.5, 0.0, -1.2)));
        // Through the hole: the thrower sees it and throws.
        scene.update(0.1, &Point3::new(4.2, 0.0, -1.2), &v);
        assert!(scene.throws[0].launched.is_some(), "not thrown once in sight");
    }

    #[test]
    fn ray_hits_and_distances_agree() {
        let shapes = [
            Shape::Cylinder {
                cx: 3.0,
                cy: 0.0,
                r: 0.5,
                height_m: 3.0,
            },
            Shape::Sphere {
                centre: Point3::new(3.0, 0.0, -1.0),
                r: 0.5,
            },
            Shape::Obb {
                centre: Point3::new(3.0, 0.0, -1.0),
                half: Vector3::new(0.5, 0.5, 0.5),
                yaw: 0.3,
            },
            Shape::Plane {
                normal: Vector3::new(-1.0, 0.0, 0.0),
                offset: -3.0,
            },
        ];
        let o = Point3::new(0.0, 0.0, -1.0);
        let d = Vector3::x();
        for s in &shapes {
            let t = s.intersect(&o, &d).expect("hit");
            assert!(s.distance(&(o + d * t)).abs() < 1e-6, "{s:?}");
            assert!(s.distance(&o) > 1.0);
        }
    }

    #[test]
    fn wall_hole_lets_rays_and_vehicle_through() {
        let hole = vec![[-0.4, 0.8], [0.4, 0.8], [0.4, 1.6], [-0.4, 1.6]];
        let w = Shape::Wall {
            x: 5.0,
            half_thickness: 0.05,
            hole,
        };
        assert!(w.intersect(&Point3::new(0.0, 0.0, -1.2), &Vector3::x()).is_none());
        assert!(w.intersect(&Point3::new(0.0, 1.0, -1.2), &Vector3::x()).is_some());
        // In the hole's centre the nearest material is the hole's rim, 0.4 m away.
        assert!((w.distance(&Point3::new(5.0, 0.0, -1.2)) - 0.4).abs() < 1e-9);
        assert!(w.distance(&Point3::new(5.0, 1.0, -1.2)) < 1e-9);
    }
}
