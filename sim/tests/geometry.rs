//! Rendered depth against the scene's geometry: depth on each pixel-centre ray matches an analytic
//! ray cast, and points carried from one view into another by depth land where the other view
//! sees them.

use acr_protocol::Intrinsics;
use acr_sim::{back_project, default_intrinsics, project, quantise_depth, Renderer, Scene};
use nalgebra::{Isometry3, Point3, Vector3};

const SCALE: f64 = 5000.0;
const GRID_STEP: usize = 12;
/// Neighbours within this fraction of a pixel's depth: the pixel is on a smooth surface.
const SMOOTH: f64 = 0.01;

struct View {
    k: Intrinsics,
    world_from_camera: Isometry3<f64>,
    /// Quantised like the rig's depth images.
    depth: Vec<f64>,
}

impl View {
    fn render(scene: &Scene, world_from_camera: Isometry3<f64>) -> View {
        let k = default_intrinsics(640, 480);
        let frame = Renderer::new().render(scene, &k, &world_from_camera, 2).expect("render");
        let depth = frame.depth.iter().map(|&z| quantise_depth(z as f64, SCALE) as f64 / SCALE).collect();
        View { k, world_from_camera, depth }
    }

    fn at(&self, u: usize, v: usize) -> f64 {
        self.depth[v * self.k.width as usize + u]
    }

    /// Depth at pixel (u, v) if it and its 3x3 neighbourhood lie on one smooth surface.
    fn smooth(&self, u: usize, v: usize) -> Option<f64> {
        let (w, h) = (self.k.width as usize, self.k.height as usize);
        if u == 0 || v == 0 || u + 1 >= w || v + 1 >= h {
            return None;
        }
        let z = self.at(u, v);
        let ok = (v - 1..=v + 1).all(|y| (u - 1..=u + 1).all(|x| (self.at(x, y) - z).abs() <= SMOOTH * z));
        (z > 0.0 && ok).then_some(z)
    }

    /// Bilinear interpolation of 1/z (exact on a plane) at a sub-pixel position on a smooth patch.
    fn interpolate(&self, u: f64, v: f64) -> Option<f64> {
        let (u0, v0) = (u.floor() as usize, v.floor() as usize);
        let (fu, fv) = (u - u0 as f64, v - v0 as f64);
        for (x, y) in [(u0, v0), (u0 + 1, v0), (u0, v0 + 1), (u0 + 1, v0 + 1)] {
            self.smooth(x, y)?;
        }
        let iz = |x, y| 1.0 / self.at(x, y);
        let top = iz(u0, v0) * (1.0 - fu) + iz(u0 + 1, v0) * fu;
        let bottom = iz(u0, v0 + 1) * (1.0 - fu) + iz(u0 + 1, v0 + 1) * fu;
        Some(1.0 / (top * (1.0 - fv) + bottom * fv))
    }

    /// Analytic depth on the ray of pixel (u, v).
    fn ray_cast(&self, scene: &Scene, u: f64, v: f64) -> Option<f64> {
        let dir_cam = back_project(&self.k, u, v, 1.0).coords;
        let origin = Point3::from(self.world_from_camera.translation.vector);
        scene.ray_cast(&origin, &(self.world_from_camera.rotation * dir_cam))
    }
}

