//! The detector: alignment, photometric normalisation, a per-pixel change score and the
//! threshold rule that turns it into a mask of connected regions.

use acr_protocol::RgbImage;
use opencv::core::{Mat, Size, CV_32FC1};
use opencv::prelude::*;
use serde::Serialize;

use crate::align::{self, Alignment};
use crate::displacement;
use crate::photometric::Photometric;
use crate::pixels::{grey, neighbours, rgb_mat};
use crate::ChangeError;

/// How the detector compares; `Default` is what `acr changes` uses.
#[derive(Clone, Debug)]
pub struct ChangeConfig {
    /// A frame whose average feature displacement against the reference is over this is
    /// refused (ACR stops at 0.5 px), px.
    pub max_afd_px: f64,
    /// Misregistration forgiven: a pixel is compared with the reference over a window of this
    /// half-width (sub-pixel shifts of the relit reference), px.
    pub tolerance_px: f64,
    /// A neighbourhood measured to have shifted by at least this much against the rest of the
    /// alignment ([`displacement`], and by at least [`MOVED_SIGMAS`]) moved: its pixels are not
    /// forgiven the tolerance, px. Over the tolerance and the steps in which a rendered or
    /// sampled edge moves (0.25 px at the change suite's 4x4 sub-samples).
    pub moved_px: f64,
    /// Gaussian smoothing of the score (sigma), px.
    pub smoothing_px: f64,
    /// How the score becomes a mask.
    pub rule: ThresholdRule,
}

/// How far a shift must stand out of the noise to count as one ([`displacement::Shifts::sigmas`]).
pub const MOVED_SIGMAS: f32 = 6.0;

impl Default for ChangeConfig {
    fn default() -> Self {
        ChangeConfig {
            max_afd_px: 2.0,
            tolerance_px: 0.35,
            moved_px: 0.5,
            smoothing_px: 0.6,
            rule: ThresholdRule::default(),
        }
    }
}

/// How a score becomes a mask. The score of a pixel is its residual after alignment and
/// relighting, beyond what the misregistration tolerance explains, in units of the noise sigma
/// measured on the same pair (root mean square over the channels), smoothed. A pixel is changed
/// when it lies in a connected region (8-neighbours) of scores over `low_sigmas` that holds a
/// score over `high_sigmas` and covers at least `min_area_px` pixels.
#[derive(Clone, Debug, Serialize)]
pub struct ThresholdRule {
    /// A region must hold a score over this, noise sigmas.
    pub high_sigmas: f64,
    /// A region is connected pixels of scores over this, noise sigmas.
    pub low_sigmas: f64,
    /// A region must cover at least this many pixels.
    pub min_area_px: usize,
}

impl Default for ThresholdRule {
    fn default() -> Self {
        ThresholdRule { high_sigmas: 6.0, low_sigmas: 4.0, min_area_px: 12 }
    }
}

/// One connected changed region.
#[derive(Clone, Debug, Serialize)]
pub struct Region {
    /// Pixels in the region.
    pub area_px: usize,
    /// Left, top, width, height, px.
    pub bbox: [u32; 4],
    /// Mean pixel position (x, y), px.
    pub centroid: [f64; 2],
    /// Mean score inside, noise sigmas.
    pub mean_score: f64,
    /// Largest score inside, noise sigmas.
    pub max_score: f64,
}

/// What changed between the reference and the frame.
#[derive(Clone, Debug, Serialize)]
pub struct Changes {
    /// Width of the compared images, px.
    pub width: u32,
    /// Height of the compared images, px.
    pub height: u32,
    /// Changed pixels, row-major.
    #[serde(skip)]
    pub mask: Vec<bool>,
    /// The score of every pixel, noise sigmas, row-major.
    #[serde(skip)]
    pub score: Vec<f32>,
    /// The changed regions, largest first.
    pub regions: Vec<Region>,
    /// Fraction of the image that changed.
    pub changed_fraction: f64,
    /// Fraction of the reference the frame covers after alignment (the rest is not compared).
    pub compared_fraction: f64,
    /// Fraction of the image whose neighbourhood moved (compared without the tolerance).
    pub moved_fraction: f64,
    /// How the frame was put onto the reference's pixels.
    pub alignment: Alignment,
    /// The illumination change removed, and the noise measured.
    pub photometric: Photometric,
    /// The rule the mask was made with ([`ChangeConfig::rule`]).
    pub rule: ThresholdRule,
    /// [`ChangeConfig::tolerance_px`] of the comparison.
    pub tolerance_px: f64,
    /// [`ChangeConfig::moved_px`] of the comparison.
    pub moved_px: f64,
    /// [`ChangeConfig::smoothing_px`] of the comparison.
    pub smoothing_px: f64,
}

