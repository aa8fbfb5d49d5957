//! Little-endian CDR (OMG CDR as ROS 2 serialises messages: XCDR1 with the
//! 4-byte encapsulation header `00 01 00 00`), read in place and written into
//! a caller-owned buffer.
//!
//! Hand-written rather than a serde CDR crate because the reader must not
//! allocate (it runs for every sample, and its output goes straight into the
//! cycle's preallocated buffers), must borrow strings and arrays from the
//! payload, and must turn every malformed payload into an error naming the
//! offset, never a panic. It is checked against an independent encoder
//! (Python `rosbags`, `transports/ros2/tests/rosbags.rs`).
//!
//! Alignment is relative to the byte after the encapsulation header: a
//! primitive of size n starts at a multiple of n (8 for `float64`/`int64`).
//! A string is a `uint32` length that counts a terminating NUL, the bytes and
//! the NUL; a sequence is a `uint32` count and its elements.

/// The encapsulation header of little-endian plain CDR (`CDR_LE`).
pub const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// Why a payload could not be read.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CdrError {
    /// Shorter than its encapsulation header.
    #[error("payload of {0} bytes has no CDR encapsulation header")]
    NoHeader(usize),
    /// Another representation than little-endian plain CDR.
    #[error("CDR encapsulation {0:02x} {1:02x} is not little-endian plain CDR (00 01)")]
    Encapsulation(u8, u8),
    /// The payload ended inside a field.
    #[error("CDR payload truncated: {need} bytes needed at offset {at}, {len} in the payload")]
    Truncated {
        /// Offset after the header.
        at: usize,
        /// Bytes the field needs.
        need: usize,
        /// Bytes after the header.
        len: usize,
    },
    /// A string without its NUL or not UTF-8.
    #[error("CDR string at offset {0} is not NUL-terminated UTF-8")]
    BadString(usize),
    /// A boolean other than 0 or 1.
    #[error("CDR boolean at offset {at} is {value}")]
    BadBool {
        /// Offset after the header.
        at: usize,
        /// The byte.
        value: u8,
    },
}

