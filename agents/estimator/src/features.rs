//! Keypoint detection and description (SIFT or ORB through OpenCV), and the reference image's
//! features computed once and shared read-only between threads ([`ReferenceFeatures`]).

use acr_protocol::{reference_hash, EstimateError, EstimateErrorCode, Intrinsics, RgbImage};
use opencv::boxed_ref::BoxedRef;
use opencv::core::{no_array, KeyPoint, Mat, Vector};
use opencv::features2d::{ORB_ScoreType, ORB, SIFT};
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::{Detector, EstimatorConfig};
use crate::validation::{check_intrinsics, internal};

/// SIFT edge threshold and initial blur: OpenCV's defaults.
const SIFT_EDGE_THRESHOLD: f64 = 10.0;
const SIFT_SIGMA: f64 = 1.6;
/// ORB pyramid scale, edge threshold and patch size: OpenCV's defaults.
const ORB_SCALE_FACTOR: f32 = 1.2;
const ORB_EDGE_THRESHOLD: i32 = 31;
const ORB_PATCH_SIZE: i32 = 31;
/// ORB's WTA_K (2 = plain binary tests, Hamming distance).
const ORB_WTA_K: i32 = 2;
/// ITU-R BT.601 luma weights in Q14 fixed point, as OpenCV's RGB2GRAY.
const LUMA_Q14: [u32; 3] = [4899, 9617, 1868];
const LUMA_SHIFT: u32 = 14;

/// The detector settings a set of features was computed with. The current image of an estimate
/// is described with the reference's settings, so the two always match.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DetectorSettings {
    /// The detector and descriptor.
    pub detector: Detector,
    /// [`EstimatorConfig::sift_contrast_threshold`].
    pub sift_contrast_threshold: f64,
    /// [`EstimatorConfig::sift_octave_layers`].
    pub sift_octave_layers: u32,
    /// [`EstimatorConfig::orb_fast_threshold`].
    pub orb_fast_threshold: u32,
    /// [`EstimatorConfig::orb_levels`].
    pub orb_levels: u32,
}

impl DetectorSettings {
    /// The detector settings of `config`.
    pub fn from_config(config: &EstimatorConfig) -> Self {
        DetectorSettings {
            detector: config.detector,
            sift_contrast_threshold: config.sift_contrast_threshold,
            sift_octave_layers: config.sift_octave_layers,
            orb_fast_threshold: config.orb_fast_threshold,
            orb_levels: config.orb_levels,
        }
    }
}

/// Descriptors, one row per keypoint, copied out of OpenCV so they are `Send + Sync`.
#[derive(Clone, Debug, PartialEq)]
pub enum Descriptors {
    /// SIFT: `cols` f32 per row, matched with L2.
    Float {
        /// Values per descriptor.
        cols: usize,
        /// The descriptors, row-major.
        data: Vec<f32>,
    },
    /// ORB: `cols` bytes per row, matched with Hamming.
    Binary {
        /// Bytes per descriptor.
        cols: usize,
        /// The descriptors, row-major.
        data: Vec<u8>,
    },
}

impl Descriptors {
    /// How many descriptors (rows) there are.
    pub fn rows(&self) -> usize {
        match self {
            Descriptors::Float { cols, data } => data.len().checked_div(*cols).unwrap_or(0),
            Descriptors::Binary { cols, data } => data.len().checked_div(*cols).unwrap_or(0),
        }
    }

    /// A Mat view over the rows (no copy) handed to `f`.
    pub(crate) fn with_mat<R>(&self, f: impl FnOnce(&BoxedRef<'_, Mat>) -> opencv::Result<R>) -> opencv::Result<R> {
        let rows = self.rows() as i32;
        match self {
            Descriptors::Float { cols, data } => f(&Mat::new_rows_cols_with_data(rows, *cols as i32, data)?),
            Descriptors::Binary { cols, data } => f(&Mat::new_rows_cols_with_data(rows, *cols as i32, data)?),
        }
    }
}

/// Keypoints (sub-pixel positions, OpenCV pixel convention: the first pixel's centre is 0,0) and
/// their descriptors, index-aligned.
#[derive(Clone, Debug, PartialEq)]
pub struct Features {
    /// Keypoint positions, pixels.
    pub keypoints: Vec<[f64; 2]>,
    /// One descriptor per keypoint.
    pub descriptors: Descriptors,
}

impl Features {
    /// How many keypoints there are.
    pub fn len(&self) -> usize {
        self.keypoints.len()
    }

