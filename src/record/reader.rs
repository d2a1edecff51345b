//! Reads a recording record by record, sans I/O on a byte slice (the file is read whole by
//! [`Recording::open`]). Everything it cannot read is reported with the byte offset of the
//! record at fault; nothing in a file can make it panic, allocate without bound or loop (it is
//! fuzzed: `fuzz/README.md`).
//!
//! A file that ends early (power loss, a killed process, a full disk) is not an error: reading
//! stops at the first incomplete record and [`Scan::truncated`] says where. Because the writer
//! writes each chunk whole, that loses at most the last chunk. A zero-filled tail (what some
//! file systems leave after power loss) counts as a cut too. Bad bytes inside a complete record
//! (a chunk whose CRC does not match, an unknown compression, a message on an undefined
//! channel) are corruption: [`ReadError::Corrupt`].

use mcap::records::{op, Record};
use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::Path;

const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
/// A chunk claiming more than this uncompressed is treated as corrupt (the writer's chunks
/// are about 1 MiB; the largest single message, a 4K RGB frame as base64 JSON, is ~35 MiB).
/// No record inside a chunk may be longer than its chunk, so this also bounds what a corrupt
/// length inside a chunk can make the reader allocate.
const MAX_CHUNK_UNCOMPRESSED: u64 = 256 << 20;

#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("cannot read recording {path}: {source}. Fix: check the path")]
    Open { path: String, source: std::io::Error },
    #[error("{path} is empty: nothing was recorded (the recorder never started writing)")]
    Empty { path: String },
    #[error("{path} is not an MCAP file: it starts with {found:02x?} instead of the MCAP magic 89 4d 43 41 50 30 0d 0a (byte offset 0). Fix: pass a file written with --record")]
    NotMcap { path: String, found: Vec<u8> },
    #[error("{path} is corrupt at byte offset {offset}: {what}. The file can be read up to that offset; recover with `mcap recover` or record again")]
    Corrupt { path: String, offset: u64, what: String },
}

/// Where and why a cut-off file stops.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Truncation {
    /// Byte offset of the first record that is not complete.
    pub offset: u64,
    pub what: String,
}

/// A channel, with its schema's name and encoding resolved.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct ChannelInfo {
    pub id: u16,
    pub topic: String,
    pub message_encoding: String,
    /// Empty for a channel without a schema.
    pub schema_name: String,
    pub schema_encoding: String,
}

/// One message, borrowed for the callback.
#[derive(Clone, Copy, Debug)]
pub struct MessageView<'a> {
    pub channel: &'a ChannelInfo,
    pub sequence: u32,
    pub log_time_ns: u64,
    pub publish_time_ns: u64,
    pub data: &'a [u8],
    /// Byte offset of the record holding it (the chunk, for a chunked message).
    pub offset: u64,
}

impl MessageView<'_> {
    pub fn log_time_s(&self) -> f64 {
        self.log_time_ns as f64 * 1e-9
    }
}

/// What a scan found besides the messages.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Scan {
    pub channels: BTreeMap<u16, ChannelInfo>,
    pub schemas: BTreeMap<u16, (String, String)>,
    /// Metadata records by name.
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    pub messages: u64,
    pub chunks: u64,
    /// None when the file ends with its footer and closing magic.
    pub truncated: Option<Truncation>,
    /// The callback asked to stop before the end.
    pub stopped: bool,
    /// Bytes read up to the end of the last complete record.
    pub bytes_read: u64,
}

/// A recording held in memory.
pub struct Recording {
    pub path: String,
    pub bytes: Vec<u8>,
}

impl Recording {
    pub fn open(path: &Path) -> Result<Self, ReadError> {
        let bytes = std::fs::read(path).map_err(|source| ReadError::Open {
            path: path.display().to_string(),
            source,
        })?;
        Ok(Self {
            path: path.display().to_string(),
            bytes,
        })
    }

    pub fn from_bytes(name: &str, bytes: Vec<u8>) -> Self {
        Self {
            path: name.to_string(),
            bytes,
        }
    }