/// A cursor over one CDR payload.
#[derive(Clone, Debug)]
pub struct Reader<'a> {
    body: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    /// A reader after the encapsulation header of `payload`.
    pub fn new(payload: &'a [u8]) -> Result<Reader<'a>, CdrError> {
        if payload.len() < 4 {
            return Err(CdrError::NoHeader(payload.len()));
        }
        if payload[0] != CDR_LE[0] || payload[1] != CDR_LE[1] {
            return Err(CdrError::Encapsulation(payload[0], payload[1]));
        }
        Ok(Reader {
            body: &payload[4..],
            at: 0,
        })
    }

    /// Offset after the header.
    pub fn offset(&self) -> usize {
        self.at
    }

    fn take(&mut self, align: usize, n: usize) -> Result<&'a [u8], CdrError> {
        if n == 0 {
            // An empty array is not padded (docs/ROS2.md, "Payload and attachment").
            return Ok(&[]);
        }
        let start = self.at.next_multiple_of(align);
        let end = start.checked_add(n).filter(|&e| e <= self.body.len());
        let Some(end) = end else {
            return Err(CdrError::Truncated {
                at: start,
                need: n,
                len: self.body.len(),
            });
        };
        self.at = end;
        Ok(&self.body[start..end])
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], CdrError> {
        let b = self.take(N, N)?;
        Ok(b.try_into().expect("take returned N bytes"))
    }

    /// `uint8` / `byte` / `char`.
    pub fn u8(&mut self) -> Result<u8, CdrError> {
        Ok(self.take(1, 1)?[0])
    }

    /// `bool`: 0 or 1.
    pub fn bool(&mut self) -> Result<bool, CdrError> {
        let at = self.at;
        match self.u8()? {
            0 => Ok(false),
            1 => Ok(true),
            value => Err(CdrError::BadBool { at, value }),
        }
    }

    /// `uint16`.
    pub fn u16(&mut self) -> Result<u16, CdrError> {
        Ok(u16::from_le_bytes(self.array()?))
    }

    /// `uint32`.
    pub fn u32(&mut self) -> Result<u32, CdrError> {
        Ok(u32::from_le_bytes(self.array()?))
    }

    /// `int32`.
    pub fn i32(&mut self) -> Result<i32, CdrError> {
        Ok(i32::from_le_bytes(self.array()?))
    }

    /// `float64`.
    pub fn f64(&mut self) -> Result<f64, CdrError> {
        Ok(f64::from_le_bytes(self.array()?))
    }

    /// `string` (borrowed, without its NUL).
    pub fn string(&mut self) -> Result<&'a str, CdrError> {
        let n = self.u32()? as usize;
        let at = self.at;
        if n == 0 {
            // Not valid CDR, but some writers send it for "".
            return Ok("");
        }
        let b = self.take(1, n)?;
        let (text, nul) = b.split_at(n - 1);
        if nul != [0] {
            return Err(CdrError::BadString(at));
        }
        std::str::from_utf8(text).map_err(|_| CdrError::BadString(at))
    }

    /// The count of a sequence whose elements take at least `min_size` bytes
    /// each: refused when the payload cannot hold that many (so a forged
    /// count never makes a caller loop or reserve for billions).
    pub fn seq_len(&mut self, min_size: usize) -> Result<usize, CdrError> {
        let n = self.u32()? as usize;
        let left = self.body.len().saturating_sub(self.at);
        if n.saturating_mul(min_size) > left {
            return Err(CdrError::Truncated {
                at: self.at,
                need: n.saturating_mul(min_size),
                len: self.body.len(),
            });
        }
        Ok(n)
    }

    /// A `float64[]`: its count and a view of its values.
    pub fn f64_seq(&mut self) -> Result<F64s<'a>, CdrError> {
        let n = self.seq_len(8)?;
        Ok(F64s(self.take(8, 8 * n)?))
    }

    /// A `uint16[]`.
    pub fn u16_seq(&mut self) -> Result<&'a [u8], CdrError> {
        let n = self.seq_len(2)?;
        self.take(2, 2 * n)
    }

    /// A `uint8[]` / `byte[]`.
    pub fn u8_seq(&mut self) -> Result<&'a [u8], CdrError> {
        let n = self.seq_len(1)?;
        self.take(1, n)
    }
}

/// The values of a `float64[]` in the payload (unaligned in memory, so read
/// one by one).
#[derive(Clone, Copy, Debug)]
pub struct F64s<'a>(&'a [u8]);

impl<'a> F64s<'a> {
    /// Number of values.
    pub fn len(&self) -> usize {
        self.0.len() / 8
    }

    /// No values.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The values in order.
    pub fn iter(&self) -> impl Iterator<Item = f64> + 'a {
        self.0
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("8-byte chunk")))
    }
}

/// A CDR writer appending to a caller-owned `Vec` (reserved at start-up, so
/// writing a message of a known maximum size does not allocate).
#[derive(Debug)]
pub struct Writer<'a> {
    out: &'a mut Vec<u8>,
}

impl<'a> Writer<'a> {
    /// Clear `out` and write the encapsulation header.
    pub fn new(out: &'a mut Vec<u8>) -> Writer<'a> {
        out.clear();
        out.extend_from_slice(&CDR_LE);
        Writer { out }
    }

    fn align(&mut self, n: usize) {
        let at = self.out.len() - 4;
        let pad = at.next_multiple_of(n) - at;
        self.out.extend(std::iter::repeat_n(0u8, pad));
    }

    /// `uint8`.
    pub fn u8(&mut self, v: u8) {
        self.out.push(v);
    }

    /// `bool`.
    pub fn bool(&mut self, v: bool) {
        self.out.push(u8::from(v));
    }

    /// `uint16`.
    pub fn u16(&mut self, v: u16) {
        self.align(2);
        self.out.extend_from_slice(&v.to_le_bytes());
    }

    /// `uint32`.
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.out.extend_from_slice(&v.to_le_bytes());
    }

