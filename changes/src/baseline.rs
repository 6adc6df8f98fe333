//! The two comparisons `acr bench changes` runs beside the detector on the same images:
//! [`homography`], no relocalization (the moved-away frame put onto the reference by a RANSAC
//! homography of SIFT matches, then the same detector), and [`absdiff`], the relocalized frame
//! against the reference by plain absolute grey difference and a fixed threshold.

use acr_protocol::RgbImage;
use opencv::core::{no_array, DMatch, KeyPoint, Mat, Point2f, Vector};
use opencv::features2d::{BFMatcher, SIFT};
use opencv::prelude::*;

use crate::align::warp;
use crate::detect::{comparable, detect_with, ChangeConfig, Changes};
use crate::pixels::{grey, rgb_mat};
use crate::ChangeError;

/// Grey-level difference over which [`absdiff`] flags a pixel.
pub const ABSDIFF_LEVELS: u8 = 30;
/// Lowe's ratio and the RANSAC distance (px) of the homography baseline.
const RATIO: f32 = 0.75;
const RANSAC_PX: f64 = 3.0;
const MIN_MATCHES: usize = 12;

/// `image` (taken anywhere near the reference) put onto the reference's pixels by a homography
/// of SIFT matches, then [`detect_with`] over the pixels it covers, with no bound on the
/// displacement it started from.
pub fn homography(reference: &RgbImage, image: &RgbImage, config: &ChangeConfig) -> Result<Changes, ChangeError> {
    let (ref_mat, img_mat) = (rgb_mat(reference)?, rgb_mat(image)?);
    let (ref_grey, img_grey) = (grey(&ref_mat)?, grey(&img_mat)?);
    let mut sift = SIFT::create(0, 3, 0.04, 10.0, 1.6)?;
    let (mut kr, mut ki) = (Vector::<KeyPoint>::new(), Vector::<KeyPoint>::new());
    let (mut dr, mut di) = (Mat::default(), Mat::default());
    sift.detect_and_compute(&ref_grey, &no_array(), &mut kr, &mut dr, false)?;
    sift.detect_and_compute(&img_grey, &no_array(), &mut ki, &mut di, false)?;
    if kr.len() < MIN_MATCHES || ki.len() < MIN_MATCHES {
        return Err(ChangeError::NoHomography(format!("{} and {} SIFT features", kr.len(), ki.len())));
    }
    let matcher = BFMatcher::create(opencv::core::NORM_L2, false)?;
    let mut knn = Vector::<Vector<DMatch>>::new();
    matcher.knn_train_match(&dr, &di, &mut knn, 2, &no_array(), false)?;
    let (mut from, mut to) = (Vector::<Point2f>::new(), Vector::<Point2f>::new());
    for pair in &knn {
        if pair.len() == 2 {
            let (best, second) = (pair.get(0)?, pair.get(1)?);
            if best.distance < RATIO * second.distance {
                from.push(kr.get(best.query_idx as usize)?.pt());
                to.push(ki.get(best.train_idx as usize)?.pt());
            }
        }
    }
    if from.len() < MIN_MATCHES {
        return Err(ChangeError::NoHomography(format!("{} matches pass the ratio test", from.len())));
    }
    let mut mask = Mat::default();
    let h =
        opencv::calib3d::find_homography_ext(&from, &to, opencv::calib3d::RANSAC, RANSAC_PX, &mut mask, 2000, 0.995)?;
    if h.rows() != 3 || h.cols() != 3 {
        return Err(ChangeError::NoHomography(format!("RANSAC found none over {} matches", from.len())));
    }
    let mut hm = [0.0; 9];
    for (i, v) in hm.iter_mut().enumerate() {
        *v = *h.at_2d::<f64>((i / 3) as i32, (i % 3) as i32)?;
    }
    let (warped, inside) = warp(&img_mat, &hm, reference.width, reference.height)?;
    let warped = RgbImage { width: reference.width, height: reference.height, data: warped.data_bytes()?.to_vec() };
    let unbounded = ChangeConfig { max_afd_px: f64::INFINITY, ..config.clone() };
    detect_with(reference, &warped, Some(&inside), &unbounded)
}

/// Pixels whose grey levels differ by more than [`ABSDIFF_LEVELS`]: no alignment, no
/// relighting, no regions.
pub fn absdiff(reference: &RgbImage, image: &RgbImage) -> Result<Vec<bool>, ChangeError> {
    comparable(reference, image)?;
    let (a, b) = (grey(&rgb_mat(reference)?)?, grey(&rgb_mat(image)?)?);
    Ok(a.data_bytes()?.iter().zip(b.data_bytes()?).map(|(x, y)| x.abs_diff(*y) > ABSDIFF_LEVELS).collect())
}
