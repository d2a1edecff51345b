//! Refitting an estimator's flow where the images say it is wrong. An estimator's flow can miss
//! a small object that moves fast (the network's flow over a thrown ball follows the wall behind
//! it), and its uncertainty then says only that something is off. The images say more: where
//! the flow carries a pixel of the first frame to a very different grey level in the second
//! (the photometric residual), the flow is wrong, and the motion that does carry the region
//! across can be found by searching. Each connected region of high residual and high sigma gets
//! the scale and shift (`next(c + s (x - c) + t) = prev(x)`, `c` its centroid) that explain its
//! pixels best, when they explain them much better than the estimator's flow did; its sigma is
//! kept, so the region stays uncertain for everything downstream.
//!
//! [`Refit`] wraps any [`FlowEstimator`] (config `flow.refit_sources`); [`refit`] is the pure
//! step, [`fit`] the search for one region.

use super::{FlowError, FlowEstimator, FlowField, FramePair, Gray};
use crate::config::FlowConfig;

/// The best scale and shift for one region, and how well they explain it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Expansion {
    /// The point the scale is about: the centroid of the pixels compared (pixels).
    pub centre_px: [f64; 2],
    pub scale: f64,
    pub shift_px: [f64; 2],
    /// Mean absolute grey-level difference of the region's pixels at the best scale and shift.
    pub residual: f64,
    /// How much better the best coarse hypothesis is than the best one shifted 3 px or more
    /// from it: that one's residual over the best's (on the smoothed frames, plus one grey
    /// level each). Near 1 where the region's texture repeats and either shift fits.
    pub distinctness: f64,
}

/// Coarse scales tried, `MIN_SCALE + k * SCALE_STEP` for k in `0..=SCALE_STEPS`, with shifts
/// every 2 px within `SHIFT_PX` of the one given (unless [`Images::searching`] says how far);
/// then, around the best, scales a quarter step and shifts half a pixel apart.
const MIN_SCALE: f64 = 0.9;
const SCALE_STEP: f64 = 0.1;
const SCALE_STEPS: i32 = 6;
const SHIFT_PX: f64 = 8.0;
/// At most this many of a region's pixels are compared (evenly spaced in its list).
const MAX_PIXELS: usize = 200;

/// Grey level of `img` at (`x`, `y`), bilinear; None off the image.
pub fn bilinear(img: Gray, x: f64, y: f64) -> Option<f32> {
    let (w, h) = (img.width, img.height);
    if !(x >= 0.0 && y >= 0.0 && x <= (w - 1) as f64 && y <= (h - 1) as f64) {
        return None;
    }
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
    let p = |c: usize, r: usize| f32::from(img.data[r * w + c]);
    Some((1.0 - fy) * ((1.0 - fx) * p(x0, y0) + fx * p(x1, y0)) + fy * ((1.0 - fx) * p(x0, y1) + fx * p(x1, y1)))
}

/// The flow's photometric residual at each pixel of `prev`, |next(x + f(x)) - prev(x)| in grey
/// levels; None where the flow leaves the image. The images must be the flow's size.
pub fn photometric_residual(prev: Gray, next: Gray, flow: &FlowField) -> Vec<Option<f32>> {
    let w = flow.width;
    (0..w * flow.height)
        .map(|i| {
            let (x, y) = ((i % w) as f64 + f64::from(flow.u[i]), (i / w) as f64 + f64::from(flow.v[i]));
            bilinear(next, x, y).map(|n| (n - f32::from(prev.data[i])).abs())
        })
        .collect()
}

/// Two frames as [`fit`] searches them: as they are, and smoothed (a 5 x 5 box), where the
/// coarse search runs so that a hypothesis a pixel off still scores near the right one.
pub struct Images<'a> {
    pub prev: Gray<'a>,
    pub next: Gray<'a>,
    prev_smooth: Vec<u8>,
    next_smooth: Vec<u8>,
    /// Half width of the coarse shift search around the start shift, pixels.
    search_px: f64,
}

impl<'a> Images<'a> {
    /// None for images of different sizes, of fewer than 2 x 2 pixels, or whose data are not
    /// as long as their size says.
    pub fn new(prev: Gray<'a>, next: Gray<'a>) -> Option<Self> {
        usable(prev, next, prev.width, prev.height).then(|| Self {
            prev,
            next,
            prev_smooth: box5(prev),
            next_smooth: box5(next),
            search_px: SHIFT_PX,
        })
    }

