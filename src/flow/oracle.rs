//! Ground-truth flow from the simulator. Its uncertainty comes from the occlusion mask and from
//! motion boundaries (flow jumps between neighbours), so the detector and free-space logic see
//! the same kind of signal a learned uncertainty gives.

use super::{FlowError, FlowEstimator, FlowField, FramePair};
use crate::config::FlowConfig;

pub struct OracleFlow {
    base: f32,
    occluded: f32,
    boundary_gain: f32,
}

impl OracleFlow {
    pub fn new(cfg: &FlowConfig) -> Self {
        Self {
            base: cfg.oracle_base_sigma_px as f32,
            occluded: cfg.oracle_occlusion_sigma_px as f32,
            boundary_gain: cfg.oracle_boundary_gain as f32,
        }
    }
}

impl FlowEstimator for OracleFlow {
    fn name(&self) -> &'static str {
        "oracle"
    }

    fn needs_images(&self) -> bool {
        false
    }

    fn estimate(&mut self, pair: &FramePair) -> Result<FlowField, FlowError> {
        let tf = pair.truth.ok_or(FlowError::NoTruth)?;
        let (w, h) = (tf.width, tf.height);
        let mut sigma = vec![self.base; w * h];
        for r in 0..h {
            for c in 0..w {
                let i = r * w + c;
                if tf.occluded[i] {
                    sigma[i] = self.occluded;
                    continue;
                }
                let mut jump = 0f32;
                for (dr, dc) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                    let (rr, cc) = (r as i64 + dr, c as i64 + dc);
                    if rr < 0 || cc < 0 || rr >= h as i64 || cc >= w as i64 {
                        continue;
                    }
                    let j = rr as usize * w + cc as usize;
                    jump = jump.max((tf.u[i] - tf.u[j]).hypot(tf.v[i] - tf.v[j]));
                }
                sigma[i] = (self.base + self.boundary_gain * jump).min(self.occluded);
            }
        }
        let f = FlowField {
            width: w,
            height: h,
            t: pair.t_next,
            dt_s: pair.t_next - pair.t_prev,
            u: tf.u.clone(),
            v: tf.v.clone(),
            sigma_u: sigma.clone(),
            sigma_v: sigma,
            moving: Vec::new(),
        };
        f.check()?;
        Ok(f)
    }
}
