//! Noise models of the simulated sensor and platform: pixel noise, stereo-like depth noise growing
//! with z², missing depth at discontinuities and on dark surfaces, illumination change, and motion
//! execution error. Each part is switched on by being `Some`; all draw from a caller-seeded RNG.

use nalgebra::{Isometry3, Vector3};
use rand::Rng;
use rand_distr::{Distribution, Normal, StandardNormal, UnitSphere};

/// Gaussian pixel noise, independent per channel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImageNoise {
    /// Standard deviation, grey levels. Default 1.5.
    pub sigma: f64,
}

/// Depth noise of a stereo camera: `sigma_z = k z²` (the ZED's error grows with depth squared).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthNoise {
    /// `k` per metre. Default 0.001: 1 mm at 1 m, 9 mm at 3 m.
    pub k_per_m: f64,
}

/// Where depth goes missing (reads 0).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DepthDropout {
    /// A pixel loses its depth when a 4-neighbour's depth differs by more than this fraction of
    /// the nearer one (or the neighbour has none). Default 0.03.
    pub edge_fraction: f64,
    /// A pixel loses its depth when its luminance (Rec. 601, grey levels) is below this. Default 12.
    pub dark_luminance: f64,
}

/// Execution error of each commanded motion, applied in the hand frame after the motion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionNoise {
    /// Up to this fraction of the commanded translation length and rotation angle, uniformly
    /// drawn, in a uniformly random direction / about a random axis. Default 0.005.
    pub fraction: f64,
    /// Resolution floor: Gaussian per axis, metres. Default 2e-5 (0.02 mm).
    pub translation_floor_m: f64,
    /// Resolution floor: Gaussian per rotation-vector axis, radians. Default 0.002 degrees.
    pub rotation_floor_rad: f64,
}

/// Lighting of every capture after the first: `out = gain * in + offset + gradient * (u / width - 1/2)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IlluminationChange {
    /// Default 1.15.
    pub gain: f64,
    /// Grey levels. Default -8.
    pub offset: f64,
    /// Grey levels across the image width, left to right. Default 20.
    pub gradient: f64,
}

/// Which noise the rig applies. `Default` turns everything on except the illumination change.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoiseConfig {
    /// Colour noise, `None` for none.
    pub image: Option<ImageNoise>,
    /// Depth noise, `None` for none.
    pub depth: Option<DepthNoise>,
    /// Missing depth readings, `None` for none.
    pub dropout: Option<DepthDropout>,
    /// Motion execution error, `None` for none.
    pub motion: Option<MotionNoise>,
    /// The illumination change of every frame after the first, `None` for none.
    pub illumination: Option<IlluminationChange>,
}

impl Default for ImageNoise {
    fn default() -> Self {
        ImageNoise { sigma: 1.5 }
    }
}

impl Default for DepthNoise {
    fn default() -> Self {
        DepthNoise { k_per_m: 0.001 }
    }
}

impl Default for DepthDropout {
    fn default() -> Self {
        DepthDropout { edge_fraction: 0.03, dark_luminance: 12.0 }
    }
}

impl Default for MotionNoise {
    fn default() -> Self {
        MotionNoise { fraction: 0.005, translation_floor_m: 2e-5, rotation_floor_rad: 0.002f64.to_radians() }
    }
}

impl Default for IlluminationChange {
    fn default() -> Self {
        IlluminationChange { gain: 1.15, offset: -8.0, gradient: 20.0 }
    }
}

impl Default for NoiseConfig {
    fn default() -> Self {
        NoiseConfig {
            image: Some(ImageNoise::default()),
            depth: Some(DepthNoise::default()),
            dropout: Some(DepthDropout::default()),
            motion: Some(MotionNoise::default()),
            illumination: None,
        }
    }
}

impl NoiseConfig {
    /// Everything off: exact renders and exact motions.
    pub fn none() -> Self {
        NoiseConfig { image: None, depth: None, dropout: None, motion: None, illumination: None }
    }
}

