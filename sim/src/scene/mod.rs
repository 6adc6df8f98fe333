//! Scenes the renderer draws: world-space textured triangles, their textures, a home viewpoint and
//! the colour of rays that hit nothing. Built in (procedural rooms), from RGB-D captures
//! (`rgbd:PATH`, [`capture`]) or from scanned meshes (`mesh:FILE`, glTF 2.0 or OBJ+MTL);
//! [`SceneSpec`] names one. World frame: the built-in rooms' (x east, y north, z up), the capture's
//! pose frame, or the mesh file's own frame; metres.

mod builtin;
pub mod capture;
pub mod edit;
pub mod files;
pub(crate) mod mesh;
mod toml_file;

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::Arc;

use acr_protocol::Intrinsics;
use nalgebra::{Isometry3, Matrix2, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};

use crate::texture::Texture;
use crate::SimError;

/// What a ray that meets no captured or modelled surface shows: a neutral grey.
pub const NEUTRAL_GREY: [u8; 3] = [128, 128, 128];
/// A triangle is degenerate when its doubled area is below this fraction of its squared edges.
const DEGENERATE: f64 = 1e-12;

/// Object label of triangles that belong to no named object (mesh and capture scenes).
pub const UNNAMED: u32 = 0;

/// A world-space triangle with its texture mapping, precomputed for the renderer.
#[derive(Clone)]
pub(crate) struct Triangle {
    pub vertices: [Point3<f64>; 3],
    /// Unit normal `n`, towards the side the face is seen from, and offset `d` of its plane: `n . p = d`.
    pub normal: Vector3<f64>,
    pub offset: f64,
    /// Texel coordinates are affine on the plane: `tx = grad_x . p + base_x` (texel units, texel
    /// centres at integers once 0.5 is subtracted), likewise `ty`.
    pub grad_x: Vector3<f64>,
    pub base_x: f64,
    pub grad_y: Vector3<f64>,
    pub base_y: f64,
    pub texture: u32,
    /// Lighting factor applied to the texture colour.
    pub shade: f32,
    /// The object it belongs to: an index into [`Scene::objects`], [`UNNAMED`] for none.
    pub object: u32,
}

impl Triangle {
    /// A triangle whose texel coordinates (as in [`Triangle::grad_x`]) at its vertices are
    /// `texels`, seen only from the side `towards` points to. `None` when it is degenerate.
    pub(crate) fn mapped(
        vertices: [Point3<f64>; 3],
        texels: [[f64; 2]; 3],
        towards: &Vector3<f64>,
        texture: u32,
        shade: f32,
    ) -> Option<Triangle> {
        let (e1, e2) = (vertices[1] - vertices[0], vertices[2] - vertices[0]);
        let n = e1.cross(&e2);
        // Also refuses NaN: the comparison is then false.
        let sound = n.norm() > DEGENERATE * (e1.norm_squared() + e2.norm_squared());
        if !sound {
            return None;
        }
        let normal = n.normalize();
        let normal = if normal.dot(towards) < 0.0 { -normal } else { normal };
        // Texel gradients in the plane from the dual basis of (e1, e2).
        let gram = Matrix2::new(e1.dot(&e1), e1.dot(&e2), e1.dot(&e2), e2.dot(&e2));
        let inv = gram.try_inverse()?;
        let (d1, d2) = (e1 * inv[(0, 0)] + e2 * inv[(0, 1)], e1 * inv[(1, 0)] + e2 * inv[(1, 1)]);
        let grad = |c: usize| d1 * (texels[1][c] - texels[0][c]) + d2 * (texels[2][c] - texels[0][c]);
        let (grad_x, grad_y) = (grad(0), grad(1));
        let p0 = vertices[0].coords;
        let finite = grad_x.iter().chain(grad_y.iter()).all(|v| v.is_finite());
        finite.then(|| Triangle {
            vertices,
            normal,
            offset: normal.dot(&p0),
            grad_x,
            base_x: texels[0][0] - grad_x.dot(&p0),
            grad_y,
            base_y: texels[0][1] - grad_y.dot(&p0),
            texture,
            shade,
            object: UNNAMED,
        })
    }

    /// The same triangle moved by `by` (world frame): its plane and texture mapping move with it.
    pub(crate) fn translated(&self, by: &Vector3<f64>) -> Triangle {
        Triangle {
            vertices: self.vertices.map(|v| v + by),
            offset: self.offset + self.normal.dot(by),
            base_x: self.base_x - self.grad_x.dot(by),
            base_y: self.base_y - self.grad_y.dot(by),
            ..self.clone()
        }
    }

    /// Texel coordinates (as in [`Triangle::grad_x`]) of a point on the triangle's plane.
    pub(crate) fn texel_at(&self, p: &Point3<f64>) -> (f64, f64) {
        (self.grad_x.dot(&p.coords) + self.base_x, self.grad_y.dot(&p.coords) + self.base_y)
    }

