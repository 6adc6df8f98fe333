//! Frames as PNG files, for every crate that keeps images (references, renders, report
//! pictures): RGB8 in and out, depth as 16-bit grey (raw units: the depth scale is not stored).
//! Behind the `png` feature, so that the wire protocol alone needs no image codec.
//!
//! Every image file read from a user goes through [`check_image_file`] first: a regular file of
//! at most [`MAX_IMAGE_FILE_BYTES`] whose header (PNG or JPEG) gives a size within
//! [`MAX_IMAGE_SIDE`], before a pixel is decoded.

use std::io::{BufRead, Seek};
use std::path::{Path, PathBuf};

/// The image codec's error, for callers that keep it ([`PngError::Image`]).
pub use image::ImageError;
use image::{DynamicImage, ImageBuffer, ImageReader, Limits, Luma, Rgb};

use crate::camera::{validate_size, MAX_IMAGE_SIDE};
use crate::{DepthImage, RgbImage, ValidationError};

/// Largest image file read, bytes: an 8192 x 8192 RGB8 PNG stored without compression is 192 MiB.
pub const MAX_IMAGE_FILE_BYTES: u64 = 256 << 20;
/// What the header check adds to a refusal's message: the pixels were never decoded.
pub const REFUSED_BEFORE_DECODING: &str = "refused from its header, before decoding";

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

/// Width and height of the image file at `path` from its header alone (PNG or JPEG), without
/// decoding it. Refused ([`PngError::Content`], its message ending in
/// [`REFUSED_BEFORE_DECODING`]) when `path` is not a regular file, is over
/// [`MAX_IMAGE_FILE_BYTES`], or its header's size is zero or over [`MAX_IMAGE_SIDE`] a side; a
/// missing file or an unknown format is an [`PngError::Image`].
pub fn check_image_file(path: impl AsRef<Path>) -> Result<(u32, u32), PngError> {
    let path = path.as_ref();
    check_file(path)?;
    let (width, height) = reader(path).and_then(|r| r.into_dimensions()).map_err(|e| image_error(path, e))?;
    validate_size(width, height).map_err(|e| refused(path, &e))?;
    Ok((width, height))
}

/// The image file at `path` decoded, after the checks of [`check_image_file`].
pub fn open_image(path: impl AsRef<Path>) -> Result<DynamicImage, PngError> {
    let path = path.as_ref();
    check_file(path)?;
    decode_checked(|| reader(path)).map_err(|e| match e {
        DecodeRefusal::Codec(e) => image_error(path, e),
        DecodeRefusal::Size(e) => refused(path, &e),
    })
}

/// Why an image was not decoded: its codec said no, or its header's size is out of bounds.
#[derive(Debug, thiserror::Error)]
pub enum DecodeRefusal {
    /// What the image codec said (an unknown format, a broken header, a decoding error).
    #[error("{0}")]
    Codec(#[from] ImageError),
    /// The header's size is zero or over [`MAX_IMAGE_SIDE`] a side: nothing was decoded.
    #[error("{0}: {REFUSED_BEFORE_DECODING}")]
    Size(ValidationError),
}

/// The image that `open` reads (a file, or bytes in memory such as a glTF's), decoded only once
/// its header's size passed, and with the decoder held to [`MAX_IMAGE_SIDE`] a side too (what it reads may have
/// changed since the header was read). `open` is called twice: for the header, then to decode.
pub fn decode_checked<R: BufRead + Seek>(
    open: impl Fn() -> Result<ImageReader<R>, ImageError>,
) -> Result<DynamicImage, DecodeRefusal> {
    let (width, height) = open()?.into_dimensions()?;
    validate_size(width, height).map_err(DecodeRefusal::Size)?;
    let mut reader = open()?;
    reader.limits(limits());
    Ok(reader.decode()?)
}

/// `path` is a regular file of at most [`MAX_IMAGE_FILE_BYTES`].
fn check_file(path: &Path) -> Result<(), PngError> {
    let meta = std::fs::metadata(path).map_err(|e| image_error(path, ImageError::IoError(e)))?;
    if !meta.is_file() {
        return Err(refused(path, &"not a regular file"));
    }
    if meta.len() > MAX_IMAGE_FILE_BYTES {
        return Err(refused(path, &format!("{} bytes, over the {MAX_IMAGE_FILE_BYTES} accepted", meta.len())));
    }
    Ok(())
}

fn refused(path: &Path, what: &dyn std::fmt::Display) -> PngError {
    content_error(path, &format!("{what}: {REFUSED_BEFORE_DECODING}"))
}

/// The decoder limits of every image read: [`MAX_IMAGE_SIDE`] a side.
fn limits() -> Limits {
    let mut limits = Limits::default();
    limits.max_image_width = Some(MAX_IMAGE_SIDE);
    limits.max_image_height = Some(MAX_IMAGE_SIDE);
    limits
}

fn reader(path: &Path) -> Result<ImageReader<std::io::BufReader<std::fs::File>>, ImageError> {
    Ok(ImageReader::open(path)?.with_guessed_format()?)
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
    let img = open_image(path)?.into_rgb8();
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

    /// A PNG whose header claims 30000 x 30000 (a tiny file: the header and a truncated IDAT)
    /// is refused from its header, before a pixel is decoded; so is a path that is no file.
    #[test]
    fn oversized_header_is_refused_before_decoding() {
        let dir = std::env::temp_dir().join(format!("acr-protocol-png-big-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let path = dir.join("big.png");
        std::fs::write(&path, acr_testdata::png_claiming(30_000, 30_000)).expect("write");
        let message = match read_rgb(&path) {
            Err(e @ PngError::Content { .. }) => e.to_string(),
            other => panic!("expected a refusal, got {other:?}"),
        };
        assert!(message.contains("30000x30000"), "{message}");
        assert!(message.contains(REFUSED_BEFORE_DECODING), "{message}");
        assert!(matches!(check_image_file(&path), Err(PngError::Content { .. })));
        let message = check_image_file(&dir).expect_err("a folder").to_string();
        assert!(message.contains("not a regular file"), "{message}");
        std::fs::remove_dir_all(&dir).expect("clean up");
    }
}
