//! Pictures of flow for people: the Middlebury colour wheel (Baker et al., "A Database and
//! Evaluation Methodology for Optical Flow": hue = direction, saturation = magnitude relative
//! to the largest, unknown flow black) and an uncertainty heat map (OpenCV's inferno map).

use super::flo::is_known;
use opencv::core::{Mat, Vector};
use opencv::prelude::*;
use std::path::Path;

/// The 55 colours of the Middlebury wheel: red, yellow, green, cyan, blue, magenta segments of
/// 15, 6, 4, 11, 13 and 6 steps.
fn wheel() -> Vec<[f32; 3]> {
    let seg = [(15, 0), (6, 1), (4, 2), (11, 3), (13, 4), (6, 5)];
    let mut w = Vec::with_capacity(55);
    for (n, s) in seg {
        for i in 0..n {
            let t = 255.0 * i as f32 / n as f32;
            w.push(match s {
                0 => [255.0, t, 0.0],
                1 => [255.0 - t, 255.0, 0.0],
                2 => [0.0, 255.0, t],
                3 => [0.0, 255.0 - t, 255.0],
                4 => [t, 0.0, 255.0],
                _ => [255.0, 0.0, 255.0 - t],
            });
        }
    }
    w
}

/// Colour of flow (u, v) already divided by the normalising radius.
fn colour(wheel: &[[f32; 3]], fx: f32, fy: f32) -> [u8; 3] {
    let n = wheel.len();
    let rad = fx.hypot(fy);
    let a = (-fy).atan2(-fx) / std::f32::consts::PI;
    let fk = (a + 1.0) / 2.0 * (n - 1) as f32;
    let k0 = (fk.floor() as usize).min(n - 1);
    let k1 = (k0 + 1) % n;
    let f = fk - k0 as f32;
    let mut out = [0u8; 3];
    for (ch, o) in out.iter_mut().enumerate() {
        let c0 = wheel[k0][ch] / 255.0;
        let c1 = wheel[k1][ch] / 255.0;
        let mut c = (1.0 - f) * c0 + f * c1;
        if rad <= 1.0 {
            c = 1.0 - rad * (1.0 - c);
        } else {
            c *= 0.75;
        }
        *o = (255.0 * c).round().clamp(0.0, 255.0) as u8;
    }
    out
}

/// RGB bytes of the colour-coded flow, normalised by `max_rad` or else by the largest known
/// magnitude; returns the radius used.
pub fn flow_rgb(u: &[f32], v: &[f32], max_rad: Option<f32>) -> (Vec<u8>, f32) {
    let largest = u
        .iter()
        .zip(v)
        .filter(|(a, b)| is_known(**a, **b))
        .map(|(a, b)| a.hypot(*b))
        .fold(0f32, f32::max);
    let r = max_rad.unwrap_or(largest).max(1e-6);
    let wh = wheel();
    let mut rgb = Vec::with_capacity(3 * u.len());
    for (a, b) in u.iter().zip(v) {
        if is_known(*a, *b) {
            rgb.extend_from_slice(&colour(&wh, a / r, b / r));
        } else {
            rgb.extend_from_slice(&[0, 0, 0]);
        }
    }
    (rgb, r)
}

fn write_bgr(path: &Path, bgr: &Mat) -> anyhow::Result<()> {
    if !opencv::imgcodecs::imwrite(path.to_string_lossy().as_ref(), bgr, &Vector::new())? {
        anyhow::bail!("could not write {}", path.display());
    }
    Ok(())
}

/// Write RGB bytes as a PNG.
pub fn write_rgb_png(path: &Path, w: usize, h: usize, rgb: &[u8]) -> anyhow::Result<()> {
    let bgr: Vec<u8> = rgb.chunks_exact(3).flat_map(|p| [p[2], p[1], p[0]]).collect();
    let m = Mat::new_rows_cols_with_data(h as i32, 3 * w as i32, &bgr)?;
    let m = m.reshape(3, h as i32)?;
    write_bgr(path, &m.try_clone()?)
}

/// Uncertainty heat map (inferno: black = certain, yellow = `full_scale` pixels or more).
pub fn write_sigma_png(path: &Path, w: usize, h: usize, sigma: &[f32], full_scale: f32) -> anyhow::Result<()> {
    let g: Vec<u8> = sigma
        .iter()
        .map(|s| {
            if s.is_finite() {
                (s / full_scale.max(1e-6) * 255.0).round().clamp(0.0, 255.0) as u8
            } else {
                255
            }
        })
        .collect();
    let m = Mat::new_rows_cols_with_data(h as i32, w as i32, &g)?;
    let mut heat = Mat::default();
    opencv::imgproc::apply_color_map(&m, &mut heat, opencv::imgproc::COLORMAP_INFERNO)?;
    write_bgr(path, &heat)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_wheel_follows_middlebury() {
        let w = wheel();
        assert_eq!(w.len(), 55);
        let c = |u: f32, v: f32| colour(&w, u, v);
        let near = |a: [u8; 3], b: [u8; 3]| a.iter().zip(&b).all(|(x, y)| (*x as i32 - *y as i32).abs() <= 1);
        // Middlebury's key: right red, down yellow, left cyan-blue, up violet; centre white.
        assert_eq!(c(0.0, 0.0), [255, 255, 255]);
        // (atan2(-0, -1) = -pi: exactly rightward flow starts the wheel, pure red.)
        assert!(near(c(1.0, 0.0), [255, 0, 0]), "{:?}", c(1.0, 0.0));
        assert!(near(c(0.0, 1.0), [255, 230, 0]), "{:?}", c(0.0, 1.0));
        assert!(near(c(-1.0, 0.0), [0, 209, 255]), "{:?}", c(-1.0, 0.0));
        assert!(near(c(0.0, -1.0), [88, 0, 255]), "{:?}", c(0.0, -1.0));
        // Half the radius: halfway to white; beyond the radius: darkened to 75 %.
        assert!(near(c(0.5, 0.0), [255, 128, 128]), "{:?}", c(0.5, 0.0));
        assert!(near(c(2.0, 0.0), [191, 0, 0]), "{:?}", c(2.0, 0.0));
        // Slightly upward of right: the far end of the wheel (magenta-red).
        assert!(near(c(1.0, -1e-4), [255, 0, 43]), "{:?}", c(1.0, -1e-4));
    }

    #[test]
    fn flow_image_normalises_by_the_largest_known_flow_and_blacks_out_unknown() {
        let u = [2.0, 1.0, super::super::flo::UNKNOWN];
        let v = [0.0, 0.0, 0.0];
        let (rgb, r) = flow_rgb(&u, &v, None);
        assert_eq!(r, 2.0);
        assert_eq!(&rgb[6..9], &[0, 0, 0]);
        assert_eq!(rgb[0..3], colour(&wheel(), 1.0, 0.0));
        assert_eq!(rgb[3..6], colour(&wheel(), 0.5, 0.0));
        let (_, r) = flow_rgb(&u, &v, Some(8.0));
        assert_eq!(r, 8.0);
    }
}
