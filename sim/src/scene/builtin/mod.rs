//! Built-in scenes (`desk`, `shelf`, `wall`): closed rooms of textured boxes and prisms, with
//! textures generated from a seed. Geometry is fixed per scene name; the seed changes the textures.
//! World frame: x east, y north (away from the default viewpoint), z up; metres.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

mod layouts;

use layouts::{build_desk, build_shelf, build_wall};

use super::Triangle;
use crate::texture::{Style, Texture};

/// Largest side of a triangle-pair cell when a big face is subdivided, metres. Keeps clipped
/// triangles small so that texture lookups stay well conditioned.
const MAX_CELL: f64 = 0.5;
/// Smallest and largest texture side, texels.
const MIN_TEXTURE_SIDE: usize = 8;
const MAX_TEXTURE_SIDE: usize = 2048;
/// Texel size of surfaces seen up close at the default viewpoint, and of far or unseen ones, metres.
const FINE_TEXEL: f64 = 0.0015;
const COARSE_TEXEL: f64 = 0.004;
/// How far room faces reach past the room's edges, metres: overlapping faces leave no crack at
/// the corners.
const ROOM_OVERLAP: f64 = 0.05;
/// Lambertian lighting: a fixed world direction, so shading does not change with the viewpoint.
const AMBIENT: f32 = 0.6;
const DIFFUSE: f32 = 0.4;
const LIGHT_DIRECTION: [f64; 3] = [0.3, -0.5, 0.8];

/// A built-in scene's parts.
pub(super) struct Built {
    pub triangles: Vec<Triangle>,
    pub textures: Vec<Texture>,
    /// Object names by label (label 0, the empty name, is unused here: every part is named).
    pub objects: Vec<String>,
    /// The default viewpoint, world_from_camera.
    pub home: Isometry3<f64>,
}

/// Built-in scene `name`, `None` for a name that is not one of [`NAMES`]; textures are
/// determined by `seed`.
pub(super) fn build(name: &str, seed: u64) -> Option<Built> {
    let mut b = Builder::new(seed);
    let (eye, target) = match name {
        "desk" => build_desk(&mut b),
        "shelf" => build_shelf(&mut b),
        "wall" => build_wall(&mut b),
        _ => return None,
    };
    Some(Built { triangles: b.triangles, textures: b.textures, objects: b.objects, home: look_at(eye, target) })
}

/// A small box of side `size` (metres) standing on a surface: centred on `centre`, its faces
/// square to the unit `normal` (the side it stands out to) and to `tangent`; textures from `seed`.
/// Its textures are numbered from 0 and its triangles carry no object label.
pub(super) fn small_box(
    centre: Point3<f64>,
    normal: Vector3<f64>,
    tangent: Vector3<f64>,
    size: f64,
    seed: u64,
) -> (Vec<Triangle>, Vec<Texture>) {
    let mut b = Builder::new(seed);
    let style = b.look(ADDED);
    let axes = [tangent, normal.cross(&tangent), normal];
    let corner = |s: [f64; 3]| centre + (axes[0] * s[0] + axes[1] * s[1] + axes[2] * s[2]) * (0.5 * size);
    // Each face as (c00, c10, c01, c11) with the outward direction; the face against the surface is left out.
    for (axis, sign) in [(0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0), (2, 1.0)] {
        let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
        let point = |a: f64, b: f64| {
            let mut s = [0.0; 3];
            s[axis] = sign;
            s[u] = a;
            s[v] = b;
            corner(s)
        };
        let outward = axes[axis] * sign;
        b.quad([point(-1., -1.), point(1., -1.), point(-1., 1.), point(1., 1.)], outward, FINE_TEXEL, &style);
    }
    for t in &mut b.triangles {
        t.object = super::UNNAMED;
    }
    (b.triangles, b.textures)
}

/// Names accepted by [`build`].
pub(super) const NAMES: &[&str] = &["desk", "shelf", "wall"];

/// World-from-camera for a camera at `eye` looking at `target`, image rows parallel to the floor.
fn look_at(eye: Point3<f64>, target: Point3<f64>) -> Isometry3<f64> {
    let forward = (target - eye).normalize();
    let right = forward.cross(&Vector3::z()).normalize();
    let down = forward.cross(&right);
    let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[right, down, forward]));
    Isometry3::from_parts(Translation3::from(eye.coords), UnitQuaternion::from_rotation_matrix(&rotation))
}

