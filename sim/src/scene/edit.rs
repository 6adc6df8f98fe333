//! Scene edits: what changes in a scene between the reference photograph and the relocalization
//! (`acr sim --edit`, a change suite's `edit` field). An edit removes or moves a named object,
//! adds a small box on a named surface, or paints a stain or a thin crack-like mark on one. Edits
//! that place something choose the spot from a seed among the points of the surface that the
//! reference view sees, so the change is always in the picture. Written `kind:target[,numbers]`,
//! metres throughout: `remove:box2`, `move:box2,0.002,0,0` (world x east, y north, z up),
//! `add:desk,0.03` (side), `stain:wall,0.03` (diameter), `crack:wall,0.08` (length).

use std::fmt;
use std::str::FromStr;
use std::sync::Arc;

use acr_protocol::Intrinsics;
use nalgebra::{Isometry3, Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{builtin, Scene};
use crate::SimError;

/// Largest size, move or length an edit takes, metres.
pub const MAX_EDIT_M: f64 = 0.5;
/// Random pixels of the reference view tried when placing an edit on its surface.
const PLACEMENT_TRIES: usize = 4000;
/// Placed edits keep off the outer 15% of the reference view on every side.
const PLACEMENT_MARGIN: f64 = 0.15;
/// Colour factor and width (metres) of a crack; colour factor of a stain (a brown, dark blot).
const CRACK_FACTOR: [f32; 3] = [0.3, 0.3, 0.3];
const CRACK_WIDTH_M: f64 = 0.002;
const STAIN_FACTOR: [f32; 3] = [0.55, 0.45, 0.35];
/// Soft edge of painted marks, texels.
const SOFT_EDGE: f64 = 1.0;
/// An added box stands this far off its surface, metres (no z-fighting with it).
const STANDOFF_M: f64 = 0.0005;
/// RNG stream of the edits (stream 0 makes the scene's textures, the rig's are above 2^48).
const STREAM_EDITS: u64 = 3 << 48;

/// One change to a scene.
#[derive(Clone, Debug, PartialEq)]
pub enum SceneEdit {
    /// The object disappears.
    Remove {
        /// The object's name.
        object: String,
    },
    /// The object moves by `by_m` (world frame, metres).
    Move {
        /// The object's name.
        object: String,
        /// How far it moves, world frame, metres.
        by_m: [f64; 3],
    },
    /// A box of side `size_m` appears on the surface of object `on`.
    Add {
        /// The object whose surface it stands on.
        on: String,
        /// The box's side, metres.
        size_m: f64,
    },
    /// A dark blot of about `diameter_m` on the surface of object `on`.
    Stain {
        /// The object whose surface it marks.
        on: String,
        /// About how wide it is, metres.
        diameter_m: f64,
    },
    /// A thin dark jagged line of `length_m` on the surface of object `on`.
    Crack {
        /// The object whose surface it marks.
        on: String,
        /// How long it is, metres.
        length_m: f64,
    },
}

impl SceneEdit {
    fn target(&self) -> &str {
        match self {
            SceneEdit::Remove { object } | SceneEdit::Move { object, .. } => object,
            SceneEdit::Add { on, .. } | SceneEdit::Stain { on, .. } | SceneEdit::Crack { on, .. } => on,
        }
    }
}

impl FromStr for SceneEdit {
    type Err = SimError;

    fn from_str(text: &str) -> Result<SceneEdit, SimError> {
        let bad = |reason: &str| SimError::BadEdit { edit: text.to_owned(), reason: reason.to_owned() };
        let (kind, rest) = text.split_once(':').ok_or_else(|| {
            bad("expected KIND:TARGET[,NUMBERS] with KIND remove, move, add, stain or crack (e.g. remove:box2)")
        })?;
        let mut parts = rest.split(',');
        let target = parts.next().unwrap_or_default().trim().to_owned();
        if target.is_empty() {
            return Err(bad("names no object"));
        }
        let numbers = parts
            .map(|p| p.trim().parse::<f64>().ok().filter(|v| v.is_finite() && v.abs() <= MAX_EDIT_M))
            .collect::<Option<Vec<f64>>>()
            .ok_or_else(|| bad(&format!("numbers must be finite, in metres, at most {MAX_EDIT_M} in size")))?;
        let size = |what: &str| match numbers.as_slice() {
            [v] if *v > 0.0 => Ok(*v),
            _ => Err(bad(&format!("takes one positive number, the {what} in metres"))),
        };
        Ok(match kind {
            "remove" if numbers.is_empty() => SceneEdit::Remove { object: target },
            "remove" => return Err(bad("takes no numbers")),
            "move" => match numbers.as_slice() {
                [x, y, z] if [x, y, z].iter().any(|v| **v != 0.0) => {
                    SceneEdit::Move { object: target, by_m: [*x, *y, *z] }
                }
                _ => return Err(bad("takes three numbers, not all zero: x,y,z in metres (world frame)")),
            },
            "add" => SceneEdit::Add { on: target, size_m: size("side")? },
            "stain" => SceneEdit::Stain { on: target, diameter_m: size("diameter")? },
            "crack" => SceneEdit::Crack { on: target, length_m: size("length")? },
            _ => return Err(bad("KIND is one of remove, move, add, stain, crack")),
        })
    }
}

impl fmt::Display for SceneEdit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SceneEdit::Remove { object } => write!(f, "remove:{object}"),
            SceneEdit::Move { object, by_m: [x, y, z] } => write!(f, "move:{object},{x},{y},{z}"),
            SceneEdit::Add { on, size_m } => write!(f, "add:{on},{size_m}"),
            SceneEdit::Stain { on, diameter_m } => write!(f, "stain:{on},{diameter_m}"),
            SceneEdit::Crack { on, length_m } => write!(f, "crack:{on},{length_m}"),
        }
    }
}

