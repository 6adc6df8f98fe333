//! Pixel plumbing shared by the detector and the local shifts: images as OpenCV Mats, grey
//! conversion, a pixel's clamped neighbours.

use acr_estimator::io::{rgb_to_mat, ImageError};
use acr_protocol::RgbImage;
use opencv::core::Mat;

use crate::ChangeError;

/// An RGB image as an owned 8-bit 3-channel Mat (the estimator's conversion, channel order kept).
pub(crate) fn rgb_mat(image: &RgbImage) -> Result<Mat, ChangeError> {
    rgb_to_mat(image).map_err(|e| match e {
        ImageError::Convert(e) => ChangeError::OpenCv(e),
        other => ChangeError::BadImage { which: "image", detail: other.to_string() },
    })
}

/// An 8-bit RGB Mat in grey (OpenCV's weights).
pub(crate) fn grey(rgb: &Mat) -> Result<Mat, ChangeError> {
    let mut out = Mat::default();
    opencv::imgproc::cvt_color(rgb, &mut out, opencv::imgproc::COLOR_RGB2GRAY, 0)?;
    Ok(out)
}

/// The columns left and right of `(x, y)` and the rows above and below it, clamped to the image.
pub(crate) fn neighbours(x: usize, y: usize, w: usize, h: usize) -> [usize; 4] {
    [x.saturating_sub(1), (x + 1).min(w - 1), y.saturating_sub(1), (y + 1).min(h - 1)]
}
