//! Software rasteriser: z-buffered, perspective-correct textured triangles, supersampled and
//! box-filtered down; depth is the camera-frame z of the surface on each pixel centre's ray.
//! Two passes over bands of image rows small enough to stay in cache: visibility (nearest
//! triangle per sub-sample, z-buffered), then one shading per sub-sample (a perspective divide
//! and a bilinear fetch), box filter and depth. The rasteriser of pass 1 is `raster`.

use std::sync::Arc;

use acr_protocol::{Intrinsics, RgbImage};
use nalgebra::{Isometry3, Vector3};

pub(crate) mod coverage;
mod raster;

use raster::{ceil, clip, floor, raster_triangle, snap, Target};

use crate::scene::Scene;
use crate::texture::{self, Texture, ONE};
use crate::SimError;

/// Largest supersampling factor per axis accepted by [`Renderer::render`].
pub const MAX_SUPERSAMPLING: u32 = 8;
/// Near clipping distance, metres; nothing in the built-in rooms comes this close.
const NEAR: f64 = 0.02;
/// Triangles are clipped this many sub-samples outside the image, so every covered sample is
/// decided by the edge functions of unclipped edges and no clipped edge can show as a crack.
const GUARD: f64 = 1.0;
/// A face whose plane passes within this distance of the camera centre (metres) is seen edge-on.
const EDGE_ON: f64 = 1e-9;
/// Largest relative change of depth from a central sub-sample to the pixel centre on one face.
const EXTRAPOLATION: f64 = 0.05;
/// Sub-samples per band of the image rasterised and resolved at a time (the buffers of a band
/// take 8 bytes a sub-sample).
const BAND_SAMPLES: usize = 1 << 15;
/// Marks a sub-sample that no triangle covers.
const NO_HIT: u32 = u32::MAX;
/// The object label of a sub-sample that sees no surface.
pub const NO_OBJECT: u32 = u32::MAX;

/// One rendered view: colour and depth in metres along the optical axis (0 = no surface, where
/// the colour is the scene's background).
#[derive(Clone, Debug, PartialEq)]
pub struct RenderedFrame {
    /// Colour, RGB8.
    pub rgb: RgbImage,
    /// Row-major, `width * height` values.
    pub depth: Vec<f32>,
}

/// Screen-space setup of a visible face: attributes that are affine in sample coordinates.
struct ScreenFace {
    /// `1/z = a x + b y + c`, f64 for the depth output.
    inv_z: [f64; 3],
    /// The same plane in f32 for the hot loops.
    inv_z32: [f32; 3],
    /// 256 texel-x / z and 256 texel-y / z, for texel coordinates in 1/256ths of a texel.
    tx_over_z256: [f32; 3],
    ty_over_z256: [f32; 3],
    texture: u32,
    /// Lighting factor in 1/256ths.
    shade: u32,
    /// The scene object it belongs to.
    object: u32,
}

/// Reusable buffers of the rasteriser; keep one per thread to render without allocating.
#[derive(Default)]
pub struct Renderer {
    inv_z: Vec<f32>,
    ids: Vec<u32>,
    faces: Vec<ScreenFace>,
    triangles: Vec<ScreenTriangle>,
    row_sums: Vec<u64>,
    footprints: Vec<[u32; 4]>,
    /// Per band of image rows, the triangles that reach it.
    bins: Vec<Vec<u32>>,
}

/// A screen-space triangle of a face, with the range of sub-sample rows it may cover.
struct ScreenTriangle {
    corners: [(f64, f64); 3],
    id: u32,
    rows: (usize, usize),
}

/// The pinhole of the supersampled image: sub-sample `(i, j)` of pixel `(u, v)` sits at
/// `(s u + i, s v + j)`, centred on `u - 1/2 + (i + 1/2)/s` in pixel units.
struct Pinhole {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
}

impl Pinhole {
    fn supersampled(k: &Intrinsics, s: u32) -> Self {
        let s = s as f64;
        let offset = 0.5 * (s - 1.0);
        Pinhole { fx: s * k.fx, fy: s * k.fy, cx: s * k.cx + offset, cy: s * k.cy + offset }
    }

