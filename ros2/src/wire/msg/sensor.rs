//! `sensor_msgs`: raw and compressed images and the camera model.

use super::{cdr_struct, impl_message, Header};

cdr_struct! {
    /// `sensor_msgs/Image`: `height` rows of `step` bytes each, pixels as `encoding` says
    /// (`rgb8`, `bgr8`, `rgba8`, `bgra8`, `mono8`, `16UC1`, `32FC1`, ...). `is_bigendian` is about
    /// the pixel data only.
    #[derive(Clone, Debug, Default, PartialEq)]
    pub struct Image {
        /// When the image was taken, and its optical frame.
        pub header: Header,
        /// Rows.
        pub height: u32,
        /// Columns.
        pub width: u32,
        /// The pixel format, as `sensor_msgs/image_encodings.hpp` names it.
        pub encoding: String,
        /// Whether multi-byte pixel values are big endian (1) or little endian (0).
        pub is_bigendian: u8,
        /// Bytes from the start of one row to the next (at least `width` pixels).
        pub step: u32,
        /// `height * step` bytes of pixels.
        pub data: Vec<u8>,
    }
}

impl_message!(
    Image,
    "sensor_msgs",
    "Image",
    "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47",
    |m| 64 + m.header.frame_id.len() + m.encoding.len() + m.data.len()
);

cdr_struct! {
    /// `sensor_msgs/CompressedImage`: `format` is `png`, `jpeg`, or as image_transport writes it,
    /// `rgb8; png compressed bgr8`.
    #[derive(Clone, Debug, Default, PartialEq)]
    pub struct CompressedImage {
        /// When the image was taken, and its optical frame.
        pub header: Header,
        /// The compression, and for image_transport the raw encoding.
        pub format: String,
        /// The compressed image file.
        pub data: Vec<u8>,
    }
}

impl_message!(
    CompressedImage,
    "sensor_msgs",
    "CompressedImage",
    "RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a",
    |m| 32 + m.header.frame_id.len() + m.format.len() + m.data.len()
);

cdr_struct! {
    /// `sensor_msgs/RegionOfInterest`: all zero means the full image.
    #[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
    pub struct RegionOfInterest {
        /// Leftmost column of the region.
        pub x_offset: u32 as "roi.x_offset",
        /// Top row of the region.
        pub y_offset: u32 as "roi.y_offset",
        /// Rows of the region.
        pub height: u32 as "roi.height",
        /// Columns of the region.
        pub width: u32 as "roi.width",
        /// Whether the region is to be rectified.
        pub do_rectify: bool as "roi.do_rectify",
    }
}

cdr_struct! {
    /// `sensor_msgs/CameraInfo`: `k` is the 3x3 camera matrix row-major, `d` the distortion
    /// coefficients of `distortion_model` (`plumb_bob`: k1 k2 t1 t2 k3; `rational_polynomial`: k1 k2
    /// t1 t2 k3 k4 k5 k6), `r` the rectification and `p` the 3x4 projection, row-major.
    #[derive(Clone, Debug, Default, PartialEq)]
    pub struct CameraInfo {
        /// When the model was valid, and the camera's optical frame.
        pub header: Header,
        /// Rows of the images the model is for.
        pub height: u32,
        /// Columns of the images the model is for.
        pub width: u32,
        /// `plumb_bob`, `rational_polynomial`, `equidistant`, ...
        pub distortion_model: String,
        /// The distortion coefficients of `distortion_model`.
        pub d: Vec<f64>,
        /// The camera matrix `[fx 0 cx; 0 fy cy; 0 0 1]`, row-major.
        pub k: [f64; 9],
        /// The rectification rotation, row-major (stereo; the identity otherwise).
        pub r: [f64; 9],
        /// The 3x4 projection of the rectified image, row-major.
        pub p: [f64; 12],
        /// Horizontal binning (0 and 1: none).
        pub binning_x: u32,
        /// Vertical binning (0 and 1: none).
        pub binning_y: u32,
        /// The region of the full image the images cover.
        pub roi: RegionOfInterest,
    }
}

impl_message!(
    CameraInfo,
    "sensor_msgs",
    "CameraInfo",
    "RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275",
    |_m| 400
);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::cdr::CdrError;
    use crate::wire::msg::{RosMessage, Time};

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
