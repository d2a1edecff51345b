//! `minnav eval-flow`: flow estimators scored on a directory of Middlebury-layout pairs
//! (`<pair>/frame1.png`, `frame2.png`, `flow.flo`; `occlusion.png` optional), side by side.
//!
//! Metrics, over the known ground-truth pixels (components over 1e9 are skipped, as in
//! Middlebury) of all pairs pooled:
//! - EPE: mean end-point error |estimate - truth|, pixels;
//! - Fl-all: share of pixels (percent) whose error exceeds both 3 px and 5 % of the true
//!   magnitude (KITTI 2015's outlier definition);
//! - EPE on visible pixels, where `occlusion.png` marks what frame 2 does not see;
//! - uncertainty quality, with sigma = |(sigma_u, sigma_v)|: Spearman's rank correlation between
//!   sigma and the error, and the sparsification curve: the EPE left after removing the
//!   fraction of pixels with the largest sigma, next to the oracle curve (removing the largest
//!   errors); AUSE is the mean gap between the two over the fractions 0, 0.1, ..., 0.9 (0 is
//!   ideal). The uncertainty metrics use every k-th pixel so that at most
//!   [`MAX_RANK_SAMPLES`] take part (deterministic).

use super::flo::{is_known, Flo};
use super::{FlowEstimator, FramePair, Gray};
use crate::dataset::{read_gray, Manifest, Split};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

pub const MAX_RANK_SAMPLES: usize = 2_000_000;
/// Fractions removed in the sparsification curve.
pub const SPARSIFICATION_STEPS: usize = 10;

#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error("no pairs under {dir}: expected directories holding frame1.png, frame2.png and flow.flo{filter}. Fix: point at such a directory, e.g. one written by `minnav gen-data`")]
    NoPairs { dir: String, filter: String },
    #[error("pair {pair}: {what}")]
    Pair { pair: String, what: String },
    #[error("--split {split:?} needs {dir}/manifest.json (written by minnav gen-data): {why}")]
    Manifest { split: String, dir: String, why: String },
}

/// One pair on disk.
#[derive(Clone, Debug)]
pub struct PairPaths {
    pub dir: PathBuf,
    pub name: String,
}

/// Every directory under `root` (itself included) holding frame1.png, frame2.png and flow.flo,
/// sorted by path; with `split`, only the pairs the manifest assigns to it. Symbolic links to
/// directories are followed (a folder of links picks a subset), each real directory once, so a
/// link loop ends.
pub fn find_pairs(root: &Path, split: Option<Split>) -> Result<Vec<PairPaths>, EvalError> {
    let mut found = Vec::new();
    let mut stack = vec![root.to_path_buf()];
    let mut visited = std::collections::HashSet::new();
    while let Some(d) = stack.pop() {
        if !visited.insert(std::fs::canonicalize(&d).unwrap_or_else(|_| d.clone())) {
            continue;
        }
        if ["frame1.png", "frame2.png", "flow.flo"].iter().all(|f| d.join(f).is_file()) {
            found.push(d.clone());
        }
        if let Ok(rd) = std::fs::read_dir(&d) {
            for e in rd.flatten() {
                // `Path::is_dir` follows a link; the entry's own type does not.
                if e.path().is_dir() {
                    stack.push(e.path());
                }
            }
        }
    }
    found.sort();
    if let Some(s) = split {
        let m = Manifest::load(root).map_err(|e| EvalError::Manifest {
            split: format!("{s:?}").to_lowercase(),
            dir: root.display().to_string(),
            why: e.to_string(),
        })?;
        let ids: std::collections::HashSet<String> = m.pairs.iter().filter(|p| p.split == s).map(|p| p.id.clone()).collect();
        found.retain(|d| d.file_name().and_then(|n| n.to_str()).is_some_and(|n| ids.contains(n)));
    }
    if found.is_empty() {
        return Err(EvalError::NoPairs {
            dir: root.display().to_string(),
            filter: split.map(|s| format!(" in the {s:?} split")).unwrap_or_default(),
        });
    }
    Ok(found
        .into_iter()
        .map(|dir| PairPaths {
            name: dir.strip_prefix(root).unwrap_or(&dir).display().to_string(),
            dir,
        })
        .collect())
}

/// A loaded pair.
pub struct LoadedPair {
    pub width: usize,
    pub height: usize,
    pub frame1: Vec<u8>,
    pub frame2: Vec<u8>,
    pub truth: Flo,
    pub visible: Option<Vec<bool>>,
}