/// Whether the analytic surface is one plane across pixel (u, v): 1/z, affine on a plane, at the
/// centre is the mean of its values at opposite corners. Edges of thin objects (1.5 mm paper)
/// pass the depth-smoothness test but not this one.
fn planar_pixel(view: &View, scene: &Scene, u: f64, v: f64) -> bool {
    const RELATIVE: f64 = 1e-6;
    let iz = |du: f64, dv: f64| view.ray_cast(scene, u + du, v + dv).map(|z| 1.0 / z);
    let (Some(c), Some(a), Some(b), Some(d), Some(e)) =
        (iz(0.0, 0.0), iz(-0.5, -0.5), iz(0.5, 0.5), iz(0.5, -0.5), iz(-0.5, 0.5))
    else {
        return false;
    };
    (0.5 * (a + b) - c).abs() < RELATIVE * c && (0.5 * (d + e) - c).abs() < RELATIVE * c
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Depth is z along the optical axis of the surface hit by each pixel centre's ray. Bound: half a
/// quantisation step (0.1 mm at 5000 units/m) plus f32 storage (1e-7 relative, under 1 um here).
#[test]
fn depth_matches_ray_cast_geometry() {
    const BOUND: f64 = 0.5 / SCALE + 1e-6;
    for name in ["desk", "wall"] {
        let scene = Scene::builtin(name, 3).expect("scene");
        let view = View::render(&scene, scene.default_world_from_camera());
        let mut checked = 0;
        for v in (GRID_STEP / 2..480).step_by(GRID_STEP) {
            for u in (GRID_STEP / 2..640).step_by(GRID_STEP) {
                let Some(z) = view.smooth(u, v) else { continue };
                if !planar_pixel(&view, &scene, u as f64, v as f64) {
                    continue;
                }
                let truth = view.ray_cast(&scene, u as f64, v as f64).expect("enclosed scene: every ray hits");
                assert!((z - truth).abs() <= BOUND, "{name} ({u}, {v}): depth {z} vs ray cast {truth}");
                checked += 1;
            }
        }
        assert!(checked > 1500, "{name}: only {checked} smooth grid pixels");
    }
}

/// Pixel -> 3D by A's depth -> B -> B's depth at the projected position -> back into A. A correct
/// renderer returns within a few hundredths of a pixel (quantisation moves a point by under 0.01 px
/// at these baselines, and 1/z interpolates exactly on planes); 0.5 px is the bound at which a
/// half-pixel convention error (pixel centres at 0.5, an off-centre supersampling grid) would show.
/// Each A point is also checked against where B sees the analytic surface point.
#[test]
fn views_agree_through_depth_within_half_a_pixel() {
    const MAX_PX: f64 = 0.5;
    const MEDIAN_PX: f64 = 0.05;
    let scene = Scene::builtin("desk", 5).expect("scene");
    let world_from_a = scene.default_world_from_camera();
    let a_from_b = Isometry3::new(Vector3::new(0.06, -0.04, 0.03), Vector3::new(0.03, -0.05, 0.02));
    let a = View::render(&scene, world_from_a);
    let b = View::render(&scene, world_from_a * a_from_b);
    let b_from_a = a_from_b.inverse();
    let mut round_trip = Vec::new();
    let mut against_truth = Vec::new();
    for v in (GRID_STEP / 2..480).step_by(GRID_STEP) {
        for u in (GRID_STEP / 2..640).step_by(GRID_STEP) {
            let Some(z) = a.smooth(u, v) else { continue };
            let p_b = b_from_a * back_project(&a.k, u as f64, v as f64, z);
            let Some((ub, vb)) = project(&b.k, &p_b) else { continue };
            if !(1.0..638.0).contains(&ub) || !(1.0..478.0).contains(&vb) {
                continue;
            }
            // Visible from B? The ray towards the point must not stop short of it.
            let hit = b.ray_cast(&scene, ub, vb).expect("enclosed scene");
            if hit < p_b.z * (1.0 - 1e-3) {
                continue;
            }
            let Some(zb) = b.interpolate(ub, vb) else { continue };
            let q_a = a_from_b * back_project(&b.k, ub, vb, zb);
            let (ua, va) = project(&a.k, &q_a).expect("in front of A");
            round_trip.push((ua - u as f64).hypot(va - v as f64));
            let truth_b =
                b_from_a * back_project(&a.k, u as f64, v as f64, a.ray_cast(&scene, u as f64, v as f64).expect("hit"));
            let (tu, tv) = project(&b.k, &truth_b).expect("in front of B");
            against_truth.push((tu - ub).hypot(tv - vb));
        }
    }
    assert!(round_trip.len() > 1000, "only {} points checked", round_trip.len());
    for (what, errors) in [("round trip", round_trip), ("against ray cast", against_truth)] {
        let max = errors.iter().copied().fold(0.0, f64::max);
        let med = median(errors);
        assert!(max < MAX_PX, "{what}: max error {max} px");
        assert!(med < MEDIAN_PX, "{what}: median error {med} px");
    }
}
