//! `sensor_msgs`: raw and compressed images and the camera model.

use super::{impl_message, ros_type, Header};
use crate::cdr::{CdrError, Reader, Writer};

/// `sensor_msgs/Image`: `height` rows of `step` bytes each, pixels as `encoding` says
/// (`rgb8`, `bgr8`, `rgba8`, `bgra8`, `mono8`, `16UC1`, `32FC1`, ...). `is_bigendian` is about
/// the pixel data only.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Image {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: u8,
    pub step: u32,
    pub data: Vec<u8>,
}

ros_type!(Image, "sensor_msgs", "Image", "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47");
impl_message!(Image);

impl Image {
    fn write_fields(&self, w: &mut Writer) -> Result<(), CdrError> {
        self.header.write_fields(w)?;
        w.u32(self.height);
        w.u32(self.width);
        w.string("encoding", &self.encoding)?;
        w.u8(self.is_bigendian);
        w.u32(self.step);
        w.bytes("data", &self.data)
    }

    fn read_fields(r: &mut Reader<'_>) -> Result<Self, CdrError> {
        Ok(Image {
            header: Header::read_fields(r)?,
            height: r.u32("height")?,
            width: r.u32("width")?,
            encoding: r.string("encoding")?,
            is_bigendian: r.u8("is_bigendian")?,
            step: r.u32("step")?,
            data: r.bytes("data")?.to_vec(),
        })
    }

    fn payload_hint(&self) -> usize {
        64 + self.header.frame_id.len() + self.encoding.len() + self.data.len()
    }
}

/// `sensor_msgs/CompressedImage`: `format` is `png`, `jpeg`, or as image_transport writes it,
/// `rgb8; png compressed bgr8`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CompressedImage {
    pub header: Header,
    pub format: String,
    pub data: Vec<u8>,
}

ros_type!(
    CompressedImage,
    "sensor_msgs",
    "CompressedImage",
    "RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a"
);
impl_message!(CompressedImage);

impl CompressedImage {
    fn write_fields(&self, w: &mut Writer) -> Result<(), CdrError> {
        self.header.write_fields(w)?;
        w.string("format", &self.format)?;
        w.bytes("data", &self.data)
    }

    fn read_fields(r: &mut Reader<'_>) -> Result<Self, CdrError> {
        Ok(CompressedImage {
            header: Header::read_fields(r)?,
            format: r.string("format")?,
            data: r.bytes("data")?.to_vec(),
        })
    }

    fn payload_hint(&self) -> usize {
        32 + self.header.frame_id.len() + self.format.len() + self.data.len()
    }
}

/// `sensor_msgs/RegionOfInterest`: all zero means the full image.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RegionOfInterest {
    pub x_offset: u32,
    pub y_offset: u32,
    pub height: u32,
    pub width: u32,
    pub do_rectify: bool,
}

/// `sensor_msgs/CameraInfo`: `k` is the 3x3 camera matrix row-major, `d` the distortion
/// coefficients of `distortion_model` (`plumb_bob`: k1 k2 t1 t2 k3; `rational_polynomial`: k1 k2
/// t1 t2 k3 k4 k5 k6), `r` the rectification and `p` the 3x4 projection, row-major.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CameraInfo {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub distortion_model: String,
    pub d: Vec<f64>,
    pub k: [f64; 9],
    pub r: [f64; 9],
    pub p: [f64; 12],
    pub binning_x: u32,
    pub binning_y: u32,
    pub roi: RegionOfInterest,
}

ros_type!(
    CameraInfo,
    "sensor_msgs",
    "CameraInfo",
    "RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275"
);
impl_message!(CameraInfo);

impl CameraInfo {
    fn write_fields(&self, w: &mut Writer) -> Result<(), CdrError> {
        self.header.write_fields(w)?;
        w.u32(self.height);
        w.u32(self.width);
        w.string("distortion_model", &self.distortion_model)?;
        w.f64_seq("d", &self.d)?;
        for v in self.k.iter().chain(&self.r).chain(&self.p) {
            w.f64(*v);
        }
        w.u32(self.binning_x);
        w.u32(self.binning_y);
        let roi = &self.roi;
        w.u32(roi.x_offset);
        w.u32(roi.y_offset);
        w.u32(roi.height);
        w.u32(roi.width);
        w.bool(roi.do_rectify);
        Ok(())
    }

    fn read_fields(r: &mut Reader<'_>) -> Result<Self, CdrError> {
        Ok(CameraInfo {
            header: Header::read_fields(r)?,
            height: r.u32("height")?,
            width: r.u32("width")?,
            distortion_model: r.string("distortion_model")?,
            d: r.f64_seq("d")?,
            k: r.f64_array("k")?,
            r: r.f64_array("r")?,
            p: r.f64_array("p")?,
            binning_x: r.u32("binning_x")?,
            binning_y: r.u32("binning_y")?,
            roi: RegionOfInterest {
                x_offset: r.u32("roi.x_offset")?,
                y_offset: r.u32("roi.y_offset")?,
                height: r.u32("roi.height")?,
                width: r.u32("roi.width")?,
                do_rectify: r.bool("roi.do_rectify")?,
            },
        })
    }

    fn payload_hint(&self) -> usize {
        400
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{RosMessage, Time};

    /// The 50-byte mono8 image of the research note: `is_bigendian` at body offset 34, one pad
    /// byte, `step` at 36, the data count at 40, the pixels at 44.
    #[test]
    fn image_golden_bytes() {
        let img = Image {
            header: Header { stamp: Time { sec: 1_700_000_000, nanosec: 123_456_789 }, frame_id: "cam".into() },
            height: 1,
            width: 2,
            encoding: "mono8".into(),
            is_bigendian: 0,
            step: 2,
            data: vec![0xaa, 0xbb],
        };
        let bytes = img.encode().unwrap();
        assert_eq!(bytes.len(), 50);
        assert_eq!(&bytes[4 + 34..], &[0, 0, 2, 0, 0, 0, 2, 0, 0, 0, 0xaa, 0xbb]);
        assert_eq!(Image::decode(&bytes).unwrap(), img);
    }

    #[test]
    fn camera_info_layout() {
        let info = CameraInfo {
            header: Header { stamp: Time { sec: 1_700_000_000, nanosec: 123_456_789 }, frame_id: "cam".into() },
            height: 480,
            width: 640,
            distortion_model: "plumb_bob".into(),
            d: vec![0.1, 0.2, 0.0, 0.0, 0.0],
            ..CameraInfo::default()
        };
        let bytes = info.encode().unwrap();
        assert_eq!(bytes.len(), 357, "353 body bytes as the note lays them out");
        assert_eq!(&bytes[4 + 40..4 + 48], &[5, 0, 0, 0, 0, 0, 0, 0], "d's count, then 4 pad bytes");
        assert_eq!(CameraInfo::decode(&bytes).unwrap(), info);
        let mut bad = bytes.clone();
        bad[4 + 352] = 2;
        assert_eq!(CameraInfo::decode(&bad), Err(CdrError::BadBool { field: "roi.do_rectify", value: 2 }));
        assert!(matches!(CameraInfo::decode(&bytes[..200]), Err(CdrError::Truncated { .. })));
    }
}
