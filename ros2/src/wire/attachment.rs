//! The attachment rmw_zenoh puts on every sample, query and reply (rmw_zenoh 0.2.4+ for Jazzy,
//! 0.1.2+ for Humble; `attachment_helpers.cpp`): a zenoh-ext serialization of (sequence number
//! `i64`, source timestamp `i64` ns since the epoch, GID `[u8; 16]` as a sequence), 33 bytes:
//!
//! | offset | bytes | field |
//! | --- | --- | --- |
//! | 0 | 8 | sequence number, little endian, per publisher from 1 |
//! | 8 | 8 | source timestamp, ns since the Unix epoch, little endian |
//! | 16 | 1 | `0x10`: LEB128 length 16 of the GID |
//! | 17 | 16 | the publisher's GID ([`crate::wire::keys::gid`]) |
//!
//! An rmw_zenoh subscriber drops a sample without it.

use thiserror::Error;

/// Length of the attachment.
pub const LEN: usize = 33;
/// The LEB128 length byte of the 16-byte GID.
const GID_LEN_BYTE: u8 = 16;

/// One sample's attachment.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Attachment {
    /// The publisher's count of samples, from 1.
    pub sequence_number: i64,
    /// When the sample was published, ns since the Unix epoch.
    pub source_timestamp_ns: i64,
    /// The publisher's GID.
    pub gid: [u8; 16],
}

/// An attachment acr cannot read (an older rmw_zenoh's, or none of rmw_zenoh's).
#[derive(Debug, Error, PartialEq, Eq)]
#[error("attachment of {len} bytes is not rmw_zenoh's 33-byte (seq, timestamp, gid)")]
pub struct AttachmentError {
    /// The attachment's length.
    pub len: usize,
}

impl Attachment {
    /// The 33 bytes.
    pub fn encode(&self) -> [u8; LEN] {
        let mut out = [0u8; LEN];
        out[..8].copy_from_slice(&self.sequence_number.to_le_bytes());
        out[8..16].copy_from_slice(&self.source_timestamp_ns.to_le_bytes());
        out[16] = GID_LEN_BYTE;
        out[17..].copy_from_slice(&self.gid);
        out
    }

    /// The attachment of a sample (exactly 33 bytes, a 16-byte GID).
    pub fn decode(bytes: &[u8]) -> Result<Self, AttachmentError> {
        let err = AttachmentError { len: bytes.len() };
        let bytes: &[u8; LEN] = bytes.try_into().map_err(|_| err)?;
        if bytes[16] != GID_LEN_BYTE {
            return Err(AttachmentError { len: bytes.len() });
        }
        let (mut seq, mut ts, mut gid) = ([0u8; 8], [0u8; 8], [0u8; 16]);
        seq.copy_from_slice(&bytes[..8]);
        ts.copy_from_slice(&bytes[8..16]);
        gid.copy_from_slice(&bytes[17..]);
        Ok(Attachment { sequence_number: i64::from_le_bytes(seq), source_timestamp_ns: i64::from_le_bytes(ts), gid })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Captured from a Jazzy talker (rmw_zenoh_cpp 0.2.13, quoted in the research note).
    #[test]
    fn a_captured_jazzy_attachment_decodes_and_reencodes() {
        let captured: [u8; 33] = [
            0x03, 0, 0, 0, 0, 0, 0, 0, 0xdc, 0xa5, 0xf0, 0x2d, 0x39, 0xac, 0xe8, 0x18, 0x10, 0x31, 0xb1, 0xbb, 0x10,
            0xe2, 0xfd, 0xa6, 0x8e, 0x3b, 0x70, 0x18, 0xe2, 0x16, 0x54, 0x07, 0x48,
        ];
        let a = Attachment::decode(&captured).unwrap();
        assert_eq!(a.sequence_number, 3);
        assert_eq!(a.source_timestamp_ns, 0x18e8_ac39_2df0_a5dc);
        assert_eq!(a.gid[0], 0x31);
        assert_eq!(a.encode(), captured);
        assert_eq!(Attachment::decode(&captured[..32]), Err(AttachmentError { len: 32 }));
    }
}
