//! The perception input of one frame (flow field with uncertainty, intrinsics, ego-motion), in
//! a compact little-endian binary encoding: replay feeds the core the very same bits, whatever
//! estimator produced them (the simulator's oracle needs ground truth that a recording has not
//! got; an ONNX model on another machine may round differently).
//!
//! Layout (all little-endian): `b"MNFI"`, version `u32` (2), width `u32`, height `u32`, `t`
//! and `dt_s` `f64`, intrinsics `fx fy cx cy` `f64`, ego velocity (camera frame, m/s) and
//! angular velocity (rad/s) `f64` x 3 each, then `u`, `v`, `sigma_u`, `sigma_v` as `f32` x
//! width*height each, then, where the flow carries it (a network with a motion head), `moving`
//! (the probability of independent motion) as a fifth such channel; the message's length says
//! which. Byte-planed: per channel, the first byte of every value, then the second, and so on. The bits are unchanged; the planes of exponents and high mantissa bytes
//! are smooth, which the chunk compression squeezes to a fraction (the plain layout barely
//! compresses).

use crate::flow::FlowField;
use crate::geometry::Intrinsics;
use crate::perception::EgoMotion;
use nalgebra::Vector3;

/// The MCAP message encoding of `/perception/input`.
pub const ENCODING: &str = "minnav.flow_input.v2";
const MAGIC: &[u8; 4] = b"MNFI";
const VERSION: u32 = 2;
const HEADER_BYTES: usize = 4 + 4 + 4 + 4 + 8 * 2 + 8 * 4 + 8 * 6;
/// Largest flow field accepted when decoding (8K x 8K): a corrupt size cannot make it allocate
/// without bound.
const MAX_PIXELS: usize = 8192 * 8192;

/// What the core's perception step consumes for one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct FlowInput {
    pub flow: FlowField,
    pub intrinsics: Intrinsics,
    pub ego: EgoMotion,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FlowInputError {
    #[error("perception input is {len} bytes, shorter than its {need}-byte header")]
    Short { len: usize, need: usize },
    #[error("perception input does not start with MNFI (found {found:02x?}): not written by this recorder")]
    BadMagic { found: [u8; 4] },
    #[error(
        "perception input version {0} is not supported (this build reads version 2): replay it with the MinNav version that recorded it"
    )]
    Version(u32),
    #[error(
        "perception input claims {width}x{height} pixels, which needs {need} bytes (or 4 more per pixel with the motion channel), but it has {len}"
    )]
    Size { width: u32, height: u32, need: u64, len: usize },
    #[error("perception input is not valid: {0}")]
    Invalid(String),
}

pub fn encode(input: &FlowInput) -> Vec<u8> {
    let f = &input.flow;
    let n = f.width * f.height;
    let mut out = Vec::with_capacity(HEADER_BYTES + 16 * n);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&(f.width as u32).to_le_bytes());
    out.extend_from_slice(&(f.height as u32).to_le_bytes());
    let k = &input.intrinsics;
    let e = &input.ego;
    let scalars = [
        f.t,
        f.dt_s,
        k.fx,
        k.fy,
        k.cx,
        k.cy,
        e.velocity_cam_m_s.x,
        e.velocity_cam_m_s.y,
        e.velocity_cam_m_s.z,
        e.omega_cam_rad_s.x,
        e.omega_cam_rad_s.y,
        e.omega_cam_rad_s.z,
    ];
    for s in scalars {
        out.extend_from_slice(&s.to_le_bytes());
    }
    let moving = (f.moving.len() == n).then_some(&f.moving);
    for ch in [&f.u, &f.v, &f.sigma_u, &f.sigma_v].into_iter().chain(moving) {
        // A short channel (never produced by a valid estimator) is padded so the size holds.
        let value = |i: usize| ch.get(i).copied().unwrap_or(f32::NAN).to_le_bytes();
        for plane in 0..4 {
            out.extend((0..n).map(|i| value(i)[plane]));
        }
    }
    out
}

