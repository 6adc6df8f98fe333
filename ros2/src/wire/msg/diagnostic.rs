//! `diagnostic_msgs`: how acr says what its controller is doing, readably in `ros2 topic echo`
//! and in `rqt_robot_monitor`.

use super::{cdr_struct, impl_message, Header};

cdr_struct! {
    /// `diagnostic_msgs/KeyValue`.
    #[derive(Clone, Debug, Default, PartialEq)]
    pub struct KeyValue {
        /// What the value is.
        pub key: String as "values.key",
        /// The value, as text.
        pub value: String as "values.value",
    }
}

cdr_struct! {
    /// `diagnostic_msgs/DiagnosticStatus`: `level` is [`DiagnosticStatus::OK`], `WARN`, `ERROR`
    /// or `STALE`.
    #[derive(Clone, Debug, Default, PartialEq)]
    pub struct DiagnosticStatus {
        /// How well it goes: one of the constants.
        pub level: u8,
        /// What is reported on (`acr/<rig>`).
        pub name: String,
        /// A one-line summary.
        pub message: String,
        /// The hardware it is about.
        pub hardware_id: String,
        /// Details, read as key/value pairs.
        pub values: Vec<KeyValue>,
    }
}

impl_message!(
    DiagnosticStatus,
    "diagnostic_msgs",
    "DiagnosticStatus",
    "RIHS01_b0e3e692ea2d54a8af2f4ef1930e81556a2db55216b771f8a7d2724ed47bf0e4",
    |m| m.payload_hint()
);

impl DiagnosticStatus {
    /// All is well.
    pub const OK: u8 = 0;
    /// Something needs attention.
    pub const WARN: u8 = 1;
    /// It failed.
    pub const ERROR: u8 = 2;
    /// Nothing has been heard for too long.
    pub const STALE: u8 = 3;

    fn payload_hint(&self) -> usize {
        32 + self.name.len()
            + self.message.len()
            + self.hardware_id.len()
            + self.values.iter().map(|kv| 16 + kv.key.len() + kv.value.len()).sum::<usize>()
    }
}

cdr_struct! {
    /// `diagnostic_msgs/DiagnosticArray`: what `/diagnostics` carries.
    #[derive(Clone, Debug, Default, PartialEq)]
    pub struct DiagnosticArray {
        /// When.
        pub header: Header,
        /// One status per thing reported on.
        pub status: Vec<DiagnosticStatus>,
    }
}

impl_message!(
    DiagnosticArray,
    "diagnostic_msgs",
    "DiagnosticArray",
    "RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e",
    |m| m.header.payload_hint() + 8 + m.status.iter().map(DiagnosticStatus::payload_hint).sum::<usize>()
);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::msg::RosMessage;

    /// A key/value is two strings of at least 5 bytes; a status its level, three strings and a
    /// count (its level may sit just before an aligned count: no pad is certain).
    #[test]
    fn minimum_sizes_add_up_from_the_fields() {
        use crate::wire::cdr::Field;
        assert_eq!(<KeyValue as Field>::MIN_BYTES, 10);
        assert_eq!(<DiagnosticStatus as Field>::MIN_BYTES, 1 + 3 * 5 + 4);
    }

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
