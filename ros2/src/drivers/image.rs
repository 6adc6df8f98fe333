//! ROS 2 images and camera models to acr's and back: colour in `rgb8`, `bgr8`, `rgba8`,
//! `bgra8` or `mono8` to RGB8; depth in `16UC1` (millimetres) or `32FC1` (metres) to u16 with a
//! depth scale; `CameraInfo` to [`Intrinsics`] with `plumb_bob` or `rational_polynomial`
//! distortion (OpenCV's `k1 k2 p1 p2 k3 [k4 k5 k6]`, the same order).

use acr_protocol::{DepthImage, Intrinsics, RgbImage};
use thiserror::Error;

use crate::wire::msg::{CameraInfo, Header, Image};

/// Depth units per metre of a `16UC1` image (millimetres, as RealSense and Orbbec drivers send).
pub const MM_PER_M: f64 = 1000.0;
/// Depth units per metre acr stores `32FC1` depth in: 0.2 mm steps up to 13.1 m.
pub const FLOAT_DEPTH_SCALE: f64 = 5000.0;

/// A ROS image or camera model acr cannot use (the ROS side's messages; the estimator's
/// `ImageError` is about image files).
#[derive(Debug, Error, PartialEq)]
pub enum RosImageError {
    /// A pixel encoding acr does not read.
    #[error("{topic}: encoding {encoding:?} is not one of {supported}")]
    Encoding {
        /// The topic.
        topic: String,
        /// The image's encoding.
        encoding: String,
        /// Those acr reads.
        supported: &'static str,
    },
    /// Fewer bytes than the size and step need, or a step shorter than a row.
    #[error("{topic}: {width}x{height} with step {step} needs {needed} bytes, the image has {len}")]
    Length {
        /// The topic.
        topic: String,
        /// Columns.
        width: u32,
        /// Rows.
        height: u32,
        /// Bytes per row.
        step: u32,
        /// Bytes needed.
        needed: usize,
        /// Bytes there.
        len: usize,
    },
    /// A size acr's images refuse.
    #[error("{topic}: size {width}x{height} is refused: {detail}")]
    Size {
        /// The topic.
        topic: String,
        /// Columns.
        width: u32,
        /// Rows.
        height: u32,
        /// Why.
        detail: String,
    },
    /// Distortion coefficients of a model acr does not know.
    #[error("camera_info {topic}: distortion model {model:?} with {len} coefficients is not plumb_bob (5) or rational_polynomial (8)")]
    Distortion {
        /// The camera_info topic.
        topic: String,
        /// The model.
        model: String,
        /// How many coefficients.
        len: usize,
    },
    /// A camera model acr cannot use (binning, a region of interest, bad intrinsics).
    #[error("camera_info {topic}: {detail}")]
    CameraModel {
        /// The camera_info topic.
        topic: String,
        /// Why.
        detail: String,
    },
}

/// Colour encodings acr reads.
pub const COLOUR_ENCODINGS: &str = "rgb8, bgr8, rgba8, bgra8, mono8";
/// Depth encodings acr reads.
pub const DEPTH_ENCODINGS: &str = "16UC1 (mm), 32FC1 (m)";

/// Rows of `bytes_per_pixel * width` bytes out of an image whose rows are `step` bytes apart.
fn rows<'a>(
    img: &'a Image,
    topic: &str,
    bytes_per_pixel: usize,
) -> Result<impl Iterator<Item = &'a [u8]>, RosImageError> {
    acr_protocol::camera::validate_size(img.width, img.height).map_err(|e| RosImageError::Size {
        topic: topic.to_string(),
        width: img.width,
        height: img.height,
        detail: e.to_string(),
    })?;
    let row = img.width as usize * bytes_per_pixel;
    let step = img.step as usize;
    let needed = if img.height == 0 { 0 } else { step * (img.height as usize - 1) + row };
    if step < row || img.data.len() < needed {
        return Err(RosImageError::Length {
            topic: topic.to_string(),
            width: img.width,
            height: img.height,
            step: img.step,
            needed: needed.max(row * img.height as usize),
            len: img.data.len(),
        });
    }
    Ok(img.data.chunks(step.max(1)).take(img.height as usize).map(move |r| &r[..row]))
}

