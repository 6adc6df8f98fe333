//! Procedural textures: multi-scale value noise under random discs, rings, rectangles, lines,
//! checker fragments and text-like print, all drawn from a seed. Rich in corners and blobs at every
//! scale for SIFT/ORB, and aperiodic so that matches are unambiguous.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Smallest value-noise wavelength, texels: finer detail would alias at the default viewpoints.
const MIN_WAVELENGTH: f32 = 3.0;
/// Amplitude ratio between successive noise octaves (wavelength halves each octave).
const PERSISTENCE: f32 = 0.75;
/// Shape, text and checker counts are given per this many texels.
const DENSITY_AREA: f32 = 10_000.0;
/// Darkest ink of print, grey levels: above the default dark-dropout threshold after shading.
const MIN_INK: f32 = 30.0;

/// How a surface looks; the seed fills in the details.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Style {
    /// Mean colour, RGB grey levels.
    pub base: [f32; 3],
    /// Amplitude of the coarsest noise octave, grey levels.
    pub contrast: f32,
    /// Discs, rings, rectangles and lines per [`DENSITY_AREA`] texels.
    pub shapes: f32,
    /// Text blocks and checker fragments per [`DENSITY_AREA`] texels.
    pub print: f32,
}

/// An RGB8 texture (stored with a padding byte for aligned fetches), texel centres at integers.
pub(crate) struct Texture {
    width: usize,
    height: usize,
    texels: Vec<[u8; 4]>,
}

impl Texture {
    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    /// Bilinear sample at texel coordinates (texel `(i, j)` is centred on `(i, j)`), clamped at the
    /// borders. Returns RGB grey levels.
    #[inline]
    pub fn sample(&self, x: f32, y: f32) -> [f32; 3] {
        let max_x = (self.width - 1) as f32;
        let max_y = (self.height - 1) as f32;
        let x = x.clamp(0.0, max_x);
        let y = y.clamp(0.0, max_y);
        let x0 = (x as usize).min(self.width.saturating_sub(2));
        let y0 = (y as usize).min(self.height.saturating_sub(2));
        let x1 = (x0 + 1).min(self.width - 1);
        let y1 = (y0 + 1).min(self.height - 1);
        let fx = x - x0 as f32;
        let fy = y - y0 as f32;
        let row0 = y0 * self.width;
        let row1 = y1 * self.width;
        let t00 = self.texels[row0 + x0];
        let t10 = self.texels[row0 + x1];
        let t01 = self.texels[row1 + x0];
        let t11 = self.texels[row1 + x1];
        let w00 = (1.0 - fx) * (1.0 - fy);
        let w10 = fx * (1.0 - fy);
        let w01 = (1.0 - fx) * fy;
        let w11 = fx * fy;
        let mut out = [0.0; 3];
        for (c, o) in out.iter_mut().enumerate() {
            *o = w00 * t00[c] as f32 + w10 * t10[c] as f32 + w01 * t01[c] as f32 + w11 * t11[c] as f32;
        }
        out
    }

    /// A `width` x `height` texture in `style`, fully determined by `seed`.
    pub fn generate(width: usize, height: usize, seed: u64, style: &Style) -> Texture {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut canvas = Canvas { width, height, rgb: vec![style.base; width * height] };
        canvas.add_noise(&mut rng, style.contrast);
        let area = (width * height) as f32 / DENSITY_AREA;
        let n_shapes = poisson_like(&mut rng, style.shapes * area);
        for _ in 0..n_shapes {
            canvas.add_shape(&mut rng);
        }
        let n_print = poisson_like(&mut rng, style.print * area);
        for _ in 0..n_print {
            if rng.random_bool(0.7) {
                canvas.add_text(&mut rng);
            } else {
                canvas.add_checker(&mut rng);
            }
        }
        // A last fine octave over the shapes so that no drawn region is perfectly flat.
        canvas.add_octave(&mut rng, MIN_WAVELENGTH * 2.0, 0.15 * style.contrast);
        let texels = canvas
            .rgb
            .iter()
            .map(|c| [to_u8(c[0]), to_u8(c[1]), to_u8(c[2]), 0])
            .collect();
        Texture { width, height, texels }
    }
}

fn to_u8(v: f32) -> u8 {
    // Round half up; the cast saturates at 0 and 255.
    (v + 0.5) as u8
}

/// Rounds a mean count randomly up or down, so that small areas still get shapes sometimes.
fn poisson_like(rng: &mut ChaCha8Rng, mean: f32) -> usize {
    let base = mean.floor();
    base as usize + usize::from(rng.random::<f32>() < mean - base)
}

fn random_colour(rng: &mut ChaCha8Rng, lo: f32, hi: f32) -> [f32; 3] {
    [rng.random_range(lo..hi), rng.random_range(lo..hi), rng.random_range(lo..hi)]
}