pub fn load_pair(p: &PairPaths) -> Result<LoadedPair, EvalError> {
    let err = |what: String| EvalError::Pair {
        pair: p.dir.display().to_string(),
        what,
    };
    let (w, h, f1) = read_gray(&p.dir.join("frame1.png")).map_err(|e| err(e.to_string()))?;
    let (w2, h2, f2) = read_gray(&p.dir.join("frame2.png")).map_err(|e| err(e.to_string()))?;
    if (w, h) != (w2, h2) {
        return Err(err(format!("frame1.png is {w}x{h} but frame2.png is {w2}x{h2}")));
    }
    let truth = Flo::read(&p.dir.join("flow.flo")).map_err(|e| err(e.to_string()))?;
    if (truth.width, truth.height) != (w, h) {
        return Err(err(format!(
            "flow.flo is {}x{} but the frames are {w}x{h}",
            truth.width, truth.height
        )));
    }
    let occ = p.dir.join("occlusion.png");
    let visible = if occ.is_file() {
        let (ow, oh, o) = read_gray(&occ).map_err(|e| err(e.to_string()))?;
        if (ow, oh) != (w, h) {
            return Err(err(format!("occlusion.png is {ow}x{oh} but the frames are {w}x{h}")));
        }
        Some(o.iter().map(|&x| x < 128).collect())
    } else {
        None
    };
    Ok(LoadedPair {
        width: w,
        height: h,
        frame1: f1,
        frame2: f2,
        truth,
        visible,
    })
}

/// Accumulates one estimator's errors over pairs.
#[derive(Default)]
pub struct Accumulator {
    pixels: u64,
    sum_epe: f64,
    outliers: u64,
    visible_pixels: u64,
    sum_epe_visible: f64,
    /// (sigma, error) of every `stride`-th known pixel.
    samples: Vec<(f32, f32)>,
    counter: u64,
    stride: u64,
    pairs: usize,
    seconds: f64,
}

impl Accumulator {
    pub fn new(stride: u64) -> Self {
        Self {
            stride: stride.max(1),
            ..Default::default()
        }
    }

    /// Add one pair: estimated flow and sigma against the truth.
    pub fn add(&mut self, u: &[f32], v: &[f32], su: &[f32], sv: &[f32], truth: &Flo, visible: Option<&[bool]>) {
        for i in 0..truth.u.len() {
            let (tu, tv) = (truth.u[i], truth.v[i]);
            if !is_known(tu, tv) {
                continue;
            }
            let e = (u[i] - tu).hypot(v[i] - tv);
            let mag = tu.hypot(tv);
            self.pixels += 1;
            self.sum_epe += e as f64;
            self.outliers += (e > 3.0 && e > 0.05 * mag) as u64;
            if visible.is_some_and(|vis| vis[i]) {
                self.visible_pixels += 1;
                self.sum_epe_visible += e as f64;
            }
            if self.counter.is_multiple_of(self.stride) {
                self.samples.push((su[i].hypot(sv[i]), e));
            }
            self.counter += 1;
        }
        self.pairs += 1;
    }

    pub fn finish(mut self, name: &str) -> EstimatorScore {
        let n = self.pixels.max(1) as f64;
        let sparsification = sparsification(&mut self.samples);
        let ause = sparsification
            .epe
            .iter()
            .zip(&sparsification.oracle)
            .map(|(a, b)| (a - b) as f64)
            .sum::<f64>()
            / SPARSIFICATION_STEPS as f64;
        EstimatorScore {
            name: name.to_string(),
            pairs: self.pairs,
            pixels: self.pixels,
            epe: self.sum_epe / n,
            fl_all: 100.0 * self.outliers as f64 / n,
            epe_visible: (self.visible_pixels > 0).then(|| self.sum_epe_visible / self.visible_pixels as f64),
            spearman: spearman(&self.samples),
            ause,
            sparsification,
            ms_per_pair: 1e3 * self.seconds / self.pairs.max(1) as f64,
            failed_pairs: 0,
        }
    }
}

/// Sparsification curves over the samples.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Sparsification {
    pub fraction_removed: Vec<f64>,
    /// EPE left after removing the most uncertain pixels.
    pub epe: Vec<f32>,
    /// EPE left after removing the largest errors (the best any uncertainty could do).
    pub oracle: Vec<f32>,
}

