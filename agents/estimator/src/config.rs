//! Estimator settings: detector, matching and RANSAC knobs, with measured defaults
//! ([`EstimatorConfig::default`], SIFT) and a documented fast setting ([`EstimatorConfig::fast`], ORB);
//! the profile a request runs with ([`Profile`], `auto` retrying with the low-texture settings) and
//! guided matching for frames that come with a prediction ([`GuidedConfig`]), together a [`Pipeline`].

use acr_protocol::EstimatorProfile;
use serde::{Deserialize, Serialize};

/// Feature detector and descriptor.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Detector {
    /// SIFT (float descriptors, L2 matching). `features` = 0 keeps every keypoint found.
    Sift {
        /// Keypoints kept, strongest first (0: all).
        features: usize,
    },
    /// ORB (binary descriptors, Hamming matching): the fast option.
    Orb {
        /// Keypoints kept.
        features: usize,
    },
}

impl Default for Detector {
    fn default() -> Self {
        Detector::Sift { features: DEFAULT_SIFT_FEATURES }
    }
}

/// How descriptors are matched.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Matcher {
    /// Exact nearest neighbours.
    BruteForce,
    /// FLANN randomized k-d trees (`trees`, `checks` leaves searched) for float descriptors (SIFT)
    /// once current x reference keypoints exceed `above`; below that, and for binary (ORB)
    /// descriptors, brute force. Medians, `cargo bench -p acr-estimator --bench estimate --
    /// "^match "` (N x N SIFT-like descriptors, mutual check, 2 cores): brute force / FLANN
    /// 16.1 / 31.0 ms at 1000, 104 / 68 ms at 2000, 183 / 138 ms at 3000, 365 / 157 ms at 4000
    /// (another run: 18.6 / 32.1, 73.7 / 65.9, 186 / 113, 323 / 165); hence FLANN above 4 M
    /// pairs (2000 x 2000). Approximate, but seeded: a frame always gives the same matches.
    Flann {
        /// Randomized k-d trees.
        trees: u32,
        /// Leaves searched per query.
        checks: u32,
        /// Current x reference keypoints above which FLANN is used.
        above: u64,
    },
}

impl Default for Matcher {
    fn default() -> Self {
        Matcher::Flann { trees: 4, checks: 32, above: 4_000_000 }
    }
}

/// Keypoints kept by the default SIFT detector.
pub const DEFAULT_SIFT_FEATURES: usize = 4000;
/// Keypoints kept by the fast ORB setting.
pub const FAST_ORB_FEATURES: usize = 1000;
/// Keypoints kept by the low-texture ORB setting.
pub const LOW_TEXTURE_ORB_FEATURES: usize = 5000;

