//! Recovery of a recording that was not finished (the node was killed, the machine lost
//! power, the disk filled): the file is read record by record as a stream reader reads it,
//! every complete chunk is kept (its CRC checked, its schemas and channels known), and a new
//! file is written with those messages, in the same chunks, followed by the summary, the
//! indexes and the footer that the original lacks.
//!
//! Chunks are read uncompressed or with the codecs [`crate::recording::mcap_file`] reads (zstd,
//! lz4); the recovered file is written uncompressed.
//!
//! Reading stops at the first record that is not all there (the file ends inside it, or its
//! length is still the placeholder a seeking writer puts there while it fills a chunk), that
//! cannot be parsed, or whose chunk fails its CRC or has a codec not read; at the data end record of a finished
//! file; or at the footer. What follows is discarded and counted: its bytes and, for an
//! uncompressed incomplete chunk, the complete messages inside it.

use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::io::{BufReader, BufWriter, Read};
use std::path::{Path, PathBuf};

use mcap::records::{ChunkHeader, MessageHeader, Record, op};
use serde::Serialize;

use crate::ros::record::{CHUNK_BYTES, create_output};
use crate::{Error, Result};

/// What to recover, and where to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecoverOptions {
    /// The recording as it was left.
    pub input: PathBuf,
    /// The complete file to write.
    pub output: PathBuf,
    /// Replace `output` if it exists (else refused).
    pub overwrite: bool,
}

impl RecoverOptions {
    /// Recovers `input` into `output`, or, without one, into `input` with `.recovered` before
    /// its extension (`run.mcap` into `run.recovered.mcap`).
    pub fn new(input: impl Into<PathBuf>, output: Option<PathBuf>) -> Self {
        let input = input.into();
        let output = output.unwrap_or_else(|| default_output(&input));
        Self {
            input,
            output,
            overwrite: false,
        }
    }
}

/// `dir/name.recovered.mcap` for `dir/name.mcap` (or `dir/name.recovered` for a name without
/// an extension).
pub fn default_output(input: &Path) -> PathBuf {
    let stem = input
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = match input.extension() {
        Some(ext) => format!("{stem}.recovered.{}", ext.to_string_lossy()),
        None => format!("{stem}.recovered"),
    };
    input.with_file_name(name)
}

/// One channel of the recovered file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ChannelKept {
    /// Channel id (kept from the input).
    pub id: u16,
    /// Topic.
    pub topic: String,
    /// Schema name (empty for a channel without schema).
    pub schema: String,
    /// Messages kept.
    pub messages: u64,
    /// Earliest log time kept \[ns\].
    pub first_ns: Option<u64>,
    /// Latest log time kept \[ns\].
    pub last_ns: Option<u64>,
}

/// What a recovery kept and what it discarded.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Recovery {
    /// The input file.
    pub input: PathBuf,
    /// The file written.
    pub output: PathBuf,
    /// Size of the input.
    pub input_bytes: u64,
    /// Where the readable part of the input ends (the end of its last record kept or read).
    pub readable_bytes: u64,
    /// Bytes of the input after that, discarded.
    pub discarded_bytes: u64,
    /// Whether the input was already finished (its data end record was found).
    pub input_was_complete: bool,
    /// Why reading stopped, in words.
    pub stopped_because: String,
    /// Chunks kept.
    pub chunks: u64,
    /// Messages kept.
    pub messages: u64,
    /// Earliest log time kept \[ns\].
    pub first_ns: Option<u64>,
    /// Latest log time kept \[ns\].
    pub last_ns: Option<u64>,
    /// Every channel of the input, with what was kept of it.
    pub channels: Vec<ChannelKept>,
    /// Complete messages found inside an incomplete uncompressed chunk, not kept.
    pub lost_messages: u64,
    /// Latest log time among those \[ns\].
    pub lost_last_ns: Option<u64>,
    /// Size of the file written.
    pub output_bytes: u64,
}

