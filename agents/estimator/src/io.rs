//! Image files to wire images through OpenCV's imgcodecs (PNG, JPEG, ...): colour as RGB8
//! (OpenCV's BGR swapped), depth as 16-bit values unchanged; plus resizing for tests and benches.
//! A file is decoded only once its header passed [`acr_protocol::png::check_image_file`]: a
//! regular PNG or JPEG file of bounded size, at most `MAX_IMAGE_SIDE` pixels a side.

use std::path::{Path, PathBuf};

use acr_protocol::{DepthImage, RgbImage};
use opencv::core::{Mat, Size, CV_16UC1, CV_8UC3};
use opencv::imgcodecs::{imread, IMREAD_COLOR, IMREAD_UNCHANGED};
use opencv::imgproc::{cvt_color, resize, COLOR_BGR2RGB, INTER_LINEAR, INTER_NEAREST};
use opencv::prelude::*;
use thiserror::Error;

/// Why an image file could not be read, or an image converted, through OpenCV (the estimator's
/// own image I/O, used by `acr estimate` and the tests; not the ROS 2 image messages of acr-ros2).
#[derive(Debug, Error)]
pub enum ImageError {
    /// OpenCV failed on the file.
    #[error("{path}: {source}")]
    OpenCv {
        /// The file.
        path: PathBuf,
        /// OpenCV's error.
        source: opencv::Error,
    },
    /// The file was refused before decoding: missing, not a regular file, too large, not PNG or
    /// JPEG, or its header's size is out of bounds.
    #[error("{0}")]
    Header(#[from] acr_protocol::png::PngError),
    /// The file is missing, unreadable, or not an image OpenCV decodes.
    #[error("{path}: cannot be read or decoded")]
    Unreadable {
        /// The file.
        path: PathBuf,
    },
    /// The image decoded but is not of the kind asked for (e.g. depth that is not 16-bit).
    #[error("{path}: {what}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What it is instead.
        what: String,
    },
    /// Converting or resizing an image in memory failed (or the image was malformed).
    #[error("image operation failed: {0}")]
    Convert(#[from] opencv::Error),
}

fn cv(path: &Path) -> impl Fn(opencv::Error) -> ImageError + '_ {
    move |source| ImageError::OpenCv { path: path.to_path_buf(), source }
}

fn read(path: &Path, flags: i32) -> Result<Mat, ImageError> {
    acr_protocol::png::check_image_file(path)?;
    let mat = imread(path, flags).map_err(cv(path))?;
    if mat.empty() {
        return Err(ImageError::Unreadable { path: path.to_path_buf() });
    }
    Ok(mat)
}

/// Loads a colour image (PNG or JPEG; grey images are expanded) as RGB8.
pub fn load_rgb(path: &Path) -> Result<RgbImage, ImageError> {
    let bgr = read(path, IMREAD_COLOR)?;
    mat_to_rgb(&bgr, true)
}

/// Loads a single-channel 16-bit depth image; `scale` is units per metre (5000 for TUM).
pub fn load_depth(path: &Path, scale: f64) -> Result<DepthImage, ImageError> {
    let mat = read(path, IMREAD_UNCHANGED)?;
    if mat.typ() != CV_16UC1 {
        return Err(ImageError::Format {
            path: path.to_path_buf(),
            what: "depth must be a 16-bit single-channel image".into(),
        });
    }
    let mat = if mat.is_continuous() { mat } else { mat.try_clone()? };
    let values = mat.data_typed::<u16>()?;
    Ok(DepthImage::from_values(mat.cols() as u32, mat.rows() as u32, scale, values))
}

/// An 8-bit 3-channel Mat (BGR when `bgr`, else RGB) as an RgbImage.
fn mat_to_rgb(mat: &Mat, bgr: bool) -> Result<RgbImage, ImageError> {
    if mat.typ() != CV_8UC3 {
        return Err(opencv::Error::new(opencv::core::StsBadArg, "expected an 8-bit 3-channel image").into());
    }
    let mut rgb = Mat::default();
    if bgr {
        cvt_color(mat, &mut rgb, COLOR_BGR2RGB, 0)?;
    } else {
        rgb = mat.try_clone()?;
    }
    let rgb = if rgb.is_continuous() { rgb } else { rgb.try_clone()? };
    Ok(RgbImage { width: rgb.cols() as u32, height: rgb.rows() as u32, data: rgb.data_bytes()?.to_vec() })
}

/// An RGB image as an owned 8-bit 3-channel Mat (channel order kept).
pub fn rgb_to_mat(image: &RgbImage) -> Result<Mat, ImageError> {
    image.validate().map_err(|e| opencv::Error::new(opencv::core::StsBadArg, e.to_string()))?;
    let flat = Mat::new_rows_cols_with_data(image.height as i32, (image.width * 3) as i32, &image.data)?;
    Ok(flat.reshape(3, image.height as i32)?.try_clone()?)
}

/// Resizes an RGB image (bilinear).
pub fn resize_rgb(image: &RgbImage, width: u32, height: u32) -> Result<RgbImage, ImageError> {
    let src = rgb_to_mat(image)?;
    let mut dst = Mat::default();
    resize(&src, &mut dst, Size::new(width as i32, height as i32), 0.0, 0.0, INTER_LINEAR)?;
    mat_to_rgb(&dst, false)
}

/// Resizes a depth image with nearest neighbour (interpolating would invent depths across edges).
pub fn resize_depth(depth: &DepthImage, width: u32, height: u32) -> Result<DepthImage, ImageError> {
    depth.validate().map_err(|e| opencv::Error::new(opencv::core::StsBadArg, e.to_string()))?;
    let values = depth.values();
    let src = Mat::new_rows_cols_with_data(depth.height as i32, depth.width as i32, &values)?;
    let mut dst = Mat::default();
    resize(&src, &mut dst, Size::new(width as i32, height as i32), 0.0, 0.0, INTER_NEAREST)?;
    Ok(DepthImage::from_values(width, height, depth.scale, dst.data_typed::<u16>()?))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A PNG whose header claims 30000 x 30000 is refused from the header, before OpenCV
    /// decodes (and allocates) anything; a folder is not an image file.
    #[test]
    fn oversized_header_is_refused_before_decoding() {
        let dir = std::env::temp_dir().join(format!("acr-estimator-io-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let path = dir.join("big.png");
        std::fs::write(&path, acr_testdata::png_claiming(30_000, 30_000)).expect("write");
        for result in [load_rgb(&path).map(|_| ()), load_depth(&path, 5000.0).map(|_| ())] {
            let err = result.expect_err("refused");
            assert!(matches!(err, ImageError::Header(_)), "{err:?}");
            let message = err.to_string();
            assert!(message.contains("30000x30000") && message.contains("before decoding"), "{message}");
        }
        assert!(matches!(load_rgb(&dir), Err(ImageError::Header(_))));
        std::fs::remove_dir_all(&dir).expect("clean up");
    }
}
