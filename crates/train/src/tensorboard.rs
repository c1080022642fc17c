//! A TensorBoard event-file writer for scalars (and a reader, to check what was written).
//!
//! Format: TFRecord framing — `len: u64 LE`, `masked_crc32c(len)`, `data`, `masked_crc32c(data)`
//! with `mask(c) = ((c >> 15) | (c << 17)) + 0xa282ead8` — around hand-encoded `Event` protobufs:
//! `Event{wall_time: double = 1, step: int64 = 2, file_version: string = 3, summary: Summary = 5}`,
//! `Summary{value: repeated Value = 1}`, `Value{tag: string = 1, simple_value: float = 2}`. The
//! first record carries `file_version = "brain.Event:2"`. Every record is flushed, so a killed run
//! loses nothing it logged; a resumed run opens a new file (TensorBoard merges a directory's files).

use std::fs::{File, OpenOptions};
use std::io::{self, BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// The masked CRC-32C of TFRecord framing.
pub fn masked_crc32c(data: &[u8]) -> u32 {
    let c = crc32c::crc32c(data);
    c.rotate_right(15).wrapping_add(0xa282_ead8)
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn bytes_field(out: &mut Vec<u8>, tag: u8, b: &[u8]) {
    out.push(tag);
    varint(out, b.len() as u64);
    out.extend_from_slice(b);
}

/// Encodes an `Event` with a `file_version` or with scalar summary values.
fn encode_event(wall_time: f64, step: i64, file_version: Option<&str>, scalars: &[(&str, f32)]) -> Vec<u8> {
    let mut e = Vec::with_capacity(32 + 16 * scalars.len());
    e.push(0x09); // field 1, fixed64
    e.extend_from_slice(&wall_time.to_le_bytes());
    e.push(0x10); // field 2, varint
    varint(&mut e, step as u64);
    if let Some(v) = file_version {
        bytes_field(&mut e, 0x1a, v.as_bytes()); // field 3
    }
    if !scalars.is_empty() {
        let mut summary = Vec::new();
        for (tag, x) in scalars {
            let mut value = Vec::new();
            bytes_field(&mut value, 0x0a, tag.as_bytes()); // Value.tag = 1
            value.push(0x15); // Value.simple_value = 2, fixed32
            value.extend_from_slice(&x.to_le_bytes());
            bytes_field(&mut summary, 0x0a, &value); // Summary.value = 1
        }
        bytes_field(&mut e, 0x2a, &summary); // Event.summary = 5
    }
    e
}

fn frame(data: &[u8]) -> Vec<u8> {
    let len = (data.len() as u64).to_le_bytes();
    let mut r = Vec::with_capacity(data.len() + 16);
    r.extend_from_slice(&len);
    r.extend_from_slice(&masked_crc32c(&len).to_le_bytes());
    r.extend_from_slice(data);
    r.extend_from_slice(&masked_crc32c(data).to_le_bytes());
    r
}

fn now() -> f64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

/// Writes scalar events into one `events.out.tfevents.*` file of a log directory.
#[derive(Debug)]
pub struct EventWriter {
    path: PathBuf,
    out: BufWriter<File>,
}

impl EventWriter {
    /// Creates a new event file in `dir` (created if missing), named
    /// `events.out.tfevents.<unix seconds>.exo2egopose.<pid>[.<n>]`.
    pub fn create(dir: &Path) -> io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let secs = now() as u64;
        let base = format!("events.out.tfevents.{secs}.exo2egopose.{}", std::process::id());
        let mut path = dir.join(&base);
        let mut n = 1;
        while path.exists() {
            path = dir.join(format!("{base}.{n}"));
            n += 1;
        }
        let file = OpenOptions::new().write(true).create_new(true).open(&path)?;
        let mut w = EventWriter { path, out: BufWriter::new(file) };
        w.write_record(&encode_event(now(), 0, Some("brain.Event:2"), &[]))?;
        Ok(w)
    }

    /// The file written to.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Logs one scalar at `step` (tag e.g. `train/loss`).
    pub fn scalar(&mut self, tag: &str, step: u64, value: f32) -> io::Result<()> {
        self.scalars(step, &[(tag, value)])
    }

    /// Logs several scalars of one step as one event.
    pub fn scalars(&mut self, step: u64, values: &[(&str, f32)]) -> io::Result<()> {
        self.write_record(&encode_event(now(), step as i64, None, values))
    }

    fn write_record(&mut self, data: &[u8]) -> io::Result<()> {
        self.out.write_all(&frame(data))?;
        self.out.flush()
    }
}

/// One decoded event (see [`read_events`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// Seconds since the Unix epoch.
    pub wall_time: f64,
    /// Global step.
    pub step: i64,
    /// `file_version`, on the first record.
    pub file_version: Option<String>,
    /// `(tag, simple_value)` pairs of the summary.
    pub scalars: Vec<(String, f32)>,
}

