//! CDR as rmw_zenoh writes it (Fast-CDR's plain `DDS_CDR`, XCDR1): a 4-byte encapsulation
//! header (`00 01 00 00`, little endian), then the fields in declaration order, each primitive
//! aligned to its own size counted from the first byte after the header; strings are a `u32`
//! length that counts a trailing NUL, sequences a `u32` count, fixed arrays no count.
//!
//! Hand-written rather than a serde crate: the handful of message types acr speaks need five
//! primitives, and a codec of our own gives typed errors naming the field and offset, refuses
//! counts larger than the payload before allocating, and reads big-endian payloads too. Of the crates, `cdr` (0.2.4) has been unchanged
//! since 2021 with string errors, and `cdr-encoding` brings thiserror 1, log, pastey, serde_repr
//! and static_assertions and leaves the header to the caller. Bytes are checked against rosbags
//! (an independent implementation) in tests/ros2_cdr.rs.
//!
//! [`Reader::bytes`] hands out a `uint8[]` borrowed from the payload, but the messages of
//! [`msg`](super::msg) own their data: decoding an image copies its pixels once.

use thiserror::Error;

/// Encapsulation header of little-endian plain CDR, as rmw_zenoh writes it.
pub const HEADER_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// Encapsulation header of big-endian plain CDR (read, never written).
pub const HEADER_BE: [u8; 4] = [0x00, 0x00, 0x00, 0x00];

/// A payload that is not the CDR of the expected message.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum CdrError {
    /// Shorter than the encapsulation header.
    #[error("CDR payload of {len} bytes has no 4-byte encapsulation header")]
    NoHeader {
        /// The payload's length.
        len: usize,
    },
    /// Another encapsulation than plain CDR (XCDR2, parameter lists).
    #[error("CDR encapsulation {kind:#06x} is not plain CDR (only 0x0000 big and 0x0001 little endian are)")]
    Encapsulation {
        /// The encapsulation kind, big endian as on the wire.
        kind: u16,
    },
    /// The payload ends inside a field.
    #[error("{field}: needs {needed} bytes at offset {offset}, the payload ends at {len}")]
    Truncated {
        /// The field read.
        field: &'static str,
        /// Where, in body bytes (after the header).
        offset: usize,
        /// How many bytes it needs there.
        needed: usize,
        /// The body's length.
        len: usize,
    },
    /// A string without its NUL, or not UTF-8.
    #[error("{field}: string is not NUL-terminated UTF-8")]
    BadString {
        /// The field read.
        field: &'static str,
    },
    /// A bool byte other than 0 and 1.
    #[error("{field}: bool byte {value:#04x} is neither 0 nor 1")]
    BadBool {
        /// The field read.
        field: &'static str,
        /// The byte.
        value: u8,
    },
    /// A sequence count larger than the rest of the payload could hold.
    #[error("{field}: sequence of {count} elements cannot fit in the {left} bytes left")]
    Count {
        /// The field read.
        field: &'static str,
        /// The count.
        count: u32,
        /// The body bytes left after it.
        left: usize,
    },
    /// A string or sequence too long to write.
    #[error("{field}: {length} elements exceed the u32 count of CDR")]
    TooLong {
        /// The field written.
        field: &'static str,
        /// Its length.
        length: usize,
    },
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
    /// A writer with room for a small message.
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

    /// `uint8` (also `byte`, `char`).
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    /// `bool`, one byte.
    pub fn bool(&mut self, v: bool) {
        self.buf.push(u8::from(v));
    }

    /// `uint32`, 4-aligned.
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// `int32`, 4-aligned.
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }

    /// `float64`, 8-aligned.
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

    /// `string`: the length with the NUL, the bytes, the NUL.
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
    /// A reader of `payload` past its header, in the header's byte order.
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

    /// `uint8`.
    pub fn u8(&mut self, field: &'static str) -> Result<u8, CdrError> {
        Ok(self.take(field, 1)?[0])
    }

    /// `bool`: 0 or 1, other bytes refused.
    pub fn bool(&mut self, field: &'static str) -> Result<bool, CdrError> {
        match self.u8(field)? {
            0 => Ok(false),
            1 => Ok(true),
            value => Err(CdrError::BadBool { field, value }),
        }
    }

    /// `uint32`.
    pub fn u32(&mut self, field: &'static str) -> Result<u32, CdrError> {
        self.array::<4>(field).map(u32::from_le_bytes)
    }

    /// `int32`.
    pub fn i32(&mut self, field: &'static str) -> Result<i32, CdrError> {
        self.array::<4>(field).map(i32::from_le_bytes)
    }

    /// `float64`.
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

    /// `string`, NUL-terminated UTF-8.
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

    /// `float64[]`.
    pub fn f64_seq(&mut self, field: &'static str) -> Result<Vec<f64>, CdrError> {
        let n = self.count(field, 8)?;
        (0..n).map(|_| self.f64(field)).collect()
    }

    /// `float64[N]`: no count.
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