/// All the estimator's knobs. Every field has a default, so a partial JSON/TOML object works.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EstimatorConfig {
    /// The keypoint detector and descriptor.
    pub detector: Detector,
    /// SIFT contrast threshold (OpenCV's default is 0.04; lower finds more keypoints in flat or
    /// compressed images).
    pub sift_contrast_threshold: f64,
    /// SIFT layers per octave.
    pub sift_octave_layers: u32,
    /// ORB FAST threshold.
    pub orb_fast_threshold: u32,
    /// ORB pyramid levels.
    pub orb_levels: u32,
    /// Lowe's ratio test: keep a match when best / second-best distance is below this.
    pub ratio: f64,
    /// Keep only matches that are also the best reference-to-current match.
    pub mutual_check: bool,
    /// How descriptors are matched (brute force or FLANN).
    pub matcher: Matcher,
    /// Fewest keypoints per image before an estimate is attempted.
    pub min_features: usize,
    /// Fewest matches after the ratio test (and depth lookup for metric methods).
    pub min_matches: usize,
    /// Fewest RANSAC inliers accepted as a pose.
    pub min_inliers: usize,
    /// RANSAC inlier threshold, pixels in the reference image. The loose 12 px (with 6 px after
    /// refinement) measured best on fr1_desk (median 0.53 deg / 5.5 mm against 0.85 deg / 11.9 mm
    /// at 3 / 2 px): depth noise and the RGB/depth capture offset put good points several pixels
    /// off, and more of them average out better after LM.
    pub ransac_threshold_px: f64,
    /// RANSAC threshold of the two-view solvers (five-point, homography), pixels: the epipolar or
    /// transfer distance has no depth noise in it, so it can be far tighter than PnP's.
    pub two_view_threshold_px: f64,
    /// RANSAC confidence in (0, 1).
    pub ransac_confidence: f64,
    /// RANSAC iteration cap.
    pub ransac_iterations: u32,
    /// Inliers whose reference positions spread less than this (pixels, standard deviation
    /// across their narrowest direction) lie on a line or in a blob: reported as `Degenerate`.
    pub min_inlier_spread_px: f64,
    /// Inlier threshold after refinement, pixels (inliers are re-selected with the refined pose).
    pub refine_threshold_px: f64,
    /// Refine-and-reselect rounds after RANSAC (at least one LM refinement always runs).
    pub refine_rounds: u32,
    /// Bilinear depth samples whose valid neighbours differ by more than this fraction of their
    /// depth straddle a depth edge and are dropped.
    pub depth_edge_ratio: f64,
    /// Depth readings outside [min, max] metres are treated as missing.
    pub min_depth_m: f64,
    /// The far end of the trusted depth range, metres.
    pub max_depth_m: f64,
    /// Multiplier applied to every depth reading (a sensor's scale correction; 1 = none).
    pub depth_correction: f64,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig {
            detector: Detector::default(),
            sift_contrast_threshold: 0.02,
            sift_octave_layers: 3,
            orb_fast_threshold: 20,
            orb_levels: 8,
            ratio: 0.75,
            mutual_check: true,
            matcher: Matcher::default(),
            min_features: 20,
            min_matches: 20,
            min_inliers: 20,
            ransac_threshold_px: 12.0,
            two_view_threshold_px: 1.5,
            ransac_confidence: 0.999,
            ransac_iterations: 2000,
            min_inlier_spread_px: 10.0,
            refine_threshold_px: 6.0,
            refine_rounds: 2,
            depth_edge_ratio: 0.03,
            min_depth_m: 0.1,
            max_depth_m: 10.0,
            depth_correction: 1.0,
        }
    }
}

impl EstimatorConfig {
    /// The fast setting: 1000 ORB keypoints, no mutual check. On fr1_desk 0->1..8 its median
    /// error stays within 1 deg / 15 mm (0.80 deg / 11.7 mm) at well under a quarter of the
    /// default's time (see the crate docs for the benchmark).
    pub fn fast() -> Self {
        EstimatorConfig {
            detector: Detector::Orb { features: FAST_ORB_FEATURES },
            mutual_check: false,
            ..Self::default()
        }
    }

    /// For strongly compressed, weakly textured images (measured on TUM fr3_cabinet keyframes,
    /// where SIFT finds too few keypoints): many ORB keypoints with a low FAST threshold, a looser
    /// ratio test without mutual check, and tight RANSAC thresholds so that the weaker matches
    /// yield typed failures rather than wrong poses (21 of 21 consecutive pairs within 5 deg /
    /// 100 mm, none wrong; neighbouring settings of ratio and inlier minimum give 18-21).
    pub fn low_texture() -> Self {
        EstimatorConfig {
            detector: Detector::Orb { features: LOW_TEXTURE_ORB_FEATURES },
            orb_fast_threshold: 3,
            ratio: 0.85,
            mutual_check: false,
            ransac_threshold_px: 3.0,
            refine_threshold_px: 2.0,
            ..Self::default()
        }
    }

    /// Checks the numbers make sense; the message names the bad field.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("ratio", self.ratio),
            ("ransac_threshold_px", self.ransac_threshold_px),
            ("refine_threshold_px", self.refine_threshold_px),
            ("two_view_threshold_px", self.two_view_threshold_px),
            ("sift_contrast_threshold", self.sift_contrast_threshold),
            ("depth_edge_ratio", self.depth_edge_ratio),
            ("min_inlier_spread_px", self.min_inlier_spread_px),
            ("max_depth_m", self.max_depth_m),
            ("depth_correction", self.depth_correction),
        ];
        if let Some((name, v)) = positive.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
            return Err(format!("{name} = {v} must be finite and positive"));
        }
        if self.ratio > 1.0 {
            return Err(format!("ratio = {} must be at most 1", self.ratio));
        }
        if !(self.ransac_confidence > 0.0 && self.ransac_confidence < 1.0) {
            return Err(format!("ransac_confidence = {} must be in (0, 1)", self.ransac_confidence));
        }
        if !(self.min_depth_m >= 0.0 && self.min_depth_m < self.max_depth_m) {
            return Err(format!("depth range [{}, {}] is empty", self.min_depth_m, self.max_depth_m));
        }
        if let Matcher::Flann { trees, checks, .. } = self.matcher {
            if !(1..=64).contains(&trees) || checks == 0 || checks > 1 << 20 {
                return Err(format!("matcher flann trees = {trees} (1..=64) and checks = {checks} (1..=1048576)"));
            }
        }
        if self.ransac_iterations == 0 || self.sift_octave_layers == 0 || self.orb_levels == 0 {
            return Err("ransac_iterations, sift_octave_layers and orb_levels must be non-zero".into());
        }
        Ok(())
    }
}

