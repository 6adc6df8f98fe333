//! CDR as rmw_zenoh writes it (Fast-CDR's plain `DDS_CDR`, XCDR1): a 4-byte encapsulation
//! header (`00 01 00 00`, little endian), then the fields in declaration order, each primitive
//! aligned to its own size counted from the first byte after the header; strings are a `u32`
//! length that counts a trailing NUL, sequences a `u32` count, fixed arrays no count.
//!
//! Hand-written rather than a serde crate: the handful of message types acr speaks need five
//! primitives, and a codec of our own gives typed errors naming the field and offset, borrows
//! pixel buffers instead of copying them on decode, refuses counts larger than the payload before
//! allocating, and reads big-endian payloads too. Of the crates, `cdr` (0.2.4) has been unchanged
//! since 2021 with string errors, and `cdr-encoding` brings thiserror 1, log, pastey, serde_repr
//! and static_assertions and leaves the header to the caller. Bytes are checked against rosbags
//! (an independent implementation) in tests/rosbags.rs.

use thiserror::Error;

/// Encapsulation header of little-endian plain CDR, as rmw_zenoh writes it.
pub const HEADER_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// Encapsulation header of big-endian plain CDR (read, never written).
pub const HEADER_BE: [u8; 4] = [0x00, 0x00, 0x00, 0x00];

