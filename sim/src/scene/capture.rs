//! Scenes from registered RGB-D captures in the TUM layout (`rgbd:PATH`): a folder with
//! `associations.txt` (per row: rgb stamp, rgb file, depth stamp, depth file), `frames_gt.txt`
//! (`stamp tx ty tz qx qy qz qw` per rgb stamp: the colour camera's world_from_camera), the images
//! and a scene.toml; PATH is the folder or a TOML file that names it (`dir`).
//!
//! Each depth map becomes a grid mesh: a vertex at the measured depth on the undistorted ray of
//! every `grid_step`-th pixel, texel coordinates from the photograph's own pixels, and no triangle
//! across a depth jump of more than [`DEPTH_JUMP`]. Frames after the first add only the cells the
//! frames before them did not see (tested by rendering what is there from the new frame's pose),
//! so every surface keeps one photograph. Home: the first frame's pose. What the frames so far
//! show is drawn by the renderer (`render::coverage`, which calls `fuse`): scenes do not
//! depend on the renderer that draws them.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use acr_protocol::{Intrinsics, ValidationError};
use image::DynamicImage;
use nalgebra::{Isometry3, Point3};

use super::files::{open_image, read_text};
use super::toml_file::{self, field_error, CaptureToml, SCENE_TOML};
use super::{pose_from_written, Scene, SceneSpec, Triangle};
use crate::camera::undistort;
use crate::texture::Texture;
use crate::SimError;

/// Depth-map pixels between neighbouring vertices: 160 x 120 vertices for a 640 x 480 capture
/// (38 k triangles), few enough to render at well over 20 frames/s, while the texture keeps
/// every pixel of the photograph.
pub const DEFAULT_GRID_STEP: u32 = 4;
/// Largest `grid_step` accepted.
pub const MAX_GRID_STEP: u32 = 32;
/// Neighbouring vertices whose depths differ by more than this fraction of the nearer one lie on
/// different surfaces: no triangle joins them. A surface 80 degrees from facing the camera changes
/// depth by about 4 % over 4 pixels at 517 px focal length; an object edge by far more.
pub const DEPTH_JUMP: f64 = 0.05;
/// Most frames one scene fuses (each keeps its photograph, 8 bytes a pixel, as a texture).
pub const MAX_FRAMES: usize = 32;
/// Most data rows read from associations.txt or frames_gt.txt (each file is also at most
/// [`MAX_TEXT_FILE_BYTES`](super::files::MAX_TEXT_FILE_BYTES)).
pub const MAX_ROWS: usize = 1 << 20;
/// Largest gap between an rgb stamp and the stamp of the pose given for it, seconds.
const POSE_GAP_S: f64 = 1e-3;
const ASSOCIATIONS: &str = "associations.txt";
const POSES: &str = "frames_gt.txt";
/// Lighting factor of photograph textures: they are lit already.
const UNLIT: f32 = 1.0;

/// One row of associations.txt with its pose.
struct Row {
    rgb: PathBuf,
    depth: PathBuf,
    world_from_camera: Isometry3<f64>,
}

/// The checked contents of a scene.toml.
struct Settings {
    /// The colour camera with its distortion, sized to the images.
    camera: Intrinsics,
    depth_scale: f64,
    step: usize,
}