impl From<&EstimatorConfig> for crate::geometry::PnpSettings {
    fn from(config: &EstimatorConfig) -> Self {
        crate::geometry::PnpSettings {
            threshold_px: config.ransac_threshold_px,
            confidence: config.ransac_confidence,
            iterations: config.ransac_iterations,
            refine_threshold_px: config.refine_threshold_px,
            refine_rounds: config.refine_rounds,
            min_inliers: config.min_inliers,
        }
    }
}

impl EstimatorConfig {
    /// The settings of a profile.
    pub fn of_profile(profile: EstimatorProfile) -> Self {
        match profile {
            EstimatorProfile::Default => Self::default(),
            EstimatorProfile::LowTexture => Self::low_texture(),
            EstimatorProfile::Fast => Self::fast(),
        }
    }
}

/// Which settings a request runs with: one profile, or `auto`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Profile {
    /// [`EstimatorConfig::default`] (SIFT) only.
    Default,
    /// [`EstimatorConfig::low_texture`] only.
    LowTexture,
    /// [`EstimatorConfig::fast`] only.
    Fast,
    /// The default settings; when they find too few features, matches, inliers or matches with
    /// depth (or only a degenerate fit), the low-texture settings on the same frame. Measured on
    /// TUM fr3_cabinet (tests/tum.rs): the default alone estimates 3 of 21 consecutive pairs, auto
    /// 21; on fr1_desk, where the default succeeds, auto is the default.
    #[default]
    Auto,
}

impl Profile {
    /// The names `--profile` accepts.
    pub const NAMES: [&'static str; 4] = ["default", "low-texture", "fast", "auto"];

    /// The settings tried, in order, until one gives a pose.
    pub fn attempts(self) -> &'static [EstimatorProfile] {
        match self {
            Profile::Default => &[EstimatorProfile::Default],
            Profile::LowTexture => &[EstimatorProfile::LowTexture],
            Profile::Fast => &[EstimatorProfile::Fast],
            Profile::Auto => &[EstimatorProfile::Default, EstimatorProfile::LowTexture],
        }
    }

    /// The profile's name, as `--profile` takes it.
    pub fn as_str(self) -> &'static str {
        match self {
            Profile::Default => "default",
            Profile::LowTexture => "low-texture",
            Profile::Fast => "fast",
            Profile::Auto => "auto",
        }
    }
}

impl std::str::FromStr for Profile {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "default" => Ok(Profile::Default),
            "low-texture" => Ok(Profile::LowTexture),
            "fast" => Ok(Profile::Fast),
            "auto" => Ok(Profile::Auto),
            _ => Err(format!("unknown profile {s:?} (one of {:?})", Profile::NAMES)),
        }
    }
}

