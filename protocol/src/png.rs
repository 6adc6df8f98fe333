//! Frames as PNG files, for every crate that keeps images (references, renders, report
//! pictures): RGB8 in and out, depth as 16-bit grey (raw units: the depth scale is not stored).
//! Behind the `png` feature, so that the wire protocol alone needs no image codec.

use std::path::{Path, PathBuf};

/// The image codec's error, for callers that keep it ([`PngError::Image`]).
pub use image::ImageError;
use image::{ImageBuffer, Luma, Rgb};

use crate::{DepthImage, RgbImage};

/// Why an image file was not read or written.
#[derive(Debug, thiserror::Error)]
pub enum PngError {
    /// The file could not be opened, decoded, encoded or written.
    #[error("image {path}: {source}")]
    Image {
        /// The file.
        path: PathBuf,
        /// What the image codec said.
        source: image::ImageError,
    },
    /// The pixels do not make an image: a buffer that does not match its size, a size out of
    /// bounds.
    #[error("image {path}: {what}")]
    Content {
        /// The file.
        path: PathBuf,
        /// What is wrong with the pixels.
        what: String,
    },
}

fn image_error(path: &Path, source: image::ImageError) -> PngError {
    PngError::Image { path: path.to_owned(), source }
}

fn content_error(path: &Path, what: &str) -> PngError {
    PngError::Content { path: path.to_owned(), what: what.to_owned() }
}

/// Write an RGB8 image as PNG.
pub fn write_rgb(path: impl AsRef<Path>, img: &RgbImage) -> Result<(), PngError> {
    let path = path.as_ref();
    let buf: ImageBuffer<Rgb<u8>, &[u8]> = ImageBuffer::from_raw(img.width, img.height, img.data.as_slice())
        .ok_or_else(|| content_error(path, "pixel buffer does not match width x height x 3"))?;
    buf.save(path).map_err(|e| image_error(path, e))
}

/// Write a depth image as 16-bit grey PNG: the raw u16 values; the depth scale is the caller's
/// to record.
pub fn write_depth16(path: impl AsRef<Path>, depth: &DepthImage) -> Result<(), PngError> {
    let path = path.as_ref();
    let buf: ImageBuffer<Luma<u16>, Vec<u16>> = ImageBuffer::from_raw(depth.width, depth.height, depth.values())
        .ok_or_else(|| content_error(path, "depth buffer does not match width x height x 2"))?;
    buf.save(path).map_err(|e| image_error(path, e))
}

/// Read an image file as RGB8 (grey and alpha are converted), checked like a frame's image.
pub fn read_rgb(path: impl AsRef<Path>) -> Result<RgbImage, PngError> {
    let path = path.as_ref();
    let img = image::open(path).map_err(|e| image_error(path, e))?.into_rgb8();
    let (width, height) = img.dimensions();
    let out = RgbImage { width, height, data: img.into_raw() };
    out.validate().map_err(|e| content_error(path, &e.to_string()))?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// RGB and 16-bit depth come back as written; a missing file is an image error.
    #[test]
    fn round_trip() {
        let dir = std::env::temp_dir().join(format!("acr-protocol-png-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let rgb = RgbImage { width: 4, height: 3, data: (0..36).map(|v| v * 7).collect() };
        write_rgb(dir.join("rgb.png"), &rgb).expect("write rgb");
        assert_eq!(read_rgb(dir.join("rgb.png")).expect("read rgb"), rgb);
        let values: Vec<u16> = (0..12).map(|v| v * 5000).collect();
        write_depth16(dir.join("depth.png"), &DepthImage::from_values(4, 3, 5000.0, &values)).expect("write depth");
        let back = image::open(dir.join("depth.png")).expect("open depth").into_luma16().into_raw();
        assert_eq!(back, values);
        let short = RgbImage { width: 4, height: 3, data: vec![0; 5] };
        assert!(matches!(write_rgb(dir.join("short.png"), &short), Err(PngError::Content { .. })));
        assert!(matches!(read_rgb(dir.join("missing.png")), Err(PngError::Image { .. })));
        std::fs::remove_dir_all(&dir).expect("clean up");
    }
}