fn smoothstep(t: f32) -> f32 {
    t * t * (3.0 - 2.0 * t)
}

/// Anti-aliased coverage of a texel centre at signed distance `d` (texels, negative inside).
fn coverage(d: f32) -> f32 {
    (0.5 - d).clamp(0.0, 1.0)
}

/// Signed distance to an axis-aligned box of half sizes `(hx, hy)` centred at the origin.
fn box_sdf(x: f32, y: f32, hx: f32, hy: f32) -> f32 {
    let dx = x.abs() - hx;
    let dy = y.abs() - hy;
    let outside = (dx.max(0.0).powi(2) + dy.max(0.0).powi(2)).sqrt();
    outside + dx.max(dy).min(0.0)
}

struct Canvas {
    width: usize,
    height: usize,
    rgb: Vec<[f32; 3]>,
}

impl Canvas {
    /// Octaves from half the larger side down to [`MIN_WAVELENGTH`], each with its own tint.
    fn add_noise(&mut self, rng: &mut ChaCha8Rng, contrast: f32) {
        let mut wavelength = 0.5 * self.width.max(self.height) as f32;
        let mut amplitude = contrast;
        while wavelength >= MIN_WAVELENGTH {
            self.add_octave(rng, wavelength, amplitude);
            wavelength *= 0.5;
            amplitude *= PERSISTENCE;
        }
    }

    /// One octave of value noise: a random lattice with spacing `wavelength`, smoothly interpolated.
    fn add_octave(&mut self, rng: &mut ChaCha8Rng, wavelength: f32, amplitude: f32) {
        let gw = (self.width as f32 / wavelength).ceil() as usize + 2;
        let gh = (self.height as f32 / wavelength).ceil() as usize + 2;
        let lattice: Vec<f32> = (0..gw * gh).map(|_| rng.random_range(-1.0..1.0)).collect();
        let tint = [
            1.0 + rng.random_range(-0.4..0.4),
            1.0 + rng.random_range(-0.4..0.4),
            1.0 + rng.random_range(-0.4..0.4),
        ];
        let phase_x: f32 = rng.random();
        let phase_y: f32 = rng.random();
        let columns: Vec<(usize, f32)> = (0..self.width)
            .map(|x| {
                let g = x as f32 / wavelength + phase_x;
                (g as usize, smoothstep(g.fract()))
            })
            .collect();
        for y in 0..self.height {
            let g = y as f32 / wavelength + phase_y;
            let (gy, wy) = (g as usize, smoothstep(g.fract()));
            let r0 = &lattice[gy * gw..(gy + 1) * gw];
            let r1 = &lattice[(gy + 1) * gw..(gy + 2) * gw];
            let row = &mut self.rgb[y * self.width..(y + 1) * self.width];
            for (px, &(gx, wx)) in row.iter_mut().zip(&columns) {
                let top = r0[gx] + wx * (r0[gx + 1] - r0[gx]);
                let bottom = r1[gx] + wx * (r1[gx + 1] - r1[gx]);
                let v = amplitude * (top + wy * (bottom - top));
                for c in 0..3 {
                    px[c] += v * tint[c];
                }
            }
        }
    }

    /// Blends `colour` with opacity `alpha` into every texel of the box `[x0, x1] x [y0, y1]` where
    /// `sdf` (signed distance in texels, negative inside) covers it.
    fn stamp(
        &mut self,
        (x0, y0, x1, y1): (f32, f32, f32, f32),
        alpha: f32,
        mut colour_at: impl FnMut(f32, f32) -> Option<(f32, [f32; 3])>,
    ) {
        let xa = x0.floor().max(0.0) as usize;
        let ya = y0.floor().max(0.0) as usize;
        let xb = (x1.ceil().max(0.0) as usize).min(self.width);
        let yb = (y1.ceil().max(0.0) as usize).min(self.height);
        for y in ya..yb {
            for x in xa..xb {
                if let Some((d, colour)) = colour_at(x as f32, y as f32) {
                    let a = alpha * coverage(d);
                    if a > 0.0 {
                        let px = &mut self.rgb[y * self.width + x];
                        for c in 0..3 {
                            px[c] += a * (colour[c] - px[c]);
                        }
                    }
                }
            }
        }
    }

    fn random_point(&self, rng: &mut ChaCha8Rng) -> (f32, f32) {
        (rng.random_range(0.0..self.width as f32), rng.random_range(0.0..self.height as f32))
    }

    /// Log-uniform size between a few texels and a quarter of the larger side.
    fn random_size(&self, rng: &mut ChaCha8Rng) -> f32 {
        let max = (0.25 * self.width.max(self.height) as f32).max(3.0);
        (rng.random_range(1.0f32.ln()..max.ln())).exp() + 1.0
    }

