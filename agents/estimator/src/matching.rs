//! Descriptor matching: k=2 nearest neighbours with Lowe's ratio test, optionally kept only when
//! the match is also the reference keypoint's best (mutual check). Many float (SIFT) descriptors
//! go through FLANN's randomized k-d trees by default, fewer and binary (ORB) ones through brute
//! force. The reference's k-d trees are built once per reference ([`ReferenceIndex`]).

use acr_protocol::sync::lock;
use std::sync::{Mutex, OnceLock};

use opencv::core::{no_array, DMatch, Ptr, Vector, NORM_HAMMING, NORM_L2};
use opencv::features2d::{BFMatcher, DescriptorMatcher, FlannBasedMatcher};
use opencv::flann::{IndexParams, KDTreeIndexParams, SearchParams};
use opencv::prelude::*;

use crate::config::Matcher;
use crate::features::Descriptors;

/// Seed of OpenCV's per-thread random generator before each FLANN match, so that the randomized
/// trees, and the estimate, depend on the images only (a replayed job gives the same estimates).
const FLANN_SEED: i32 = 0x0ac2;

/// FLANN's randomized k-d trees over a reference's float descriptors, built on first use (seeded,
/// so they are the trees a per-call build would make) and then shared by every estimate against
/// that reference. The matcher is mutable in OpenCV's API, hence the lock: estimates against the
/// same reference match one at a time (they are usually one rig's, one at a time anyway).
#[derive(Default)]
pub struct ReferenceIndex {
    trees: OnceLock<Result<Mutex<FlannBasedMatcher>, String>>,
}

impl std::fmt::Debug for ReferenceIndex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ReferenceIndex").field("built", &self.trees.get().is_some()).finish()
    }
}

impl ReferenceIndex {
    fn matcher(&self, reference: &Descriptors, trees: u32, checks: u32) -> opencv::Result<&Mutex<FlannBasedMatcher>> {
        let built = self.trees.get_or_init(|| {
            let build = || -> opencv::Result<FlannBasedMatcher> {
                let mut matcher = flann_matcher(trees, checks)?;
                // An owned copy: the matcher keeps what it is given.
                reference.with_mat(|m| FlannBasedMatcherTrait::add(&mut matcher, &m.try_clone()?))?;
                opencv::core::set_rng_seed(FLANN_SEED)?;
                FlannBasedMatcherTrait::train(&mut matcher)?;
                Ok(matcher)
            };
            build().map(Mutex::new).map_err(|e| e.to_string())
        });
        built.as_ref().map_err(|e| opencv::Error::new(opencv::core::StsError, format!("FLANN index: {e}")))
    }
}

fn flann_matcher(trees: u32, checks: u32) -> opencv::Result<FlannBasedMatcher> {
    let index: Ptr<IndexParams> = Ptr::new(KDTreeIndexParams::new(trees as i32)?).into();
    let search = Ptr::new(SearchParams::new_1(checks as i32, 0.0, true)?);
    FlannBasedMatcher::new(&index, &search)
}

/// A putative correspondence: index into the current and the reference keypoints.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Match {
    /// Index into the current keypoints.
    pub current: usize,
    /// Index into the reference keypoints.
    pub reference: usize,
    /// Descriptor distance (L2 or Hamming).
    pub distance: f32,
}

