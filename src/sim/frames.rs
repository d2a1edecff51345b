//! Writes simulator camera frames with overlays (free-space contour and centre in green,
//! threat box in red, and where the flow carries a motion head's probability, the pixels it
//! calls moving at 0.5 or more tinted magenta) as PNG files. An edge: only the CLI uses it.

use super::render::Frame;
use crate::flow::FlowField;
use crate::perception::detector::Threat;
use crate::perception::free_space::FreeSpace;
use opencv::core::{Mat, Point, Rect, Scalar, Vector};
use opencv::prelude::MatTraitManual;
use opencv::{imgcodecs, imgproc};
use std::path::PathBuf;

pub struct FrameWriter {
    dir: PathBuf,
    n: usize,
    error: Option<anyhow::Error>,
}

impl FrameWriter {
    pub fn new(dir: PathBuf) -> Self {
        Self { dir, n: 0, error: None }
    }

    pub fn write(&mut self, f: &Frame, flow: Option<&FlowField>, free: Option<&FreeSpace>, threat: Option<&Threat>) {
        if self.error.is_some() {
            return;
        }
        if let Err(e) = self.try_write(f, flow, free, threat) {
            self.error = Some(e);
        }
    }

    fn try_write(&mut self, f: &Frame, flow: Option<&FlowField>, free: Option<&FreeSpace>, threat: Option<&Threat>) -> anyhow::Result<()> {
        let k = &f.intrinsics;
        let gray = Mat::new_rows_cols_with_data(k.height as i32, k.width as i32, &f.image[..k.width * k.height])?;
        let mut img = Mat::default();
        imgproc::cvt_color(&gray, &mut img, imgproc::COLOR_GRAY2BGR, 0)?;
        if let Some(fl) = flow.filter(|fl| fl.width == k.width && fl.height == k.height && fl.moving.len() == k.width * k.height) {
            let px = img.data_bytes_mut()?;
            for (i, p) in fl.moving.iter().enumerate() {
                if *p >= 0.5 {
                    // BGR: blue and red up, green down.
                    px[3 * i] = px[3 * i].saturating_add(90);
                    px[3 * i + 1] /= 2;
                    px[3 * i + 2] = px[3 * i + 2].saturating_add(90);
                }
            }
        }
        if let Some(fs) = free {
            let pts: Vector<Point> = fs.contour.iter().map(|p| Point::new(p[0], p[1])).collect();
            let mut cs: Vector<Vector<Point>> = Vector::new();
            cs.push(pts);
            imgproc::draw_contours(
                &mut img,
                &cs,
                -1,
                Scalar::new(0.0, 255.0, 0.0, 0.0),
                1,
                imgproc::LINE_8,
                &opencv::core::no_array(),
                i32::MAX,
                Point::new(0, 0),
            )?;
            imgproc::circle(
                &mut img,
                Point::new(fs.centre_px[0] as i32, fs.centre_px[1] as i32),
                3,
                Scalar::new(0.0, 255.0, 0.0, 0.0),
                -1,
                imgproc::LINE_8,
                0,
            )?;
        }
        if let Some(th) = threat {
            let b = th.bbox_px;
            imgproc::rectangle(
                &mut img,
                Rect::new(b[0] as i32, b[1] as i32, (b[2] - b[0]) as i32, (b[3] - b[1]) as i32),
                Scalar::new(0.0, 0.0, 255.0, 0.0),
                1,
                imgproc::LINE_8,
                0,
            )?;
        }
        let path = self.dir.join(format!("frame_{:05}.png", self.n));
        if !imgcodecs::imwrite(path.to_string_lossy().as_ref(), &img, &Vector::new())? {
            anyhow::bail!("could not write {}", path.display());
        }
        self.n += 1;
        Ok(())
    }

    pub fn finish(self) -> anyhow::Result<()> {
        match self.error {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }
}
