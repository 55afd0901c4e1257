//! A TensorBoard event-file writer for scalar summaries.
//!
//! An event file is a sequence of TFRecord frames (length, masked CRC-32C of the length, payload,
//! masked CRC-32C of the payload), each payload an `Event` protocol buffer. Only what scalars need
//! is encoded: `wall_time` (1, double), `step` (2, int64), `file_version` (3, string) and `summary`
//! (5) holding `Summary.Value`s with `tag` (1) and `simple_value` (2, float).

use std::fs::{File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// Appends scalar summaries to one TensorBoard event file.
///
/// The file is created with the first summary, not before: a run reopened only to find it has
/// nothing left to train (a finished run re-tabled by `cilo reproduce`, a refused resume) leaves
/// no empty event file behind, so TensorBoard shows each session of a run once.
pub struct EventWriter {
    dir: PathBuf,
    open: Option<(File, PathBuf)>,
}

impl EventWriter {
    /// A writer for `dir/events.out.tfevents.<seconds>.cilo`, the seconds being those of the
    /// first summary (when the file is created and its file-version event written).
    pub fn new(dir: &Path) -> EventWriter {
        EventWriter {
            dir: dir.to_path_buf(),
            open: None,
        }
    }

    /// The file being written, once the first summary has created it.
    pub fn path(&self) -> Option<&Path> {
        self.open.as_ref().map(|(_, path)| path.as_path())
    }

    /// Writes one event at `step` holding every `(tag, value)` pair, and flushes it to the file.
    /// (Values that are not finite, e.g. a figure a method does not have, are left out.)
    pub fn scalars(&mut self, step: i64, values: &[(&str, f64)]) -> io::Result<()> {
        let mut summary = Vec::new();
        for (tag, value) in values.iter().filter(|(_, v)| v.is_finite()) {
            let mut v = Vec::new();
            put_bytes(&mut v, 1, tag.as_bytes());
            put_key(&mut v, 2, 5);
            v.extend_from_slice(&(*value as f32).to_le_bytes());
            put_bytes(&mut summary, 1, &v);
        }
        let mut event = Vec::new();
        put_double(&mut event, 1, wall_time());
        put_key(&mut event, 2, 0);
        put_varint(&mut event, step as u64);
        put_bytes(&mut event, 5, &summary);
        let file = self.file()?;
        write_record(file, &event)?;
        file.flush()
    }

    /// The open file, created (with its file-version event) on the first call.
    fn file(&mut self) -> io::Result<&mut File> {
        if self.open.is_none() {
            let now = wall_time();
            let path = self
                .dir
                .join(format!("events.out.tfevents.{}.cilo", now as u64));
            let mut file = OpenOptions::new().create(true).append(true).open(&path)?;
            let mut event = Vec::new();
            put_double(&mut event, 1, now);
            put_bytes(&mut event, 3, b"brain.Event:2");
            write_record(&mut file, &event)?;
            self.open = Some((file, path));
        }
        Ok(&mut self.open.as_mut().expect("opened above").0)
    }
}

/// Appends one TFRecord frame holding `payload`.
fn write_record(file: &mut File, payload: &[u8]) -> io::Result<()> {
    let len = (payload.len() as u64).to_le_bytes();
    let mut frame = Vec::with_capacity(payload.len() + 16);
    frame.extend_from_slice(&len);
    frame.extend_from_slice(&masked_crc(&len).to_le_bytes());
    frame.extend_from_slice(payload);
    frame.extend_from_slice(&masked_crc(payload).to_le_bytes());
    file.write_all(&frame)
}

fn wall_time() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

fn put_varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn put_key(out: &mut Vec<u8>, field: u32, wire_type: u32) {
    put_varint(out, u64::from((field << 3) | wire_type));
}

fn put_double(out: &mut Vec<u8>, field: u32, v: f64) {
    put_key(out, field, 1);
    out.extend_from_slice(&v.to_le_bytes());
}

fn put_bytes(out: &mut Vec<u8>, field: u32, bytes: &[u8]) {
    put_key(out, field, 2);
    put_varint(out, bytes.len() as u64);
    out.extend_from_slice(bytes);
}

/// TFRecord's masked CRC-32C.
fn masked_crc(data: &[u8]) -> u32 {
    let crc = crc32c::crc32c(data);
    crc.rotate_right(15).wrapping_add(0xa282_ead8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_well_formed() {
        let dir = std::env::temp_dir().join(format!("cilo-tb-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut w = EventWriter::new(&dir);
        // Nothing is written before the first summary.
        assert!(w.path().is_none());
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0);
        w.scalars(3, &[("P", 0.5), ("AER", 12.0)]).unwrap();
        let bytes = std::fs::read(w.path().unwrap()).unwrap();
        let mut at = 0;
        let mut frames = 0;
        while at < bytes.len() {
            let len = u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap()) as usize;
            let len_crc = u32::from_le_bytes(bytes[at + 8..at + 12].try_into().unwrap());
            assert_eq!(len_crc, masked_crc(&bytes[at..at + 8]));
            let payload = &bytes[at + 12..at + 12 + len];
            let crc = u32::from_le_bytes(bytes[at + 12 + len..at + 16 + len].try_into().unwrap());
            assert_eq!(crc, masked_crc(payload));
            at += 16 + len;
            frames += 1;
        }
        assert_eq!(frames, 2);
        // The known CRC-32C check value.
        assert_eq!(crc32c::crc32c(b"123456789"), 0xe306_9283);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