/// Builds the scene of the capture at `path` (a folder with a scene.toml, or a scene TOML file);
/// `coverage(scene, pinhole, world_from_camera)` is the depth (metres, row-major, 0 where no
/// surface) that `scene`, the frames fused so far, shows through the distortion-free camera
/// `pinhole` from a new frame's pose.
pub(crate) fn fuse(
    path: &Path,
    mut coverage: impl FnMut(&Scene, &Intrinsics, &Isometry3<f64>) -> Vec<f32>,
) -> Result<Scene, SimError> {
    let (toml_path, base) = if path.is_dir() {
        (path.join(SCENE_TOML), path.to_owned())
    } else {
        (path.to_owned(), path.parent().map(Path::to_owned).unwrap_or_default())
    };
    let cfg: CaptureToml = toml_file::read(&toml_path)?;
    let dir = cfg.dir.as_ref().map(|d| base.join(d)).unwrap_or(base);
    let rows = read_rows(&dir)?;
    let selected = select(cfg.frames.as_deref(), rows.len(), &toml_path)?;
    let name = SceneSpec::Rgbd(path.to_owned()).to_string();
    let mut settings: Option<Settings> = None;
    let mut scene = Scene::from_parts(name.clone(), Vec::new(), Vec::new(), rows[selected[0]].world_from_camera, None);
    for &index in &selected {
        let row = &rows[index];
        let (width, height, rgb) = load_rgb(&row.rgb)?;
        let depth = load_depth(&row.depth, width, height)?;
        let s = match &settings {
            Some(s) if (s.camera.width, s.camera.height) == (width, height) => s,
            Some(s) => {
                let what = format!("{width}x{height}, the first frame is {}x{}", s.camera.width, s.camera.height);
                return Err(SimError::ImageContent { path: row.rgb.clone(), what });
            }
            None => settings.insert(Settings::check(&cfg, &toml_path, width, height)?),
        };
        let texture = Texture::from_rgb(width as usize, height as usize, &rgb)
            .ok_or_else(|| SimError::ImageContent { path: row.rgb.clone(), what: "too large for a texture".into() })?;
        let grid = Grid::new(s, &depth);
        // What the frames so far show from this one's pose: only cells they miss are added.
        let seen = (!scene.triangles.is_empty()).then(|| {
            let pinhole = Intrinsics { distortion: Vec::new(), ..s.camera.clone() };
            coverage(&scene, &pinhole, &row.world_from_camera)
        });
        scene.textures.push(Arc::new(texture));
        let texture = (scene.textures.len() - 1) as u32;
        grid.add_cells(&mut scene, seen.as_deref(), &row.world_from_camera, texture);
    }
    if scene.triangles.is_empty() {
        return Err(SimError::EmptyScene { name });
    }
    scene.camera = settings.map(|s| Intrinsics { distortion: Vec::new(), ..s.camera });
    Ok(scene)
}

impl Settings {
    fn check(cfg: &CaptureToml, path: &Path, width: u32, height: u32) -> Result<Settings, SimError> {
        let [fx, fy, cx, cy] = cfg.intrinsics;
        let camera = Intrinsics { fx, fy, cx, cy, width, height, distortion: cfg.distortion.clone() };
        camera.validate().map_err(|e| {
            let field = match e {
                ValidationError::BadDistortion { .. } | ValidationError::BadIntrinsics { field: "distortion", .. } => {
                    "distortion"
                }
                _ => "intrinsics",
            };
            field_error(path, field, e.to_string())
        })?;
        if !(cfg.depth_scale.is_finite() && cfg.depth_scale > 0.0) {
            return Err(field_error(path, "depth_scale", "must be finite and positive (units per metre)"));
        }
        let step = cfg.grid_step.unwrap_or(DEFAULT_GRID_STEP);
        if !(1..=MAX_GRID_STEP).contains(&step) {
            return Err(field_error(path, "grid_step", format!("{step} must be between 1 and {MAX_GRID_STEP}")));
        }
        Ok(Settings { camera, depth_scale: cfg.depth_scale, step: step as usize })
    }
}

/// The rows to fuse: `frames` checked against the rows there are, or all of them.
fn select(frames: Option<&[usize]>, rows: usize, path: &Path) -> Result<Vec<usize>, SimError> {
    let selected: Vec<usize> = frames.map(<[usize]>::to_vec).unwrap_or_else(|| (0..rows).collect());
    if selected.is_empty() {
        return Err(field_error(path, "frames", format!("no frame to build from ({ASSOCIATIONS} has {rows} rows)")));
    }
    if selected.len() > MAX_FRAMES {
        return Err(field_error(path, "frames", format!("{} frames; at most {MAX_FRAMES}", selected.len())));
    }
    if let Some(bad) = selected.iter().find(|&&i| i >= rows) {
        return Err(field_error(path, "frames", format!("row {bad} does not exist: {ASSOCIATIONS} has {rows} rows")));
    }
    if let Some((i, f)) = selected.iter().enumerate().find(|(i, f)| selected[..*i].contains(f)) {
        return Err(field_error(path, "frames", format!("row {f} is listed twice (entry {i})")));
    }
    Ok(selected)
}

