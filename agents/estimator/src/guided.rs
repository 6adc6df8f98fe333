//! Guided matching: for a frame that comes with a predicted pose, the reference's corners are
//! placed where that pose and the frame's depth put them, then tracked there from the reference
//! image (pyramidal Lucas-Kanade). A track is kept only when tracking it back lands on its
//! corner, its patch correlates with the corner's, and it ended within the search window around
//! its predicted position ([`GuidedConfig`]). The correspondences then go to the same solvers
//! and checks as the full path's; the caller falls back to the full path when they fail.
//!
//! Why tracking and not descriptors: near the reference the two views differ by a few pixels, so
//! the reference's own corner positions, followed to sub-pixel precision, are the correspondences;
//! nothing has to be detected in the frame.

use acr_protocol::{DepthImage, Frame, Intrinsics};
use nalgebra::{Isometry3, Point3};
use opencv::core::{Mat, Point2f, Size, Vector, BORDER_CONSTANT};
use opencv::imgproc::good_features_to_track;
use opencv::prelude::*;
use opencv::video::{build_optical_flow_pyramid, calc_optical_flow_pyr_lk, OPTFLOW_USE_INITIAL_FLOW};

use crate::config::GuidedConfig;
use crate::depth::{self, DepthSampling};
use crate::geometry;
use crate::lucas_kanade as lk;

/// Placing a corner: fixed-point iterations of "move the guess by the reprojection residual",
/// and the residual (pixels) that counts as placed. Near the identity the residual map is close
/// to a translation, so this converges in a few steps; a guess that keeps jumping (a depth edge)
/// is left out.
const PLACE_ITERATIONS: usize = 10;
const PLACE_TOLERANCE_PX: f64 = 0.05;
/// Grid step of the depth samples whose median starts the placement, pixels.
const DEPTH_GUESS_STEP: u32 = 8;
/// Depth samples of the depth-edge check, every this many pixels across the window.
const EDGE_STEP: usize = 2;

/// The reference's side of guided matching: its corners and image pyramid, computed once.
pub struct Guide {
    /// Corners to track, reference pixels.
    pub corners: Vec<[f64; 2]>,
    /// Their undistorted normalised coordinates in the reference camera.
    rays: Vec<[f64; 2]>,
    gray: Vec<u8>,
    width: u32,
    pyramid: Vector<Mat>,
    window: i32,
    levels: i32,
}

impl std::fmt::Debug for Guide {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Guide").field("corners", &self.corners.len()).field("levels", &self.levels).finish()
    }
}

/// The grey image as tracked: smoothed by `sigma` pixels (none for 0), so that the few tenths
/// of a pixel of aliasing at sharp edges do not pull the tracks.
fn smoothed(gray: &[u8], width: u32, height: u32, sigma: f64) -> opencv::Result<Mat> {
    let m = Mat::new_rows_cols_with_data(height as i32, width as i32, gray)?.try_clone()?;
    if sigma <= 0.0 {
        return Ok(m);
    }
    let mut out = Mat::default();
    opencv::imgproc::gaussian_blur(&m, &mut out, Size::new(0, 0), sigma, sigma, opencv::core::BORDER_REFLECT_101)?;
    Ok(out)
}

/// Whether the frame's depth within `r` pixels of `p` spans a depth edge: its valid readings
/// differ by more than `ratio` of the nearest, or fewer than a quarter are valid. Such a window
/// holds two surfaces that move differently, and Lucas-Kanade follows neither exactly.
fn straddles_edge(depth: &DepthImage, p: [f64; 2], r: i64, sampling: &DepthSampling) -> bool {
    let (cx, cy) = (p[0].round() as i64, p[1].round() as i64);
    let (mut lo, mut hi, mut valid, mut all) = (f64::INFINITY, 0.0f64, 0u32, 0u32);
    for y in (cy - r..=cy + r).step_by(EDGE_STEP) {
        for x in (cx - r..=cx + r).step_by(EDGE_STEP) {
            all += 1;
            if x < 0 || y < 0 || x >= i64::from(depth.width) || y >= i64::from(depth.height) {
                continue;
            }
            if let Some(d) = depth.metres(x as u32, y as u32).map(|d| d * sampling.correction) {
                if d >= sampling.min_m && d <= sampling.max_m {
                    lo = lo.min(d);
                    hi = hi.max(d);
                    valid += 1;
                }
            }
        }
    }
    4 * valid < all || hi - lo > sampling.edge_ratio * lo
}