impl std::fmt::Display for Profile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Guided matching: for a frame that comes with a prediction, the reference's corners are placed
/// where the predicted pose and the frame's depth put them and tracked there (pyramidal
/// Lucas-Kanade from the reference image), instead of detecting and matching over the whole
/// frame. A track is kept when it comes back to its corner (forward-backward), looks like it
/// (normalised cross-correlation) and stayed within `window_radius_px` of its predicted position;
/// the pose from the kept tracks must pass the usual inlier, spread and reprojection checks and
/// [`GuidedConfig::min_inlier_ratio`], or the frame takes the full path.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GuidedConfig {
    /// Use predictions at all. Off, every frame takes the full path (the pipeline before guided
    /// matching, `--no-guided`).
    pub enabled: bool,
    /// Corners of the reference to track (Shi-Tomasi, strongest first).
    pub corners: usize,
    /// Weakest corner kept, relative to the strongest corner response.
    pub corner_quality: f64,
    /// Smallest distance between two corners, pixels.
    pub corner_spacing_px: f64,
    /// Lucas-Kanade window side, pixels (odd). A track whose window straddles a depth edge
    /// (depth varying by more than `depth_edge_ratio` across it) is refused.
    pub window_px: u32,
    /// Gaussian smoothing of both images before tracking, pixels (0 = none).
    pub smoothing_px: f64,
    /// Pyramid levels above the full image (each halves it): with a 21 px window, 3 levels
    /// follow displacements of a few tens of pixels from the predicted position.
    pub levels: u32,
    /// A track is refused when tracking it back lands farther than this from its corner, pixels.
    pub max_forward_backward_px: f64,
    /// A track is refused when its patch and the corner's correlate less than this (zero-mean
    /// normalised cross-correlation over `ncc_patch_px` squared).
    pub min_ncc: f64,
    /// Side of the correlated patch, pixels (odd).
    pub ncc_patch_px: u32,
    /// The search window: a track that ends farther than this from where the prediction put it
    /// is refused, pixels. A prediction off by more (e.g. 10 degrees, ~90 px at 525 px focal
    /// length) leaves too few tracks, and the frame takes the full path.
    pub window_radius_px: f64,
    /// Fewest PnP inliers per kept track with depth: tracks that agree on no pose mean the
    /// prediction led them astray.
    pub min_inlier_ratio: f64,
}

impl Default for GuidedConfig {
    fn default() -> Self {
        GuidedConfig {
            enabled: true,
            corners: 1500,
            corner_quality: 0.005,
            corner_spacing_px: 8.0,
            window_px: 21,
            smoothing_px: 0.7,
            levels: 3,
            max_forward_backward_px: 0.5,
            min_ncc: 0.8,
            ncc_patch_px: 11,
            window_radius_px: 40.0,
            min_inlier_ratio: 0.5,
        }
    }
}

impl GuidedConfig {
    /// Checks the numbers make sense; the message names the bad field.
    pub fn validate(&self) -> Result<(), String> {
        if self.corners == 0 {
            return Err("guided corners must be at least 1".into());
        }
        if self.window_px < 3
            || self.window_px.is_multiple_of(2)
            || self.ncc_patch_px < 3
            || self.ncc_patch_px.is_multiple_of(2)
        {
            return Err(format!(
                "guided window_px = {} and ncc_patch_px = {} must be odd and at least 3",
                self.window_px, self.ncc_patch_px
            ));
        }
        if self.levels > 8 {
            return Err(format!("guided levels = {} (at most 8)", self.levels));
        }
        if !(self.smoothing_px.is_finite() && self.smoothing_px >= 0.0) {
            return Err(format!("guided smoothing_px = {} must be finite and not negative", self.smoothing_px));
        }
        let positive = [
            ("corner_quality", self.corner_quality),
            ("corner_spacing_px", self.corner_spacing_px),
            ("max_forward_backward_px", self.max_forward_backward_px),
            ("window_radius_px", self.window_radius_px),
        ];
        if let Some((name, v)) = positive.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
            return Err(format!("guided {name} = {v} must be finite and positive"));
        }
        for (name, v) in [("min_ncc", self.min_ncc), ("min_inlier_ratio", self.min_inlier_ratio)] {
            if !(v.is_finite() && (-1.0..=1.0).contains(&v)) {
                return Err(format!("guided {name} = {v} must be in [-1, 1]"));
            }
        }
        Ok(())
    }
}

/// What the estimator does with a request: the profile's settings on the full path, and guided
/// matching for frames with a prediction.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Pipeline {
    /// Which settings the full path tries, in order.
    pub profile: Profile,
    /// Guided matching for frames with a prediction.
    pub guided: GuidedConfig,
}

impl Pipeline {
    /// The pipeline before guided matching and `auto`: the default settings, full path always
    /// (`--profile default --no-guided`), for side-by-side benchmarks.
    pub fn full_default() -> Self {
        Pipeline { profile: Profile::Default, guided: GuidedConfig { enabled: false, ..GuidedConfig::default() } }
    }

    /// Checks every profile's settings and the guided settings; the message names the bad field.
    pub fn validate(&self) -> Result<(), String> {
        for p in self.profile.attempts() {
            EstimatorConfig::of_profile(*p).validate()?;
        }
        self.guided.validate()
    }
}
