//! The little of OMG CDR (XCDR1, little endian) that ROS 2 messages need.
//!
//! Every message starts with the 4-byte encapsulation header `00 01 00 00`
//! (CDR_LE); primitives are aligned to their own size, counted from the end
//! of that header; strings are a `u32` length including the NUL, the bytes
//! and the NUL; sequences are a `u32` count and the elements. No crate on
//! crates.io did only this without a serde data model in the way, so it is
//! written here, small and tested against hand-computed bytes.

/// Writes one CDR_LE message.
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

impl CdrWriter {
    /// An empty message: just the CDR_LE encapsulation header.
    pub fn new() -> Self {
        Self {
            buf: vec![0x00, 0x01, 0x00, 0x00],
        }
    }
    /// [`CdrWriter::new`] with room for `n` bytes of body.
    pub fn with_capacity(n: usize) -> Self {
        let mut buf = Vec::with_capacity(n + 4);
        buf.extend_from_slice(&[0x00, 0x01, 0x00, 0x00]);
        Self { buf }
    }
    fn align(&mut self, n: usize) {
        let pos = self.buf.len() - 4;
        let pad = (n - pos % n) % n;
        self.buf.resize(self.buf.len() + pad, 0);
    }
    /// An unaligned byte (`uint8`).
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    /// A `bool`: one byte, 0 or 1.
    pub fn bool(&mut self, v: bool) {
        self.buf.push(v as u8);
    }
    /// A `uint32`, aligned to 4.
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// An `int32`, aligned to 4.
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// A `uint64`, aligned to 8.
    pub fn u64(&mut self, v: u64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// A `float32`, aligned to 4.
    pub fn f32(&mut self, v: f32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// A `float64`, aligned to 8.
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// A `string`: `u32` length including the NUL, the bytes, the NUL.
    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }
    /// A `uint8[]`: `u32` count, then the bytes.
    pub fn bytes(&mut self, b: &[u8]) {
        self.u32(b.len() as u32);
        self.buf.extend_from_slice(b);
    }
    /// Length prefix of a sequence of `n` elements.
    pub fn seq_len(&mut self, n: usize) {
        self.u32(n as u32);
    }
    /// The message bytes, header included.
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

/// A CDR message that ended early or is not CDR_LE.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("malformed CDR at byte {at}: {what}")]
pub struct CdrError {
    /// Byte offset in the message (header included) where reading failed.
    pub at: usize,
    /// What was wrong there.
    pub what: &'static str,
}

/// Reads one CDR_LE message; every read is bounds-checked.
pub struct CdrReader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> CdrReader<'a> {
    /// Checks the encapsulation header (CDR_LE; the two option bytes are
    /// ignored) and positions the reader after it.
    pub fn new(buf: &'a [u8]) -> Result<Self, CdrError> {
        match buf.get(..4) {
            Some([0x00, 0x01, _, _]) => Ok(Self { buf, pos: 4 }),
            Some(_) => Err(CdrError {
                at: 0,
                what: "not a little-endian CDR encapsulation",
            }),
            None => Err(CdrError {
                at: 0,
                what: "shorter than the encapsulation header",
            }),
        }
    }
    fn align(&mut self, n: usize) {
        let pos = self.pos - 4;
        self.pos += (n - pos % n) % n;
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8], CdrError> {
        let end = self.pos.checked_add(n).ok_or(CdrError {
            at: self.pos,
            what: "length overflows",
        })?;
        let s = self.buf.get(self.pos..end).ok_or(CdrError {
            at: self.pos,
            what: "message ends early",
        })?;
        self.pos = end;
        Ok(s)
    }
    /// A `uint8`.
    pub fn u8(&mut self) -> Result<u8, CdrError> {
        Ok(self.take(1)?[0])
    }
    /// A `bool` (any non-zero byte is true).
    pub fn bool(&mut self) -> Result<bool, CdrError> {
        Ok(self.u8()? != 0)
    }
    /// A `uint32`.
    pub fn u32(&mut self) -> Result<u32, CdrError> {
        self.align(4);
        Ok(u32::from_le_bytes(
            self.take(4)?.try_into().expect("4 bytes"),
        ))
    }
    /// An `int32`.
    pub fn i32(&mut self) -> Result<i32, CdrError> {
        self.align(4);
        Ok(i32::from_le_bytes(
            self.take(4)?.try_into().expect("4 bytes"),
        ))
    }
    /// A `uint64`.
    pub fn u64(&mut self) -> Result<u64, CdrError> {
        self.align(8);
        Ok(u64::from_le_bytes(
            self.take(8)?.try_into().expect("8 bytes"),
        ))
    }
    /// A `float32`.
    pub fn f32(&mut self) -> Result<f32, CdrError> {
        self.align(4);
        Ok(f32::from_le_bytes(
            self.take(4)?.try_into().expect("4 bytes"),
        ))
    }
    /// A `float64`.
    pub fn f64(&mut self) -> Result<f64, CdrError> {
        self.align(8);
        Ok(f64::from_le_bytes(
            self.take(8)?.try_into().expect("8 bytes"),
        ))
    }
    /// A `string` (the trailing NUL is dropped; it must be UTF-8).
    pub fn string(&mut self) -> Result<String, CdrError> {
        let n = self.u32()? as usize;
        let at = self.pos;
        let b = self.take(n)?;
        let b = b.strip_suffix(&[0]).unwrap_or(b);
        String::from_utf8(b.to_vec()).map_err(|_| CdrError {
            at,
            what: "string is not UTF-8",
        })
    }
    /// A `uint8[]`, borrowed from the message.
    pub fn bytes(&mut self) -> Result<&'a [u8], CdrError> {
        let n = self.u32()? as usize;
        self.take(n)
    }
    /// The element count of a sequence, refused above `max` (a corrupt
    /// count must not allocate).
    pub fn seq_len(&mut self, max: usize) -> Result<usize, CdrError> {
        let at = self.pos;
        let n = self.u32()? as usize;
        if n > max {
            return Err(CdrError {
                at,
                what: "sequence longer than allowed",
            });
        }
        Ok(n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alignment_counts_from_after_the_header() {
        let mut w = CdrWriter::new();
        w.u8(7);
        w.u32(1);
        w.string("ab");
        w.f64(2.0);
        let b = w.finish();
        // header | 07 pad pad pad | 01 00 00 00 | 03 00 00 00 'a' 'b' 00 | pad to 8 | f64
        assert_eq!(&b[..4], &[0, 1, 0, 0]);
        assert_eq!(&b[4..8], &[7, 0, 0, 0]);
        assert_eq!(&b[8..12], &[1, 0, 0, 0]);
        assert_eq!(&b[12..19], &[3, 0, 0, 0, b'a', b'b', 0]);
        assert_eq!(b.len(), 4 + 24);
        let mut r = CdrReader::new(&b).unwrap();
        assert_eq!(r.u8().unwrap(), 7);
        assert_eq!(r.u32().unwrap(), 1);
        assert_eq!(r.string().unwrap(), "ab");
        assert_eq!(r.f64().unwrap(), 2.0);
        assert!(r.u8().is_err());
    }

    #[test]
    fn short_or_foreign_input_is_an_error() {
        assert!(CdrReader::new(&[0, 1]).is_err());
        assert!(CdrReader::new(&[0, 0, 0, 0]).is_err()); // big-endian CDR
        let mut r = CdrReader::new(&[0, 1, 0, 0, 255, 255, 255, 255]).unwrap();
        assert!(r.bytes().is_err());
    }
}
