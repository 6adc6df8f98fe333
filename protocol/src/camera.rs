//! Camera model and images as they travel: pinhole intrinsics with OpenCV distortion,
//! RGB8 and u16 depth images as raw row-major byte strings.

use serde::{Deserialize, Serialize};

use crate::ValidationError;

/// Largest accepted image side in pixels (8K); anything bigger is a corrupt or hostile header.
pub const MAX_IMAGE_SIDE: u32 = 8192;

/// Where a principal point may lie, as a fraction of the image's width (for `cx`) and height
/// (`cy`): the middle half. Real cameras put it within a few percent of the centre.
pub const PRINCIPAL_POINT_SPAN: std::ops::RangeInclusive<f64> = 0.25..=0.75;

/// Pinhole intrinsics in pixels for an image of `width` x `height`.
///
/// `distortion` holds OpenCV's coefficients `k1 k2 p1 p2 [k3 [k4 k5 k6]]`: 0, 4, 5 or 8 values;
/// empty means an ideal pinhole.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// OpenCV distortion coefficients (see the type docs).
    #[serde(default)]
    pub distortion: Vec<f64>,
}

impl Intrinsics {
    /// Check the content (sizes, lengths, finite values).
    pub fn validate(&self) -> Result<(), ValidationError> {
        validate_size(self.width, self.height)?;
        for (name, v) in [("fx", self.fx), ("fy", self.fy)] {
            if !v.is_finite() || v <= 0.0 {
                return Err(ValidationError::BadIntrinsics { field: name, value: v });
            }
        }
        for (name, v) in [("cx", self.cx), ("cy", self.cy)] {
            if !v.is_finite() {
                return Err(ValidationError::BadIntrinsics { field: name, value: v });
            }
        }
        // A principal point outside the middle half of the image is intrinsics of another image
        // size (640x480 ones on a 320x240 image, say): every pose from it would be wrong.
        let (w, h) = (f64::from(self.width), f64::from(self.height));
        if !(PRINCIPAL_POINT_SPAN.contains(&(self.cx / w)) && PRINCIPAL_POINT_SPAN.contains(&(self.cy / h))) {
            return Err(ValidationError::PrincipalPointOutside {
                cx: self.cx,
                cy: self.cy,
                width: self.width,
                height: self.height,
            });
        }
        if !matches!(self.distortion.len(), 0 | 4 | 5 | 8) {
            return Err(ValidationError::BadDistortion { len: self.distortion.len() });
        }
        if let Some(&v) = self.distortion.iter().find(|v| !v.is_finite()) {
            return Err(ValidationError::BadIntrinsics { field: "distortion", value: v });
        }
        Ok(())
    }

    /// Whether any distortion coefficient is non-zero.
    pub fn has_distortion(&self) -> bool {
        self.distortion.iter().any(|&d| d != 0.0)
    }
}

/// Zero or over [`MAX_IMAGE_SIDE`] on either side is refused.
pub fn validate_size(width: u32, height: u32) -> Result<(), ValidationError> {
    if width == 0 || height == 0 || width > MAX_IMAGE_SIDE || height > MAX_IMAGE_SIDE {
        return Err(ValidationError::BadSize { width, height });
    }
    Ok(())
}

/// An 8-bit RGB image, row-major, no padding: `data.len() == width * height * 3`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RgbImage {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// The pixels, row-major, no padding.
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

impl RgbImage {
    /// Bytes per pixel.
    pub const CHANNELS: usize = 3;

    /// Check the content (sizes, lengths, finite values).
    pub fn validate(&self) -> Result<(), ValidationError> {
        validate_size(self.width, self.height)?;
        check_len("rgb", self.width, self.height, Self::CHANNELS, self.data.len())
    }

    /// The pixel at (x, y); panics outside the image.
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        let i = (y as usize * self.width as usize + x as usize) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }
}

/// A depth image: u16 little-endian per pixel, row-major, `scale` units per metre
/// (metres = value / scale; 5000 for TUM, 1000 for millimetres); 0 means no reading.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DepthImage {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Depth units per metre.
    pub scale: f64,
    /// The pixels, row-major, no padding.
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}

impl DepthImage {
    /// A depth image from raw values, row-major.
    pub fn from_values(width: u32, height: u32, scale: f64, values: &[u16]) -> Self {
        let mut data = Vec::with_capacity(values.len() * 2);
        for v in values {
            data.extend_from_slice(&v.to_le_bytes());
        }
        DepthImage { width, height, scale, data }
    }

    /// Raw value at a pixel (0 = no reading).
    pub fn raw(&self, x: u32, y: u32) -> u16 {
        let i = (y as usize * self.width as usize + x as usize) * 2;
        u16::from_le_bytes([self.data[i], self.data[i + 1]])
    }

    /// Depth in metres at a pixel, `None` where there is no reading.
    pub fn metres(&self, x: u32, y: u32) -> Option<f64> {
        match self.raw(x, y) {
            0 => None,
            v => Some(v as f64 / self.scale),
        }
    }

    /// Every raw value, row-major.
    pub fn values(&self) -> Vec<u16> {
        self.data.chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]])).collect()
    }

    /// Check the content (sizes, lengths, finite values).
    pub fn validate(&self) -> Result<(), ValidationError> {
        validate_size(self.width, self.height)?;
        if !self.scale.is_finite() || self.scale <= 0.0 {
            return Err(ValidationError::BadDepthScale { scale: self.scale });
        }
        check_len("depth", self.width, self.height, 2, self.data.len())
    }
}

fn check_len(
    field: &'static str,
    width: u32,
    height: u32,
    bytes_per_pixel: usize,
    actual: usize,
) -> Result<(), ValidationError> {
    let expected = width as usize * height as usize * bytes_per_pixel;
    if actual != expected {
        return Err(ValidationError::BadImageLength { field, expected, actual });
    }
    Ok(())
}
