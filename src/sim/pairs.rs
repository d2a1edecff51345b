//! Writes a closed-loop flight's frame pairs as flow training data, in `minnav gen-data`'s
//! layout (`DIR/<id>/frame1.png`, `frame2.png`, `flow.flo`, `occlusion.png`, `moving.png` and
//! `DIR/manifest.json`): the frames the estimator saw, the renderer's exact flow between them
//! and its mask of objects that move on their own. An edge: only the CLI uses it.
//!
//! Not every pair is kept: every `every`-th, and every pair that shows what a motion detector
//! gets wrong or must see, where the flow carries a motion head's probability: a hard negative
//! (at least [`MIN_PIXELS`] pixels of static scenery at `gate` or more) or a moving object
//! (at least [`MIN_PIXELS`] of its pixels in view).

use super::render::{moving_mask, true_flow, Frame};
use super::rng::Rng;
use crate::dataset::{augment, write_pair, DatasetError, GenOptions, Generator, Kind, Manifest, PairEntry, Sample, Split, FORMAT};
use crate::flow::flo::{UNKNOWN, UNKNOWN_ABOVE};
use crate::flow::FlowField;
use std::path::PathBuf;

/// Pixels a pair needs, static over the gate or of a moving object, to be kept for that.
pub const MIN_PIXELS: usize = 25;

/// Why a pair was kept (the manifest's `motion` field).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kept {
    /// Static pixels the motion head calls moving.
    FalseMotion,
    /// An object that moves on its own is in view.
    Moving,
    /// The every-`every`-th pair.
    Sampled,
}

impl Kept {
    pub fn name(self) -> &'static str {
        match self {
            Kept::FalseMotion => "closed-loop-false-motion",
            Kept::Moving => "closed-loop-moving",
            Kept::Sampled => "closed-loop",
        }
    }
}

pub struct PairWriter {
    dir: PathBuf,
    every: usize,
    gate: f32,
    seed: u64,
    prev: Option<Frame>,
    index: usize,
    entries: Vec<PairEntry>,
    error: Option<DatasetError>,
}

impl PairWriter {
    /// Creates `dir` and reads a manifest a flight before wrote there (its pairs of other
    /// seeds stay; this seed's are replaced), so a folder that cannot take the pairs is refused
    /// before the flight. `every`: keep each pair whose index is a multiple of it too (0: only
    /// the pairs the detector gets wrong or must see); `gate`: the motion head's probability at
    /// which a static pixel counts as called moving; `seed`: the flight's, for the ids and splits.
    pub fn create(dir: PathBuf, every: usize, gate: f32, seed: u64) -> Result<Self, DatasetError> {
        std::fs::create_dir_all(&dir).map_err(|e| DatasetError::Write {
            path: dir.display().to_string(),
            message: e.to_string(),
        })?;
        let prefix = format!("s{seed}-");
        let entries = if dir.join("manifest.json").exists() {
            let m = Manifest::load(&dir).map_err(|e| DatasetError::Folder {
                what: format!("{e}"),
                fix: format!(
                    "give --pairs a folder of pairs `minnav sim --pairs` wrote, or an empty one (move {} away)",
                    dir.join("manifest.json").display()
                ),
            })?;
            m.pairs.into_iter().filter(|p| !p.id.starts_with(&prefix)).collect()
        } else {
            Vec::new()
        };
        Ok(Self {
            dir,
            every,
            gate,
            seed,
            prev: None,
            index: 0,
            entries,
            error: None,
        })
    }

    /// The frame hook: `flow` is the estimator's flow from the previous frame to `frame`.
    pub fn write(&mut self, frame: &Frame, flow: Option<&FlowField>) {
        if self.error.is_some() || frame.image.is_empty() {
            return;
        }
        if let Some(prev) = self.prev.take() {
            if let Err(e) = self.try_write(&prev, frame, flow) {
                self.error = Some(e);
            }
            self.index += 1;
        }
        self.prev = Some(frame.clone());
    }

