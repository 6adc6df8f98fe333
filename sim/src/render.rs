//! Software rasteriser: z-buffered, perspective-correct textured triangles, supersampled and
//! box-filtered down; depth is the camera-frame z of the surface on each pixel centre's ray.
//! Two passes: visibility (nearest triangle per sub-sample), then one shading per sub-sample.

use acr_protocol::{Intrinsics, RgbImage};
use nalgebra::{Isometry3, Point3, Vector3};

use crate::scene::Scene;
use crate::SimError;

/// Largest supersampling factor per axis accepted by [`Renderer::render`].
pub const MAX_SUPERSAMPLING: u32 = 8;
/// Near clipping distance, metres; nothing in the built-in rooms comes this close.
const NEAR: f64 = 0.02;
/// Triangles are clipped this many sub-samples outside the image, so every covered sample is
/// decided by the edge functions of unclipped edges and no clipped edge can show as a crack.
const GUARD: f64 = 1.0;
/// A plane through the camera centre (|offset| below this, metres) is seen edge-on: skipped.
const EDGE_ON: f64 = 1e-9;
/// Doubled screen area (sub-samples squared) under which a triangle covers nothing.
const MIN_AREA: f64 = 1e-12;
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
    shade: f32,
}

impl ScreenFace {
    #[inline]
    fn eval(plane: &[f32; 3], x: f32, y: f32) -> f32 {
        plane[0] * x + plane[1] * y + plane[2]
    }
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
        let t0 = std::time::Instant::now();
        self.rasterise(scene, world_from_camera, &pin, sw, sh);
        let t1 = std::time::Instant::now();
        let r = self.resolve(scene, w, h, s);
        eprintln!("raster {:?} resolve {:?}", t1 - t0, t1.elapsed());
        r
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
            let offset = tri.offset - tri.normal.dot(&eye);
            if offset.abs() < EDGE_ON {
                continue;
            }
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
                shade: tri.shade,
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
        let norm = 1.0 / (s * s) as f32;
        let central: Vec<usize> = if s % 2 == 1 { vec![s / 2] } else { vec![s / 2 - 1, s / 2] };
        let mut rgb = vec![0u8; w * h * 3];
        let mut depth = vec![0f32; w * h];
        for v in 0..h {
            for u in 0..w {
                let mut sum = [0f32; 3];
                for j in 0..s {
                    let y = v * s + j;
                    let yf = y as f32;
                    for i in 0..s {
                        let x = u * s + i;
                        let id = self.ids[y * sw + x];
                        if id == NO_HIT {
                            continue;
                        }
                        let f = &self.faces[id as usize];
                        let xf = x as f32;
                        let z = 1.0 / ScreenFace::eval(&f.inv_z32, xf, yf);
                        let tx = ScreenFace::eval(&f.tx_over_z, xf, yf) * z - 0.5;
                        let ty = ScreenFace::eval(&f.ty_over_z, xf, yf) * z - 0.5;
                        let c = textures[f.texture as usize].sample(tx, ty);
                        for ch in 0..3 {
                            sum[ch] += c[ch] * f.shade;
                        }
                    }
                }
                let o = (v * w + u) * 3;
                for ch in 0..3 {
                    // Round half up; the cast saturates at 0 and 255 (and avoids a libm call per channel).
                    rgb[o + ch] = (sum[ch] * norm + 0.5) as u8;
                }
                let mut nearest: Option<(f32, u32)> = None;
                for &j in &central {
                    for &i in &central {
                        let idx = (v * s + j) * sw + u * s + i;
                        let id = self.ids[idx];
                        if id != NO_HIT && nearest.is_none_or(|(iz, _)| self.inv_z[idx] > iz) {
                            nearest = Some((self.inv_z[idx], id));
                        }
                    }
                }
                if let Some((_, id)) = nearest {
                    let p = &self.faces[id as usize].inv_z;
                    let (xc, yc) = ((u * s) as f64 + 0.5 * (s as f64 - 1.0), (v * s) as f64 + 0.5 * (s as f64 - 1.0));
                    let iz = p[0] * xc + p[1] * yc + p[2];
                    if iz > 0.0 {
                        depth[v * w + u] = (1.0 / iz) as f32;
                    }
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
        let mut xf = lo as f32;
        for (depth, face) in depths.iter_mut().zip(ids.iter_mut()) {
            let iz = inv_z[0] * xf + z_row;
            if iz > *depth {
                *depth = iz;
                *face = id;
            }
            xf += 1.0;
        }
        COUNT.fetch_add(hi - lo + 1, std::sync::atomic::Ordering::Relaxed);
    }
}
pub static COUNT: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
