//! Everything fixed for one reference, computed once and shared (`Arc`) by every estimate against
//! it: its features per profile (the first at registration, the others when a request first
//! needs them), their FLANN k-d trees ([`ReferenceIndex`]), and the corners and image pyramid
//! of guided matching ([`Guide`]).

use std::sync::{Arc, OnceLock};

use acr_protocol::{EstimateError, EstimateErrorCode, EstimatorProfile, Intrinsics, RgbImage};

use crate::config::{EstimatorConfig, GuidedConfig, Pipeline};
use crate::features::{grayscale, ReferenceFeatures};
use crate::guided::Guide;
use crate::matching::ReferenceIndex;
use crate::validation::internal;

/// One profile's features of the reference and their k-d trees.
#[derive(Debug)]
pub struct ProfileFeatures {
    /// The features of the reference with the profile's settings.
    pub features: ReferenceFeatures,
    /// Their k-d trees, built on first use.
    pub index: ReferenceIndex,
}

impl ProfileFeatures {
    fn new(features: ReferenceFeatures) -> Self {
        ProfileFeatures { features, index: ReferenceIndex::default() }
    }
}

const PROFILES: usize = 3;

fn slot(profile: EstimatorProfile) -> usize {
    match profile {
        EstimatorProfile::Default => 0,
        EstimatorProfile::LowTexture => 1,
        EstimatorProfile::Fast => 2,
    }
}

/// A registered reference: its image and camera, and what is derived from them on demand.
#[derive(Debug)]
pub struct Reference {
    /// [`acr_protocol::reference_hash`] of the intrinsics and image.
    pub hash: String,
    /// The reference camera.
    pub intrinsics: Intrinsics,
    /// Keypoints found at registration (by the first profile that found enough).
    pub keypoints: usize,
    image: RgbImage,
    features: [OnceLock<Result<Arc<ProfileFeatures>, EstimateError>>; PROFILES],
    guide: OnceLock<Result<Arc<Guide>, EstimateError>>,
}

impl Reference {
    /// Validates the image and intrinsics and computes the features of the pipeline's first
    /// profile that finds enough of them (so that a reference too dull for SIFT still registers
    /// under `auto`). Returns the reference and that profile's keypoint count.
    pub fn register(
        pipeline: &Pipeline,
        intrinsics: &Intrinsics,
        image: &RgbImage,
    ) -> Result<(Reference, usize), EstimateError> {
        let mut refused = Vec::new();
        for &profile in pipeline.profile.attempts() {
            // The first computation also validates the image and intrinsics.
            match ReferenceFeatures::compute(&EstimatorConfig::of_profile(profile), intrinsics, image) {
                Ok(features) => {
                    let count = features.features.len();
                    let mut reference = Reference::unchecked(features.hash.clone(), intrinsics, image);
                    reference.keypoints = count;
                    let _ = reference.features[slot(profile)].set(Ok(Arc::new(ProfileFeatures::new(features))));
                    // Profiles that found too few are not computed again.
                    for (p, e) in refused {
                        let _ = reference.features[slot(p)].set(Err(e));
                    }
                    return Ok((reference, count));
                }
                Err(e) if e.code == EstimateErrorCode::TooFewFeatures => refused.push((profile, e)),
                Err(e) => return Err(e),
            }
        }
        Err(refused
            .pop()
            .map(|(_, e)| e)
            .unwrap_or_else(|| EstimateError::new(EstimateErrorCode::Internal, "the pipeline has no profile")))
    }

    fn unchecked(hash: String, intrinsics: &Intrinsics, image: &RgbImage) -> Reference {
        Reference {
            hash,
            intrinsics: intrinsics.clone(),
            keypoints: 0,
            image: image.clone(),
            features: Default::default(),
            guide: OnceLock::new(),
        }
    }

    /// Width of the reference image, px.
    pub fn width(&self) -> u32 {
        self.image.width
    }

    /// Height of the reference image, px.
    pub fn height(&self) -> u32 {
        self.image.height
    }

    /// The features of `profile`, computed on first use.
    pub fn features(&self, profile: EstimatorProfile) -> Result<Arc<ProfileFeatures>, EstimateError> {
        self.features[slot(profile)]
            .get_or_init(|| {
                ReferenceFeatures::compute(&EstimatorConfig::of_profile(profile), &self.intrinsics, &self.image)
                    .map(|features| Arc::new(ProfileFeatures::new(features)))
            })
            .clone()
    }

    /// Corners and pyramid for guided matching, computed on first use with `config` (the
    /// pipeline's, the same for every request of one estimator).
    pub fn guide(&self, config: &GuidedConfig) -> Result<Arc<Guide>, EstimateError> {
        self.guide
            .get_or_init(|| {
                let gray = grayscale(&self.image);
                Guide::build(gray, self.image.width, self.image.height, &self.intrinsics, config)
                    .map(Arc::new)
                    .map_err(internal("guided matching: reference corners and pyramid"))
            })
            .clone()
    }
}
