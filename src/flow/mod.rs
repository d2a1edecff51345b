//! Optical flow with per-pixel uncertainty, and the estimators behind one trait:
//! [`oracle`] (simulator ground truth), [`dis`] (OpenCV DIS), [`farneback`] (OpenCV
//! Farneback) and [`onnx`] (the flow network through ONNX Runtime); Middlebury `.flo` files
//! ([`flo`]), pictures of flow ([`viz`]) and the evaluation behind `minnav eval-flow`
//! ([`eval`]).

pub mod dis;
pub mod eval;
pub mod farneback;
pub mod flo;
pub mod onnx;
pub mod oracle;
pub mod refit;
pub mod viz;

use crate::sim::render::TrueFlow;

/// Dense flow from frame `t_prev` to frame `t`, pixels over that interval, with one-sigma
/// uncertainty per component (pixels).
#[derive(Clone, Debug, PartialEq)]
pub struct FlowField {
    pub width: usize,
    pub height: usize,
    /// Time of the second frame (the flow is valid for it) and the interval it spans.
    pub t: f64,
    pub dt_s: f64,
    pub u: Vec<f32>,
    pub v: Vec<f32>,
    pub sigma_u: Vec<f32>,
    pub sigma_v: Vec<f32>,
    /// Per pixel, the probability (0..1) that it lies on an object that moves on its own, from
    /// a network with a motion head (`moving_logit` in its output layout); empty where the
    /// source gives none.
    pub moving: Vec<f32>,
}

impl FlowField {
    /// A `width` x `height` field, valid at `t` over `dt_s`, with the same flow `(u, v)` and
    /// sigma everywhere.
    pub fn uniform(width: usize, height: usize, t: f64, dt_s: f64, (u, v): (f32, f32), sigma: f32) -> Self {
        let n = width * height;
        Self {
            width,
            height,
            t,
            dt_s,
            u: vec![u; n],
            v: vec![v; n],
            sigma_u: vec![sigma; n],
            sigma_v: vec![sigma; n],
            moving: Vec::new(),
        }
    }

    pub fn magnitude(&self, i: usize) -> f32 {
        self.u[i].hypot(self.v[i])
    }

    pub fn sigma(&self, i: usize) -> f32 {
        self.sigma_u[i].max(self.sigma_v[i])
    }

    /// Everything finite and of the stated size.
    pub fn check(&self) -> Result<(), FlowError> {
        let n = self.width * self.height;
        if [self.u.len(), self.v.len(), self.sigma_u.len(), self.sigma_v.len()]
            .iter()
            .any(|&l| l != n)
        {
            return Err(FlowError::Shape(format!(
                "expected {n} values per channel for {}x{}",
                self.width, self.height
            )));
        }
        if !(self.moving.is_empty() || self.moving.len() == n) {
            return Err(FlowError::Shape(format!(
                "expected 0 or {n} moving-object probabilities for {}x{}, got {}",
                self.width,
                self.height,
                self.moving.len()
            )));
        }
        if let Some(p) = self.moving.iter().find(|p| !(0.0..=1.0).contains(*p)) {
            return Err(FlowError::Shape(format!("a moving-object probability is {p}, outside 0..1")));
        }
        let bad = [&self.u, &self.v, &self.sigma_u, &self.sigma_v]
            .iter()
            .any(|c| c.iter().any(|x| !x.is_finite()));
        if bad || !(self.dt_s.is_finite() && self.dt_s > 0.0) {
            return Err(FlowError::NotFinite);
        }
        Ok(())
    }
}

/// Grayscale image view: row-major bytes.
#[derive(Clone, Copy, Debug)]
pub struct Gray<'a> {
    pub width: usize,
    pub height: usize,
    pub data: &'a [u8],
}

/// What an estimator gets: two frames and, in simulation only, the exact flow between them.
pub struct FramePair<'a> {
    pub prev: Gray<'a>,
    pub next: Gray<'a>,
    pub t_prev: f64,
    pub t_next: f64,
    pub truth: Option<&'a TrueFlow>,
}

impl FramePair<'_> {
    /// Both images the same size, each with as many pixels as its size says.
    pub fn check_sizes(&self) -> Result<(), FlowError> {
        let (a, b) = (&self.prev, &self.next);
        if a.width != b.width || a.height != b.height || a.data.len() != a.width * a.height || b.data.len() != b.width * b.height {
            return Err(FlowError::SizeMismatch(a.width, a.height, b.width, b.height));
        }
        Ok(())
    }
}

#[derive(Debug, thiserror::Error)]
pub enum FlowError {
    #[error("flow output has the wrong shape: {0}")]
    Shape(String),
    #[error("flow output contains NaN or infinite values")]
    NotFinite,
    #[error("the oracle estimator needs the simulator's ground truth; use --flow dis (or onnx) on real images")]
    NoTruth,
    #[error("frames differ in size ({0}x{1} vs {2}x{3})")]
    SizeMismatch(usize, usize, usize, usize),
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
    #[error(transparent)]
    Onnx(#[from] onnx::OnnxError),
}

/// A flow + uncertainty estimator.
pub trait FlowEstimator: Send {
    fn name(&self) -> &'static str;
    /// Whether it looks at the images (the simulator skips texturing otherwise).
    fn needs_images(&self) -> bool;
    fn estimate(&mut self, pair: &FramePair) -> Result<FlowField, FlowError>;
}

/// Which estimator to build.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FlowKind {
    /// Simulator ground truth; uncertainty from occlusion and motion boundaries.
    Oracle,
    /// OpenCV DIS; uncertainty from forward-backward consistency.
    Dis,
    /// OpenCV Farneback; uncertainty from forward-backward consistency.
    Farneback,
    /// The flow + uncertainty network (flow.onnx_model_path) through ONNX Runtime.
    Onnx,
}