/// The view that edits are placed in: what the reference photograph sees.
pub struct View<'a> {
    /// The reference camera.
    pub intrinsics: &'a Intrinsics,
    /// Where the reference was taken from.
    pub world_from_camera: &'a Isometry3<f64>,
}

/// `scene` with `edits` applied in order; `seed` places and draws them (the same seed and view
/// give the same edited scene). An edit that names an unknown object, or a surface the view does
/// not see, is an error.
pub fn apply(scene: &Scene, edits: &[SceneEdit], seed: u64, view: &View<'_>) -> Result<Scene, SimError> {
    let mut out = scene.clone();
    for (i, edit) in edits.iter().enumerate() {
        let label = out.object_label(edit.target()).ok_or_else(|| SimError::UnknownObject {
            edit: edit.to_string(),
            scene: scene.name().to_owned(),
            known: out.objects().iter().filter(|o| !o.is_empty()).cloned().collect(),
        })?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(STREAM_EDITS | i as u64);
        match edit {
            SceneEdit::Remove { .. } => out.triangles.retain(|t| t.object != label),
            SceneEdit::Move { by_m, .. } => {
                let by = Vector3::from(*by_m);
                for t in out.triangles.iter_mut().filter(|t| t.object == label) {
                    *t = t.translated(&by);
                }
            }
            SceneEdit::Add { size_m, .. } => {
                let spot = place(&out, label, view, 0.0, &mut rng).ok_or_else(|| not_seen(edit))?;
                let t = &out.triangles[spot.triangle];
                let (normal, tangent) = (t.normal, any_tangent(&t.normal));
                let centre = spot.point + normal * (0.5 * size_m + STANDOFF_M);
                let (mut triangles, textures) = builtin::small_box(centre, normal, tangent, *size_m, rng.random());
                let base = out.textures.len() as u32;
                out.textures.extend(textures.into_iter().map(Arc::new));
                let name = format!("added{}", i + 1);
                out.objects.push(name);
                let object = (out.objects.len() - 1) as u32;
                for t in &mut triangles {
                    t.texture += base;
                    t.object = object;
                }
                out.triangles.extend(triangles);
            }
            SceneEdit::Stain { diameter_m, .. } => {
                let spot = place(&out, label, view, 0.5 * diameter_m, &mut rng).ok_or_else(|| not_seen(edit))?;
                let lobes: [(f64, f64); 2] = [(0.25, rng.random_range(0.0..6.3)), (0.15, rng.random_range(0.0..6.3))];
                let radius = 0.5 * diameter_m / (1.0 + lobes[0].0 + lobes[1].0);
                paint(&mut out, spot.triangle, &spot.point, 0.5 * diameter_m, STAIN_FACTOR, |d: Vector3<f64>| {
                    let angle = d.y.atan2(d.x);
                    let r = radius
                        * (1.0
                            + lobes[0].0 * (3.0 * angle + lobes[0].1).sin()
                            + lobes[1].0 * (5.0 * angle + lobes[1].1).sin());
                    r - d.norm()
                });
            }
            SceneEdit::Crack { length_m, .. } => {
                let spot = place(&out, label, view, 0.5 * length_m, &mut rng).ok_or_else(|| not_seen(edit))?;
                let path = crack_path(*length_m, &mut rng);
                paint(&mut out, spot.triangle, &spot.point, 0.5 * length_m + CRACK_WIDTH_M, CRACK_FACTOR, |d| {
                    let p = nalgebra::Vector2::new(d.x, d.y);
                    0.5 * CRACK_WIDTH_M
                        - path.windows(2).map(|s| segment_distance(&p, &s[0], &s[1])).fold(f64::MAX, f64::min)
                });
            }
        }
    }
    if out.triangles.is_empty() {
        return Err(SimError::EmptyScene { name: scene.name().to_owned() });
    }
    Ok(out)
}