/// Changes between `reference` and `image` (the frame taken again from the reference's pose).
pub fn detect(reference: &RgbImage, image: &RgbImage, config: &ChangeConfig) -> Result<Changes, ChangeError> {
    detect_with(reference, image, None, config)
}

/// [`detect`], comparing only the pixels where `compare` is set (a frame already resampled onto
/// the reference's pixels covers only part of it).
pub fn detect_with(
    reference: &RgbImage,
    image: &RgbImage,
    compare: Option<&[bool]>,
    config: &ChangeConfig,
) -> Result<Changes, ChangeError> {
    comparable(reference, image)?;
    let (w, h) = (reference.width as usize, reference.height as usize);
    if compare.is_some_and(|c| c.len() != w * h) {
        return Err(ChangeError::BadImage { which: "frame", detail: "comparison mask of another size".into() });
    }
    let (ref_mat, img_mat) = (rgb_mat(reference)?, rgb_mat(image)?);
    let img_grey = grey(&img_mat)?;
    let first = align::track(&grey(&ref_mat)?, &img_grey)?;
    if first.afd_px > config.max_afd_px {
        return Err(ChangeError::Unaligned { afd_px: first.afd_px, bound_px: config.max_afd_px });
    }
    let r: Vec<f32> = reference.data.iter().map(|&v| v as f32).collect();
    let pass = |alignment: &Alignment| -> Result<(Vec<f32>, Vec<bool>, Photometric), ChangeError> {
        let (warped, inside) = align::warp(&img_mat, &alignment.homography, reference.width, reference.height)?;
        let valid: Vec<bool> = match compare {
            Some(c) => inside.iter().zip(c).map(|(a, b)| *a && *b).collect(),
            None => inside,
        };
        let f: Vec<f32> = warped.data_bytes()?.iter().map(|&v| v as f32).collect();
        let photometric = Photometric::fit(&r, &f, &valid, w, h);
        Ok((f, valid, photometric))
    };
    let (_, _, light) = pass(&first)?;
    // Lucas-Kanade assumes constant brightness: track again from the reference relit as the
    // frame is lit, which removes the bias a gradient of light puts on the corners.
    let relit = light.relight(&r, w, h);
    let relit_bytes: Vec<u8> = relit.iter().map(|v| v.round().clamp(0.0, 255.0) as u8).collect();
    let relit_image = RgbImage { width: reference.width, height: reference.height, data: relit_bytes };
    let alignment = match align::track(&grey(&rgb_mat(&relit_image)?)?, &img_grey) {
        Ok(second) => Alignment { afd_px: first.afd_px, ..second },
        Err(_) => first,
    };
    let (f, valid, photometric) = pass(&alignment)?;
    let relit = photometric.relight(&r, w, h);
    let shifts = displacement::local(&relit, &f, &valid, w, h, &photometric.noise_sigma)?;
    let moved = shifts.moved(config.moved_px as f32, MOVED_SIGMAS);
    let tolerance: Vec<f32> = moved.iter().map(|&m| if m { 0.0 } else { config.tolerance_px as f32 }).collect();
    let raw = residual_score(&relit, &f, &valid, w, h, &tolerance, &photometric.noise_sigma);
    let score = smooth(&raw, w, h, config.smoothing_px)?;
    let (mask, regions) = threshold(&score, w, h, &config.rule)?;
    let changed = mask.iter().filter(|&&m| m).count();
    Ok(Changes {
        width: reference.width,
        height: reference.height,
        changed_fraction: changed as f64 / (w * h) as f64,
        compared_fraction: valid.iter().filter(|&&v| v).count() as f64 / (w * h) as f64,
        moved_fraction: moved.iter().filter(|&&m| m).count() as f64 / (w * h) as f64,
        mask,
        score,
        regions,
        alignment,
        photometric,
        rule: config.rule.clone(),
        tolerance_px: config.tolerance_px,
        moved_px: config.moved_px,
        smoothing_px: config.smoothing_px,
    })
}

/// Both images well formed and of one size: two views of the same pixels can be compared.
pub(crate) fn comparable(reference: &RgbImage, image: &RgbImage) -> Result<(), ChangeError> {
    for (which, im) in [("reference", reference), ("frame", image)] {
        im.validate().map_err(|e| ChangeError::BadImage { which, detail: e.to_string() })?;
    }
    if (image.width, image.height) != (reference.width, reference.height) {
        return Err(ChangeError::SizeMismatch {
            reference: (reference.width, reference.height),
            image: (image.width, image.height),
        });
    }
    Ok(())
}