pub fn decode(b: &[u8]) -> Result<FlowInput, FlowInputError> {
    if b.len() < HEADER_BYTES {
        return Err(FlowInputError::Short {
            len: b.len(),
            need: HEADER_BYTES,
        });
    }
    let u32_at = |o: usize| u32::from_le_bytes(b[o..o + 4].try_into().expect("4 bytes"));
    let f64_at = |o: usize| f64::from_le_bytes(b[o..o + 8].try_into().expect("8 bytes"));
    if &b[0..4] != MAGIC {
        return Err(FlowInputError::BadMagic {
            found: b[0..4].try_into().expect("4 bytes"),
        });
    }
    let version = u32_at(4);
    if version != VERSION {
        return Err(FlowInputError::Version(version));
    }
    let (width, height) = (u32_at(8), u32_at(12));
    let n = u64::from(width) * u64::from(height);
    let need = HEADER_BYTES as u64 + 16 * n;
    let with_moving = b.len() as u64 == need + 4 * n;
    if n == 0 || n > MAX_PIXELS as u64 || (need != b.len() as u64 && !with_moving) {
        return Err(FlowInputError::Size {
            width,
            height,
            need,
            len: b.len(),
        });
    }
    let s: Vec<f64> = (0..12).map(|i| f64_at(16 + 8 * i)).collect();
    let n = n as usize;
    let channel = |c: usize| -> Vec<f32> {
        let start = HEADER_BYTES + 4 * n * c;
        let planes = &b[start..start + 4 * n];
        (0..n)
            .map(|i| f32::from_le_bytes([planes[i], planes[n + i], planes[2 * n + i], planes[3 * n + i]]))
            .collect()
    };
    let (w, h) = (width as usize, height as usize);
    if s.iter().any(|x| !x.is_finite()) || !(s[2] > 0.0 && s[3] > 0.0) {
        return Err(FlowInputError::Invalid(
            "its time, interval, intrinsics (focal lengths must be positive) or ego-motion are not finite".into(),
        ));
    }
    let input = FlowInput {
        flow: FlowField {
            width: w,
            height: h,
            t: s[0],
            dt_s: s[1],
            u: channel(0),
            v: channel(1),
            sigma_u: channel(2),
            sigma_v: channel(3),
            moving: if with_moving { channel(4) } else { Vec::new() },
        },
        intrinsics: Intrinsics {
            width: w,
            height: h,
            fx: s[2],
            fy: s[3],
            cx: s[4],
            cy: s[5],
        },
        ego: EgoMotion {
            velocity_cam_m_s: Vector3::new(s[6], s[7], s[8]),
            omega_cam_rad_s: Vector3::new(s[9], s[10], s[11]),
        },
    };
    input.flow.check().map_err(|e| FlowInputError::Invalid(e.to_string()))?;
    Ok(input)
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn sample() -> FlowInput {
        let (w, h) = (5, 3);
        let n = w * h;
        let ramp = |k: f32| (0..n).map(|i| (i as f32 * 0.37 + k).sin() * 3.1).collect::<Vec<_>>();
        FlowInput {
            flow: FlowField {
                width: w,
                height: h,
                t: 1.0 / 3.0,
                dt_s: 0.05,
                u: ramp(0.0),
                v: ramp(1.0),
                sigma_u: ramp(2.0),
                sigma_v: ramp(3.0),
                moving: Vec::new(),
            },
            intrinsics: Intrinsics::from_hfov(w, h, 80.0),
            ego: EgoMotion {
                velocity_cam_m_s: Vector3::new(0.1, -0.2, 1.0 / 7.0),
                omega_cam_rad_s: Vector3::new(1e-9, std::f64::consts::PI, -0.3),
            },
        }
    }

    #[test]
    fn round_trips_bit_exactly() {
        let s = sample();
        let b = encode(&s);
        assert_eq!(b.len(), HEADER_BYTES + 16 * 15);
        assert_eq!(decode(&b).unwrap(), s);
    }

    #[test]
    fn the_motion_channel_round_trips_and_a_bad_one_is_refused() {
        let mut s = sample();
        s.flow.moving = (0..15).map(|i| i as f32 / 14.0).collect();
        let b = encode(&s);
        assert_eq!(b.len(), HEADER_BYTES + 20 * 15);
        assert_eq!(decode(&b).unwrap(), s);
        s.flow.moving[2] = 1.5;
        let e = decode(&encode(&s)).unwrap_err();
        assert!(matches!(e, FlowInputError::Invalid(_)), "{e}");
        assert!(matches!(
            decode(&b[..b.len() - 2]),
            Err(FlowInputError::Size { width: 5, height: 3, .. })
        ));
    }

    #[test]
    fn rejects_bad_input_with_the_reason() {
        let b = encode(&sample());
        assert_eq!(
            decode(&b[..10]),
            Err(FlowInputError::Short {
                len: 10,
                need: HEADER_BYTES
            })
        );
        let mut bad = b.clone();
        bad[0] = b'X';
        assert!(matches!(decode(&bad), Err(FlowInputError::BadMagic { .. })));
        let mut bad = b.clone();
        bad[4] = 9;
        assert_eq!(decode(&bad), Err(FlowInputError::Version(9)));
        assert!(matches!(
            decode(&b[..b.len() - 1]),
            Err(FlowInputError::Size { width: 5, height: 3, .. })
        ));
        let mut huge = b.clone();
        huge[8..12].copy_from_slice(&u32::MAX.to_le_bytes());
        huge[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(matches!(decode(&huge), Err(FlowInputError::Size { .. })));
        let mut nan = sample();
        nan.flow.u[3] = f32::NAN;
        assert!(matches!(decode(&encode(&nan)), Err(FlowInputError::Invalid(_))));
        let mut zero_focal = sample();
        zero_focal.intrinsics.fx = 0.0;
        assert!(matches!(decode(&encode(&zero_focal)), Err(FlowInputError::Invalid(_))));
    }
}