    /// Walks every record; `on_message` sees each message in file order and may stop early.
    pub fn scan(&self, on_message: impl FnMut(MessageView) -> ControlFlow<()>) -> Result<Scan, ReadError> {
        scan(&self.path, &self.bytes, on_message)
    }
}

/// Walks the length-prefixed fields of a record body.
struct Fields<'a> {
    b: &'a [u8],
    pos: usize,
}

impl Fields<'_> {
    fn fixed(&mut self, n: usize, what: &str) -> Result<(), String> {
        if self.b.len() - self.pos < n {
            return Err(format!("the record ends inside its {what}"));
        }
        self.pos += n;
        Ok(())
    }

    /// A field of `width` length bytes (4 or 8) and then that many bytes; returns them.
    fn prefixed(&mut self, width: usize, what: &str) -> Result<&[u8], String> {
        let start = self.pos;
        self.fixed(width, what)?;
        let mut n = [0u8; 8];
        n[..width].copy_from_slice(&self.b[start..start + width]);
        let n = u64::from_le_bytes(n);
        let left = (self.b.len() - self.pos) as u64;
        if n > left {
            return Err(format!("its {what} claims {n} bytes, but only {left} bytes of the record follow"));
        }
        let s = self.pos;
        self.pos += n as usize;
        Ok(&self.b[s..self.pos])
    }

    fn string(&mut self, what: &str) -> Result<(), String> {
        self.prefixed(4, what).map(|_| ())
    }

    /// A map of strings to strings: its byte length, and every string inside it.
    fn string_map(&mut self, what: &str) -> Result<(), String> {
        let inner = self.prefixed(4, what)?;
        let mut m = Fields { b: inner, pos: 0 };
        while m.pos < inner.len() {
            m.string(&format!("{what} key"))?;
            m.string(&format!("{what} value"))?;
        }
        Ok(())
    }
}

/// Checks every length a record claims for its strings, maps and byte fields against the
/// record's own length, before `mcap::parse_record`, which reserves memory for what a length
/// claims before reading it (a corrupt length would otherwise allocate gigabytes). Fields after
/// those the MCAP specification defines are not looked at (records may grow).
fn check_lengths(opcode: u8, body: &[u8]) -> Result<(), String> {
    let mut f = Fields { b: body, pos: 0 };
    match opcode {
        op::HEADER => {
            f.string("profile")?;
            f.string("library")?;
        }
        op::SCHEMA => {
            f.fixed(2, "id")?;
            f.string("name")?;
            f.string("encoding")?;
            f.prefixed(4, "data")?;
        }
        op::CHANNEL => {
            f.fixed(4, "ids")?;
            f.string("topic")?;
            f.string("message encoding")?;
            f.string_map("metadata")?;
        }
        op::CHUNK => {
            f.fixed(28, "times, size and CRC")?;
            f.string("compression")?;
            f.prefixed(8, "records")?;
        }
        op::MESSAGE_INDEX => {
            f.fixed(2, "channel id")?;
            f.prefixed(4, "records")?;
        }
        op::CHUNK_INDEX => {
            f.fixed(32, "times and offsets")?;
            f.prefixed(4, "message index offsets")?;
            f.fixed(8, "message index length")?;
            f.string("compression")?;
        }
        op::ATTACHMENT => {
            f.fixed(16, "times")?;
            f.string("name")?;
            f.string("media type")?;
            f.prefixed(8, "data")?;
        }
        op::ATTACHMENT_INDEX => {
            f.fixed(40, "offsets, times and size")?;
            f.string("name")?;
            f.string("media type")?;
        }
        op::STATISTICS => {
            f.fixed(42, "counts and times")?;
            f.prefixed(4, "channel message counts")?;
        }
        op::METADATA => {
            f.string("name")?;
            f.string_map("metadata")?;
        }
        op::METADATA_INDEX => {
            f.fixed(16, "offset and length")?;
            f.string("name")?;
        }
        _ => {}
    }
    Ok(())
}

