//! The checkpoint container: a JSON header and named binary sections, each guarded by a CRC32.
//!
//! Layout (integers little-endian):
//!
//! ```text
//! magic        8 bytes  "CGCKPT\r\n"
//! version      u32      CHECKPOINT_FORMAT_VERSION
//! sections     u32      number of named sections
//! header       u64 length, u32 CRC32, JSON bytes of CheckpointHeader
//! section × n  u32 name length, name (UTF-8), u64 data length, u32 CRC32 of name and data, data
//! ```
//!
//! The section count up front makes a file cut at a section boundary detectably short, and the magic's CR LF
//! catches a file mangled by newline conversion. The container knows nothing of what sections hold: the
//! training loop stores its parameters, optimiser state, normalisers and RNG states as it sees fit.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::atomic_file::write_atomic;

/// Identifies a checkpoint file.
pub const CHECKPOINT_MAGIC: [u8; 8] = *b"CGCKPT\r\n";

/// The only version this build writes and reads; bump it whenever the layout or the header changes.
pub const CHECKPOINT_FORMAT_VERSION: u32 = 1;

/// Where in training a checkpoint was taken and under which config.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointHeader {
    pub format_version: u32,
    /// PPO iterations completed.
    pub iteration: u64,
    /// Environment steps taken, over all environments.
    pub global_step: u64,
    /// `TrainConfig::config_hash` of the run's resolved config.
    pub config_hash: String,
}

/// A checkpoint in memory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Checkpoint {
    pub header: CheckpointHeader,
    pub sections: BTreeMap<String, Vec<u8>>,
}

/// What is wrong with the bytes of a checkpoint.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FormatError {
    #[error("not a checkpoint (bad magic number)")]
    BadMagic,
    #[error("format version {found} is not supported (this build reads version {supported})")]
    UnknownVersion { found: u32, supported: u32 },
    #[error("truncated: the file ends inside {what}")]
    Truncated { what: String },
    #[error("CRC mismatch in {section} (stored {stored:08x}, computed {computed:08x})")]
    CrcMismatch {
        section: String,
        stored: u32,
        computed: u32,
    },
    #[error("bad header: {0}")]
    Header(String),
    #[error("bad section name: {0}")]
    SectionName(String),
    #[error("section {0:?} appears twice")]
    DuplicateSection(String),
    #[error("{0} unexpected bytes after the last section")]
    TrailingBytes(usize),
}

/// Why a checkpoint could not be saved, loaded or read.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("checkpoint {} does not exist", path.display())]
    NotFound { path: PathBuf },
    #[error("cannot {action} checkpoint {}", path.display())]
    Io {
        action: &'static str,
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("checkpoint {}", path.display())]
    Format { path: PathBuf, source: FormatError },
    #[error("checkpoint has no section {name:?} (it has: {available})")]
    MissingSection { name: String, available: String },
}

impl Checkpoint {
    /// An empty checkpoint for the given point in training.
    pub fn new(iteration: u64, global_step: u64, config_hash: impl Into<String>) -> Checkpoint {
        Checkpoint {
            header: CheckpointHeader {
                format_version: CHECKPOINT_FORMAT_VERSION,
                iteration,
                global_step,
                config_hash: config_hash.into(),
            },
            sections: BTreeMap::new(),
        }
    }

    /// Adds or replaces a section.
    pub fn insert(&mut self, name: impl Into<String>, data: Vec<u8>) -> &mut Checkpoint {
        self.sections.insert(name.into(), data);
        self
    }

    /// The bytes of section `name`, or an error listing the sections there are.
    pub fn section(&self, name: &str) -> Result<&[u8], CheckpointError> {
        self.sections
            .get(name)
            .map(Vec::as_slice)
            .ok_or_else(|| CheckpointError::MissingSection {
                name: name.to_string(),
                available: self.sections.keys().cloned().collect::<Vec<_>>().join(", "),
            })
    }