/// A colour image as RGB8.
pub fn to_rgb(img: &Image, topic: &str) -> Result<RgbImage, RosImageError> {
    let (bpp, order): (usize, [usize; 3]) = match img.encoding.as_str() {
        "rgb8" => (3, [0, 1, 2]),
        "bgr8" => (3, [2, 1, 0]),
        "rgba8" => (4, [0, 1, 2]),
        "bgra8" => (4, [2, 1, 0]),
        "mono8" => (1, [0, 0, 0]),
        other => {
            return Err(RosImageError::Encoding {
                topic: topic.to_string(),
                encoding: other.to_string(),
                supported: COLOUR_ENCODINGS,
            })
        }
    };
    let mut data = Vec::with_capacity(img.width as usize * img.height as usize * 3);
    for row in rows(img, topic, bpp)? {
        if order == [0, 1, 2] && bpp == 3 {
            data.extend_from_slice(row);
        } else {
            for px in row.chunks_exact(bpp) {
                data.extend_from_slice(&[px[order[0]], px[order[1]], px[order[2]]]);
            }
        }
    }
    Ok(RgbImage { width: img.width, height: img.height, data })
}

/// A depth image as u16 with its scale; invalid readings (0, NaN, infinite, negative, beyond the
/// u16 range) become 0, "no reading".
pub fn to_depth(img: &Image, topic: &str) -> Result<DepthImage, RosImageError> {
    let big = img.is_bigendian != 0;
    let mut values = Vec::with_capacity(img.width as usize * img.height as usize);
    let scale = match img.encoding.as_str() {
        "16UC1" | "mono16" => {
            for row in rows(img, topic, 2)? {
                values.extend(row.chunks_exact(2).map(|b| {
                    if big {
                        u16::from_be_bytes([b[0], b[1]])
                    } else {
                        u16::from_le_bytes([b[0], b[1]])
                    }
                }));
            }
            MM_PER_M
        }
        "32FC1" => {
            for row in rows(img, topic, 4)? {
                values.extend(row.chunks_exact(4).map(|b| {
                    let raw = [b[0], b[1], b[2], b[3]];
                    let m = if big { f32::from_be_bytes(raw) } else { f32::from_le_bytes(raw) };
                    let units = f64::from(m) * FLOAT_DEPTH_SCALE;
                    if units.is_finite() && units >= 0.5 && units <= f64::from(u16::MAX) {
                        units.round() as u16
                    } else {
                        0
                    }
                }));
            }
            FLOAT_DEPTH_SCALE
        }
        other => {
            return Err(RosImageError::Encoding {
                topic: topic.to_string(),
                encoding: other.to_string(),
                supported: DEPTH_ENCODINGS,
            })
        }
    };
    Ok(DepthImage::from_values(img.width, img.height, scale, &values))
}

/// The intrinsics of a camera_info: `k` for the pinhole, `d` for the distortion. Binning and a
/// region of interest are refused (acr needs the full, unbinned image the model describes).
pub fn to_intrinsics(info: &CameraInfo, topic: &str) -> Result<Intrinsics, RosImageError> {
    let model_err = |detail: String| RosImageError::CameraModel { topic: topic.to_string(), detail };
    if info.binning_x > 1 || info.binning_y > 1 {
        return Err(model_err(format!("binning {}x{} is not supported", info.binning_x, info.binning_y)));
    }
    let roi = &info.roi;
    let full = roi.width == 0 || (roi.width == info.width && roi.height == info.height);
    if !full || roi.x_offset != 0 || roi.y_offset != 0 {
        return Err(model_err(format!(
            "a region of interest ({}x{} at {},{}) is not supported",
            roi.width, roi.height, roi.x_offset, roi.y_offset
        )));
    }
    let distortion = match (info.distortion_model.as_str(), info.d.len()) {
        (_, 0) => Vec::new(),
        ("plumb_bob", 5) | ("rational_polynomial", 8) => info.d.clone(),
        (model, len) => {
            return Err(RosImageError::Distortion { topic: topic.to_string(), model: model.to_string(), len })
        }
    };
    let k = info.k;
    let intrinsics =
        Intrinsics { fx: k[0], fy: k[4], cx: k[2], cy: k[5], width: info.width, height: info.height, distortion };
    intrinsics.validate().map_err(|e| model_err(e.to_string()))?;
    Ok(intrinsics)
}

/// An acr RGB image as `rgb8`.
pub fn from_rgb(img: &RgbImage, header: Header) -> Image {
    Image {
        header,
        height: img.height,
        width: img.width,
        encoding: "rgb8".into(),
        is_bigendian: 0,
        step: img.width * 3,
        data: img.data.clone(),
    }
}

/// An acr depth image as `16UC1` (values as they are: millimetres only at scale 1000).
pub fn from_depth(img: &DepthImage, header: Header) -> Image {
    Image {
        header,
        height: img.height,
        width: img.width,
        encoding: "16UC1".into(),
        is_bigendian: 0,
        step: img.width * 2,
        data: img.data.clone(),
    }
}