    /// The same frames with the coarse shift search `search_px` either way of the start shift
    /// (8 px unless set).
    pub fn searching(self, search_px: f64) -> Self {
        Self { search_px, ..self }
    }
}

/// Whether `prev` and `next` are both `w` x `h` (at least 2 x 2) with as many bytes as that.
fn usable(prev: Gray, next: Gray, w: usize, h: usize) -> bool {
    let fits = |g: Gray| (g.width, g.height) == (w, h) && g.data.len() == w * h;
    w >= 2 && h >= 2 && fits(prev) && fits(next)
}

/// `img` through a 5 x 5 box filter (clamped at the edges).
fn box5(img: Gray) -> Vec<u8> {
    let (w, h) = (img.width, img.height);
    let pass = |src: &[u16], out: &mut [u16], along_rows: bool| {
        let (n, m) = if along_rows { (h, w) } else { (w, h) };
        for a in 0..n {
            for b in 0..m {
                let at = |k: usize| if along_rows { src[a * w + k] } else { src[k * w + a] };
                let sum: u16 = (b.saturating_sub(2)..(b + 3).min(m)).map(at).sum();
                let count = ((b + 3).min(m) - b.saturating_sub(2)) as u16;
                out[if along_rows { a * w + b } else { b * w + a }] = (sum + count / 2) / count;
            }
        }
    };
    let src: Vec<u16> = img.data.iter().map(|&p| u16::from(p)).collect();
    let (mut tmp, mut out) = (vec![0u16; w * h], vec![0u16; w * h]);
    pass(&src, &mut tmp, true);
    pass(&tmp, &mut out, false);
    out.into_iter().map(|p| p as u8).collect()
}

/// [`Expansion`] of the region `pixels` (indices into the first frame, row major) about the
/// centroid of the pixels compared (at most `MAX_PIXELS` of them, evenly spaced), shifts
/// searched around `shift0_px`: coarse on the smoothed frames, fine on the frames as they are. None for an empty region, a pixel outside the image, or where no
/// hypothesis keeps the region in view.
pub fn fit(img: &Images, pixels: &[usize], shift0_px: [f64; 2]) -> Option<Expansion> {
    search_region(img, pixels, shift0_px, f32::INFINITY, true)
}

/// [`fit`] with each pixel's difference counted at most `truncate_at` grey levels: a region
/// that is partly a moving object and partly what it uncovers is scored by the part that one
/// motion explains.
pub fn fit_truncated(img: &Images, pixels: &[usize], shift0_px: [f64; 2], truncate_at: f32) -> Option<Expansion> {
    search_region(img, pixels, shift0_px, truncate_at, true)
}

/// The residual [`fit`] leaves with the scale held at 1 (the best shift alone).
pub fn shift_residual(img: &Images, pixels: &[usize], shift0_px: [f64; 2]) -> Option<f64> {
    search_region(img, pixels, shift0_px, f32::INFINITY, false).map(|e| e.residual)
}