fn pyramid(gray: &Mat, window: i32, levels: i32) -> opencv::Result<Vector<Mat>> {
    let mut out = Vector::<Mat>::new();
    build_optical_flow_pyramid(
        gray,
        &mut out,
        Size::new(window, window),
        levels,
        true,
        opencv::core::BORDER_REFLECT_101,
        BORDER_CONSTANT,
        true,
    )?;
    Ok(out)
}

impl Guide {
    /// Corners (strongest first, spaced) and the Lucas-Kanade pyramid of the reference image.
    pub fn build(
        gray: Vec<u8>,
        width: u32,
        height: u32,
        k: &Intrinsics,
        config: &GuidedConfig,
    ) -> opencv::Result<Guide> {
        let mat = smoothed(&gray, width, height, config.smoothing_px)?;
        let mut found = Vector::<Point2f>::new();
        good_features_to_track(
            &mat,
            &mut found,
            config.corners.min(i32::MAX as usize) as i32,
            config.corner_quality,
            config.corner_spacing_px,
            &opencv::core::no_array(),
            lk::CORNER_BLOCK,
            false,
            lk::HARRIS_K,
        )?;
        let corners: Vec<[f64; 2]> = found.iter().map(|p| [p.x as f64, p.y as f64]).collect();
        let rays = geometry::normalise(&corners, k)?;
        let window = config.window_px as i32;
        let levels = config.levels as i32;
        let pyramid = pyramid(&mat, window, levels)?;
        Ok(Guide { corners, rays, gray, width, pyramid, window, levels })
    }
}

/// Guided correspondences: current and reference pixels, index-aligned.
#[derive(Clone, Debug, Default)]
pub struct Tracks {
    /// Where each track ended in the frame, pixels.
    pub current: Vec<[f64; 2]>,
    /// The reference corner it started from, pixels.
    pub reference: Vec<[f64; 2]>,
    /// Corners the prediction placed inside the frame (the candidates before any check).
    pub placed: usize,
}

/// The frame's side of guided matching: the frame, its grey image and its depth.
#[derive(Clone, Copy, Debug)]
pub struct Current<'a> {
    /// The frame (its camera and image size).
    pub frame: &'a Frame,
    /// Its image in grey, row-major (as the estimator greys every image).
    pub gray: &'a [u8],
    /// Its depth.
    pub depth: &'a DepthImage,
}

/// Places the reference's corners in the frame through the predicted `ref_from_cur` (the
/// reference camera is `reference_k`) and tracks them (see the module docs).
pub fn track(
    guide: &Guide,
    current: &Current<'_>,
    ref_from_cur: &Isometry3<f64>,
    reference_k: &Intrinsics,
    config: &GuidedConfig,
    sampling: &DepthSampling,
) -> opencv::Result<Tracks> {
    let Current { frame, gray, depth } = *current;
    let margin = f64::from(config.ncc_patch_px / 2 + 1);
    let inside = |p: &[f64; 2], w: u32, h: u32| {
        p[0] >= margin && p[1] >= margin && p[0] < f64::from(w) - 1.0 - margin && p[1] < f64::from(h) - 1.0 - margin
    };
    let placed = place(guide, frame, depth, ref_from_cur, reference_k, sampling)?;
    let (index, predicted): (Vec<usize>, Vec<[f64; 2]>) = placed
        .into_iter()
        .enumerate()
        .filter_map(|(i, p)| p.filter(|p| inside(p, frame.rgb.width, frame.rgb.height)).map(|p| (i, p)))
        .unzip();
    let mut tracks = Tracks { placed: index.len(), ..Tracks::default() };
    if index.is_empty() {
        return Ok(tracks);
    }
    let current_mat = smoothed(gray, frame.rgb.width, frame.rgb.height, config.smoothing_px)?;
    let current_pyramid = pyramid(&current_mat, guide.window, guide.levels)?;
    let to_points = |v: &mut dyn Iterator<Item = [f64; 2]>| {
        v.map(|p| Point2f::new(p[0] as f32, p[1] as f32)).collect::<Vector<Point2f>>()
    };
    let corners = to_points(&mut index.iter().map(|&i| guide.corners[i]));
    let mut forward = to_points(&mut predicted.iter().copied());
    let (status, _) = lucas_kanade(&guide.pyramid, &current_pyramid, &corners, &mut forward, guide)?;
    // Back from where each track ended, started as far off as the forward pass was.
    let mut backward = to_points(&mut index.iter().zip(&predicted).zip(forward.iter()).map(|((&i, p), f)| {
        let c = guide.corners[i];
        [f64::from(f.x) - (p[0] - c[0]), f64::from(f.y) - (p[1] - c[1])]
    }));
    let (back_status, _) = lucas_kanade(&current_pyramid, &guide.pyramid, &forward, &mut backward, guide)?;
    let patch = (config.ncc_patch_px / 2) as i32;
    for (k, &i) in index.iter().enumerate() {
        let (Some(&ok), Some(&back_ok), Ok(f), Ok(b)) =
            (status.get(k), back_status.get(k), forward.get(k), backward.get(k))
        else {
            continue;
        };
        let corner = guide.corners[i];
        let tracked = [f64::from(f.x), f64::from(f.y)];
        let fb = (f64::from(b.x) - corner[0]).hypot(f64::from(b.y) - corner[1]);
        let shift = (tracked[0] - predicted[k][0]).hypot(tracked[1] - predicted[k][1]);
        if !(ok && back_ok && tracked.iter().all(|v| v.is_finite()))
            || fb > config.max_forward_backward_px
            || shift > config.window_radius_px
            || !inside(&tracked, frame.rgb.width, frame.rgb.height)
        {
            continue;
        }
        if straddles_edge(depth, tracked, i64::from(guide.window / 2), sampling) {
            continue;
        }
        let ncc = zncc(&guide.gray, guide.width, corner, gray, frame.rgb.width, tracked, patch);
        if ncc.is_some_and(|c| c >= config.min_ncc) {
            tracks.current.push(tracked);
            tracks.reference.push(corner);
        }
    }
    Ok(tracks)
}