/// The camera_info of acr intrinsics (`plumb_bob` or `rational_polynomial` by length; 4
/// coefficients are written as plumb_bob with k3 = 0).
pub fn from_intrinsics(k: &Intrinsics, header: Header) -> CameraInfo {
    let (model, d) = match k.distortion.len() {
        8 => ("rational_polynomial", k.distortion.clone()),
        4 => ("plumb_bob", [k.distortion.as_slice(), &[0.0]].concat()),
        5 => ("plumb_bob", k.distortion.clone()),
        _ => ("plumb_bob", vec![0.0; 5]),
    };
    CameraInfo {
        header,
        height: k.height,
        width: k.width,
        distortion_model: model.into(),
        d,
        k: [k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        ..CameraInfo::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(encoding: &str, width: u32, height: u32, step: u32, data: Vec<u8>) -> Image {
        Image { encoding: encoding.into(), width, height, step, data, ..Image::default() }
    }

    #[test]
    fn colour_encodings_become_rgb_and_row_padding_is_dropped() {
        let bgr = image("bgr8", 2, 1, 8, vec![1, 2, 3, 4, 5, 6, 99, 99]);
        assert_eq!(to_rgb(&bgr, "c").unwrap().data, vec![3, 2, 1, 6, 5, 4]);
        let rgba = image("rgba8", 1, 2, 4, vec![1, 2, 3, 255, 4, 5, 6, 255]);
        assert_eq!(to_rgb(&rgba, "c").unwrap().data, vec![1, 2, 3, 4, 5, 6]);
        let mono = image("mono8", 2, 1, 2, vec![7, 9]);
        assert_eq!(to_rgb(&mono, "c").unwrap().data, vec![7, 7, 7, 9, 9, 9]);
        let rgb = image("rgb8", 1, 2, 4, vec![1, 2, 3, 0, 4, 5, 6, 0]);
        assert_eq!(to_rgb(&rgb, "c").unwrap().data, vec![1, 2, 3, 4, 5, 6]);
        let err = to_rgb(&image("yuv422", 1, 1, 2, vec![0, 0]), "/cam").unwrap_err();
        assert!(err.to_string().contains("/cam") && err.to_string().contains("yuv422"), "{err}");
        let short = to_rgb(&image("rgb8", 2, 2, 6, vec![0; 11]), "/cam").unwrap_err();
        assert!(matches!(short, RosImageError::Length { needed: 12, len: 11, .. }), "{short:?}");
    }

    #[test]
    fn depth_in_millimetres_and_metres() {
        let mm = image("16UC1", 2, 1, 4, vec![0xe8, 0x03, 0, 0]);
        let d = to_depth(&mm, "d").unwrap();
        assert_eq!((d.scale, d.metres(0, 0), d.metres(1, 0)), (1000.0, Some(1.0), None));
        let big = Image { is_bigendian: 1, ..image("16UC1", 1, 1, 2, vec![0x03, 0xe8]) };
        assert_eq!(to_depth(&big, "d").unwrap().raw(0, 0), 1000);
        let metres: Vec<u8> = [1.25f32, f32::NAN, -1.0, 20.0].iter().flat_map(|v| v.to_le_bytes()).collect();
        let f = to_depth(&image("32FC1", 4, 1, 16, metres), "d").unwrap();
        assert_eq!(f.scale, FLOAT_DEPTH_SCALE);
        assert_eq!(f.values(), vec![6250, 0, 0, 0], "NaN, negative and beyond 13.1 m are no reading");
    }

    #[test]
    fn camera_models() {
        let mut info = from_intrinsics(
            &Intrinsics {
                fx: 500.0,
                fy: 501.0,
                cx: 320.0,
                cy: 240.0,
                width: 640,
                height: 480,
                distortion: vec![0.1, 0.01, 0.001, 0.002, 0.0001],
            },
            Header::default(),
        );
        let k = to_intrinsics(&info, "i").unwrap();
        assert_eq!((k.fx, k.fy, k.cx, k.cy, k.distortion.len()), (500.0, 501.0, 320.0, 240.0, 5));
        info.distortion_model = "rational_polynomial".into();
        info.d = vec![0.1; 8];
        assert_eq!(to_intrinsics(&info, "i").unwrap().distortion, vec![0.1; 8]);
        info.distortion_model = "equidistant".into();
        info.d = vec![0.1; 4];
        assert!(matches!(to_intrinsics(&info, "i"), Err(RosImageError::Distortion { len: 4, .. })));
        info.d.clear();
        assert!(to_intrinsics(&info, "i").unwrap().distortion.is_empty(), "no coefficients: no distortion");
        info.binning_x = 2;
        assert!(matches!(to_intrinsics(&info, "i"), Err(RosImageError::CameraModel { .. })));
        info.binning_x = 0;
        info.k[0] = 0.0;
        assert!(matches!(to_intrinsics(&info, "i"), Err(RosImageError::CameraModel { .. })), "fx = 0 is refused");
    }
}
