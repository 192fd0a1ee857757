//! Checkpoint encoding of [`ParamBuf`]s: little-endian values behind a name/shape manifest.
//!
//! Record layout (all integers little-endian):
//!
//! | field | bytes |
//! |---|---|
//! | magic `CGNNPAR\0` | 8 |
//! | format version (1) | u32 |
//! | dtype name ("f32"/"f64") | u32 length + UTF-8 |
//! | entry count | u32 |
//! | per entry: name, rows, cols | u32 length + UTF-8, u64, u64 |
//! | value count | u64 |
//! | values in layout order | `count × T::BYTES` |
//!
//! Loading compares the manifest with the model's layout entry by entry, so a checkpoint of another
//! architecture fails with the first differing parameter named instead of loading garbage.

use super::error::{NnError, NnResult};
use super::params::{ParamBuf, ParamEntry};
use super::scalar::Scalar;

const PARAMS_MAGIC: &[u8; 8] = b"CGNNPAR\0";
const PARAMS_VERSION: u32 = 1;

/// Appends little-endian fields to a byte vector.
#[derive(Debug, Default)]
pub struct ByteWriter {
    buf: Vec<u8>,
}

impl ByteWriter {
    /// An empty writer.
    pub fn new() -> Self {
        Self::default()
    }
    /// The bytes written so far.
    pub fn into_bytes(self) -> Vec<u8> {
        self.buf
    }
    /// Raw bytes (magics).
    pub fn bytes(&mut self, b: &[u8]) {
        self.buf.extend_from_slice(b);
    }
    /// A `u32`.
    pub fn u32(&mut self, v: u32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// A `u64`.
    pub fn u64(&mut self, v: u64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// An `f64`.
    pub fn f64(&mut self, v: f64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// A length-prefixed UTF-8 string.
    pub fn str(&mut self, s: &str) {
        self.u32(u32::try_from(s.len()).expect("string longer than 4 GiB"));
        self.bytes(s.as_bytes());
    }
    /// Scalars, each little-endian.
    pub fn scalars<T: Scalar>(&mut self, values: &[T]) {
        self.buf.reserve(values.len() * T::BYTES);
        for &v in values {
            v.write_le(&mut self.buf);
        }
    }
}

/// Reads little-endian fields from a byte slice, turning a short read into [`NnError::Truncated`].
#[derive(Debug)]
pub struct ByteReader<'a> {
    rest: &'a [u8],
}

impl<'a> ByteReader<'a> {
    /// A reader over `bytes`.
    pub fn new(bytes: &'a [u8]) -> Self {
        Self { rest: bytes }
    }
    /// Bytes not read yet.
    pub fn remaining(&self) -> usize {
        self.rest.len()
    }
    /// Errors unless everything was read.
    pub fn finish(self) -> NnResult<()> {
        if self.rest.is_empty() {
            Ok(())
        } else {
            Err(NnError::TrailingBytes {
                count: self.rest.len(),
            })
        }
    }
    /// The next `n` raw bytes.
    pub fn take(&mut self, n: usize, what: &'static str) -> NnResult<&'a [u8]> {
        if self.rest.len() < n {
            return Err(NnError::Truncated { what });
        }
        let (head, tail) = self.rest.split_at(n);
        self.rest = tail;
        Ok(head)
    }
    /// Checks a magic.
    pub fn magic(&mut self, magic: &[u8], expected: &'static str) -> NnResult<()> {
        if self.rest.len() < magic.len() || &self.rest[..magic.len()] != magic {
            return Err(NnError::BadMagic { expected });
        }
        self.rest = &self.rest[magic.len()..];
        Ok(())
    }
    /// A `u32`.
    pub fn u32(&mut self, what: &'static str) -> NnResult<u32> {
        let b = self.take(4, what)?;
        Ok(u32::from_le_bytes(b.try_into().expect("4 bytes")))
    }
    /// A `u64`.
    pub fn u64(&mut self, what: &'static str) -> NnResult<u64> {
        let b = self.take(8, what)?;
        Ok(u64::from_le_bytes(b.try_into().expect("8 bytes")))
    }
    /// An `f64`.
    pub fn f64(&mut self, what: &'static str) -> NnResult<f64> {
        let b = self.take(8, what)?;
        Ok(f64::from_le_bytes(b.try_into().expect("8 bytes")))
    }
    /// A `u64` that must fit a `usize`.
    pub fn usize(&mut self, what: &'static str) -> NnResult<usize> {
        let v = self.u64(what)?;
        usize::try_from(v)
            .map_err(|_| NnError::Corrupt(format!("{what} {v} does not fit in memory")))
    }
    /// A length-prefixed UTF-8 string.
    pub fn str(&mut self, what: &'static str) -> NnResult<String> {
        let n = self.u32(what)? as usize;
        let b = self.take(n, what)?;
        String::from_utf8(b.to_vec()).map_err(|_| NnError::Corrupt(format!("{what} is not UTF-8")))
    }
    /// `dst.len()` scalars.
    pub fn scalars_into<T: Scalar>(&mut self, dst: &mut [T], what: &'static str) -> NnResult<()> {
        let b = self.take(dst.len() * T::BYTES, what)?;
        for (d, chunk) in dst.iter_mut().zip(b.chunks_exact(T::BYTES)) {
            *d = T::read_le(chunk);
        }
        Ok(())
    }
}

impl<T: Scalar> ParamBuf<T> {
    /// Appends this buffer as a self-describing record (see the module docs).
    pub fn write_record(&self, w: &mut ByteWriter) {
        w.bytes(PARAMS_MAGIC);
        w.u32(PARAMS_VERSION);
        w.str(T::DTYPE);
        let entries = self.layout().entries();
        w.u32(u32::try_from(entries.len()).expect("more than 2^32 parameters"));
        for e in entries {
            w.str(&e.name);
            w.u64(e.rows as u64);
            w.u64(e.cols as u64);
        }
        w.u64(self.len() as u64);
        w.scalars(self.as_slice());
    }

    /// Reads a record written by [`Self::write_record`] into this buffer, checking dtype and manifest first.
    ///
    /// On error `self` is unchanged.
    pub fn read_record(&mut self, r: &mut ByteReader<'_>) -> NnResult<()> {
        r.magic(PARAMS_MAGIC, "parameter buffer")?;
        let version = r.u32("format version")?;
        if version != PARAMS_VERSION {
            return Err(NnError::UnsupportedVersion {
                what: "parameter buffer",
                found: version,
                supported: PARAMS_VERSION,
            });
        }
        let dtype = r.str("dtype")?;
        if dtype != T::DTYPE {
            return Err(NnError::DtypeMismatch {
                expected: T::DTYPE.to_string(),
                found: dtype,
            });
        }
        let count = r.u32("entry count")? as usize;
        let expected = self.layout().entries();
        // Read the whole manifest before comparing so that a count mismatch is reported as such, not as a
        // confusing per-entry difference.
        let mut found = Vec::with_capacity(count.min(expected.len() + 1));
        let mut offset = 0usize;
        for _ in 0..count {
            let name = r.str("parameter name")?;
            let rows = r.usize("parameter rows")?;
            let cols = r.usize("parameter cols")?;
            found.push(ParamEntry {
                name,
                rows,
                cols,
                offset,
            });
            offset = rows
                .checked_mul(cols)
                .and_then(|n| offset.checked_add(n))
                .ok_or_else(|| NnError::Corrupt("parameter sizes overflow".into()))?;
        }
        if count != expected.len() {
            return Err(NnError::EntryCountMismatch {
                expected: expected.len(),
                found: count,
            });
        }
        for (index, (e, f)) in expected.iter().zip(&found).enumerate() {
            if e.name != f.name || e.rows != f.rows || e.cols != f.cols {
                return Err(NnError::EntryMismatch {
                    index,
                    expected: e.describe(),
                    found: f.describe(),
                });
            }
        }
        let n = r.usize("value count")?;
        if n != offset || n != self.len() {
            return Err(NnError::Corrupt(format!(
                "value count {n} does not match the manifest ({offset})"
            )));
        }
        // Decode into a temporary so a truncated record leaves `self` untouched.
        let mut values = vec![T::ZERO; n];
        r.scalars_into(&mut values, "parameter values")?;
        self.as_mut_slice().copy_from_slice(&values);
        Ok(())
    }

    /// This buffer as a standalone checkpoint record.
    pub fn to_bytes(&self) -> Vec<u8> {
        record_bytes(|w| self.write_record(w))
    }

    /// Loads a record produced by [`Self::to_bytes`]; errors on any manifest difference or trailing bytes.
    pub fn load_bytes(&mut self, bytes: &[u8]) -> NnResult<()> {
        load_record(self, bytes, Self::read_record)
    }
}

/// The bytes of one standalone record written by `write`.
pub fn record_bytes(write: impl FnOnce(&mut ByteWriter)) -> Vec<u8> {
    let mut w = ByteWriter::new();
    write(&mut w);
    w.into_bytes()
}

/// Reads a standalone record (nothing may follow it) into a copy of `target` and keeps the copy only if the
/// whole record decoded, so on error `target` is unchanged.
pub fn load_record<S: Clone>(
    target: &mut S,
    bytes: &[u8],
    read: impl FnOnce(&mut S, &mut ByteReader<'_>) -> NnResult<()>,
) -> NnResult<()> {
    let mut r = ByteReader::new(bytes);
    let mut copy = target.clone();
    read(&mut copy, &mut r)?;
    r.finish()?;
    *target = copy;
    Ok(())
}