fn not_seen(edit: &SceneEdit) -> SimError {
    SimError::EditNotSeen { edit: edit.to_string(), tries: PLACEMENT_TRIES }
}

/// A point of object `label` that the view sees, on a triangle whose texture reaches `reach`
/// metres around it.
struct Spot {
    triangle: usize,
    point: Point3<f64>,
}

fn place(scene: &Scene, label: u32, view: &View<'_>, reach: f64, rng: &mut ChaCha8Rng) -> Option<Spot> {
    let k = view.intrinsics;
    let (w, h) = (k.width as f64, k.height as f64);
    let eye = Point3::from(view.world_from_camera.translation.vector);
    let candidates = scene.triangles.iter().any(|t| t.object == label && t.faces(&eye));
    if !candidates {
        return None;
    }
    for _ in 0..PLACEMENT_TRIES {
        let u = rng.random_range(PLACEMENT_MARGIN * w..(1.0 - PLACEMENT_MARGIN) * w);
        let v = rng.random_range(PLACEMENT_MARGIN * h..(1.0 - PLACEMENT_MARGIN) * h);
        let ray = view.world_from_camera.rotation * Vector3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0);
        let Some((distance, triangle)) = scene.visible_hit(&eye, &ray) else { continue };
        let t = &scene.triangles[triangle];
        if t.object != label {
            continue;
        }
        let point = eye + ray * distance;
        // The mark must fit in the face's texture: its texels reach `reach` round the point.
        let (tx, ty) = t.texel_at(&point);
        let texture = &scene.textures[t.texture as usize];
        let (rx, ry) = (reach * t.grad_x.norm() + 2.0, reach * t.grad_y.norm() + 2.0);
        let inside =
            tx - rx >= 0.0 && ty - ry >= 0.0 && tx + rx <= texture.width() as f64 && ty + ry <= texture.height() as f64;
        if inside {
            return Some(Spot { triangle, point });
        }
    }
    None
}

