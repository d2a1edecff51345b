//! Scenarios are data: a TOML file describing the flight corridor and an ordered list of motifs.
//! Coordinates are corridor coordinates: `x` along the corridor from the start line, `y` to the
//! right of its centre line, `h` up from the floor, all in metres. The random generator writes
//! the same format (`minnav scenario --seed N`).

use super::rng::Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("cannot read scenario {path}: {source}. Fix: write one with `minnav scenario --seed N --out FILE`")]
    Read { path: String, source: std::io::Error },
    #[error("scenario {path} is not valid TOML for MinNav: {message}. Fix: compare with the output of `minnav scenario --seed 0`")]
    Parse { path: String, message: String },
    #[error("scenario: {what}. Fix: {fix}")]
    Invalid { what: String, fix: String },
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    pub corridor: Corridor,
    #[serde(default, rename = "motif")]
    pub motifs: Vec<Motif>,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Corridor {
    /// Netted space: length along the goal direction, width, height (paper: 11 x 4.5 x 3.65 m).
    pub length_m: f64,
    pub width_m: f64,
    pub height_m: f64,
    /// World heading of the corridor axis = the goal direction (NED yaw, degrees from north).
    pub goal_heading_deg: f64,
    /// Success when the vehicle has flown this far along the axis.
    pub goal_distance_m: f64,
    /// Start position [y, h] at x = 0 and the vehicle's initial yaw relative to the goal heading.
    pub start_y_m: f64,
    pub start_h_m: f64,
    pub start_yaw_offset_deg: f64,
    /// Seed of the procedural textures (floor bumps, nets, walls).
    pub texture_seed: u64,
}

#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum Texture {
    Bark,
    Rock,
    Moss,
    Grass,
    Net,
    Leather,
    Cardboard,
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Motif {
    /// Trees and boxes standing on the floor.
    StaticObstacles { obstacles: Vec<StaticObstacle> },
    /// A wall across the whole corridor at `x_m`, with one hole: a simple polygon whose
    /// vertices are (`hole_y_m[i]`, `hole_h_m[i]`) (non-convex allowed).
    GapWall {
        x_m: f64,
        thickness_m: f64,
        texture: Texture,
        hole_y_m: Vec<f64>,
        hole_h_m: Vec<f64>,
    },
    /// Objects thrown at the vehicle's predicted position when it comes within range and the
    /// thrower can see it (nothing static in between).
    Dynamic { throws: Vec<Throw> },
}

impl Motif {
    /// The gap wall's hole as [y, h] vertices.
    pub fn hole(&self) -> Option<Vec<[f64; 2]>> {
        match self {
            Motif::GapWall { hole_y_m, hole_h_m, .. } => Some(hole_y_m.iter().zip(hole_h_m).map(|(y, h)| [*y, *h]).collect()),
            _ => None,
        }
    }

    pub fn kind_name(&self) -> &'static str {
        match self {
            Motif::StaticObstacles { .. } => "static",
            Motif::GapWall { .. } => "gap",
            Motif::Dynamic { .. } => "dynamic",
        }
    }
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(tag = "shape", rename_all = "snake_case", deny_unknown_fields)]
pub enum StaticObstacle {
    /// Vertical cylinder from the floor.
    Tree {
        x_m: f64,
        y_m: f64,
        radius_m: f64,
        height_m: f64,
        texture: Texture,
    },
    /// Box standing on the floor, rotated about the vertical by `yaw_deg`.
    Box {
        x_m: f64,
        y_m: f64,
        length_m: f64,
        width_m: f64,
        height_m: f64,
        yaw_deg: f64,
        texture: Texture,
    },
}

#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Throw {
    /// Ball (size = diameter) or box (size = edge).
    pub object: ThrownObject,
    pub size_m: f64,
    /// Launch point [x, y, h].
    pub from: [f64; 3],
    pub speed_m_s: f64,
    /// Thrown when the vehicle comes this close to the launch point, or earlier when the launch
    /// point is about to leave a forward camera's view (see `scene::THROW_LATEST_BEARING_DEG`);
    /// never once the vehicle has passed it, and only while nothing static (a tree, a box, a
    /// gap wall) stands between the two.
    pub trigger_distance_m: f64,
    pub texture: Texture,
}

#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum ThrownObject {
    Ball,
    Box,
}

