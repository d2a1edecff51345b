//! Middlebury `.flo` files: the float32 magic 202021.25 (the bytes `PIEH`), width and height as
//! i32, then `width * height` interleaved (u, v) float32 pairs, row-major, little endian.
//! Components over [`UNKNOWN_ABOVE`] in magnitude (or not finite) mean "flow unknown" there, as
//! in Middlebury; [`UNKNOWN`] is what this writer puts in such pixels.
//!
//! The reader is sans-I/O ([`Flo::from_bytes`]); it checks the header against the byte count
//! before allocating, so a corrupt header cannot make it allocate without bound.

use std::path::Path;

/// The magic number, as a float (its little-endian bytes spell `PIEH`).
pub const MAGIC: f32 = 202021.25;
/// A component larger than this in magnitude marks the pixel's flow unknown.
pub const UNKNOWN_ABOVE: f32 = 1e9;
/// What is written for unknown flow.
pub const UNKNOWN: f32 = 1e10;
/// Largest width or height accepted (the format allows any i32; nothing real is this big).
pub const MAX_SIDE: usize = 1 << 15;

#[derive(Debug, thiserror::Error)]
pub enum FloError {
    #[error("cannot read {path}: {source}")]
    Read { path: String, source: std::io::Error },
    #[error("cannot write {path}: {source}")]
    Write { path: String, source: std::io::Error },
    #[error("not a Middlebury .flo file: the magic number is {found:?}, expected 202021.25 (the bytes \"PIEH\"). Fix: pass a .flo file (frame1 -> frame2 flow)")]
    Magic { found: f32 },
    #[error(".flo file is truncated: {what}; it has {found} bytes, {needed} needed. Fix: regenerate or re-download it")]
    Truncated { what: &'static str, found: usize, needed: usize },
    #[error(
        ".flo header gives an impossible size {width}x{height} (each side must be 1..={MAX_SIDE}). Fix: the file is corrupt; regenerate it"
    )]
    Size { width: i64, height: i64 },
    #[error(".flo file has {extra} bytes after the {width}x{height} flow field. Fix: the file is corrupt or not a .flo; regenerate it")]
    TrailingBytes { extra: usize, width: usize, height: usize },
    #[error("flow field of {width}x{height} needs {needed} values per component, got u: {u}, v: {v}")]
    Shape {
        width: usize,
        height: usize,
        needed: usize,
        u: usize,
        v: usize,
    },
}

/// A flow field as stored: u (right) and v (down), pixels, from frame 1 to frame 2.
#[derive(Clone, Debug, PartialEq)]
pub struct Flo {
    pub width: usize,
    pub height: usize,
    pub u: Vec<f32>,
    pub v: Vec<f32>,
}

/// Whether (u, v) is a known flow value (Middlebury: both finite and at most 1e9 in magnitude).
pub fn is_known(u: f32, v: f32) -> bool {
    u.is_finite() && v.is_finite() && u.abs() <= UNKNOWN_ABOVE && v.abs() <= UNKNOWN_ABOVE
}

impl Flo {
    pub fn new(width: usize, height: usize, u: Vec<f32>, v: Vec<f32>) -> Result<Self, FloError> {
        let needed = width * height;
        if width == 0 || height == 0 || width > MAX_SIDE || height > MAX_SIDE {
            return Err(FloError::Size {
                width: width as i64,
                height: height as i64,
            });
        }
        if u.len() != needed || v.len() != needed {
            return Err(FloError::Shape {
                width,
                height,
                needed,
                u: u.len(),
                v: v.len(),
            });
        }
        Ok(Self { width, height, u, v })
    }