/// One Lucas-Kanade pass from `from` (points `pts`) to `to`, starting at `next`; per point
/// whether OpenCV found it, and its error.
fn lucas_kanade(
    from: &Vector<Mat>,
    to: &Vector<Mat>,
    pts: &Vector<Point2f>,
    next: &mut Vector<Point2f>,
    guide: &Guide,
) -> opencv::Result<(Vec<bool>, Vector<f32>)> {
    let mut status = Vector::<u8>::new();
    let mut err = Vector::<f32>::new();
    let criteria = lk::criteria()?;
    calc_optical_flow_pyr_lk(
        from,
        to,
        pts,
        next,
        &mut status,
        &mut err,
        Size::new(guide.window, guide.window),
        guide.levels,
        criteria,
        OPTFLOW_USE_INITIAL_FLOW,
        lk::MIN_EIGENVALUE,
    )?;
    Ok((status.iter().map(|s| s != 0).collect(), err))
}

/// Where the reference's corners should appear in the frame if its pose is `ref_from_cur`: for
/// each corner, the frame pixel `c` whose depth, moved into the reference camera, projects onto
/// the corner. Found by fixed-point iteration from the point at the frame's median depth on the
/// corner's ray; `None` where the depth is missing or the iteration does not settle.
fn place(
    guide: &Guide,
    frame: &Frame,
    depth: &DepthImage,
    ref_from_cur: &Isometry3<f64>,
    reference_k: &Intrinsics,
    sampling: &DepthSampling,
) -> opencv::Result<Vec<Option<[f64; 2]>>> {
    let n = guide.corners.len();
    let Some(z) = median_depth(depth, sampling) else {
        return Ok(vec![None; n]);
    };
    let cur_from_ref = ref_from_cur.inverse();
    let start: Vec<[f64; 3]> =
        guide.rays.iter().map(|r| (cur_from_ref * Point3::new(r[0] * z, r[1] * z, z)).coords.into()).collect();
    let mut guess: Vec<Option<[f64; 2]>> = project_in_front(&start, &frame.intrinsics)?;
    let mut done = vec![false; n];
    for _ in 0..PLACE_ITERATIONS {
        let active: Vec<usize> = (0..n).filter(|&i| !done[i] && guess[i].is_some()).collect();
        if active.is_empty() {
            break;
        }
        let pixels: Vec<[f64; 2]> = active.iter().filter_map(|&i| guess[i]).collect();
        let rays = geometry::normalise(&pixels, &frame.intrinsics)?;
        let mut moved = Vec::with_capacity(active.len());
        let mut have = Vec::with_capacity(active.len());
        for ((&i, p), ray) in active.iter().zip(&pixels).zip(&rays) {
            match depth::sample(depth, p[0], p[1], sampling) {
                Some(d) => {
                    moved.push((ref_from_cur * Point3::new(ray[0] * d, ray[1] * d, d)).coords.into());
                    have.push(i);
                }
                None => guess[i] = None,
            }
        }
        let projected = project_in_front(&moved, reference_k)?;
        for (&i, q) in have.iter().zip(projected) {
            let (Some(q), Some(g)) = (q, guess[i]) else {
                guess[i] = None;
                continue;
            };
            let corner = guide.corners[i];
            let residual = [corner[0] - q[0], corner[1] - q[1]];
            guess[i] = Some([g[0] + residual[0], g[1] + residual[1]]);
            done[i] = residual[0].hypot(residual[1]) < PLACE_TOLERANCE_PX;
        }
    }
    Ok(guess.into_iter().zip(done).map(|(g, d)| g.filter(|_| d)).collect())
}