    /// `int32`.
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.out.extend_from_slice(&v.to_le_bytes());
    }

    /// `float64`.
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.out.extend_from_slice(&v.to_le_bytes());
    }

    /// `string`.
    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.out.extend_from_slice(s.as_bytes());
        self.out.push(0);
    }

    /// A sequence count.
    pub fn seq_len(&mut self, n: usize) {
        self.u32(n as u32);
    }

    /// `float64[]`.
    pub fn f64_seq(&mut self, v: impl ExactSizeIterator<Item = f64>) {
        self.seq_len(v.len());
        if v.len() > 0 {
            self.align(8);
        }
        for x in v {
            self.out.extend_from_slice(&x.to_le_bytes());
        }
    }

    /// `uint16[]`.
    pub fn u16_seq(&mut self, v: &[u16]) {
        self.seq_len(v.len());
        for &x in v {
            self.u16(x);
        }
    }

    /// `uint8[]`.
    pub fn u8_seq(&mut self, v: &[u8]) {
        self.seq_len(v.len());
        self.out.extend_from_slice(v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_round_trip_with_alignment() {
        let mut buf = Vec::new();
        let mut w = Writer::new(&mut buf);
        w.u8(7);
        w.f64(1.5);
        w.string("ab");
        w.u16(9);
        w.f64_seq([2.0, 3.0].into_iter());
        w.bool(true);
        // u8 at 0, f64 aligned to 8, string len at 16, "ab\0" 20..23, u16 at 24.
        assert_eq!(&buf[4..5], &[7]);
        assert_eq!(&buf[4 + 8..4 + 16], &1.5f64.to_le_bytes());
        let mut r = Reader::new(&buf).unwrap();
        assert_eq!(r.u8().unwrap(), 7);
        assert_eq!(r.f64().unwrap(), 1.5);
        assert_eq!(r.string().unwrap(), "ab");
        assert_eq!(r.u16().unwrap(), 9);
        let s = r.f64_seq().unwrap();
        assert_eq!(s.iter().collect::<Vec<_>>(), vec![2.0, 3.0]);
        assert!(r.bool().unwrap());
        assert!(r.u8().is_err());
    }

    #[test]
    fn malformed_payloads_are_errors() {
        assert_eq!(Reader::new(&[0, 1]).unwrap_err(), CdrError::NoHeader(2));
        assert_eq!(
            Reader::new(&[0, 0, 0, 0]).unwrap_err(),
            CdrError::Encapsulation(0, 0)
        );
        // A string claiming 100 bytes in a 10-byte payload.
        let mut p = CDR_LE.to_vec();
        p.extend_from_slice(&100u32.to_le_bytes());
        p.extend_from_slice(b"abcdef");
        let e = Reader::new(&p).unwrap().string().unwrap_err();
        assert!(matches!(e, CdrError::Truncated { need: 100, .. }), "{e}");
        // A sequence count of 2^32 - 1 doubles.
        let mut p = CDR_LE.to_vec();
        p.extend_from_slice(&u32::MAX.to_le_bytes());
        assert!(Reader::new(&p).unwrap().f64_seq().is_err());
        // Missing NUL.
        let mut p = CDR_LE.to_vec();
        p.extend_from_slice(&2u32.to_le_bytes());
        p.extend_from_slice(b"ab");
        assert_eq!(
            Reader::new(&p).unwrap().string().unwrap_err(),
            CdrError::BadString(4)
        );
        let p = [0, 1, 0, 0, 2];
        assert_eq!(
            Reader::new(&p).unwrap().bool().unwrap_err(),
            CdrError::BadBool { at: 0, value: 2 }
        );
    }
}
