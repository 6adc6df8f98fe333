//! Local displacement: where a part of the frame sits off the reference by more than alignment
//! leaves, it moved. Per pixel, one Lucas-Kanade step over a Gaussian window between the relit
//! reference and the aligned frame (grey, the mean of the channels), with a local brightness
//! offset as a third unknown so that what relighting leaves is not taken for motion, and how
//! many noise sigmas the shift explains (the drop of the window's residual it buys, in units of
//! the noise). Only the shift across the direction of the most gradient is measured: along an
//! edge, the texture's weak gradients would read noise and a changed edge profile as motion
//! (the aperture problem), so an edge moving along itself does not move.

use opencv::core::{Mat, Size, BORDER_REPLICATE};
use opencv::prelude::*;

use crate::pixels::neighbours;
use crate::ChangeError;

/// Sigma of the Gaussian window, px.
const WINDOW_SIGMA_PX: f64 = 1.5;
/// Regularisation of the normal equations, in squared grey levels per px² of window weight: a
/// direction with less gradient than this gets no shift.
const DAMPING: f32 = 1.0;

/// The shift of every pixel's neighbourhood from the reference to the frame across its edges
/// (along the direction in which its gradients are strongest), and its significance, row-major.
pub struct Shifts {
    /// Shift across, px (its sign follows the direction's, which is arbitrary).
    pub across: Vec<f32>,
    /// How far the shift stands out of the noise: the square root of the drop of the window's
    /// weighted squared residual it buys, in units of the noise of that residual (about 1 where
    /// nothing moved).
    pub sigmas: Vec<f32>,
}

impl Shifts {
    /// Per pixel: shifted by at least `min_px`, standing at least `min_sigmas` out of the noise.
    pub fn moved(&self, min_px: f32, min_sigmas: f32) -> Vec<bool> {
        self.across.iter().zip(&self.sigmas).map(|(d, s)| *s >= min_sigmas && d.abs() >= min_px).collect()
    }
}

/// Local shifts of `frame` against `reference` (interleaved RGB as f32, `w x h`, the frame
/// already aligned and the reference relit); `noise_sigma` per channel, grey levels. Pixels
/// outside `valid` get no shift.
pub fn local(
    reference: &[f32],
    frame: &[f32],
    valid: &[bool],
    w: usize,
    h: usize,
    noise_sigma: &[f64; 3],
) -> Result<Shifts, ChangeError> {
    let grey = |rgb: &[f32]| -> Vec<f32> { rgb.chunks_exact(3).map(|p| (p[0] + p[1] + p[2]) / 3.0).collect() };
    let (r, f) = (grey(reference), grey(frame));
    let at = |img: &[f32], x: usize, y: usize| img[y * w + x];
    // Products of the symmetric gradient (of the mean of both images) and the difference.
    let n = w * h;
    let mut products: [Vec<f32>; 9] = std::array::from_fn(|_| vec![0.0; n]);
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            if !valid[i] {
                continue;
            }
            let [xl, xr, yu, yd] = neighbours(x, y, w, h);
            let mean = |x, y| 0.5 * (at(&r, x, y) + at(&f, x, y));
            let gx = (mean(xr, y) - mean(xl, y)) / (xr - xl).max(1) as f32;
            let gy = (mean(x, yd) - mean(x, yu)) / (yd - yu).max(1) as f32;
            let e = f[i] - r[i];
            // [gx gy 1]^T [gx gy 1] and [gx gy 1]^T e.
            for (k, v) in [gx * gx, gx * gy, gy * gy, gx, gy, 1.0, gx * e, gy * e, e].into_iter().enumerate() {
                products[k][i] = v;
            }
        }
    }
    let sums: Vec<Vec<f32>> = products.iter().map(|p| window(p, w, h)).collect::<Result<_, _>>()?;
    let grey_sigma = (noise_sigma.iter().map(|s| s * s).sum::<f64>()).sqrt() / 3.0;
    // The difference of two pixels has twice the variance; the window's effective number of
    // pixels is 4 pi sigma² (a normalised Gaussian's weights sum to one, their squares to
    // 1 / (4 pi sigma²)).
    let effective = 4.0 * std::f64::consts::PI * WINDOW_SIGMA_PX * WINDOW_SIGMA_PX;
    let chi_scale = (effective / (2.0 * grey_sigma * grey_sigma)) as f32;
    let mut out = Shifts { across: vec![0.0; n], sigmas: vec![0.0; n] };
    for i in 0..n {
        let s = |k: usize| sums[k][i];
        if !valid[i] || s(5) <= f32::EPSILON {
            continue;
        }
        // The local offset eliminated: the normal equations of the shift alone, then their
        // direction of the most gradient.
        let (o, bo) = (s(5), s(8));
        let cross = s(1) - s(3) * s(4) / o;
        let a = nalgebra::Matrix2::new(s(0) - s(3) * s(3) / o, cross, cross, s(2) - s(4) * s(4) / o);
        let b = nalgebra::Vector2::new(s(6) - s(3) * bo / o, s(7) - s(4) * bo / o);
        let eigen = a.symmetric_eigen();
        let most = if eigen.eigenvalues[0] >= eigen.eigenvalues[1] { 0 } else { 1 };
        let c = eigen.eigenvectors.column(most).dot(&b);
        let l = eigen.eigenvalues[most].max(0.0) + DAMPING;
        // The frame is the reference shifted by d: f(x) = r(x - d) ≈ r(x) - g·d, so e = -g·d + o.
        out.across[i] = -c / l;
        out.sigmas[i] = (c * c / l * chi_scale).sqrt();
    }
    Ok(out)
}

fn window(values: &[f32], w: usize, h: usize) -> Result<Vec<f32>, ChangeError> {
    let m = Mat::new_rows_cols_with_data(h as i32, w as i32, values)?;
    let mut out = Mat::default();
    opencv::imgproc::gaussian_blur(&m, &mut out, Size::new(0, 0), WINDOW_SIGMA_PX, WINDOW_SIGMA_PX, BORDER_REPLICATE)?;
    Ok(out.data_typed::<f32>()?.to_vec())
}
