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
