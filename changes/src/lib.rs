//! Fine-grained change detection, the step people relocalize for: what differs between a
//! reference photograph and a frame taken again from the same pose.
//!
//! [`detect()`] aligns the frame to the reference (pyramidal Lucas-Kanade from the reference's
//! corners, a RANSAC homography; a frame whose average feature displacement is over a bound is
//! refused, never compared), removes the illumination change (a per-channel gain and offset that
//! vary smoothly over the image, fitted robustly, [`photometric`]), scores every pixel by its
//! residual in units of the image noise with a sub-pixel misregistration forgiven, and keeps the
//! connected regions that pass the threshold rule ([`ThresholdRule`]). [`baseline`] holds the two
//! comparisons of `acr bench changes`; [`metrics`] the pixel scores against a truth mask;
//! [`output`] the files (mask.png, changes.png, changes.json).
//!
//! Images are [`acr_protocol::RgbImage`]s; pixel `(x, y)` is column `x`, row `y`, origin top
//! left. Homographies map reference pixels to image pixels, row-major.

pub mod align;
pub mod baseline;
pub mod detect;
pub mod displacement;
pub mod metrics;
pub mod output;
pub mod photometric;
mod pixels;

pub use align::Alignment;
pub use detect::{detect, detect_with, ChangeConfig, Changes, Region, ThresholdRule};
pub use metrics::PixelScores;

use std::path::PathBuf;

use thiserror::Error;

/// Why two images were not compared, or the result not written.
#[derive(Debug, Error)]
pub enum ChangeError {
    /// The two images are not of one size.
    #[error(
        "the image is {image:?} (width, height) but the reference is {reference:?}: change detection compares one view"
    )]
    SizeMismatch {
        /// The reference's width and height, px.
        reference: (u32, u32),
        /// The frame's width and height, px.
        image: (u32, u32),
    },
    /// An input image (or its comparison mask) is malformed.
    #[error("{which} image: {detail}")]
    BadImage {
        /// Which input: "reference" or "frame" ("image" where either).
        which: &'static str,
        /// What is wrong with it.
        detail: String,
    },
    /// The frame is too far off the reference's view to be compared.
    #[error(
        "the image is not aligned with the reference: average feature displacement {afd_px:.2} px is over the bound of \
         {bound_px} px (relocalize first, or raise --max-afd-px)"
    )]
    Unaligned {
        /// The frame's average feature displacement against the reference, px.
        afd_px: f64,
        /// The bound it is over ([`ChangeConfig::max_afd_px`]), px.
        bound_px: f64,
    },
    /// Too few of the reference's corners were followed into the frame.
    #[error("only {found} corners of the reference could be followed into the image (at least {needed} needed): is it the same view?")]
    TooFewTracks {
        /// Corners followed.
        found: usize,
        /// Corners needed ([`align::MIN_TRACKS`]).
        needed: usize,
    },
    /// No homography could be fitted between the images.
    #[error("no homography relates the images: {0}")]
    NoHomography(String),
    /// A result file ([`output::write`]) could not be written or encoded.
    #[error("output {}: {detail}", path.display())]
    Output {
        /// The file (or folder) being written.
        path: PathBuf,
        /// Why it failed.
        detail: String,
    },
    /// OpenCV failed.
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}