    /// Coefficients `(a, b, c)` of `m . ray(x, y)` where `ray = ((x - cx)/fx, (y - cy)/fy, 1)`.
    fn affine(&self, m: &Vector3<f64>) -> [f64; 3] {
        [m.x / self.fx, m.y / self.fy, m.z - m.x * self.cx / self.fx - m.y * self.cy / self.fy]
    }
}

impl Renderer {
    /// A renderer with empty buffers (they grow on the first render).
    pub fn new() -> Self {
        Self::default()
    }

    /// Renders `scene` from `world_from_camera` with `supersampling` x `supersampling` sub-samples
    /// per pixel. Intrinsics must be valid and distortion-free.
    pub fn render(
        &mut self,
        scene: &Scene,
        k: &Intrinsics,
        world_from_camera: &Isometry3<f64>,
        supersampling: u32,
    ) -> Result<RenderedFrame, SimError> {
        check(k, supersampling)?;
        Ok(self.draw(scene, k, world_from_camera, supersampling))
    }

    /// [`Renderer::render`], with the object label each sub-sample sees (row-major over the
    /// supersampled image, [`NO_OBJECT`] where no surface is).
    pub(crate) fn render_labelled(
        &mut self,
        scene: &Scene,
        k: &Intrinsics,
        world_from_camera: &Isometry3<f64>,
        supersampling: u32,
    ) -> Result<(RenderedFrame, Vec<u32>), SimError> {
        check(k, supersampling)?;
        let mut labels = Vec::new();
        let frame = self.draw_labelled(scene, k, world_from_camera, supersampling, Some(&mut labels));
        Ok((frame, labels))
    }

    /// [`Renderer::render`] for arguments already checked.
    pub(crate) fn draw(
        &mut self,
        scene: &Scene,
        k: &Intrinsics,
        world_from_camera: &Isometry3<f64>,
        supersampling: u32,
    ) -> RenderedFrame {
        self.draw_labelled(scene, k, world_from_camera, supersampling, None)
    }

    /// [`Renderer::draw`], also writing the object label each sub-sample sees into `labels`, when
    /// given.
    fn draw_labelled(
        &mut self,
        scene: &Scene,
        k: &Intrinsics,
        world_from_camera: &Isometry3<f64>,
        supersampling: u32,
        mut labels: Option<&mut Vec<u32>>,
    ) -> RenderedFrame {
        let s = supersampling as usize;
        let (w, h) = (k.width as usize, k.height as usize);
        let (sw, sh) = (w * s, h * s);
        let pin = Pinhole::supersampled(k, supersampling);
        self.faces.clear();
        self.triangles.clear();
        self.set_up(scene, world_from_camera, &pin, sw, sh);
        let mut rgb = vec![0u8; w * h * 3];
        let mut depth = vec![0f32; w * h];
        // Bands of whole pixel rows, small enough that their buffers stay in cache between the
        // two passes; every band draws the triangles that reach it, in scene order.
        let band = (BAND_SAMPLES / (s * sw)).clamp(1, h.max(1));
        self.inv_z.resize(band * s * sw, 0.0);
        self.ids.resize(band * s * sw, NO_HIT);
        self.row_sums.clear();
        self.row_sums.resize(sw, 0);
        self.footprints.resize(sw, [0; 4]);
        // Each band's triangles, in scene order.
        let bands = h.div_ceil(band);
        self.bins.resize_with(bands.max(self.bins.len()), Vec::new);
        self.bins.iter_mut().for_each(Vec::clear);
        for (i, tri) in self.triangles.iter().enumerate() {
            for bin in &mut self.bins[tri.rows.0 / (band * s)..=(tri.rows.1 / (band * s)).min(bands - 1)] {
                bin.push(i as u32);
            }
        }
        let [red, green, blue] = scene.background();
        let background = texture::widen(u32::from_le_bytes([red, green, blue, 0]));
        for (b, (rgb, depth)) in rgb.chunks_mut(band * w * 3).zip(depth.chunks_mut(band * w)).enumerate() {
            let first_row = b * band * s;
            let n = depth.len() / w.max(1) * s * sw;
            let (inv_z, ids) = (&mut self.inv_z[..n], &mut self.ids[..n]);
            inv_z.fill(0.0);
            ids.fill(NO_HIT);
            for &i in &self.bins[b] {
                let tri = &self.triangles[i as usize];
                let target = Target { width: sw, first_row, inv_z: &mut *inv_z, ids: &mut *ids };
                raster_triangle(tri.corners, &self.faces[tri.id as usize].inv_z32, tri.id, target);
            }
            if let Some(labels) = labels.as_deref_mut() {
                labels.resize(sw * sh, NO_OBJECT);
                let faces = &self.faces;
                let out = &mut labels[first_row * sw..first_row * sw + ids.len()];
                for (label, &id) in out.iter_mut().zip(ids.iter()) {
                    *label = if id == NO_HIT { NO_OBJECT } else { faces[id as usize].object };
                }
            }
            let buffers = Band { ids, inv_z, first_row: b * band, rgb, depth };
            let sums = (&mut self.row_sums[..], &mut self.footprints[..]);
            resolve(&self.faces, scene.textures(), background, buffers, w, s, sums);
        }
        RenderedFrame { rgb: RgbImage { width: w as u32, height: h as u32, data: rgb }, depth }
    }

