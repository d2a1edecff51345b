//! Photometric augmentation and the sensor model, applied after the exact flow is known (none
//! of it moves a pixel, so the flow stays exact): gain, offset and gamma per pair with a small
//! flicker between the two frames, motion blur along each pixel's flow (a fraction of the frame
//! interval as exposure), defocus, Gaussian read noise and signal-dependent shot noise, then
//! 8-bit quantisation. The sensor is monochrome: one channel.

use super::Sample;
use crate::sim::rng::Rng;

/// What was applied to a pair (recorded in the manifest).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Applied {
    pub gain: f32,
    pub offset: f32,
    pub gamma: f32,
    /// Exposure as a fraction of the frame interval (0 = no motion blur).
    pub motion_blur: f32,
    /// Gaussian defocus sigma, pixels (0 = none).
    pub defocus_px: f32,
    /// Read-noise sigma, 8-bit levels.
    pub noise_levels: f32,
}

fn gauss(rng: &mut Rng) -> f32 {
    ((0..6).map(|_| rng.unit()).sum::<f64>() - 3.0) as f32
}

fn bilinear(img: &[f32], w: usize, h: usize, x: f32, y: f32) -> f32 {
    let x = x.clamp(0.0, (w - 1) as f32);
    let y = y.clamp(0.0, (h - 1) as f32);
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (tx, ty) = (x - x0 as f32, y - y0 as f32);
    let top = img[y0 * w + x0] * (1.0 - tx) + img[y0 * w + x1] * tx;
    let bot = img[y1 * w + x0] * (1.0 - tx) + img[y1 * w + x1] * tx;
    top * (1.0 - ty) + bot * ty
}

/// Average along `exposure` of each pixel's flow, centred on the pixel.
fn motion_blur(img: &[f32], s: &Sample, exposure: f32) -> Vec<f32> {
    let (w, h) = (s.width, s.height);
    let mut out = img.to_vec();
    for r in 0..h {
        for c in 0..w {
            let i = r * w + c;
            let (u, v) = (s.u[i], s.v[i]);
            if !crate::flow::flo::is_known(u, v) {
                continue;
            }
            let len = exposure * u.hypot(v);
            let taps = (len.ceil() as usize + 1).clamp(2, 16);
            let mut acc = 0.0;
            for t in 0..taps {
                let f = (t as f32 / (taps - 1) as f32 - 0.5) * exposure;
                acc += bilinear(img, w, h, c as f32 + f * u, r as f32 + f * v);
            }
            out[i] = acc / taps as f32;
        }
    }
    out
}

fn gaussian_blur(img: &[f32], w: usize, h: usize, sigma: f32) -> Vec<f32> {
    let rad = (3.0 * sigma).ceil() as i64;
    let kernel: Vec<f32> = (-rad..=rad).map(|d| (-(d * d) as f32 / (2.0 * sigma * sigma)).exp()).collect();
    let sum: f32 = kernel.iter().sum();
    let kernel: Vec<f32> = kernel.iter().map(|k| k / sum).collect();
    let pass = |src: &[f32], horizontal: bool| -> Vec<f32> {
        let mut dst = vec![0f32; src.len()];
        for r in 0..h as i64 {
            for c in 0..w as i64 {
                let mut acc = 0.0;
                for (k, d) in kernel.iter().zip(-rad..=rad) {
                    let (cc, rr) = if horizontal {
                        ((c + d).clamp(0, w as i64 - 1), r)
                    } else {
                        (c, (r + d).clamp(0, h as i64 - 1))
                    };
                    acc += k * src[(rr * w as i64 + cc) as usize];
                }
                dst[(r * w as i64 + c) as usize] = acc;
            }
        }
        dst
    };
    pass(&pass(img, true), false)
}