impl FlowKind {
    pub fn name(self) -> &'static str {
        match self {
            FlowKind::Oracle => "oracle",
            FlowKind::Dis => "dis",
            FlowKind::Farneback => "farneback",
            FlowKind::Onnx => "onnx",
        }
    }

    pub const ALL: [FlowKind; 4] = [FlowKind::Oracle, FlowKind::Dis, FlowKind::Farneback, FlowKind::Onnx];
}

/// The flow field averaged over `k` x `k` blocks, at the resolution perception runs at
/// (`fly.perception_downsample` on the vehicle, `sim.perception_downsample` in the simulator).
/// Displacements and sigmas are in the small image's pixels; a block's sigma is its largest
/// (an uncertain rim stays visible).
pub fn downsample(f: &FlowField, k: usize) -> FlowField {
    if k <= 1 {
        return f.clone();
    }
    let (w, h) = (f.width / k, f.height / k);
    let mean = 1.0 / (k * k * k) as f32;
    let kf = k as f32;
    // Per output row: the k source rows combined element-wise first (contiguous, so it
    // vectorises), then each run of k columns reduced.
    let reduce = |src: &[f32], sum: bool| -> Vec<f32> {
        let mut out = Vec::with_capacity(w * h);
        let mut acc = vec![0f32; w * k];
        for r in 0..h {
            acc.copy_from_slice(&src[r * k * f.width..r * k * f.width + w * k]);
            for rr in r * k + 1..(r + 1) * k {
                let row = &src[rr * f.width..rr * f.width + w * k];
                if sum {
                    acc.iter_mut().zip(row).for_each(|(a, &x)| *a += x);
                } else {
                    acc.iter_mut().zip(row).for_each(|(a, &x)| *a = a.max(x));
                }
            }
            out.extend(acc.chunks_exact(k).map(|c| {
                if sum {
                    c.iter().sum::<f32>() * mean
                } else {
                    c.iter().copied().fold(f32::NEG_INFINITY, f32::max) / kf
                }
            }));
        }
        out
    };
    let (u, v, su, sv) = (
        reduce(&f.u, true),
        reduce(&f.v, true),
        reduce(&f.sigma_u, false),
        reduce(&f.sigma_v, false),
    );
    FlowField {
        width: w,
        height: h,
        t: f.t,
        dt_s: f.dt_s,
        u,
        v,
        sigma_u: su,
        sigma_v: sv,
        // The block's mean probability, as the flow's mean (the sum reduction over k^3).
        moving: if f.moving.is_empty() {
            Vec::new()
        } else {
            reduce(&f.moving, true).into_iter().map(|p| (p * kf).clamp(0.0, 1.0)).collect()
        },
    }
}

pub fn build(kind: FlowKind, cfg: &crate::config::FlowConfig) -> Result<Box<dyn FlowEstimator>, FlowError> {
    let est: Box<dyn FlowEstimator> = match kind {
        FlowKind::Oracle => Box::new(oracle::OracleFlow::new(cfg)),
        FlowKind::Dis => Box::new(dis::DisFlow::new(cfg)?),
        FlowKind::Farneback => Box::new(farneback::FarnebackFlow::new(cfg)),
        FlowKind::Onnx => Box::new(onnx::OnnxFlow::new(cfg)?),
    };
    Ok(if cfg.refit_sources.contains(&kind) {
        Box::new(refit::Refit::new(est, cfg))
    } else {
        est
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn downsampled_flow_keeps_motion_in_small_pixels_and_the_worst_sigma() {
        let (w, h) = (8, 4);
        let mut f = FlowField {
            width: w,
            height: h,
            t: 1.0,
            dt_s: 0.05,
            u: vec![4.0; w * h],
            v: (0..w * h).map(|i| (i % w) as f32).collect(),
            sigma_u: vec![0.4; w * h],
            sigma_v: vec![0.4; w * h],
            moving: Vec::new(),
        };
        f.sigma_u[w + 1] = 8.0;
        let d = downsample(&f, 2);
        assert_eq!((d.width, d.height, d.t, d.dt_s), (4, 2, 1.0, 0.05));
        assert_eq!(d.u, vec![2.0; 8], "4 px in the big image = 2 px in the half-size one");
        assert_eq!(d.v[0], 0.25, "mean of columns 0 and 1, halved");
        assert_eq!(d.sigma_u[0], 4.0, "the block's worst sigma, halved");
        assert_eq!(d.sigma_u[1], 0.2);
        assert!(d.check().is_ok());
        assert_eq!(downsample(&f, 1).u, f.u);
    }
}
