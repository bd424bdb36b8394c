//! Checkpoint files: a header (magic number, format version, the payload's
//! length and checksum), then the payload, a sequence of bincode values and
//! raw float arrays (a u64 count, then the f32s little-endian: the weights,
//! written from where they lie and read straight back into place).
//!
//! Writes are atomic: a temporary file beside the target is written through a
//! hashing writer, the header's length and checksum are filled in at the end,
//! the file is synced and then renamed over the target, so a crash mid-write
//! leaves the previous checkpoint intact. Nothing is buffered whole: a
//! [`Writer`] streams each value to the file as it is encoded.
//!
//! Reading checks everything before anything is decoded: [`Reader::open`]
//! checks the header, then streams the payload through the checksum with a
//! fixed buffer. Values are then decoded one at a time from the file, each
//! with an allocation budget derived from the bytes left, so a damaged length
//! inside a payload whose checksum was forged is an error, never an attempt to
//! allocate terabytes. The encoding lives here alone, so the format can change
//! in one place.
//!
//! [`to_bytes`] and [`from_bytes`] give user-written demons and controllers
//! the same encoding for their own state (see
//! [`Demon::save_state`](crate::horde::Demon::save_state)).

use std::fs::{self, File};
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use bincode::de::{Decoder, DecoderImpl};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::{Error, Result};

/// The first bytes of every checkpoint.
pub const MAGIC: [u8; 8] = *b"HORDECK\x01";
/// The format version this build writes and reads.
pub const VERSION: u32 = 5;
/// Bytes before the payload: magic, version, payload length, payload checksum.
pub const HEADER: usize = 8 + 4 + 8 + 8;
/// Buffer size of the streaming reads and writes.
const BUFFER: usize = 64 << 10;

/// The payload's checksum: XXH3, 64-bit (`xxhash-rust`), stable across
/// platforms and Rust versions and far faster than the disk.
type Checksum = xxhash_rust::xxh3::Xxh3;

/// The checksum of `bytes`, as a checkpoint's header holds it for its payload.
pub fn checksum(bytes: &[u8]) -> u64 {
    xxhash_rust::xxh3::xxh3_64(bytes)
}

fn corrupt(path: &Path, why: impl Into<String>) -> Error {
    Error::Checkpoint {
        path: path.to_path_buf(),
        why: why.into(),
    }
}