    pub fn known(&self, i: usize) -> bool {
        is_known(self.u[i], self.v[i])
    }

    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(12 + 8 * self.u.len());
        out.extend_from_slice(&MAGIC.to_le_bytes());
        out.extend_from_slice(&(self.width as i32).to_le_bytes());
        out.extend_from_slice(&(self.height as i32).to_le_bytes());
        for (u, v) in self.u.iter().zip(&self.v) {
            out.extend_from_slice(&u.to_le_bytes());
            out.extend_from_slice(&v.to_le_bytes());
        }
        out
    }

    pub fn from_bytes(b: &[u8]) -> Result<Self, FloError> {
        if b.len() < 12 {
            if b.len() >= 4 {
                let magic = f32::from_le_bytes(b[0..4].try_into().expect("4 bytes"));
                if magic != MAGIC {
                    return Err(FloError::Magic { found: magic });
                }
            }
            return Err(FloError::Truncated {
                what: "the 12-byte header is incomplete",
                found: b.len(),
                needed: 12,
            });
        }
        let word = |k: usize| -> [u8; 4] { b[4 * k..4 * k + 4].try_into().expect("4 bytes") };
        let magic = f32::from_le_bytes(word(0));
        if magic != MAGIC {
            return Err(FloError::Magic { found: magic });
        }
        let (w, h) = (i32::from_le_bytes(word(1)) as i64, i32::from_le_bytes(word(2)) as i64);
        if !(1..=MAX_SIDE as i64).contains(&w) || !(1..=MAX_SIDE as i64).contains(&h) {
            return Err(FloError::Size { width: w, height: h });
        }
        let (width, height) = (w as usize, h as usize);
        let n = width * height;
        let needed = 12 + 8 * n;
        if b.len() < needed {
            return Err(FloError::Truncated {
                what: "the flow data ends early",
                found: b.len(),
                needed,
            });
        }
        if b.len() > needed {
            return Err(FloError::TrailingBytes {
                extra: b.len() - needed,
                width,
                height,
            });
        }
        let (mut u, mut v) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for px in b[12..].chunks_exact(8) {
            u.push(f32::from_le_bytes(px[0..4].try_into().expect("4 bytes")));
            v.push(f32::from_le_bytes(px[4..8].try_into().expect("4 bytes")));
        }
        Ok(Self { width, height, u, v })
    }

    pub fn read(path: &Path) -> Result<Self, FloError> {
        let b = std::fs::read(path).map_err(|source| FloError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_bytes(&b)
    }

    pub fn write(&self, path: &Path) -> Result<(), FloError> {
        std::fs::write(path, self.to_bytes()).map_err(|source| FloError::Write {
            path: path.display().to_string(),
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Flo {
        let (w, h) = (5, 3);
        let u: Vec<f32> = (0..w * h).map(|i| i as f32 * 0.25 - 1.0).collect();
        let mut v: Vec<f32> = (0..w * h).map(|i| -(i as f32) * 1.5).collect();
        v[4] = UNKNOWN;
        Flo::new(w, h, u, v).unwrap()
    }

    #[test]
    fn round_trip_is_exact_and_keeps_unknown_pixels() {
        let f = sample();
        let b = f.to_bytes();
        assert_eq!(&b[0..4], b"PIEH", "the magic spells PIEH");
        assert_eq!(b.len(), 12 + 8 * 15);
        let g = Flo::from_bytes(&b).unwrap();
        assert_eq!(f, g);
        assert!(!g.known(4) && g.known(3));
        // Interleaved u, v, row-major: pixel 1's u sits at byte 12 + 8.
        assert_eq!(f32::from_le_bytes(b[20..24].try_into().unwrap()), f.u[1]);
        assert_eq!(f32::from_le_bytes(b[24..28].try_into().unwrap()), f.v[1]);
        let dir = std::env::temp_dir().join(format!("minnav-flo-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("x.flo");
        f.write(&p).unwrap();
        assert_eq!(Flo::read(&p).unwrap(), f);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_input_gives_a_clear_error() {
        let mut b = sample().to_bytes();
        b[0] = b'X';
        let e = Flo::from_bytes(&b).unwrap_err();
        assert!(matches!(e, FloError::Magic { .. }) && e.to_string().contains("202021.25"), "{e}");

        let b = sample().to_bytes();
        let e = Flo::from_bytes(&b[..b.len() - 3]).unwrap_err();
        assert!(
            matches!(
                e,
                FloError::Truncated {
                    needed: 132,
                    found: 129,
                    ..
                }
            ),
            "{e}"
        );
        let e = Flo::from_bytes(&b[..7]).unwrap_err();
        assert!(matches!(e, FloError::Truncated { needed: 12, .. }), "{e}");
        assert!(matches!(Flo::from_bytes(&[]).unwrap_err(), FloError::Truncated { .. }));

        let mut long = b.clone();
        long.push(0);
        assert!(matches!(
            Flo::from_bytes(&long).unwrap_err(),
            FloError::TrailingBytes { extra: 1, .. }
        ));

        // Absurd sizes are refused before any allocation: negative, zero, and 2^30 x 2^30.
        for (w, h) in [(-1i32, 3i32), (0, 3), (1 << 30, 1 << 30), (5, MAX_SIDE as i32 + 1)] {
            let mut b = sample().to_bytes();
            b[4..8].copy_from_slice(&w.to_le_bytes());
            b[8..12].copy_from_slice(&h.to_le_bytes());
            let e = Flo::from_bytes(&b).unwrap_err();
            assert!(matches!(e, FloError::Size { .. }), "{w}x{h}: {e}");
            assert!(e.to_string().contains(&format!("{w}x{h}")), "{e}");
        }
        // A plausible size that the data cannot fill is "truncated", not an allocation.
        let mut b = sample().to_bytes();
        b[4..8].copy_from_slice(&(MAX_SIDE as i32).to_le_bytes());
        b[8..12].copy_from_slice(&(MAX_SIDE as i32).to_le_bytes());
        assert!(matches!(Flo::from_bytes(&b).unwrap_err(), FloError::Truncated { .. }));

        let e = Flo::read(Path::new("/nonexistent/flow.flo")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/flow.flo"), "{e}");
        assert!(matches!(Flo::new(2, 2, vec![0.0; 4], vec![0.0; 3]), Err(FloError::Shape { .. })));
    }

    #[test]
    fn unknown_means_over_1e9_or_not_finite() {
        assert!(is_known(1e9, -1e9));
        assert!(!is_known(1.1e9, 0.0));
        assert!(!is_known(0.0, -2e9));
        assert!(!is_known(f32::NAN, 0.0));
        assert!(!is_known(0.0, f32::INFINITY));
    }
}