fn sparsification(samples: &mut [(f32, f32)]) -> Sparsification {
    let curve = |sorted: &[(f32, f32)]| -> Vec<f32> {
        // Suffix sums of the error, most doubtful first.
        let mut suffix = vec![0f64; sorted.len() + 1];
        for i in (0..sorted.len()).rev() {
            suffix[i] = suffix[i + 1] + sorted[i].1 as f64;
        }
        (0..SPARSIFICATION_STEPS)
            .map(|k| {
                let start = (k * sorted.len()) / SPARSIFICATION_STEPS;
                let left = sorted.len() - start;
                if left == 0 {
                    0.0
                } else {
                    (suffix[start] / left as f64) as f32
                }
            })
            .collect()
    };
    samples.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.total_cmp(&b.1)));
    let epe = curve(samples);
    samples.sort_by(|a, b| b.1.total_cmp(&a.1));
    let oracle = curve(samples);
    Sparsification {
        fraction_removed: (0..SPARSIFICATION_STEPS).map(|k| k as f64 / SPARSIFICATION_STEPS as f64).collect(),
        epe,
        oracle,
    }
}

/// Ranks with ties averaged (1-based).
fn ranks(x: &[f32]) -> Vec<f64> {
    let mut idx: Vec<usize> = (0..x.len()).collect();
    idx.sort_by(|&a, &b| x[a].total_cmp(&x[b]));
    let mut r = vec![0f64; x.len()];
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && x[idx[j + 1]] == x[idx[i]] {
            j += 1;
        }
        let avg = (i + j) as f64 / 2.0 + 1.0;
        for k in i..=j {
            r[idx[k]] = avg;
        }
        i = j + 1;
    }
    r
}

