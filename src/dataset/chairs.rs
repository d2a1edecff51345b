//! FlyingChairs-like 2-D pairs: textured shapes (polygons, smooth blobs, ellipses, small
//! clutter) over a textured background, each layer under its own random affine motion, large
//! displacements included. Layers are ordered back to front; the flow of a pixel is the motion
//! of the topmost layer covering it, exact, and it is occluded where a layer above covers the
//! point's new position in the second frame.

use super::texture::Texture2;
use super::Sample;
use crate::sim::rng::Rng;
use std::f32::consts::PI;

/// 2-D affine map `p -> [a b; c d] p + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Affine {
    pub m: [f32; 4],
    pub t: [f32; 2],
}

impl Affine {
    /// Translate(centre) * Rotate(angle) * Scale(sx, sy).
    pub fn trs(centre: [f32; 2], angle: f32, sx: f32, sy: f32) -> Self {
        let (s, c) = angle.sin_cos();
        Self {
            m: [c * sx, -s * sy, s * sx, c * sy],
            t: centre,
        }
    }

    pub fn apply(&self, p: [f32; 2]) -> [f32; 2] {
        [
            self.m[0] * p[0] + self.m[1] * p[1] + self.t[0],
            self.m[2] * p[0] + self.m[3] * p[1] + self.t[1],
        ]
    }

    pub fn inverse(&self) -> Self {
        let [a, b, c, d] = self.m;
        let det = a * d - b * c;
        let m = [d / det, -b / det, -c / det, a / det];
        let t = [-(m[0] * self.t[0] + m[1] * self.t[1]), -(m[2] * self.t[0] + m[3] * self.t[1])];
        Self { m, t }
    }

    /// `self` after `other`: p -> self(other(p)).
    pub fn compose(&self, other: &Affine) -> Self {
        let [a, b, c, d] = self.m;
        let [e, f, g, h] = other.m;
        Self {
            m: [a * e + b * g, a * f + b * h, c * e + d * g, c * f + d * h],
            t: self.apply(other.t),
        }
    }
}

/// A layer's outline in its own coordinates (image pixels at unit scale, centred on 0).
#[derive(Clone, Debug)]
pub enum Outline {
    /// Covers everything (the background).
    Full,
    /// Simple star-shaped polygon (even-odd rule).
    Polygon(Vec<[f32; 2]>),
    /// r(theta) = r0 (1 + sum a_k sin(k theta + phase_k)).
    Blob {
        r0: f32,
        harmonics: Vec<(f32, f32)>,
    },
    Ellipse {
        a: f32,
        b: f32,
    },
}

impl Outline {
    pub fn contains(&self, p: [f32; 2]) -> bool {
        match self {
            Outline::Full => true,
            Outline::Polygon(poly) => {
                let (x, y) = (p[0], p[1]);
                let mut inside = false;
                let mut j = poly.len() - 1;
                for i in 0..poly.len() {
                    let (xi, yi, xj, yj) = (poly[i][0], poly[i][1], poly[j][0], poly[j][1]);
                    if (yi > y) != (yj > y) && x < (xj - xi) * (y - yi) / (yj - yi) + xi {
                        inside = !inside;
                    }
                    j = i;
                }
                inside
            }
            Outline::Blob { r0, harmonics } => {
                let r2 = p[0] * p[0] + p[1] * p[1];
                let rmax = r0 * (1.0 + harmonics.iter().map(|h| h.0.abs()).sum::<f32>());
                if r2 > rmax * rmax {
                    return false;
                }
                let th = p[1].atan2(p[0]);
                let r = r0
                    * (1.0
                        + harmonics
                            .iter()
                            .enumerate()
                            .map(|(k, (a, ph))| a * ((k + 1) as f32 * th + ph).sin())
                            .sum::<f32>());
                r2 <= r * r
            }
            Outline::Ellipse { a, b } => (p[0] / a).powi(2) + (p[1] / b).powi(2) <= 1.0,
        }
    }

    /// Radius of a circle around 0 that holds the outline.
    fn radius(&self) -> Option<f32> {
        match self {
            Outline::Full => None,
            Outline::Polygon(p) => Some(p.iter().map(|q| q[0].hypot(q[1])).fold(0.0, f32::max)),
            Outline::Blob { r0, harmonics } => Some(r0 * (1.0 + harmonics.iter().map(|h| h.0.abs()).sum::<f32>())),
            Outline::Ellipse { a, b } => Some(a.max(*b)),
        }
    }
}

