//! Sub-pixel depth lookup: bilinear over the valid neighbours of a keypoint, refusing samples that
//! straddle a depth edge (where interpolating would invent a point between two surfaces).

use acr_protocol::DepthImage;

/// Below this total bilinear weight of valid neighbours the plain mean of them is used instead
/// (the keypoint sits almost exactly on a missing pixel).
const MIN_BILINEAR_WEIGHT: f64 = 1e-6;

/// How depth readings are turned into metres and which are trusted.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthSampling {
    /// Valid neighbours may differ by at most this fraction of the nearest one.
    pub edge_ratio: f64,
    /// Readings nearer than this are missing, metres.
    pub min_m: f64,
    /// Readings farther than this are missing, metres.
    pub max_m: f64,
    /// Multiplier on every reading.
    pub correction: f64,
}

/// Depth in metres at sub-pixel `(u, v)` (OpenCV convention: pixel centres at integers), or
/// `None` without a trustworthy reading. The image must have been validated.
pub fn sample(depth: &DepthImage, u: f64, v: f64, s: &DepthSampling) -> Option<f64> {
    if !(u.is_finite() && v.is_finite()) {
        return None;
    }
    let (w, h) = (depth.width as i64, depth.height as i64);
    let (x0, y0) = (u.floor(), v.floor());
    let (ax, ay) = (u - x0, v - y0);
    let (x0, y0) = (x0 as i64, y0 as i64);
    let mut sum = 0.0;
    let mut weight = 0.0;
    let mut plain = 0.0;
    let mut count = 0u32;
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for (dx, dy, wgt) in
        [(0, 0, (1.0 - ax) * (1.0 - ay)), (1, 0, ax * (1.0 - ay)), (0, 1, (1.0 - ax) * ay), (1, 1, ax * ay)]
    {
        let (x, y) = (x0 + dx, y0 + dy);
        if x < 0 || y < 0 || x >= w || y >= h {
            continue;
        }
        let Some(d) = depth.metres(x as u32, y as u32) else {
            continue;
        };
        let d = d * s.correction;
        if !(d >= s.min_m && d <= s.max_m) {
            continue;
        }
        lo = lo.min(d);
        hi = hi.max(d);
        sum += wgt * d;
        weight += wgt;
        plain += d;
        count += 1;
    }
    if count == 0 || hi - lo > s.edge_ratio * lo {
        return None;
    }
    Some(if weight > MIN_BILINEAR_WEIGHT { sum / weight } else { plain / count as f64 })
}

#[cfg(test)]
mod tests {
    use super::*;

    const S: DepthSampling = DepthSampling { edge_ratio: 0.03, min_m: 0.1, max_m: 10.0, correction: 1.0 };

    fn img(values: &[u16]) -> DepthImage {
        DepthImage::from_values(2, 2, 1000.0, values)
    }

    #[test]
    fn bilinear_between_valid_neighbours() {
        let d = img(&[1000, 1010, 1000, 1010]);
        let z = sample(&d, 0.5, 0.5, &S).expect("valid");
        assert!((z - 1.005).abs() < 1e-9, "{z}");
    }

    #[test]
    fn missing_neighbours_are_skipped_and_edges_refused() {
        let d = img(&[1000, 0, 1000, 0]);
        assert!((sample(&d, 0.5, 0.5, &S).expect("valid") - 1.0).abs() < 1e-9);
        let edge = img(&[1000, 2000, 1000, 2000]);
        assert_eq!(sample(&edge, 0.5, 0.5, &S), None);
        assert_eq!(sample(&img(&[0; 4]), 0.5, 0.5, &S), None);
        assert_eq!(sample(&edge, -5.0, 0.5, &S), None);
        assert_eq!(sample(&edge, f64::NAN, 0.5, &S), None);
    }
}
