//! Pixel scores of a change mask against the truth (the sim's truth masks, `acr_sim::truth`, in
//! `acr bench changes`).

use serde::Serialize;

/// Precision, recall, F1 and IoU of the flagged pixels; `None` where undefined (no truth to
/// find, or nothing flagged for precision). Fractions are of the whole image.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct PixelScores {
    /// Flagged pixels that changed, of all flagged.
    pub precision: Option<f64>,
    /// Changed pixels flagged, of all changed.
    pub recall: Option<f64>,
    /// Harmonic mean of precision and recall.
    pub f1: Option<f64>,
    /// Intersection over union of the flagged and the changed pixels.
    pub iou: Option<f64>,
    /// Pixels the truth says changed.
    pub changed_fraction_truth: f64,
    /// Flagged pixels the truth says did not change.
    pub false_change_fraction: f64,
    /// Flagged pixels.
    pub flagged_fraction: f64,
}

/// Scores `flagged` against `truth` (same length, row-major masks).
pub fn score(flagged: &[bool], truth: &[bool]) -> PixelScores {
    assert_eq!(flagged.len(), truth.len(), "masks of one image");
    let (mut tp, mut fp, mut fal) = (0usize, 0usize, 0usize);
    for (&f, &t) in flagged.iter().zip(truth) {
        match (f, t) {
            (true, true) => tp += 1,
            (true, false) => fp += 1,
            (false, true) => fal += 1,
            (false, false) => {}
        }
    }
    let n = flagged.len().max(1) as f64;
    let positives = tp + fal;
    let ratio = |a: usize, b: usize| (b > 0).then(|| a as f64 / b as f64);
    let (recall, f1, iou) = if positives == 0 {
        (None, None, None)
    } else {
        (ratio(tp, positives), ratio(2 * tp, 2 * tp + fp + fal), ratio(tp, tp + fp + fal))
    };
    PixelScores {
        precision: if positives == 0 { None } else { ratio(tp, tp + fp) },
        recall,
        f1,
        iou,
        changed_fraction_truth: positives as f64 / n,
        false_change_fraction: fp as f64 / n,
        flagged_fraction: (tp + fp) as f64 / n,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scores_count_what_they_say() {
        let truth = [true, true, false, false];
        let s = score(&[true, false, true, false], &truth);
        assert_eq!((s.precision, s.recall, s.f1, s.iou), (Some(0.5), Some(0.5), Some(0.5), Some(1.0 / 3.0)));
        assert_eq!((s.changed_fraction_truth, s.false_change_fraction), (0.5, 0.25));
        let none = score(&[false, true, false, false], &[false; 4]);
        assert_eq!((none.precision, none.f1, none.false_change_fraction), (None, None, 0.25));
        let missed = score(&[false; 4], &truth);
        assert_eq!((missed.precision, missed.recall, missed.f1), (None, Some(0.0), Some(0.0)));
    }
}