/// Lines that carry data, numbered from 1: no blank lines, no `#` comments.
fn data_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines().enumerate().map(|(i, l)| (i + 1, l.trim())).filter(|(_, l)| !l.is_empty() && !l.starts_with('#'))
}

/// [`data_lines`] of `path`, refused past the [`MAX_ROWS`]-th.
fn rows_of(path: &Path, text: &str) -> Result<Vec<(usize, String)>, SimError> {
    let mut out = Vec::new();
    for (line, l) in data_lines(text) {
        if out.len() == MAX_ROWS {
            return Err(SimError::SceneData { path: path.to_owned(), line, what: format!("over {MAX_ROWS} rows") });
        }
        out.push((line, l.to_owned()));
    }
    Ok(out)
}

/// The pose of `poses` (sorted by stamp) nearest `stamp`, if within [`POSE_GAP_S`]: a binary
/// search, so matching n rows to n poses is O(n log n).
fn nearest_pose(poses: &[(f64, Isometry3<f64>)], stamp: f64) -> Option<Isometry3<f64>> {
    let after = poses.partition_point(|p| p.0 < stamp);
    let candidates = [after.checked_sub(1), Some(after)];
    let nearest = candidates
        .into_iter()
        .flatten()
        .filter_map(|i| poses.get(i))
        .min_by(|a, b| (a.0 - stamp).abs().total_cmp(&(b.0 - stamp).abs()))?;
    ((nearest.0 - stamp).abs() <= POSE_GAP_S).then_some(nearest.1)
}

/// associations.txt, each row with the pose of frames_gt.txt nearest its rgb stamp.
fn read_rows(dir: &Path) -> Result<Vec<Row>, SimError> {
    let (assoc_path, poses_path) = (dir.join(ASSOCIATIONS), dir.join(POSES));
    let mut poses = read_poses(&poses_path)?;
    poses.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut rows = Vec::new();
    for (line, text) in rows_of(&assoc_path, &read_text(&assoc_path)?)? {
        let bad = |what: String| SimError::SceneData { path: assoc_path.clone(), line, what };
        let f: Vec<&str> = text.split_whitespace().collect();
        let [stamp, rgb, _, depth, ..] = f[..] else {
            return Err(bad("expected: rgb_stamp rgb_file depth_stamp depth_file".into()));
        };
        let stamp = stamp.parse().ok().filter(|s: &f64| s.is_finite());
        let stamp = stamp.ok_or_else(|| bad(format!("rgb stamp {stamp:?} is not a finite number")))?;
        let Some(world_from_camera) = nearest_pose(&poses, stamp) else {
            return Err(bad(format!("{POSES} has no pose within {POSE_GAP_S} s of rgb stamp {stamp}")));
        };
        rows.push(Row { rgb: dir.join(rgb), depth: dir.join(depth), world_from_camera });
    }
    if rows.is_empty() {
        return Err(SimError::SceneData { path: assoc_path, line: 0, what: "no rows".into() });
    }
    Ok(rows)
}

/// frames_gt.txt: `stamp tx ty tz qx qy qz qw` per line, world_from_camera.
fn read_poses(path: &Path) -> Result<Vec<(f64, Isometry3<f64>)>, SimError> {
    let mut poses = Vec::new();
    for (line, text) in rows_of(path, &read_text(path)?)? {
        let bad = |what: &str| SimError::SceneData { path: path.to_owned(), line, what: what.to_owned() };
        let v: Vec<f64> = text
            .split_whitespace()
            .map(str::parse)
            .collect::<Result<_, _>>()
            .map_err(|_| bad("expected eight numbers: stamp tx ty tz qx qy qz qw"))?;
        let [stamp, tx, ty, tz, qx, qy, qz, qw] = v[..] else {
            return Err(bad("expected eight numbers: stamp tx ty tz qx qy qz qw"));
        };
        if !stamp.is_finite() {
            return Err(bad("the stamp is not finite"));
        }
        let pose = pose_from_written([tx, ty, tz, qx, qy, qz, qw])
            .ok_or_else(|| bad("the pose is not finite or its quaternion is not of unit length"))?;
        poses.push((stamp, pose));
    }
    Ok(poses)
}