/// Point `i` of `n` steps from `a` to `b`, computed identically whichever end it starts from, so
/// faces sharing an edge share its vertices bit for bit (no cracks between them).
fn edge_point(a: &Point3<f64>, b: &Point3<f64>, i: usize, n: usize) -> Point3<f64> {
    match (2 * i).cmp(&n) {
        std::cmp::Ordering::Less => a + (b - a) * (i as f64 / n as f64),
        std::cmp::Ordering::Equal => Point3::from((a.coords + b.coords) * 0.5),
        std::cmp::Ordering::Greater => b + (a - b) * ((n - i) as f64 / n as f64),
    }
}

fn cells(length: f64) -> usize {
    ((length / MAX_CELL).ceil() as usize).max(1)
}

fn texture_side(length: f64, texel: f64) -> usize {
    ((length / texel).round() as usize).clamp(MIN_TEXTURE_SIDE, MAX_TEXTURE_SIDE)
}

/// A solid box, rotated about the vertical through its centre.
struct Block {
    centre: Point3<f64>,
    half: Vector3<f64>,
    yaw: f64,
}

impl Block {
    fn new(min: [f64; 3], max: [f64; 3]) -> Self {
        let (min, max) = (Vector3::from(min), Vector3::from(max));
        Block { centre: Point3::from((min + max) * 0.5), half: (max - min) * 0.5, yaw: 0.0 }
    }

    fn yawed(mut self, yaw_deg: f64) -> Self {
        self.yaw = yaw_deg.to_radians();
        self
    }

    fn corner(&self, sx: f64, sy: f64, sz: f64) -> Point3<f64> {
        let r = Rotation3::from_axis_angle(&Vector3::z_axis(), self.yaw);
        self.centre + r * Vector3::new(sx * self.half.x, sy * self.half.y, sz * self.half.z)
    }
}

/// Which faces of a block to emit (a box on a surface needs no bottom, a brick no back).
#[derive(Clone, Copy)]
struct Faces {
    bottom: bool,
    back: bool,
}

const ALL_FACES: Faces = Faces { bottom: true, back: true };
const NO_BOTTOM: Faces = Faces { bottom: false, back: true };
const NO_BACK: Faces = Faces { bottom: true, back: false };

/// A flat face's plane, texture mapping and light (as on [`Triangle`]), shared by its triangles.
#[derive(Clone, Copy)]
struct Face {
    normal: Vector3<f64>,
    offset: f64,
    grad_x: Vector3<f64>,
    base_x: f64,
    grad_y: Vector3<f64>,
    base_y: f64,
    texture: u32,
    shade: f32,
}

impl Face {
    /// The face through `on` with unit `normal`, texel gradients `grads` (x, y) and texel
    /// coordinates `texel_on` at `on`, lit by the scene's fixed Lambertian light.
    fn new(on: &Point3<f64>, normal: Vector3<f64>, grads: [Vector3<f64>; 2], texel_on: [f64; 2], texture: u32) -> Face {
        let [grad_x, grad_y] = grads;
        let light = Vector3::from(LIGHT_DIRECTION).normalize();
        Face {
            normal,
            offset: normal.dot(&on.coords),
            grad_x,
            base_x: texel_on[0] - grad_x.dot(&on.coords),
            grad_y,
            base_y: texel_on[1] - grad_y.dot(&on.coords),
            texture,
            shade: AMBIENT + DIFFUSE * normal.dot(&light).abs() as f32,
        }
    }
}

struct Builder {
    rng: ChaCha8Rng,
    triangles: Vec<Triangle>,
    textures: Vec<Texture>,
    /// Object names by label, and the label of the triangles being added.
    objects: Vec<String>,
    object: u32,
}

impl Builder {
    fn new(seed: u64) -> Self {
        Builder {
            rng: ChaCha8Rng::seed_from_u64(seed),
            triangles: Vec::new(),
            textures: Vec::new(),
            objects: vec![String::new()],
            object: super::UNNAMED,
        }
    }