    /// Whether there is no keypoint.
    pub fn is_empty(&self) -> bool {
        self.keypoints.is_empty()
    }
}

/// Detects and describes keypoints in an RGB image (validated by the caller).
pub fn detect(settings: &DetectorSettings, image: &RgbImage) -> opencv::Result<Features> {
    let gray = grayscale(image);
    let gray = Mat::new_rows_cols_with_data(image.height as i32, image.width as i32, &gray)?;
    let mut keypoints = Vector::<KeyPoint>::new();
    let mut descriptors = Mat::default();
    match settings.detector {
        Detector::Sift { features } => {
            let mut sift = SIFT::create(
                clamp_i32(features),
                clamp_i32(settings.sift_octave_layers as usize),
                settings.sift_contrast_threshold,
                SIFT_EDGE_THRESHOLD,
                SIFT_SIGMA,
            )?;
            sift.detect_and_compute(&gray, &no_array(), &mut keypoints, &mut descriptors, false)?;
        }
        Detector::Orb { features } => {
            let mut orb = ORB::create(
                clamp_i32(features),
                ORB_SCALE_FACTOR,
                clamp_i32(settings.orb_levels as usize),
                ORB_EDGE_THRESHOLD,
                0,
                ORB_WTA_K,
                ORB_ScoreType::HARRIS_SCORE,
                ORB_PATCH_SIZE,
                clamp_i32(settings.orb_fast_threshold as usize),
            )?;
            orb.detect_and_compute(&gray, &no_array(), &mut keypoints, &mut descriptors, false)?;
        }
    }
    let keypoints: Vec<[f64; 2]> = keypoints.iter().map(|k| [k.pt().x as f64, k.pt().y as f64]).collect();
    let descriptors = copy_descriptors(settings.detector, &descriptors, keypoints.len())?;
    Ok(Features { keypoints, descriptors })
}

fn copy_descriptors(detector: Detector, mat: &Mat, rows: usize) -> opencv::Result<Descriptors> {
    let cols = if rows == 0 { 0 } else { mat.cols().max(0) as usize };
    let mismatch = || opencv::Error::new(opencv::core::StsError, "descriptor rows differ from keypoints");
    if rows > 0 && mat.rows() as usize != rows {
        return Err(mismatch());
    }
    Ok(match detector {
        Detector::Sift { .. } => {
            let data = if rows == 0 { Vec::new() } else { mat.data_typed::<f32>()?.to_vec() };
            Descriptors::Float { cols, data }
        }
        Detector::Orb { .. } => {
            let data = if rows == 0 { Vec::new() } else { mat.data_typed::<u8>()?.to_vec() };
            Descriptors::Binary { cols, data }
        }
    })
}

fn clamp_i32(v: usize) -> i32 {
    v.min(i32::MAX as usize) as i32
}

/// RGB8 to 8-bit luma with OpenCV's fixed-point weights.
pub(crate) fn grayscale(image: &RgbImage) -> Vec<u8> {
    let round = 1u32 << (LUMA_SHIFT - 1);
    image
        .data
        .chunks_exact(RgbImage::CHANNELS)
        .map(|p| {
            let y = LUMA_Q14[0] * p[0] as u32 + LUMA_Q14[1] * p[1] as u32 + LUMA_Q14[2] * p[2] as u32;
            ((y + round) >> LUMA_SHIFT) as u8
        })
        .collect()
}

/// The reference image's features, computed once per reference and shared (`Arc`) by every
/// estimate against it.
#[derive(Clone, Debug, PartialEq)]
pub struct ReferenceFeatures {
    /// [`acr_protocol::reference_hash`] of the intrinsics and image.
    pub hash: String,
    /// The reference camera (may differ from the current camera).
    pub intrinsics: Intrinsics,
    /// Width of the reference image, px.
    pub width: u32,
    /// Height of the reference image, px.
    pub height: u32,
    /// The detector settings the features were computed with.
    pub settings: DetectorSettings,
    /// The reference's keypoints and descriptors.
    pub features: Features,
}

impl ReferenceFeatures {
    /// Validates the image and intrinsics and detects the reference's features.
    pub fn compute(
        config: &EstimatorConfig,
        intrinsics: &Intrinsics,
        image: &RgbImage,
    ) -> Result<ReferenceFeatures, EstimateError> {
        config.validate().map_err(|m| EstimateError::new(EstimateErrorCode::Internal, m))?;
        check_intrinsics(intrinsics)?;
        image
            .validate()
            .map_err(|e| EstimateError::new(EstimateErrorCode::InvalidFrame, format!("reference image: {e}")))?;
        if (image.width, image.height) != (intrinsics.width, intrinsics.height) {
            return Err(EstimateError::new(
                EstimateErrorCode::InvalidFrame,
                format!(
                    "reference image is {}x{} but its intrinsics are for {}x{}",
                    image.width, image.height, intrinsics.width, intrinsics.height
                ),
            ));
        }
        let settings = DetectorSettings::from_config(config);
        let features = detect(&settings, image).map_err(internal("reference detection"))?;
        if features.len() < config.min_features {
            return Err(EstimateError::counted(
                EstimateErrorCode::TooFewFeatures,
                config.min_features,
                features.len(),
                "reference keypoints",
            ));
        }
        Ok(ReferenceFeatures {
            hash: reference_hash(intrinsics, image),
            intrinsics: intrinsics.clone(),
            width: image.width,
            height: image.height,
            settings,
            features,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_send_sync<T: Send + Sync>() {}

    #[test]
    fn reference_features_are_shareable() {
        assert_send_sync::<ReferenceFeatures>();
    }

    #[test]
    fn grayscale_matches_opencv_weights() {
        let img = RgbImage { width: 3, height: 1, data: vec![255, 0, 0, 0, 255, 0, 0, 0, 255] };
        assert_eq!(grayscale(&img), vec![76, 150, 29]);
    }
}