/// Errors of reading an event file.
#[derive(Debug, thiserror::Error)]
pub enum EventFileError {
    /// I/O.
    #[error("{path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: io::Error,
    },
    /// A framing or protobuf error in record `record`.
    #[error("{path}: record {record}: {message}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// 0-based record index.
        record: usize,
        /// What is wrong.
        message: String,
    },
}

/// Reads every record of an event file, checking both CRCs of each, and decodes the events.
pub fn read_events(path: &Path) -> Result<Vec<Event>, EventFileError> {
    let mut buf = Vec::new();
    File::open(path)
        .and_then(|mut f| f.read_to_end(&mut buf))
        .map_err(|source| EventFileError::Io { path: path.to_path_buf(), source })?;
    let corrupt = |record, message: &str| EventFileError::Corrupt {
        path: path.to_path_buf(),
        record,
        message: message.into(),
    };
    let mut events = Vec::new();
    let mut pos = 0;
    while pos < buf.len() {
        let record = events.len();
        let header = buf.get(pos..pos + 12).ok_or_else(|| corrupt(record, "truncated header"))?;
        let len_bytes: [u8; 8] = header[..8].try_into().map_err(|_| corrupt(record, "header"))?;
        let crc = u32::from_le_bytes(header[8..12].try_into().map_err(|_| corrupt(record, "header"))?);
        if crc != masked_crc32c(&len_bytes) {
            return Err(corrupt(record, "length CRC mismatch"));
        }
        let len = u64::from_le_bytes(len_bytes) as usize;
        let data = buf.get(pos + 12..pos + 12 + len).ok_or_else(|| corrupt(record, "truncated data"))?;
        let crc_bytes =
            buf.get(pos + 12 + len..pos + 16 + len).ok_or_else(|| corrupt(record, "truncated data CRC"))?;
        let crc = u32::from_le_bytes(crc_bytes.try_into().map_err(|_| corrupt(record, "crc"))?);
        if crc != masked_crc32c(data) {
            return Err(corrupt(record, "data CRC mismatch"));
        }
        events.push(decode_event(data).map_err(|m| corrupt(record, &m))?);
        pos += 16 + len;
    }
    Ok(events)
}

struct Pb<'a> {
    b: &'a [u8],
    i: usize,
}

impl<'a> Pb<'a> {
    fn varint(&mut self) -> Result<u64, String> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let byte = *self.b.get(self.i).ok_or("truncated varint")?;
            self.i += 1;
            v |= u64::from(byte & 0x7f) << shift;
            if byte < 0x80 {
                return Ok(v);
            }
        }
        Err("varint too long".into())
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        let s = self.b.get(self.i..self.i + n).ok_or("truncated field")?;
        self.i += n;
        Ok(s)
    }
    fn done(&self) -> bool {
        self.i >= self.b.len()
    }
    /// Skips the payload of a field of wire type `wire`.
    fn skip(&mut self, wire: u64) -> Result<(), String> {
        match wire {
            0 => self.varint().map(|_| ()),
            1 => self.take(8).map(|_| ()),
            2 => {
                let n = self.varint()? as usize;
                self.take(n).map(|_| ())
            }
            5 => self.take(4).map(|_| ()),
            w => Err(format!("unsupported wire type {w}")),
        }
    }
}

