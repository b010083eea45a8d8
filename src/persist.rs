//! The versioned binary format of saved mapper (and network) state.
//!
//! Layout, all little-endian:
//!
//! ```text
//! magic      8 bytes  b"SPKMAP\0\x01"
//! kind       u32 length + UTF-8 bytes   e.g. "VsaOgm"
//! version    u32                        format version of that kind
//! length     u64                        payload length in bytes
//! payload    length bytes               fields written with `StateWriter`
//! checksum   u64                        FNV-1a 64 of the payload
//! ```
//!
//! A reader checks magic, kind, version, length and checksum before it
//! decodes a single field, so a truncated, corrupt or mismatched file is
//! rejected with [`Error::StateFormat`] and never half-loaded.

use crate::error::{Error, Result};
use std::io::{Read, Write};

const MAGIC: &[u8; 8] = b"SPKMAP\0\x01";
/// Refuse payloads above this size (corrupt length fields).
const MAX_PAYLOAD_BYTES: u64 = 1 << 34;

fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Accumulates the payload of a state file.
#[derive(Debug, Default)]
pub struct StateWriter {
    buf: Vec<u8>,
}

impl StateWriter {
    /// An empty payload.
    pub fn new() -> Self {
        Self::default()
    }
    /// Appends a `u64`.
    pub fn u64(&mut self, v: u64) -> &mut Self {
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// Appends an `f64`.
    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }
    /// Appends a length-prefixed `f64` slice.
    pub fn f64s(&mut self, v: &[f64]) -> &mut Self {
        self.u64(v.len() as u64);
        for x in v {
            self.buf.extend_from_slice(&x.to_le_bytes());
        }
        self
    }
    /// Appends a length-prefixed `f32` slice.
    pub fn f32s(&mut self, v: &[f32]) -> &mut Self {
        self.u64(v.len() as u64);
        for x in v {
            self.buf.extend_from_slice(&x.to_le_bytes());
        }
        self
    }
    /// Appends a length-prefixed `u8` slice.
    pub fn bytes(&mut self, v: &[u8]) -> &mut Self {
        self.u64(v.len() as u64);
        self.buf.extend_from_slice(v);
        self
    }
    /// Writes header, payload and checksum to `w`.
    pub fn finish(&self, kind: &str, version: u32, w: &mut dyn Write) -> Result<()> {
        w.write_all(MAGIC)?;
        w.write_all(&(kind.len() as u32).to_le_bytes())?;
        w.write_all(kind.as_bytes())?;
        w.write_all(&version.to_le_bytes())?;
        w.write_all(&(self.buf.len() as u64).to_le_bytes())?;
        w.write_all(&self.buf)?;
        w.write_all(&fnv1a64(&self.buf).to_le_bytes())?;
        w.flush()?;
        Ok(())
    }
}

/// Reads back a payload written by [`StateWriter`], field by field.
#[derive(Debug)]
pub struct StateReader {
    buf: Vec<u8>,
    pos: usize,
}

fn read_exact(r: &mut dyn Read, n: usize, what: &str) -> Result<Vec<u8>> {
    let mut v = vec![0u8; n];
    r.read_exact(&mut v).map_err(|e| match e.kind() {
        std::io::ErrorKind::UnexpectedEof => {
            Error::StateFormat(format!("file ends inside the {what}"))
        }
        _ => Error::Io(e),
    })?;
    Ok(v)
}

fn arr<const N: usize>(v: &[u8]) -> [u8; N] {
    let mut a = [0u8; N];
    a.copy_from_slice(&v[..N]);
    a
}

/// Reads the kind tag of a state file without consuming the rest; use it to
/// dispatch to the right loader.
pub fn peek_kind(bytes: &[u8]) -> Result<String> {
    if bytes.len() < 12 || &bytes[..8] != MAGIC {
        return Err(Error::StateFormat(
            "not a spikemap state file (bad magic)".into(),
        ));
    }
    let n = u32::from_le_bytes(arr(&bytes[8..12])) as usize;
    if n > 64 || bytes.len() < 12 + n {
        return Err(Error::StateFormat("bad kind tag".into()));
    }
    String::from_utf8(bytes[12..12 + n].to_vec())
        .map_err(|_| Error::StateFormat("kind tag is not UTF-8".into()))
}

