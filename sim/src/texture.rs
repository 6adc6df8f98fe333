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
/// Amplitude of the fine noise laid over everything, relative to the style's contrast.
const FINE_OVERLAY: f32 = 0.3;
/// Opacity range of shapes: never fully opaque, so the noise beneath shows through.
const SHAPE_ALPHA: std::ops::Range<f32> = 0.4..0.85;
/// Largest text line height relative to the larger texture side.
const MAX_LINE_HEIGHT: f32 = 0.02;
/// Smallest texture side, texels (bilinear sampling needs two texels per axis).
pub(crate) const MIN_SIDE: usize = 2;
/// Largest texture side, texels: fixed-point coordinates (1/256ths of a texel) stay below 2^22,
/// where [`floor_small`] is exact, and texel rows and columns fit in i16.
pub(crate) const MAX_SIDE: usize = 16_384;
/// Darkest ink of print, grey levels: above the default dark-dropout threshold after shading.
const MIN_INK: f32 = 30.0;

/// How a surface looks; the seed fills in the details.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Style {
    /// Mean colour, RGB grey levels.
    pub base: [f32; 3],
    /// Overall amplitude of the noise, grey levels.
    pub contrast: f32,
    /// Discs, rings, rectangles and lines per [`DENSITY_AREA`] texels.
    pub shapes: f32,
    /// Text blocks and checker fragments per [`DENSITY_AREA`] texels.
    pub print: f32,
}

/// Fixed-point unit of bilinear weights and shading factors.
pub(crate) const ONE: u32 = 256;

/// Red, green and blue of a widened texel (see [`widen`]): one 16-bit lane each, so that a lane
/// can be scaled by up to 256 and a few hundred colours summed without spilling into the next.
pub(crate) const LANES: u64 = 0x0000_00FF_00FF_00FF;

/// An RGB8 texture, texel centres at integer coordinates. Texels are stored widened
/// (`0x0000_00BB_00GG_00RR`, see [`widen`]) so that a bilinear blend takes one multiply per texel.
#[derive(Clone)]
pub(crate) struct Texture {
    width: usize,
    height: usize,
    texels: Vec<u64>,
}

/// `x as i32` for `x` in `0..2^22`, in operations that vectorise (`as` saturates, which the
/// compiler does not vectorise without AVX-512): add 2^23 to round to an integer, then step down
/// where that rounded up.
#[inline(always)]
pub(crate) fn floor_small(x: f32) -> i32 {
    const MAGIC: f32 = 8_388_608.0;
    let rounded = x + MAGIC;
    (rounded.to_bits() as i32 - MAGIC.to_bits() as i32) - i32::from(rounded - MAGIC > x)
}

/// `0x00BBGGRR` -> `0x0000_00BB_00GG_00RR`.
#[inline(always)]
pub(crate) fn widen(c: u32) -> u64 {
    let c = c as u64;
    ((c | (c << 16)) & 0x00FF_0000_00FF) | ((c << 8) & 0xFF_0000)
}

/// `c * weight / ONE` lane by lane (truncated) for a widened colour and a weight in `0..=ONE`.
#[inline(always)]
pub(crate) fn scale_wide(c: u64, weight: u32) -> u64 {
    ((c * weight as u64) >> 8) & LANES
}

/// `[r, g, b]` of a sum of widened colours (each lane below 65536).
#[inline]
pub(crate) fn unpack_wide(sum: u64) -> [u32; 3] {
    [(sum & 0xFFFF) as u32, ((sum >> 16) & 0xFFFF) as u32, ((sum >> 32) & 0xFFFF) as u32]
}

impl Texture {
    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    /// Darkens texel `(x, y)` towards `factor` times its colour (per channel, 0..=1) with opacity
    /// `alpha` (0..=1): a stain or a mark painted on the surface. Texels outside are ignored.
    pub fn darken(&mut self, x: usize, y: usize, factor: [f32; 3], alpha: f32) {
        if x >= self.width || y >= self.height {
            return;
        }
        let texel = &mut self.texels[y * self.width + x];
        let [r, g, b] = unpack_wide(*texel);
        let mix = |c: u32, f: f32| to_u8(c as f32 * (1.0 - alpha * (1.0 - f)));
        *texel = widen(u32::from_le_bytes([mix(r, factor[0]), mix(g, factor[1]), mix(b, factor[2]), 0]));
    }

    /// Largest texel coordinates in 1/256ths of a texel: `256 (width - 1)`, `256 (height - 1)`.
    #[inline(always)]
    pub fn coordinate_limits(&self) -> (f32, f32) {
        ((self.width - 1) as f32 * ONE as f32, (self.height - 1) as f32 * ONE as f32)
    }

