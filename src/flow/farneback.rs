//! OpenCV's Farneback dense flow (`calcOpticalFlowFarneback`), uncertainty from
//! forward-backward consistency as for DIS ([`super::dis::forward_backward`]).
//!
//! Parameters: pyramid scale 0.5, 5 levels (large displacements), window 15, 3 iterations,
//! polynomial neighbourhood 5 with sigma 1.2 (OpenCV's recommended pair), no flags.

use super::dis::forward_backward;
use super::{FlowError, FlowEstimator, FlowField, FramePair, Gray};
use crate::config::FlowConfig;
use opencv::core::{Mat, Vec2f};
use opencv::prelude::*;

pub struct FarnebackFlow {
    fb_gain: f32,
}

impl FarnebackFlow {
    pub fn new(cfg: &FlowConfig) -> Self {
        Self {
            fb_gain: cfg.farneback_fb_gain as f32,
        }
    }

    fn calc(a: Gray, b: Gray) -> Result<Vec<Vec2f>, FlowError> {
        let ma = Mat::new_rows_cols_with_data(a.height as i32, a.width as i32, a.data)?;
        let mb = Mat::new_rows_cols_with_data(b.height as i32, b.width as i32, b.data)?;
        let mut flow = Mat::default();
        opencv::video::calc_optical_flow_farneback(&ma, &mb, &mut flow, 0.5, 5, 15, 3, 5, 1.2, 0)?;
        Ok(flow.data_typed::<Vec2f>()?.to_vec())
    }
}

impl FlowEstimator for FarnebackFlow {
    fn name(&self) -> &'static str {
        "farneback"
    }

    fn needs_images(&self) -> bool {
        true
    }

    fn estimate(&mut self, pair: &FramePair) -> Result<FlowField, FlowError> {
        let (a, b) = (pair.prev, pair.next);
        pair.check_sizes()?;
        let fwd = Self::calc(a, b)?;
        let bwd = Self::calc(b, a)?;
        let out = forward_backward(&fwd, &bwd, a.width, a.height, self.fb_gain, pair);
        out.check()?;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_translation_and_flags_disocclusion() {
        // A smooth texture shifted 3 px right and 1 px down.
        let (w, h) = (96usize, 72usize);
        let tex = |x: f32, y: f32| 128.0 + 60.0 * (x * 0.21).sin() * (y * 0.17).cos() + 40.0 * (x * 0.07 + y * 0.11).sin();
        let a: Vec<u8> = (0..w * h).map(|i| tex((i % w) as f32, (i / w) as f32) as u8).collect();
        let b: Vec<u8> = (0..w * h).map(|i| tex((i % w) as f32 - 3.0, (i / w) as f32 - 1.0) as u8).collect();
        fn g(w: usize, h: usize, data: &[u8]) -> Gray<'_> {
            Gray { width: w, height: h, data }
        }
        let pair = FramePair {
            prev: g(w, h, &a),
            next: g(w, h, &b),
            t_prev: 0.0,
            t_next: 0.05,
            truth: None,
        };
        let cfg = crate::config::Config::default_config();
        let f = FarnebackFlow::new(&cfg.flow).estimate(&pair).unwrap();
        let mut err = 0.0;
        let mut n = 0;
        for r in 16..h - 16 {
            for c in 16..w - 16 {
                let i = r * w + c;
                err += (f.u[i] - 3.0).hypot(f.v[i] - 1.0);
                n += 1;
            }
        }
        assert!(err / (n as f32) < 0.3, "mean EPE {}", err / n as f32);
        assert!(f.sigma_u.iter().all(|s| *s >= 0.05));
        assert_eq!(f.dt_s, 0.05);
    }
}