    fn try_write(&mut self, a: &Frame, b: &Frame, flow: Option<&FlowField>) -> Result<(), DatasetError> {
        let k = &a.intrinsics;
        let n = k.width * k.height;
        let mask = moving_mask(a, b);
        let false_motion = flow
            .filter(|f| f.width == k.width && f.height == k.height && f.moving.len() == n)
            .map_or(0, |f| (0..n).filter(|&i| !mask[i] && f.moving[i] >= self.gate).count());
        let sampled = self.every > 0 && self.index.is_multiple_of(self.every);
        // The exact flow only for a pair that may be kept: a moving object's pixels with known
        // flow are at most those of its mask.
        if false_motion < MIN_PIXELS && !sampled && mask.iter().filter(|m| **m).count() < MIN_PIXELS {
            return Ok(());
        }
        let truth = true_flow(a, b);
        let moving: Vec<bool> = (0..n).map(|i| mask[i] && truth.known[i]).collect();
        let n_moving = moving.iter().filter(|m| **m).count();
        let kept = if false_motion >= MIN_PIXELS {
            Kept::FalseMotion
        } else if n_moving >= MIN_PIXELS {
            Kept::Moving
        } else if sampled {
            Kept::Sampled
        } else {
            return Ok(());
        };
        let gray = |f: &Frame| -> Vec<u8> { f.image.chunks(f.channels.max(1)).map(|p| p[0]).collect() };
        let (f1, f2) = (gray(a), gray(b));
        let unknown = |i: usize, x: f32| if truth.known[i] { x } else { UNKNOWN };
        let s = Sample {
            width: k.width,
            height: k.height,
            frame1: f1.iter().map(|&p| f32::from(p) / 255.0).collect(),
            frame2: f2.iter().map(|&p| f32::from(p) / 255.0).collect(),
            u: (0..n).map(|i| unknown(i, truth.u[i])).collect(),
            v: (0..n).map(|i| unknown(i, truth.v[i])).collect(),
            occluded: truth.occluded.clone(),
            moving,
        };
        let id = format!("s{}-{:05}", self.seed, self.index);
        write_pair(&self.dir.join(&id), &s, &f1, &f2)?;
        let known: Vec<f32> = (0..n).filter(|&i| truth.known[i]).map(|i| truth.u[i].hypot(truth.v[i])).collect();
        let mut rng = Rng::new(self.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ self.index as u64);
        self.entries.push(PairEntry {
            id,
            generator: Generator::Sim,
            split: if rng.unit() < 0.1 { Split::Val } else { Split::Train },
            motion: Some(kept.name().into()),
            max_flow_px: known.iter().copied().fold(0.0, f32::max),
            mean_flow_px: known.iter().sum::<f32>() / known.len().max(1) as f32,
            occluded_fraction: truth.occluded.iter().filter(|o| **o).count() as f32 / n as f32,
            unknown_fraction: (n - known.len()) as f32 / n as f32,
            augment: augment::Applied::default(),
        });
        Ok(())
    }

