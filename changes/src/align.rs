//! Residual alignment of a frame to the reference: the reference's corners followed into the
//! frame by pyramidal Lucas-Kanade (forward, then back to where they started), a RANSAC
//! homography over the survivors, and the frame resampled onto the reference's pixels.

use acr_estimator::lucas_kanade as lk;
use opencv::core::{Mat, Point2f, Scalar, Size, Vector, CV_64F};
use opencv::prelude::*;
use serde::Serialize;

use crate::ChangeError;

/// Fewest corners that must follow into the frame for it to count as the same view.
pub const MIN_TRACKS: usize = 30;
/// Shi-Tomasi corners of the reference: at most this many, of at least this quality (of the
/// strongest), this far apart, px.
const CORNERS: i32 = 2000;
const CORNER_QUALITY: f64 = 0.005;
const CORNER_SPACING_PX: f64 = 6.0;
/// Lucas-Kanade window, px, and pyramid levels (the rest of its settings: [`lk`]).
const WINDOW_PX: i32 = 21;
const LEVELS: i32 = 3;
/// A corner tracked forward and back must land this close to where it started, px.
const FORWARD_BACKWARD_PX: f64 = 0.3;
/// RANSAC inlier distance of the homography, px.
const RANSAC_PX: f64 = 1.0;
const RANSAC_ITERATIONS: i32 = 2000;
const RANSAC_CONFIDENCE: f64 = 0.995;

/// How the frame was put onto the reference's pixels.
#[derive(Clone, Debug, Serialize)]
pub struct Alignment {
    /// Reference pixels to frame pixels, row-major.
    pub homography: [f64; 9],
    /// Mean displacement of the inlier corners before alignment (the frame's AFD against the
    /// reference), px.
    pub afd_px: f64,
    /// Mean distance of the inlier corners from where the homography puts them, px.
    pub residual_px: f64,
    /// Corners followed forward and back.
    pub tracks: usize,
    /// The homography's inliers among them.
    pub inliers: usize,
}

/// Follows the corners of grey `reference` into grey `image` (8-bit, same size) and fits the
/// homography between them.
pub fn track(reference: &Mat, image: &Mat) -> Result<Alignment, ChangeError> {
    let mut corners = Vector::<Point2f>::new();
    opencv::imgproc::good_features_to_track(
        reference,
        &mut corners,
        CORNERS,
        CORNER_QUALITY,
        CORNER_SPACING_PX,
        &opencv::core::no_array(),
        lk::CORNER_BLOCK,
        false,
        lk::HARRIS_K,
    )?;
    let forward = lucas_kanade(reference, image, &corners)?;
    let ahead: Vector<Point2f> = forward.iter().map(|(p, _)| *p).collect();
    let back = lucas_kanade(image, reference, &ahead)?;
    let mut from = Vector::<Point2f>::new();
    let mut to = Vector::<Point2f>::new();
    for ((start, (end, ok)), (again, ok_back)) in corners.iter().zip(&forward).zip(&back) {
        let drift = ((again.x - start.x) as f64).hypot((again.y - start.y) as f64);
        if *ok && *ok_back && drift <= FORWARD_BACKWARD_PX {
            from.push(start);
            to.push(*end);
        }
    }
    if from.len() < MIN_TRACKS {
        return Err(ChangeError::TooFewTracks { found: from.len(), needed: MIN_TRACKS });
    }
    let mut mask = Mat::default();
    let h = opencv::calib3d::find_homography_ext(
        &from,
        &to,
        opencv::calib3d::RANSAC,
        RANSAC_PX,
        &mut mask,
        RANSAC_ITERATIONS,
        RANSAC_CONFIDENCE,
    )?;
    if h.rows() != 3 || h.cols() != 3 || h.typ() != CV_64F {
        return Err(ChangeError::NoHomography(format!("RANSAC found none over {} corners", from.len())));
    }
    let mut homography = [0.0; 9];
    for (i, v) in homography.iter_mut().enumerate() {
        *v = *h.at_2d::<f64>((i / 3) as i32, (i % 3) as i32)?;
    }
    let inlier: Vec<bool> =
        (0..from.len()).map(|i| mask.at::<u8>(i as i32).map(|m| *m != 0)).collect::<Result<_, _>>()?;
    let (mut moved, mut residual, mut inliers) = (0.0, 0.0, 0);
    for ((a, b), _) in from.iter().zip(&to).zip(&inlier).filter(|(_, i)| **i) {
        moved += ((b.x - a.x) as f64).hypot((b.y - a.y) as f64);
        let (x, y) = apply(&homography, a.x as f64, a.y as f64);
        residual += (x - b.x as f64).hypot(y - b.y as f64);
        inliers += 1;
    }
    if inliers < MIN_TRACKS {
        return Err(ChangeError::TooFewTracks { found: inliers, needed: MIN_TRACKS });
    }
    Ok(Alignment {
        homography,
        afd_px: moved / inliers as f64,
        residual_px: residual / inliers as f64,
        tracks: from.len(),
        inliers,
    })
}

/// `h` applied to pixel `(x, y)`.
pub fn apply(h: &[f64; 9], x: f64, y: f64) -> (f64, f64) {
    let w = h[6] * x + h[7] * y + h[8];
    ((h[0] * x + h[1] * y + h[2]) / w, (h[3] * x + h[4] * y + h[5]) / w)
}

/// `image` resampled onto the reference's pixels through `h` (reference to image), bilinear;
/// and per pixel whether the whole interpolation footprint lay inside the image.
pub fn warp(image: &Mat, h: &[f64; 9], width: u32, height: u32) -> Result<(Mat, Vec<bool>), ChangeError> {
    let m = Mat::new_rows_cols_with_data(3, 3, h)?.try_clone()?;
    let size = Size::new(width as i32, height as i32);
    let flags = opencv::imgproc::INTER_LINEAR | opencv::imgproc::WARP_INVERSE_MAP;
    let mut out = Mat::default();
    let border = opencv::core::BORDER_REPLICATE;
    opencv::imgproc::warp_perspective(image, &mut out, &m, size, flags, border, Scalar::default())?;
    // Where the footprint left the image: a one-texel frame of zeros inside a map of ones.
    let ones = Mat::new_rows_cols_with_default(image.rows(), image.cols(), opencv::core::CV_8UC1, Scalar::all(255.0))?;
    let mut inside = Mat::default();
    let constant = opencv::core::BORDER_CONSTANT;
    opencv::imgproc::warp_perspective(&ones, &mut inside, &m, size, flags, constant, Scalar::all(0.0))?;
    let valid = inside.data_bytes()?.iter().map(|&v| v == 255).collect();
    Ok((out, valid))
}

/// Lucas-Kanade from `from` to `to` for `points`: where each went and whether it was found.
fn lucas_kanade(from: &Mat, to: &Mat, points: &Vector<Point2f>) -> Result<Vec<(Point2f, bool)>, ChangeError> {
    if points.is_empty() {
        return Ok(Vec::new());
    }
    let mut next = Vector::<Point2f>::new();
    let mut status = Vector::<u8>::new();
    let mut err = Vector::<f32>::new();
    let criteria = lk::criteria()?;
    opencv::video::calc_optical_flow_pyr_lk(
        from,
        to,
        points,
        &mut next,
        &mut status,
        &mut err,
        Size::new(WINDOW_PX, WINDOW_PX),
        LEVELS,
        criteria,
        0,
        lk::MIN_EIGENVALUE,
    )?;
    Ok(next.iter().zip(status.iter()).map(|(p, s)| (p, s != 0)).collect())
}