pub struct Layer {
    pub outline: Outline,
    pub texture: Texture2,
    /// Texture coordinates = local coordinates + this offset.
    pub tex_offset: [f32; 2],
    /// Local -> image for frame 1 and frame 2, and their inverses.
    pub to_image: [Affine; 2],
    pub to_local: [Affine; 2],
    /// Image-space bounding box per frame (x0, y0, x1, y1); None = everywhere.
    pub bbox: [Option<[f32; 4]>; 2],
}

impl Layer {
    fn new(outline: Outline, texture: Texture2, tex_offset: [f32; 2], a1: Affine, a2: Affine) -> Self {
        let bbox = |a: &Affine| {
            outline.radius().map(|r| {
                // The image of a disc of radius r under the linear part: half-widths |row| * r.
                let hx = r * a.m[0].hypot(a.m[1]);
                let hy = r * a.m[2].hypot(a.m[3]);
                [a.t[0] - hx, a.t[1] - hy, a.t[0] + hx, a.t[1] + hy]
            })
        };
        Self {
            bbox: [bbox(&a1), bbox(&a2)],
            to_local: [a1.inverse(), a2.inverse()],
            to_image: [a1, a2],
            outline,
            texture,
            tex_offset,
        }
    }

    fn covers(&self, k: usize, p: [f32; 2]) -> Option<[f32; 2]> {
        if let Some(b) = self.bbox[k] {
            if p[0] < b[0] || p[0] > b[2] || p[1] < b[1] || p[1] > b[3] {
                return None;
            }
        }
        let q = self.to_local[k].apply(p);
        self.outline.contains(q).then_some(q)
    }
}

/// The layered 2-D scene of one pair.
pub struct ChairsScene {
    pub width: usize,
    pub height: usize,
    /// Back to front; layer 0 is the full-frame background.
    pub layers: Vec<Layer>,
}

impl ChairsScene {
    /// The topmost layer at image point `p` (continuous pixel coordinates, pixel (c, r) spans
    /// [c, c+1) x [r, r+1)) in frame `k` (0 or 1), and the point in its local coordinates.
    pub fn top(&self, k: usize, p: [f32; 2]) -> (usize, [f32; 2]) {
        for (j, l) in self.layers.iter().enumerate().rev() {
            if let Some(q) = l.covers(k, p) {
                return (j, q);
            }
        }
        (0, self.layers[0].to_local[k].apply(p))
    }

    /// Point-sampled intensity at image point `p` in frame `k`.
    pub fn sample(&self, k: usize, p: [f32; 2]) -> f32 {
        let (j, q) = self.top(k, p);
        let l = &self.layers[j];
        l.texture.sample(q[0] + l.tex_offset[0], q[1] + l.tex_offset[1])
    }

    /// Frame `k` with `ss` x `ss` samples per pixel (box filter).
    pub fn render(&self, k: usize, ss: usize) -> Vec<f32> {
        let ss = ss.max(1);
        let mut img = vec![0f32; self.width * self.height];
        let norm = 1.0 / (ss * ss) as f32;
        for r in 0..self.height {
            for c in 0..self.width {
                let mut acc = 0.0;
                for sy in 0..ss {
                    for sx in 0..ss {
                        let p = [c as f32 + (sx as f32 + 0.5) / ss as f32, r as f32 + (sy as f32 + 0.5) / ss as f32];
                        acc += self.sample(k, p);
                    }
                }
                img[r * self.width + c] = acc * norm;
            }
        }
        img
    }

    /// Exact flow at every pixel centre and whether the point is hidden (by a layer above) or
    /// out of the image in frame 2.
    pub fn flow(&self) -> (Vec<f32>, Vec<f32>, Vec<bool>) {
        let n = self.width * self.height;
        let (mut u, mut v, mut occ) = (vec![0f32; n], vec![0f32; n], vec![false; n]);
        for r in 0..self.height {
            for c in 0..self.width {
                let i = r * self.width + c;
                let p = [c as f32 + 0.5, r as f32 + 0.5];
                let (j, q) = self.top(0, p);
                let p2 = self.layers[j].to_image[1].apply(q);
                u[i] = p2[0] - p[0];
                v[i] = p2[1] - p[1];
                let inside = p2[0] >= 0.0 && p2[1] >= 0.0 && p2[0] < self.width as f32 && p2[1] < self.height as f32;
                occ[i] = !inside || self.top(1, p2).0 != j;
            }
        }
        (u, v, occ)
    }
}

