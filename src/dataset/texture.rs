//! Periodic raster textures for the 2-D generator: fractal value noise, gratings, checkers and
//! bricks, dots, and near-flat low-contrast surfaces (where flow is ambiguous, so the
//! uncertainty has something to learn). Seamless on a 256 x 256 torus, sampled bilinearly.

use crate::sim::rng::Rng;

/// Side of every texture (a power of two: wrapping is a mask).
pub const SIDE: usize = 256;
const MASK: usize = SIDE - 1;

#[derive(Clone, Debug)]
pub struct Texture2 {
    pub data: Vec<f32>,
}

fn hash2(x: usize, y: usize, seed: u64) -> f32 {
    let mut h = (x as u64).wrapping_mul(0x9E37_79B1_85EB_CA87) ^ (y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F) ^ seed;
    h ^= h >> 33;
    h = h.wrapping_mul(0xFF51_AFD7_ED55_8CCD);
    h ^= h >> 33;
    (h >> 40) as f32 / (1u64 << 24) as f32
}

/// Value noise with `period` lattice cells across the texture (periodic).
fn value_noise(period: usize, seed: u64) -> Vec<f32> {
    let cell = SIDE as f32 / period as f32;
    let mut out = vec![0f32; SIDE * SIDE];
    for y in 0..SIDE {
        let fy = y as f32 / cell;
        let (iy, ty) = (fy.floor() as usize, fy.fract());
        let sy = ty * ty * (3.0 - 2.0 * ty);
        for x in 0..SIDE {
            let fx = x as f32 / cell;
            let (ix, tx) = (fx.floor() as usize, fx.fract());
            let sx = tx * tx * (3.0 - 2.0 * tx);
            let g = |a: usize, b: usize| hash2(a % period, b % period, seed);
            let top = g(ix, iy) * (1.0 - sx) + g(ix + 1, iy) * sx;
            let bot = g(ix, iy + 1) * (1.0 - sx) + g(ix + 1, iy + 1) * sx;
            out[y * SIDE + x] = top * (1.0 - sy) + bot * sy;
        }
    }
    out
}

fn fractal(rng: &mut Rng) -> Vec<f32> {
    let base = [2usize, 4, 8, 16, 32][rng.index(5)];
    let octaves = 1 + rng.index(5);
    let persistence = rng.range(0.35, 0.75) as f32;
    let mut acc = vec![0f32; SIDE * SIDE];
    let (mut amp, mut period) = (1.0f32, base);
    for _ in 0..octaves {
        if period > SIDE / 2 {
            break;
        }
        let n = value_noise(period, rng.next_u64());
        for (a, v) in acc.iter_mut().zip(n) {
            *a += amp * v;
        }
        amp *= persistence;
        period *= 2;
    }
    acc
}

fn grating(rng: &mut Rng) -> Vec<f32> {
    // Sums of sinusoids with integer cycles across the texture, so they tile.
    let k = 1 + rng.index(3);
    let waves: Vec<(f32, f32, f32, f32)> = (0..k)
        .map(|_| {
            let fx = rng.index(25) as f32 - 12.0;
            let fy = rng.index(25) as f32 - 12.0;
            (fx, fy, rng.range(0.0, std::f64::consts::TAU) as f32, rng.range(0.3, 1.0) as f32)
        })
        .collect();
    let noise = value_noise(16, rng.next_u64());
    let square = rng.unit() < 0.4;
    let tau = std::f32::consts::TAU;
    (0..SIDE * SIDE)
        .map(|i| {
            let (x, y) = ((i % SIDE) as f32 / SIDE as f32, (i / SIDE) as f32 / SIDE as f32);
            let s: f32 = waves
                .iter()
                .map(|&(fx, fy, ph, a)| {
                    let w = (tau * (fx * x + fy * y) + ph).sin();
                    a * if square { w.signum() * w.abs().powf(0.3) } else { w }
                })
                .sum();
            s + 0.6 * noise[i]
        })
        .collect()
}