impl Scenario {
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    pub fn from_toml_str(text: &str, path: &str) -> Result<Self, ScenarioError> {
        let s: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            path: path.to_string(),
            message: e.to_string().trim().replace('\n', " "),
        })?;
        s.validate()?;
        Ok(s)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("scenario serialises")
    }

    pub fn validate(&self) -> Result<(), ScenarioError> {
        let c = &self.corridor;
        let bad = |what: String, fix: &str| {
            Err(ScenarioError::Invalid {
                what,
                fix: fix.to_string(),
            })
        };
        for (k, v) in [
            ("length_m", c.length_m),
            ("width_m", c.width_m),
            ("height_m", c.height_m),
            ("goal_distance_m", c.goal_distance_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("corridor.{k} = {v}"), "use a finite length > 0 in metres");
            }
        }
        if c.goal_distance_m >= c.length_m {
            return bad(
                format!(
                    "corridor.goal_distance_m = {} is not inside the corridor (length_m = {})",
                    c.goal_distance_m, c.length_m
                ),
                "make goal_distance_m smaller than length_m",
            );
        }
        if c.start_y_m.abs() >= c.width_m / 2.0 || c.start_h_m <= 0.0 || c.start_h_m >= c.height_m {
            return bad(
                format!("start [y, h] = [{}, {}] is outside the corridor", c.start_y_m, c.start_h_m),
                "put the start inside the corridor's width and height",
            );
        }
        for (i, m) in self.motifs.iter().enumerate() {
            match m {
                Motif::GapWall {
                    x_m,
                    thickness_m,
                    hole_y_m,
                    hole_h_m,
                    ..
                } => {
                    if hole_y_m.len() != hole_h_m.len() || hole_y_m.len() < 3 {
                        return bad(
                            format!("motif {i} (gap_wall) hole has {} y and {} h values", hole_y_m.len(), hole_h_m.len()),
                            "give hole_y_m and hole_h_m the same length, at least 3",
                        );
                    }
                    if !(*x_m > 0.0 && *x_m < c.length_m && *thickness_m > 0.0) {
                        return bad(
                            format!("motif {i} (gap_wall) x_m = {x_m}, thickness_m = {thickness_m}"),
                            "place the wall inside the corridor with thickness > 0",
                        );
                    }
                }
                Motif::StaticObstacles { obstacles } => {
                    for o in obstacles {
                        let dims = match o {
                            StaticObstacle::Tree { radius_m, height_m, .. } => vec![*radius_m, *height_m],
                            StaticObstacle::Box {
                                length_m,
                                width_m,
                                height_m,
                                ..
                            } => vec![*length_m, *width_m, *height_m],
                        };
                        if dims.iter().any(|d| !(d.is_finite() && *d > 0.0)) {
                            return bad(
                                format!("motif {i} has an obstacle with a size <= 0: {o:?}"),
                                "give every size in metres > 0",
                            );
                        }
                    }
                }
                Motif::Dynamic { throws } => {
                    for t in throws {
                        if !(t.size_m > 0.0 && t.speed_m_s > 0.0 && t.trigger_distance_m > 0.0) {
                            return bad(
                                format!("motif {i} has a throw with size, speed or trigger distance <= 0"),
                                "use positive values",
                            );
                        }
                    }
                }
            }
        }
        Ok(())
    }

    /// The random scene for `seed`: one motif of each kind, in random order, as in the paper.
    pub fn generate(seed: u64) -> Self {
        let mut rng = Rng::new(seed.wrapping_mul(7919).wrapping_add(17));
        let corridor = Corridor {
            length_m: 14.0,
            width_m: 4.5,
            height_m: 3.65,
            goal_heading_deg: rng.range(-180.0, 180.0).round(),
            goal_distance_m: 12.0,
            start_y_m: 0.0,
            start_h_m: 1.2,
            start_yaw_offset_deg: rng.range(-25.0, 25.0).round(),
            texture_seed: rng.next_u64() % 1_000_000,
        };
        let mut kinds = [0usize, 1, 2];
        rng.shuffle(&mut kinds);
        // Three segments of the corridor, one motif each.
        let seg_start = 2.2;
        let seg_len = 3.2;
        let motifs = kinds
            .iter()
            .enumerate()
            .map(|(i, k)| {
                let x0 = seg_start + i as f64 * seg_len;
                match k {
                    0 => gen_static(&mut rng, x0, seg_len, &corridor),
                    1 => gen_gap(&mut rng, x0, seg_len, &corridor),
                    _ => gen_dynamic(&mut rng, x0, seg_len, &corridor),
                }
            })
            .collect();
        Scenario {
            name: format!("seed-{seed}"),
            corridor,
            motifs,
        }
    }
}