    fn add_shape(&mut self, rng: &mut ChaCha8Rng) {
        let (cx, cy) = self.random_point(rng);
        let size = self.random_size(rng);
        let colour = random_colour(rng, 25.0, 235.0);
        let alpha = rng.random_range(0.5..1.0);
        let bbox = (cx - size - 1.0, cy - size - 1.0, cx + size + 1.0, cy + size + 1.0);
        match rng.random_range(0..4) {
            0 => self.stamp(bbox, alpha, |x, y| {
                Some((((x - cx).powi(2) + (y - cy).powi(2)).sqrt() - size, colour))
            }),
            1 => {
                let half_width = rng.random_range(0.6..(0.3 * size).max(0.7));
                self.stamp(bbox, alpha, |x, y| {
                    let r = ((x - cx).powi(2) + (y - cy).powi(2)).sqrt();
                    Some(((r - size + half_width).abs() - half_width, colour))
                })
            }
            2 => {
                let (s, c) = rng.random_range(0.0..std::f32::consts::PI).sin_cos();
                let hx = size;
                let hy = size * rng.random_range(0.15..1.0);
                self.stamp(bbox, alpha, |x, y| {
                    let (dx, dy) = (x - cx, y - cy);
                    Some((box_sdf(c * dx + s * dy, -s * dx + c * dy, hx, hy), colour))
                })
            }
            _ => {
                let (s, c) = rng.random_range(0.0..std::f32::consts::PI).sin_cos();
                let half_width = rng.random_range(0.5..(0.08 * size).max(0.6));
                self.stamp(bbox, alpha, |x, y| {
                    let (dx, dy) = (x - cx, y - cy);
                    let along = (c * dx + s * dy).clamp(-size, size);
                    let d = ((dx - along * c).powi(2) + (dy - along * s).powi(2)).sqrt();
                    Some((d - half_width, colour))
                })
            }
        }
    }

    /// A small rotated patch of a checkerboard: a few cells only, so it stays locally distinctive.
    fn add_checker(&mut self, rng: &mut ChaCha8Rng) {
        let (cx, cy) = self.random_point(rng);
        let cell = rng.random_range(2.0..(0.03 * self.width.max(self.height) as f32).max(2.5));
        let hx = cell * rng.random_range(1.5..4.0);
        let hy = cell * rng.random_range(1.5..4.0);
        let (s, c) = rng.random_range(0.0..std::f32::consts::PI).sin_cos();
        let dark = random_colour(rng, MIN_INK, 90.0);
        let light = random_colour(rng, 170.0, 240.0);
        let r = hx.hypot(hy) + 1.0;
        self.stamp((cx - r, cy - r, cx + r, cy + r), 1.0, |x, y| {
            let (dx, dy) = (x - cx, y - cy);
            let (lx, ly) = (c * dx + s * dy, -s * dx + c * dy);
            let parity = ((lx / cell).floor() + (ly / cell).floor()) as i64 & 1;
            Some((box_sdf(lx, ly, hx, hy), if parity == 0 { dark } else { light }))
        });
    }

    /// Lines of "words" whose glyphs are one to three random strokes: print-like blobs and corners.
    fn add_text(&mut self, rng: &mut ChaCha8Rng) {
        let line_height = rng.random_range(4.0..(0.04 * self.width.max(self.height) as f32).max(5.0));
        let (x_start, mut y) = self.random_point(rng);
        let ink = random_colour(rng, MIN_INK, 110.0);
        let lines = rng.random_range(1..8);
        let line_length = rng.random_range(3.0..40.0) * line_height;
        let glyph = 0.6 * line_height;
        let stroke = (0.14 * line_height).max(0.8);
        for _ in 0..lines {
            let mut x = x_start;
            while x < x_start + line_length {
                let letters = rng.random_range(1..9);
                for _ in 0..letters {
                    for _ in 0..rng.random_range(1..4) {
                        let (sx0, sy0, sx1, sy1) = match rng.random_range(0..5) {
                            0 => (0.0, 0.0, stroke, glyph),
                            1 => (glyph - stroke, 0.0, glyph, glyph),
                            2 => (0.0, -0.3 * glyph, stroke, glyph),
                            3 => {
                                let at = rng.random_range(0.0..glyph - stroke);
                                (0.0, at, glyph, at + stroke)
                            }
                            _ => (0.3 * glyph, 0.0, 0.3 * glyph + 1.5 * stroke, 1.5 * stroke),
                        };
                        let (hx, hy) = (0.5 * (sx1 - sx0), 0.5 * (sy1 - sy0));
                        let (mx, my) = (x + sx0 + hx, y + sy0 + hy);
                        self.stamp((mx - hx - 1.0, my - hy - 1.0, mx + hx + 1.0, my + hy + 1.0), 1.0, |px, py| {
                            Some((box_sdf(px - mx, py - my, hx, hy), ink))
                        });
                    }
                    x += glyph * 1.2;
                }
                x += glyph * rng.random_range(0.8..1.6);
            }
            y += line_height * 1.4;
        }
    }
}
