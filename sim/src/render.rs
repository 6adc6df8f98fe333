//! Software rasteriser: z-buffered, perspective-correct textured triangles, supersampled and
//! box-filtered down; depth is the camera-frame z of the surface on each pixel centre's ray.
//! Two passes: visibility (nearest triangle per sub-sample), then one shading per sub-sample.

use acr_protocol::{Intrinsics, RgbImage};
use nalgebra::{Isometry3, Point3, Vector3};

use crate::scene::Scene;
use crate::texture::{self, ONE};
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
/// Doubled screen area (sub-samples squared) under which a triangle covers nothing.
const MIN_AREA: f64 = 1e-12;
/// Largest relative change of depth from a central sub-sample to the pixel centre on one face.
const EXTRAPOLATION: f64 = 0.05;
/// Marks a sub-sample that no triangle covers.
const NO_HIT: u32 = u32::MAX;

/// One rendered view: colour and depth in metres along the optical axis (0 = no surface).
#[derive(Clone, Debug, PartialEq)]
pub struct RenderedFrame {
    pub rgb: RgbImage,
    /// Row-major, `width * height` values.
    pub depth: Vec<f32>,
}

/// Screen-space setup of a visible face: attributes that are affine in sample coordinates.
struct ScreenFace {
    /// `1/z = a x + b y + c`, f64 for the depth output.
    inv_z: [f64; 3],
    /// The same plane in f32 for the hot loops, and texel-x / z, texel-y / z.
    inv_z32: [f32; 3],
    tx_over_z: [f32; 3],
    ty_over_z: [f32; 3],
    texture: u32,
    /// Lighting factor in 1/256ths.
    shade: u32,
}

