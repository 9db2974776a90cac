//! OMG CDR (XCDR1, plain) encoding as ROS 2 writes messages: a 4-byte encapsulation header
//! (`00 01` little endian, `00 00` big endian, then two option bytes), then the fields in order,
//! each primitive aligned to its own size counted from the end of the header. Strings are a
//! `u32` length including the terminating NUL, the bytes and the NUL; sequences are a `u32`
//! element count and the elements.
//!
//! Every length read from the data is checked against the bytes that remain before anything is
//! allocated, so a crafted message cannot make the decoder allocate more than its own size.

/// A problem decoding a message, as text (the caller adds the file and the topic).
pub type Problem = String;

/// Reads CDR fields from one serialized message.
pub struct CdrReader<'a> {
    buf: &'a [u8],
    pos: usize,
    little: bool,
}

impl<'a> CdrReader<'a> {
    /// A reader over a whole serialized message, header included.
    pub fn new(buf: &'a [u8]) -> Result<Self, Problem> {
        if buf.len() < 4 {
            return Err(format!(
                "CDR message of {} bytes is shorter than its 4-byte header",
                buf.len()
            ));
        }
        let little = match (buf[0], buf[1]) {
            (0, 1) | (0, 3) => true,
            (0, 0) | (0, 2) => false,
            (a, b) => {
                return Err(format!(
                    "CDR encapsulation {a:#04x}{b:02x} is not plain CDR (XCDR2 is not supported)"
                ))
            }
        };
        Ok(Self {
            buf: &buf[4..],
            pos: 0,
            little,
        })
    }

    /// Bytes not read yet.
    pub fn remaining(&self) -> usize {
        self.buf.len() - self.pos
    }

    fn align(&mut self, n: usize) -> Result<(), Problem> {
        let pad = (n - self.pos % n) % n;
        if pad > self.remaining() {
            return Err(self.short(pad));
        }
        self.pos += pad;
        Ok(())
    }