    /// Triangles added from now on belong to the object `name` (one object may be built in parts).
    fn named(&mut self, name: &str) -> &mut Self {
        self.object = match self.objects.iter().position(|o| o == name) {
            Some(i) => i as u32,
            None => {
                self.objects.push(name.to_owned());
                (self.objects.len() - 1) as u32
            }
        };
        self
    }

    /// A style around `base` with random variation: every surface looks different.
    fn style(&mut self, base: [f32; 3], contrast: f32, shapes: f32, print: f32) -> Style {
        let jitter = 25.0;
        let base = base.map(|c| (c + self.rng.random_range(-jitter..jitter)).clamp(BASE_RANGE.0, BASE_RANGE.1));
        Style { base, contrast, shapes, print }
    }

    fn texture(&mut self, width: usize, height: usize, style: &Style) -> u32 {
        let seed = self.rng.random();
        self.textures.push(Texture::generate(width, height, seed, style));
        (self.textures.len() - 1) as u32
    }

    /// Adds a triangle of the current object on `face`.
    fn triangle(&mut self, vertices: [Point3<f64>; 3], face: &Face) {
        let Face { normal, offset, grad_x, base_x, grad_y, base_y, texture, shade } = *face;
        self.triangles.push(Triangle {
            vertices,
            normal,
            offset,
            grad_x,
            base_x,
            grad_y,
            base_y,
            texture,
            shade,
            object: self.object,
        });
    }

    /// A parallelogram face with corners `c00`, `c10 = c00 + u`, `c01 = c00 + v`, `c11`, one texture
    /// of texel size `texel` stretched over it, subdivided into cells of at most [`MAX_CELL`]. The
    /// face is seen only from the side `visible_side` points to (the renderer culls back faces).
    fn quad(&mut self, c: [Point3<f64>; 4], visible_side: Vector3<f64>, texel: f64, style: &Style) {
        let [c00, c10, c01, c11] = c;
        let (len_u, len_v) = ((c10 - c00).norm(), (c01 - c00).norm());
        let (nu, nv) = (cells(len_u), cells(len_v));
        let texture = self.texture(texture_side(len_u, texel), texture_side(len_v, texel), style);
        let (tw, th) = {
            let t = &self.textures[texture as usize];
            (t.width() as f64, t.height() as f64)
        };
        let point = |i: usize, j: usize| -> Point3<f64> {
            if j == 0 {
                edge_point(&c00, &c10, i, nu)
            } else if j == nv {
                edge_point(&c01, &c11, i, nu)
            } else if i == 0 {
                edge_point(&c00, &c01, j, nv)
            } else if i == nu {
                edge_point(&c10, &c11, j, nv)
            } else {
                c00 + (c10 - c00) * (i as f64 / nu as f64) + (c01 - c00) * (j as f64 / nv as f64)
            }
        };
        let eu = c10 - c00;
        let ev = c01 - c00;
        let normal = eu.cross(&ev).normalize();
        let normal = if normal.dot(&visible_side) < 0.0 { -normal } else { normal };
        // Texel coordinates from the dual basis of (eu, ev) in the face plane.
        let gram = nalgebra::Matrix2::new(eu.dot(&eu), eu.dot(&ev), eu.dot(&ev), ev.dot(&ev));
        let Some(inv) = gram.try_inverse() else { return };
        let dual_u = eu * inv[(0, 0)] + ev * inv[(0, 1)];
        let dual_v = eu * inv[(1, 0)] + ev * inv[(1, 1)];
        let face = Face::new(&c00, normal, [dual_u * tw, dual_v * th], [0.0, 0.0], texture);
        for j in 0..nv {
            for i in 0..nu {
                let (p00, p10, p01, p11) = (point(i, j), point(i + 1, j), point(i, j + 1), point(i + 1, j + 1));
                for vertices in [[p00, p10, p11], [p00, p11, p01]] {
                    self.triangle(vertices, &face);
                }
            }
        }
    }