/// Reusable buffers of the rasteriser; keep one per thread to render without allocating.
#[derive(Default)]
pub struct Renderer {
    inv_z: Vec<f32>,
    ids: Vec<u32>,
    faces: Vec<ScreenFace>,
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
        k.validate()?;
        if k.has_distortion() {
            return Err(SimError::Distortion { coefficients: k.distortion.clone() });
        }
        if !(1..=MAX_SUPERSAMPLING).contains(&supersampling) {
            return Err(SimError::BadSupersampling { factor: supersampling, max: MAX_SUPERSAMPLING });
        }
        Ok(self.draw(scene, k, world_from_camera, supersampling))
    }

    /// [`Renderer::render`] for arguments already checked.
    pub(crate) fn draw(
        &mut self,
        scene: &Scene,
        k: &Intrinsics,
        world_from_camera: &Isometry3<f64>,
        supersampling: u32,
    ) -> RenderedFrame {
        let s = supersampling as usize;
        let (w, h) = (k.width as usize, k.height as usize);
        let (sw, sh) = (w * s, h * s);
        let pin = Pinhole::supersampled(k, supersampling);
        self.inv_z.clear();
        self.inv_z.resize(sw * sh, 0.0);
        self.ids.clear();
        self.ids.resize(sw * sh, NO_HIT);
        self.faces.clear();
        self.rasterise(scene, world_from_camera, &pin, sw, sh);
        self.resolve(scene, w, h, s)
    }

    /// Pass 1: clip, project and z-buffer every triangle; keeps the nearest face per sub-sample.
    fn rasterise(&mut self, scene: &Scene, world_from_camera: &Isometry3<f64>, pin: &Pinhole, sw: usize, sh: usize) {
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
            self.faces.push(ScreenFace {
                inv_z,
                inv_z32: inv_z.map(|c| c as f32),
                tx_over_z: tex_plane(&tri.grad_x, tri.base_x),
                ty_over_z: tex_plane(&tri.grad_y, tri.base_y),
                texture: tri.texture,
                shade: (tri.shade * ONE as f32).round().min(ONE as f32) as u32,
            });
            screen.clear();
            screen.extend(poly.iter().map(|p| (pin.fx * p.x / p.z + pin.cx, pin.fy * p.y / p.z + pin.cy)));
            for i in 1..screen.len() - 1 {
                let target = Target { width: sw, height: sh, inv_z: &mut self.inv_z, ids: &mut self.ids };
                raster_triangle([screen[0], screen[i], screen[i + 1]], &self.faces[id as usize].inv_z32, id, target);
            }
        }
    }

    /// Pass 2: shade each sub-sample once, box-filter to pixels, and take each pixel's depth on
    /// the plane of the nearest face among its central sub-samples, evaluated at the pixel centre.
    fn resolve(&self, scene: &Scene, w: usize, h: usize, s: usize) -> RenderedFrame {
        let sw = w * s;
        let textures = scene.textures();
        let samples = (s * s) as u32;
        // The sub-samples nearest the pixel centre: one for odd factors, two per axis for even ones.
        let central: &[usize] = if s % 2 == 1 { &[s / 2] } else { &[s / 2 - 1, s / 2] };
        let mut rgb = vec![0u8; w * h * 3];
        let mut depth = vec![0f32; w * h];
        let (Some(first_face), Some(first_texture)) = (self.faces.first(), textures.first()) else {
            return RenderedFrame { rgb: RgbImage { width: w as u32, height: h as u32, data: rgb }, depth };
        };
        let mut sums = vec![[0u32; 2]; w];
        for v in 0..h {
            sums.fill([0; 2]);
            for j in 0..s {
                let y = v * s + j;
                let yf = y as f32;
                let row = &self.ids[y * sw..(y + 1) * sw];
                // Runs of sub-samples share a face: look it up once per run.
                let mut current = NO_HIT;
                let mut face = first_face;
                let mut texture = first_texture;
                let mut row_terms = [0f32; 3];
                for (u, (sum, ids)) in sums.iter_mut().zip(row.chunks_exact(s)).enumerate() {
                    for (i, &id) in ids.iter().enumerate() {
                        if id == NO_HIT {
                            continue;
                        }
                        if id != current {
                            current = id;
                            face = &self.faces[id as usize];
                            texture = &textures[face.texture as usize];
                            row_terms = [&face.inv_z32, &face.tx_over_z, &face.ty_over_z].map(|p| p[1] * yf + p[2]);
                        }
                        let xf = (u * s + i) as f32;
                        let z = 1.0 / (face.inv_z32[0] * xf + row_terms[0]);
                        let tx = (face.tx_over_z[0] * xf + row_terms[1]) * z - 0.5;
                        let ty = (face.ty_over_z[0] * xf + row_terms[2]) * z - 0.5;
                        texture::accumulate(sum, texture::scale(texture.sample(tx, ty), face.shade));
                    }
                }
            }
            for (u, &sum) in sums.iter().enumerate() {
                let o = (v * w + u) * 3;
                for (out, total) in rgb[o..o + 3].iter_mut().zip(texture::unpack_sum(sum)) {
                    *out = ((total + samples / 2) / samples).min(255) as u8;
                }
            }
            for u in 0..w {
                let mut nearest: Option<(f32, u32)> = None;
                for &j in central {
                    for &i in central {
                        let idx = (v * s + j) * sw + u * s + i;
                        let id = self.ids[idx];
                        if id != NO_HIT && nearest.is_none_or(|(iz, _)| self.inv_z[idx] > iz) {
                            nearest = Some((self.inv_z[idx], id));
                        }
                    }
                }
                if let Some((iz_sample, id)) = nearest {
                    let p = &self.faces[id as usize].inv_z;
                    let centre = |i: usize| (i * s) as f64 + 0.5 * (s as f64 - 1.0);
                    let iz = p[0] * centre(u) + p[1] * centre(v) + p[2];
                    // A face seen nearly edge-on can extrapolate badly over half a sub-sample:
                    // then the sub-sample's own depth is the better answer.
                    let z_sample = 1.0 / iz_sample as f64;
                    let z = if iz > 0.0 && (1.0 / iz - z_sample).abs() <= EXTRAPOLATION * z_sample {
                        1.0 / iz
                    } else {
                        z_sample
                    };
                    depth[v * w + u] = z as f32;
                }
            }
        }
        RenderedFrame { rgb: RgbImage { width: w as u32, height: h as u32, data: rgb }, depth }
    }
}