    fn short(&self, need: usize) -> Problem {
        format!(
            "CDR message ends at byte {} but {need} more bytes are needed",
            self.pos + 4
        )
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], Problem> {
        if n > self.remaining() {
            return Err(self.short(n));
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn fixed<const N: usize>(&mut self) -> Result<[u8; N], Problem> {
        self.align(N)?;
        let s = self.take(N)?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        if !self.little {
            a.reverse();
        }
        Ok(a)
    }

    /// One byte.
    pub fn u8(&mut self) -> Result<u8, Problem> {
        Ok(self.take(1)?[0])
    }
    /// A `uint32`.
    pub fn u32(&mut self) -> Result<u32, Problem> {
        Ok(u32::from_le_bytes(self.fixed::<4>()?))
    }
    /// An `int32`.
    pub fn i32(&mut self) -> Result<i32, Problem> {
        Ok(i32::from_le_bytes(self.fixed::<4>()?))
    }
    /// A `float64`.
    pub fn f64(&mut self) -> Result<f64, Problem> {
        Ok(f64::from_le_bytes(self.fixed::<8>()?))
    }
    /// A `string` (UTF-8; the terminating NUL is dropped).
    pub fn string(&mut self) -> Result<String, Problem> {
        let n = self.u32()? as usize;
        let bytes = self.take(n)?;
        let bytes = bytes.strip_suffix(&[0]).unwrap_or(bytes);
        String::from_utf8(bytes.to_vec()).map_err(|_| "CDR string is not UTF-8".to_string())
    }
    /// A `uint8[]` sequence, borrowed from the message.
    pub fn bytes(&mut self) -> Result<&'a [u8], Problem> {
        let n = self.u32()? as usize;
        self.take(n)
    }
    /// A `float64[]` sequence.
    pub fn f64_seq(&mut self) -> Result<Vec<f64>, Problem> {
        let n = self.u32()? as usize;
        if n == 0 {
            // No element, no padding.
            return Ok(Vec::new());
        }
        self.align(8)?;
        if n.saturating_mul(8) > self.remaining() {
            return Err(format!(
                "CDR float64 sequence declares {n} elements but only {} bytes remain",
                self.remaining()
            ));
        }
        (0..n).map(|_| self.f64()).collect()
    }
    /// A fixed-size `float64[N]` array.
    pub fn f64_array<const N: usize>(&mut self) -> Result<[f64; N], Problem> {
        let mut a = [0.0; N];
        for v in &mut a {
            *v = self.f64()?;
        }
        Ok(a)
    }
    /// A `string[]` sequence.
    pub fn string_seq(&mut self) -> Result<Vec<String>, Problem> {
        let n = self.u32()? as usize;
        // Each string takes at least 4 bytes.
        if n.saturating_mul(4) > self.remaining() {
            return Err(format!(
                "CDR string sequence declares {n} elements but only {} bytes remain",
                self.remaining()
            ));
        }
        (0..n).map(|_| self.string()).collect()
    }
}

/// Writes CDR fields (little endian, the encoding ROS 2 uses on every common platform).
#[derive(Debug, Clone)]
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

impl CdrWriter {
    /// An empty little-endian message (header written).
    pub fn new() -> Self {
        Self::with_capacity(64)
    }
    /// Same, with room for `n` bytes.
    pub fn with_capacity(n: usize) -> Self {
        let mut buf = Vec::with_capacity(n + 4);
        buf.extend_from_slice(&[0, 1, 0, 0]);
        Self { buf }
    }
    fn align(&mut self, n: usize) {
        let pos = self.buf.len() - 4;
        let pad = (n - pos % n) % n;
        self.buf.extend(std::iter::repeat_n(0u8, pad));
    }
    /// One byte.
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    /// A `uint32`.
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// An `int32`.
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// A `float64`.
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// A `string`.
    pub fn string(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
    }
    /// A `uint8[]` sequence.
    pub fn bytes(&mut self, b: &[u8]) {
        self.u32(b.len() as u32);
        self.buf.extend_from_slice(b);
    }
    /// A `float64[]` sequence.
    pub fn f64_seq(&mut self, v: &[f64]) {
        self.u32(v.len() as u32);
        for x in v {
            self.f64(*x);
        }
    }
    /// A fixed-size `float64[N]` array.
    pub fn f64_array(&mut self, v: &[f64]) {
        for x in v {
            self.f64(*x);
        }
    }
    /// A `string[]` sequence.
    pub fn string_seq(&mut self, v: &[String]) {
        self.u32(v.len() as u32);
        for s in v {
            self.string(s);
        }
    }
    /// The serialized message.
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alignment_counts_from_after_the_header() {
        let mut w = CdrWriter::new();
        w.u8(7);
        w.f64(1.5);
        w.string("ab");
        w.u32(9);
        let b = w.finish();
        // header 4 | u8 at 0 | pad to 8 | f64 at 8..16 | len u32 16..20 | "ab\0" 20..23 | pad | u32 24..28
        assert_eq!(b.len(), 4 + 28);
        assert_eq!(&b[4 + 8..4 + 16], &1.5f64.to_le_bytes());
        assert_eq!(&b[4 + 16..4 + 20], &3u32.to_le_bytes());
        let mut r = CdrReader::new(&b).unwrap();
        assert_eq!(r.u8().unwrap(), 7);
        assert_eq!(r.f64().unwrap(), 1.5);
        assert_eq!(r.string().unwrap(), "ab");
        assert_eq!(r.u32().unwrap(), 9);
        assert_eq!(r.remaining(), 0);
    }

    #[test]
    fn big_endian_is_read() {
        // header 00 00 (CDR_BE), u32 = 0x01020304
        let b = [0u8, 0, 0, 0, 1, 2, 3, 4];
        let mut r = CdrReader::new(&b).unwrap();
        assert_eq!(r.u32().unwrap(), 0x0102_0304);
    }

    #[test]
    fn absurd_lengths_are_refused_without_allocating() {
        let mut w = CdrWriter::new();
        w.u32(u32::MAX);
        let b = w.finish();
        assert!(CdrReader::new(&b).unwrap().bytes().is_err());
        assert!(CdrReader::new(&b).unwrap().f64_seq().is_err());
        assert!(CdrReader::new(&b).unwrap().string_seq().is_err());
        assert!(CdrReader::new(&b).unwrap().string().is_err());
    }
}