/// Spearman's rank correlation of the two columns (0 when either is constant).
pub fn spearman(samples: &[(f32, f32)]) -> f64 {
    if samples.len() < 2 {
        return 0.0;
    }
    let a = ranks(&samples.iter().map(|s| s.0).collect::<Vec<_>>());
    let b = ranks(&samples.iter().map(|s| s.1).collect::<Vec<_>>());
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(&b) {
        sab += (x - ma) * (y - mb);
        saa += (x - ma).powi(2);
        sbb += (y - mb).powi(2);
    }
    if saa == 0.0 || sbb == 0.0 {
        0.0
    } else {
        sab / (saa * sbb).sqrt()
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct EstimatorScore {
    pub name: String,
    pub pairs: usize,
    /// Known ground-truth pixels scored.
    pub pixels: u64,
    /// Mean end-point error, pixels.
    pub epe: f64,
    /// Percent of pixels with error > 3 px and > 5 % of the true magnitude.
    pub fl_all: f64,
    /// EPE over pixels visible in frame 2 (when the pairs have occlusion.png).
    pub epe_visible: Option<f64>,
    /// Spearman(sigma, error).
    pub spearman: f64,
    /// Area between the sparsification curve and the oracle's, pixels.
    pub ause: f64,
    pub sparsification: Sparsification,
    /// Wall time per pair on this machine (both frames in, flow and sigma out).
    pub ms_per_pair: f64,
    /// Pairs the estimator failed on (an error; they are not scored).
    pub failed_pairs: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct EvalReport {
    pub dir: String,
    pub split: Option<String>,
    pub pairs: usize,
    pub estimators: Vec<EstimatorScore>,
}

/// Score `estimators` on `pairs`. An estimator that fails on a pair is an error naming both,
/// unless `keep_going`, which counts it in `failed_pairs`.
pub fn evaluate(
    dir: &Path,
    split: Option<Split>,
    pairs: &[PairPaths],
    estimators: &mut [Box<dyn FlowEstimator>],
    keep_going: bool,
    progress: &dyn Fn(usize),
) -> Result<EvalReport, EvalError> {
    // Stride so that at most MAX_RANK_SAMPLES pixels enter the rank statistics (sized from
    // the first pair).
    let first = load_pair(&pairs[0])?;
    let total = (first.width * first.height * pairs.len()) as u64;
    let stride = total.div_ceil(MAX_RANK_SAMPLES as u64).max(1);
    let mut acc: Vec<Accumulator> = estimators.iter().map(|_| Accumulator::new(stride)).collect();
    let mut failed = vec![0usize; estimators.len()];
    let mut pending = Some(first);
    for (k, p) in pairs.iter().enumerate() {
        let lp = match pending.take() {
            Some(f) => f,
            None => load_pair(p)?,
        };
        for (j, est) in estimators.iter_mut().enumerate() {
            let fp = FramePair {
                prev: Gray {
                    width: lp.width,
                    height: lp.height,
                    data: &lp.frame1,
                },
                next: Gray {
                    width: lp.width,
                    height: lp.height,
                    data: &lp.frame2,
                },
                t_prev: 0.0,
                t_next: 1.0,
                truth: None,
            };
            let t0 = Instant::now();
            let r = est.estimate(&fp);
            acc[j].seconds += t0.elapsed().as_secs_f64();
            match r {
                Ok(f) => acc[j].add(&f.u, &f.v, &f.sigma_u, &f.sigma_v, &lp.truth, lp.visible.as_deref()),
                Err(e) if keep_going => {
                    failed[j] += 1;
                    tracing::warn!(pair = %p.name, estimator = est.name(), "flow failed: {e}");
                }
                Err(e) => {
                    return Err(EvalError::Pair {
                        pair: p.dir.display().to_string(),
                        what: format!("{} failed: {e}", est.name()),
                    })
                }
            }
        }
        progress(k + 1);
    }
    let scores = acc
        .into_iter()
        .zip(estimators.iter())
        .zip(failed)
        .map(|((a, e), f)| EstimatorScore {
            failed_pairs: f,
            ..a.finish(e.name())
        })
        .collect();
    Ok(EvalReport {
        dir: dir.display().to_string(),
        split: split.map(|s| format!("{s:?}").to_lowercase()),
        pairs: pairs.len(),
        estimators: scores,
    })
}

impl std::fmt::Display for EvalReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "{} pairs from {}{}",
            self.pairs,
            self.dir,
            self.split.as_ref().map(|s| format!(" ({s} split)")).unwrap_or_default()
        )?;
        writeln!(f)?;
        writeln!(
            f,
            "| estimator | EPE (px) | Fl-all (%) | EPE visible (px) | Spearman(sigma, error) | AUSE (px) | ms/pair |"
        )?;
        writeln!(f, "|---|---|---|---|---|---|---|")?;
        for e in &self.estimators {
            writeln!(
                f,
                "| {} | {:.3} | {:.2} | {} | {:.3} | {:.3} | {:.1} |{}",
                e.name,
                e.epe,
                e.fl_all,
                e.epe_visible.map_or("-".into(), |x| format!("{x:.3}")),
                e.spearman,
                e.ause,
                e.ms_per_pair,
                if e.failed_pairs > 0 {
                    format!(" ({} pairs failed)", e.failed_pairs)
                } else {
                    String::new()
                }
            )?;
        }
        writeln!(f)?;
        writeln!(
            f,
            "Sparsification: EPE (px) left after removing the most uncertain fraction (oracle: the largest errors)"
        )?;
        writeln!(f)?;
        let head: Vec<String> = self.estimators.first().map_or(vec![], |e| {
            e.sparsification.fraction_removed.iter().map(|x| format!("{x:.1}")).collect()
        });
        writeln!(f, "| removed | {} |", head.join(" | "))?;
        writeln!(f, "|---|{}", "---|".repeat(head.len()))?;
        for e in &self.estimators {
            let row = |v: &[f32]| v.iter().map(|x| format!("{x:.3}")).collect::<Vec<_>>().join(" | ");
            writeln!(f, "| {} | {} |", e.name, row(&e.sparsification.epe))?;
            writeln!(f, "| {} oracle | {} |", e.name, row(&e.sparsification.oracle))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spearman_of_monotone_and_reversed_and_ties() {
        let up: Vec<(f32, f32)> = (0..50).map(|i| (i as f32, (i as f32).powi(3))).collect();
        assert!((spearman(&up) - 1.0).abs() < 1e-12);
        let down: Vec<(f32, f32)> = (0..50).map(|i| (i as f32, -(i as f32))).collect();
        assert!((spearman(&down) + 1.0).abs() < 1e-12);
        assert_eq!(spearman(&[(1.0, 2.0), (1.0, 3.0), (1.0, 4.0)]), 0.0);
        assert_eq!(ranks(&[3.0, 1.0, 3.0, 2.0]), vec![3.5, 1.0, 3.5, 2.0]);
    }

    #[test]
    fn metrics_follow_their_definitions() {
        // Truth: 10 px right everywhere; one pixel unknown. Estimate: exact on 6 pixels,
        // 4 px off on 2 (outliers: > 3 px and > 0.5 px), 0.2 px off on 1.
        let mut tu = vec![10.0f32; 10];
        tu[9] = super::super::flo::UNKNOWN;
        let truth = Flo::new(10, 1, tu, vec![0.0; 10]).unwrap();
        let mut u = vec![10.0f32; 10];
        u[0] = 14.0;
        u[1] = 6.0;
        u[2] = 10.2;
        u[9] = 123.0; // ignored: truth unknown
        let v = vec![0.0f32; 10];
        // Sigma ranks the errors perfectly.
        let su: Vec<f32> = u.iter().map(|x| (x - 10.0).abs() + 0.1).collect();
        let sv = vec![0.0f32; 10];
        let mut a = Accumulator::new(1);
        let visible = [false, true, true, true, true, true, true, true, true, true];
        a.add(&u, &v, &su, &sv, &truth, Some(&visible));
        let s = a.finish("test");
        assert_eq!(s.pixels, 9);
        assert!((s.epe - 8.2 / 9.0).abs() < 1e-6, "{}", s.epe);
        assert!((s.fl_all - 100.0 * 2.0 / 9.0).abs() < 1e-9);
        assert!((s.epe_visible.unwrap() - 4.2 / 8.0).abs() < 1e-6);
        assert!(s.spearman > 0.9, "{}", s.spearman);
        // Perfect ranking: the curve equals the oracle's (ties broken toward the oracle).
        assert!(s.ause.abs() < 1e-6, "{}", s.ause);
        assert!((s.sparsification.epe[0] as f64 - s.epe).abs() < 1e-5);
        // Reversed sigma: AUSE grows.
        let bad: Vec<f32> = su.iter().map(|x| 10.0 - x).collect();
        let mut b = Accumulator::new(1);
        b.add(&u, &v, &bad, &sv, &truth, None);
        let sb = b.finish("bad");
        assert!(sb.spearman < -0.5 && sb.ause > 0.3, "{} {}", sb.spearman, sb.ause);
        assert!(sb.epe_visible.is_none());
    }

    #[test]
    fn finding_pairs_needs_all_three_files() {
        let root = std::env::temp_dir().join(format!("minnav-eval-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let e = find_pairs(&root, None).unwrap_err().to_string();
        assert!(e.contains("frame1.png") && e.contains("gen-data"), "{e}");
        std::fs::create_dir_all(root.join("b/x")).unwrap();
        std::fs::create_dir_all(root.join("a")).unwrap();
        for f in ["frame1.png", "frame2.png", "flow.flo"] {
            std::fs::write(root.join("b/x").join(f), b"").unwrap();
            std::fs::write(root.join("a").join(f), b"").unwrap();
        }
        std::fs::remove_file(root.join("a/flow.flo")).unwrap();
        let p = find_pairs(&root, None).unwrap();
        assert_eq!(p.len(), 1);
        assert_eq!(p[0].name, "b/x");
        let e = find_pairs(&root, Some(Split::Test)).unwrap_err().to_string();
        assert!(e.contains("manifest.json"), "{e}");
        // A broken pair is reported with its path.
        let e = load_pair(&p[0]).err().unwrap().to_string();
        assert!(e.contains("b/x") && e.contains("frame1.png"), "{e}");
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn a_folder_of_links_to_pairs_is_searched_and_a_link_loop_ends() {
        let root = std::env::temp_dir().join(format!("minnav-eval-links-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(root.join("data/p1")).unwrap();
        std::fs::create_dir_all(root.join("subset")).unwrap();
        for f in ["frame1.png", "frame2.png", "flow.flo"] {
            std::fs::write(root.join("data/p1").join(f), b"").unwrap();
        }
        std::os::unix::fs::symlink(root.join("data/p1"), root.join("subset/p1")).unwrap();
        // A link back to its own folder.
        std::os::unix::fs::symlink(root.join("subset"), root.join("subset/loop")).unwrap();
        let p = find_pairs(&root.join("subset"), None).unwrap();
        assert_eq!(p.iter().map(|p| p.name.as_str()).collect::<Vec<_>>(), ["p1"]);
        std::fs::remove_dir_all(&root).unwrap();
    }
}