fn gen_static(rng: &mut Rng, x0: f64, len: f64, c: &Corridor) -> Motif {
    let n = 2 + rng.index(3);
    let mut obstacles: Vec<StaticObstacle> = Vec::new();
    let mut placed: Vec<(f64, f64, f64)> = Vec::new();
    let half = c.width_m / 2.0;
    let mut tries = 0;
    while obstacles.len() < n && tries < 200 {
        tries += 1;
        let is_tree = rng.unit() < 0.6;
        let r_foot = if is_tree { rng.range(0.12, 0.3) } else { rng.range(0.25, 0.4) };
        let x = rng.range(x0 + 0.4, x0 + len - 0.4);
        // The first obstacle blocks the straight line; the others go anywhere.
        let y = if obstacles.is_empty() {
            rng.range(-0.4, 0.4)
        } else {
            rng.range(-half + 0.5, half - 0.5)
        };
        // Keep at least 0.9 m of free passage between obstacles.
        if placed
            .iter()
            .any(|&(px, py, pr)| ((px - x).powi(2) + (py - y).powi(2)).sqrt() < pr + r_foot + 0.9)
        {
            continue;
        }
        placed.push((x, y, r_foot * if is_tree { 1.0 } else { 1.42 }));
        obstacles.push(if is_tree {
            StaticObstacle::Tree {
                x_m: x,
                y_m: y,
                radius_m: r_foot,
                height_m: c.height_m,
                texture: Texture::Bark,
            }
        } else {
            let l = 2.0 * r_foot;
            StaticObstacle::Box {
                x_m: x,
                y_m: y,
                length_m: l,
                width_m: rng.range(0.4, 0.8),
                height_m: rng.range(1.15, 1.28),
                yaw_deg: rng.range(0.0, 90.0).round(),
                texture: if rng.unit() < 0.5 { Texture::Rock } else { Texture::Moss },
            }
        });
    }
    Motif::StaticObstacles { obstacles }
}

/// Diameter of the largest circle inside a polygon: the narrowest place an object must pass
/// through a hole of that shape. (For a non-convex hole it is smaller than the caliper width.)
pub fn inscribed_diameter(poly: &[[f64; 2]]) -> f64 {
    use crate::sim::scene::{distance_to_polygon, point_in_polygon};
    let radius = |x: f64, y: f64| {
        if point_in_polygon(x, y, poly) {
            distance_to_polygon(x, y, poly)
        } else {
            0.0
        }
    };
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in poly {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    // A grid over the bounds, then a pattern search around the best node.
    const N: usize = 48;
    let step = [(hi[0] - lo[0]) / N as f64, (hi[1] - lo[1]) / N as f64];
    let mut best = (0.0, [0.0; 2]);
    for i in 0..=N {
        for j in 0..=N {
            let c = [lo[0] + i as f64 * step[0], lo[1] + j as f64 * step[1]];
            let r = radius(c[0], c[1]);
            if r > best.0 {
                best = (r, c);
            }
        }
    }
    let mut h = [step[0], step[1]];
    while h[0].max(h[1]) > 1e-5 {
        let c = best.1;
        let moved = [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)]
            .iter()
            .map(|(a, b)| [c[0] + a * h[0], c[1] + b * h[1]])
            .map(|q| (radius(q[0], q[1]), q))
            .fold(best, |b, q| if q.0 > b.0 { q } else { b });
        if moved.0 > best.0 {
            best = moved;
        } else {
            h = [h[0] / 2.0, h[1] / 2.0];
        }
    }
    2.0 * best.0
}

/// Minimum caliper width of a polygon (its narrowest extent over all directions).
pub fn min_caliper_width(poly: &[[f64; 2]]) -> f64 {
    (0..180)
        .map(|d| {
            let a = (d as f64).to_radians();
            let (s, c) = a.sin_cos();
            let proj = poly.iter().map(|p| p[0] * c + p[1] * s);
            let (lo, hi) = proj.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
            hi - lo
        })
        .fold(f64::INFINITY, f64::min)
}