    /// Clips and projects every triangle: the screen triangles of each visible face, in scene order.
    fn set_up(&mut self, scene: &Scene, world_from_camera: &Isometry3<f64>, pin: &Pinhole, sw: usize, sh: usize) {
        let camera_from_world = world_from_camera.inverse();
        let rot = camera_from_world.rotation.to_rotation_matrix();
        let eye = world_from_camera.translation.vector;
        let (x_lo, x_hi) = (-GUARD, sw as f64 - 1.0 + GUARD);
        let (y_lo, y_hi) = (-GUARD, sh as f64 - 1.0 + GUARD);
        // Inside where plane . p >= 0 (p in the camera frame); the near plane has an offset.
        let planes = [
            Vector3::new(pin.fx, 0.0, pin.cx - x_lo),
            Vector3::new(-pin.fx, 0.0, x_hi - pin.cx),
            Vector3::new(0.0, pin.fy, pin.cy - y_lo),
            Vector3::new(0.0, -pin.fy, y_hi - pin.cy),
            Vector3::z(),
        ];
        let offsets = [0.0, 0.0, 0.0, 0.0, -NEAR];
        let mut poly = Vec::with_capacity(16);
        let mut scratch = Vec::with_capacity(16);
        let mut screen = Vec::with_capacity(16);
        for tri in scene.triangles() {
            // Faces turned away from the camera (or edge-on) are hidden behind others: cull them.
            let offset = tri.offset - tri.normal.dot(&eye);
            if offset > -EDGE_ON {
                continue;
            }
            let v = tri.vertices.map(|p| camera_from_world * p);
            let mut needs_clip = false;
            let mut culled = false;
            for (plane, off) in planes.iter().zip(offsets) {
                let d = v.map(|p| plane.dot(&p.coords) + off);
                if d.iter().all(|&x| x < 0.0) {
                    culled = true;
                    break;
                }
                needs_clip |= d.iter().any(|&x| x < 0.0);
            }
            if culled {
                continue;
            }
            poly.clear();
            poly.extend_from_slice(&v);
            if needs_clip {
                for (plane, off) in planes.iter().zip(offsets) {
                    clip(&poly, plane, off, &mut scratch);
                    std::mem::swap(&mut poly, &mut scratch);
                    if poly.len() < 3 {
                        break;
                    }
                }
                if poly.len() < 3 {
                    continue;
                }
            }
            let normal = rot * tri.normal;
            let n_over_d = normal / offset;
            let inv_z = pin.affine(&n_over_d);
            let tex_plane = |grad: &Vector3<f64>, base: f64| -> [f32; 3] {
                let m = rot * grad + n_over_d * (grad.dot(&eye) + base);
                pin.affine(&m).map(|c| c as f32)
            };
            let id = self.faces.len() as u32;
            let (tx_over_z, ty_over_z) = (tex_plane(&tri.grad_x, tri.base_x), tex_plane(&tri.grad_y, tri.base_y));
            self.faces.push(ScreenFace {
                inv_z,
                inv_z32: inv_z.map(|c| c as f32),
                tx_over_z256: tx_over_z.map(|c| c * ONE as f32),
                ty_over_z256: ty_over_z.map(|c| c * ONE as f32),
                texture: tri.texture,
                shade: (tri.shade * ONE as f32).round().min(ONE as f32) as u32,
                object: tri.object,
            });
            screen.clear();
            screen.extend(poly.iter().map(|p| (snap(pin.fx * p.x / p.z + pin.cx), snap(pin.fy * p.y / p.z + pin.cy))));
            for i in 1..screen.len() - 1 {
                let corners = [screen[0], screen[i], screen[i + 1]];
                // The rows raster_triangle may cover (it settles the exact ones).
                let ys = corners.map(|c| c.1);
                let min_y = ceil(ys[0].min(ys[1]).min(ys[2])).max(0.0);
                let max_y = floor(ys[0].max(ys[1]).max(ys[2])).min(sh as f64 - 1.0);
                if min_y <= max_y {
                    self.triangles.push(ScreenTriangle { corners, id, rows: (min_y as usize, max_y as usize) });
                }
            }
        }
    }
}