    fn block(&mut self, block: &Block, faces: Faces, texel: f64, style: &Style) {
        let k = |sx, sy, sz| block.corner(sx, sy, sz);
        let s = style;
        let face = |b: &mut Self, c: [Point3<f64>; 4]| {
            let centre = Point3::from((c[0].coords + c[3].coords) * 0.5);
            b.quad(c, centre - block.centre, texel, s);
        };
        // Each face as (c00, c10, c01, c11); the back face is +y (away from the default views).
        face(self, [k(-1., -1., 1.), k(1., -1., 1.), k(-1., 1., 1.), k(1., 1., 1.)]);
        face(self, [k(-1., -1., 1.), k(1., -1., 1.), k(-1., -1., -1.), k(1., -1., -1.)]);
        face(self, [k(-1., -1., 1.), k(-1., 1., 1.), k(-1., -1., -1.), k(-1., 1., -1.)]);
        face(self, [k(1., -1., 1.), k(1., 1., 1.), k(1., -1., -1.), k(1., 1., -1.)]);
        if faces.back {
            face(self, [k(-1., 1., 1.), k(1., 1., 1.), k(-1., 1., -1.), k(1., 1., -1.)]);
        }
        if faces.bottom {
            face(self, [k(-1., -1., -1.), k(1., -1., -1.), k(-1., 1., -1.), k(1., 1., -1.)]);
        }
    }

    /// A vertical prism with `segments` sides (a cylinder, near enough): one texture round the side.
    fn prism(&mut self, base: Point3<f64>, radius: f64, height: f64, segments: usize, texel: f64, style: &Style) {
        let ring = |z: f64| -> Vec<Point3<f64>> {
            (0..segments)
                .map(|i| {
                    let a = std::f64::consts::TAU * i as f64 / segments as f64;
                    base + Vector3::new(radius * a.cos(), radius * a.sin(), z)
                })
                .collect()
        };
        let (bottom, top) = (ring(0.0), ring(height));
        let circumference = std::f64::consts::TAU * radius;
        let side_texture = self.texture(texture_side(circumference, texel), texture_side(height, texel), style);
        let tw = self.textures[side_texture as usize].width() as f64 / segments as f64;
        let th = self.textures[side_texture as usize].height() as f64;
        for i in 0..segments {
            let j = (i + 1) % segments;
            let (b0, b1, t0, t1) = (bottom[i], bottom[j], top[i], top[j]);
            let eu = b1 - b0;
            let ev = t0 - b0;
            let normal = eu.cross(&ev).normalize();
            // Sides are rectangles: the texel gradients are the scaled, orthogonal edge directions.
            let grads = [eu / eu.norm_squared() * tw, -ev / ev.norm_squared() * th];
            let face = Face::new(&b0, normal, grads, [i as f64 * tw, th], side_texture);
            for vertices in [[b0, b1, t1], [b0, t1, t0]] {
                self.triangle(vertices, &face);
            }
        }
        let cap_texture = self.texture(texture_side(2.0 * radius, texel), texture_side(2.0 * radius, texel), style);
        let side = self.textures[cap_texture as usize].width() as f64;
        let centre = base + Vector3::new(0.0, 0.0, height);
        let grads = [Vector3::x() * side / (2.0 * radius), -Vector3::y() * side / (2.0 * radius)];
        let cap = Face::new(&centre, Vector3::z(), grads, [0.5 * side, 0.5 * side], cap_texture);
        for i in 0..segments {
            self.triangle([centre, top[i], top[(i + 1) % segments]], &cap);
        }
    }