/// Paints on the texture of `triangle` round `point` (within `reach` metres): texels where
/// `inside(d)` (signed distance inside the mark, metres, of the offset `d` from the point in the
/// face plane's tangent coordinates) is positive are darkened by `factor`, with a soft edge.
fn paint(
    scene: &mut Scene,
    triangle: usize,
    point: &Point3<f64>,
    reach: f64,
    factor: [f32; 3],
    inside: impl Fn(Vector3<f64>) -> f64,
) {
    let t = scene.triangles[triangle].clone();
    let (tx, ty) = t.texel_at(point);
    let texture = Arc::make_mut(&mut scene.textures[t.texture as usize]);
    // Texel coordinates are affine on the plane: invert the 2x2 map of the two tangents.
    let e1 = any_tangent(&t.normal);
    let e2 = t.normal.cross(&e1);
    let m = nalgebra::Matrix2::new(t.grad_x.dot(&e1), t.grad_x.dot(&e2), t.grad_y.dot(&e1), t.grad_y.dot(&e2));
    let Some(inv) = m.try_inverse() else { return };
    let texel_m = 1.0 / t.grad_x.norm().max(t.grad_y.norm());
    let (rx, ry) = (reach * t.grad_x.norm() + 2.0, reach * t.grad_y.norm() + 2.0);
    let (x0, x1) = ((tx - rx).floor().max(0.0) as usize, (tx + rx).ceil() as usize);
    let (y0, y1) = ((ty - ry).floor().max(0.0) as usize, (ty + ry).ceil() as usize);
    for y in y0..=y1 {
        for x in x0..=x1 {
            // Texel centres sit at integer + 0.5 in these coordinates.
            let d = inv * nalgebra::Vector2::new(x as f64 + 0.5 - tx, y as f64 + 0.5 - ty);
            let signed = inside(Vector3::new(d.x, d.y, 0.0)) / texel_m;
            let alpha = ((signed + 0.5 * SOFT_EDGE) / SOFT_EDGE).clamp(0.0, 1.0);
            if alpha > 0.0 {
                texture.darken(x, y, factor, alpha as f32);
            }
        }
    }
}

/// A unit vector square to `n`.
fn any_tangent(n: &Vector3<f64>) -> Vector3<f64> {
    let helper = if n.z.abs() < 0.9 { Vector3::z() } else { Vector3::x() };
    n.cross(&helper).normalize()
}

/// A jagged line of `length` metres through the origin: 2 mm steps, the heading wandering.
fn crack_path(length: f64, rng: &mut ChaCha8Rng) -> Vec<nalgebra::Vector2<f64>> {
    const STEP: f64 = 0.002;
    let steps = ((length / STEP).ceil() as usize).max(1);
    let mut heading = rng.random_range(0.0..std::f64::consts::PI);
    let mut p = nalgebra::Vector2::zeros();
    let mut path = vec![p];
    for _ in 0..steps {
        heading += rng.random_range(-0.45..0.45);
        p += nalgebra::Vector2::new(heading.cos(), heading.sin()) * (length / steps as f64);
        path.push(p);
    }
    // Centre it on the spot.
    let mid = (path[0] + path[steps]) * 0.5;
    path.iter().map(|q| q - mid).collect()
}

fn segment_distance(p: &nalgebra::Vector2<f64>, a: &nalgebra::Vector2<f64>, b: &nalgebra::Vector2<f64>) -> f64 {
    let ab = b - a;
    let t = ((p - a).dot(&ab) / ab.norm_squared().max(1e-18)).clamp(0.0, 1.0);
    (p - (a + ab * t)).norm()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edits_read_and_print_the_same() {
        for text in ["remove:box2", "move:box2,0.002,0,0", "add:desk,0.03", "stain:wall,0.03", "crack:wall,0.08"] {
            let edit: SceneEdit = text.parse().expect(text);
            assert_eq!(edit.to_string(), text);
        }
    }

    #[test]
    fn bad_edits_say_what_is_wrong() {
        for (text, says) in [
            ("box2", "KIND:TARGET"),
            ("remove:", "names no object"),
            ("remove:box2,0.1", "no numbers"),
            ("move:box2,0,0,0", "not all zero"),
            ("move:box2,0.1", "three numbers"),
            ("add:desk", "one positive number"),
            ("stain:wall,-0.1", "one positive number"),
            ("crack:wall,9", "at most"),
            ("paint:wall,0.1", "one of remove"),
            ("stain:wall,NaN", "finite"),
        ] {
            let e = text.parse::<SceneEdit>().expect_err(text).to_string();
            assert!(e.contains(says) && e.contains(text), "{text}: {e}");
        }
    }
}