fn load_rgb(path: &Path) -> Result<(u32, u32, Vec<u8>), SimError> {
    let img = open_image(path)?.into_rgb8();
    let (w, h) = img.dimensions();
    acr_protocol::camera::validate_size(w, h)
        .map_err(|e| SimError::ImageContent { path: path.to_owned(), what: e.to_string() })?;
    Ok((w, h, img.into_raw()))
}

/// A 16-bit grey depth image of the given size (raw units, 0 = no reading).
fn load_depth(path: &Path, width: u32, height: u32) -> Result<Vec<u16>, SimError> {
    let content = |what: String| SimError::ImageContent { path: path.to_owned(), what };
    match open_image(path)? {
        DynamicImage::ImageLuma16(img) if img.dimensions() == (width, height) => Ok(img.into_raw()),
        DynamicImage::ImageLuma16(img) => {
            Err(content(format!("depth is {:?}, the colour image {width}x{height}", img.dimensions())))
        }
        other => Err(content(format!("depth must be 16-bit grey, not {:?}", other.color()))),
    }
}

/// The pixel of grid vertex `(i, j)`: every `step`-th, and the last row and column, so the mesh
/// reaches the image's edges.
fn grid_pixel(i: usize, j: usize, step: usize, width: usize, height: usize) -> (usize, usize) {
    ((i * step).min(width - 1), (j * step).min(height - 1))
}

/// One frame's vertex grid: the camera-frame point of every `step`-th pixel with a depth reading.
struct Grid<'a> {
    settings: &'a Settings,
    cols: usize,
    rows: usize,
    /// Row-major, `cols * rows`.
    points: Vec<Option<Point3<f64>>>,
}