    /// The file contents.
    pub fn to_bytes(&self) -> Vec<u8> {
        let header = serde_json::to_vec(&self.header).expect("the header always serialises");
        let mut out = Vec::new();
        out.extend_from_slice(&CHECKPOINT_MAGIC);
        out.extend_from_slice(&CHECKPOINT_FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&u32_len(self.sections.len()).to_le_bytes());
        out.extend_from_slice(&(header.len() as u64).to_le_bytes());
        out.extend_from_slice(&crc32fast::hash(&header).to_le_bytes());
        out.extend_from_slice(&header);
        for (name, data) in &self.sections {
            out.extend_from_slice(&u32_len(name.len()).to_le_bytes());
            out.extend_from_slice(name.as_bytes());
            out.extend_from_slice(&(data.len() as u64).to_le_bytes());
            out.extend_from_slice(&section_crc(name.as_bytes(), data).to_le_bytes());
            out.extend_from_slice(data);
        }
        out
    }

    /// Parses file contents, checking the magic, the version, every length and every CRC.
    pub fn from_bytes(bytes: &[u8]) -> Result<Checkpoint, FormatError> {
        let mut input = Input { bytes, offset: 0 };
        let magic = input.take_prefix(CHECKPOINT_MAGIC.len());
        if !CHECKPOINT_MAGIC.starts_with(magic) {
            return Err(FormatError::BadMagic);
        }
        if magic.len() < CHECKPOINT_MAGIC.len() {
            return Err(truncated("the magic number"));
        }
        let version = input.u32("the format version")?;
        if version != CHECKPOINT_FORMAT_VERSION {
            return Err(FormatError::UnknownVersion {
                found: version,
                supported: CHECKPOINT_FORMAT_VERSION,
            });
        }
        let count = input.u32("the section count")?;

        let header_len = input.u64("the header length")?;
        let stored = input.u32("the header CRC")?;
        let header_bytes = input.take(header_len, "the header")?;
        check_crc("the header", stored, crc32fast::hash(header_bytes))?;
        let header: CheckpointHeader = serde_json::from_slice(header_bytes)
            .map_err(|error| FormatError::Header(error.to_string()))?;
        if header.format_version != version {
            return Err(FormatError::Header(format!(
                "format_version {} disagrees with the file's version {version}",
                header.format_version
            )));
        }

        let mut sections = BTreeMap::new();
        for index in 0..count {
            let place = format!("section {} of {count}", index + 1);
            let name_len = input.u32(&format!("the name length of {place}"))?;
            let name_bytes = input.take(u64::from(name_len), &format!("the name of {place}"))?;
            let data_len = input.u64(&format!("the data length of {place}"))?;
            let stored = input.u32(&format!("the CRC of {place}"))?;
            // The name is shown lossily until the CRC has vouched for it.
            let shown = String::from_utf8_lossy(name_bytes).into_owned();
            let data = input.take(data_len, &format!("the data of section {shown:?}"))?;
            check_crc(
                &format!("section {shown:?}"),
                stored,
                section_crc(name_bytes, data),
            )?;
            let name = String::from_utf8(name_bytes.to_vec())
                .map_err(|_| FormatError::SectionName(format!("{shown:?} is not UTF-8")))?;
            if sections.insert(name.clone(), data.to_vec()).is_some() {
                return Err(FormatError::DuplicateSection(name));
            }
        }
        match input.remaining() {
            0 => Ok(Checkpoint { header, sections }),
            extra => Err(FormatError::TrailingBytes(extra)),
        }
    }

    /// Writes the checkpoint so that `path` always holds a complete checkpoint: the old one until the new one
    /// is fully on disk (see `atomic_file`). A crash mid-write leaves at most a stray `<path>.tmp`.
    pub fn save_atomic(&self, path: impl AsRef<Path>) -> Result<(), CheckpointError> {
        let path = path.as_ref();
        write_atomic(path, &self.to_bytes()).map_err(|source| CheckpointError::Io {
            action: "write",
            path: path.to_path_buf(),
            source,
        })
    }

    /// Reads and checks a checkpoint file.
    pub fn load(path: impl AsRef<Path>) -> Result<Checkpoint, CheckpointError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| match source.kind() {
            std::io::ErrorKind::NotFound => CheckpointError::NotFound {
                path: path.to_path_buf(),
            },
            _ => CheckpointError::Io {
                action: "read",
                path: path.to_path_buf(),
                source,
            },
        })?;
        Checkpoint::from_bytes(&bytes).map_err(|source| CheckpointError::Format {
            path: path.to_path_buf(),
            source,
        })
    }
}

fn u32_len(len: usize) -> u32 {
    u32::try_from(len).expect("section names and counts fit in u32")
}