/// A payload that is not the CDR of the expected message.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum CdrError {
    #[error("CDR payload of {len} bytes has no 4-byte encapsulation header")]
    NoHeader { len: usize },
    #[error("CDR encapsulation {kind:#06x} is not plain CDR (only 0x0000 big and 0x0001 little endian are)")]
    Encapsulation { kind: u16 },
    #[error("{field}: needs {needed} bytes at offset {offset}, the payload ends at {len}")]
    Truncated { field: &'static str, offset: usize, needed: usize, len: usize },
    #[error("{field}: string is not NUL-terminated UTF-8")]
    BadString { field: &'static str },
    #[error("{field}: bool byte {value:#04x} is neither 0 nor 1")]
    BadBool { field: &'static str, value: u8 },
    #[error("{field}: sequence of {count} elements cannot fit in the {left} bytes left")]
    Count { field: &'static str, count: u32, left: usize },
    #[error("{field}: {length} elements exceed the u32 count of CDR")]
    TooLong { field: &'static str, length: usize },
}

/// Writes one message: the header, then fields in order with their alignment.
pub struct Writer {
    buf: Vec<u8>,
}

impl Default for Writer {
    fn default() -> Self {
        Self::new()
    }
}

impl Writer {
    pub fn new() -> Self {
        Self::with_capacity(64)
    }

    /// A writer whose buffer holds `capacity` body bytes without growing (images).
    pub fn with_capacity(capacity: usize) -> Self {
        let mut buf = Vec::with_capacity(capacity + HEADER_LE.len());
        buf.extend_from_slice(&HEADER_LE);
        Writer { buf }
    }

    /// The payload, header included.
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }

    fn align(&mut self, n: usize) {
        let offset = self.buf.len() - HEADER_LE.len();
        let pad = (n - offset % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }

    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    pub fn bool(&mut self, v: bool) {
        self.buf.push(u8::from(v));
    }

    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// A count or length; messages acr writes never reach 4 GiB, so this only fails on a bug.
    fn count(&mut self, field: &'static str, n: usize) -> Result<(), CdrError> {
        let n = u32::try_from(n).map_err(|_| CdrError::TooLong { field, length: n })?;
        self.u32(n);
        Ok(())
    }

    pub fn string(&mut self, field: &'static str, s: &str) -> Result<(), CdrError> {
        self.count(field, s.len() + 1)?;
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
        Ok(())
    }

    /// `uint8[]`: count, then the bytes.
    pub fn bytes(&mut self, field: &'static str, b: &[u8]) -> Result<(), CdrError> {
        self.count(field, b.len())?;
        self.buf.extend_from_slice(b);
        Ok(())
    }

    /// `float64[]`: count, then the values.
    pub fn f64_seq(&mut self, field: &'static str, v: &[f64]) -> Result<(), CdrError> {
        self.count(field, v.len())?;
        for &x in v {
            self.f64(x);
        }
        Ok(())
    }

    /// A sequence of nested messages: the count, then each element written by `each`.
    pub fn seq<T>(
        &mut self,
        field: &'static str,
        items: &[T],
        mut each: impl FnMut(&mut Writer, &T) -> Result<(), CdrError>,
    ) -> Result<(), CdrError> {
        self.count(field, items.len())?;
        items.iter().try_for_each(|item| each(self, item))
    }
}

/// Reads one message from a payload, header first. Extra bytes after the last field are
/// tolerated, as other CDR readers do (writers may pad).
pub struct Reader<'a> {
    body: &'a [u8],
    pos: usize,
    little: bool,
}

impl<'a> Reader<'a> {
    pub fn new(payload: &'a [u8]) -> Result<Self, CdrError> {
        let Some((header, body)) = payload.split_first_chunk::<4>() else {
            return Err(CdrError::NoHeader { len: payload.len() });
        };
        let kind = u16::from_be_bytes([header[0], header[1]]);
        let little = match kind {
            0x0001 => true,
            0x0000 => false,
            _ => return Err(CdrError::Encapsulation { kind }),
        };
        Ok(Reader { body, pos: 0, little })
    }

    fn take(&mut self, field: &'static str, n: usize) -> Result<&'a [u8], CdrError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.body.len()).ok_or(CdrError::Truncated {
            field,
            offset: self.pos,
            needed: n,
            len: self.body.len(),
        })?;
        let out = &self.body[self.pos..end];
        self.pos = end;
        Ok(out)
    }

    fn align(&mut self, field: &'static str, n: usize) -> Result<(), CdrError> {
        let pad = (n - self.pos % n) % n;
        self.take(field, pad).map(|_| ())
    }

    fn array<const N: usize>(&mut self, field: &'static str) -> Result<[u8; N], CdrError> {
        self.align(field, N)?;
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(field, N)?);
        if !self.little {
            a.reverse();
        }
        Ok(a)
    }

    pub fn u8(&mut self, field: &'static str) -> Result<u8, CdrError> {
        Ok(self.take(field, 1)?[0])
    }

    pub fn bool(&mut self, field: &'static str) -> Result<bool, CdrError> {
        match self.u8(field)? {
            0 => Ok(false),
            1 => Ok(true),
            value => Err(CdrError::BadBool { field, value }),
        }
    }

    pub fn u32(&mut self, field: &'static str) -> Result<u32, CdrError> {
        self.array::<4>(field).map(u32::from_le_bytes)
    }

    pub fn i32(&mut self, field: &'static str) -> Result<i32, CdrError> {
        self.array::<4>(field).map(i32::from_le_bytes)
    }

    pub fn f64(&mut self, field: &'static str) -> Result<f64, CdrError> {
        self.array::<8>(field).map(f64::from_le_bytes)
    }

    /// A count of elements of at least `min_size` bytes each, checked against what is left.
    fn count(&mut self, field: &'static str, min_size: usize) -> Result<usize, CdrError> {
        let count = self.u32(field)?;
        let left = self.body.len() - self.pos;
        if (count as usize).saturating_mul(min_size) > left {
            return Err(CdrError::Count { field, count, left });
        }
        Ok(count as usize)
    }

    pub fn string(&mut self, field: &'static str) -> Result<String, CdrError> {
        let n = self.count(field, 1)?;
        let raw = self.take(field, n)?;
        match raw.split_last() {
            Some((0, text)) => std::str::from_utf8(text).map(str::to_owned).map_err(|_| CdrError::BadString { field }),
            _ => Err(CdrError::BadString { field }),
        }
    }

    /// `uint8[]`, borrowed from the payload.
    pub fn bytes(&mut self, field: &'static str) -> Result<&'a [u8], CdrError> {
        let n = self.count(field, 1)?;
        self.take(field, n)
    }

    pub fn f64_seq(&mut self, field: &'static str) -> Result<Vec<f64>, CdrError> {
        let n = self.count(field, 8)?;
        (0..n).map(|_| self.f64(field)).collect()
    }

    pub fn f64_array<const N: usize>(&mut self, field: &'static str) -> Result<[f64; N], CdrError> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64(field)?;
        }
        Ok(out)
    }

    /// A sequence of nested messages of at least `min_size` bytes each, read by `each`.
    pub fn seq<T>(
        &mut self,
        field: &'static str,
        min_size: usize,
        mut each: impl FnMut(&mut Reader<'a>) -> Result<T, CdrError>,
    ) -> Result<Vec<T>, CdrError> {
        let n = self.count(field, min_size)?;
        (0..n).map(|_| each(self)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alignment_counts_from_after_the_header() {
        let mut w = Writer::new();
        w.u8(7);
        w.f64(1.0);
        let bytes = w.finish();
        assert_eq!(&bytes[..5], &[0, 1, 0, 0, 7]);
        assert_eq!(&bytes[5..12], &[0; 7], "seven pad bytes put the f64 at body offset 8");
        assert_eq!(bytes.len(), 4 + 16);
    }

    #[test]
    fn a_big_endian_payload_reads_the_same_values() {
        let be = [0, 0, 0, 0, 0, 0, 0, 5, 0, 0, 0, 0, 0x3f, 0xf0, 0, 0, 0, 0, 0, 0];
        let mut r = Reader::new(&be).unwrap();
        assert_eq!(r.u32("n").unwrap(), 5);
        assert_eq!(r.f64("x").unwrap(), 1.0);
    }

    #[test]
    fn counts_beyond_the_payload_are_refused_before_allocating() {
        let mut w = Writer::new();
        w.u32(u32::MAX);
        let bytes = w.finish();
        let err = Reader::new(&bytes).unwrap().f64_seq("d").unwrap_err();
        assert_eq!(err, CdrError::Count { field: "d", count: u32::MAX, left: 0 });
        assert_eq!(Reader::new(&[0, 1]).err(), Some(CdrError::NoHeader { len: 2 }));
        assert_eq!(Reader::new(&[0, 7, 0, 0]).err(), Some(CdrError::Encapsulation { kind: 7 }));
    }

    #[test]
    fn strings_carry_their_nul_and_refuse_without_it() {
        let mut w = Writer::new();
        w.string("s", "cam").unwrap();
        let bytes = w.finish();
        assert_eq!(&bytes[4..], &[4, 0, 0, 0, b'c', b'a', b'm', 0]);
        assert_eq!(Reader::new(&bytes).unwrap().string("s").unwrap(), "cam");
        let no_nul = [0, 1, 0, 0, 3, 0, 0, 0, b'c', b'a', b'm'];
        assert_eq!(Reader::new(&no_nul).unwrap().string("s"), Err(CdrError::BadString { field: "s" }));
    }
}
