//! PNG helpers for frames: RGB8 in and out, depth as 16-bit grey (raw units, scale not stored).

use std::path::Path;

use acr_protocol::{DepthImage, RgbImage};
use image::{ImageBuffer, Luma, Rgb};

use crate::SimError;

fn image_error(path: &Path, source: image::ImageError) -> SimError {
    SimError::Image { path: path.to_owned(), source }
}

fn content_error(path: &Path, what: &str) -> SimError {
    SimError::ImageContent { path: path.to_owned(), what: what.to_owned() }
}

pub fn write_png_rgb(path: impl AsRef<Path>, img: &RgbImage) -> Result<(), SimError> {
    let path = path.as_ref();
    let buf: ImageBuffer<Rgb<u8>, &[u8]> = ImageBuffer::from_raw(img.width, img.height, img.data.as_slice())
        .ok_or_else(|| content_error(path, "pixel buffer does not match width x height x 3"))?;
    buf.save(path).map_err(|e| image_error(path, e))
}

/// Writes the raw u16 values; the depth scale is the caller's to record.
pub fn write_png_depth16(path: impl AsRef<Path>, depth: &DepthImage) -> Result<(), SimError> {
    let path = path.as_ref();
    let buf: ImageBuffer<Luma<u16>, Vec<u16>> = ImageBuffer::from_raw(depth.width, depth.height, depth.values())
        .ok_or_else(|| content_error(path, "depth buffer does not match width x height x 2"))?;
    buf.save(path).map_err(|e| image_error(path, e))
}

/// Reads any PNG as RGB8 (grey and alpha are converted).
pub fn read_png_rgb(path: impl AsRef<Path>) -> Result<RgbImage, SimError> {
    let path = path.as_ref();
    let img = image::open(path).map_err(|e| image_error(path, e))?.into_rgb8();
    let (width, height) = img.dimensions();
    let out = RgbImage { width, height, data: img.into_raw() };
    out.validate().map_err(|e| content_error(path, &e.to_string()))?;
    Ok(out)
}