/// [`check_lengths`], then `mcap::parse_record`.
fn parse_record(opcode: u8, body: &[u8]) -> Result<Record<'_>, String> {
    check_lengths(opcode, body)?;
    mcap::parse_record(opcode, body).map_err(|e| e.to_string())
}

fn op_name(opcode: u8) -> String {
    match opcode {
        op::HEADER => "header".into(),
        op::FOOTER => "footer".into(),
        op::SCHEMA => "schema".into(),
        op::CHANNEL => "channel".into(),
        op::MESSAGE => "message".into(),
        op::CHUNK => "chunk".into(),
        op::MESSAGE_INDEX => "message index".into(),
        op::CHUNK_INDEX => "chunk index".into(),
        op::ATTACHMENT => "attachment".into(),
        op::ATTACHMENT_INDEX => "attachment index".into(),
        op::STATISTICS => "statistics".into(),
        op::METADATA => "metadata".into(),
        op::METADATA_INDEX => "metadata index".into(),
        op::SUMMARY_OFFSET => "summary offset".into(),
        op::DATA_END => "data end".into(),
        o => format!("opcode 0x{o:02x}"),
    }
}

struct Walker<'p, F> {
    path: &'p str,
    scan: Scan,
    on_message: F,
}

impl<F: FnMut(MessageView) -> ControlFlow<()>> Walker<'_, F> {
    fn corrupt(&self, offset: u64, what: impl Into<String>) -> ReadError {
        ReadError::Corrupt {
            path: self.path.to_string(),
            offset,
            what: what.into(),
        }
    }

    /// Handles one parsed record (top level or inside a chunk at `offset`).
    fn record(&mut self, rec: Record, offset: u64, inside: &str) -> Result<ControlFlow<()>, ReadError> {
        match rec {
            Record::Schema { header, data: _ } => {
                if header.id == 0 {
                    return Err(self.corrupt(offset, format!("{inside}schema record with id 0 (reserved)")));
                }
                self.scan.schemas.insert(header.id, (header.name, header.encoding));
            }
            Record::Channel(c) => {
                let (schema_name, schema_encoding) = if c.schema_id == 0 {
                    (String::new(), String::new())
                } else {
                    match self.scan.schemas.get(&c.schema_id) {
                        Some(s) => s.clone(),
                        None => {
                            return Err(self.corrupt(
                                offset,
                                format!(
                                    "{inside}channel {} ({}) refers to schema {} which no earlier record defines",
                                    c.id, c.topic, c.schema_id
                                ),
                            ))
                        }
                    }
                };
                self.scan.channels.insert(
                    c.id,
                    ChannelInfo {
                        id: c.id,
                        topic: c.topic,
                        message_encoding: c.message_encoding,
                        schema_name,
                        schema_encoding,
                    },
                );
            }
            Record::Message { header, data } => {
                let Some(channel) = self.scan.channels.get(&header.channel_id) else {
                    return Err(self.corrupt(
                        offset,
                        format!(
                            "{inside}message on channel {} which no earlier channel record defines",
                            header.channel_id
                        ),
                    ));
                };
                self.scan.messages += 1;
                let view = MessageView {
                    channel,
                    sequence: header.sequence,
                    log_time_ns: header.log_time,
                    publish_time_ns: header.publish_time,
                    data: &data,
                    offset,
                };
                if (self.on_message)(view).is_break() {
                    self.scan.stopped = true;
                    return Ok(ControlFlow::Break(()));
                }
            }
            Record::Metadata(m) => {
                self.scan.metadata.insert(m.name, m.metadata);
            }
            _ => {}
        }
        Ok(ControlFlow::Continue(()))
    }

    /// `raw` is the whole chunk record (opcode, length, body).
    fn chunk(&mut self, header: mcap::records::ChunkHeader, raw: &[u8], offset: u64) -> Result<ControlFlow<()>, ReadError> {
        if !matches!(header.compression.as_str(), "" | "zstd" | "lz4") {
            return Err(self.corrupt(
                offset,
                format!(
                    "chunk compressed with {:?}, which this reader does not know (zstd, lz4 or none)",
                    header.compression
                ),
            ));
        }
        if header.uncompressed_size > MAX_CHUNK_UNCOMPRESSED {
            return Err(self.corrupt(
                offset,
                format!(
                    "chunk claims {} bytes uncompressed (more than the 256 MiB limit)",
                    header.uncompressed_size
                ),
            ));
        }
        // The sans-I/O reader, fed this one record, decompresses it, checks its CRC and yields
        // the records inside, none longer than the chunk claims to hold.
        let opts = mcap::sans_io::linear_reader::LinearReaderOptions::default()
            .with_skip_start_magic(true)
            .with_skip_end_magic(true)
            .with_validate_chunk_crcs(true)
            .with_record_length_limit(header.uncompressed_size as usize);
        let mut reader = mcap::sans_io::linear_reader::LinearReader::new_with_options(opts);
        let mut input = raw;
        let mut i = 0usize;
        self.scan.chunks += 1;
        while let Some(event) = reader.next_event() {
            use mcap::sans_io::linear_reader::LinearReadEvent;
            match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    if input.is_empty() {
                        break; // the chunk is done
                    }
                    let n = need.min(input.len());
                    reader.insert(n).copy_from_slice(&input[..n]);
                    reader.notify_read(n);
                    input = &input[n..];
                }
                Ok(LinearReadEvent::Record { data, opcode }) => {
                    let what = format!("chunk, record {i} inside it: ");
                    let rec =
                        parse_record(opcode, data).map_err(|e| self.corrupt(offset, format!("{what}{} record: {e}", op_name(opcode))))?;
                    if self.record(rec, offset, &what)?.is_break() {
                        return Ok(ControlFlow::Break(()));
                    }
                    i += 1;
                }
                Err(e) => return Err(self.corrupt(offset, format!("chunk, record {i} inside it: {e}"))),
            }
        }
        Ok(ControlFlow::Continue(()))
    }
}