    /// Whether a camera centred at `eye` sees the triangle's front (the renderer culls the rest).
    pub(crate) fn faces(&self, eye: &Point3<f64>) -> bool {
        self.normal.dot(&eye.coords) > self.offset
    }
}

/// A renderable scene: triangles, their textures, the names of its objects and a default
/// viewpoint. Cloning shares the textures (an edit copies only those it paints on).
#[derive(Clone)]
pub struct Scene {
    name: String,
    triangles: Vec<Triangle>,
    textures: Vec<Arc<Texture>>,
    /// Object names by label; label [`UNNAMED`] is the empty name.
    objects: Vec<String>,
    default_world_from_camera: Isometry3<f64>,
    camera: Option<Intrinsics>,
    background: [u8; 3],
}

impl Scene {
    /// Names accepted by [`Scene::builtin`].
    pub const NAMES: &'static [&'static str] = builtin::NAMES;

    /// Builds a built-in scene; textures are determined by `seed`.
    pub fn builtin(name: &str, seed: u64) -> Result<Scene, SimError> {
        let built = builtin::build(name, seed)
            .ok_or_else(|| SimError::UnknownScene { name: name.to_owned(), known: Self::NAMES })?;
        // Rooms are closed: no ray escapes, so the background is never seen.
        Ok(Scene {
            name: name.to_owned(),
            triangles: built.triangles,
            textures: built.textures.into_iter().map(Arc::new).collect(),
            objects: built.objects,
            default_world_from_camera: built.home,
            camera: None,
            background: [0; 3],
        })
    }

    /// A scene from its parts (the loaders'); `name` is the [`SceneSpec`] that names it.
    pub(crate) fn from_parts(
        name: String,
        triangles: Vec<Triangle>,
        textures: Vec<Texture>,
        home: Isometry3<f64>,
        camera: Option<Intrinsics>,
    ) -> Scene {
        Scene {
            name,
            triangles,
            textures: textures.into_iter().map(Arc::new).collect(),
            objects: vec![String::new()],
            default_world_from_camera: home,
            camera,
            background: NEUTRAL_GREY,
        }
    }

    /// The scene's name: the [`SceneSpec`] that names it (`desk`, `rgbd:PATH`, ...).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The camera pose (OpenCV camera frame in the world) looking at the scene's interesting part.
    pub fn default_world_from_camera(&self) -> Isometry3<f64> {
        self.default_world_from_camera
    }

    /// Replaces the default viewpoint ([`Scene::load`]'s `home`).
    pub(crate) fn set_default_world_from_camera(&mut self, world_from_camera: Isometry3<f64>) {
        self.default_world_from_camera = world_from_camera;
    }

    /// The distortion-free camera the scene was captured with, if any (RGB-D captures): a rig
    /// renders through it, so the home view is the first photograph.
    pub fn camera(&self) -> Option<&Intrinsics> {
        self.camera.as_ref()
    }

    /// The colour of rays that meet no surface (holes of a capture, the outside of a mesh).
    pub fn background(&self) -> [u8; 3] {
        self.background
    }

    /// How many triangles the scene draws.
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }

    /// Distance along `direction` (world frame, need not be unit: the result is in its units) to
    /// the nearest surface hit from `origin`. A brute-force reference for tests, not for rendering.
    pub fn ray_cast(&self, origin: &Point3<f64>, direction: &Vector3<f64>) -> Option<f64> {
        self.triangles.iter().filter_map(|t| ray_triangle(origin, direction, &t.vertices)).min_by(f64::total_cmp)
    }

    pub(crate) fn triangles(&self) -> &[Triangle] {
        &self.triangles
    }

    pub(crate) fn textures(&self) -> &[Arc<Texture>] {
        &self.textures
    }

    /// The names of the scene's objects (built-in scenes name theirs: `monitor`, `box2`, `wall`,
    /// ...; [`edit`] acts on them), label [`UNNAMED`] first as the empty name.
    pub fn objects(&self) -> &[String] {
        &self.objects
    }

    /// The label of the object called `name`.
    pub fn object_label(&self, name: &str) -> Option<u32> {
        (!name.is_empty()).then(|| self.objects.iter().position(|o| o == name).map(|i| i as u32)).flatten()
    }

    /// The nearest front-facing triangle on the ray from `origin` along `direction`, as the
    /// renderer would show it: its distance (in `direction`'s units) and index.
    pub(crate) fn visible_hit(&self, origin: &Point3<f64>, direction: &Vector3<f64>) -> Option<(f64, usize)> {
        self.triangles
            .iter()
            .enumerate()
            .filter(|(_, t)| t.faces(origin))
            .filter_map(|(i, t)| ray_triangle(origin, direction, &t.vertices).map(|d| (d, i)))
            .min_by(|a, b| a.0.total_cmp(&b.0))
    }
}

