//! Fine-grained change detection, the step people relocalize for: what differs between a
//! reference photograph and a frame taken again from the same pose.
//!
//! [`detect`] aligns the frame to the reference (pyramidal Lucas-Kanade from the reference's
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

pub use align::Alignment;
pub use detect::{detect, detect_with, ChangeConfig, Changes, Region, ThresholdRule};
pub use metrics::PixelScores;

use thiserror::Error;

/// Why two images were not compared.
#[derive(Debug, Error)]
pub enum ChangeError {
    #[error(
        "the image is {image:?} (width, height) but the reference is {reference:?}: change detection compares one view"
    )]
    SizeMismatch { reference: (u32, u32), image: (u32, u32) },
    #[error("{which} image: {detail}")]
    BadImage { which: &'static str, detail: String },
    #[error(
        "the image is not aligned with the reference: average feature displacement {afd_px:.2} px is over the bound of \
         {bound_px} px (relocalize first, or raise --max-afd-px)"
    )]
    Unaligned { afd_px: f64, bound_px: f64 },
    #[error("only {found} corners of the reference could be followed into the image (at least {needed} needed): is it the same view?")]
    TooFewTracks { found: usize, needed: usize },
    #[error("no homography relates the images: {0}")]
    NoHomography(String),
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}
