//! OpenCV DIS optical flow. Uncertainty from forward-backward consistency: the backward flow
//! sampled where the forward flow lands should cancel it; what is left is the error proxy.

use super::{FlowError, FlowEstimator, FlowField, FramePair, Gray};
use crate::config::FlowConfig;
use opencv::core::{Mat, Ptr, Vec2f};
use opencv::prelude::*;
use opencv::video::DISOpticalFlow;

pub struct DisFlow {
    dis: Ptr<DISOpticalFlow>,
    fb_gain: f32,
}

// SAFETY: the DIS object is used from one thread at a time (it moves with its owner).
unsafe impl Send for DisFlow {}

impl DisFlow {
    pub fn new(cfg: &FlowConfig) -> Result<Self, FlowError> {
        let preset = match cfg.dis_preset.as_str() {
            "ultrafast" => opencv::video::DISOpticalFlow_PRESET_ULTRAFAST,
            "fast" => opencv::video::DISOpticalFlow_PRESET_FAST,
            _ => opencv::video::DISOpticalFlow_PRESET_MEDIUM,
        };
        Ok(Self {
            dis: DISOpticalFlow::create(preset)?,
            fb_gain: cfg.dis_fb_gain as f32,
        })
    }

    fn calc(&mut self, a: Gray, b: Gray) -> Result<Vec<Vec2f>, FlowError> {
        let ma = Mat::new_rows_cols_with_data(a.height as i32, a.width as i32, a.data)?;
        let mb = Mat::new_rows_cols_with_data(b.height as i32, b.width as i32, b.data)?;
        let mut flow = Mat::default();
        self.dis.calc(&ma, &mb, &mut flow)?;
        Ok(flow.data_typed::<Vec2f>()?.to_vec())
    }
}

fn bilinear(f: &[Vec2f], w: usize, h: usize, x: f32, y: f32) -> Option<[f32; 2]> {
    if x < 0.0 || y < 0.0 || x > (w - 1) as f32 || y > (h - 1) as f32 {
        return None;
    }
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let mut out = [0f32; 2];
    for (k, o) in out.iter_mut().enumerate() {
        let a = f[y0 * w + x0][k] * (1.0 - fx) + f[y0 * w + x1][k] * fx;
        let b = f[y1 * w + x0][k] * (1.0 - fx) + f[y1 * w + x1][k] * fx;
        *o = a * (1.0 - fy) + b * fy;
    }
    Some(out)
}

/// The forward flow with its forward-backward consistency as uncertainty: sigma = 0.05 px +
/// `gain` * |forward + backward sampled where the forward flow lands|, per component; one
/// pixel more where the flow leaves the image (no check possible). Shared by DIS and Farneback.
pub fn forward_backward(fwd: &[Vec2f], bwd: &[Vec2f], w: usize, h: usize, gain: f32, pair: &FramePair) -> FlowField {
    let n = w * h;
    let (mut u, mut v, mut su, mut sv) = (vec![0f32; n], vec![0f32; n], vec![0f32; n], vec![0f32; n]);
    for r in 0..h {
        for c in 0..w {
            let i = r * w + c;
            let f = fwd[i];
            u[i] = f[0];
            v[i] = f[1];
            match bilinear(bwd, w, h, c as f32 + f[0], r as f32 + f[1]) {
                Some(bk) => {
                    su[i] = 0.05 + gain * (f[0] + bk[0]).abs();
                    sv[i] = 0.05 + gain * (f[1] + bk[1]).abs();
                }
                None => {
                    su[i] = 0.05 + gain;
                    sv[i] = 0.05 + gain;
                }
            }
        }
    }
    FlowField {
        width: w,
        height: h,
        t: pair.t_next,
        dt_s: pair.t_next - pair.t_prev,
        u,
        v,
        sigma_u: su,
        sigma_v: sv,
        moving: Vec::new(),
    }
}

impl FlowEstimator for DisFlow {
    fn name(&self) -> &'static str {
        "dis"
    }

    fn needs_images(&self) -> bool {
        true
    }

    fn estimate(&mut self, pair: &FramePair) -> Result<FlowField, FlowError> {
        let (a, b) = (pair.prev, pair.next);
        pair.check_sizes()?;
        let fwd = self.calc(a, b)?;
        let bwd = self.calc(b, a)?;
        let out = forward_backward(&fwd, &bwd, a.width, a.height, self.fb_gain, pair);
        out.check()?;
        Ok(out)
    }
}