/// A readable piece of an MCAP file, in file order.
#[derive(Debug)]
pub enum Piece {
    /// The header record.
    Header {
        /// Profile (`ros2` for the twin's recordings).
        profile: String,
        /// The library that wrote the file.
        library: String,
    },
    /// A complete chunk whose CRC matched, with the records inside it.
    Chunk {
        /// Its header.
        header: ChunkHeader,
        /// Its schemas, channels and messages, in order.
        records: Vec<Record<'static>>,
    },
    /// A schema, channel or message record outside any chunk.
    Loose(Record<'static>),
}

/// How reading a file ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScanEnd {
    /// Size of the file.
    pub file_bytes: u64,
    /// Where the readable part ends.
    pub readable_bytes: u64,
    /// Whether the data end record was found.
    pub complete: bool,
    /// Why reading stopped, in words.
    pub reason: String,
    /// Complete messages inside an incomplete uncompressed chunk (not handed on).
    pub lost_messages: u64,
    /// Latest log time among those \[ns\].
    pub lost_last_ns: Option<u64>,
}

fn record_name(opcode: u8) -> String {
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
        other => format!("unknown (opcode 0x{other:02x})"),
    }
}

fn le_u64(b: &[u8], at: usize) -> Option<u64> {
    b.get(at..at + 8)
        .and_then(|s| s.try_into().ok())
        .map(u64::from_le_bytes)
}

fn le_u32(b: &[u8], at: usize) -> Option<u32> {
    b.get(at..at + 4)
        .and_then(|s| s.try_into().ok())
        .map(u32::from_le_bytes)
}