/// The CRC covers the name too, so a flipped bit in a name cannot silently rename a section.
fn section_crc(name: &[u8], data: &[u8]) -> u32 {
    let mut hasher = crc32fast::Hasher::new();
    hasher.update(name);
    hasher.update(data);
    hasher.finalize()
}

fn check_crc(section: &str, stored: u32, computed: u32) -> Result<(), FormatError> {
    if stored == computed {
        Ok(())
    } else {
        Err(FormatError::CrcMismatch {
            section: section.to_string(),
            stored,
            computed,
        })
    }
}

fn truncated(what: &str) -> FormatError {
    FormatError::Truncated {
        what: what.to_string(),
    }
}

/// A cursor that turns running out of bytes into a `Truncated` error naming the field being read.
struct Input<'a> {
    bytes: &'a [u8],
    offset: usize,
}

impl<'a> Input<'a> {
    fn remaining(&self) -> usize {
        self.bytes.len() - self.offset
    }

    /// Up to `len` bytes: whatever is there.
    fn take_prefix(&mut self, len: usize) -> &'a [u8] {
        let end = (self.offset + len).min(self.bytes.len());
        let out = &self.bytes[self.offset..end];
        self.offset = end;
        out
    }

    /// Exactly `len` bytes. Lengths are checked against what is left before anything is allocated, so a
    /// corrupt length cannot ask for gigabytes.
    fn take(&mut self, len: u64, what: &str) -> Result<&'a [u8], FormatError> {
        match usize::try_from(len) {
            Ok(len) if len <= self.remaining() => Ok(self.take_prefix(len)),
            _ => Err(truncated(what)),
        }
    }

    fn u32(&mut self, what: &str) -> Result<u32, FormatError> {
        let bytes = self.take(4, what)?;
        Ok(u32::from_le_bytes(bytes.try_into().expect("took 4 bytes")))
    }

    fn u64(&mut self, what: &str) -> Result<u64, FormatError> {
        let bytes = self.take(8, what)?;
        Ok(u64::from_le_bytes(bytes.try_into().expect("took 8 bytes")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::run::atomic_file::tmp_path;

    fn sample() -> Checkpoint {
        let mut checkpoint = Checkpoint::new(40, 81_920, "0badc0de");
        checkpoint
            .insert("policy", (0..=255u8).collect())
            .insert("optimizer", vec![7; 1000])
            .insert("empty", Vec::new());
        checkpoint
    }

    fn format_error(bytes: &[u8]) -> FormatError {
        Checkpoint::from_bytes(bytes).unwrap_err()
    }

    #[test]
    fn bytes_round_trip() {
        let checkpoint = sample();
        let bytes = checkpoint.to_bytes();
        assert_eq!(&bytes[..8], b"CGCKPT\r\n");
        assert_eq!(Checkpoint::from_bytes(&bytes).unwrap(), checkpoint);
        let empty = Checkpoint::new(0, 0, "");
        assert_eq!(Checkpoint::from_bytes(&empty.to_bytes()).unwrap(), empty);
    }

    #[test]
    fn files_round_trip_and_sections_are_looked_up_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("latest.ckpt");
        sample().save_atomic(&path).unwrap();
        let loaded = Checkpoint::load(&path).unwrap();
        assert_eq!(loaded, sample());
        assert_eq!(loaded.section("optimizer").unwrap(), &[7; 1000][..]);
        let error = loaded.section("normalizer").unwrap_err().to_string();
        assert_eq!(
            error,
            "checkpoint has no section \"normalizer\" (it has: empty, optimizer, policy)"
        );
        assert!(!tmp_path(&path).exists());
    }

    #[test]
    fn a_missing_file_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("gone.ckpt");
        let error = Checkpoint::load(&path).unwrap_err();
        assert!(matches!(error, CheckpointError::NotFound { .. }));
        assert!(error.to_string().contains("gone.ckpt does not exist"));
    }

    #[test]
    fn a_foreign_file_has_a_bad_magic_number() {
        assert_eq!(
            format_error(b"{\"not\": \"a checkpoint\"}"),
            FormatError::BadMagic
        );
        let mut bytes = sample().to_bytes();
        bytes[6] = b'\n';
        assert_eq!(format_error(&bytes), FormatError::BadMagic);
    }

    #[test]
    fn an_unknown_version_is_reported_with_the_supported_one() {
        let mut bytes = sample().to_bytes();
        bytes[8..12].copy_from_slice(&2u32.to_le_bytes());
        let error = format_error(&bytes);
        assert_eq!(
            error,
            FormatError::UnknownVersion {
                found: 2,
                supported: CHECKPOINT_FORMAT_VERSION
            }
        );
        assert!(error.to_string().contains("version 2 is not supported"));
    }

    #[test]
    fn every_truncation_is_detected() {
        let bytes = sample().to_bytes();
        for len in 0..bytes.len() {
            match format_error(&bytes[..len]) {
                FormatError::Truncated { .. } => {}
                other => panic!("cut at {len} of {}: {other:?}", bytes.len()),
            }
        }
        // A cut at a section boundary still falls short of the section count.
        let mut short = Checkpoint::new(1, 2, "h");
        short.insert("a", vec![1, 2, 3]).insert("b", vec![4]);
        let bytes = short.to_bytes();
        let cut = bytes.len() - (4 + 1 + 8 + 4 + 1);
        assert_eq!(
            format_error(&bytes[..cut]),
            FormatError::Truncated {
                what: "the name length of section 2 of 2".into()
            }
        );
    }

    #[test]
    fn corruption_names_the_section() {
        let checkpoint = sample();
        let bytes = checkpoint.to_bytes();
        let last = bytes.len() - 1;
        let mut corrupt = bytes.clone();
        corrupt[last] ^= 0x10;
        match format_error(&corrupt) {
            FormatError::CrcMismatch { section, .. } => assert_eq!(section, "section \"policy\""),
            other => panic!("{other:?}"),
        }
        let header_start = 8 + 4 + 4 + 8 + 4;
        let mut corrupt = bytes.clone();
        corrupt[header_start + 3] ^= 0x01;
        let error = format_error(&corrupt);
        assert!(
            matches!(&error, FormatError::CrcMismatch { section, .. } if section == "the header")
        );
        assert!(error.to_string().starts_with("CRC mismatch in the header"));
    }

    #[test]
    fn trailing_bytes_are_rejected() {
        let mut bytes = sample().to_bytes();
        bytes.extend_from_slice(b"xx");
        assert_eq!(format_error(&bytes), FormatError::TrailingBytes(2));
    }

    #[test]
    fn load_errors_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.ckpt");
        std::fs::write(&path, b"CGCK").unwrap();
        let error = Checkpoint::load(&path).unwrap_err();
        assert!(error.to_string().ends_with("bad.ckpt"), "{error}");
        // The cause is the source, not part of the message: `{:#}` (or ErrorChain) appends it once.
        let message = crate::error_chain::ErrorChain(&error).to_string();
        assert!(
            message.ends_with("bad.ckpt: truncated: the file ends inside the magic number"),
            "{message}"
        );
    }

    #[test]
    fn a_crash_mid_write_never_destroys_the_previous_checkpoint() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("latest.ckpt");
        let good = sample();
        good.save_atomic(&path).unwrap();

        // A crash after part of the next checkpoint reached the scratch file: the target is untouched.
        let mut next = Checkpoint::new(50, 102_400, "0badc0de");
        next.insert("policy", vec![9; 4096]);
        let next_bytes = next.to_bytes();
        std::fs::write(tmp_path(&path), &next_bytes[..next_bytes.len() / 2]).unwrap();
        assert_eq!(Checkpoint::load(&path).unwrap(), good);

        // The next save simply overwrites the leftover scratch file.
        next.save_atomic(&path).unwrap();
        assert_eq!(Checkpoint::load(&path).unwrap(), next);
        assert!(!tmp_path(&path).exists());
    }

    #[test]
    fn a_failed_write_leaves_the_target_alone() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("latest.ckpt");
        let good = sample();
        good.save_atomic(&path).unwrap();
        // A directory where the scratch file should go makes the write fail before the rename.
        std::fs::create_dir(tmp_path(&path)).unwrap();
        let error = Checkpoint::new(99, 0, "x").save_atomic(&path).unwrap_err();
        assert!(matches!(
            error,
            CheckpointError::Io {
                action: "write",
                ..
            }
        ));
        assert_eq!(Checkpoint::load(&path).unwrap(), good);
    }
}