/// Matches current descriptors against the reference's. Descriptor kinds must agree (the current
/// image is always described with the reference's detector settings).
pub fn match_descriptors(
    current: &Descriptors,
    reference: &Descriptors,
    ratio: f64,
    mutual_check: bool,
    kind: Matcher,
) -> opencv::Result<Vec<Match>> {
    let norm = match (current, reference) {
        (Descriptors::Float { .. }, Descriptors::Float { .. }) => NORM_L2,
        (Descriptors::Binary { .. }, Descriptors::Binary { .. }) => NORM_HAMMING,
        _ => return Err(opencv::Error::new(opencv::core::StsBadArg, "descriptor kinds differ")),
    };
    if current.rows() == 0 || reference.rows() == 0 {
        return Ok(Vec::new());
    }
    let matcher: Ptr<DescriptorMatcher> = match kind {
        Matcher::Flann { trees, checks, above }
            if norm == NORM_L2 && (current.rows() as u64).saturating_mul(reference.rows() as u64) > above =>
        {
            opencv::core::set_rng_seed(FLANN_SEED)?;
            Ptr::new(flann_matcher(trees, checks)?).into()
        }
        _ => BFMatcher::create(norm, false)?.into(),
    };
    let mut knn = Vector::<Vector<DMatch>>::new();
    current.with_mat(|cur| {
        reference.with_mat(|refm| matcher.knn_train_match(cur, refm, &mut knn, 2, &no_array(), false))
    })?;
    let mut matches = ratio_test(&knn, ratio);
    if mutual_check {
        let mut back = Vector::<DMatch>::new();
        reference.with_mat(|refm| current.with_mat(|cur| matcher.train_match(refm, cur, &mut back, &no_array())))?;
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

/// [`match_descriptors`] with the reference's k-d trees from `index` (built on first use) when
/// FLANN is chosen: the same matches, without rebuilding the reference's trees per frame. The
/// mutual check then searches the current descriptors only for the reference descriptors that
/// matched (the check needs no others).
pub fn match_with_index(
    current: &Descriptors,
    reference: &Descriptors,
    index: &ReferenceIndex,
    ratio: f64,
    mutual_check: bool,
    kind: Matcher,
) -> opencv::Result<Vec<Match>> {
    let Matcher::Flann { trees, checks, above } = kind else {
        return match_descriptors(current, reference, ratio, mutual_check, kind);
    };
    let float = matches!((current, reference), (Descriptors::Float { .. }, Descriptors::Float { .. }));
    let pairs = (current.rows() as u64).saturating_mul(reference.rows() as u64);
    if !float || pairs <= above || current.rows() == 0 || reference.rows() == 0 {
        return match_descriptors(current, reference, ratio, mutual_check, kind);
    }
    let mut knn = Vector::<Vector<DMatch>>::new();
    {
        let mut matcher = lock(index.matcher(reference, trees, checks)?);
        current.with_mat(|cur| matcher.knn_match(cur, &mut knn, 2, &no_array(), false))?;
    }
    let mut matches = ratio_test(&knn, ratio);
    if mutual_check && !matches.is_empty() {
        let mut wanted: Vec<usize> = matches.iter().map(|m| m.reference).filter(|&r| r < reference.rows()).collect();
        wanted.sort_unstable();
        wanted.dedup();
        let Descriptors::Float { cols, data } = reference else {
            return Ok(matches);
        };
        let rows: Vec<f32> =
            wanted.iter().filter_map(|&r| data.get(r * cols..(r + 1) * cols)).flatten().copied().collect();
        let queries = Descriptors::Float { cols: *cols, data: rows };
        opencv::core::set_rng_seed(FLANN_SEED)?;
        let back_matcher = flann_matcher(trees, checks)?;
        let mut back = Vector::<DMatch>::new();
        queries.with_mat(|q| current.with_mat(|cur| back_matcher.train_match(q, cur, &mut back, &no_array())))?;
        let mut best_current = vec![usize::MAX; reference.rows()];
        for m in back.iter() {
            let r = usize::try_from(m.query_idx).ok().and_then(|i| wanted.get(i));
            if let (Some(slot), Ok(c)) = (r.and_then(|&r| best_current.get_mut(r)), usize::try_from(m.train_idx)) {
                *slot = c;
            }
        }
        matches.retain(|m| best_current.get(m.reference) == Some(&m.current));
    }
    Ok(matches)
}

fn ratio_test(knn: &Vector<Vector<DMatch>>, ratio: f64) -> Vec<Match> {
    knn.iter()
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
        .collect()
}

/// `rows` SIFT-like descriptors (128 values in 0..255 from a fixed pseudo-random sequence) as the
/// reference, and the same ones in reverse order with uniform noise of +-`noise` as the current
/// image, as a second view of the same keypoints would give: (current, reference). For tests and
/// benchmarks of the matchers.
#[doc(hidden)]
pub fn descriptor_pair(rows: usize, noise: u64) -> (Descriptors, Descriptors) {
    let cols = 128;
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let reference: Vec<f32> = (0..rows * cols).map(|_| (next() % 256) as f32).collect();
    let mut current = Vec::with_capacity(rows * cols);
    for r in (0..rows).rev() {
        let row = &reference[r * cols..(r + 1) * cols];
        current.extend(row.iter().map(|v| v + (next() % (2 * noise + 1)) as f32 - noise as f32));
    }
    (Descriptors::Float { cols, data: current }, Descriptors::Float { cols, data: reference })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 1500 descriptors; current row i is reference row `order[i]`.
    fn pair(noise: u64) -> (Descriptors, Descriptors, Vec<usize>) {
        let (current, reference) = descriptor_pair(1500, noise);
        (current, reference, (0..1500).rev().collect())
    }

    #[test]
    fn flann_finds_what_brute_force_finds() {
        let (current, reference, order) = pair(4);
        let exact = match_descriptors(&current, &reference, 0.75, true, Matcher::BruteForce).unwrap();
        assert_eq!(exact.len(), order.len(), "distinct descriptors all match exactly");
        assert!(exact.iter().all(|m| order[m.current] == m.reference));
        let flann = ALWAYS_FLANN;
        let approx = match_descriptors(&current, &reference, 0.75, true, flann).unwrap();
        // Approximate search may miss a neighbour, but what it returns must be right, and 32
        // checks over 4 trees find nearly all of these well-separated neighbours.
        assert!(approx.iter().all(|m| order[m.current] == m.reference), "no wrong match");
        assert!(approx.len() * 100 >= exact.len() * 95, "{} of {}", approx.len(), exact.len());
    }

    /// The default trees and checks, used whatever the keypoint counts.
    const ALWAYS_FLANN: Matcher = Matcher::Flann { trees: 4, checks: 32, above: 0 };

    /// Descriptor noise at which 32 checks over 4 trees miss a few percent of the neighbours.
    const PAIR_NOISE: u64 = 90;

    /// Noisy enough that the approximate search misses some neighbours: which ones depends on
    /// the random trees, and the trees only on the seed, so every run finds the same matches.
    #[test]
    fn flann_matches_repeat_themselves() {
        let (current, reference, _) = pair(PAIR_NOISE);
        let first = match_descriptors(&current, &reference, 0.9, false, ALWAYS_FLANN).unwrap();
        let exact = match_descriptors(&current, &reference, 0.9, false, Matcher::BruteForce).unwrap();
        assert!(first.len() < exact.len(), "the search must miss some for this test to mean anything");
        for run in 0..4 {
            let again = match_descriptors(&current, &reference, 0.9, false, ALWAYS_FLANN).unwrap();
            assert!(again == first, "run {run}: {} matches, the first run {}", again.len(), first.len());
        }
    }

    #[test]
    fn few_keypoints_are_matched_exactly_by_default() {
        let (current, reference, _) = pair(PAIR_NOISE);
        // 1500 x 1500 pairs is below the default threshold: brute force, exact.
        let default = match_descriptors(&current, &reference, 0.9, false, Matcher::default()).unwrap();
        assert_eq!(default, match_descriptors(&current, &reference, 0.9, false, Matcher::BruteForce).unwrap());
    }
}
