//! Photometric normalisation robust to a spatial illumination change: per channel, the frame is
//! modelled as `gain(x, y) * reference + offset(x, y)` with gain and offset quadratic polynomials
//! over the image, fitted by iteratively reweighted least squares (Tukey's biweight), so that the
//! changed pixels, a minority, do not bend the fit. A global gain and offset would leave a
//! gradient of light as a false change; anything smoother than a quadratic is absorbed.

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

/// Terms of each polynomial: 1, u, v, u², uv, v² (u, v in -0.5..0.5 over the image).
const TERMS: usize = 6;
/// Every STEP-th pixel of every STEP-th row takes part in the fit.
const STEP: usize = 2;
const ITERATIONS: usize = 8;
/// Tukey's biweight constant (95% efficiency on Gaussian noise), in noise sigmas.
const TUKEY: f64 = 4.685;
/// Values this close to black or white are clipped and left out of the fit, grey levels.
const CLIPPED: f32 = 3.0;
/// Smallest noise sigma reported, grey levels: noise-free images still differ by rounding.
pub const SIGMA_FLOOR: f64 = 0.5;

/// The fitted illumination change and the residual noise, per channel (R, G, B).
#[derive(Clone, Debug, Serialize)]
pub struct Photometric {
    /// Coefficients of the gain polynomial, then of the offset polynomial, per channel.
    pub coefficients: [[f64; 2 * TERMS]; 3],
    /// Robust sigma of the residual (1.4826 x its median absolute value), grey levels.
    pub noise_sigma: [f64; 3],
    /// Pixels that took part in the fit.
    pub samples: usize,
}

fn terms(x: usize, y: usize, w: usize, h: usize) -> [f64; TERMS] {
    let u = (x as f64 + 0.5) / w as f64 - 0.5;
    let v = (y as f64 + 0.5) / h as f64 - 0.5;
    [1.0, u, v, u * u, u * v, v * v]
}

impl Photometric {
    /// Fits the model of `image` given `reference` (interleaved RGB as f32, `w x h`) over the
    /// pixels where `valid`.
    pub fn fit(reference: &[f32], image: &[f32], valid: &[bool], w: usize, h: usize) -> Photometric {
        let mut coefficients = [[0.0; 2 * TERMS]; 3];
        let mut noise_sigma = [SIGMA_FLOOR; 3];
        let mut samples = 0;
        for c in 0..3 {
            let mut rows = Vec::new();
            for y in (0..h).step_by(STEP) {
                for x in (0..w).step_by(STEP) {
                    let i = y * w + x;
                    let (r, f) = (reference[3 * i + c], image[3 * i + c]);
                    let clipped = |v: f32| !(CLIPPED..=255.0 - CLIPPED).contains(&v);
                    if valid[i] && !clipped(r) && !clipped(f) {
                        rows.push((terms(x, y, w, h), r as f64, f as f64));
                    }
                }
            }
            samples = samples.max(rows.len());
            if rows.len() < 4 * TERMS {
                // Too little to fit: the identity (gain 1, offset 0).
                coefficients[c][0] = 1.0;
                continue;
            }
            let mut weights = vec![1.0; rows.len()];
            let mut beta = DVector::<f64>::zeros(2 * TERMS);
            beta[0] = 1.0;
            for _ in 0..ITERATIONS {
                let mut ata = DMatrix::<f64>::zeros(2 * TERMS, 2 * TERMS);
                let mut atb = DVector::<f64>::zeros(2 * TERMS);
                let mut a = [0.0; 2 * TERMS];
                for ((t, r, f), wgt) in rows.iter().zip(&weights) {
                    if *wgt == 0.0 {
                        continue;
                    }
                    for k in 0..TERMS {
                        a[k] = t[k] * r;
                        a[TERMS + k] = t[k];
                    }
                    for i in 0..2 * TERMS {
                        atb[i] += wgt * a[i] * f;
                        for j in i..2 * TERMS {
                            ata[(i, j)] += wgt * a[i] * a[j];
                        }
                    }
                }
                for i in 0..2 * TERMS {
                    for j in 0..i {
                        ata[(i, j)] = ata[(j, i)];
                    }
                }
                let Some(solved) = ata.cholesky().map(|ch| ch.solve(&atb)) else { break };
                beta = solved;
                let residuals: Vec<f64> = rows.iter().map(|(t, r, f)| f - predict(beta.as_slice(), t, *r)).collect();
                let sigma = robust_sigma(&residuals).max(SIGMA_FLOOR);
                noise_sigma[c] = sigma;
                let cut = TUKEY * sigma;
                for (wgt, e) in weights.iter_mut().zip(&residuals) {
                    let z = e / cut;
                    *wgt = if z.abs() < 1.0 { (1.0 - z * z).powi(2) } else { 0.0 };
                }
            }
            coefficients[c].copy_from_slice(beta.as_slice());
        }
        Photometric { coefficients, noise_sigma, samples }
    }

    /// The reference as the frame's light would show it: interleaved RGB f32, `w x h`.
    pub fn relight(&self, reference: &[f32], w: usize, h: usize) -> Vec<f32> {
        let mut out = vec![0.0; reference.len()];
        for y in 0..h {
            for x in 0..w {
                let t = terms(x, y, w, h);
                let i = y * w + x;
                for c in 0..3 {
                    out[3 * i + c] = predict(&self.coefficients[c], &t, reference[3 * i + c] as f64) as f32;
                }
            }
        }
        out
    }
}

fn predict(beta: &[f64], t: &[f64; TERMS], r: f64) -> f64 {
    let (gain, offset): (f64, f64) =
        (0..TERMS).map(|k| (beta[k] * t[k], beta[TERMS + k] * t[k])).fold((0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1));
    gain * r + offset
}

/// 1.4826 times the median absolute value: the sigma of Gaussian noise, outliers ignored.
pub fn robust_sigma(values: &[f64]) -> f64 {
    let mut abs: Vec<f64> = values.iter().map(|v| v.abs()).collect();
    if abs.is_empty() {
        return 0.0;
    }
    let mid = abs.len() / 2;
    let (_, median, _) = abs.select_nth_unstable_by(mid, f64::total_cmp);
    1.4826 * *median
}
