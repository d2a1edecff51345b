//! Training and evaluation data for the flow network (`minnav gen-data`): image pairs with
//! exact flow in the Middlebury layout, from two generators, [`chairs`] (FlyingChairs-like 2-D
//! layers) and [`scene3d`] (the simulator's corridors under random ego-motion with moving
//! objects), then [`augment`] (photometric changes and the sensor model).
//!
//! Layout of the output directory:
//! ```text
//! DIR/manifest.json            format, options, and per pair: id, generator, split, stats
//! DIR/<id>/frame1.png          8-bit grayscale, one channel
//! DIR/<id>/frame2.png
//! DIR/<id>/flow.flo            frame1 -> frame2, pixels; unknown flow = 1e10 (over 1e9):
//!                              3-D pixels that see no surface, whose point is behind the
//!                              second camera, or that leave the image for a target more than
//!                              the image's larger side away (near the image plane)
//! DIR/<id>/occlusion.png       255 where the frame1 pixel is not visible in frame2
//!                              (hidden by something nearer, or out of the image), else 0
//! DIR/<id>/moving.png          255 where the frame1 pixel lies on an object that moves on
//!                              its own (the 3-D pairs' balls and boxes), else 0; all 0 in
//!                              2-D pairs, whose layers all move
//! ```
//! Pair `i` depends only on the seed and `i` (its own random stream), so any `--count`
//! reproduces the same first pairs, and the split of a pair (its own hash against the
//! fractions) never changes with the count.

pub mod augment;
pub mod chairs;
pub mod scene3d;
pub mod texture;

use crate::flow::flo::Flo;
use crate::sim::rng::Rng;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// Format name in the manifest.
pub const FORMAT: &str = "minnav-flow-pairs/1";

/// A clean pair: intensities in [0, 1], exact flow (unknown = [`crate::flow::flo::UNKNOWN`]),
/// the occlusion mask (true: not visible in frame 2) and the moving-object mask (true: on an
/// object that moves on its own).
#[derive(Clone, Debug)]
pub struct Sample {
    pub width: usize,
    pub height: usize,
    pub frame1: Vec<f32>,
    pub frame2: Vec<f32>,
    pub u: Vec<f32>,
    pub v: Vec<f32>,
    pub occluded: Vec<bool>,
    pub moving: Vec<bool>,
}

/// Which generator(s) to draw pairs from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// FlyingChairs-like 2-D layers.
    Chairs,
    /// 3-D scenes from the simulator.
    Sim,
    /// Each pair from either, with `sim_fraction` of them 3-D.
    Mixed,
}