/// A value with a CDR layout, written and read by one rule so the two directions cannot
/// drift: the primitives here, and the structs [`msg`](super::msg) declares with its
/// `cdr_struct!` (one field list for both). `field` names the value in errors.
pub(crate) trait Field: Sized {
    /// The fewest bytes the value takes (sequence counts are checked against it).
    const MIN_BYTES: usize;
    /// Write the value at the writer's position.
    fn put(&self, w: &mut Writer, field: &'static str) -> Result<(), CdrError>;
    /// Read the value at the reader's position.
    fn get(r: &mut Reader<'_>, field: &'static str) -> Result<Self, CdrError>;

    /// A sequence of values: the count, then each (bytes override this with one copy).
    fn put_seq(items: &[Self], w: &mut Writer, field: &'static str) -> Result<(), CdrError> {
        w.seq(field, items, |w, item| item.put(w, field))
    }

    /// A sequence of values, its count checked against the bytes left first.
    fn get_seq(r: &mut Reader<'_>, field: &'static str) -> Result<Vec<Self>, CdrError> {
        r.seq(field, Self::MIN_BYTES, |r| Self::get(r, field))
    }
}

/// The sum of `sizes`, in a const (a struct's minimum size is its fields').
pub(crate) const fn sum(sizes: &[usize]) -> usize {
    let (mut total, mut i) = (0, 0);
    while i < sizes.len() {
        total += sizes[i];
        i += 1;
    }
    total
}

/// A primitive whose writer cannot fail and whose reader takes the field name.
macro_rules! primitive {
    ($t:ty, $size:literal, $method:ident) => {
        impl Field for $t {
            const MIN_BYTES: usize = $size;
            fn put(&self, w: &mut Writer, _field: &'static str) -> Result<(), CdrError> {
                w.$method(*self);
                Ok(())
            }
            fn get(r: &mut Reader<'_>, field: &'static str) -> Result<Self, CdrError> {
                r.$method(field)
            }
        }
    };
}

primitive!(bool, 1, bool);
primitive!(u32, 4, u32);
primitive!(i32, 4, i32);
primitive!(f64, 8, f64);

/// `uint8`, and `uint8[]` as one block of bytes.
impl Field for u8 {
    const MIN_BYTES: usize = 1;
    fn put(&self, w: &mut Writer, _field: &'static str) -> Result<(), CdrError> {
        w.u8(*self);
        Ok(())
    }
    fn get(r: &mut Reader<'_>, field: &'static str) -> Result<Self, CdrError> {
        r.u8(field)
    }
    fn put_seq(items: &[Self], w: &mut Writer, field: &'static str) -> Result<(), CdrError> {
        w.bytes(field, items)
    }
    fn get_seq(r: &mut Reader<'_>, field: &'static str) -> Result<Vec<Self>, CdrError> {
        r.bytes(field).map(<[u8]>::to_vec)
    }
}

/// `string`: a count that includes the NUL, so at least 5 bytes.
impl Field for String {
    const MIN_BYTES: usize = 5;
    fn put(&self, w: &mut Writer, field: &'static str) -> Result<(), CdrError> {
        w.string(field, self)
    }
    fn get(r: &mut Reader<'_>, field: &'static str) -> Result<Self, CdrError> {
        r.string(field)
    }
}

/// `T[]`: a count, then the elements.
impl<T: Field> Field for Vec<T> {
    const MIN_BYTES: usize = 4;
    fn put(&self, w: &mut Writer, field: &'static str) -> Result<(), CdrError> {
        T::put_seq(self, w, field)
    }
    fn get(r: &mut Reader<'_>, field: &'static str) -> Result<Self, CdrError> {
        T::get_seq(r, field)
    }
}

/// `float64[N]`: the values, no count.
impl<const N: usize> Field for [f64; N] {
    const MIN_BYTES: usize = 8 * N;
    fn put(&self, w: &mut Writer, _field: &'static str) -> Result<(), CdrError> {
        self.iter().for_each(|&v| w.f64(v));
        Ok(())
    }
    fn get(r: &mut Reader<'_>, field: &'static str) -> Result<Self, CdrError> {
        r.f64_array(field)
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