/// Scans MCAP bytes. See the module documentation for what is an error and what a cut.
pub fn scan(path: &str, b: &[u8], on_message: impl FnMut(MessageView) -> ControlFlow<()>) -> Result<Scan, ReadError> {
    if b.is_empty() {
        return Err(ReadError::Empty { path: path.to_string() });
    }
    if b.len() < MAGIC.len() || &b[..MAGIC.len()] != MAGIC {
        let n = b.len().min(MAGIC.len());
        if b.len() < MAGIC.len() && b[..n] == MAGIC[..n] {
            return Ok(Scan {
                truncated: Some(Truncation {
                    offset: 0,
                    what: format!("the file holds only {} bytes of the MCAP magic", b.len()),
                }),
                ..Scan::default()
            });
        }
        return Err(ReadError::NotMcap {
            path: path.to_string(),
            found: b[..n].to_vec(),
        });
    }
    let mut w = Walker {
        path,
        scan: Scan::default(),
        on_message,
    };
    let len = b.len() as u64;
    let zero_tail_start = (b.len() - b.iter().rev().take_while(|&&x| x == 0).count()) as u64;
    let mut pos = MAGIC.len() as u64;
    loop {
        w.scan.bytes_read = pos;
        let cut = |what: String| Truncation { offset: pos, what };
        if pos == len {
            w.scan.truncated = Some(cut(
                "the file ends after this complete record, without the summary and footer (cut off)".into(),
            ));
            break;
        }
        if len - pos < 9 {
            w.scan.truncated = Some(cut(format!("only {} bytes of a record header remain (cut off)", len - pos)));
            break;
        }
        let p = pos as usize;
        let opcode = b[p];
        let rlen = u64::from_le_bytes(b[p + 1..p + 9].try_into().expect("8 bytes"));
        if opcode == 0 && b[p..].iter().all(|&x| x == 0) {
            w.scan.truncated = Some(cut(format!("the last {} bytes are zeros (cut off by power loss)", len - pos)));
            break;
        }
        let end = pos.checked_add(9).and_then(|x| x.checked_add(rlen));
        let Some(end) = end.filter(|&e| e <= len) else {
            w.scan.truncated = Some(cut(format!(
                "{} record of {rlen} bytes, but only {} bytes remain (cut off)",
                op_name(opcode),
                len - pos - 9
            )));
            break;
        };
        let body = &b[p + 9..end as usize];
        // A record that fails to read because it runs into a zero-filled tail was cut off.
        let zero_tail = |w: &mut Walker<'_, _>, e: ReadError| -> Result<(), ReadError> {
            if end > zero_tail_start {
                w.scan.truncated = Some(Truncation {
                    offset: pos,
                    what: format!(
                        "{} record runs into the zero-filled last {} bytes (cut off by power loss)",
                        op_name(opcode),
                        len - zero_tail_start
                    ),
                });
                Ok(())
            } else {
                Err(e)
            }
        };
        let rec = match parse_record(opcode, body) {
            Ok(r) => r,
            Err(e) => {
                let e = w.corrupt(pos, format!("{} record: {e}", op_name(opcode)));
                zero_tail(&mut w, e)?;
                break;
            }
        };
        let flow = match rec {
            Record::Chunk { header, .. } => match w.chunk(header, &b[p..end as usize], pos) {
                Ok(f) => f,
                Err(e) => {
                    zero_tail(&mut w, e)?;
                    break;
                }
            },
            Record::Footer(_) => {
                w.scan.bytes_read = end;
                let tail = &b[end as usize..];
                if tail.len() < MAGIC.len() && MAGIC.starts_with(tail) {
                    w.scan.truncated = Some(Truncation {
                        offset: end,
                        what: "the closing magic is cut off after the footer".into(),
                    });
                } else if tail != MAGIC {
                    return Err(w.corrupt(end, "the footer is not followed by the closing MCAP magic"));
                }
                break;
            }
            other => w.record(other, pos, "")?,
        };
        pos = end;
        if flow.is_break() {
            w.scan.bytes_read = pos;
            break;
        }
    }
    Ok(w.scan)
}

