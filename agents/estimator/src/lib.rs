//! The acr estimator: relative camera pose of a current RGB-D frame against a reference image,
//! by ACR-D ([`Method::Epnp`](acr_protocol::Method)), ACR-B (five-point) or ACR-H (homography).
//!
//! Pipeline: the reference's keypoints are computed once ([`ReferenceFeatures::compute`], shared
//! through [`ReferenceCache`]); each [`estimate()`] detects on the current image with the same
//! detector, matches (ratio test + mutual check), then solves:
//! - `epnp`: matched current keypoints are back-projected with the current depth (sub-pixel
//!   bilinear lookup that refuses depth edges, undistorted with the current intrinsics) and posed
//!   against the reference pixels (reference intrinsics and distortion). The RANSAC minimal solver
//!   is **AP3P** rather than EPnP: EPnP on 5-6 point samples is unstable on near-planar, noisy
//!   samples, so at low inlier ratios its hypotheses are often wrong while AP3P's four-point
//!   samples are exact and cheap. The inliers are then refined with Levenberg-Marquardt
//!   (`solvePnPRefineLM`), re-selected at a tighter threshold and refined again.
//! - `five-point`: essential matrix (USAC_ACCURATE, whose local optimisation refits E on the
//!   inliers; RANSAC where it finds no model) on undistorted normalised points and `recoverPose`;
//!   rotation and unit translation direction.
//! - `homography`: homography (RANSAC) on normalised points, decomposed; the solution with the
//!   points in front of both cameras whose plane best fits the measured depth wins, and its
//!   translation is scaled by the plane distance (median of `n . X`).
//!
//! Failures are typed [`EstimateError`](acr_protocol::EstimateError)s, never a pose.
//!
//! Measured on TUM fr1_desk 0->1..8 (tests/tum.rs): default SIFT median 0.53 deg / 5.5 mm, worst
//! 1.04 deg / 17.2 mm; [`EstimatorConfig::fast`] (1000 ORB keypoints) median 0.80 deg / 11.7 mm
//! at about a tenth of the time (release, cached reference: ~20 ms against ~180 ms).
//! [`EstimatorConfig::low_texture`] serves strongly compressed, weakly textured images.

pub mod agent;
pub mod cache;
pub mod config;
pub mod depth;
pub mod estimate;
pub mod features;
pub mod geometry;
pub mod guided;
pub mod io;
pub mod lucas_kanade;
pub mod matching;
pub mod pipeline;
pub mod reference;
pub mod screen;
mod validation;

pub use cache::ReferenceCache;
pub use config::{Detector, EstimatorConfig, GuidedConfig, Pipeline, Profile};
pub use estimate::{estimate, estimate_with_inliers, Inliers};
pub use features::{Descriptors, DetectorSettings, Features, ReferenceFeatures};
pub use reference::Reference;
