//! Descriptor matching: brute force k=2 nearest neighbours with Lowe's ratio test, optionally
//! kept only when the match is also the reference keypoint's best (mutual check).

use opencv::core::{no_array, DMatch, Vector, NORM_HAMMING, NORM_L2};
use opencv::features2d::BFMatcher;
use opencv::prelude::*;

use crate::features::Descriptors;

/// A putative correspondence: index into the current and the reference keypoints.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Match {
    pub current: usize,
    pub reference: usize,
    pub distance: f32,
}

/// Matches current descriptors against the reference's. Descriptor kinds must agree (the current
/// image is always described with the reference's detector settings).
pub fn match_descriptors(
    current: &Descriptors,
    reference: &Descriptors,
    ratio: f64,
    mutual_check: bool,
) -> opencv::Result<Vec<Match>> {
    let norm = match (current, reference) {
        (Descriptors::Float { .. }, Descriptors::Float { .. }) => NORM_L2,
        (Descriptors::Binary { .. }, Descriptors::Binary { .. }) => NORM_HAMMING,
        _ => {
            return Err(opencv::Error::new(
                opencv::core::StsBadArg,
                "descriptor kinds differ",
            ))
        }
    };
    if current.rows() == 0 || reference.rows() == 0 {
        return Ok(Vec::new());
    }
    let matcher = BFMatcher::create(norm, false)?;
    let mut knn = Vector::<Vector<DMatch>>::new();
    current.with_mat(|cur| {
        reference
            .with_mat(|refm| matcher.knn_train_match(cur, refm, &mut knn, 2, &no_array(), false))
    })?;
    let mut matches: Vec<Match> = knn
        .iter()
        .filter_map(|pair| {
            let best = pair.get(0).ok()?;
            // A lone neighbour (reference with one keypoint) has nothing to be distinct from.
            let second = pair.get(1).ok()?;
            (f64::from(best.distance) < ratio * f64::from(second.distance)).then_some(Match {
                current: usize::try_from(best.query_idx).ok()?,
                reference: usize::try_from(best.train_idx).ok()?,
                distance: best.distance,
            })
        })
        .collect();
    if mutual_check {
        let mut back = Vector::<DMatch>::new();
        reference.with_mat(|refm| {
            current.with_mat(|cur| matcher.train_match(refm, cur, &mut back, &no_array()))
        })?;
        let mut best_current = vec![usize::MAX; reference.rows()];
        for m in back.iter() {
            if let (Ok(r), Ok(c)) = (usize::try_from(m.query_idx), usize::try_from(m.train_idx)) {
                if let Some(slot) = best_current.get_mut(r) {
                    *slot = c;
                }
            }
        }
        matches.retain(|m| best_current.get(m.reference) == Some(&m.current));
    }
    Ok(matches)
}