/// The search behind [`fit`]: scales as described at `MIN_SCALE` (`scaled`), or 1 only.
fn search_region(img: &Images, pixels: &[usize], shift0_px: [f64; 2], truncate_at: f32, scaled: bool) -> Option<Expansion> {
    let (w, h) = (img.prev.width, img.prev.height);
    if pixels.is_empty() || pixels.iter().any(|&i| i >= w * h) {
        return None;
    }
    let picked: Vec<usize> = pixels.iter().step_by(pixels.len().div_ceil(MAX_PIXELS)).copied().collect();
    let n = picked.len() as f64;
    let (cx, cy) = (
        picked.iter().map(|&i| (i % w) as f64).sum::<f64>() / n,
        picked.iter().map(|&i| (i / w) as f64).sum::<f64>() / n,
    );
    let smooth = (
        Gray {
            width: w,
            height: h,
            data: &img.prev_smooth,
        },
        Gray {
            width: w,
            height: h,
            data: &img.next_smooth,
        },
    );
    let cost = |(prev, next): (Gray, Gray), s: f64, t: [f64; 2]| -> Option<f64> {
        let mut sum = 0.0f64;
        for &i in &picked {
            let (x, y) = ((i % w) as f64, (i / w) as f64);
            let d = (bilinear(next, cx + s * (x - cx) + t[0], cy + s * (y - cy) + t[1])? - f32::from(prev.data[i])).abs();
            sum += f64::from(d.min(truncate_at));
        }
        Some(sum / n)
    };
    let all = |pair: (Gray, Gray), scales: &[f64], centre: [f64; 2], half: f64, step: f64| -> Vec<(f64, [f64; 2], f64)> {
        let k = (half / step).round() as i32;
        let mut out = Vec::new();
        for &s in scales {
            for dy in -k..=k {
                for dx in -k..=k {
                    let t = [centre[0] + f64::from(dx) * step, centre[1] + f64::from(dy) * step];
                    if let Some(e) = cost(pair, s, t) {
                        out.push((s, t, e));
                    }
                }
            }
        }
        out
    };
    let lowest = |hyps: &[(f64, [f64; 2], f64)]| hyps.iter().copied().min_by(|a, b| a.2.total_cmp(&b.2));
    let search = |pair, scales: &[f64], centre, half, step| lowest(&all(pair, scales, centre, half, step));
    let start = [shift0_px[0].round(), shift0_px[1].round()];
    let coarse: Vec<f64> = if scaled {
        (0..=SCALE_STEPS).map(|k| MIN_SCALE + f64::from(k) * SCALE_STEP).collect()
    } else {
        vec![1.0]
    };
    let sharp = (img.prev, img.next);
    let hyps = all(smooth, &coarse, start, img.search_px, 2.0);
    let (s0, t0, e0) = lowest(&hyps)?;
    let apart: Vec<_> = hyps
        .iter()
        .copied()
        .filter(|h| (h.1[0] - t0[0]).abs().max((h.1[1] - t0[1]).abs()) >= 3.0)
        .collect();
    let distinctness = lowest(&apart).map_or(f64::INFINITY, |h| (h.2 + 1.0) / (e0 + 1.0));
    let fine: Vec<f64> = if scaled {
        (-2..=2).map(|k| s0 + f64::from(k) * SCALE_STEP / 4.0).collect()
    } else {
        vec![1.0]
    };
    let (scale, shift_px, residual) = search(sharp, &fine, t0, 2.0, 0.5)?;
    Some(Expansion {
        centre_px: [cx, cy],
        scale,
        shift_px,
        residual,
        distinctness,
    })
}

/// What [`refit`] did to one flow field.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RefitStats {
    /// Regions of high residual and sigma large enough to refit, and how many were refit.
    pub regions: usize,
    pub refit: usize,
    /// Pixels whose flow was replaced.
    pub pixels: usize,
}

/// Refits `flow` (from `prev` to `next`) in place: every 8-connected region of residual over
/// `refit_min_residual` where sigma is over `refit_min_sigma_px`, of at least
/// `refit_min_area_fraction` of the image (the `refit_max_regions` largest), takes the
/// [`fit`] motion where that leaves at most `refit_max_residual_ratio` of the flow's mean
/// residual over it and no more than `refit_max_residual`, and is at least
/// `refit_min_distinctness` times better than any shift 3 px away. Sigma is left as it was.
pub fn refit(prev: Gray, next: Gray, flow: &mut FlowField, cfg: &FlowConfig) -> RefitStats {
    let (w, h) = (flow.width, flow.height);
    if !usable(prev, next, w, h) {
        return RefitStats::default();
    }
    let residual = photometric_residual(prev, next, flow);
    let hot: Vec<bool> = (0..w * h)
        .map(|i| flow.sigma(i) > cfg.refit_min_sigma_px as f32 && residual[i].is_some_and(|e| f64::from(e) > cfg.refit_min_residual))
        .collect();
    let min_px = (cfg.refit_min_area_fraction * (w * h) as f64).ceil().max(1.0) as usize;
    let mut regions: Vec<Vec<usize>> = Vec::new();
    crate::perception::detector::for_each_region(&hot, w, h, |r| {
        if r.len() >= min_px {
            regions.push(r.to_vec());
        }
    });
    regions.sort_by_key(|r| std::cmp::Reverse(r.len()));
    let mut stats = RefitStats {
        regions: regions.len(),
        ..RefitStats::default()
    };
    // The smoothed frames only where there is something to refit (most frames have nothing).
    let Some(images) = (!regions.is_empty())
        .then(|| Images::new(prev, next).map(|i| i.searching(cfg.refit_search_px)))
        .flatten()
    else {
        return stats;
    };
    for region in regions.iter().take(cfg.refit_max_regions) {
        let m = region.len() as f64;
        let mean = |c: &[f32]| region.iter().map(|&i| f64::from(c[i])).sum::<f64>() / m;
        let shift = [mean(&flow.u), mean(&flow.v)];
        let before = region.iter().filter_map(|&i| residual[i]).map(f64::from).sum::<f64>() / m;
        let Some(e) = fit(&images, region, shift) else { continue };
        if e.residual > cfg.refit_max_residual.min(cfg.refit_max_residual_ratio * before) || e.distinctness < cfg.refit_min_distinctness {
            continue;
        }
        apply(&e, region, flow);
        stats.refit += 1;
        stats.pixels += region.len();
    }
    stats
}