impl StateReader {
    /// Reads and checks the header and the checksum; fails unless the file is
    /// of `kind` at exactly `version`.
    pub fn open(r: &mut dyn Read, kind: &str, version: u32) -> Result<Self> {
        let magic = read_exact(r, 8, "header")?;
        if magic != MAGIC {
            return Err(Error::StateFormat(
                "not a spikemap state file (bad magic)".into(),
            ));
        }
        let n = u32::from_le_bytes(arr(&read_exact(r, 4, "header")?)) as usize;
        if n > 64 {
            return Err(Error::StateFormat("bad kind tag".into()));
        }
        let found = String::from_utf8(read_exact(r, n, "header")?)
            .map_err(|_| Error::StateFormat("kind tag is not UTF-8".into()))?;
        if found != kind {
            return Err(Error::StateFormat(format!(
                "file holds a `{found}` state, expected `{kind}`"
            )));
        }
        let v = u32::from_le_bytes(arr(&read_exact(r, 4, "header")?));
        if v != version {
            return Err(Error::StateFormat(format!(
                "`{kind}` format version {v} is not supported (this build reads version {version})"
            )));
        }
        let len = u64::from_le_bytes(arr(&read_exact(r, 8, "header")?));
        if len > MAX_PAYLOAD_BYTES {
            return Err(Error::StateFormat(format!(
                "implausible payload length {len}"
            )));
        }
        let buf = read_exact(r, len as usize, "payload")?;
        let sum = u64::from_le_bytes(arr(&read_exact(r, 8, "checksum")?));
        if sum != fnv1a64(&buf) {
            return Err(Error::StateFormat(
                "checksum mismatch (file is corrupt)".into(),
            ));
        }
        Ok(StateReader { buf, pos: 0 })
    }

    fn take(&mut self, n: usize) -> Result<&[u8]> {
        if self.buf.len() - self.pos < n {
            return Err(Error::StateFormat("payload ends early".into()));
        }
        let s = &self.buf[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }
    /// Next `u64`.
    pub fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_le_bytes(arr(self.take(8)?)))
    }
    /// Next `f64`.
    pub fn f64(&mut self) -> Result<f64> {
        Ok(f64::from_le_bytes(arr(self.take(8)?)))
    }
    fn len_prefix(&mut self, elem: usize) -> Result<usize> {
        let n = self.u64()?;
        let remaining = (self.buf.len() - self.pos) as u64;
        if n.checked_mul(elem as u64).is_none_or(|b| b > remaining) {
            return Err(Error::StateFormat("array length exceeds payload".into()));
        }
        Ok(n as usize)
    }
    /// Next `f64` slice.
    pub fn f64s(&mut self) -> Result<Vec<f64>> {
        let n = self.len_prefix(8)?;
        Ok(self
            .take(n * 8)?
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(arr(c)))
            .collect())
    }
    /// Next `f32` slice.
    pub fn f32s(&mut self) -> Result<Vec<f32>> {
        let n = self.len_prefix(4)?;
        Ok(self
            .take(n * 4)?
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes(arr(c)))
            .collect())
    }
    /// Next byte slice.
    pub fn bytes(&mut self) -> Result<Vec<u8>> {
        let n = self.len_prefix(1)?;
        Ok(self.take(n)?.to_vec())
    }
    /// Fails unless every byte of the payload was consumed.
    pub fn finish(self) -> Result<()> {
        if self.pos == self.buf.len() {
            Ok(())
        } else {
            Err(Error::StateFormat(format!(
                "{} unexpected trailing bytes in payload",
                self.buf.len() - self.pos
            )))
        }
    }
}

/// Fails with a [`Error::StateFormat`] unless a stored parameter equals the
/// expected one (used to reject files saved with other dimensions).
pub fn expect_eq<T: PartialEq + std::fmt::Debug>(what: &str, stored: T, expected: T) -> Result<()> {
    if stored == expected {
        Ok(())
    } else {
        Err(Error::StateFormat(format!(
            "{what} mismatch: file has {stored:?}, expected {expected:?}"
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Vec<u8> {
        let mut w = StateWriter::new();
        w.u64(42).f64(1.5).f32s(&[1.0, 2.0]).bytes(b"ab");
        let mut out = Vec::new();
        w.finish("Test", 3, &mut out).unwrap();
        out
    }

    #[test]
    fn round_trip() {
        let bytes = sample();
        assert_eq!(peek_kind(&bytes).unwrap(), "Test");
        let mut r = StateReader::open(&mut bytes.as_slice(), "Test", 3).unwrap();
        assert_eq!(r.u64().unwrap(), 42);
        assert_eq!(r.f64().unwrap(), 1.5);
        assert_eq!(r.f32s().unwrap(), vec![1.0, 2.0]);
        assert_eq!(r.bytes().unwrap(), b"ab");
        r.finish().unwrap();
    }

    #[test]
    fn rejects_wrong_kind_version_truncation_and_corruption() {
        let bytes = sample();
        let err = |b: &[u8], k: &str, v: u32| StateReader::open(&mut &b[..], k, v).unwrap_err();
        assert!(matches!(err(&bytes, "Other", 3), Error::StateFormat(m) if m.contains("Other")));
        assert!(matches!(err(&bytes, "Test", 4), Error::StateFormat(m) if m.contains("version")));
        assert!(matches!(
            err(&bytes[..bytes.len() - 3], "Test", 3),
            Error::StateFormat(_)
        ));
        let mut flipped = bytes.clone();
        let mid = flipped.len() - 12;
        flipped[mid] ^= 0xFF;
        assert!(
            matches!(err(&flipped, "Test", 3), Error::StateFormat(m) if m.contains("checksum"))
        );
        assert!(matches!(
            err(b"garbage!garbage!", "Test", 3),
            Error::StateFormat(_)
        ));
    }
}