impl fmt::Debug for Scene {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Scene")
            .field("name", &self.name)
            .field("triangles", &self.triangles.len())
            .field("textures", &self.textures.len())
            .field("objects", &self.objects.len())
            .field("default_world_from_camera", &self.default_world_from_camera)
            .finish_non_exhaustive()
    }
}

/// Möller–Trumbore; hits at parameter t > 0 only.
fn ray_triangle(o: &Point3<f64>, d: &Vector3<f64>, v: &[Point3<f64>; 3]) -> Option<f64> {
    let e1 = v[1] - v[0];
    let e2 = v[2] - v[0];
    let p = d.cross(&e2);
    let det = e1.dot(&p);
    if det.abs() < 1e-15 {
        return None;
    }
    let s = o - v[0];
    let a = s.dot(&p) / det;
    let q = s.cross(&e1);
    let b = d.dot(&q) / det;
    if a < 0.0 || b < 0.0 || a + b > 1.0 {
        return None;
    }
    let t = e2.dot(&q) / det;
    (t > 0.0).then_some(t)
}

/// Largest departure from 1 of the norm of a written quaternion (files and command lines print
/// them to 4-6 decimals); within it the quaternion is normalised.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// A pose written `tx ty tz qx qy qz qw` (metres; TUM's order) as an isometry; `None` unless
/// every value is finite and the quaternion has unit length within [`QUATERNION_NORM_TOLERANCE`].
pub fn pose_from_written([tx, ty, tz, qx, qy, qz, qw]: [f64; 7]) -> Option<Isometry3<f64>> {
    let q = Quaternion::new(qw, qx, qy, qz);
    let finite = [tx, ty, tz, qx, qy, qz, qw].iter().all(|v| v.is_finite());
    (finite && (q.norm() - 1.0).abs() <= QUATERNION_NORM_TOLERANCE)
        .then(|| Isometry3::from_parts(Translation3::new(tx, ty, tz), UnitQuaternion::from_quaternion(q)))
}

const RGBD_PREFIX: &str = "rgbd:";
const MESH_PREFIX: &str = "mesh:";
/// File name endings `mesh:` accepts (compared without case).
pub const MESH_EXTENSIONS: &[&str] = &["glb", "gltf", "obj"];

/// Which scene a rig renders, as named on the command line and in suite files: `desk`, `shelf`,
/// `wall`, `rgbd:PATH` or `mesh:FILE`. Paths are kept as given (relative to the working folder).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum SceneSpec {
    /// One of [`Scene::NAMES`].
    Builtin(String),
    /// Registered RGB-D frames in the TUM layout ([`capture`]): their folder, with a scene.toml
    /// in it, or a scene TOML file that says where the folder is.
    Rgbd(PathBuf),
    /// A glTF 2.0 (.glb, .gltf) or OBJ (+MTL) file in metres, home pose from `--home-pose` or a
    /// scene.toml beside the file.
    Mesh(PathBuf),
}

impl SceneSpec {
    /// The same scene with a relative path taken relative to `dir` (suite files name scenes
    /// relative to themselves).
    pub fn relative_to(&self, dir: &Path) -> SceneSpec {
        match self {
            SceneSpec::Builtin(_) => self.clone(),
            SceneSpec::Rgbd(p) => SceneSpec::Rgbd(dir.join(p)),
            SceneSpec::Mesh(p) => SceneSpec::Mesh(dir.join(p)),
        }
    }
}

impl FromStr for SceneSpec {
    type Err = SimError;

    fn from_str(name: &str) -> Result<SceneSpec, SimError> {
        let path = |rest: &str| {
            if rest.is_empty() {
                Err(SimError::EmptyScenePath { name: name.to_owned() })
            } else {
                Ok(PathBuf::from(rest))
            }
        };
        if let Some(rest) = name.strip_prefix(RGBD_PREFIX) {
            return Ok(SceneSpec::Rgbd(path(rest)?));
        }
        if let Some(rest) = name.strip_prefix(MESH_PREFIX) {
            let file = path(rest)?;
            let ext = file.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
            if !ext.is_some_and(|e| MESH_EXTENSIONS.contains(&e.as_str())) {
                return Err(SimError::UnsupportedMesh { path: file, known: MESH_EXTENSIONS });
            }
            return Ok(SceneSpec::Mesh(file));
        }
        if Scene::NAMES.contains(&name) {
            return Ok(SceneSpec::Builtin(name.to_owned()));
        }
        Err(SimError::UnknownScene { name: name.to_owned(), known: Scene::NAMES })
    }
}

impl fmt::Display for SceneSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SceneSpec::Builtin(name) => f.write_str(name),
            SceneSpec::Rgbd(p) => write!(f, "{RGBD_PREFIX}{}", p.display()),
            SceneSpec::Mesh(p) => write!(f, "{MESH_PREFIX}{}", p.display()),
        }
    }
}