/// Per-channel counts for `replay --info`.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct ChannelSummary {
    pub topic: String,
    pub schema: String,
    pub encoding: String,
    pub messages: u64,
    pub bytes: u64,
    pub first_s: f64,
    pub last_s: f64,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct Info {
    pub path: String,
    pub file_bytes: u64,
    pub channels: Vec<ChannelSummary>,
    pub messages: u64,
    pub chunks: u64,
    pub start_s: f64,
    pub end_s: f64,
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    pub truncated: Option<Truncation>,
}

impl Info {
    pub fn duration_s(&self) -> f64 {
        (self.end_s - self.start_s).max(0.0)
    }
}

/// Summarises a recording: channels, message counts, time span, metadata.
pub fn info(rec: &Recording) -> Result<Info, ReadError> {
    let mut per: BTreeMap<u16, ChannelSummary> = BTreeMap::new();
    let scan = rec.scan(|m| {
        let t = m.log_time_s();
        let c = per.entry(m.channel.id).or_insert_with(|| ChannelSummary {
            topic: m.channel.topic.clone(),
            schema: m.channel.schema_name.clone(),
            encoding: m.channel.message_encoding.clone(),
            first_s: t,
            last_s: t,
            ..ChannelSummary::default()
        });
        c.messages += 1;
        c.bytes += m.data.len() as u64;
        c.first_s = c.first_s.min(t);
        c.last_s = c.last_s.max(t);
        ControlFlow::Continue(())
    })?;
    let start = per.values().map(|c| c.first_s).fold(f64::INFINITY, f64::min);
    let end = per.values().map(|c| c.last_s).fold(f64::NEG_INFINITY, f64::max);
    let mut channels: Vec<ChannelSummary> = per.into_values().collect();
    channels.sort_by(|a, b| a.topic.cmp(&b.topic));
    Ok(Info {
        path: rec.path.clone(),
        file_bytes: rec.bytes.len() as u64,
        channels,
        messages: scan.messages,
        chunks: scan.chunks,
        start_s: if start.is_finite() { start } else { 0.0 },
        end_s: if end.is_finite() { end } else { 0.0 },
        metadata: scan.metadata,
        truncated: scan.truncated,
    })
}