/// What [`Renderer::render`] accepts: valid, distortion-free intrinsics and a supersampling
/// factor in 1..=[`MAX_SUPERSAMPLING`].
fn check(k: &Intrinsics, supersampling: u32) -> Result<(), SimError> {
    k.validate()?;
    if k.has_distortion() {
        return Err(SimError::Distortion { coefficients: k.distortion.clone() });
    }
    if !(1..=MAX_SUPERSAMPLING).contains(&supersampling) {
        return Err(SimError::BadSupersampling { factor: supersampling, max: MAX_SUPERSAMPLING });
    }
    Ok(())
}

/// The sub-sample buffers of a band of pixel rows, and its rows of the output.
struct Band<'a> {
    ids: &'a [u32],
    inv_z: &'a [f32],
    /// The band's first pixel row.
    first_row: usize,
    rgb: &'a mut [u8],
    depth: &'a mut [f32],
}

/// Pass 2 over a band: shade each sub-sample once (`background`, a widened colour, where no face
/// is), box-filter to pixels, and take each pixel's depth on the plane of the nearest face among
/// its central sub-samples, evaluated at the pixel centre. The sums (one per sub-sample column)
/// must be zero, and are left so; the footprints are scratch space of the same length.
#[inline(never)]
fn resolve(
    faces: &[ScreenFace],
    textures: &[Arc<Texture>],
    background: u64,
    band: Band<'_>,
    w: usize,
    s: usize,
    (sums, footprints): (&mut [u64], &mut [[u32; 4]]),
) {
    let sw = w * s;
    let samples = (s * s) as u32;
    // The sub-samples nearest the pixel centre: one for odd factors, two per axis for even ones.
    let central: &[usize] = if s % 2 == 1 { &[s / 2] } else { &[s / 2 - 1, s / 2] };
    let shift = samples.is_power_of_two().then(|| samples.trailing_zeros());
    let centre = |i: usize| (i * s) as f64 + 0.5 * (s as f64 - 1.0);
    let pixel_rows = band.rgb.chunks_exact_mut(w * 3).zip(band.depth.chunks_exact_mut(w));
    let sample_rows = band.ids.chunks_exact(s * sw).zip(band.inv_z.chunks_exact(s * sw));
    for (((rgb_row, depth_row), (ids, inv_z)), v) in pixel_rows.zip(sample_rows).zip(band.first_row..) {
        for (j, ids) in ids.chunks_exact(sw).enumerate() {
            let yf = (v * s + j) as f32;
            // Runs of sub-samples share a face: set it up once per run.
            let mut x = 0;
            while x < sw {
                let id = ids[x];
                let end = x + run_length(&ids[x..], id);
                if id != NO_HIT {
                    let face = &faces[id as usize];
                    shade_run(face, &textures[face.texture as usize], x, yf, footprints, &mut sums[x..end]);
                } else if background != 0 {
                    sums[x..end].iter_mut().for_each(|sum| *sum += background);
                }
                x = end;
            }
        }
        // Box filter; the sums are left at zero for the next row.
        for (px, cols) in rgb_row.chunks_exact_mut(3).zip(sums.chunks_exact_mut(s)) {
            let total = texture::unpack_wide(cols.iter_mut().map(std::mem::take).sum());
            for (o, t) in px.iter_mut().zip(total) {
                let mean = match shift {
                    Some(k) => (t + samples / 2) >> k,
                    None => (t + samples / 2) / samples,
                };
                *o = mean.min(255) as u8;
            }
        }
        // Nearest face among the central sub-samples (in row-major order, the first of equals):
        // sub-samples no face covers keep 1/z = 0 and never win, covered ones have 1/z > 0.
        let yc = centre(v);
        // Odd factors have one central row and column: it then appears twice, which changes
        // nothing (a repeat is never strictly nearer).
        let (c0, c1) = (central[0], central[central.len() - 1]);
        assert!(c1 < s);
        let row = |j: usize| (inv_z[j * sw..(j + 1) * sw].chunks_exact(s), ids[j * sw..(j + 1) * sw].chunks_exact(s));
        let ((z0, i0), (z1, i1)) = (row(c0), row(c1));
        for (u, (out, ((za, zb), (ia, ib)))) in depth_row.iter_mut().zip(z0.zip(z1).zip(i0.zip(i1))).enumerate() {
            let candidates = [(za[c0], ia[c0]), (za[c1], ia[c1]), (zb[c0], ib[c0]), (zb[c1], ib[c1])];
            let mut nearest = candidates[0];
            for c in candidates {
                if c.0 > nearest.0 {
                    nearest = c;
                }
            }
            let (iz_sample, id) = nearest;
            if id != NO_HIT {
                let p = &faces[id as usize].inv_z;
                let iz = p[0] * centre(u) + p[1] * yc + p[2];
                // A face seen nearly edge-on can extrapolate badly over half a sub-sample:
                // then the sub-sample's own depth is the better answer.
                let z_sample = 1.0 / iz_sample as f64;
                let z = if iz > 0.0 && (1.0 / iz - z_sample).abs() <= EXTRAPOLATION * z_sample {
                    1.0 / iz
                } else {
                    z_sample
                };
                *out = z as f32;
            }
        }
    }
}