/// The complete message records at the start of what there is of an uncompressed chunk's
/// body (`partial`: from the chunk header on), and the latest log time among them.
fn count_partial_chunk(partial: &[u8]) -> (u64, Option<u64>) {
    // Chunk header: start, end, uncompressed size (3 × u64), CRC (u32), compression
    // (u32 length + text), compressed size (u64); then the records.
    let Some(name_len) = le_u32(partial, 28) else {
        return (0, None);
    };
    let name_len = name_len as usize;
    if name_len != 0 {
        // Compressed: what is inside cannot be read without the whole stream.
        return (0, None);
    }
    let mut at = 32 + name_len + 8;
    let (mut n, mut last) = (0_u64, None::<u64>);
    while let (Some(&opcode), Some(len)) = (partial.get(at), le_u64(partial, at + 1)) {
        let body = at + 9;
        let Some(end) = usize::try_from(len).ok().and_then(|l| body.checked_add(l)) else {
            break;
        };
        if end > partial.len() {
            break;
        }
        if opcode == op::MESSAGE
            && let Some(t) = le_u64(partial, body + 6)
        {
            n += 1;
            last = Some(last.map_or(t, |l| l.max(t)));
        }
        at = end;
    }
    (n, last)
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> Error + '_ {
    move |source| Error::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The schemas and channels seen so far, to refuse a record that names one not defined.
#[derive(Debug, Default)]
struct Known {
    schemas: BTreeSet<u16>,
    channels: BTreeSet<u16>,
}

impl Known {
    /// Checks `records` in order and, when all are consistent, learns their definitions.
    fn admit(&mut self, records: &[Record<'_>]) -> std::result::Result<(), String> {
        let mut schemas = self.schemas.clone();
        let mut channels = self.channels.clone();
        for r in records {
            match r {
                Record::Schema { header, .. } => {
                    schemas.insert(header.id);
                }
                Record::Channel(c) => {
                    if c.schema_id != 0 && !schemas.contains(&c.schema_id) {
                        return Err(format!(
                            "channel {} ({}) names schema {}, which is not defined before it",
                            c.id, c.topic, c.schema_id
                        ));
                    }
                    channels.insert(c.id);
                }
                Record::Message { header, .. } if !channels.contains(&header.channel_id) => {
                    return Err(format!(
                        "a message names channel {}, which is not defined before it",
                        header.channel_id
                    ));
                }
                _ => {}
            }
        }
        self.schemas = schemas;
        self.channels = channels;
        Ok(())
    }
}

/// Reads the MCAP file `path` as a stream reader does, handing each readable [`Piece`] to
/// `each` in file order, and says where and why reading stopped.
///
/// # Errors
/// [`Error::Io`] when the file cannot be read; [`Error::Usage`] when it does not start with
/// the MCAP magic; whatever `each` returns.
pub fn scan(path: &Path, mut each: impl FnMut(Piece) -> Result<()>) -> Result<ScanEnd> {
    let file = File::open(path).map_err(io_err(path))?;
    let file_bytes = file.metadata().map_err(io_err(path))?.len();
    let mut reader = BufReader::with_capacity(1 << 20, file);
    let mut magic = [0_u8; 8];
    if file_bytes < 8 || reader.read_exact(&mut magic).is_err() || magic != mcap::MAGIC {
        return Err(Error::Usage(format!(
            "{}: not an MCAP file (it does not start with the MCAP magic)",
            path.display()
        )));
    }
    let mut offset = 8_u64;
    let mut known = Known::default();
    let mut seen_header = false;
    let mut end = ScanEnd {
        file_bytes,
        readable_bytes: offset,
        complete: false,
        reason: String::new(),
        lost_messages: 0,
        lost_last_ns: None,
    };
    loop {
        let left = file_bytes - offset;
        if left == 0 {
            end.reason = "the file ends after a complete record, without data end, summary \
                          or footer: the recording was not finished"
                .into();
            break;
        }
        if left < 9 {
            end.reason = format!("the file ends inside the opening of a record at byte {offset}");
            break;
        }
        let mut head = [0_u8; 9];
        reader.read_exact(&mut head).map_err(io_err(path))?;
        let opcode = head[0];
        let len = u64::from_le_bytes(head[1..9].try_into().unwrap_or([0; 8]));
        let name = record_name(opcode);
        if len > left - 9 {
            end.reason = if len == u64::MAX {
                format!(
                    "the {name} record at byte {offset} still has the placeholder length \
                     2^64-1: it was being written when the recording ended"
                )
            } else {
                format!(
                    "the file ends inside the {name} record at byte {offset} ({} of its {len} \
                     bytes are there)",
                    left - 9
                )
            };
            if opcode == op::CHUNK {
                let mut partial = Vec::new();
                reader.read_to_end(&mut partial).map_err(io_err(path))?;
                (end.lost_messages, end.lost_last_ns) = count_partial_chunk(&partial);
            }
            break;
        }
        let mut body = vec![0_u8; usize::try_from(len).unwrap_or(usize::MAX)];
        reader.read_exact(&mut body).map_err(io_err(path))?;
        let next = offset + 9 + len;
        let record = match mcap::parse_record(opcode, &body) {
            Ok(r) => r,
            Err(e) => {
                end.reason = format!("the {name} record at byte {offset} cannot be read: {e}");
                break;
            }
        };
        if !seen_header && !matches!(record, Record::Header(_)) {
            end.reason = format!("the first record (byte {offset}) is a {name}, not the header");
            break;
        }
        let piece = match record {
            Record::Header(h) => {
                seen_header = true;
                Some(Piece::Header {
                    profile: h.profile,
                    library: h.library,
                })
            }
            Record::Chunk { header, data } => {
                match crate::recording::mcap_file::chunk_records(header.clone(), &data) {
                    Ok(records) => {
                        if let Err(why) = known.admit(&records) {
                            end.reason =
                                format!("the chunk at byte {offset} is inconsistent: {why}");
                            break;
                        }
                        Some(Piece::Chunk { header, records })
                    }
                    Err(why) => {
                        end.reason = format!("the chunk at byte {offset} cannot be read: {why}");
                        break;
                    }
                }
            }
            r @ (Record::Schema { .. } | Record::Channel(_) | Record::Message { .. }) => {
                let r = r.into_owned();
                if let Err(why) = known.admit(std::slice::from_ref(&r)) {
                    end.reason =
                        format!("the {name} record at byte {offset} is inconsistent: {why}");
                    break;
                }
                Some(Piece::Loose(r))
            }
            Record::DataEnd(_) | Record::Footer(_) => {
                end.readable_bytes = next;
                end.complete = true;
                end.reason = format!(
                    "the {name} record at byte {offset} ends the data: the recording was finished"
                );
                break;
            }
            // Indexes and statistics are rebuilt; attachments and metadata are not carried.
            _ => None,
        };
        if let Some(p) = piece {
            each(p)?;
        }
        offset = next;
        end.readable_bytes = offset;
    }
    Ok(end)
}

/// Adds one record of the input to `w`, keeping schema and channel ids.
fn copy_record(w: &mut mcap::Writer<BufWriter<File>>, r: &Record<'_>) -> mcap::McapResult<()> {
    match r {
        Record::Schema { header, data } => {
            w.add_schema_with_id(header.id, &header.name, &header.encoding, data)?;
        }
        Record::Channel(c) => {
            w.add_channel_with_id(
                c.id,
                c.schema_id,
                &c.topic,
                &c.message_encoding,
                &c.metadata,
            )?;
        }
        Record::Message { header, data } => {
            w.write_to_known_channel(header, data)?;
        }
        _ => {}
    }
    Ok(())
}

/// What is learnt about the channels while copying.
#[derive(Debug, Default)]
struct Tally {
    schemas: BTreeMap<u16, String>,
    channels: BTreeMap<u16, ChannelKept>,
}

impl Tally {
    fn note(&mut self, r: &Record<'_>) {
        match r {
            Record::Schema { header, .. } => {
                self.schemas.insert(header.id, header.name.clone());
            }
            Record::Channel(c) => {
                self.channels.entry(c.id).or_insert_with(|| ChannelKept {
                    id: c.id,
                    topic: c.topic.clone(),
                    schema: self.schemas.get(&c.schema_id).cloned().unwrap_or_default(),
                    messages: 0,
                    first_ns: None,
                    last_ns: None,
                });
            }
            Record::Message {
                header:
                    MessageHeader {
                        channel_id,
                        log_time,
                        ..
                    },
                ..
            } => {
                if let Some(c) = self.channels.get_mut(channel_id) {
                    c.messages += 1;
                    c.first_ns = Some(c.first_ns.map_or(*log_time, |f| f.min(*log_time)));
                    c.last_ns = Some(c.last_ns.map_or(*log_time, |l| l.max(*log_time)));
                }
            }
            _ => {}
        }
    }
}

/// Rewrites `opts.input` into a complete file `opts.output`: every message up to the last
/// complete chunk, in the same chunks, then the summary, indexes and footer.
///
/// # Errors
/// [`Error::Usage`] when the output is the input, or exists and may not be replaced, or the
/// input is not an MCAP file or holds no header; [`Error::Io`] when a file cannot be read or
/// written (a partly written output is removed).
pub fn recover(opts: &RecoverOptions) -> Result<Recovery> {
    let same = match (
        std::fs::canonicalize(&opts.input),
        std::fs::canonicalize(&opts.output),
    ) {
        (Ok(a), Ok(b)) => a == b,
        _ => opts.input == opts.output,
    };
    if same {
        return Err(Error::Usage(format!(
            "recover: the output must be another file than the input ({})",
            opts.input.display()
        )));
    }
    // Read the input's start first, so that a wrong input leaves no output behind.
    File::open(&opts.input).map_err(io_err(&opts.input))?;
    let out = create_output(&opts.output, opts.overwrite, "--overwrite")?;
    let result = write_recovered(opts, out);
    if result.is_err() {
        let _ = std::fs::remove_file(&opts.output);
    }
    result
}

fn write_recovered(opts: &RecoverOptions, out: File) -> Result<Recovery> {
    let out_err = |e: mcap::McapError| Error::Io {
        path: opts.output.clone(),
        source: match e {
            mcap::McapError::Io(e) => e,
            other => std::io::Error::other(other.to_string()),
        },
    };
    let mut out = Some(out);
    let mut writer: Option<mcap::Writer<BufWriter<File>>> = None;
    let mut tally = Tally::default();
    let mut chunks = 0_u64;
    let end = scan(&opts.input, |piece| {
        match piece {
            Piece::Header { profile, library } => {
                let Some(file) = out.take() else {
                    return Ok(());
                };
                let library = format!(
                    "{library}; recovered by sff_twin {}",
                    env!("CARGO_PKG_VERSION")
                );
                writer = Some(
                    mcap::WriteOptions::new()
                        .profile(profile)
                        .library(library)
                        .compression(None)
                        .chunk_size(Some(CHUNK_BYTES))
                        .create(BufWriter::new(file))
                        .map_err(out_err)?,
                );
            }
            Piece::Chunk { records, .. } => {
                if let Some(w) = writer.as_mut() {
                    for r in &records {
                        tally.note(r);
                        copy_record(w, r).map_err(out_err)?;
                    }
                    // The same chunk boundaries as the input.
                    w.flush().map_err(out_err)?;
                    chunks += 1;
                }
            }
            Piece::Loose(r) => {
                if let Some(w) = writer.as_mut() {
                    tally.note(&r);
                    copy_record(w, &r).map_err(out_err)?;
                }
            }
        }
        Ok(())
    })?;
    let Some(mut writer) = writer else {
        return Err(Error::Usage(format!(
            "{}: no MCAP header record: nothing to recover ({})",
            opts.input.display(),
            end.reason
        )));
    };
    writer.finish().map_err(out_err)?;
    let file = writer.into_inner().into_inner().map_err(|e| Error::Io {
        path: opts.output.clone(),
        source: e.into_error(),
    })?;
    file.sync_all().map_err(io_err(&opts.output))?;
    let output_bytes = file.metadata().map_err(io_err(&opts.output))?.len();
    let channels: Vec<ChannelKept> = tally.channels.into_values().collect();
    let messages = channels.iter().map(|c| c.messages).sum();
    let first_ns = channels.iter().filter_map(|c| c.first_ns).min();
    let last_ns = channels.iter().filter_map(|c| c.last_ns).max();
    Ok(Recovery {
        input: opts.input.clone(),
        output: opts.output.clone(),
        input_bytes: end.file_bytes,
        readable_bytes: end.readable_bytes,
        discarded_bytes: if end.complete {
            0
        } else {
            end.file_bytes - end.readable_bytes
        },
        input_was_complete: end.complete,
        stopped_because: end.reason,
        chunks,
        messages,
        first_ns,
        last_ns,
        channels,
        lost_messages: end.lost_messages,
        lost_last_ns: end.lost_last_ns,
        output_bytes,
    })
}

/// Seconds, for a report (`-` for none).
fn secs(ns: Option<u64>) -> String {
    ns.map_or_else(|| "-".into(), |t| format!("{:.3} s", t as f64 * 1e-9))
}

impl Recovery {
    /// The report `sff_twin recover` prints: what was kept, what was lost, per channel.
    pub fn report(&self) -> String {
        let mut s = format!(
            "recovered {} -> {} ({} bytes)\n",
            self.input.display(),
            self.output.display(),
            self.output_bytes
        );
        s.push_str(&format!(
            "kept: {} messages on {} channels in {} chunks, log time {} to {}; {} of the \
             input's {} bytes readable\n",
            self.messages,
            self.channels.len(),
            self.chunks,
            secs(self.first_ns),
            secs(self.last_ns),
            self.readable_bytes,
            self.input_bytes
        ));
        if self.input_was_complete {
            s.push_str(&format!(
                "lost: nothing ({}); its summary was rebuilt\n",
                self.stopped_because
            ));
        } else if self.discarded_bytes == 0 {
            s.push_str(&format!(
                "lost: no byte of the file ({}); what the node had not yet written in a \
                 complete chunk, at most `record.chunk_s` of messages, never reached it\n",
                self.stopped_because
            ));
        } else {
            let inside = if self.lost_messages > 0 {
                format!(
                    "; {} complete messages inside it, up to {}, are not kept",
                    self.lost_messages,
                    secs(self.lost_last_ns)
                )
            } else {
                String::new()
            };
            s.push_str(&format!(
                "lost: {} bytes after byte {}: {}{inside}\n",
                self.discarded_bytes, self.readable_bytes, self.stopped_because
            ));
        }
        for c in &self.channels {
            s.push_str(&format!(
                "  {}  {}  {} messages, {} to {}\n",
                c.topic,
                if c.schema.is_empty() { "-" } else { &c.schema },
                c.messages,
                secs(c.first_ns),
                secs(c.last_ns)
            ));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use std::borrow::Cow;

    use super::*;

    /// Writes 30 messages of a one-field type on channel `/b`, 0.1 s apart from 0, closing
    /// the chunk after each message `k` for which `flush_after(k)` holds.
    fn write_thirty<W: std::io::Write + std::io::Seek>(
        w: &mut mcap::Writer<W>,
        flush_after: impl Fn(u32) -> bool,
    ) {
        let schema = w.add_schema("a/msg/B", "ros2msg", b"int32 x\n").unwrap();
        let channel = w
            .add_channel(schema, "/b", "cdr", &BTreeMap::new())
            .unwrap();
        for k in 0..30_u32 {
            let t = u64::from(k) * 100_000_000;
            let header = MessageHeader {
                channel_id: channel,
                sequence: k,
                log_time: t,
                publish_time: t,
            };
            w.write_to_known_channel(&header, &[0, 1, 0, 0, 7, 0, 0, 0])
                .unwrap();
            if flush_after(k) {
                w.flush().unwrap();
            }
        }
    }

    /// A record's data, for records built by hand.
    fn owned(data: &[u8]) -> Cow<'static, [u8]> {
        Cow::Owned(data.to_vec())
    }

    #[test]
    fn default_output_inserts_recovered_before_the_extension() {
        assert_eq!(
            default_output(Path::new("/lab/run.mcap")),
            PathBuf::from("/lab/run.recovered.mcap")
        );
        assert_eq!(
            default_output(Path::new("run")),
            PathBuf::from("run.recovered")
        );
    }

    #[test]
    fn records_naming_undefined_ids_are_refused_and_nothing_is_learnt() {
        let mut k = Known::default();
        let schema = Record::Schema {
            header: mcap::records::SchemaHeader {
                id: 1,
                name: "a/msg/B".into(),
                encoding: "ros2msg".into(),
            },
            data: owned(b"int32 x\n"),
        };
        let channel = |schema_id| {
            Record::Channel(mcap::records::Channel {
                id: 3,
                schema_id,
                topic: "/b".into(),
                message_encoding: "cdr".into(),
                metadata: BTreeMap::new(),
            })
        };
        let message = Record::Message {
            header: MessageHeader {
                channel_id: 3,
                sequence: 1,
                log_time: 5,
                publish_time: 5,
            },
            data: owned(&[0, 1, 0, 0]),
        };
        let e = k.admit(&[channel(2)]).unwrap_err();
        assert!(e.contains("schema 2"), "{e}");
        let e = k.admit(std::slice::from_ref(&message)).unwrap_err();
        assert!(e.contains("channel 3"), "{e}");
        assert!(k.channels.is_empty() && k.schemas.is_empty());
        k.admit(&[schema, channel(1), message]).unwrap();
        assert!(k.channels.contains(&3) && k.schemas.contains(&1));
    }

    #[test]
    fn partial_chunks_count_only_their_complete_messages() {
        // An uncompressed chunk header, then two messages of 4 data bytes, the second cut.
        let mut b = Vec::new();
        for v in [10_u64, 20, 999] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b.extend_from_slice(&0_u32.to_le_bytes()); // CRC
        b.extend_from_slice(&0_u32.to_le_bytes()); // compression ""
        b.extend_from_slice(&u64::MAX.to_le_bytes()); // compressed size
        let message = |t: u64| {
            let mut m = vec![op::MESSAGE];
            m.extend_from_slice(&(2_u64 + 4 + 8 + 8 + 4).to_le_bytes());
            m.extend_from_slice(&1_u16.to_le_bytes());
            m.extend_from_slice(&7_u32.to_le_bytes());
            m.extend_from_slice(&t.to_le_bytes());
            m.extend_from_slice(&t.to_le_bytes());
            m.extend_from_slice(&[0, 1, 0, 0]);
            m
        };
        b.extend(message(10));
        b.extend(message(15));
        let whole = b.len();
        b.extend(&message(20)[..20]);
        assert_eq!(count_partial_chunk(&b), (2, Some(15)));
        assert_eq!(count_partial_chunk(&b[..whole - 1]), (1, Some(10)));
        assert_eq!(count_partial_chunk(&b[..30]), (0, None));
    }

    #[test]
    fn a_chunk_left_with_the_placeholder_length_is_reported_and_earlier_chunks_kept() {
        // What a seeking writer leaves when killed: closed chunks, then one still open.
        let dir = std::env::temp_dir().join(format!("sff_twin_recover_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let input = dir.join("seeking.mcap");
        let file = BufWriter::new(File::create(&input).unwrap());
        let mut w = mcap::WriteOptions::new()
            .profile("ros2")
            .compression(None)
            .chunk_size(None)
            .create(file)
            .unwrap();
        write_thirty(&mut w, |k| k == 9 || k == 19);
        // Dropping the buffered file writes what it holds; the writer never finishes.
        drop(w.into_inner());
        let output = dir.join("seeking.recovered.mcap");
        let r = recover(&RecoverOptions::new(&input, None)).unwrap();
        assert_eq!(r.output, output);
        assert_eq!(r.messages, 20, "{r:?}");
        assert_eq!(r.chunks, 2);
        assert_eq!(r.last_ns, Some(1_900_000_000));
        assert!(
            r.stopped_because.contains("placeholder length 2^64-1"),
            "{r:?}"
        );
        assert_eq!((r.lost_messages, r.lost_last_ns), (10, Some(2_900_000_000)));
        assert!(r.discarded_bytes > 10 * 39, "{r:?}");
        let report = r.report();
        assert!(
            report.contains("kept: 20 messages on 1 channels in 2 chunks")
                && report.contains("10 complete messages inside it, up to 2.900 s, are not kept"),
            "{report}"
        );
        // The recovered file is complete and holds those 20.
        let again = recover(&RecoverOptions::new(&output, Some(dir.join("again.mcap")))).unwrap();
        assert!(
            again.input_was_complete && again.messages == 20,
            "{again:?}"
        );
        // Nothing is replaced without asking.
        let e = recover(&RecoverOptions::new(&input, None)).unwrap_err();
        assert!(
            matches!(e, Error::Usage(_)) && e.to_string().contains("--overwrite"),
            "{e}"
        );
        let e = recover(&RecoverOptions::new(&input, Some(input.clone()))).unwrap_err();
        assert!(e.to_string().contains("another file than the input"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn compressed_chunks_are_kept_up_to_the_cut_and_an_unknown_codec_is_named() {
        // What `ros2 bag record` writes by default: zstd chunks (and lz4 where told), cut
        // inside the last chunk by a crash.
        let dir =
            std::env::temp_dir().join(format!("sff_twin_recover_zstd_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for (name, codec) in [
            ("zstd", mcap::Compression::Zstd),
            ("lz4", mcap::Compression::Lz4),
        ] {
            let whole = dir.join(format!("{name}.mcap"));
            let mut w = mcap::WriteOptions::new()
                .profile("ros2")
                .compression(Some(codec))
                .chunk_size(None)
                .create(BufWriter::new(File::create(&whole).unwrap()))
                .unwrap();
            write_thirty(&mut w, |k| k % 10 == 9);
            w.finish().unwrap();
            drop(w);
            // Cut inside the third chunk: the first two are kept.
            let bytes = std::fs::read(&whole).unwrap();
            let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
            let third = &summary.chunk_indexes[2];
            assert_eq!(third.compression, name);
            let cut = dir.join(format!("{name}_cut.mcap"));
            let at = usize::try_from(third.chunk_start_offset).unwrap() + 20;
            std::fs::write(&cut, &bytes[..at]).unwrap();
            let r = recover(&RecoverOptions::new(&cut, None)).unwrap();
            assert_eq!((r.messages, r.chunks), (20, 2), "{name}: {r:?}");
            // A codec the reader does not have stops the reading at that chunk, by name.
            let mut odd = bytes.clone();
            let label = name.as_bytes();
            let mut patched = 0;
            for i in 0..odd.len() - label.len() {
                if &odd[i..i + label.len()] == label {
                    odd[i..i + 1].copy_from_slice(b"q");
                    patched += 1;
                }
            }
            assert!(patched > 0);
            let odd_path = dir.join(format!("{name}_odd.mcap"));
            std::fs::write(&odd_path, &odd).unwrap();
            let r = recover(&RecoverOptions::new(&odd_path, None)).unwrap();
            assert_eq!(r.messages, 0, "{name}: {r:?}");
            let want = format!("compressed with `q{}`", &name[1..]);
            assert!(
                r.stopped_because.contains(&want) && r.stopped_because.contains("zstd, lz4"),
                "{name}: {}",
                r.stopped_because
            );
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