/// The generator of one pair.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Generator {
    Chairs,
    Sim,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    Train,
    Val,
    Test,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GenOptions {
    pub seed: u64,
    pub count: usize,
    pub width: usize,
    pub height: usize,
    pub kind: Kind,
    pub sim_fraction: f64,
    pub val_fraction: f64,
    pub test_fraction: f64,
    /// Horizontal field of view of the 3-D generator's camera.
    pub hfov_deg: f64,
    /// Photometric augmentation and sensor noise (off: the clean renders, quantised).
    pub augment: bool,
    /// Share of 3-D pairs with the closed loop's slow motion ([`scene3d::Move::Creep`]); the
    /// others keep the pairs they have at 0.
    #[serde(default)]
    pub creep_fraction: f64,
    /// Share of 3-D pairs whose moving objects (at least one) are thrown at the camera; the
    /// others keep the pairs they have at 0.
    #[serde(default)]
    pub approach_fraction: f64,
    /// Share of 3-D pairs with the closed loop's forward leg past static scenery
    /// ([`scene3d::Move::Cruise`]); drawn after creep's share, so the two together must not
    /// exceed 1, and the others keep the pairs they have at 0.
    #[serde(default)]
    pub cruise_fraction: f64,
    /// Share of 3-D pairs with the camera before or in a gap wall's hole, looking through it
    /// (`scene3d::PairKind::pass`); drawn on its own, the others keep the pairs they have at 0.
    #[serde(default)]
    pub pass_fraction: f64,
    /// Share of 3-D pairs with objects thrown at the camera as the closed loop's throws come
    /// into view from afar (`scene3d::PairKind::far`); drawn on its own, the others keep the
    /// pairs they have at 0.
    #[serde(default)]
    pub far_throw_fraction: f64,
    /// Share of 3-D pairs with one to three balls and boxes of the thrown objects' sizes and
    /// textures lying still on the floor (`scene3d::PairKind::resting`), as the closed loop's
    /// throws lie once they land; drawn on its own, the others keep the pairs they have at 0.
    #[serde(default)]
    pub resting_fraction: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("gen-data: {what}. Fix: {fix}")]
    Invalid { what: String, fix: String },
    #[error("{what}. Fix: {fix}")]
    Folder { what: String, fix: String },
    #[error("cannot write {path}: {message}")]
    Write { path: String, message: String },
    #[error("cannot read {path}: {message}")]
    Read { path: String, message: String },
    #[error(transparent)]
    Flo(#[from] crate::flow::flo::FloError),
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PairEntry {
    pub id: String,
    pub generator: Generator,
    pub split: Split,
    /// 3-D pairs: the ego-motion class (explore, align, forward, dodge, turn, random, creep).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motion: Option<String>,
    /// Largest known flow magnitude, pixels.
    pub max_flow_px: f32,
    pub mean_flow_px: f32,
    /// Share of pixels not visible in frame 2, and of pixels with unknown flow.
    pub occluded_fraction: f32,
    pub unknown_fraction: f32,
    pub augment: augment::Applied,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub format: String,
    pub options: GenOptions,
    /// Image channels in the PNGs (1: grayscale, the sensor is monochrome).
    pub channels: u32,
    /// Flow components over this magnitude mean "unknown" (Middlebury).
    pub unknown_above: f32,
    /// Where the pairs come from when not from `options` (`minnav sim --pairs`: a closed-loop
    /// flight's frames); absent for `gen-data`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    pub pairs: Vec<PairEntry>,
}

impl Manifest {
    pub fn load(dir: &Path) -> Result<Self, DatasetError> {
        let p = dir.join("manifest.json");
        let text = std::fs::read_to_string(&p).map_err(|e| DatasetError::Read {
            path: p.display().to_string(),
            message: e.to_string(),
        })?;
        serde_json::from_str(&text).map_err(|e| DatasetError::Read {
            path: p.display().to_string(),
            message: e.to_string(),
        })
    }

    /// Writes `dir/manifest.json`.
    pub fn save(&self, dir: &Path) -> Result<(), DatasetError> {
        let p = dir.join("manifest.json");
        std::fs::write(&p, serde_json::to_string_pretty(self).expect("serialisable")).map_err(|e| DatasetError::Write {
            path: p.display().to_string(),
            message: e.to_string(),
        })
    }
}

impl GenOptions {
    pub fn validate(&self) -> Result<(), DatasetError> {
        let bad = |what: String, fix: &str| {
            Err(DatasetError::Invalid {
                what,
                fix: fix.to_string(),
            })
        };
        if self.count == 0 {
            return bad("--count 0".into(), "give the number of pairs to write, e.g. --count 1000");
        }
        if !(16..=4096).contains(&self.width) || !(16..=4096).contains(&self.height) {
            return bad(
                format!("--width {} --height {}", self.width, self.height),
                "each side must be 16..=4096 pixels (training sizes: 256x192, 128x96)",
            );
        }
        if !(0.0..=1.0).contains(&self.sim_fraction) {
            return bad(format!("--sim-fraction {}", self.sim_fraction), "must lie in [0, 1]");
        }
        if !(0.0..=1.0).contains(&self.creep_fraction) {
            return bad(format!("--creep-fraction {}", self.creep_fraction), "must lie in [0, 1]");
        }
        if !(0.0..=1.0).contains(&self.cruise_fraction) {
            return bad(format!("--cruise-fraction {}", self.cruise_fraction), "must lie in [0, 1]");
        }
        if self.creep_fraction + self.cruise_fraction > 1.0 {
            return bad(
                format!(
                    "--creep-fraction {} with --cruise-fraction {}",
                    self.creep_fraction, self.cruise_fraction
                ),
                "the two shares must add up to 1 or less",
            );
        }
        if !(0.0..=1.0).contains(&self.pass_fraction) {
            return bad(format!("--pass-fraction {}", self.pass_fraction), "must lie in [0, 1]");
        }
        if !(0.0..=1.0).contains(&self.approach_fraction) {
            return bad(format!("--approach-fraction {}", self.approach_fraction), "must lie in [0, 1]");
        }
        if !(0.0..=1.0).contains(&self.far_throw_fraction) {
            return bad(format!("--far-throw-fraction {}", self.far_throw_fraction), "must lie in [0, 1]");
        }
        if !(0.0..=1.0).contains(&self.resting_fraction) {
            return bad(format!("--resting-fraction {}", self.resting_fraction), "must lie in [0, 1]");
        }
        let (v, t) = (self.val_fraction, self.test_fraction);
        if !(v >= 0.0 && t >= 0.0 && v + t < 1.0) {
            return bad(
                format!("--val-fraction {v} --test-fraction {t}"),
                "each must be >= 0 and together below 1 (the rest is train)",
            );
        }
        if !(10.0..=170.0).contains(&self.hfov_deg) {
            return bad(format!("--hfov-deg {}", self.hfov_deg), "must lie in [10, 170]");
        }
        Ok(())
    }

    fn stream(&self, index: usize, k: u64) -> Rng {
        let mut h = Rng::new(self.seed ^ (index as u64).wrapping_mul(0xD6E8_FEB8_6659_FD93) ^ k.wrapping_mul(0xA076_1D64_78BD_642F));
        Rng::new(h.next_u64())
    }

    pub fn split_of(&self, index: usize) -> Split {
        let x = self.stream(index, 1).unit();
        if x < self.test_fraction {
            Split::Test
        } else if x < self.test_fraction + self.val_fraction {
            Split::Val
        } else {
            Split::Train
        }
    }

    pub fn generator_of(&self, index: usize) -> Generator {
        match self.kind {
            Kind::Chairs => Generator::Chairs,
            Kind::Sim => Generator::Sim,
            Kind::Mixed => {
                if self.stream(index, 2).unit() < self.sim_fraction {
                    Generator::Sim
                } else {
                    Generator::Chairs
                }
            }
        }
    }

    /// Pair `index`: its clean sample, the 8-bit frames and its manifest entry.
    pub fn pair(&self, index: usize) -> (Sample, Vec<u8>, Vec<u8>, PairEntry) {
        let generator = self.generator_of(index);
        let mut rng = self.stream(index, 3);
        let mut motion = None;
        let sample = match generator {
            Generator::Chairs => chairs::sample(&mut rng, self.width, self.height, 2),
            Generator::Sim => {
                // Mostly point-sampled like the simulator's camera; some anti-aliased.
                let ss = if rng.unit() < 0.3 { 2 } else { 1 };
                // Its own stream: pairs that are not creep are those of creep_fraction 0.
                // Cruise takes the share of that draw above creep's.
                let u = self.stream(index, 5).unit();
                let kind = scene3d::PairKind {
                    creep: self.creep_fraction > 0.0 && u < self.creep_fraction,
                    cruise: self.cruise_fraction > 0.0 && u >= self.creep_fraction && u < self.creep_fraction + self.cruise_fraction,
                    approach: self.approach_fraction > 0.0 && self.stream(index, 6).unit() < self.approach_fraction,
                    pass: self.pass_fraction > 0.0 && self.stream(index, 7).unit() < self.pass_fraction,
                    far: self.far_throw_fraction > 0.0 && self.stream(index, 8).unit() < self.far_throw_fraction,
                    resting: self.resting_fraction > 0.0 && self.stream(index, 9).unit() < self.resting_fraction,
                };
                let (s, m) = scene3d::sample(&mut rng, self.width, self.height, self.hfov_deg, ss, kind);
                motion = Some(format!("{m:?}").to_lowercase());
                s
            }
        };
        let (f1, f2, applied) = augment::finish(&sample, &mut self.stream(index, 4), self.augment);
        let n = sample.u.len();
        let (mut maxf, mut sum, mut known, mut occ) = (0f32, 0f64, 0usize, 0usize);
        for i in 0..n {
            if crate::flow::flo::is_known(sample.u[i], sample.v[i]) {
                let m = sample.u[i].hypot(sample.v[i]);
                maxf = maxf.max(m);
                sum += m as f64;
                known += 1;
            }
            occ += sample.occluded[i] as usize;
        }
        let entry = PairEntry {
            id: format!("{index:06}"),
            generator,
            split: self.split_of(index),
            motion,
            max_flow_px: maxf,
            mean_flow_px: (sum / known.max(1) as f64) as f32,
            occluded_fraction: occ as f32 / n as f32,
            unknown_fraction: (n - known) as f32 / n as f32,
            augment: applied,
        };
        (sample, f1, f2, entry)
    }
}

/// Write an 8-bit single-channel PNG.
pub fn write_gray_png(path: &Path, width: usize, height: usize, data: &[u8]) -> Result<(), DatasetError> {
    use opencv::core::{Mat, Vector};
    let err = |m: String| DatasetError::Write {
        path: path.display().to_string(),
        message: m,
    };
    let mat = Mat::new_rows_cols_with_data(height as i32, width as i32, data).map_err(|e| err(e.to_string()))?;
    let ok = opencv::imgcodecs::imwrite(path.to_string_lossy().as_ref(), &mat, &Vector::new()).map_err(|e| err(e.to_string()))?;
    if !ok {
        return Err(err("the PNG encoder refused it".into()));
    }
    Ok(())
}

/// Read any image OpenCV reads as 8-bit grayscale (colour is converted): (width, height, data).
pub fn read_gray(path: &Path) -> Result<(usize, usize, Vec<u8>), DatasetError> {
    use opencv::prelude::*;
    let err = |m: String| DatasetError::Read {
        path: path.display().to_string(),
        message: m,
    };
    if !path.is_file() {
        return Err(err("no such file".into()));
    }
    let m =
        opencv::imgcodecs::imread(path.to_string_lossy().as_ref(), opencv::imgcodecs::IMREAD_GRAYSCALE).map_err(|e| err(e.to_string()))?;
    if m.empty() {
        return Err(err("not an image OpenCV can decode (PNG, JPEG, PPM, ...)".into()));
    }
    let (w, h) = (m.cols() as usize, m.rows() as usize);
    let data = m.data_bytes().map_err(|e| err(e.to_string()))?.to_vec();
    Ok((w, h, data))
}

/// Write one pair's files into `dir`.
pub fn write_pair(dir: &Path, s: &Sample, f1: &[u8], f2: &[u8]) -> Result<(), DatasetError> {
    std::fs::create_dir_all(dir).map_err(|e| DatasetError::Write {
        path: dir.display().to_string(),
        message: e.to_string(),
    })?;
    write_gray_png(&dir.join("frame1.png"), s.width, s.height, f1)?;
    write_gray_png(&dir.join("frame2.png"), s.width, s.height, f2)?;
    let occ: Vec<u8> = s.occluded.iter().map(|&o| if o { 255 } else { 0 }).collect();
    write_gray_png(&dir.join("occlusion.png"), s.width, s.height, &occ)?;
    let mov: Vec<u8> = s.moving.iter().map(|&m| if m { 255 } else { 0 }).collect();
    write_gray_png(&dir.join("moving.png"), s.width, s.height, &mov)?;
    Flo::new(s.width, s.height, s.u.clone(), s.v.clone())?.write(&dir.join("flow.flo"))?;
    Ok(())
}

/// Generate every pair into `out` on `threads` threads, then write the manifest. `progress` is
/// called with the number of pairs done.
pub fn generate(out: &Path, opts: &GenOptions, threads: usize, progress: &(dyn Fn(usize) + Sync)) -> Result<Manifest, DatasetError> {
    opts.validate()?;
    std::fs::create_dir_all(out).map_err(|e| DatasetError::Write {
        path: out.display().to_string(),
        message: e.to_string(),
    })?;
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let entries: Mutex<Vec<Option<PairEntry>>> = Mutex::new(vec![None; opts.count]);
    let failure: Mutex<Option<DatasetError>> = Mutex::new(None);
    std::thread::scope(|sc| {
        for _ in 0..threads.max(1) {
            sc.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                if i >= opts.count || failure.lock().expect("lock").is_some() {
                    return;
                }
                let (s, f1, f2, e) = opts.pair(i);
                let dir: PathBuf = out.join(&e.id);
                if let Err(err) = write_pair(&dir, &s, &f1, &f2) {
                    *failure.lock().expect("lock") = Some(err);
                    return;
                }
                entries.lock().expect("lock")[i] = Some(e);
                progress(done.fetch_add(1, Ordering::Relaxed) + 1);
            });
        }
    });
    if let Some(e) = failure.into_inner().expect("lock") {
        return Err(e);
    }
    let manifest = Manifest {
        format: FORMAT.into(),
        options: opts.clone(),
        channels: 1,
        unknown_above: crate::flow::flo::UNKNOWN_ABOVE,
        source: None,
        pairs: entries
            .into_inner()
            .expect("lock")
            .into_iter()
            .map(|e| e.expect("every pair written"))
            .collect(),
    };
    manifest.save(out)?;
    Ok(manifest)
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn opts(kind: Kind, count: usize) -> GenOptions {
        GenOptions {
            seed: 7,
            count,
            width: 64,
            height: 48,
            kind,
            sim_fraction: 0.5,
            val_fraction: 0.1,
            test_fraction: 0.1,
            hfov_deg: 80.0,
            augment: true,
            creep_fraction: 0.0,
            approach_fraction: 0.0,
            cruise_fraction: 0.0,
            pass_fraction: 0.0,
            far_throw_fraction: 0.0,
            resting_fraction: 0.0,
        }
    }

    /// Frame 2 sampled bilinearly at each pixel's flow target.
    fn warp(img: &[f32], s: &Sample, flow_sign: f32) -> Vec<f32> {
        let (w, h) = (s.width, s.height);
        (0..w * h)
            .map(|i| {
                let x = ((i % w) as f32 + flow_sign * s.u[i]).clamp(0.0, (w - 1) as f32);
                let y = ((i / w) as f32 + flow_sign * s.v[i]).clamp(0.0, (h - 1) as f32);
                let (x0, y0) = (x.floor() as usize, y.floor() as usize);
                let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
                let (tx, ty) = (x - x0 as f32, y - y0 as f32);
                (img[y0 * w + x0] * (1.0 - tx) + img[y0 * w + x1] * tx) * (1.0 - ty)
                    + (img[y1 * w + x0] * (1.0 - tx) + img[y1 * w + x1] * tx) * ty
            })
            .collect()
    }

    #[test]
    fn warping_frame2_by_the_flow_gives_frame1_where_visible() {
        // Before augmentation: on pixels visible in both frames, frame 2 sampled at the flow
        // target matches frame 1 far better than with no flow or the flow reversed.
        for g in [Generator::Chairs, Generator::Sim] {
            let (mut err, mut err_zero, mut err_neg, mut n) = (0f64, 0f64, 0f64, 0usize);
            for seed in 0..8 {
                let mut rng = Rng::new(100 + seed);
                let s = match g {
                    Generator::Chairs => chairs::sample(&mut rng, 128, 96, 2),
                    Generator::Sim => scene3d::sample(&mut rng, 128, 96, 80.0, 2, scene3d::PairKind::default()).0,
                };
                let w = warp(&s.frame2, &s, 1.0);
                let wn = warp(&s.frame2, &s, -1.0);
                for i in 0..s.u.len() {
                    let moving = s.u[i].hypot(s.v[i]) > 1.0;
                    if s.occluded[i] || !crate::flow::flo::is_known(s.u[i], s.v[i]) || !moving {
                        continue;
                    }
                    err += (w[i] - s.frame1[i]).abs() as f64;
                    err_zero += (s.frame2[i] - s.frame1[i]).abs() as f64;
                    err_neg += (wn[i] - s.frame1[i]).abs() as f64;
                    n += 1;
                }
            }
            let (e, z, ng) = (err / n as f64, err_zero / n as f64, err_neg / n as f64);
            eprintln!("{g:?}: mean |warp - frame1| {e:.4}, zero flow {z:.4}, reversed {ng:.4} over {n} pixels");
            assert!(n > 10_000, "{g:?}: {n} moving visible pixels");
            // The 3-D textures (net lines) are sharper than bilinear warping resolves; their
            // exactness is checked surface point by surface point in scene3d's tests.
            let limit = if g == Generator::Chairs { 0.02 } else { 0.06 };
            assert!(e < limit, "{g:?}: mean |warp - frame1| = {e} (8-bit: {})", e * 255.0);
            assert!(e < 0.4 * z && e < 0.4 * ng, "{g:?}: {e} vs zero flow {z}, reversed {ng}");
        }
    }

    #[test]
    fn generation_is_deterministic_per_seed_and_stable_in_count() {
        let base = std::env::temp_dir().join(format!("minnav-gen-{}", std::process::id()));
        let o = opts(Kind::Mixed, 6);
        let a = generate(&base.join("a"), &o, 2, &|_| {}).unwrap();
        let b = generate(&base.join("b"), &GenOptions { count: 4, ..o.clone() }, 1, &|_| {}).unwrap();
        assert_eq!(a.pairs[..4], b.pairs[..]);
        for id in ["000000", "000003"] {
            for f in ["frame1.png", "frame2.png", "flow.flo", "occlusion.png", "moving.png"] {
                let x = std::fs::read(base.join("a").join(id).join(f)).unwrap();
                let y = std::fs::read(base.join("b").join(id).join(f)).unwrap();
                assert!(x == y, "{id}/{f} differs between runs");
            }
        }
        let other = GenOptions { seed: 8, ..o.clone() }.pair(0).3;
        assert_ne!(other, a.pairs[0], "another seed, another pair");
        // What was written reads back: 1-channel PNGs and a .flo of the size asked for.
        let (w, h, px) = read_gray(&base.join("a/000001/frame1.png")).unwrap();
        assert_eq!((w, h, px.len()), (64, 48, 64 * 48));
        let f = Flo::read(&base.join("a/000001/flow.flo")).unwrap();
        assert_eq!((f.width, f.height), (64, 48));
        assert_eq!(Manifest::load(&base.join("a")).unwrap(), a);
        std::fs::remove_dir_all(&base).unwrap();
    }

    #[test]
    fn splits_follow_the_fractions_and_both_generators_appear() {
        let o = opts(Kind::Mixed, 2000);
        let mut counts = [0usize; 3];
        let mut sim = 0;
        for i in 0..o.count {
            counts[o.split_of(i) as usize] += 1;
            sim += (o.generator_of(i) == Generator::Sim) as usize;
        }
        assert!((1500..1700).contains(&counts[0]), "{counts:?}");
        assert!((150..250).contains(&counts[1]) && (150..250).contains(&counts[2]), "{counts:?}");
        assert!((900..1100).contains(&sim), "{sim}");
        assert!((0..100).all(|i| opts(Kind::Chairs, 100).generator_of(i) == Generator::Chairs));
    }

    #[test]
    fn bad_options_are_refused_with_the_fix() {
        let e = GenOptions {
            count: 0,
            ..opts(Kind::Sim, 1)
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert!(e.contains("--count") && e.contains("Fix"), "{e}");
        let e = GenOptions {
            width: 8,
            ..opts(Kind::Sim, 1)
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert!(e.contains("--width"), "{e}");
        let e = GenOptions {
            val_fraction: 0.6,
            test_fraction: 0.5,
            ..opts(Kind::Sim, 1)
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert!(e.contains("--val-fraction"), "{e}");
        let e = GenOptions {
            creep_fraction: 1.5,
            ..opts(Kind::Sim, 1)
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert!(e.contains("--creep-fraction"), "{e}");
        let e = GenOptions {
            creep_fraction: 0.6,
            cruise_fraction: 0.6,
            pass_fraction: 0.0,
            ..opts(Kind::Sim, 1)
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert!(e.contains("--cruise-fraction 0.6") && e.contains("1 or less"), "{e}");
    }

    #[test]
    fn cruise_pairs_take_their_share_beside_creep_and_leave_the_others_as_they_were() {
        let creep = GenOptions {
            creep_fraction: 0.3,
            ..opts(Kind::Sim, 40)
        };
        let with = GenOptions {
            cruise_fraction: 0.4,
            pass_fraction: 0.0,
            ..creep.clone()
        };
        let (mut cruise, mut kept) = (0, 0);
        for i in 0..with.count {
            let e = with.pair(i).3;
            let before = creep.pair(i).3;
            match e.motion.as_deref() {
                Some("cruise") => {
                    cruise += 1;
                    assert_ne!(before.motion.as_deref(), Some("creep"), "pair {i}: creep keeps its pairs");
                }
                _ => kept += usize::from(before == e),
            }
        }
        assert!((8..=26).contains(&cruise), "{cruise} of 40 cruise pairs at a share of 0.4");
        assert_eq!(kept, with.count - cruise, "the other pairs are unchanged");
    }

    #[test]
    fn far_throw_pairs_take_their_share_and_leave_the_others_as_they_were() {
        let base = opts(Kind::Sim, 40);
        let with = GenOptions {
            far_throw_fraction: 0.5,
            ..base.clone()
        };
        let (mut far, mut changed, mut kept) = (0, 0, 0);
        for i in 0..with.count {
            let (s, _, _, e) = with.pair(i);
            let (b, _, _, before) = base.pair(i);
            if with.stream(i, 8).unit() < with.far_throw_fraction {
                far += 1;
                changed += usize::from(s.u != b.u || s.moving != b.moving);
            } else {
                kept += usize::from(before == e && s.u == b.u);
            }
        }
        assert!((10..=30).contains(&far), "{far} of 40 far pairs at a share of 0.5");
        // At 64x48 a ball 0.1 m across 5 m away covers about one pixel centre, and some lie
        // behind scenery: not every far pair shows its object.
        assert!(changed * 2 >= far, "{changed} of {far} far pairs differ from the plain ones");
        assert_eq!(kept, with.count - far, "the other pairs are unchanged");
        let e = GenOptions {
            far_throw_fraction: 1.2,
            ..base
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert!(e.contains("--far-throw-fraction 1.2") && e.contains("[0, 1]"), "{e}");
    }

    #[test]
    fn resting_pairs_take_their_share_mark_nothing_moving_and_leave_the_others_as_they_were() {
        let base = GenOptions {
            cruise_fraction: 1.0,
            ..opts(Kind::Sim, 40)
        };
        let with = GenOptions {
            resting_fraction: 0.5,
            ..base.clone()
        };
        let (mut resting, mut changed, mut kept) = (0, 0, 0);
        for i in 0..with.count {
            let (s, _, _, e) = with.pair(i);
            let (b, _, _, before) = base.pair(i);
            if with.stream(i, 9).unit() < with.resting_fraction {
                resting += 1;
                changed += usize::from(s.frame1 != b.frame1);
                // Cruise pairs have no moving object: what was added lies still.
                assert!(s.moving.iter().all(|m| !m), "pair {i}: nothing moves");
            } else {
                kept += usize::from(before == e && s.u == b.u);
            }
        }
        assert!((10..=30).contains(&resting), "{resting} of 40 resting pairs at a share of 0.5");
        assert!(
            changed * 3 >= resting,
            "{changed} of {resting} resting pairs differ from the plain ones"
        );
        assert_eq!(kept, with.count - resting, "the other pairs are unchanged");
        let e = GenOptions {
            resting_fraction: -0.1,
            ..base
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert!(e.contains("--resting-fraction -0.1") && e.contains("[0, 1]"), "{e}");
    }

    #[test]
    fn creep_pairs_have_sub_pixel_static_flow_and_leave_the_other_pairs_as_they_were() {
        let base = opts(Kind::Sim, 40);
        let with = GenOptions {
            creep_fraction: 0.5,
            ..base.clone()
        };
        let (mut creep, mut small, mut others_kept) = (0, 0, 0);
        let mut median_other = Vec::new();
        for i in 0..with.count {
            let (s, _, _, e) = with.pair(i);
            let mut m: Vec<f32> = (0..s.u.len())
                .filter(|&j| crate::flow::flo::is_known(s.u[j], s.v[j]))
                .map(|j| s.u[j].hypot(s.v[j]))
                .collect();
            m.sort_by(f32::total_cmp);
            let median = m[m.len() / 2];
            if e.motion.as_deref() == Some("creep") {
                creep += 1;
                // At 64x48 a pixel is 2.5 of the simulator's 160x120 ones.
                small += usize::from(median < 0.4);
            } else {
                others_kept += usize::from(base.pair(i).3 == e);
                median_other.push(median);
            }
        }
        assert!((10..=30).contains(&creep), "{creep} of 40 creep pairs at a share of 0.5");
        assert!(
            small * 10 >= creep * 8,
            "{small} of {creep} creep pairs with median flow under 0.4 px"
        );
        assert_eq!(others_kept, with.count - creep, "pairs that are not creep are unchanged");
        median_other.sort_by(f32::total_cmp);
        assert!(
            median_other[median_other.len() / 2] > 0.4,
            "the other classes move more: {median_other:?}"
        );
    }
}