/// How many leading entries of `ids` (at least one) equal `id`, eight at a time where it can.
#[inline(always)]
fn run_length(ids: &[u32], id: u32) -> usize {
    let mut n = 0;
    for chunk in ids.chunks_exact(8) {
        if !chunk.iter().fold(true, |same, &other| same & (other == id)) {
            break;
        }
        n += 8;
    }
    n + ids[n..].iter().take_while(|&&other| other == id).count()
}

/// Shades the sub-samples `x0..x0 + out.len()` of sub-row `yf`, all on `face`, adding their
/// colours to `out`: one perspective divide and one bilinear fetch each.
#[inline(never)]
fn shade_run(face: &ScreenFace, texture: &Texture, x0: usize, yf: f32, footprints: &mut [[u32; 4]], out: &mut [u64]) {
    let [iz, tx, ty] = [&face.inv_z32, &face.tx_over_z256, &face.ty_over_z256];
    let [iz_row, tx_row, ty_row] = [iz, tx, ty].map(|p| p[1] * yf + p[2]);
    let footprints = &mut footprints[..out.len()];
    let (hi_x, hi_y) = texture.coordinate_limits();
    // Texel footprints first, in a loop the compiler vectorises; then the fetches.
    let x0 = x0 as i32;
    for (k, f) in (0..).zip(footprints.iter_mut()) {
        let xf = (x0 + k) as f32;
        let z = 1.0 / (iz[0] * xf + iz_row);
        // 256 (t z - 1/2) with the 256 folded into the planes: scaling by a power of two commutes
        // with rounding, so this is exactly 256 times the texel coordinate of the unscaled planes.
        let u = (tx[0] * xf + tx_row) * z - 128.0;
        let v = (ty[0] * xf + ty_row) * z - 128.0;
        // Clamped to the texture (max/min send NaN to 0), then truncated.
        let (u, v) = (texture::floor_small(u.max(0.0).min(hi_x)), texture::floor_small(v.max(0.0).min(hi_y)));
        *f = texture.footprint(u, v);
    }
    for (acc, &f) in out.iter_mut().zip(footprints.iter()) {
        *acc += texture::scale_wide(texture.fetch(f), face.shade);
    }
}