/// Sutherland–Hodgman against `plane . p + offset >= 0`. The crossing point of an edge is always
/// computed from the same endpoint, whichever face it belongs to, so neighbours agree exactly.
fn clip(input: &[Point3<f64>], plane: &Vector3<f64>, offset: f64, out: &mut Vec<Point3<f64>>) {
    out.clear();
    let dist = |p: &Point3<f64>| plane.dot(&p.coords) + offset;
    for (i, a) in input.iter().enumerate() {
        let b = &input[(i + 1) % input.len()];
        let (da, db) = (dist(a), dist(b));
        if da >= 0.0 {
            out.push(*a);
        }
        if (da >= 0.0) != (db >= 0.0) {
            let (p, q, dp, dq) = if (a.x, a.y, a.z) < (b.x, b.y, b.z) { (a, b, da, db) } else { (b, a, db, da) };
            out.push(p + (q - p) * (dp / (dp - dq)));
        }
    }
}

/// Depth and face-id buffers of the supersampled image.
struct Target<'a> {
    width: usize,
    height: usize,
    inv_z: &'a mut [f32],
    ids: &'a mut [u32],
}

/// Edge-function rasterisation with a tie rule: a sample exactly on an edge shared by two faces
/// belongs to exactly one of them (the edge's two orientations give opposite answers).
fn raster_triangle(p: [(f64, f64); 3], inv_z: &[f32; 3], id: u32, t: Target<'_>) {
    let [p0, mut p1, mut p2] = p;
    let area = (p1.0 - p0.0) * (p2.1 - p0.1) - (p2.0 - p0.0) * (p1.1 - p0.1);
    if area.abs() < MIN_AREA {
        return;
    }
    if area < 0.0 {
        std::mem::swap(&mut p1, &mut p2);
    }
    // Edge i -> j as a x + b y + c, non-negative inside.
    let edge = |(xi, yi): (f64, f64), (xj, yj): (f64, f64)| {
        let (a, b) = (yi - yj, xj - xi);
        (a, b, xi * yj - xj * yi, a > 0.0 || (a == 0.0 && b > 0.0))
    };
    let edges = [edge(p1, p2), edge(p2, p0), edge(p0, p1)];
    let min_x = p0.0.min(p1.0).min(p2.0).ceil().max(0.0);
    let max_x = p0.0.max(p1.0).max(p2.0).floor().min(t.width as f64 - 1.0);
    let min_y = p0.1.min(p1.1).min(p2.1).ceil().max(0.0);
    let max_y = p0.1.max(p1.1).max(p2.1).floor().min(t.height as f64 - 1.0);
    if min_x > max_x || min_y > max_y {
        return;
    }
    let (y0, y1) = (min_y as usize, max_y as usize);
    for y in y0..=y1 {
        let yf = y as f64;
        let rows = edges.map(|(_, b, c, _)| b * yf + c);
        // The exact span of the row: each bound starts from the edge's crossing and is then
        // settled with the same arithmetic as a membership test, so that neighbours still agree.
        let (mut lo, mut hi) = (min_x, max_x);
        let mut empty = false;
        for (&(a, _, _, owns), &r) in edges.iter().zip(&rows) {
            let passes = |x: f64| {
                let e = a * x + r;
                e > 0.0 || (e == 0.0 && owns)
            };
            if a > 0.0 {
                let mut x = (-r / a).ceil().clamp(min_x - 1.0, max_x + 1.0);
                while x > min_x && passes(x - 1.0) {
                    x -= 1.0;
                }
                while x <= max_x && !passes(x) {
                    x += 1.0;
                }
                lo = lo.max(x);
            } else if a < 0.0 {
                let mut x = (-r / a).floor().clamp(min_x - 1.0, max_x + 1.0);
                while x < max_x && passes(x + 1.0) {
                    x += 1.0;
                }
                while x >= min_x && !passes(x) {
                    x -= 1.0;
                }
                hi = hi.min(x);
            } else if !passes(0.0) {
                empty = true;
            }
        }
        if empty || lo > hi {
            continue;
        }
        let z_row = inv_z[1] * y as f32 + inv_z[2];
        let row = y * t.width;
        let (lo, hi) = (lo as usize, hi as usize);
        let depths = &mut t.inv_z[row + lo..=row + hi];
        let ids = &mut t.ids[row + lo..=row + hi];
        let base = lo as i32;
        // Branch-free so that the compiler can vectorise the depth test.
        for (k, (depth, face)) in depths.iter_mut().zip(ids.iter_mut()).enumerate() {
            let iz = inv_z[0] * (base + k as i32) as f32 + z_row;
            let nearer = iz > *depth;
            *depth = if nearer { iz } else { *depth };
            *face = if nearer { id } else { *face };
        }
    }
}