fn io_error(path: &Path) -> impl Fn(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn config() -> bincode::config::Configuration {
    bincode::config::standard()
}

/// The file a checkpoint is written to before it is renamed over `path`.
pub fn temporary(path: &Path) -> PathBuf {
    let mut name = path
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    name.push(".tmp");
    path.with_file_name(name)
}

/// A writer that counts and checksums the payload on its way to the file.
struct Hashing {
    file: BufWriter<File>,
    len: u64,
    sum: Checksum,
}

impl Write for Hashing {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.file.write(buf)?;
        self.sum.update(&buf[..n]);
        self.len += n as u64;
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

/// Writes a checkpoint value by value; [`finish`](Self::finish) makes it
/// the file at `path`. Dropped unfinished, it removes its temporary file and
/// leaves `path` as it was.
pub struct Writer {
    path: PathBuf,
    tmp: PathBuf,
    out: Option<Hashing>,
}

impl Writer {
    /// Starts a checkpoint for `path` (written to a temporary file beside it).
    pub fn create(path: impl AsRef<Path>) -> Result<Writer> {
        let path = path.as_ref().to_path_buf();
        let tmp = temporary(&path);
        let file = File::create(&tmp).map_err(io_error(&tmp))?;
        let mut w = Writer {
            path,
            out: Some(Hashing {
                file: BufWriter::with_capacity(BUFFER, file),
                len: 0,
                sum: Checksum::new(),
            }),
            tmp,
        };
        // The length and checksum are filled in by `finish`.
        let mut header = [0u8; HEADER];
        header[..8].copy_from_slice(&MAGIC);
        header[8..12].copy_from_slice(&VERSION.to_le_bytes());
        let out = w.out.as_mut().expect("open until finished");
        out.file.write_all(&header).map_err(io_error(&w.tmp))?;
        Ok(w)
    }

    /// Encodes `value` onto the end of the payload.
    pub fn put<T: Serialize + ?Sized>(&mut self, value: &T) -> Result<()> {
        let out = self.out.as_mut().expect("open until finished");
        bincode::serde::encode_into_std_write(value, out, config()).map_err(|e| match e {
            bincode::error::EncodeError::Io { inner, .. } => Error::Io {
                path: self.tmp.clone(),
                source: inner,
            },
            e => corrupt(&self.path, format!("could not encode: {e}")),
        })?;
        Ok(())
    }

    /// Writes `floats` raw onto the end of the payload: their count, then
    /// their little-endian bytes, with no copy on a little-endian machine.
    pub fn put_floats(&mut self, floats: &[f32]) -> Result<()> {
        let out = self.out.as_mut().expect("open until finished");
        let count = floats.len() as u64;
        let written = out.write_all(&count.to_le_bytes()).and_then(|()| {
            #[cfg(target_endian = "little")]
            {
                out.write_all(bytemuck::cast_slice(floats))
            }
            #[cfg(not(target_endian = "little"))]
            {
                floats
                    .iter()
                    .try_for_each(|x| out.write_all(&x.to_le_bytes()))
            }
        });
        written.map_err(io_error(&self.tmp))
    }

    /// Bytes of payload written so far.
    pub fn payload_len(&self) -> u64 {
        self.out.as_ref().map_or(0, |o| o.len)
    }

    /// Completes the header, syncs the file and renames it over the target.
    pub fn finish(mut self) -> Result<()> {
        let out = self.out.take().expect("open until finished");
        let (len, sum) = (out.len, out.sum.digest());
        let tmp = self.tmp.clone();
        let seal = || -> std::io::Result<()> {
            let mut f = out.file.into_inner().map_err(|e| e.into_error())?;
            f.seek(SeekFrom::Start(12))?;
            f.write_all(&len.to_le_bytes())?;
            f.write_all(&sum.to_le_bytes())?;
            f.flush()?;
            f.sync_all()
        };
        if let Err(e) = seal() {
            let _ = fs::remove_file(&tmp);
            return Err(io_error(&tmp)(e));
        }
        if let Err(e) = fs::rename(&tmp, &self.path) {
            let _ = fs::remove_file(&tmp);
            return Err(io_error(&self.path)(e));
        }
        if let Some(dir) = self.path.parent().filter(|d| !d.as_os_str().is_empty()) {
            // Make the rename itself durable where the platform allows it.
            if let Ok(d) = File::open(dir) {
                let _ = d.sync_all();
            }
        }
        Ok(())
    }
}

impl Drop for Writer {
    fn drop(&mut self) {
        if self.out.take().is_some() {
            let _ = fs::remove_file(&self.tmp);
        }
    }
}

/// The payload of an open checkpoint, read through a fixed buffer and never past its end.
struct Payload {
    file: BufReader<File>,
    left: u64,
}

impl bincode::de::read::Reader for Payload {
    fn read(&mut self, bytes: &mut [u8]) -> Result<(), bincode::error::DecodeError> {
        if bytes.len() as u64 > self.left {
            return Err(bincode::error::DecodeError::UnexpectedEnd {
                additional: bytes.len() - self.left as usize,
            });
        }
        self.file
            .read_exact(bytes)
            .map_err(|inner| bincode::error::DecodeError::Io {
                inner,
                additional: bytes.len(),
            })?;
        self.left -= bytes.len() as u64;
        Ok(())
    }
}

/// Reads a checkpoint value by value, after [`open`](Self::open) has checked it whole.
///
/// The file is read through the one handle opened here. Checkpoints are
/// replaced by renaming a new file over the old, which never changes an open
/// file's contents, so the bytes decoded are the bytes whose checksum was checked.
pub struct Reader {
    path: PathBuf,
    payload: Payload,
    len: u64,
}

impl Reader {
    /// Opens `path` and checks its magic number, version, length and checksum
    /// (streaming, with a fixed buffer); nothing is decoded yet.
    pub fn open(path: impl AsRef<Path>) -> Result<Reader> {
        let path = path.as_ref().to_path_buf();
        let file = File::open(&path).map_err(io_error(&path))?;
        let size = file.metadata().map_err(io_error(&path))?.len();
        let mut file = BufReader::with_capacity(BUFFER, file);
        let mut header = [0u8; HEADER];
        let got = read_up_to(&mut file, &mut header).map_err(io_error(&path))?;
        check_header(&path, &header[..got], size)?;
        let len = size - HEADER as u64;
        let want = u64::from_le_bytes(header[20..28].try_into().expect("8 bytes"));
        let mut sum = Checksum::new();
        let mut buf = vec![0u8; BUFFER];
        loop {
            let n = file.read(&mut buf).map_err(io_error(&path))?;
            if n == 0 {
                break;
            }
            sum.update(&buf[..n]);
        }
        if sum.digest() != want {
            return Err(corrupt(&path, "checksum mismatch: the file is corrupt"));
        }
        let mut r = Reader {
            path,
            payload: Payload { file, left: 0 },
            len,
        };
        r.rewind()?;
        Ok(r)
    }

    /// The file being read.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Goes back to the first value of the payload.
    pub fn rewind(&mut self) -> Result<()> {
        self.payload
            .file
            .seek(SeekFrom::Start(HEADER as u64))
            .map_err(io_error(&self.path))?;
        self.payload.left = self.len;
        Ok(())
    }

    /// Decodes the next value.
    pub fn take<T: DeserializeOwned>(&mut self) -> Result<T> {
        let budget = self.payload.left;
        decode_limited(&mut self.payload, budget)
            .map_err(|e| corrupt(&self.path, format!("could not decode: {e}")))
    }

    /// Reads the count of a raw float array ([`Writer::put_floats`]) and
    /// checks it is `expected`.
    fn float_count(&mut self, expected: usize) -> Result<u64> {
        let mut bytes = [0u8; 8];
        self.read_exact(&mut bytes)?;
        let count = u64::from_le_bytes(bytes);
        if count != expected as u64 || count.saturating_mul(4) > self.payload.left {
            return Err(corrupt(
                &self.path,
                format!("a float array of {count} where this horde has {expected}"),
            ));
        }
        Ok(count)
    }

    /// Skips a raw float array of `expected` floats (checking its count).
    pub fn skip_floats(&mut self, expected: usize) -> Result<()> {
        let bytes = self.float_count(expected)? * 4;
        self.payload
            .file
            .seek_relative(bytes as i64)
            .map_err(io_error(&self.path))?;
        self.payload.left -= bytes;
        Ok(())
    }

    /// Reads a raw float array straight into `out`, which it must fill.
    pub fn read_floats(&mut self, out: &mut [f32]) -> Result<()> {
        self.float_count(out.len())?;
        self.read_exact(bytemuck::cast_slice_mut(out))?;
        #[cfg(not(target_endian = "little"))]
        for x in out.iter_mut() {
            *x = f32::from_bits(u32::from_le(x.to_bits()));
        }
        Ok(())
    }

    fn read_exact(&mut self, out: &mut [u8]) -> Result<()> {
        bincode::de::read::Reader::read(&mut self.payload, out)
            .map_err(|e| corrupt(&self.path, format!("could not read: {e}")))
    }

    /// Checks the whole payload has been decoded.
    pub fn finish(&self) -> Result<()> {
        if self.payload.left == 0 {
            Ok(())
        } else {
            Err(corrupt(
                &self.path,
                format!("{} bytes left over after the payload", self.payload.left),
            ))
        }
    }
}

/// Reads until `buf` is full or the file ends; returns the bytes read.
fn read_up_to(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

/// Checks a header (`bytes`, possibly short) of a file of `size` bytes.
fn check_header(path: &Path, bytes: &[u8], size: u64) -> Result<()> {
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
    let have = size - HEADER as u64;
    if have != len {
        return Err(corrupt(
            path,
            format!("truncated or padded: {have} payload bytes, the header says {len}"),
        ));
    }
    Ok(())
}

/// Decodes one value from `reader`, claiming at most 8 bytes of memory per
/// byte left in the input (no encoded value of this crate expands more: a
/// one-byte integer decodes to at most 8), so that a damaged length fails
/// instead of allocating.
fn decode_limited<T: DeserializeOwned, R: bincode::de::read::Reader>(
    reader: R,
    left: u64,
) -> Result<T, bincode::error::DecodeError> {
    let budget = usize::try_from(left)
        .unwrap_or(usize::MAX)
        .saturating_mul(8)
        .saturating_add(64);
    let cfg = config().with_limit::<{ usize::MAX }>();
    let mut decoder = DecoderImpl::new(reader, cfg, ());
    // The limit is a constant; claiming all but `budget` of it up front leaves
    // exactly `budget` for this value.
    decoder.claim_bytes_read(usize::MAX - budget)?;
    let bincode::serde::Compat(value) =
        <bincode::serde::Compat<T> as bincode::Decode<()>>::decode(&mut decoder)?;
    Ok(value)
}

/// What a checkpoint file holds; it comes first in the payload.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub(crate) enum Contents {
    /// A horde ([`Horde::save_checkpoint`](crate::Horde::save_checkpoint)).
    Horde,
    /// An agent: its controller, then its horde.
    Agent,
}

impl Contents {
    /// Reads the first value of a checkpoint and checks it is `self`.
    pub(crate) fn expect(self, r: &mut Reader) -> Result<()> {
        let got: Contents = r.take()?;
        if got == self {
            return Ok(());
        }
        let name = |c: Contents| match c {
            Contents::Horde => "a horde",
            Contents::Agent => "an agent",
        };
        Err(Error::Checkpoint {
            path: r.path().to_path_buf(),
            why: format!(
                "holds {}, not {}: load it with the matching load_checkpoint",
                name(got),
                name(self)
            ),
        })
    }
}

/// Writes `value` as a checkpoint of one value, atomically.
pub fn save<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let mut w = Writer::create(path)?;
    w.put(value)?;
    w.finish()
}

/// Reads a checkpoint of one value written by [`save`].
pub fn load<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let mut r = Reader::open(path)?;
    let value = r.take()?;
    r.finish()?;
    Ok(value)
}

/// Encodes `value` with the checkpoint encoding: for a demon's or a
/// controller's own state (see [`Demon::save_state`](crate::horde::Demon::save_state)).
pub fn to_bytes<T: Serialize + ?Sized>(value: &T) -> Result<Vec<u8>> {
    bincode::serde::encode_to_vec(value, config())
        .map_err(|e| Error::invalid("state", format!("could not encode: {e}")))
}

/// Decodes what [`to_bytes`] encoded; every byte must be used.
pub fn from_bytes<T: DeserializeOwned>(bytes: &[u8]) -> Result<T> {
    let mut reader = bincode::de::read::SliceReader::new(bytes);
    let value = decode_limited(&mut reader, bytes.len() as u64)
        .map_err(|e| Error::invalid("state", format!("could not decode: {e}")))?;
    // A SliceReader hands out what it has not read through `peek_read`.
    let left = bincode::de::read::Reader::peek_read(&mut reader, 1).is_some();
    if left {
        return Err(Error::invalid(
            "state",
            "trailing bytes after the encoded state",
        ));
    }
    Ok(value)
}