/// Pixels of camera-frame points, `None` behind the camera.
fn project_in_front(points: &[[f64; 3]], k: &Intrinsics) -> opencv::Result<Vec<Option<[f64; 2]>>> {
    let front: Vec<[f64; 3]> = points.iter().copied().filter(|p| p[2] > 0.0).collect();
    let mut projected = geometry::project(&front, k)?.into_iter();
    Ok(points.iter().map(|p| if p[2] > 0.0 { projected.next() } else { None }).collect())
}

/// Median of the frame's valid depth on a coarse grid, metres.
fn median_depth(depth: &DepthImage, sampling: &DepthSampling) -> Option<f64> {
    let mut values = Vec::new();
    for y in (0..depth.height).step_by(DEPTH_GUESS_STEP as usize) {
        for x in (0..depth.width).step_by(DEPTH_GUESS_STEP as usize) {
            if let Some(d) = depth.metres(x, y).map(|d| d * sampling.correction) {
                if d >= sampling.min_m && d <= sampling.max_m {
                    values.push(d);
                }
            }
        }
    }
    geometry::median(&mut values)
}

fn bilinear(gray: &[u8], width: u32, x: f64, y: f64) -> f64 {
    let (x0, y0) = (x.floor(), y.floor());
    let (ax, ay) = (x - x0, y - y0);
    let (x0, y0, w) = (x0 as usize, y0 as usize, width as usize);
    let at = |dx: usize, dy: usize| f64::from(gray.get((y0 + dy) * w + x0 + dx).copied().unwrap_or(0));
    (1.0 - ay) * ((1.0 - ax) * at(0, 0) + ax * at(1, 0)) + ay * ((1.0 - ax) * at(0, 1) + ax * at(1, 1))
}

/// Zero-mean normalised cross-correlation of the (2 r + 1)² patches around `a` in `ga` and `b` in
/// `gb` (both inside their images with a one-pixel margin); `None` for a flat patch.
fn zncc(ga: &[u8], wa: u32, a: [f64; 2], gb: &[u8], wb: u32, b: [f64; 2], r: i32) -> Option<f64> {
    let n = f64::from((2 * r + 1) * (2 * r + 1));
    let (mut sa, mut sb, mut saa, mut sbb, mut sab) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for dy in -r..=r {
        for dx in -r..=r {
            let va = bilinear(ga, wa, a[0] + f64::from(dx), a[1] + f64::from(dy));
            let vb = bilinear(gb, wb, b[0] + f64::from(dx), b[1] + f64::from(dy));
            sa += va;
            sb += vb;
            saa += va * va;
            sbb += vb * vb;
            sab += va * vb;
        }
    }
    let var_a = saa - sa * sa / n;
    let var_b = sbb - sb * sb / n;
    if var_a <= f64::EPSILON || var_b <= f64::EPSILON {
        return None;
    }
    Some((sab - sa * sb / n) / (var_a * var_b).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zncc_ignores_gain_and_offset_and_sees_a_different_patch() {
        let w = 16u32;
        let a: Vec<u8> = (0..w * w).map(|i| ((i * 37 + (i / w) * 11) % 200) as u8).collect();
        let b: Vec<u8> = a.iter().map(|&v| (f64::from(v) * 1.15 + 10.0).min(255.0) as u8).collect();
        let c = zncc(&a, w, [8.0, 8.0], &b, w, [8.0, 8.0], 3).expect("textured");
        assert!(c > 0.99, "{c}");
        let other = zncc(&a, w, [8.0, 8.0], &a, w, [5.0, 9.0], 3).expect("textured");
        assert!(other < 0.9, "{other}");
        let flat = vec![100u8; (w * w) as usize];
        assert_eq!(zncc(&a, w, [8.0, 8.0], &flat, w, [8.0, 8.0], 3), None);
    }
}