/// 8-bit frames from a clean pair; `augment` false gives plain quantisation.
pub fn finish(s: &Sample, rng: &mut Rng, augment: bool) -> (Vec<u8>, Vec<u8>, Applied) {
    let q = |img: &[f32]| img.iter().map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8).collect::<Vec<u8>>();
    if !augment {
        return (q(&s.frame1), q(&s.frame2), Applied::default());
    }
    let photometric = rng.unit() < 0.8;
    let (gain, offset, gamma) = if photometric {
        (
            rng.range(0.6, 1.4) as f32,
            rng.range(-0.15, 0.15) as f32,
            (rng.range(-0.35, 0.4) as f32).exp(),
        )
    } else {
        (1.0, 0.0, 1.0)
    };
    let exposure = if rng.unit() < 0.3 { rng.range(0.1, 0.6) as f32 } else { 0.0 };
    let defocus = if rng.unit() < 0.15 { rng.range(0.5, 1.2) as f32 } else { 0.0 };
    let read = if rng.unit() < 0.85 { rng.range(0.0, 4.0) as f32 } else { 0.0 };
    let shot = rng.range(0.0, 0.015) as f32;
    let mut frames = Vec::with_capacity(2);
    for img in [&s.frame1, &s.frame2] {
        let mut x = if exposure > 0.0 {
            motion_blur(img, s, exposure)
        } else {
            img.clone()
        };
        if defocus > 0.0 {
            x = gaussian_blur(&x, s.width, s.height, defocus);
        }
        // Flicker: small independent change of gain and offset per frame.
        let (fg, fo) = if photometric {
            (1.0 + 0.03 * gauss(rng), 0.01 * gauss(rng))
        } else {
            (1.0, 0.0)
        };
        for v in &mut x {
            let lin = (*v * gain * fg + offset + fo).clamp(0.0, 1.0);
            let g = lin.powf(gamma);
            let noise = read / 255.0 * gauss(rng) + shot * g.sqrt() * gauss(rng);
            *v = g + noise;
        }
        frames.push(q(&x));
    }
    let f2 = frames.pop().expect("two frames");
    let f1 = frames.pop().expect("two frames");
    (
        f1,
        f2,
        Applied {
            gain,
            offset,
            gamma,
            motion_blur: exposure,
            defocus_px: defocus,
            noise_levels: read,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(w: usize, h: usize) -> Sample {
        let frame1: Vec<f32> = (0..w * h).map(|i| (i % w) as f32 / w as f32).collect();
        Sample {
            width: w,
            height: h,
            frame2: frame1.clone(),
            frame1,
            u: vec![4.0; w * h],
            v: vec![0.0; w * h],
            occluded: vec![false; w * h],
            moving: vec![false; w * h],
        }
    }

    #[test]
    fn motion_blur_smears_along_the_flow_only() {
        // A vertical edge blurred by horizontal flow gets a ramp; a horizontal edge does not.
        let (w, h) = (32, 32);
        let mut s = ramp(w, h);
        s.frame1 = (0..w * h).map(|i| if i % w < 16 { 0.0 } else { 1.0 }).collect();
        let b = motion_blur(&s.frame1.clone(), &s, 0.5);
        assert!(b[10 * w + 15] > 0.1 && b[10 * w + 15] < 0.9, "edge smeared: {}", b[10 * w + 15]);
        assert_eq!(b[10 * w + 5], 0.0);
        let horiz: Vec<f32> = (0..w * h).map(|i| if i / w < 16 { 0.0 } else { 1.0 }).collect();
        let b = motion_blur(&horiz, &s, 0.5);
        assert_eq!(b, horiz);
    }

    #[test]
    fn augmentation_is_deterministic_and_changes_intensities() {
        let s = ramp(40, 30);
        let a = finish(&s, &mut Rng::new(9), true);
        let b = finish(&s, &mut Rng::new(9), true);
        assert_eq!(a, b);
        let (c1, _, _) = finish(&s, &mut Rng::new(9), false);
        let differs = (0..20).any(|seed| finish(&s, &mut Rng::new(seed), true).0 != c1);
        assert!(differs);
        // Plain quantisation is exact.
        assert_eq!(c1[39], (39.0f32 / 40.0 * 255.0).round() as u8);
    }
}
