//! Checkpoint files: a magic number, a format version, the payload's length
//! and checksum, then the payload (bincode). Writes are atomic: a temporary
//! file beside the target is written, flushed and synced, then renamed over
//! it, so a crash mid-write leaves the previous checkpoint intact. Reading
//! checks everything before anything is handed back. The encoding lives here
//! alone, so the format can change in one place.

use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::{Error, Result};

/// The first bytes of every checkpoint.
pub const MAGIC: [u8; 8] = *b"HORDECK\x01";
/// The format version this build writes and reads.
pub const VERSION: u32 = 2;
const HEADER: usize = 8 + 4 + 8 + 8;

/// FNV-1a, 64-bit: a checksum stable across platforms and Rust versions.
fn checksum(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

fn corrupt(path: &Path, why: impl Into<String>) -> Error {
    Error::Checkpoint {
        path: path.to_path_buf(),
        why: why.into(),
    }
}

/// Writes `value` to `path` atomically.
pub fn save<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let payload = bincode::serde::encode_to_vec(value, bincode::config::standard())
        .map_err(|e| corrupt(path, format!("could not encode: {e}")))?;
    let mut header = Vec::with_capacity(HEADER);
    header.extend_from_slice(&MAGIC);
    header.extend_from_slice(&VERSION.to_le_bytes());
    header.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    header.extend_from_slice(&checksum(&payload).to_le_bytes());
    let tmp = temporary(path);
    let io = |source| Error::Io {
        path: tmp.clone(),
        source,
    };
    let write = || -> std::io::Result<()> {
        let mut f = File::create(&tmp)?;
        f.write_all(&header)?;
        f.write_all(&payload)?;
        f.flush()?;
        f.sync_all()
    };
    if let Err(e) = write() {
        let _ = fs::remove_file(&tmp);
        return Err(io(e));
    }
    fs::rename(&tmp, path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        // Make the rename itself durable where the platform allows it.
        if let Ok(d) = File::open(dir) {
            let _ = d.sync_all();
        }
    }
    Ok(())
}

/// Reads a checkpoint written by [`save`], checking magic, version, length and checksum.
pub fn load<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let bytes = fs::read(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    decode(path, &bytes)
}

/// [`load`] on bytes already read; `path` names them in errors.
pub fn decode<T: DeserializeOwned>(path: &Path, bytes: &[u8]) -> Result<T> {
    if bytes.len() < HEADER {
        return Err(corrupt(
            path,
            format!("{} bytes is too short for a checkpoint", bytes.len()),
        ));
    }
    if bytes[..8] != MAGIC {
        return Err(corrupt(path, "not a horde checkpoint (bad magic number)"));
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
    if version != VERSION {
        return Err(corrupt(
            path,
            format!("format version {version}, this build reads version {VERSION}"),
        ));
    }
    let len = u64::from_le_bytes(bytes[12..20].try_into().expect("8 bytes"));
    let sum = u64::from_le_bytes(bytes[20..28].try_into().expect("8 bytes"));
    let payload = &bytes[HEADER..];
    if payload.len() as u64 != len {
        return Err(corrupt(
            path,
            format!(
                "truncated or padded: {} payload bytes, the header says {len}",
                payload.len()
            ),
        ));
    }
    if checksum(payload) != sum {
        return Err(corrupt(path, "checksum mismatch: the file is corrupt"));
    }
    let (value, used) = bincode::serde::decode_from_slice(payload, bincode::config::standard())
        .map_err(|e| corrupt(path, format!("could not decode: {e}")))?;
    if used != payload.len() {
        return Err(corrupt(path, "trailing bytes after the payload"));
    }
    Ok(value)
}

fn temporary(path: &Path) -> PathBuf {
    let mut name = path
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    name.push(".tmp");
    path.with_file_name(name)
}

/// Serde helpers for large f32 arrays: stored as one little-endian byte
/// string, so that reading allocates each array once, at its exact size.
pub(crate) mod f32s {
    use serde::de::{Error, Visitor};
    use serde::{Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &[f32], s: S) -> Result<S::Ok, S::Error> {
        let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
        s.serialize_bytes(&bytes)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f32>, D::Error> {
        struct Floats;
        impl Visitor<'_> for Floats {
            type Value = Vec<f32>;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a byte string of little-endian f32")
            }
            fn visit_bytes<E: Error>(self, b: &[u8]) -> Result<Vec<f32>, E> {
                if !b.len().is_multiple_of(4) {
                    return Err(E::custom(
                        "a float array whose length is not a multiple of 4",
                    ));
                }
                Ok(b.chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect())
            }
        }
        d.deserialize_bytes(Floats)
    }
}