impl<'a> Grid<'a> {
    fn new(settings: &'a Settings, depth: &[u16]) -> Grid<'a> {
        let (k, step) = (&settings.camera, settings.step);
        let (width, height) = (k.width as usize, k.height as usize);
        let (cols, rows) = ((width - 1).div_ceil(step) + 1, (height - 1).div_ceil(step) + 1);
        let mut points = Vec::with_capacity(cols * rows);
        for j in 0..rows {
            for i in 0..cols {
                let (u, v) = grid_pixel(i, j, step, width, height);
                let raw = depth[v * width + u];
                points.push((raw > 0).then(|| {
                    let z = raw as f64 / settings.depth_scale;
                    let (x, y) = undistort(k, u as f64, v as f64);
                    Point3::new(x * z, y * z, z)
                }));
            }
        }
        Grid { settings, cols, rows, points }
    }

    /// Whether camera-frame vertex `p` shows a surface that `seen` (the depth already rendered from this
    /// camera, through its pinhole) lacks: nothing there, or only something farther away.
    fn is_new(&self, p: &Point3<f64>, seen: Option<&[f32]>) -> bool {
        let Some(seen) = seen else { return true };
        let k = &self.settings.camera;
        let (u, v) = ((k.fx * p.x / p.z + k.cx).round(), (k.fy * p.y / p.z + k.cy).round());
        if !(u >= 0.0 && v >= 0.0 && u < k.width as f64 && v < k.height as f64) {
            return true;
        }
        let e = seen[v as usize * k.width as usize + u as usize] as f64;
        e <= 0.0 || e > p.z * (1.0 + DEPTH_JUMP)
    }

    /// Adds the triangles of every cell with a vertex that `seen` lacks (all of them without
    /// `seen`), in world coordinates, textured with `texture` (this frame's photograph).
    fn add_cells(&self, scene: &mut Scene, seen: Option<&[f32]>, world_from_camera: &Isometry3<f64>, texture: u32) {
        let new: Vec<bool> = self.points.iter().map(|p| p.as_ref().is_some_and(|p| self.is_new(p, seen))).collect();
        let eye = Point3::from(world_from_camera.translation.vector);
        let at = |i: usize, j: usize| j * self.cols + i;
        let z = |n: usize| self.points[n].map(|p| p.z);
        for j in 0..self.rows - 1 {
            for i in 0..self.cols - 1 {
                let [a, b, c, d] = [at(i, j), at(i + 1, j), at(i, j + 1), at(i + 1, j + 1)];
                if ![a, b, c, d].iter().any(|&n| new[n]) {
                    continue;
                }
                // Split along the diagonal whose ends are nearer in depth (it follows creases).
                let a_d = match (z(a), z(b), z(c), z(d)) {
                    (Some(za), Some(zb), Some(zc), Some(zd)) => (za - zd).abs() <= (zb - zc).abs(),
                    (Some(_), _, _, Some(_)) => true,
                    _ => false,
                };
                let halves = if a_d { [[a, b, d], [a, d, c]] } else { [[a, b, c], [b, d, c]] };
                for corners in halves {
                    let Some(tri) = self.triangle(corners, world_from_camera, &eye, texture) else { continue };
                    scene.triangles.push(tri);
                }
            }
        }
    }

    /// The world-space triangle on grid vertices `corners`, unless one has no depth or two are
    /// on different surfaces.
    fn triangle(
        &self,
        corners: [usize; 3],
        world_from_camera: &Isometry3<f64>,
        eye: &Point3<f64>,
        texture: u32,
    ) -> Option<Triangle> {
        let [p, q, r] = corners.map(|n| self.points[n]);
        let (p, q, r) = (p?, q?, r?);
        let joined = |a: f64, b: f64| (a - b).abs() <= DEPTH_JUMP * a.min(b);
        if !(joined(p.z, q.z) && joined(q.z, r.z) && joined(p.z, r.z)) {
            return None;
        }
        let (k, step) = (&self.settings.camera, self.settings.step);
        // The photograph's pixel (u, v) is centred on texel coordinate (u + 1/2, v + 1/2).
        let texel = |n: usize| {
            let (u, v) = grid_pixel(n % self.cols, n / self.cols, step, k.width as usize, k.height as usize);
            [u as f64 + 0.5, v as f64 + 0.5]
        };
        let world = [p, q, r].map(|v| world_from_camera * v);
        let towards = eye - world[0];
        Triangle::mapped(world, corners.map(texel), &towards, texture, UNLIT)
    }
}

#[cfg(test)]
mod tests {
    use std::fmt::Write;

    use super::*;

    /// 10^5 rows, each matched to its pose among 10^5 (written in reverse order): a search per
    /// row, where the former scan of every pose per row made 10^10 comparisons.
    #[test]
    fn many_rows_match_their_poses() {
        let dir = std::env::temp_dir().join(format!("acr-sim-capture-rows-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        const N: usize = 100_000;
        let (mut assoc, mut poses) = (String::new(), String::new());
        for i in 0..N {
            let stamp = i as f64 * 0.01;
            writeln!(assoc, "{:.4} rgb/{i}.png {stamp:.4} depth/{i}.png", stamp + 0.0004).expect("format");
            let j = N - 1 - i;
            writeln!(poses, "{:.4} {j} 0 0 0 0 0 1", j as f64 * 0.01).expect("format");
        }
        std::fs::write(dir.join(ASSOCIATIONS), assoc).expect("write");
        std::fs::write(dir.join(POSES), poses).expect("write");
        let rows = read_rows(&dir).expect("rows");
        assert_eq!(rows.len(), N);
        for (i, row) in rows.iter().enumerate() {
            assert_eq!(row.world_from_camera.translation.x, i as f64);
        }
        std::fs::write(dir.join(ASSOCIATIONS), "2000.5 rgb/0.png 2000.5 depth/0.png\n").expect("write");
        let message = read_rows(&dir).err().expect("no pose near 2000.5").to_string();
        assert!(message.contains("no pose within"), "{message}");
        std::fs::remove_dir_all(&dir).expect("clean up");
    }

    /// associations.txt as a FIFO or `/dev/zero` would never end: only regular files are read.
    #[test]
    fn only_regular_files_are_read() {
        let err = read_text(Path::new("/dev/zero")).expect_err("refused");
        assert!(err.to_string().contains("not a regular file"), "{err}");
    }
}
