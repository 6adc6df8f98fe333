//! The ROS 2 messages acr reads and writes, with their CDR layout (field order of the Jazzy
//! `.msg` files; constants are never on the wire) and their type identity: the ROS name, the DDS
//! name that goes into Zenoh keys, and the RIHS01 type hash (Jazzy and later; computed from the
//! definitions, pinned here and checked against rosbags in tests/ros2_cdr.rs).

mod diagnostic;
mod geometry;
mod sensor;

pub use diagnostic::{DiagnosticArray, DiagnosticStatus, KeyValue};
pub use geometry::{Pose, PoseStamped, Quaternion, TFMessage, Transform, TransformStamped, Vector3};
pub use sensor::{CameraInfo, CompressedImage, Image, RegionOfInterest};

use crate::wire::cdr::{CdrError, Reader, Writer};

/// A ROS 2 message type acr can put on or take off the wire.
pub trait RosMessage: Sized {
    /// The ROS type name, `sensor_msgs/msg/Image` (MCAP schemas, `ros2 topic` output).
    const TYPE: &'static str;
    /// The DDS type name rmw_zenoh puts into keys and tokens, `sensor_msgs::msg::dds_::Image_`.
    const DDS_TYPE: &'static str;
    /// `RIHS01_` and the SHA-256 of the type description, as `rosidl` computes it.
    const TYPE_HASH: &'static str;