    /// A closed room `[min, max]` seen from inside. Faces overlap past the edges by
    /// [`ROOM_OVERLAP`]; `texels` gives (floor, ceiling, north, south, west, east).
    fn room(&mut self, min: [f64; 3], max: [f64; 3], texels: [f64; 6], styles: [&Style; 6]) {
        let o = ROOM_OVERLAP;
        let (x0, y0, z0) = (min[0] - o, min[1] - o, min[2] - o);
        let (x1, y1, z1) = (max[0] + o, max[1] + o, max[2] + o);
        let p = |x, y, z| Point3::new(x, y, z);
        let (fx0, fy0, fz0, fx1, fy1, fz1) = (min[0], min[1], min[2], max[0], max[1], max[2]);
        let faces = [
            [p(x0, y0, fz0), p(x1, y0, fz0), p(x0, y1, fz0), p(x1, y1, fz0)],
            [p(x0, y1, fz1), p(x1, y1, fz1), p(x0, y0, fz1), p(x1, y0, fz1)],
            [p(x0, fy1, z1), p(x1, fy1, z1), p(x0, fy1, z0), p(x1, fy1, z0)],
            [p(x1, fy0, z1), p(x0, fy0, z1), p(x1, fy0, z0), p(x0, fy0, z0)],
            [p(fx0, y0, z1), p(fx0, y1, z1), p(fx0, y0, z0), p(fx0, y1, z0)],
            [p(fx1, y1, z1), p(fx1, y0, z1), p(fx1, y1, z0), p(fx1, y0, z0)],
        ];
        // Seen from inside: each face's visible side points to the room's centre.
        let inward = [Vector3::z(), -Vector3::z(), -Vector3::y(), Vector3::y(), Vector3::x(), -Vector3::x()];
        let names = ROOM_FACES.iter();
        for (((corners, side), (texel, style)), name) in
            faces.into_iter().zip(inward).zip(texels.into_iter().zip(styles)).zip(names)
        {
            self.named(name).quad(corners, side, texel, style);
        }
    }
}

/// Names of a room's faces in [`Builder::room`]'s order: the north face, in front of the default
/// viewpoints, is the `wall`.
const ROOM_FACES: [&str; 6] = ["floor", "ceiling", "wall", "south", "west", "east"];

/// Geometry (object placement) is the same for every seed: only textures follow the seed.
const LAYOUT_SEED: u64 = 0x5ce0e;
/// Texel size of mid-distance surfaces (about 2 m away at the default viewpoint), metres.
const MID_TEXEL: f64 = 0.0025;

/// Base colours stay in this range so that noise and shapes do not clip at black or white.
const BASE_RANGE: (f32, f32) = (60.0, 190.0);
/// Surface looks as (base colour, contrast, shape density, print density).
type Look = ([f32; 3], f32, f32, f32);
const PAINT: Look = ([175.0, 168.0, 158.0], 40.0, 0.6, 0.05);
const FLOOR: Look = ([130.0, 110.0, 90.0], 55.0, 0.8, 0.02);
const WOOD: Look = ([165.0, 125.0, 85.0], 50.0, 1.0, 0.05);
const PRINTED: Look = ([190.0, 180.0, 170.0], 45.0, 1.5, 0.6);
const PLASTIC: Look = ([90.0, 120.0, 160.0], 40.0, 1.2, 0.2);
const CARDBOARD: Look = ([175.0, 140.0, 100.0], 45.0, 0.8, 0.4);
const METAL: Look = ([140.0, 145.0, 150.0], 40.0, 0.8, 0.1);
const BRICK: Look = ([160.0, 85.0, 60.0], 55.0, 0.8, 0.02);
const GLASS: Look = ([70.0, 85.0, 100.0], 35.0, 0.8, 0.05);
/// Objects a scene edit adds: saturated red plastic, unlike anything already there.
const ADDED: Look = ([185.0, 70.0, 60.0], 40.0, 1.2, 0.2);

impl Builder {
    fn look(&mut self, look: Look) -> Style {
        self.style(look.0, look.1, look.2, look.3)
    }

    fn room_with(&mut self, min: [f64; 3], max: [f64; 3], north_texel: f64) {
        let styles = [FLOOR, PAINT, PAINT, PAINT, PAINT, PAINT].map(|l| self.look(l));
        let texels = [COARSE_TEXEL, COARSE_TEXEL, north_texel, COARSE_TEXEL, COARSE_TEXEL, COARSE_TEXEL];
        self.room(min, max, texels, [&styles[0], &styles[1], &styles[2], &styles[3], &styles[4], &styles[5]]);
    }

    fn block_with(&mut self, block: Block, faces: Faces, texel: f64, look: Look) {
        let style = self.look(look);
        self.block(&block, faces, texel, &style);
    }

    fn prism_with(&mut self, base: [f64; 3], radius: f64, height: f64, texel: f64, look: Look) {
        /// Sides of a prism standing in for a cylinder.
        const SEGMENTS: usize = 20;
        let style = self.look(look);
        self.prism(Point3::from(base), radius, height, SEGMENTS, texel, &style);
    }
}