impl std::fmt::Display for Info {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "file: {} ({} bytes, {} chunks)", self.path, self.file_bytes, self.chunks)?;
        writeln!(
            f,
            "duration: {:.3} s ({:.3} .. {:.3} s), {} messages",
            self.duration_s(),
            self.start_s,
            self.end_s,
            self.messages
        )?;
        match &self.truncated {
            None => writeln!(f, "complete: yes")?,
            Some(t) => writeln!(f, "complete: no, cut off at byte offset {}: {}", t.offset, t.what)?,
        }
        let w = self.channels.iter().map(|c| c.topic.len()).max().unwrap_or(5).max(5);
        let s = self.channels.iter().map(|c| c.schema.len()).max().unwrap_or(6).max(6);
        writeln!(
            f,
            "{:<w$}  {:<s$}  {:>8}  {:>12}  {:>8}",
            "topic", "schema", "messages", "bytes", "rate Hz"
        )?;
        for c in &self.channels {
            let span = c.last_s - c.first_s;
            let rate = if span > 0.0 { (c.messages - 1) as f64 / span } else { 0.0 };
            let schema = if c.schema.is_empty() {
                format!("({})", c.encoding)
            } else {
                c.schema.clone()
            };
            writeln!(
                f,
                "{:<w$}  {:<s$}  {:>8}  {:>12}  {:>8.1}",
                c.topic, schema, c.messages, c.bytes, rate
            )?;
        }
        for (name, m) in &self.metadata {
            writeln!(f, "metadata {name}:")?;
            for (k, v) in m {
                let first = v.lines().next().unwrap_or("");
                let more = if v.lines().count() > 1 {
                    format!(" ... ({} lines)", v.lines().count())
                } else {
                    String::new()
                };
                writeln!(f, "  {k}: {first}{more}")?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::record::writer::{RecordOptions, Recorder};
    use crate::record::Topic;

    /// A unique scratch path under the system's temporary folder.
    pub(crate) fn scratch(name: &str) -> std::path::PathBuf {
        static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        std::env::temp_dir().join(format!("minnav-test-{}-{n}-{name}", std::process::id()))
    }

    /// A small recording: 200 JSON messages at 10 ms steps and 20 camera frames, small chunks.
    fn sample_file() -> (Vec<u8>, u64) {
        let path = scratch("sample.mcap");
        let opts = RecordOptions {
            chunk_size_bytes: 4096,
            max_queued_frames: 1000,
            ..RecordOptions::default()
        };
        let meta = BTreeMap::from([("config".to_string(), "[camera]\nrate_hz = 20.0\n".to_string())]);
        let rec = Recorder::create(&path, opts, meta).unwrap();
        for i in 0..200u32 {
            let t = f64::from(i) * 0.01;
            rec.json(Topic::Setpoint, t, &serde_json::json!({"i": i, "t": t}));
            if i % 10 == 0 {
                let img: Vec<u8> = (0..32 * 24).map(|p| ((p as u32 * 7 + i) % 251) as u8).collect();
                assert!(rec.camera_frame(t, 32, 24, 1, &img));
            }
        }
        let stats = rec.finish().unwrap();
        assert_eq!(stats.total_messages(), 220);
        assert_eq!(stats.frames_dropped, 0);
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(stats.bytes, bytes.len() as u64);
        std::fs::remove_file(&path).unwrap();
        (bytes, 220)
    }

    fn count(b: &[u8]) -> Result<(Scan, Vec<u32>), ReadError> {
        let mut seen = vec![];
        let scan = scan("test.mcap", b, |m| {
            if m.channel.topic == Topic::Setpoint.name() {
                let v: serde_json::Value = serde_json::from_slice(m.data).unwrap();
                seen.push(v["i"].as_u64().unwrap() as u32);
            }
            ControlFlow::Continue(())
        })?;
        Ok((scan, seen))
    }

    #[test]
    fn reads_back_everything_with_metadata() {
        let (b, n) = sample_file();
        let (scan, seen) = count(&b).unwrap();
        assert_eq!(scan.truncated, None);
        assert_eq!(scan.messages, n);
        assert_eq!(seen, (0..200).collect::<Vec<_>>());
        assert!(scan.chunks > 3, "small chunks: {}", scan.chunks);
        assert_eq!(scan.metadata["minnav"]["config"], "[camera]\nrate_hz = 20.0\n");
        let topics: Vec<&str> = scan.channels.values().map(|c| c.topic.as_str()).collect();
        assert!(topics.contains(&"/camera/image") && topics.contains(&"/control/setpoint"));
        let cam = scan.channels.values().find(|c| c.topic == "/camera/image").unwrap();
        assert_eq!(cam.schema_name, "foxglove.CompressedImage");
        assert_eq!(cam.schema_encoding, "jsonschema");
    }

    #[test]
    fn every_cut_reads_a_prefix_and_reports_the_offset() {
        let (b, n) = sample_file();
        let mut last = 0;
        let mut cuts = 0;
        for cut in (1..b.len()).step_by(7).chain([b.len() - 1, 8, 9]) {
            let (scan, seen) = count(&b[..cut]).unwrap_or_else(|e| panic!("cut at {cut}: {e}"));
            let t = scan.truncated.as_ref().unwrap_or_else(|| panic!("cut at {cut} not reported"));
            assert!(t.offset <= cut as u64, "cut {cut}: offset {}", t.offset);
            // What was read is a prefix of what was written, in order.
            assert_eq!(seen, (0..seen.len() as u32).collect::<Vec<_>>(), "cut at {cut}");
            assert!(scan.messages <= n);
            if cut > last {
                last = cut;
            }
            cuts += 1;
        }
        assert!(cuts > 100);
        // Cutting only the closing bytes keeps every message.
        let (scan, _) = count(&b[..b.len() - 3]).unwrap();
        assert_eq!(scan.messages, n);
        // Half the file keeps a good part of the messages (whole chunks before the cut).
        let (scan, seen) = count(&b[..b.len() / 2]).unwrap();
        assert!(seen.len() > 40, "{}", seen.len());
        assert!(scan.truncated.unwrap().what.contains("cut off"));
    }

    #[test]
    fn zero_filled_tail_is_a_cut() {
        let (b, _) = sample_file();
        let mut z = b[..b.len() / 2].to_vec();
        let (_, want) = count(&z).unwrap();
        z.resize(b.len(), 0);
        let (scan, seen) = count(&z).unwrap();
        assert_eq!(seen, want);
        assert!(scan.truncated.unwrap().what.contains("power loss"));
    }

    #[test]
    fn corruption_is_an_error_with_the_byte_offset() {
        let (b, _) = sample_file();
        // Find the first chunk and flip a byte in its compressed payload.
        let mut chunk_at = None;
        let mut pos = 8usize;
        while pos + 9 <= b.len() {
            let len = u64::from_le_bytes(b[pos + 1..pos + 9].try_into().unwrap()) as usize;
            if b[pos] == op::CHUNK {
                chunk_at = Some((pos, len));
                break;
            }
            pos += 9 + len;
        }
        let (at, len) = chunk_at.unwrap();
        let mut bad = b.clone();
        bad[at + 9 + len - 5] ^= 0x55;
        match count(&bad) {
            Err(ReadError::Corrupt { offset, what, .. }) => {
                assert_eq!(offset, at as u64, "{what}");
            }
            other => panic!("expected corruption at {at}, got {:?}", other.map(|s| s.0)),
        }
        let msg = count(&bad).err().unwrap().to_string();
        assert!(msg.contains(&format!("byte offset {at}")), "{msg}");
    }

    #[test]
    fn a_length_claimed_beyond_its_record_is_an_error_not_an_allocation() {
        // What the fuzzer found: a metadata record whose string claims 3 GB, which the MCAP
        // parser would reserve before reading.
        let found = include_bytes!("../../fuzz/regressions/oom-metadata-string-length.mcap");
        match scan("oom.mcap", found, |_| ControlFlow::Continue(())) {
            Err(ReadError::Corrupt { what, .. }) => assert!(what.contains("claims"), "{what}"),
            other => panic!("expected a corrupt length, got {:?}", other.map(|s| s.messages)),
        }
        // The same by hand: a header, then a metadata record whose name claims 4 GB.
        let mut b = MAGIC.to_vec();
        let header = [0u32.to_le_bytes(), 0u32.to_le_bytes()].concat();
        b.push(op::HEADER);
        b.extend_from_slice(&(header.len() as u64).to_le_bytes());
        b.extend_from_slice(&header);
        let at = b.len() as u64;
        let body = [0xFFFF_FFF0u32.to_le_bytes(), 0u32.to_le_bytes()].concat();
        b.push(op::METADATA);
        b.extend_from_slice(&(body.len() as u64).to_le_bytes());
        b.extend_from_slice(&body);
        b.extend_from_slice(&[0u8; 3]); // not a zero tail's worth of record: still corrupt
        b.push(op::DATA_END);
        b.extend_from_slice(&4u64.to_le_bytes());
        b.extend_from_slice(&[1, 2, 3, 4]);
        match scan("claims.mcap", &b, |_| ControlFlow::Continue(())) {
            Err(ReadError::Corrupt { offset, what, .. }) => {
                assert_eq!(offset, at);
                assert!(what.contains("name claims 4294967280 bytes, but only 4 bytes"), "{what}");
            }
            other => panic!("expected a corrupt length, got {:?}", other.map(|s| s.messages)),
        }
    }

    #[test]
    fn random_byte_damage_is_an_error_or_a_cut_never_a_panic() {
        let (b, n) = sample_file();
        let mut rng = crate::sim::rng::Rng::new(5);
        let (mut errors, mut cuts, mut clean) = (0, 0, 0);
        for _ in 0..300 {
            let mut bad = b.clone();
            for _ in 0..1 + rng.index(4) {
                let i = rng.index(bad.len());
                bad[i] = rng.index(256) as u8;
            }
            match scan("damaged.mcap", &bad, |_| ControlFlow::Continue(())) {
                Err(ReadError::Corrupt { offset, .. }) => {
                    assert!(offset < bad.len() as u64);
                    errors += 1;
                }
                Err(ReadError::NotMcap { .. }) => errors += 1, // the magic was hit
                Err(e) => panic!("unexpected error kind: {e}"),
                Ok(s) if s.truncated.is_some() => cuts += 1,
                Ok(s) => {
                    assert!(s.messages <= n);
                    clean += 1
                }
            }
        }
        // Most damage lands in compressed chunks, whose CRC catches it.
        assert!(errors > 100, "{errors} errors, {cuts} cuts, {clean} unnoticed (index records)");
    }

    #[test]
    fn not_mcap_and_empty_are_named() {
        assert!(matches!(count(b""), Err(ReadError::Empty { .. })));
        let e = count(b"PK\x03\x04 this is a zip").err().unwrap();
        assert!(matches!(e, ReadError::NotMcap { .. }));
        assert!(e.to_string().contains("byte offset 0"), "{e}");
        let (scan, _) = count(&MAGIC[..5]).unwrap();
        assert_eq!(scan.truncated.unwrap().offset, 0);
    }

    #[test]
    fn info_counts_channels_and_duration() {
        let (b, _) = sample_file();
        let rec = Recording::from_bytes("x.mcap", b);
        let i = info(&rec).unwrap();
        let sp = i.channels.iter().find(|c| c.topic == "/control/setpoint").unwrap();
        assert_eq!(sp.messages, 200);
        assert_eq!(sp.schema, "minnav.Setpoint");
        let cam = i.channels.iter().find(|c| c.topic == "/camera/image").unwrap();
        assert_eq!(cam.messages, 20);
        assert!((i.duration_s() - 1.99).abs() < 1e-9, "{}", i.duration_s());
        let text = i.to_string();
        assert!(text.contains("/control/setpoint") && text.contains("complete: yes"), "{text}");
    }
}
