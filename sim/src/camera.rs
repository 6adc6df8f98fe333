//! Pinhole camera helpers in the OpenCV convention (x right, y down, z forward; pixel centres at
//! integer coordinates, so `u = fx * x / z + cx` and pixel (0, 0) is centred on u = v = 0).

use acr_protocol::Intrinsics;
use nalgebra::Point3;

/// Horizontal field of view of [`default_intrinsics`], degrees (a typical RGB-D camera).
pub const DEFAULT_HFOV_DEG: f64 = 60.0;

/// Square pixels, horizontal field of view [`DEFAULT_HFOV_DEG`], principal point at the image centre
/// (`(width - 1) / 2`, `(height - 1) / 2` with integer pixel centres), no distortion.
pub fn default_intrinsics(width: u32, height: u32) -> Intrinsics {
    let f = 0.5 * width as f64 / (0.5 * DEFAULT_HFOV_DEG.to_radians()).tan();
    Intrinsics {
        fx: f,
        fy: f,
        cx: 0.5 * (width as f64 - 1.0),
        cy: 0.5 * (height as f64 - 1.0),
        width,
        height,
        distortion: Vec::new(),
    }
}

/// The camera-frame point at depth `z` (metres along the optical axis) seen at pixel `(u, v)`.
pub fn back_project(k: &Intrinsics, u: f64, v: f64, z: f64) -> Point3<f64> {
    Point3::new((u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z)
}

/// Pixel coordinates of a camera-frame point, `None` behind or on the camera plane.
pub fn project(k: &Intrinsics, p: &Point3<f64>) -> Option<(f64, f64)> {
    (p.z > 0.0).then(|| (k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy))
}

/// Fixed-point iterations that invert the distortion model in [`undistort`]: OpenCV's count
/// for `undistortPoints`, which converges to well under 0.01 px for the lenses of RGB-D cameras.
const UNDISTORT_ITERATIONS: usize = 20;

/// Normalised image coordinates `(x, y)` = `(X/Z, Y/Z)` to where OpenCV's model with
/// `distortion` = `k1 k2 p1 p2 [k3 [k4 k5 k6]]` (0, 4, 5 or 8 values) moves them.
pub fn distort(distortion: &[f64], x: f64, y: f64) -> (f64, f64) {
    let k = |i: usize| distortion.get(i).copied().unwrap_or(0.0);
    let (k1, k2, p1, p2, k3, k4, k5, k6) = (k(0), k(1), k(2), k(3), k(4), k(5), k(6), k(7));
    let r2 = x * x + y * y;
    let radial = (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1.0 + r2 * (k4 + r2 * (k5 + r2 * k6)));
    let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
    let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
    (xd, yd)
}

/// The normalised coordinates `(X/Z, Y/Z)` of the ray seen at pixel `(u, v)` of a camera with
/// `k`'s distortion: the inverse of [`distort`] by fixed-point iteration on the residual.
pub fn undistort(k: &Intrinsics, u: f64, v: f64) -> (f64, f64) {
    let (xd, yd) = ((u - k.cx) / k.fx, (v - k.cy) / k.fy);
    if !k.has_distortion() {
        return (xd, yd);
    }
    let (mut x, mut y) = (xd, yd);
    for _ in 0..UNDISTORT_ITERATIONS {
        let (dx, dy) = distort(&k.distortion, x, y);
        x += xd - dx;
        y += yd - dy;
    }
    (x, y)
}

/// `k` for an image of `width` x `height` covering the same field of view (pixel centres at
/// integers, so the principal point scales about the image's corner at -1/2).
pub fn scaled_intrinsics(k: &Intrinsics, width: u32, height: u32) -> Intrinsics {
    let (sx, sy) = (width as f64 / k.width as f64, height as f64 / k.height as f64);
    Intrinsics {
        fx: k.fx * sx,
        fy: k.fy * sy,
        cx: (k.cx + 0.5) * sx - 0.5,
        cy: (k.cy + 0.5) * sy - 0.5,
        width,
        height,
        distortion: k.distortion.clone(),
    }
}
