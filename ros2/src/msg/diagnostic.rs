//! `diagnostic_msgs`: how acr says what its controller is doing, readably in `ros2 topic echo`
//! and in `rqt_robot_monitor`.

use super::{impl_message, ros_type, Header};
use crate::cdr::{CdrError, Reader, Writer};

/// `diagnostic_msgs/KeyValue`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct KeyValue {
    pub key: String,
    pub value: String,
}

/// `diagnostic_msgs/DiagnosticStatus`: `level` is [`DiagnosticStatus::OK`], `WARN`, `ERROR`
/// or `STALE`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DiagnosticStatus {
    pub level: u8,
    pub name: String,
    pub message: String,
    pub hardware_id: String,
    pub values: Vec<KeyValue>,
}

ros_type!(
    DiagnosticStatus,
    "diagnostic_msgs",
    "DiagnosticStatus",
    "RIHS01_b0e3e692ea2d54a8af2f4ef1930e81556a2db55216b771f8a7d2724ed47bf0e4"
);
impl_message!(DiagnosticStatus);

/// The smallest CDR a DiagnosticStatus can take: the level and four empty strings.
const MIN_STATUS_BYTES: usize = 1 + 3 + 3 * 5 + 4;

impl DiagnosticStatus {
    pub const OK: u8 = 0;
    pub const WARN: u8 = 1;
    pub const ERROR: u8 = 2;
    pub const STALE: u8 = 3;

    fn write_fields(&self, w: &mut Writer) -> Result<(), CdrError> {
        w.u8(self.level);
        w.string("name", &self.name)?;
        w.string("message", &self.message)?;
        w.string("hardware_id", &self.hardware_id)?;
        w.seq("values", &self.values, |w, kv| {
            w.string("values.key", &kv.key)?;
            w.string("values.value", &kv.value)
        })
    }

    fn read_fields(r: &mut Reader<'_>) -> Result<Self, CdrError> {
        Ok(DiagnosticStatus {
            level: r.u8("level")?,
            name: r.string("name")?,
            message: r.string("message")?,
            hardware_id: r.string("hardware_id")?,
            values: r.seq("values", 10, |r| {
                Ok(KeyValue { key: r.string("values.key")?, value: r.string("values.value")? })
            })?,
        })
    }

    fn payload_hint(&self) -> usize {
        32 + self.name.len()
            + self.message.len()
            + self.hardware_id.len()
            + self.values.iter().map(|kv| 16 + kv.key.len() + kv.value.len()).sum::<usize>()
    }
}

/// `diagnostic_msgs/DiagnosticArray`: what `/diagnostics` carries.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DiagnosticArray {
    pub header: Header,
    pub status: Vec<DiagnosticStatus>,
}

ros_type!(
    DiagnosticArray,
    "diagnostic_msgs",
    "DiagnosticArray",
    "RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e"
);
impl_message!(DiagnosticArray);

impl DiagnosticArray {
    fn write_fields(&self, w: &mut Writer) -> Result<(), CdrError> {
        self.header.write_fields(w)?;
        w.seq("status", &self.status, |w, s| s.write_fields(w))
    }

    fn read_fields(r: &mut Reader<'_>) -> Result<Self, CdrError> {
        Ok(DiagnosticArray {
            header: Header::read_fields(r)?,
            status: r.seq("status", MIN_STATUS_BYTES, DiagnosticStatus::read_fields)?,
        })
    }

    fn payload_hint(&self) -> usize {
        self.header.payload_hint() + 8 + self.status.iter().map(DiagnosticStatus::payload_hint).sum::<usize>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::RosMessage;

    /// The 54-byte example of the research note: the level, three pad bytes, then the strings.
    #[test]
    fn status_golden_bytes() {
        let s = DiagnosticStatus {
            level: DiagnosticStatus::WARN,
            name: "ctrl".into(),
            message: "ok".into(),
            hardware_id: String::new(),
            values: vec![KeyValue { key: "k".into(), value: "v".into() }],
        };
        let golden: [u8; 54] = [
            0, 1, 0, 0, 1, 0, 0, 0, 5, 0, 0, 0, b'c', b't', b'r', b'l', 0, 0, 0, 0, 3, 0, 0, 0, b'o', b'k', 0, 0, 1, 0,
            0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0, b'k', 0, 0, 0, 2, 0, 0, 0, b'v', 0,
        ];
        assert_eq!(s.encode().unwrap(), golden);
        assert_eq!(DiagnosticStatus::decode(&golden).unwrap(), s);
    }
}
