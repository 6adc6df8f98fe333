//! Pass 1 of the renderer: edge-function rasterisation of screen triangles into the depth and
//! face-id buffers of a band, with a tie rule that gives every sample on a shared edge or corner
//! to exactly one face, and the clipping that keeps clipped edges crack-free.

use nalgebra::{Point3, Vector3};

/// Doubled screen area (sub-samples squared) under which a triangle covers nothing.
const MIN_AREA: f64 = 1e-12;
/// Triangles whose bounding box holds at most this many sub-samples are rasterised by testing
/// every sample of the box, cheaper than settling the exact span of each row for small ones.
const SMALL_BOX: usize = 96;

/// Sutherland–Hodgman against `plane . p + offset >= 0`. The crossing point of an edge is always
/// computed from the same endpoint, whichever face it belongs to, so neighbours agree exactly.
pub(super) fn clip(input: &[Point3<f64>], plane: &Vector3<f64>, offset: f64, out: &mut Vec<Point3<f64>>) {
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
pub(super) struct Target<'a> {
    pub width: usize,
    /// The sub-sample row of the buffers' first row.
    pub first_row: usize,
    pub inv_z: &'a mut [f32],
    pub ids: &'a mut [u32],
}

/// Screen corners are snapped to this fraction of a sub-sample. Then every edge function is
/// exact in f64 (coordinates under 2^17 with 8 fractional bits: products and sums stay under
/// 2^53), so the tie rule holds exactly where edges and corners are shared and no sample falls
/// between neighbours, even one exactly on a shared corner (capture meshes put corners on pixel
/// centres). Depth and texture come from the face planes, not from the corners.
const SNAP: f64 = 256.0;

#[inline(always)]
pub(super) fn snap(x: f64) -> f64 {
    floor(x * SNAP + 0.5) / SNAP
}

/// `x.floor()` for `|x| < 2^52` by truncating conversion, which x86-64 has as one instruction
/// (`f64::floor` is a library call without SSE4.1). NaN gives 0 and larger values saturate:
/// callers clamp the result and settle exact bounds with membership tests.
#[inline(always)]
pub(super) fn floor(x: f64) -> f64 {
    let t = x as i64 as f64;
    t - f64::from(u8::from(t > x))
}

#[inline(always)]
pub(super) fn ceil(x: f64) -> f64 {
    -floor(-x)
}

/// An edge `a x + b y + c` (non-negative inside) and whether a sample exactly on it is inside.
type Edge = (f64, f64, f64, bool);

/// [`raster_triangle`] for a triangle whose bounding box holds few samples (the cells of a
/// capture's mesh): every sample of the box is tested, with the same arithmetic as the spans of
/// larger triangles, so the two agree sample for sample.
fn raster_box(edges: &[Edge; 3], inv_z: &[f32; 3], id: u32, xs: (usize, usize), ys: (usize, usize), t: Target<'_>) {
    let [(a0, b0, c0, o0), (a1, b1, c1, o1), (a2, b2, c2, o2)] = *edges;
    for y in ys.0..=ys.1 {
        let yf = y as f64;
        let (r0, r1, r2) = (b0 * yf + c0, b1 * yf + c1, b2 * yf + c2);
        let z_row = inv_z[1] * y as f32 + inv_z[2];
        let row = (y - t.first_row) * t.width;
        let depths = &mut t.inv_z[row + xs.0..=row + xs.1];
        let ids = &mut t.ids[row + xs.0..=row + xs.1];
        // Branch-free, as the spans' loop: the three tests and the depth test become one mask.
        for (x, (depth, face)) in (xs.0..).zip(depths.iter_mut().zip(ids.iter_mut())) {
            let xf = x as f64;
            let (e0, e1, e2) = (a0 * xf + r0, a1 * xf + r1, a2 * xf + r2);
            let inside = ((e0 > 0.0) | ((e0 == 0.0) & o0))
                & ((e1 > 0.0) | ((e1 == 0.0) & o1))
                & ((e2 > 0.0) | ((e2 == 0.0) & o2));
            let iz = inv_z[0] * x as f32 + z_row;
            let old = *depth;
            let nearer = 0u32.wrapping_sub(u32::from(inside & (iz > old)));
            *depth = f32::from_bits((iz.to_bits() & nearer) | (old.to_bits() & !nearer));
            *face = (id & nearer) | (*face & !nearer);
        }
    }
}

/// Edge-function rasterisation with a tie rule: a sample exactly on an edge shared by two faces
/// belongs to exactly one of them (the edge's two orientations give opposite answers).
#[inline(never)]
pub(super) fn raster_triangle(p: [(f64, f64); 3], inv_z: &[f32; 3], id: u32, t: Target<'_>) {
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
    let min_x = ceil(p0.0.min(p1.0).min(p2.0)).max(0.0);
    let max_x = floor(p0.0.max(p1.0).max(p2.0)).min(t.width as f64 - 1.0);
    let min_y = ceil(p0.1.min(p1.1).min(p2.1)).max(0.0);
    // Rows of this band only (bands cover whole image rows, so nothing is lost at the bottom).
    let rows = t.ids.len() / t.width;
    let max_y = floor(p0.1.max(p1.1).max(p2.1)).min((t.first_row + rows) as f64 - 1.0);
    let min_y = min_y.max(t.first_row as f64);
    if min_x > max_x || min_y > max_y {
        return;
    }
    let (y0, y1) = (min_y as usize, max_y as usize);
    if (max_x - min_x + 1.0) * (max_y - min_y + 1.0) <= SMALL_BOX as f64 {
        return raster_box(&edges, inv_z, id, (min_x as usize, max_x as usize), (y0, y1), t);
    }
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
                let mut x = ceil(-r / a).clamp(min_x - 1.0, max_x + 1.0);
                while x > min_x && passes(x - 1.0) {
                    x -= 1.0;
                }
                while x <= max_x && !passes(x) {
                    x += 1.0;
                }
                lo = lo.max(x);
            } else if a < 0.0 {
                let mut x = floor(-r / a).clamp(min_x - 1.0, max_x + 1.0);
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
        let row = (y - t.first_row) * t.width;
        let (lo, hi) = (lo as usize, hi as usize);
        let depths = &mut t.inv_z[row + lo..=row + hi];
        let ids = &mut t.ids[row + lo..=row + hi];
        let base = lo as i32;
        // Branch-free, with the selects spelled as masks: the compiler then vectorises the depth
        // test (a select that may keep the old value would become a conditional store instead).
        for (k, (depth, face)) in (0..).zip(depths.iter_mut().zip(ids.iter_mut())) {
            let iz = inv_z[0] * (base + k) as f32 + z_row;
            let old = *depth;
            let nearer = 0u32.wrapping_sub(u32::from(iz > old));
            *depth = f32::from_bits((iz.to_bits() & nearer) | (old.to_bits() & !nearer));
            *face = (id & nearer) | (*face & !nearer);
        }
    }
}