/// Depth in metres to raw units: `round(z * scale)`; no reading (z <= 0 or not finite) and values
/// over `u16::MAX` give 0.
pub fn quantise_depth(z_m: f64, scale: f64) -> u16 {
    let v = (z_m * scale).round();
    if z_m.is_finite() && z_m > 0.0 && v <= u16::MAX as f64 {
        v as u16
    } else {
        0
    }
}

pub(crate) fn apply_illumination(rgb: &mut [u8], width: usize, light: &IlluminationChange) {
    for (i, px) in rgb.chunks_exact_mut(3).enumerate() {
        let u = (i % width) as f64 / width as f64 - 0.5;
        let add = light.offset + light.gradient * u;
        for c in px {
            *c = (light.gain * *c as f64 + add).round().clamp(0.0, 255.0) as u8;
        }
    }
}

pub(crate) fn apply_image_noise(rgb: &mut [u8], noise: &ImageNoise, rng: &mut impl Rng) {
    let sigma = noise.sigma as f32;
    for c in rgb {
        let n: f32 = StandardNormal.sample(rng);
        *c = (*c as f32 + sigma * n).round().clamp(0.0, 255.0) as u8;
    }
}

fn luminance(px: &[u8]) -> f64 {
    0.299 * px[0] as f64 + 0.587 * px[1] as f64 + 0.114 * px[2] as f64
}

/// True depth (metres, 0 = none) to the raw u16 image with dropout and depth noise; `rgb` is the
/// image the camera saw (for the dark test).
pub(crate) fn sense_depth(
    depth: &[f32],
    rgb: &[u8],
    width: usize,
    scale: f64,
    noise: &NoiseConfig,
    rng: &mut impl Rng,
) -> Vec<u16> {
    let height = depth.len() / width;
    let at = |x: usize, y: usize| depth[y * width + x] as f64;
    let mut out = Vec::with_capacity(depth.len());
    for y in 0..height {
        for x in 0..width {
            let z = at(x, y);
            let dropped = noise.dropout.is_some_and(|d| {
                let jump = |n: f64| n <= 0.0 || (z - n).abs() > d.edge_fraction * z.min(n);
                let edge = (x > 0 && jump(at(x - 1, y)))
                    || (x + 1 < width && jump(at(x + 1, y)))
                    || (y > 0 && jump(at(x, y - 1)))
                    || (y + 1 < height && jump(at(x, y + 1)));
                let i = (y * width + x) * 3;
                edge || luminance(&rgb[i..i + 3]) < d.dark_luminance
            });
            if z <= 0.0 || dropped {
                out.push(0);
                continue;
            }
            let z_noisy = match noise.depth {
                Some(d) => {
                    let n: f64 = StandardNormal.sample(rng);
                    z + d.k_per_m * z * z * n
                }
                None => z,
            };
            out.push(quantise_depth(z_noisy, scale));
        }
    }
    out
}

/// The error transform `commanded_after_from_true_after` of one motion (see [`MotionNoise`]).
pub(crate) fn execution_error(motion: &Isometry3<f64>, noise: &MotionNoise, rng: &mut impl Rng) -> Isometry3<f64> {
    let mut unit = || Vector3::from(UnitSphere.sample(rng));
    let dir_t = unit();
    let dir_r = unit();
    let t = dir_t * (noise.fraction * motion.translation.vector.norm() * rng.random::<f64>());
    let r = dir_r * (noise.fraction * motion.rotation.angle() * rng.random::<f64>());
    let t = t + gaussian3(noise.translation_floor_m, rng);
    let r = r + gaussian3(noise.rotation_floor_rad, rng);
    Isometry3::new(t, r)
}

/// Three independent N(0, sigma²) draws; zero for a sigma that is not a valid deviation.
fn gaussian3(sigma: f64, rng: &mut impl Rng) -> Vector3<f64> {
    match Normal::new(0.0, sigma) {
        Ok(n) => Vector3::new(n.sample(rng), n.sample(rng), n.sample(rng)),
        Err(_) => Vector3::zeros(),
    }
}
