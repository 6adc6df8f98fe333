//! The settings of pyramidal Lucas-Kanade tracking and of the Shi-Tomasi corners it follows, one
//! set for every tracker of the workspace: the guided path (`guided`) and acr-changes'
//! alignment of a frame to its reference.

use opencv::core::{TermCriteria, TermCriteria_COUNT, TermCriteria_EPS};

/// Lucas-Kanade iterations per pyramid level.
pub const ITERATIONS: i32 = 30;
/// The step (pixels) below which Lucas-Kanade stops iterating a level.
pub const EPSILON: f64 = 0.01;
/// Tracks whose spatial gradient matrix is this weak (per pixel, OpenCV's normalisation) are
/// refused by OpenCV: flat patches.
pub const MIN_EIGENVALUE: f64 = 1e-4;
/// Block size of the corner response (OpenCV's default).
pub const CORNER_BLOCK: i32 = 3;
/// Harris' k, unused by the Shi-Tomasi response (OpenCV's default).
pub const HARRIS_K: f64 = 0.04;

/// The termination criteria of [`ITERATIONS`] and [`EPSILON`], as OpenCV takes them.
pub fn criteria() -> opencv::Result<TermCriteria> {
    TermCriteria::new(TermCriteria_COUNT + TermCriteria_EPS, ITERATIONS, EPSILON)
}