    /// Writes `manifest.json` (with the other seeds' pairs it held) and returns it; the first
    /// error of the flight, if any.
    pub fn finish(self, hfov_deg: f64, source: String) -> Result<Manifest, DatasetError> {
        if let Some(e) = self.error {
            return Err(e);
        }
        let pairs = self.entries;
        let (width, height) = self.prev.as_ref().map_or((0, 0), |f| (f.intrinsics.width, f.intrinsics.height));
        let manifest = Manifest {
            format: FORMAT.into(),
            options: GenOptions {
                seed: self.seed,
                count: pairs.len(),
                width,
                height,
                kind: Kind::Sim,
                sim_fraction: 1.0,
                val_fraction: 0.1,
                test_fraction: 0.0,
                hfov_deg,
                augment: false,
                creep_fraction: 0.0,
                approach_fraction: 0.0,
                cruise_fraction: 0.0,
                pass_fraction: 0.0,
                far_throw_fraction: 0.0,
                resting_fraction: 0.0,
            },
            channels: 1,
            unknown_above: UNKNOWN_ABOVE,
            source: Some(source),
            pairs,
        };
        manifest.save(&self.dir)?;
        Ok(manifest)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::flow::FlowKind;
    use crate::sim::runner::{run, Method};
    use crate::sim::scenario::Scenario;
    use std::path::Path;

    fn temp_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("minnav-pairs-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    /// Flies the one-throw scenario with the true flow, the hook's flow passed through `edit`.
    fn fly(dir: &Path, every: usize, seed: u64, edit: &dyn Fn(&FlowField) -> FlowField) -> Manifest {
        let sc = Scenario::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/one-throw.toml")).unwrap();
        let cfg = Config::default_config();
        let mut w = PairWriter::create(dir.to_path_buf(), every, 0.9, seed).unwrap();
        let method = Method::MinNav {
            flow: FlowKind::Oracle,
            explore: true,
        };
        let mut hook = |f: &Frame,
                        fl: Option<&FlowField>,
                        _: Option<&crate::perception::free_space::FreeSpace>,
                        _: Option<&crate::perception::detector::Threat>| {
            let fl = fl.map(edit);
            w.write(f, fl.as_ref());
        };
        run(&sc, &cfg, method, Some(&mut hook));
        w.finish(cfg.camera.hfov_deg, "test".into()).unwrap()
    }

    #[test]
    fn a_flights_pairs_keep_the_thrown_ball_and_the_hard_negatives_and_load_as_gen_data_writes_them() {
        let dir = temp_dir("a");
        // The true flow has no motion head: only the pairs with the ball in view are kept.
        let m = fly(&dir, 0, 1, &|f| f.clone());
        assert!(!m.pairs.is_empty(), "the thrown ball is in view on some pairs");
        for p in &m.pairs {
            assert_eq!(p.motion.as_deref(), Some("closed-loop-moving"), "{}", p.id);
            let (w, h, mov) = crate::dataset::read_gray(&dir.join(&p.id).join("moving.png")).unwrap();
            assert_eq!((w, h), (m.options.width, m.options.height));
            assert!(mov.iter().filter(|&&x| x > 0).count() >= MIN_PIXELS, "{}: the ball's pixels", p.id);
            let flo = crate::flow::flo::Flo::read(&dir.join(&p.id).join("flow.flo")).unwrap();
            assert_eq!((flo.width, flo.height), (w, h));
            assert!(flo.u.iter().all(|u| u.is_finite()), "{}", p.id);
        }
        let moving_pairs = m.pairs.len();
        // A head that calls every pixel moving: every pair is a hard negative, under another
        // seed's ids, and the first flight's pairs stay in the manifest.
        let all_moving = |f: &FlowField| FlowField {
            moving: vec![1.0; f.width * f.height],
            ..f.clone()
        };
        let m2 = fly(&dir, 0, 2, &all_moving);
        let second: Vec<&PairEntry> = m2.pairs.iter().filter(|p| p.id.starts_with("s2-")).collect();
        assert!(
            second.len() > moving_pairs,
            "{} hard negatives against {moving_pairs} moving pairs",
            second.len()
        );
        assert!(second.iter().all(|p| p.motion.as_deref() == Some("closed-loop-false-motion")));
        assert_eq!(m2.pairs.len(), moving_pairs + second.len(), "the first flight's pairs are kept");
        assert_eq!(Manifest::load(&dir).unwrap(), m2);
        // The same seed again with every 50th pair replaces its pairs.
        let m3 = fly(&dir, 50, 1, &|f| f.clone());
        let first: Vec<&PairEntry> = m3.pairs.iter().filter(|p| p.id.starts_with("s1-")).collect();
        assert!(first.iter().any(|p| p.motion.as_deref() == Some("closed-loop")), "sampled pairs");
        assert_eq!(
            first.iter().filter(|p| p.motion.as_deref() == Some("closed-loop-moving")).count(),
            moving_pairs
        );
        assert_eq!(m3.pairs.len(), first.len() + second.len());
        // A folder whose manifest is not one is refused before any flight.
        std::fs::write(dir.join("manifest.json"), "{").unwrap();
        let e = PairWriter::create(dir.clone(), 0, 0.9, 3).err().expect("refused").to_string();
        assert!(e.contains("manifest.json") && e.contains("Fix:"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
