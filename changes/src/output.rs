//! The files a change detection leaves: `mask.png` (8-bit, 255 where changed), `changes.png`
//! (the reference with the changed regions tinted, outlined and numbered, largest first: the
//! picture to look at first) and `changes.json` (regions, alignment, illumination fit, rule).

use std::path::{Path, PathBuf};

use acr_protocol::RgbImage;
use opencv::core::{Mat, Point, Scalar, Vector};
use opencv::prelude::*;

use crate::detect::Changes;
use crate::pixels::rgb_mat;
use crate::ChangeError;

/// Tint of changed pixels in changes.png: this much of the colour below is replaced by red.
const TINT: f32 = 0.45;

/// Writes the three files into `dir` (created if needed); returns their paths.
pub fn write(dir: &Path, reference: &RgbImage, changes: &Changes) -> Result<Vec<PathBuf>, ChangeError> {
    let io = |e: std::io::Error, p: &Path| ChangeError::Output { path: p.to_path_buf(), detail: e.to_string() };
    std::fs::create_dir_all(dir).map_err(|e| io(e, dir))?;
    let (w, h) = (changes.width as i32, changes.height as i32);
    let mask: Vec<u8> = changes.mask.iter().map(|&m| if m { 255 } else { 0 }).collect();
    let mask = Mat::new_rows_cols_with_data(h, w, &mask)?.try_clone()?;
    let mask_path = dir.join("mask.png");
    png(&mask_path, &mask)?;

    let mut tinted = reference.clone();
    for (px, _) in tinted.data.chunks_exact_mut(3).zip(&changes.mask).filter(|(_, m)| **m) {
        for (c, red) in px.iter_mut().zip([255.0f32, 30.0, 30.0]) {
            *c = (*c as f32 * (1.0 - TINT) + red * TINT).round() as u8;
        }
    }
    let mut picture = Mat::default();
    opencv::imgproc::cvt_color(&rgb_mat(&tinted)?, &mut picture, opencv::imgproc::COLOR_RGB2BGR, 0)?;
    let mut contours = Vector::<Vector<Point>>::new();
    opencv::imgproc::find_contours(
        &mask,
        &mut contours,
        opencv::imgproc::RETR_EXTERNAL,
        opencv::imgproc::CHAIN_APPROX_SIMPLE,
        Point::new(0, 0),
    )?;
    let red = Scalar::new(0.0, 0.0, 255.0, 0.0);
    opencv::imgproc::draw_contours(
        &mut picture,
        &contours,
        -1,
        red,
        2,
        opencv::imgproc::LINE_8,
        &opencv::core::no_array(),
        i32::MAX,
        Point::new(0, 0),
    )?;
    for (i, r) in changes.regions.iter().enumerate() {
        let at = Point::new(r.bbox[0] as i32, (r.bbox[1] as i32 - 4).max(12));
        let (font, scale) = (opencv::imgproc::FONT_HERSHEY_SIMPLEX, 0.45);
        let label = (i + 1).to_string();
        let black = Scalar::all(0.0);
        opencv::imgproc::put_text(&mut picture, &label, at, font, scale, black, 3, opencv::imgproc::LINE_AA, false)?;
        let yellow = Scalar::new(0.0, 255.0, 255.0, 0.0);
        opencv::imgproc::put_text(&mut picture, &label, at, font, scale, yellow, 1, opencv::imgproc::LINE_AA, false)?;
    }
    let picture_path = dir.join("changes.png");
    png(&picture_path, &picture)?;

    let json_path = dir.join("changes.json");
    let text = serde_json::to_string_pretty(changes)
        .map_err(|e| ChangeError::Output { path: json_path.clone(), detail: e.to_string() })?;
    std::fs::write(&json_path, text).map_err(|e| io(e, &json_path))?;
    Ok(vec![picture_path, mask_path, json_path])
}

fn png(path: &Path, mat: &Mat) -> Result<(), ChangeError> {
    let output = |detail: &str| ChangeError::Output { path: path.to_path_buf(), detail: detail.into() };
    let name = path.to_str().ok_or_else(|| output("the path is not UTF-8"))?;
    if !opencv::imgcodecs::imwrite(name, mat, &Vector::new())? {
        return Err(output("could not be written"));
    }
    Ok(())
}