/// Displacement length for a layer: mostly small to medium, a share large.
fn displacement(rng: &mut Rng, scale_px: f32, large: bool) -> [f32; 2] {
    let mag = if large {
        scale_px * rng.range(0.06, 0.25) as f32
    } else {
        // Exponential with mean 3 % of the width.
        -(1.0 - rng.unit() as f32).ln() * 0.03 * scale_px
    };
    let th = rng.range(0.0, 2.0 * std::f64::consts::PI) as f32;
    [mag * th.cos(), mag * th.sin()]
}

fn random_outline(rng: &mut Rng, r: f32) -> Outline {
    match rng.index(3) {
        0 => {
            let n = 3 + rng.index(6);
            let mut angles: Vec<f32> = (0..n).map(|_| rng.range(0.0, 2.0 * std::f64::consts::PI) as f32).collect();
            angles.sort_by(f32::total_cmp);
            // A star-shaped polygon: vertices at sorted angles, radii varied.
            Outline::Polygon(
                angles
                    .into_iter()
                    .map(|a| {
                        let rr = r * rng.range(0.45, 1.0) as f32;
                        [rr * a.cos(), rr * a.sin()]
                    })
                    .collect(),
            )
        }
        1 => {
            let k = 1 + rng.index(4);
            let harmonics = (0..k)
                .map(|_| {
                    (
                        rng.range(0.0, 0.3 / k as f64) as f32,
                        rng.range(0.0, 2.0 * std::f64::consts::PI) as f32,
                    )
                })
                .collect();
            Outline::Blob { r0: r * 0.75, harmonics }
        }
        _ => Outline::Ellipse {
            a: r,
            b: r * rng.range(0.3, 1.0) as f32,
        },
    }
}

/// One random layered scene of `width` x `height`.
pub fn scene(rng: &mut Rng, width: usize, height: usize) -> ChairsScene {
    let (w, h) = (width as f32, height as f32);
    let side = w.max(h);
    let centre = [w / 2.0, h / 2.0];
    let mut layers = Vec::new();
    // Background: a camera-like motion (small rotation and zoom), sometimes large.
    {
        let s = rng.range(0.7, 1.6) as f32;
        let a = rng.range(-0.3, 0.3) as f32;
        let a1 = Affine::trs(centre, a, s, s);
        let large = rng.unit() < 0.1;
        let d = displacement(rng, side * 0.6, large);
        let zoom = 1.0 + rng.range(-0.04, 0.04) as f32;
        let a2 = Affine::trs(
            [centre[0] + d[0], centre[1] + d[1]],
            a + rng.range(-0.04, 0.04) as f32,
            s * zoom,
            s * zoom,
        );
        let off = [rng.range(0.0, 256.0) as f32, rng.range(0.0, 256.0) as f32];
        layers.push(Layer::new(Outline::Full, Texture2::random(rng), off, a1, a2));
    }
    // Objects ("chairs") and clutter, back to front in random order.
    let n_obj = 2 + rng.index(9);
    let n_clutter = if rng.unit() < 0.6 { rng.index(25) } else { 0 };
    let mut kinds: Vec<bool> = std::iter::repeat_n(true, n_obj)
        .chain(std::iter::repeat_n(false, n_clutter))
        .collect();
    rng.shuffle(&mut kinds);
    for big in kinds {
        let r = if big {
            side * rng.range(0.06, 0.3) as f32
        } else {
            side * rng.range(0.012, 0.045) as f32
        };
        let outline = random_outline(rng, r);
        let pos = [rng.range(-0.1, 1.1) as f32 * w, rng.range(-0.1, 1.1) as f32 * h];
        let angle = rng.range(-PI as f64, PI as f64) as f32;
        let s = rng.range(0.8, 1.25) as f32;
        let aspect = rng.range(0.8, 1.25) as f32;
        let a1 = Affine::trs(pos, angle, s, s * aspect);
        let large = rng.unit() < 0.2;
        let d = displacement(rng, side, large);
        let zoom = 1.0 + rng.range(-0.15, 0.15) as f32;
        let a2 = Affine::trs(
            [pos[0] + d[0], pos[1] + d[1]],
            angle + rng.range(-0.3, 0.3) as f32,
            s * zoom,
            s * aspect * zoom * (1.0 + rng.range(-0.05, 0.05) as f32),
        );
        let off = [rng.range(0.0, 256.0) as f32, rng.range(0.0, 256.0) as f32];
        layers.push(Layer::new(outline, Texture2::random(rng), off, a1, a2));
    }
    ChairsScene { width, height, layers }
}