fn checker(rng: &mut Rng) -> Vec<f32> {
    let cell = [8usize, 16, 32, 64][rng.index(4)];
    let bricks = rng.unit() < 0.5;
    let seed = rng.next_u64();
    let noise = value_noise(32, rng.next_u64());
    let n = SIDE / cell;
    (0..SIDE * SIDE)
        .map(|i| {
            let (x, y) = (i % SIDE, i / SIDE);
            let row = y / cell;
            let shift = if bricks && row % 2 == 1 { cell / 2 } else { 0 };
            let col = ((x + shift) & MASK) / cell;
            hash2(col % n, row % n, seed) + 0.25 * noise[i]
        })
        .collect()
}

fn dots(rng: &mut Rng) -> Vec<f32> {
    let mut img = value_noise(8, rng.next_u64());
    for v in &mut img {
        *v *= 0.4;
    }
    let count = 20 + rng.index(150);
    let rmax = rng.range(3.0, 20.0);
    for _ in 0..count {
        let (cx, cy) = (rng.range(0.0, SIDE as f64), rng.range(0.0, SIDE as f64));
        let r = rng.range(1.5, rmax);
        let val = rng.unit() as f32;
        let ri = r.ceil() as i64;
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                if ((dx * dx + dy * dy) as f64) <= r * r {
                    let x = ((cx as i64 + dx).rem_euclid(SIDE as i64)) as usize;
                    let y = ((cy as i64 + dy).rem_euclid(SIDE as i64)) as usize;
                    img[y * SIDE + x] = val;
                }
            }
        }
    }
    img
}

impl Texture2 {
    /// A random texture, contrast-normalised to a random mean and spread in [0, 1].
    pub fn random(rng: &mut Rng) -> Self {
        let pick = rng.unit();
        let (raw, spread) = if pick < 0.35 {
            (fractal(rng), rng.range(0.08, 0.3))
        } else if pick < 0.5 {
            (grating(rng), rng.range(0.08, 0.3))
        } else if pick < 0.65 {
            (checker(rng), rng.range(0.08, 0.3))
        } else if pick < 0.85 {
            (dots(rng), rng.range(0.08, 0.3))
        } else {
            // Nearly flat: little texture to match.
            (fractal(rng), rng.range(0.005, 0.04))
        };
        let n = raw.len() as f32;
        let mean = raw.iter().sum::<f32>() / n;
        let sd = (raw.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / n).sqrt().max(1e-6);
        let target = rng.range(0.15, 0.85) as f32;
        let spread = spread as f32;
        Self {
            data: raw.iter().map(|v| (target + (v - mean) / sd * spread).clamp(0.0, 1.0)).collect(),
        }
    }

    /// Bilinear, wrapping.
    pub fn sample(&self, x: f32, y: f32) -> f32 {
        let (fx, fy) = (x.floor(), y.floor());
        let (tx, ty) = (x - fx, y - fy);
        let x0 = (fx as i64).rem_euclid(SIDE as i64) as usize;
        let y0 = (fy as i64).rem_euclid(SIDE as i64) as usize;
        let (x1, y1) = ((x0 + 1) & MASK, (y0 + 1) & MASK);
        let d = &self.data;
        let top = d[y0 * SIDE + x0] * (1.0 - tx) + d[y0 * SIDE + x1] * tx;
        let bot = d[y1 * SIDE + x0] * (1.0 - tx) + d[y1 * SIDE + x1] * tx;
        top * (1.0 - ty) + bot * ty
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn textures_tile_and_stay_in_range() {
        let mut rng = Rng::new(11);
        for _ in 0..12 {
            let t = Texture2::random(&mut rng);
            assert!(t.data.iter().all(|v| (0.0..=1.0).contains(v)));
            // Wrapping: one period further is the same value.
            for &(x, y) in &[(3.3f32, 7.9f32), (250.5, 255.7), (-4.2, 100.0)] {
                assert!((t.sample(x, y) - t.sample(x + SIDE as f32, y - SIDE as f32)).abs() < 1e-5);
            }
        }
    }
}