    /// Write the fields (the header is the writer's).
    fn write(&self, w: &mut Writer) -> Result<(), CdrError>;
    /// Read the fields (the header is the reader's).
    fn read(r: &mut Reader<'_>) -> Result<Self, CdrError>;
    /// A rough payload size, so a writer allocates once.
    fn size_hint(&self) -> usize {
        64
    }

    /// The CDR payload, encapsulation header included: what goes into a Zenoh put and a bag.
    fn encode(&self) -> Result<Vec<u8>, CdrError> {
        let mut w = Writer::with_capacity(self.size_hint());
        self.write(&mut w)?;
        Ok(w.finish())
    }

    /// The message of a CDR payload (little or big endian).
    fn decode(payload: &[u8]) -> Result<Self, CdrError> {
        Self::read(&mut Reader::new(payload)?)
    }
}

/// One declaration of a struct with a CDR layout: the struct itself and its
/// [`Field`](crate::wire::cdr::Field) impl, which writes and reads the fields in the order listed,
/// so a field cannot be added to one direction only. `as "name"` gives the name errors use
/// (default: the field's).
macro_rules! cdr_struct {
    (
        $(#[$meta:meta])*
        pub struct $name:ident {
            $(
                $(#[$fmeta:meta])*
                pub $field:ident: $ty:ty $(as $wire:literal)?
            ),* $(,)?
        }
    ) => {
        $(#[$meta])*
        pub struct $name {
            $($(#[$fmeta])* pub $field: $ty,)*
        }

        impl $crate::wire::cdr::Field for $name {
            const MIN_BYTES: usize = $crate::wire::cdr::sum(&[$(<$ty as $crate::wire::cdr::Field>::MIN_BYTES),*]);

            fn put(
                &self,
                w: &mut $crate::wire::cdr::Writer,
                _field: &'static str,
            ) -> Result<(), $crate::wire::cdr::CdrError> {
                let $name { $($field),* } = self;
                $($crate::wire::cdr::Field::put($field, w, $crate::wire::msg::cdr_struct!(@name $field $($wire)?))?;)*
                Ok(())
            }

            fn get(
                r: &mut $crate::wire::cdr::Reader<'_>,
                _field: &'static str,
            ) -> Result<Self, $crate::wire::cdr::CdrError> {
                Ok($name {
                    $($field: <$ty as $crate::wire::cdr::Field>::get(
                        r,
                        $crate::wire::msg::cdr_struct!(@name $field $($wire)?),
                    )?,)*
                })
            }
        }
    };
    (@name $field:ident) => {
        stringify!($field)
    };
    (@name $field:ident $wire:literal) => {
        $wire
    };
}
pub(crate) use cdr_struct;

/// A [`cdr_struct!`] as a [`RosMessage`]: its ROS package and name, its type hash, and a
/// payload size hint.
macro_rules! impl_message {
    ($t:ty, $pkg:literal, $name:literal, $hash:literal, |$m:ident| $hint:expr) => {
        impl $crate::wire::msg::RosMessage for $t {
            const TYPE: &'static str = concat!($pkg, "/msg/", $name);
            const DDS_TYPE: &'static str = concat!($pkg, "::msg::dds_::", $name, "_");
            const TYPE_HASH: &'static str = $hash;
            fn write(&self, w: &mut $crate::wire::cdr::Writer) -> Result<(), $crate::wire::cdr::CdrError> {
                $crate::wire::cdr::Field::put(self, w, $name)
            }
            fn read(r: &mut $crate::wire::cdr::Reader<'_>) -> Result<Self, $crate::wire::cdr::CdrError> {
                <Self as $crate::wire::cdr::Field>::get(r, $name)
            }
            fn size_hint(&self) -> usize {
                let $m = self;
                $hint
            }
        }
    };
}
pub(crate) use impl_message;

cdr_struct! {
    /// `builtin_interfaces/Time`: seconds and nanoseconds since the Unix epoch (ROS time; a
    /// simulated clock's time if the ROS side runs one).
    #[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord)]
    pub struct Time {
        /// Whole seconds.
        pub sec: i32 as "stamp.sec",
        /// Nanoseconds within the second.
        pub nanosec: u32 as "stamp.nanosec",
    }
}

impl Time {
    /// From nanoseconds since the epoch (saturating at the end of i32 seconds, year 2038).
    pub fn from_ns(ns: u64) -> Self {
        let sec = i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX);
        Time { sec, nanosec: (ns % 1_000_000_000) as u32 }
    }

    /// Nanoseconds since the epoch; times before it are 0.
    pub fn as_ns(&self) -> u64 {
        u64::try_from(self.sec).map_or(0, |s| s * 1_000_000_000 + u64::from(self.nanosec))
    }
}

cdr_struct! {
    /// `std_msgs/Header`: when the data was taken and the TF frame it is expressed in.
    #[derive(Clone, Debug, Default, PartialEq)]
    pub struct Header {
        /// When the data was taken.
        pub stamp: Time,
        /// The TF frame the data is expressed in.
        pub frame_id: String as "header.frame_id",
    }
}

impl_message!(
    Header,
    "std_msgs",
    "Header",
    "RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01",
    |m| m.payload_hint()
);

impl Header {
    /// A header stamped `stamp_ns` (ns since the epoch) in frame `frame_id`.
    pub fn new(stamp_ns: u64, frame_id: impl Into<String>) -> Self {
        Header { stamp: Time::from_ns(stamp_ns), frame_id: frame_id.into() }
    }

    /// The payload size of the header alone (messages add theirs).
    pub(crate) fn payload_hint(&self) -> usize {
        16 + self.frame_id.len()
    }
}

cdr_struct! {
    /// `std_msgs/String`.
    #[derive(Clone, Debug, Default, PartialEq)]
    pub struct StringMsg {
        /// The text.
        pub data: String,
    }
}

impl_message!(
    StringMsg,
    "std_msgs",
    "String",
    "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    |m| 8 + m.data.len()
);

#[cfg(test)]
mod tests {
    use super::*;

    /// The DDS names follow rmw_zenoh's `<pkg>::msg::dds_::<Type>_` from the ROS names.
    #[test]
    fn dds_names_derive_from_ros_names() {
        fn check<M: RosMessage>() {
            let (pkg, name) = M::TYPE.split_once("/msg/").unwrap();
            assert_eq!(M::DDS_TYPE, format!("{pkg}::msg::dds_::{name}_"));
            assert!(M::TYPE_HASH.starts_with("RIHS01_") && M::TYPE_HASH.len() == 7 + 64, "{}", M::TYPE_HASH);
        }
        check::<Header>();
        check::<StringMsg>();
        check::<Image>();
        check::<CameraInfo>();
        check::<CompressedImage>();
        check::<PoseStamped>();
        check::<TransformStamped>();
        check::<TFMessage>();
        check::<DiagnosticArray>();
        check::<DiagnosticStatus>();
    }

    /// Golden bytes of the research note (docs/ros2.md), decoded and re-encoded.
    #[test]
    fn header_golden_bytes() {
        let h = Header { stamp: Time { sec: 1_700_000_000, nanosec: 123_456_789 }, frame_id: "cam".into() };
        let bytes = h.encode().unwrap();
        let golden = [0, 1, 0, 0, 0x00, 0xf1, 0x53, 0x65, 0x15, 0xcd, 0x5b, 0x07, 4, 0, 0, 0, b'c', b'a', b'm', 0];
        assert_eq!(bytes, golden);
        assert_eq!(Header::decode(&golden).unwrap(), h);
        assert_eq!(Time::from_ns(h.stamp.as_ns()), h.stamp);
    }
}