    /// The bilinear footprint at texel coordinates `(x, y)` (texel `(i, j)` is centred on
    /// `(i, j)`) given in 1/256ths of a texel, as `256 x` and `256 y` clamped to
    /// [`Texture::coordinate_limits`] and truncated: the index of the top-left texel of the 2x2
    /// block, the fractions `fx`, `fy` and the weight `fx fy` of the bottom-right texel, all in
    /// 1/256ths. Plain integer arithmetic, which vectorises.
    #[inline(always)]
    pub fn footprint(&self, x: i32, y: i32) -> [u32; 4] {
        // Sides are at least MIN_SIDE >= 2, so x0 + 1 and y0 + 1 stay inside; and at most MAX_SIDE,
        // so the factors of both products fit in i16 (which lets them vectorise as such).
        let x0 = (x >> 8).min(self.width as i32 - 2);
        let y0 = (y >> 8).min(self.height as i32 - 2);
        let fx = x - (x0 << 8);
        let fy = y - (y0 << 8);
        let narrow = |v: i32| v as i16 as i32;
        let index = narrow(y0) * narrow(self.width as i32) + x0;
        [index as u32, fx as u32, fy as u32, (narrow(fx) * narrow(fy)) as u32 >> 8]
    }

    /// Bilinear sample over a [`Texture::footprint`], weights in 1/256ths (truncated), clamped at
    /// the borders by the footprint; returns a widened colour.
    #[inline(always)]
    pub fn fetch(&self, [i, fx, fy, w11]: [u32; 4]) -> u64 {
        let (w10, w01) = (fx - w11, fy - w11);
        let w00 = ONE + w11 - fx - fy;
        let i = i as usize;
        let quad = &self.texels[i..i + self.width + 2];
        let (t00, t10) = (quad[0], quad[1]);
        let (t01, t11) = (quad[self.width], quad[self.width + 1]);
        // Weights sum to ONE, so each lane's weighted sum stays below 255 * 256.
        let sum = t00 * w00 as u64 + t10 * w10 as u64 + t01 * w01 as u64 + t11 * w11 as u64;
        (sum >> 8) & LANES
    }

    /// A texture of an RGB8 image (row-major, `width * height * 3` bytes), used as it is; a side
    /// under [`MIN_SIDE`] is repeated up to it. `None` when the buffer does not match the size or
    /// a side is zero or over [`MAX_SIDE`].
    pub fn from_rgb(width: usize, height: usize, rgb: &[u8]) -> Option<Texture> {
        if width == 0 || height == 0 || width > MAX_SIDE || height > MAX_SIDE || rgb.len() != width * height * 3 {
            return None;
        }
        let (w, h) = (width.max(MIN_SIDE), height.max(MIN_SIDE));
        let texel = |x: usize, y: usize| {
            let i = (y.min(height - 1) * width + x.min(width - 1)) * 3;
            widen(u32::from_le_bytes([rgb[i], rgb[i + 1], rgb[i + 2], 0]))
        };
        let texels = (0..h).flat_map(|y| (0..w).map(move |x| (x, y))).map(|(x, y)| texel(x, y)).collect();
        Some(Texture { width: w, height: h, texels })
    }

    /// A `width` x `height` texture in `style`, fully determined by `seed`.
    pub fn generate(width: usize, height: usize, seed: u64, style: &Style) -> Texture {
        let (width, height) = (width.clamp(MIN_SIDE, MAX_SIDE), height.clamp(MIN_SIDE, MAX_SIDE));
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
        // Fine octaves over the shapes and print so that no drawn region is flat.
        canvas.add_octave(&mut rng, MIN_WAVELENGTH * 2.0, FINE_OVERLAY * style.contrast);
        canvas.add_octave(&mut rng, MIN_WAVELENGTH, FINE_OVERLAY * style.contrast);
        let texels =
            canvas.rgb.iter().map(|c| widen(u32::from_le_bytes([to_u8(c[0]), to_u8(c[1]), to_u8(c[2]), 0]))).collect();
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
        // sqrt(1 - PERSISTENCE²) of the contrast at the coarsest octave: the octaves' summed
        // deviation is then about `contrast`, leaving headroom before values clip at 0 or 255.
        let mut amplitude = contrast * (1.0 - PERSISTENCE * PERSISTENCE).sqrt();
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
        let tint =
            [1.0 + rng.random_range(-0.4..0.4), 1.0 + rng.random_range(-0.4..0.4), 1.0 + rng.random_range(-0.4..0.4)];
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
        let alpha = rng.random_range(SHAPE_ALPHA);
        let bbox = (cx - size - 1.0, cy - size - 1.0, cx + size + 1.0, cy + size + 1.0);
        match rng.random_range(0..4) {
            0 => self.stamp(bbox, alpha, |x, y| Some((((x - cx).powi(2) + (y - cy).powi(2)).sqrt() - size, colour))),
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
        let line_height = rng.random_range(4.0..(MAX_LINE_HEIGHT * self.width.max(self.height) as f32).max(5.0));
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