/// A clean pair (no photometric changes): frames rendered with 2 x 2 samples a pixel.
pub fn sample(rng: &mut Rng, width: usize, height: usize, supersample: usize) -> Sample {
    let s = scene(rng, width, height);
    let (u, v, occluded) = s.flow();
    Sample {
        width,
        height,
        frame1: s.render(0, supersample),
        frame2: s.render(1, supersample),
        u,
        v,
        occluded,
        // Every layer moves, the background too: no object moves on its own against a scene.
        moving: vec![false; width * height],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn affine_inverse_and_compose() {
        let a = Affine::trs([10.0, -4.0], 0.7, 1.3, 0.6);
        let b = Affine::trs([-2.0, 5.0], -0.2, 0.9, 1.1);
        let p = [3.5, -7.25];
        let q = a.inverse().apply(a.apply(p));
        assert!((q[0] - p[0]).abs() < 1e-4 && (q[1] - p[1]).abs() < 1e-4, "{q:?}");
        let ab = a.compose(&b).apply(p);
        let ab2 = a.apply(b.apply(p));
        assert!((ab[0] - ab2[0]).abs() < 1e-4 && (ab[1] - ab2[1]).abs() < 1e-4);
    }

    #[test]
    fn flow_is_exact_and_occlusion_follows_layer_order() {
        // The point seen at each pixel centre in frame 1, looked up at its flow target in frame
        // 2, is the same texture point on the same layer wherever it is not occluded.
        for seed in 0..6 {
            let mut rng = Rng::new(seed);
            let s = scene(&mut rng, 96, 72);
            let (u, v, occ) = s.flow();
            let (mut visible, mut occluded) = (0, 0);
            for r in 0..72 {
                for c in 0..96 {
                    let i = r * 96 + c;
                    let p = [c as f32 + 0.5, r as f32 + 0.5];
                    let p2 = [p[0] + u[i], p[1] + v[i]];
                    let (j1, q1) = s.top(0, p);
                    let (j2, q2) = s.top(1, p2);
                    if occ[i] {
                        occluded += 1;
                        continue;
                    }
                    visible += 1;
                    assert_eq!(j1, j2, "seed {seed} pixel ({c},{r})");
                    assert!((q1[0] - q2[0]).abs() < 1e-2 && (q1[1] - q2[1]).abs() < 1e-2, "{q1:?} {q2:?}");
                    assert!((s.sample(0, p) - s.sample(1, p2)).abs() < 1e-3);
                }
            }
            assert!(visible > 1000, "seed {seed}: {visible}");
            let _ = occluded;
        }
    }

    #[test]
    fn a_layer_above_hides_what_moves_under_it() {
        // Background moving right by 10 px, a still square on top: background pixels that land
        // under the square are occluded, the square's own pixels are not.
        let tex = |rng: &mut Rng| Texture2::random(rng);
        let mut rng = Rng::new(3);
        let still = Affine::trs([32.0, 24.0], 0.0, 1.0, 1.0);
        let bg = Layer::new(
            Outline::Full,
            tex(&mut rng),
            [0.0, 0.0],
            Affine::trs([32.0, 24.0], 0.0, 1.0, 1.0),
            Affine::trs([42.0, 24.0], 0.0, 1.0, 1.0),
        );
        let sq = Layer::new(
            Outline::Polygon(vec![[-8.0, -8.0], [8.0, -8.0], [8.0, 8.0], [-8.0, 8.0]]),
            tex(&mut rng),
            [0.0, 0.0],
            still,
            still,
        );
        let s = ChairsScene {
            width: 64,
            height: 48,
            layers: vec![bg, sq],
        };
        let (u, _, occ) = s.flow();
        let at = |c: usize, r: usize| r * 64 + c;
        assert_eq!(u[at(32, 24)], 0.0);
        assert!(!occ[at(32, 24)]);
        // (15, 24) + 10 = 25: inside the square (24..40): hidden.
        assert!((u[at(15, 24)] - 10.0).abs() < 1e-4 && occ[at(15, 24)]);
        // (5, 24) + 10 = 15: visible background.
        assert!(!occ[at(5, 24)]);
        // Leaving the image counts as not visible.
        assert!(occ[at(60, 5)]);
    }
}