fn gen_gap(rng: &mut Rng, x0: f64, len: f64, _c: &Corridor) -> Motif {
    let narrowest = rng.range(0.5, 0.85);
    // A star-shaped blob with random lobes (non-convex for some seeds), scaled so its narrowest
    // width, the diameter of the largest circle that fits in it, is `narrowest`.
    let n = 24;
    let lobes = 2 + rng.index(3);
    let phase = rng.range(0.0, std::f64::consts::TAU);
    let amp = rng.range(0.0, 0.3);
    let aspect = rng.range(1.0, 1.8);
    let rot = rng.range(0.0, std::f64::consts::PI);
    let raw: Vec<[f64; 2]> = (0..n)
        .map(|i| {
            let t = i as f64 / n as f64 * std::f64::consts::TAU;
            let r = 1.0 + amp * (lobes as f64 * t + phase).sin() + 0.08 * rng.range(-1.0, 1.0);
            let (px, py) = (r * t.cos() * aspect, r * t.sin());
            let (s, co) = rot.sin_cos();
            [px * co - py * s, px * s + py * co]
        })
        .collect();
    let scale = narrowest / inscribed_diameter(&raw);
    let cy = rng.range(-0.7, 0.7);
    let ch = rng.range(1.0, 1.7);
    let hole: Vec<[f64; 2]> = raw.iter().map(|p| [cy + p[0] * scale, (ch + p[1] * scale).max(0.2)]).collect();

    let round = |v: f64| (v * 1000.0).round() / 1000.0;
    Motif::GapWall {
        x_m: x0 + len * 0.6,
        thickness_m: 0.05,
        texture: Texture::Rock,
        hole_y_m: hole.iter().map(|p| round(p[0])).collect(),
        hole_h_m: hole.iter().map(|p| round(p[1])).collect(),
    }
}

fn gen_dynamic(rng: &mut Rng, x0: f64, len: f64, _c: &Corridor) -> Motif {
    let n = 1 + rng.index(2);
    let throws = (0..n)
        .map(|i| {
            let is_ball = rng.unit() < 0.6;
            let speed = rng.range(2.0, 5.0);
            Throw {
                object: if is_ball { ThrownObject::Ball } else { ThrownObject::Box },
                size_m: if is_ball { rng.range(0.2, 0.24) } else { rng.range(0.25, 0.3) },
                from: [
                    x0 + len * (0.55 + 0.35 * i as f64),
                    rng.sign() * rng.range(0.3, 1.3),
                    rng.range(0.9, 2.0),
                ],
                speed_m_s: speed,
                // Flight times of 0.8-1.0 s, as a person throwing at a passing drone.
                trigger_distance_m: (speed * rng.range(0.8, 1.0)).max(1.3),
                texture: if is_ball { Texture::Leather } else { Texture::Cardboard },
            }
        })
        .collect();
    Motif::Dynamic { throws }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generated_scenarios_round_trip_and_have_all_motifs() {
        for seed in 0..20 {
            let s = Scenario::generate(seed);
            let text = s.to_toml();
            let back = Scenario::from_toml_str(&text, "mem").unwrap();
            assert_eq!(s, back);
            let mut kinds: Vec<_> = s.motifs.iter().map(|m| m.kind_name()).collect();
            kinds.sort();
            assert_eq!(kinds, vec!["dynamic", "gap", "static"]);
            for m in &s.motifs {
                if let Motif::GapWall { .. } = m {
                    let hole = m.hole().expect("gap wall");
                    let w = inscribed_diameter(&hole);
                    assert!((0.49..=0.86).contains(&w), "seed {seed}: narrowest {w}");
                    assert!(min_caliper_width(&hole) >= w - 1e-3, "seed {seed}");
                }
            }
        }
        assert_ne!(Scenario::generate(1), Scenario::generate(2));
        assert_eq!(Scenario::generate(5), Scenario::generate(5));
    }

    #[test]
    fn the_narrowest_width_of_a_hole_is_the_largest_circle_that_fits() {
        // A 0.6 x 1.0 rectangle: the circle is 0.6 across, as its caliper width.
        let rect = [[0.0, 0.0], [0.6, 0.0], [0.6, 1.0], [0.0, 1.0]];
        assert!((inscribed_diameter(&rect) - 0.6).abs() < 1e-3);
        assert!((min_caliper_width(&rect) - 0.6).abs() < 1e-9);
        // An L of two 0.3 m wide arms, 1 m long: 1 m of caliper width, but nothing wider
        // than about 0.3 m (0.41 at the corner) fits.
        let l = [[0.0, 0.0], [1.0, 0.0], [1.0, 0.3], [0.3, 0.3], [0.3, 1.0], [0.0, 1.0]];
        let d = inscribed_diameter(&l);
        assert!((0.3..0.45).contains(&d), "{d}");
        assert!(min_caliper_width(&l) > 0.7);
    }

    #[test]
    fn unknown_motif_field_is_an_error() {
        let mut text = Scenario::generate(0).to_toml();
        text = text.replacen("[corridor]", "[corridor]\nwidht_m = 3.0", 1);
        let e = Scenario::from_toml_str(&text, "bad.toml").unwrap_err().to_string();
        assert!(e.contains("widht_m"), "{e}");
    }
}
