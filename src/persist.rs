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
//! rejected with [`Error::StateFormat`] and never half-loaded. Memory
//! follows the bytes actually present, not the declared length: the payload
//! is read in pieces (a header claiming 2^33 bytes in front of a short file
//! costs at most one piece), a declared length above [`MAX_PAYLOAD_BYTES`]
//! is refused before any read, and anything after the checksum is an error.

use crate::error::{Error, Result};
use std::fs::File;
use std::io::{Read, Write};
use std::path::Path;

const MAGIC: &[u8; 8] = b"SPKMAP\0\x01";
/// The largest payload a state file may declare (16 GiB); a larger length
/// field is treated as corruption.
pub const MAX_PAYLOAD_BYTES: u64 = 1 << 34;
/// Payload bytes read (and allocated) per step, so that the buffer only
/// grows as far as the file really reaches.
const READ_PIECE_BYTES: u64 = 1 << 20;

/// FNV-1a over `bytes`: the state files' checksum, and a fingerprint of
/// loaded data (a track) that must be the same when it is loaded again.
pub(crate) fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Opens `path` for reading if it is a regular file (after following
/// symlinks). A FIFO, device or directory is refused before it is opened:
/// opening a FIFO blocks until a writer appears, reading a device may never
/// end.
///
/// # Errors
/// [`Error::Io`] if the file cannot be opened; [`Error::InvalidParameter`]
/// (named `what`) if it is not a regular file.
pub fn open_regular_file(path: &Path, what: &'static str) -> Result<File> {
    let not_regular = || Error::param(what, format!("{} is not a regular file", path.display()));
    // The path in the message: the OS's own names no file.
    let named = |e: std::io::Error| {
        Error::Io(std::io::Error::new(
            e.kind(),
            format!("{}: {e}", path.display()),
        ))
    };
    if !std::fs::metadata(path).map_err(named)?.is_file() {
        return Err(not_regular());
    }
    let file = File::open(path).map_err(named)?;
    // The path may have been swapped between the two calls.
    if !file.metadata()?.is_file() {
        return Err(not_regular());
    }
    Ok(file)
}

/// Reads a regular file (see [`open_regular_file`]) of at most `max_bytes`
/// bytes; `what` names it in the error for a longer one.
///
/// # Errors
/// Errors as [`open_regular_file`], [`Error::Io`] for read failures and
/// [`Error::InvalidParameter`] (named `what`) if the file is longer.
pub fn read_regular_file(path: &Path, max_bytes: u64, what: &'static str) -> Result<Vec<u8>> {
    let file = open_regular_file(path, what)?;
    let mut bytes = Vec::new();
    file.take(max_bytes.saturating_add(1))
        .read_to_end(&mut bytes)?;
    if bytes.len() as u64 > max_bytes {
        return Err(Error::param(
            what,
            format!("{} is larger than {max_bytes} bytes", path.display()),
        ));
    }
    Ok(bytes)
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
    /// Appends a length-prefixed `u64` slice.
    pub fn u64s(&mut self, v: &[u64]) -> &mut Self {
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

/// Reads exactly `len` payload bytes, growing the buffer piece by piece.
fn read_payload(r: &mut dyn Read, len: u64) -> Result<Vec<u8>> {
    let mut buf = Vec::new();
    while (buf.len() as u64) < len {
        let piece = (len - buf.len() as u64).min(READ_PIECE_BYTES);
        let got = Read::take(&mut *r, piece).read_to_end(&mut buf)?;
        if (got as u64) < piece {
            return Err(Error::StateFormat("file ends inside the payload".into()));
        }
    }
    Ok(buf)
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
        Self::open_versions(r, kind, version..=version).map(|(reader, _)| reader)
    }

    /// As [`open`](StateReader::open) for a file of any version in
    /// `versions` (a format that still reads its older layouts); returns
    /// the version found.
    pub fn open_versions(
        r: &mut dyn Read,
        kind: &str,
        versions: std::ops::RangeInclusive<u32>,
    ) -> Result<(Self, u32)> {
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
        if !versions.contains(&v) {
            let reads = if versions.start() == versions.end() {
                format!("version {}", versions.start())
            } else {
                format!("versions {} to {}", versions.start(), versions.end())
            };
            return Err(Error::StateFormat(format!(
                "`{kind}` format version {v} is not supported (this build reads {reads})"
            )));
        }
        let len = u64::from_le_bytes(arr(&read_exact(r, 8, "header")?));
        if len > MAX_PAYLOAD_BYTES {
            return Err(Error::StateFormat(format!(
                "implausible payload length {len}"
            )));
        }
        let buf = read_payload(r, len)?;
        let sum = u64::from_le_bytes(arr(&read_exact(r, 8, "checksum")?));
        if sum != fnv1a64(&buf) {
            return Err(Error::StateFormat(
                "checksum mismatch (file is corrupt)".into(),
            ));
        }
        let mut extra = [0u8; 1];
        loop {
            match r.read(&mut extra) {
                Ok(0) => break,
                Ok(_) => {
                    return Err(Error::StateFormat(
                        "unexpected bytes after the checksum".into(),
                    ))
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(Error::Io(e)),
            }
        }
        Ok((StateReader { buf, pos: 0 }, v))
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
    /// Next `u64` slice.
    pub fn u64s(&mut self) -> Result<Vec<u64>> {
        let n = self.len_prefix(8)?;
        Ok(self
            .take(n * 8)?
            .chunks_exact(8)
            .map(|c| u64::from_le_bytes(arr(c)))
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

    /// A header for kind "Test" v3 declaring `len` payload bytes.
    fn header(len: u64) -> Vec<u8> {
        let mut h = MAGIC.to_vec();
        h.extend_from_slice(&4u32.to_le_bytes());
        h.extend_from_slice(b"Test");
        h.extend_from_slice(&3u32.to_le_bytes());
        h.extend_from_slice(&len.to_le_bytes());
        h
    }

    /// Fails the test if a read asks for a buffer above 2 MiB: memory must
    /// follow the bytes present, not a declared length.
    struct SmallReads<'a>(&'a [u8]);
    impl Read for SmallReads<'_> {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            assert!(
                buf.len() <= 1 << 21,
                "read into a {} byte buffer",
                buf.len()
            );
            self.0.read(buf)
        }
    }

    #[test]
    fn a_declared_length_is_not_allocated_before_the_bytes_arrive() {
        let mut file = header(1 << 33);
        file.extend_from_slice(&[0u8; 100]);
        let e = StateReader::open(&mut SmallReads(&file), "Test", 3).unwrap_err();
        assert!(matches!(e, Error::StateFormat(m) if m.contains("ends inside the payload")));
        let e = StateReader::open(&mut &header(MAX_PAYLOAD_BYTES + 1)[..], "Test", 3).unwrap_err();
        assert!(matches!(e, Error::StateFormat(m) if m.contains("implausible")));
    }

    #[test]
    fn a_large_valid_payload_round_trips_through_small_reads() {
        let mut w = StateWriter::new();
        w.bytes(&vec![7u8; 3 << 20]);
        let mut out = Vec::new();
        w.finish("Test", 3, &mut out).unwrap();
        let mut r = StateReader::open(&mut SmallReads(&out), "Test", 3).unwrap();
        assert_eq!(r.bytes().unwrap().len(), 3 << 20);
        r.finish().unwrap();
    }

    #[test]
    fn bytes_after_the_checksum_are_rejected() {
        let mut bytes = sample();
        bytes.push(0);
        let e = StateReader::open(&mut &bytes[..], "Test", 3).unwrap_err();
        assert!(matches!(e, Error::StateFormat(m) if m.contains("after the checksum")));
    }

    #[test]
    fn files_longer_than_their_cap_are_refused() {
        let path = std::env::temp_dir().join(format!("spikemap-cap-{}.bin", std::process::id()));
        std::fs::write(&path, [7u8; 101]).unwrap();
        let longer = read_regular_file(&path, 100, "image");
        let exact = read_regular_file(&path, 101, "image");
        std::fs::remove_file(&path).unwrap();
        assert!(
            matches!(&longer, Err(Error::InvalidParameter { name: "image", reason })
                if reason.contains("larger than 100 bytes")),
            "{longer:?}"
        );
        assert_eq!(exact.unwrap(), vec![7u8; 101]);
    }

    #[test]
    fn array_lengths_are_checked_against_the_payload_without_overflow() {
        // 2^61 f64s or 2^62 f32s are 2^64 bytes, which wraps to 0 in 64
        // bits; 1000 f64s do not fit the 8 bytes left.
        for (n, f32s) in [(1u64 << 61, false), (1 << 62, true), (1000, false)] {
            let mut w = StateWriter::new();
            w.u64(n).u64(0);
            let mut file = Vec::new();
            w.finish("Test", 3, &mut file).unwrap();
            let mut r = StateReader::open(&mut &file[..], "Test", 3).unwrap();
            let e = if f32s {
                r.f32s().map(|v| v.len())
            } else {
                r.f64s().map(|v| v.len())
            }
            .unwrap_err();
            assert!(
                matches!(&e, Error::StateFormat(m) if m.contains("array length exceeds payload")),
                "{n}: {e}"
            );
        }
    }
}