/// Per pixel: how far the frame lies outside the range the relit reference takes within the
/// pixel's `tolerance` px (itself and its bilinear shifts by that much left, right, up and down),
/// per channel in units of that channel's noise sigma, root mean square over the channels. Zero
/// where not `valid`.
fn residual_score(
    relit: &[f32],
    frame: &[f32],
    valid: &[bool],
    w: usize,
    h: usize,
    tolerance: &[f32],
    sigma: &[f64; 3],
) -> Vec<f32> {
    let at = |x: usize, y: usize, c: usize| relit[3 * (y * w + x) + c];
    let inv_sigma = sigma.map(|s| 1.0 / s as f32);
    let mut out = vec![0.0; w * h];
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            if !valid[i] {
                continue;
            }
            let [xl, xr, yu, yd] = neighbours(x, y, w, h);
            let mut sum = 0.0;
            for c in 0..3 {
                let p = at(x, y, c);
                let shifted =
                    [at(xl, y, c), at(xr, y, c), at(x, yu, c), at(x, yd, c)].map(|q| p + tolerance[i] * (q - p));
                let lo = shifted.iter().fold(p, |a, &b| a.min(b));
                let hi = shifted.iter().fold(p, |a, &b| a.max(b));
                let v = frame[3 * i + c];
                let e = (v - hi).max(lo - v).max(0.0) * inv_sigma[c];
                sum += e * e;
            }
            out[i] = (sum / 3.0).sqrt();
        }
    }
    out
}

fn smooth(score: &[f32], w: usize, h: usize, sigma: f64) -> Result<Vec<f32>, ChangeError> {
    if sigma <= 0.0 {
        return Ok(score.to_vec());
    }
    let m = Mat::new_rows_cols_with_data(h as i32, w as i32, score)?;
    let mut out = Mat::default();
    opencv::imgproc::gaussian_blur(&m, &mut out, Size::new(0, 0), sigma, sigma, opencv::core::BORDER_REPLICATE)?;
    debug_assert_eq!(out.typ(), CV_32FC1);
    Ok(out.data_typed::<f32>()?.to_vec())
}

/// The rule of [`ThresholdRule`]: the mask and its regions, largest first.
fn threshold(score: &[f32], w: usize, h: usize, rule: &ThresholdRule) -> Result<(Vec<bool>, Vec<Region>), ChangeError> {
    let low: Vec<u8> = score.iter().map(|&s| u8::from(s as f64 > rule.low_sigmas)).collect();
    let low = Mat::new_rows_cols_with_data(h as i32, w as i32, &low)?;
    let (mut labels, mut stats, mut centroids) = (Mat::default(), Mat::default(), Mat::default());
    let n = opencv::imgproc::connected_components_with_stats(
        &low,
        &mut labels,
        &mut stats,
        &mut centroids,
        8,
        opencv::core::CV_32S,
    )?;
    let labels = labels.data_typed::<i32>()?;
    let n = n.max(1) as usize;
    let (mut peak, mut sum) = (vec![0.0f64; n], vec![0.0f64; n]);
    for (&l, &s) in labels.iter().zip(score) {
        let l = l as usize;
        peak[l] = peak[l].max(s as f64);
        sum[l] += s as f64;
    }
    let stat = |i: usize, k: i32| stats.at_2d::<i32>(i as i32, k).copied();
    let mut keep = vec![false; n];
    let mut regions = Vec::new();
    for i in 1..n {
        let area = stat(i, opencv::imgproc::CC_STAT_AREA)? as usize;
        if area >= rule.min_area_px && peak[i] > rule.high_sigmas {
            keep[i] = true;
            let bbox = [
                stat(i, opencv::imgproc::CC_STAT_LEFT)? as u32,
                stat(i, opencv::imgproc::CC_STAT_TOP)? as u32,
                stat(i, opencv::imgproc::CC_STAT_WIDTH)? as u32,
                stat(i, opencv::imgproc::CC_STAT_HEIGHT)? as u32,
            ];
            let centroid = [*centroids.at_2d::<f64>(i as i32, 0)?, *centroids.at_2d::<f64>(i as i32, 1)?];
            regions.push(Region {
                area_px: area,
                bbox,
                centroid,
                mean_score: sum[i] / area as f64,
                max_score: peak[i],
            });
        }
    }
    regions.sort_by_key(|r| std::cmp::Reverse(r.area_px));
    let mask = labels.iter().map(|&l| keep[l as usize]).collect();
    Ok((mask, regions))
}