/// Writes the motion `e` into `flow` over `pixels`: each carried to
/// `c + scale (x - c) + shift` with `c` the centre the fit scaled about.
fn apply(e: &Expansion, pixels: &[usize], flow: &mut FlowField) {
    let w = flow.width;
    let [cx, cy] = e.centre_px;
    for &i in pixels {
        let (x, y) = ((i % w) as f64, (i / w) as f64);
        flow.u[i] = ((e.scale - 1.0) * (x - cx) + e.shift_px[0]) as f32;
        flow.v[i] = ((e.scale - 1.0) * (y - cy) + e.shift_px[1]) as f32;
    }
}

/// An estimator whose flow is [`refit`] where the images say it is wrong.
pub struct Refit {
    inner: Box<dyn FlowEstimator>,
    cfg: FlowConfig,
}

impl Refit {
    pub fn new(inner: Box<dyn FlowEstimator>, cfg: &FlowConfig) -> Self {
        Self { inner, cfg: cfg.clone() }
    }
}

impl FlowEstimator for Refit {
    fn name(&self) -> &'static str {
        self.inner.name()
    }

    fn needs_images(&self) -> bool {
        true
    }

    fn estimate(&mut self, pair: &FramePair) -> Result<FlowField, FlowError> {
        let mut flow = self.inner.estimate(pair)?;
        pair.check_sizes()?;
        let stats = refit(pair.prev, pair.next, &mut flow, &self.cfg);
        tracing::trace!(
            t = flow.t,
            regions = stats.regions,
            refit = stats.refit,
            pixels = stats.pixels,
            "refit"
        );
        Ok(flow)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A disc of radius `r` px centred at (`cx`, `cy`), shaded across with a dark spot off its
    /// centre (no shift or scale but the true one maps it onto itself), over a periodic texture.
    fn scene(w: usize, h: usize, cx: f64, cy: f64, r: f64) -> Vec<u8> {
        (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64, (i / w) as f64);
                let (dx, dy) = ((x - cx) / r, (y - cy) / r);
                if dx * dx + dy * dy <= 1.0 {
                    let spot = (-((dx - 0.3).powi(2) + (dy + 0.2).powi(2)) * 8.0).exp();
                    (150.0 + 60.0 * dx + 40.0 * dy - 140.0 * spot) as u8
                } else {
                    (128.0 + 60.0 * (x * 0.9).sin() * (y * 0.7).cos()) as u8
                }
            })
            .collect()
    }

    fn gray(w: usize, h: usize, data: &[u8]) -> Gray<'_> {
        Gray { width: w, height: h, data }
    }

    fn disc_pixels(w: usize, h: usize, cx: f64, cy: f64, r: f64) -> Vec<usize> {
        (0..w * h)
            .filter(|&i| ((i % w) as f64 - cx).hypot((i / w) as f64 - cy) <= r)
            .collect()
    }

    #[test]
    fn a_disc_that_grows_is_measured_as_growing_and_one_that_moves_as_shifted() {
        let (w, h) = (80, 60);
        let prev = scene(w, h, 40.0, 30.0, 10.0);
        let pixels = disc_pixels(w, h, 40.0, 30.0, 10.0);
        // The fit and the best shift alone, searched from no motion `search_px` either way.
        let fits = |next: &[u8], search_px: f64| {
            let images = Images::new(gray(w, h, &prev), gray(w, h, next)).unwrap().searching(search_px);
            (
                fit(&images, &pixels, [0.0, 0.0]).unwrap(),
                shift_residual(&images, &pixels, [0.0, 0.0]).unwrap(),
            )
        };
        // 15 % larger in the next frame, in place.
        let (e, unscaled) = fits(&scene(w, h, 40.0, 30.0, 11.5), 8.0);
        assert!((e.scale - 1.15).abs() <= 0.026, "{e:?}");
        // About the disc's centre (every other of its 317 pixels compared).
        assert!(e.centre_px.iter().zip([40.0, 30.0]).all(|(c, t)| (c - t).abs() < 0.2), "{e:?}");
        // The flow written for it carries each pixel where the fit does.
        let mut flow = FlowField::uniform(w, h, 0.05, 0.05, (0.0, 0.0), 1.0);
        apply(&e, &pixels, &mut flow);
        for &i in &pixels {
            let (x, y) = ((i % w) as f64, (i / w) as f64);
            let to = [x + f64::from(flow.u[i]), y + f64::from(flow.v[i])];
            let want = [0, 1].map(|k| e.centre_px[k] + e.scale * ([x, y][k] - e.centre_px[k]) + e.shift_px[k]);
            assert!((to[0] - want[0]).abs() < 1e-4 && (to[1] - want[1]).abs() < 1e-4);
        }
        assert!(e.residual < 0.5 * unscaled, "a shift alone does not explain it: {e:?}, {unscaled}");
        // The same size, 5 px to the right and 3 up: a shift explains it.
        let (e, unscaled) = fits(&scene(w, h, 45.0, 27.0, 10.0), 8.0);
        assert!((e.scale - 1.0).abs() <= 0.026 && e.shift_px == [5.0, -3.0], "{e:?}");
        assert!(e.residual < 1.0 && unscaled < 1.0, "{e:?}, {unscaled}");
        // 14 px to the right and 2 down: beyond the 8 px search (as `Images::new` has it),
        // within a 16 px one.
        let far = scene(w, h, 54.0, 32.0, 10.0);
        let default = Images::new(gray(w, h, &prev), gray(w, h, &far)).unwrap();
        let e = fit(&default, &pixels, [0.0, 0.0]).unwrap();
        assert!(e.shift_px[0] <= 10.0 && e.residual > 5.0, "out of reach: {e:?}");
        let (e, _) = fits(&far, 16.0);
        assert!(
            (e.scale - 1.0).abs() <= 0.026 && e.shift_px == [14.0, 2.0] && e.residual < 1.0,
            "{e:?}"
        );
    }

    #[test]
    fn bad_input_gives_none() {
        let (w, h) = (20, 10);
        let img = vec![0u8; w * h];
        let g = gray(w, h, &img);
        assert!(Images::new(g, gray(w, h, &img[..10])).is_none(), "wrong size");
        assert!(Images::new(g, gray(w, h - 1, &img[..w * (h - 1)])).is_none(), "sizes differ");
        let both = Images::new(g, g).unwrap();
        assert!(fit(&both, &[], [0.0, 0.0]).is_none(), "no pixels");
        assert!(fit(&both, &[w * h], [0.0, 0.0]).is_none(), "a pixel outside the image");
        assert!(fit(&both, &[5], [500.0, 0.0]).is_none(), "every hypothesis leaves the view");
        // The flow's own size must match too: then nothing is refit.
        let mut flow = FlowField::uniform(w + 1, h, 0.05, 0.05, (0.0, 0.0), 5.0);
        let before = flow.clone();
        let cfg = crate::config::Config::default_config().flow;
        assert_eq!(refit(g, g, &mut flow, &cfg), RefitStats::default());
        assert_eq!(flow, before);
    }

    #[test]
    fn a_fast_object_the_flow_missed_gets_its_motion_and_the_rest_is_kept() {
        // The estimator says the whole view moves 1 px right and is unsure over the disc, which
        // truly moved 6 px up (the wall behind it did move 1 px right).
        let (w, h) = (80, 60);
        let prev = scene(w, h, 40.0, 30.0, 8.0);
        let next: Vec<u8> = {
            let moved = scene(w, h, 40.0, 24.0, 8.0);
            let bg = scene(w, h, -100.0, -100.0, 1.0);
            (0..w * h)
                .map(|i| {
                    let (x, y) = ((i % w) as f64, (i / w) as f64);
                    if (x - 40.0).hypot(y - 24.0) <= 8.0 {
                        moved[i]
                    } else {
                        bg[(i / w) * w + (i % w).saturating_sub(1)]
                    }
                })
                .collect()
        };
        let mut flow = FlowField::uniform(w, h, 0.05, 0.05, (1.0, 0.0), 0.3);
        for i in disc_pixels(w, h, 40.0, 30.0, 8.0) {
            flow.sigma_u[i] = 2.0;
        }
        let original = flow.clone();
        let cfg = crate::config::Config::default_config().flow;
        let stats = refit(gray(w, h, &prev), gray(w, h, &next), &mut flow, &cfg);
        assert!(stats.refit >= 1 && stats.refit <= stats.regions, "{stats:?}");
        let disc = disc_pixels(w, h, 40.0, 30.0, 8.0);
        let changed: Vec<usize> = (0..w * h).filter(|&i| (flow.u[i], flow.v[i]) != (1.0, 0.0)).collect();
        assert_eq!(changed.len(), stats.pixels);
        assert!(
            changed.len() * 3 >= disc.len(),
            "{} of {} disc pixels refit",
            changed.len(),
            disc.len()
        );
        assert!(changed.iter().all(|i| disc.contains(i)), "only the uncertain disc is refit");
        let n = changed.len() as f32;
        let (mu, mv) = (
            changed.iter().map(|&i| flow.u[i]).sum::<f32>() / n,
            changed.iter().map(|&i| flow.v[i]).sum::<f32>() / n,
        );
        assert!(mu.abs() < 0.6 && (mv + 6.0).abs() < 0.6, "refit flow ({mu}, {mv}), truly (0, -6)");
        assert_eq!(flow.sigma_u, original.sigma_u, "sigma is kept");
        // A certain disc is not touched, however wrong its flow.
        let mut certain = original.clone();
        certain.sigma_u.iter_mut().for_each(|s| *s = 0.3);
        let stats = refit(gray(w, h, &prev), gray(w, h, &next), &mut certain, &cfg);
        assert_eq!(stats.regions, 0);
        assert_eq!(certain.u, original.u);
    }

    #[test]
    fn a_repeating_texture_the_flow_got_wrong_is_not_refit() {
        // Vertical stripes 6 px apart that did not move; the flow says 3 px right (half a
        // period: the worst residual) and is unsure over a patch. Shifts of 0 and 6 px fit alike.
        let (w, h) = (80, 60);
        let stripes: Vec<u8> = (0..w * h)
            .map(|i| (128.0 + 100.0 * (std::f64::consts::TAU * (i % w) as f64 / 6.0).sin()) as u8)
            .collect();
        let mut flow = FlowField::uniform(w, h, 0.05, 0.05, (3.0, 0.0), 0.3);
        for r in 20..40 {
            for c in 30..50 {
                flow.sigma_u[r * w + c] = 2.0;
            }
        }
        let before = flow.clone();
        let mut cfg = crate::config::Config::default_config().flow;
        let g = gray(w, h, &stripes);
        let stats = refit(g, g, &mut flow, &cfg);
        assert!(stats.regions >= 1 && stats.refit == 0, "{stats:?}");
        assert_eq!(flow, before);
        // Without the distinctness test one of the two shifts is taken.
        cfg.refit_min_distinctness = 1.0;
        let stats = refit(g, g, &mut flow, &cfg);
        assert!(stats.refit >= 1, "{stats:?}");
    }

    #[test]
    fn a_truncated_fit_scores_a_region_by_the_part_one_motion_explains() {
        // A disc (radius 8 px) rises 6 px over a static texture; the region also holds a ring
        // of the background around it (radius 10 px), which no motion of the disc explains.
        let (w, h) = (80, 60);
        let prev = scene(w, h, 40.0, 30.0, 8.0);
        let next = scene(w, h, 40.0, 24.0, 8.0);
        let region = disc_pixels(w, h, 40.0, 30.0, 10.0);
        let images = Images::new(gray(w, h, &prev), gray(w, h, &next)).unwrap();
        let plain = fit(&images, &region, [0.0, 0.0]).unwrap();
        let cut = fit_truncated(&images, &region, [0.0, 0.0], 30.0).unwrap();
        assert!((cut.shift_px[0]).abs() <= 0.5 && (cut.shift_px[1] + 6.0).abs() <= 0.5, "{cut:?}");
        let ring = 1.0 - disc_pixels(w, h, 40.0, 30.0, 8.0).len() as f64 / region.len() as f64;
        assert!(
            cut.residual <= 30.0 * ring + 2.0,
            "the disc fits, the ring costs at most 30 each: {cut:?}"
        );
        assert!(cut.residual < plain.residual, "{cut:?} against {plain:?}");
    }
}