fn decode_event(data: &[u8]) -> Result<Event, String> {
    let mut p = Pb { b: data, i: 0 };
    let mut ev = Event { wall_time: 0.0, step: 0, file_version: None, scalars: Vec::new() };
    while !p.done() {
        let key = p.varint()?;
        match (key >> 3, key & 7) {
            (1, 1) => ev.wall_time = f64::from_le_bytes(p.take(8)?.try_into().map_err(|_| "wall_time")?),
            (2, 0) => ev.step = p.varint()? as i64,
            (3, 2) => {
                let n = p.varint()? as usize;
                ev.file_version = Some(String::from_utf8_lossy(p.take(n)?).into_owned());
            }
            (5, 2) => {
                let n = p.varint()? as usize;
                let mut s = Pb { b: p.take(n)?, i: 0 };
                while !s.done() {
                    let key = s.varint()?;
                    if key != 0x0a {
                        s.skip(key & 7)?;
                        continue;
                    }
                    let n = s.varint()? as usize;
                    let mut v = Pb { b: s.take(n)?, i: 0 };
                    let (mut tag, mut val) = (String::new(), f32::NAN);
                    while !v.done() {
                        let key = v.varint()?;
                        match key {
                            0x0a => {
                                let n = v.varint()? as usize;
                                tag = String::from_utf8_lossy(v.take(n)?).into_owned();
                            }
                            0x15 => val = f32::from_le_bytes(v.take(4)?.try_into().map_err(|_| "value")?),
                            k => v.skip(k & 7)?,
                        }
                    }
                    ev.scalars.push((tag, val));
                }
            }
            (_, w) => p.skip(w)?,
        }
    }
    Ok(ev)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_and_mask_match_known_values() {
        // CRC-32C check value of "123456789" (RFC 3720).
        assert_eq!(crc32c::crc32c(b"123456789"), 0xE306_9283);
        // ((c >> 15) | (c << 17)) + 0xa282ead8, computed independently for c = 0xE3069283.
        assert_eq!(masked_crc32c(b"123456789"), 0xC78AB0E5);
    }

    #[test]
    fn scalars_read_back_with_valid_framing() {
        let dir = tempfile::tempdir().expect("tempdir");
        let mut w = EventWriter::create(dir.path()).expect("create");
        for step in 0..5u64 {
            w.scalar("train/mpjpe_mm", step, 100.0 / (step + 1) as f32).expect("write");
        }
        w.scalars(300, &[("val/mpjpe_mm", 25.5), ("val/mpjve_mm", 6.25)]).expect("write");
        let path = w.path().to_path_buf();
        assert!(
            path.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("events.out.tfevents."))
        );
        drop(w);
        let ev = read_events(&path).expect("read");
        assert_eq!(ev.len(), 7);
        assert_eq!(ev[0].file_version.as_deref(), Some("brain.Event:2"));
        assert_eq!(ev[3].step, 2);
        assert_eq!(ev[3].scalars, vec![("train/mpjpe_mm".to_string(), 100.0 / 3.0)]);
        assert_eq!(ev[6].step, 300);
        assert_eq!(ev[6].scalars.len(), 2);
        assert_eq!(ev[6].scalars[1], ("val/mpjve_mm".to_string(), 6.25));
        assert!(ev[1].wall_time > 1.0e9);
    }

    #[test]
    fn first_record_bytes_are_exact() {
        // Hand-checked encoding: 09 <8 bytes wall_time> 10 00 1a 0d "brain.Event:2".
        let e = encode_event(0.0, 0, Some("brain.Event:2"), &[]);
        let mut expected = vec![0x09, 0, 0, 0, 0, 0, 0, 0, 0, 0x10, 0x00, 0x1a, 13];
        expected.extend_from_slice(b"brain.Event:2");
        assert_eq!(e, expected);
        let e = encode_event(0.0, 300, None, &[("a", 1.0)]);
        // step 300 = varint ac 02; summary 2a 0a [0a 08 [0a 01 'a' 15 00 00 80 3f]]
        assert_eq!(
            &e[9..],
            &[0x10, 0xac, 0x02, 0x2a, 0x0a, 0x0a, 0x08, 0x0a, 0x01, b'a', 0x15, 0, 0, 0x80, 0x3f]
        );
    }

    #[test]
    fn a_flipped_bit_is_detected() {
        let dir = tempfile::tempdir().expect("tempdir");
        let mut w = EventWriter::create(dir.path()).expect("create");
        w.scalar("x", 1, 2.0).expect("write");
        let path = w.path().to_path_buf();
        drop(w);
        let mut bytes = std::fs::read(&path).expect("read");
        let n = bytes.len();
        bytes[n - 6] ^= 1; // inside the last record's data
        std::fs::write(&path, &bytes).expect("write");
        let e = read_events(&path).expect_err("corrupt");
        assert!(e.to_string().contains("record 1: data CRC mismatch"), "{e}");
        bytes.truncate(n - 2);
        std::fs::write(&path, &bytes).expect("write");
        assert!(read_events(&path).is_err());
    }

    #[test]
    fn two_writers_in_one_directory_use_two_files() {
        let dir = tempfile::tempdir().expect("tempdir");
        let a = EventWriter::create(dir.path()).expect("a");
        let b = EventWriter::create(dir.path()).expect("b");
        assert_ne!(a.path(), b.path());
    }
}
