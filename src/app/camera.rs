//! OpenCV capture: a V4L2 device (`0`, `/dev/video0`), a GStreamer pipeline (anything with
//! `!`, e.g. the Jetson's `nvarguscamerasrc ! ... ! appsink`), or a video file. Frames are
//! converted to grayscale at the configured size and put in a [`Latest`] slot; the capture
//! thread never waits for the consumer.

use super::latest::Latest;
use super::Captured;
use crate::control::VehicleState;
use crate::record::writer::RecordHandle;
use opencv::core::{Mat, Size};
use opencv::prelude::*;
use opencv::{imgproc, videoio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

#[derive(Debug, thiserror::Error)]
pub enum CameraError {
    #[error("cannot open camera {source_desc:?}. Fix: for V4L2 give the device index (0) or path (/dev/video0) and check it exists; for GStreamer give a pipeline ending in appsink (OpenCV must be built with GStreamer); for a file give an existing video")]
    Open { source_desc: String },
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}

/// Where frames come from.
#[derive(Clone, Debug, PartialEq)]
pub enum CameraSource {
    V4l2Index(i32),
    V4l2Path(String),
    GStreamer(String),
    File(String),
}

impl CameraSource {
    pub fn parse(s: &str) -> Self {
        let t = s.trim();
        if let Ok(i) = t.parse::<i32>() {
            CameraSource::V4l2Index(i)
        } else if t.contains('!') {
            CameraSource::GStreamer(t.to_string())
        } else if t.starts_with("/dev/video") {
            CameraSource::V4l2Path(t.to_string())
        } else {
            CameraSource::File(t.to_string())
        }
    }

    pub fn open(&self) -> Result<videoio::VideoCapture, CameraError> {
        let cap = match self {
            CameraSource::V4l2Index(i) => videoio::VideoCapture::new(*i, videoio::CAP_V4L2)?,
            CameraSource::V4l2Path(p) => videoio::VideoCapture::from_file(p, videoio::CAP_V4L2)?,
            CameraSource::GStreamer(p) => videoio::VideoCapture::from_file(p, videoio::CAP_GSTREAMER)?,
            CameraSource::File(p) => videoio::VideoCapture::from_file(p, videoio::CAP_ANY)?,
        };
        if !cap.is_opened()? {
            return Err(CameraError::Open {
                source_desc: format!("{self:?}"),
            });
        }
        Ok(cap)
    }

    fn is_file(&self) -> bool {
        matches!(self, CameraSource::File(_))
    }
}

/// Grayscale at `width` x `height`, row-major bytes.
pub fn to_gray(frame: &Mat, width: usize, height: usize) -> Result<Vec<u8>, opencv::Error> {
    let mut gray = Mat::default();
    if frame.channels() == 1 {
        gray = frame.clone();
    } else {
        imgproc::cvt_color(frame, &mut gray, imgproc::COLOR_BGR2GRAY, 0)?;
    }
    let sized = if gray.cols() as usize != width || gray.rows() as usize != height {
        let mut r = Mat::default();
        imgproc::resize(&gray, &mut r, Size::new(width as i32, height as i32), 0.0, 0.0, imgproc::INTER_AREA)?;
        r
    } else {
        gray
    };
    Ok(sized.data_bytes()?.to_vec())
}

pub struct CaptureOptions {
    pub width: usize,
    pub height: usize,
    /// Files are paced at this rate (devices deliver at their own).
    pub rate_hz: f64,
    /// Start a video file again at its end (bench tests); otherwise its end is a camera stall.
    pub loop_file: bool,
}

/// Capture on a dedicated thread until `out` is closed. Each frame carries the telemetry
/// snapshot at its capture. With `rec`, every frame is also recorded (dropped and counted
/// there when its writer is behind; capture never waits).
pub fn spawn(
    source: CameraSource,
    mut cap: videoio::VideoCapture,
    opts: CaptureOptions,
    epoch: Instant,
    telemetry: Arc<Mutex<Option<VehicleState>>>,
    out: Arc<Latest<Captured>>,
    rec: Option<RecordHandle>,
) -> std::thread::JoinHandle<()> {
    std::thread::Builder::new()
        .name("camera".into())
        .spawn(move || {
            let mut seq = 0u64;
            let mut mat = Mat::default();
            let period = Duration::from_secs_f64(1.0 / opts.rate_hz);
            let mut next = Instant::now();
            while !out.is_closed() {
                if source.is_file() {
                    let now = Instant::now();
                    if next > now {
                        std::thread::sleep(next - now);
                    }
                    next += period;
                }
                let ok = cap.read(&mut mat).unwrap_or(false) && !mat.empty();
                if !ok {
                    if source.is_file() && opts.loop_file {
                        let _ = cap.set(videoio::CAP_PROP_POS_FRAMES, 0.0);
                        continue;
                    }
                    // Stalled or gone: the guard hovers, then lands. Try to reopen.
                    std::thread::sleep(Duration::from_millis(500));
                    if !source.is_file() {
                        if let Ok(c) = source.open() {
                            cap = c;
                        }
                    }
                    continue;
                }
                let t = epoch.elapsed().as_secs_f64();
                let state = *telemetry.lock().unwrap_or_else(|e| e.into_inner());
                match to_gray(&mat, opts.width, opts.height) {
                    Ok(gray) => {
                        if let Some(rec) = &rec {
                            rec.camera_frame(t, opts.width, opts.height, 1, &gray);
                        }
                        seq += 1;
                        out.put(
                            t,
                            Captured {
                                seq,
                                t,
                                width: opts.width,
                                height: opts.height,
                                gray,
                                state,
                                sim: None,
                            },
                        );
                    }
                    Err(e) => tracing::warn!("camera frame conversion failed: {e}"),
                }
            }
        })
        .expect("spawning the camera thread")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sources_are_told_apart() {
        assert_eq!(CameraSource::parse("0"), CameraSource::V4l2Index(0));
        assert_eq!(CameraSource::parse("/dev/video2"), CameraSource::V4l2Path("/dev/video2".into()));
        assert!(matches!(
            CameraSource::parse("nvarguscamerasrc ! video/x-raw(memory:NVMM) ! nvvidconv ! appsink"),
            CameraSource::GStreamer(_)
        ));
        assert_eq!(CameraSource::parse("flight.avi"), CameraSource::File("flight.avi".into()));
    }

    #[test]
    fn a_missing_file_is_a_clear_error() {
        let e = CameraSource::parse("/nonexistent/flight.avi").open().unwrap_err().to_string();
        assert!(e.contains("Fix:"), "{e}");
    }
}
