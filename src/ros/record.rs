//! Recording: every topic the node publishes, written to an MCAP file in the ROS 2 profile,
//! so that `ros2 bag play`, `ros2 bag info` and Foxglove read it as a rosbag2 recording.
//!
//! The file follows the MCAP ROS 2 conventions: header profile `ros2`; one schema per message
//! type, named `pkg/msg/Name`, encoding `ros2msg`, whose data is the type's full message
//! definition followed by the definition of every type it depends on (each after a line of
//! 80 `=` and a `MSG: pkg/Name` line); one channel per topic (absolute topic name, message
//! encoding `cdr`); each message the CDR bytes that go on the wire (4-byte encapsulation
//! header, little endian), with log time and publish time equal to the message's stamp
//! (simulation time) \[ns\].
//!
//! The publish side ([`Tap::record`]) only serialises the message and hands the bytes to a
//! bounded channel with `try_send`: it never waits, and never touches the file. When the
//! channel is full (the disk cannot keep up) the message is dropped from the recording and
//! counted. A writer thread owns the file; [`Recorder::finish`] (also run when the
//! [`Recorder`] is dropped) drains the channel, writes the summary and footer and closes it,
//! so a node stopped by SIGINT or SIGTERM leaves a complete, indexed file.
//!
//! What a crash costs is bounded. The writer holds the chunk being filled in memory and
//! writes it whole, with its message indexes, once its messages span `record.chunk_s` of
//! message time or it has been open that long in wall time (or holds [`CHUNK_BYTES`]): the
//! file on disk is always a header and a sequence of complete chunks, which a stream reader
//! reads up to the last one, and a process killed at any moment loses at most the chunk in
//! progress. A sync thread makes the written chunks durable (fdatasync) at least every
//! `record.sync_s`, so a power cut loses at most that much more. [`recover`] turns such a file
//! into a complete one.
//!
//! When writing fails (a full disk, an I/O error) the recording stops and the twin runs on:
//! the file is cut back to its last complete chunk, the failure is logged once in plain
//! words and reported by [`RecordingHealth`] on `/diagnostics`, and the publish side skips
//! the recording from then on.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use mcap::records::MessageHeader;
use serde::Serialize;

use crate::ros::msgs::{DiagnosticArray, DiagnosticStatus, KeyValue, Time};
use crate::{Error, Result};

pub mod recover;

/// Messages the channel to the writer thread holds before the publish side starts dropping
/// (several seconds of every stream at the highest publish rate, 1 kHz).
pub const QUEUE_CAPACITY: usize = 16_384;

/// The CDR encapsulation header of a little-endian plain CDR payload (representation
/// identifier `CDR_LE`, options 0), as DDS puts it in front of every serialized sample.
const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// The separator rosbag2 writes between the definitions of a `ros2msg` schema.
const SEPARATOR: &str =
    "================================================================================";

/// A topic the node publishes, as the recording knows it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Stream {
    /// `joint_states` (`sensor_msgs/msg/JointState`).
    JointStates,
    /// `tip_deflection` (`sff_twin_msgs/msg/TipDeflection`).
    TipDeflection,
    /// `tip_position` (`geometry_msgs/msg/PointStamped`).
    TipPosition,
    /// `natural_frequencies` (`sff_twin_msgs/msg/NaturalFrequencies`).
    NaturalFrequencies,
    /// `/diagnostics` (`diagnostic_msgs/msg/DiagnosticArray`).
    Diagnostics,
    /// `/clock` (`rosgraph_msgs/msg/Clock`).
    Clock,
    /// `sensors` (`sff_twin_msgs/msg/Sensors`).
    Sensors,
    /// `estimate` (`sff_twin_msgs/msg/Estimate`, shadow mode).
    Estimate,
}

/// How many streams there are ([`Stream::ALL`]).
const STREAMS: usize = 8;

// Message definitions of the standard types (their `.msg` files without comments).
const TIME: &str = "int32 sec\nuint32 nanosec\n";
const HEADER: &str = "builtin_interfaces/Time stamp\nstring frame_id\n";
const POINT: &str = "float64 x\nfloat64 y\nfloat64 z\n";
const JOINT_STATE: &str = "std_msgs/Header header\nstring[] name\nfloat64[] position\n\
                           float64[] velocity\nfloat64[] effort\n";
const POINT_STAMPED: &str = "std_msgs/Header header\ngeometry_msgs/Point point\n";
const DIAGNOSTIC_ARRAY: &str =
    "std_msgs/Header header\ndiagnostic_msgs/DiagnosticStatus[] status\n";
const DIAGNOSTIC_STATUS: &str = "byte OK=0\nbyte WARN=1\nbyte ERROR=2\nbyte STALE=3\n\
                                 byte level\nstring name\nstring message\nstring hardware_id\n\
                                 diagnostic_msgs/KeyValue[] values\n";
const KEY_VALUE: &str = "string key\nstring value\n";
const CLOCK: &str = "builtin_interfaces/Time clock\n";
const TIP_DEFLECTION: &str = include_str!("../../msg_defs/sff_twin_msgs/msg/TipDeflection.msg");
const NATURAL_FREQUENCIES: &str =
    include_str!("../../msg_defs/sff_twin_msgs/msg/NaturalFrequencies.msg");
const SENSORS: &str = include_str!("../../msg_defs/sff_twin_msgs/msg/Sensors.msg");
const ESTIMATE: &str = include_str!("../../msg_defs/sff_twin_msgs/msg/Estimate.msg");

impl Stream {
    /// Every stream, in channel order.
    pub const ALL: [Stream; STREAMS] = [
        Stream::JointStates,
        Stream::TipDeflection,
        Stream::TipPosition,
        Stream::NaturalFrequencies,
        Stream::Diagnostics,
        Stream::Clock,
        Stream::Sensors,
        Stream::Estimate,
    ];

    /// The topic name: relative to the node's namespace, or absolute (`/diagnostics`,
    /// `/clock`).
    pub fn name(self) -> &'static str {
        match self {
            Stream::JointStates => "joint_states",
            Stream::TipDeflection => "tip_deflection",
            Stream::TipPosition => "tip_position",
            Stream::NaturalFrequencies => "natural_frequencies",
            Stream::Diagnostics => "/diagnostics",
            Stream::Clock => "/clock",
            Stream::Sensors => "sensors",
            Stream::Estimate => "estimate",
        }
    }

    /// The absolute topic name in `namespace` (`/` or `/a[/b…]`).
    pub fn topic(self, namespace: &str) -> String {
        let name = self.name();
        if name.starts_with('/') {
            name.to_string()
        } else if namespace == "/" {
            format!("/{name}")
        } else {
            format!("{namespace}/{name}")
        }
    }

    /// The ROS type name, `pkg/msg/Name`.
    pub fn type_name(self) -> &'static str {
        match self {
            Stream::JointStates => "sensor_msgs/msg/JointState",
            Stream::TipDeflection => "sff_twin_msgs/msg/TipDeflection",
            Stream::TipPosition => "geometry_msgs/msg/PointStamped",
            Stream::NaturalFrequencies => "sff_twin_msgs/msg/NaturalFrequencies",
            Stream::Diagnostics => "diagnostic_msgs/msg/DiagnosticArray",
            Stream::Clock => "rosgraph_msgs/msg/Clock",
            Stream::Sensors => "sff_twin_msgs/msg/Sensors",
            Stream::Estimate => "sff_twin_msgs/msg/Estimate",
        }
    }

    /// The full `ros2msg` definition: the type's own text, then each dependency (depth
    /// first, each once) after the separator line and `MSG: pkg/Name`.
    pub fn definition(self) -> String {
        let (own, deps): (&str, &[(&str, &str)]) = match self {
            Stream::JointStates => (
                JOINT_STATE,
                &[
                    ("std_msgs/Header", HEADER),
                    ("builtin_interfaces/Time", TIME),
                ],
            ),
            Stream::TipDeflection => (
                TIP_DEFLECTION,
                &[
                    ("std_msgs/Header", HEADER),
                    ("builtin_interfaces/Time", TIME),
                    ("geometry_msgs/Point", POINT),
                ],
            ),
            Stream::TipPosition => (
                POINT_STAMPED,
                &[
                    ("std_msgs/Header", HEADER),
                    ("builtin_interfaces/Time", TIME),
                    ("geometry_msgs/Point", POINT),
                ],
            ),
            Stream::NaturalFrequencies => (
                NATURAL_FREQUENCIES,
                &[
                    ("std_msgs/Header", HEADER),
                    ("builtin_interfaces/Time", TIME),
                ],
            ),
            Stream::Diagnostics => (
                DIAGNOSTIC_ARRAY,
                &[
                    ("std_msgs/Header", HEADER),
                    ("builtin_interfaces/Time", TIME),
                    ("diagnostic_msgs/DiagnosticStatus", DIAGNOSTIC_STATUS),
                    ("diagnostic_msgs/KeyValue", KEY_VALUE),
                ],
            ),
            Stream::Clock => (CLOCK, &[("builtin_interfaces/Time", TIME)]),
            Stream::Sensors => (
                SENSORS,
                &[
                    ("std_msgs/Header", HEADER),
                    ("builtin_interfaces/Time", TIME),
                ],
            ),
            Stream::Estimate => (
                ESTIMATE,
                &[
                    ("std_msgs/Header", HEADER),
                    ("builtin_interfaces/Time", TIME),
                    ("geometry_msgs/Point", POINT),
                ],
            ),
        };
        let mut text = own.trim_end().to_string();
        for (name, body) in deps {
            text.push_str(&format!("\n{SEPARATOR}\nMSG: {name}\n{}", body.trim_end()));
        }
        text.push('\n');
        text
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// The CDR bytes of `msg` as they go on the wire: encapsulation header, then the
/// little-endian body.
///
/// # Errors
/// [`Error::Ros`] when serde refuses the value (it cannot for the node's message types).
pub fn serialize_cdr<M: Serialize>(msg: &M) -> Result<Vec<u8>> {
    let mut bytes = Vec::with_capacity(128);
    bytes.extend_from_slice(&CDR_LE_HEADER);
    cdr_encoding::to_writer::<M, byteorder::LittleEndian, _>(&mut bytes, msg)
        .map_err(|e| Error::Ros(format!("CDR serialisation for the recording: {e}")))?;
    Ok(bytes)
}

/// One serialized message on its way to the writer thread.
#[derive(Debug)]
enum Entry {
    Message {
        stream: Stream,
        time_ns: u64,
        data: Vec<u8>,
    },
    Finish,
}

/// Default of `record.chunk_s` and `record.sync_s` \[s\].
pub const DEFAULT_PERIOD_S: f64 = 1.0;

/// Message bytes after which a chunk is closed even before `record.chunk_s` has passed.
pub const CHUNK_BYTES: u64 = 1024 * 1024;

/// Bytes a message record adds to its data: opcode, length, channel, sequence, two times.
const MESSAGE_OVERHEAD: u64 = 1 + 8 + 2 + 4 + 8 + 8;

/// "No stamp yet" in [`Health::last_stamp_ns`].
const NO_STAMP: u64 = u64::MAX;

/// How a recording is written.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordSettings {
    /// The file.
    pub path: PathBuf,
    /// The node's namespace, `/` or `/a[/b…]` (the prefix of its relative topics).
    pub namespace: String,
    /// Replace the file if it exists (else starting is refused).
    pub overwrite: bool,
    /// A chunk is closed, and so readable after a crash, once its messages span this much
    /// message time or it has been open this long \[s\] (`record.chunk_s`).
    pub chunk_s: f64,
    /// The file is synced to the disk at least this often \[s\] (`record.sync_s`).
    pub sync_s: f64,
}

impl RecordSettings {
    /// Settings for `path` in namespace `/`: an existing file refused, 1 s chunks, a sync
    /// every second.
    pub fn new(path: impl Into<PathBuf>) -> Self {
        Self {
            path: path.into(),
            namespace: "/".into(),
            overwrite: false,
            chunk_s: DEFAULT_PERIOD_S,
            sync_s: DEFAULT_PERIOD_S,
        }
    }
}

/// The refusal of an existing output file.
fn exists_error(path: &Path, option: &str) -> Error {
    let size = std::fs::metadata(path)
        .map(|m| format!(" ({} bytes)", m.len()))
        .unwrap_or_default();
    Error::Usage(format!(
        "{}: the file exists{size}; it is not replaced: choose another name, or add {option} \
         to replace it",
        path.display()
    ))
}

/// Refuses `path` when it exists and `overwrite` is not set: what `--record` checks before
/// the node starts.
///
/// # Errors
/// [`Error::Usage`] naming the file, its size and `--record-overwrite`.
pub fn refuse_existing(path: &Path, overwrite: bool) -> Result<()> {
    if !overwrite && std::fs::symlink_metadata(path).is_ok() {
        return Err(exists_error(path, "--record-overwrite"));
    }
    Ok(())
}

/// Creates `path` for writing: replacing an existing file only when `overwrite`; else an
/// existing file is refused with an error that names `option`.
pub(crate) fn create_output(path: &Path, overwrite: bool, option: &str) -> Result<File> {
    let mut open = std::fs::OpenOptions::new();
    open.read(true).write(true);
    if overwrite {
        open.create(true).truncate(true);
    } else {
        open.create_new(true);
    }
    open.open(path).map_err(|source| {
        if source.kind() == std::io::ErrorKind::AlreadyExists {
            exists_error(path, option)
        } else {
            Error::Io {
                path: path.to_path_buf(),
                source,
            }
        }
    })
}

/// What the writer thread, the sync thread and `/diagnostics` share about a recording.
#[derive(Debug)]
struct Health {
    path: PathBuf,
    /// Set when the recording stopped on an error: the publish side then skips it.
    stopped: AtomicBool,
    /// Bytes of the file up to the end of its last complete chunk.
    bytes: AtomicU64,
    /// Of those, the bytes the last sync made durable.
    synced: AtomicU64,
    /// Messages in the complete chunks.
    messages: AtomicU64,
    /// Latest log time in the complete chunks \[ns\], or [`NO_STAMP`].
    last_stamp_ns: AtomicU64,
    /// Why the recording stopped, in plain words (the first failure only).
    failure: Mutex<Option<String>>,
}

impl Health {
    fn new(path: &Path) -> Self {
        Self {
            path: path.to_path_buf(),
            stopped: AtomicBool::new(false),
            bytes: AtomicU64::new(0),
            synced: AtomicU64::new(0),
            messages: AtomicU64::new(0),
            last_stamp_ns: AtomicU64::new(NO_STAMP),
            failure: Mutex::new(None),
        }
    }

    fn stopped(&self) -> bool {
        self.stopped.load(Ordering::Relaxed)
    }

    fn failure(&self) -> Option<String> {
        self.failure
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    /// What the file holds: bytes, messages and the last stamp of its complete chunks.
    fn kept(&self) -> String {
        let stamp = match self.last_stamp_ns.load(Ordering::Relaxed) {
            NO_STAMP => "no stamp yet".to_string(),
            ns => format!("last stamp {:.3} s", ns as f64 * 1e-9),
        };
        format!(
            "{} bytes, {} messages, {stamp}",
            self.bytes.load(Ordering::Relaxed),
            self.messages.load(Ordering::Relaxed)
        )
    }

    /// Stops the recording because `doing` failed with `error`: records and logs it once
    /// (a later failure, a consequence of the first, is not reported again).
    fn stop(&self, doing: &str, error: &std::io::Error) {
        let mut failure = self.failure.lock().unwrap_or_else(|e| e.into_inner());
        if failure.is_some() {
            return;
        }
        let text = format!(
            "recording stopped: {doing} {} failed: {error}; the file keeps {} up to its last \
             complete chunk (`sff_twin recover {}` completes it); the twin runs on unrecorded",
            self.path.display(),
            self.kept(),
            self.path.display()
        );
        log::error!("{text}");
        *failure = Some(text);
        self.stopped.store(true, Ordering::Relaxed);
    }
}

/// The state of a recording as `/diagnostics` reports it: a cheap handle on the writer's
/// figures.
#[derive(Debug, Clone)]
pub struct RecordingHealth(Arc<Health>);

impl RecordingHealth {
    /// Why the recording stopped, when it did.
    pub fn failure(&self) -> Option<String> {
        self.0.failure()
    }

    /// The value of the `recording` key: the failure in plain words, or what the file holds.
    pub fn describe(&self) -> String {
        self.failure().unwrap_or_else(|| {
            format!(
                "recording to {}: {} in complete chunks, {} bytes synced to disk",
                self.0.path.display(),
                self.0.kept(),
                self.0.synced.load(Ordering::Relaxed)
            )
        })
    }

    /// Adds the `recording` key to the first status of `msg`; after a failure the status is
    /// raised to WARN (an ERROR stays) and its message says that the recording stopped.
    pub fn annotate(&self, msg: &mut DiagnosticArray) {
        let Some(status) = msg.status.first_mut() else {
            return;
        };
        status.values.push(KeyValue {
            key: "recording".into(),
            value: self.describe(),
        });
        if self.failure().is_some() {
            let note = format!(
                "recording to {} stopped (see recording)",
                self.0.path.display()
            );
            if status.level < DiagnosticStatus::WARN {
                status.level = DiagnosticStatus::WARN;
                status.message = note;
            } else {
                status.message = format!("{}; {note}", status.message);
            }
        }
    }
}

/// What a finished recording holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordSummary {
    /// The file written.
    pub path: PathBuf,
    /// Messages written, per stream in [`Stream::ALL`] order.
    pub messages: [u64; STREAMS],
    /// Messages the publish side dropped because the writer fell behind.
    pub dropped: u64,
    /// Size of the file.
    pub bytes: u64,
}

/// The publish side of a recording: cheap to clone, never blocks.
#[derive(Debug, Clone)]
pub struct Tap {
    tx: SyncSender<Entry>,
    dropped: Arc<AtomicU64>,
    health: Arc<Health>,
}

impl Tap {
    /// Queues `msg`, published on `stream` with stamp `stamp`, for the file. Never waits:
    /// when the writer is behind (or already finished) the message is counted as dropped;
    /// after the recording stopped on an error it is skipped.
    pub fn record<M: Serialize>(&self, stream: Stream, stamp: Time, msg: &M) {
        if self.health.stopped() {
            return;
        }
        let Ok(data) = serialize_cdr(msg) else {
            self.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        };
        let time_ns =
            u64::try_from(stamp.sec).unwrap_or(0) * 1_000_000_000 + u64::from(stamp.nanosec);
        match self.tx.try_send(Entry::Message {
            stream,
            time_ns,
            data,
        }) {
            Ok(()) => {}
            Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                self.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

/// The file as the MCAP writer sees it: append-only, its length shared with the writer
/// thread (which so knows where the last complete chunk ends). Unbuffered: the MCAP writer
/// holds each chunk in memory and hands it over whole, then its message indexes.
struct Sink {
    file: File,
    len: Arc<AtomicU64>,
}

impl Write for Sink {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.file.write(buf)?;
        self.len.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Seek for Sink {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        match pos {
            SeekFrom::Current(0) => Ok(self.len.load(Ordering::Relaxed)),
            other => Err(std::io::Error::new(
                std::io::ErrorKind::Unsupported,
                format!("the recording is written append-only (asked to seek to {other:?})"),
            )),
        }
    }
}

/// An MCAP error as the I/O error it carries (the OS's words), or as text.
fn io_error(e: mcap::McapError) -> std::io::Error {
    match e {
        mcap::McapError::Io(e) => e,
        other => std::io::Error::other(other.to_string()),
    }
}

/// The chunk being filled.
#[derive(Debug)]
struct OpenChunk {
    /// When its first message came (wall time).
    since: Instant,
    first_ns: u64,
    last_ns: u64,
    bytes: u64,
    messages: [u64; STREAMS],
}

/// The writer thread's side: the MCAP writer and the bookkeeping of complete chunks.
struct FileWriter {
    mcap: Option<mcap::Writer<Sink>>,
    /// A second handle on the file: to cut an incomplete chunk off and for the last sync.
    file: File,
    len: Arc<AtomicU64>,
    health: Arc<Health>,
    channels: [u16; STREAMS],
    sequence: [u32; STREAMS],
    /// Messages in complete chunks, per stream.
    counts: [u64; STREAMS],
    open: Option<OpenChunk>,
    chunk_ns: u64,
    chunk_wall: Duration,
}

impl FileWriter {
    /// Creates the file and writes the header and a first chunk with the schemas and
    /// channels, so that even a recording that ends within its first chunk names its topics.
    fn create(settings: &RecordSettings, health: Arc<Health>) -> Result<FileWriter> {
        let path = &settings.path;
        let file = create_output(path, settings.overwrite, "--record-overwrite")?;
        let io = |source| Error::Io {
            path: path.clone(),
            source,
        };
        let second = file.try_clone().map_err(io)?;
        let len = Arc::new(AtomicU64::new(0));
        let sink = Sink {
            file,
            len: len.clone(),
        };
        let mut writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("sff_twin ", env!("CARGO_PKG_VERSION")))
            .compression(None)
            // Chunks are held in memory and written whole: no placeholder length ever
            // reaches the disk. They are closed here, by time and size, not by the writer.
            .disable_seeking(true)
            .chunk_size(None)
            .create(sink)
            .map_err(|e| io(io_error(e)))?;
        let mut channels = [0_u16; STREAMS];
        for s in Stream::ALL {
            let schema = writer
                .add_schema(s.type_name(), "ros2msg", s.definition().as_bytes())
                .map_err(|e| io(io_error(e)))?;
            channels[s.index()] = writer
                .add_channel(
                    schema,
                    &s.topic(&settings.namespace),
                    "cdr",
                    &BTreeMap::new(),
                )
                .map_err(|e| io(io_error(e)))?;
        }
        writer.flush().map_err(|e| io(io_error(e)))?;
        health
            .bytes
            .store(len.load(Ordering::Relaxed), Ordering::Relaxed);
        Ok(FileWriter {
            mcap: Some(writer),
            file: second,
            len,
            health,
            channels,
            sequence: [0; STREAMS],
            counts: [0; STREAMS],
            open: None,
            chunk_ns: (settings.chunk_s * 1e9).round() as u64,
            chunk_wall: Duration::from_secs_f64(settings.chunk_s),
        })
    }

    /// When the open chunk must be closed by wall time.
    fn deadline(&self) -> Option<Instant> {
        self.open.as_ref().map(|c| c.since + self.chunk_wall)
    }

    fn writer(&mut self) -> std::io::Result<&mut mcap::Writer<Sink>> {
        self.mcap
            .as_mut()
            .ok_or_else(|| std::io::Error::other("the recording was already closed"))
    }

    /// Writes one message, first closing the open chunk when the message would make it
    /// span `chunk_s` of message time or when it is full.
    fn write(&mut self, stream: Stream, time_ns: u64, data: &[u8]) -> std::io::Result<()> {
        if let Some(c) = &self.open {
            let span = c.last_ns.max(time_ns) - c.first_ns.min(time_ns);
            if span >= self.chunk_ns || c.bytes >= CHUNK_BYTES {
                self.close_chunk()?;
            }
        }
        let i = stream.index();
        self.sequence[i] = self.sequence[i].wrapping_add(1);
        let header = MessageHeader {
            channel_id: self.channels[i],
            sequence: self.sequence[i],
            log_time: time_ns,
            publish_time: time_ns,
        };
        self.writer()?
            .write_to_known_channel(&header, data)
            .map_err(io_error)?;
        let c = self.open.get_or_insert_with(|| OpenChunk {
            since: Instant::now(),
            first_ns: time_ns,
            last_ns: time_ns,
            bytes: 0,
            messages: [0; STREAMS],
        });
        c.first_ns = c.first_ns.min(time_ns);
        c.last_ns = c.last_ns.max(time_ns);
        c.bytes += data.len() as u64 + MESSAGE_OVERHEAD;
        c.messages[i] += 1;
        Ok(())
    }

    /// Counts the open chunk's messages as kept, once it is in the file.
    fn commit(&mut self, chunk: OpenChunk) {
        for (n, m) in self.counts.iter_mut().zip(chunk.messages) {
            *n += m;
        }
        let h = &self.health;
        h.messages
            .fetch_add(chunk.messages.iter().sum(), Ordering::Relaxed);
        let last = h.last_stamp_ns.load(Ordering::Relaxed);
        h.last_stamp_ns.store(
            if last == NO_STAMP {
                chunk.last_ns
            } else {
                last.max(chunk.last_ns)
            },
            Ordering::Relaxed,
        );
        h.bytes
            .store(self.len.load(Ordering::Relaxed), Ordering::Relaxed);
    }

    /// Writes the open chunk and its message indexes to the file.
    fn close_chunk(&mut self) -> std::io::Result<()> {
        if self.open.is_none() {
            return Ok(());
        }
        self.writer()?.flush().map_err(io_error)?;
        if let Some(chunk) = self.open.take() {
            self.commit(chunk);
        }
        Ok(())
    }

    /// Writes the last chunk, the summary and the footer, and syncs the file.
    fn finish(&mut self) -> std::io::Result<()> {
        self.writer()?.finish().map_err(io_error)?;
        if let Some(chunk) = self.open.take() {
            self.commit(chunk);
        }
        self.file.sync_all()?;
        let h = &self.health;
        h.synced
            .store(h.bytes.load(Ordering::Relaxed), Ordering::Relaxed);
        Ok(())
    }

    /// After a failure: nothing more goes to the file, and an incomplete chunk is cut off,
    /// so that the file ends with its last complete chunk.
    fn halt(&mut self) {
        if let Some(writer) = self.mcap.take() {
            // Not `finish`: the summary of a failed file would describe what is not there.
            drop(writer.into_inner());
        }
        let keep = self.health.bytes.load(Ordering::Relaxed);
        if self.len.load(Ordering::Relaxed) > keep
            && let Err(e) = self.file.set_len(keep)
        {
            log::error!(
                "{}: cutting the incomplete chunk off at byte {keep} failed: {e}",
                self.health.path.display()
            );
        }
    }
}

/// The writer thread: writes each queued message, closing chunks by time and size, until
/// [`Entry::Finish`] or until every sender is gone, then finishes the file. On a write error
/// the recording stops (the publish side is told through [`Health`]) and the thread ends.
fn write_loop(mut w: FileWriter, rx: Receiver<Entry>) -> Result<[u64; STREAMS]> {
    let outcome = loop {
        if w.health.stopped() {
            break Err(std::io::Error::other("stopped"));
        }
        let entry = match w.deadline() {
            None => rx.recv().ok(),
            Some(at) => match rx.recv_timeout(at.saturating_duration_since(Instant::now())) {
                Ok(entry) => Some(entry),
                Err(RecvTimeoutError::Timeout) => {
                    if let Err(e) = w.close_chunk() {
                        w.health.stop("writing", &e);
                    }
                    continue;
                }
                Err(RecvTimeoutError::Disconnected) => None,
            },
        };
        match entry {
            Some(Entry::Message {
                stream,
                time_ns,
                data,
            }) => {
                if let Err(e) = w.write(stream, time_ns, &data) {
                    w.health.stop("writing", &e);
                }
            }
            Some(Entry::Finish) | None if w.health.stopped() => {
                break Err(std::io::Error::other("stopped"));
            }
            Some(Entry::Finish) | None => match w.finish() {
                Ok(()) => break Ok(w.counts),
                Err(e) => {
                    w.health.stop("finishing", &e);
                    break Err(e);
                }
            },
        }
    };
    outcome.map_err(|_| {
        w.halt();
        Error::Io {
            path: w.health.path.clone(),
            source: std::io::Error::other(w.health.failure().unwrap_or_default()),
        }
    })
}

/// The sync thread: every `every`, makes what was written durable (fdatasync), and the
/// file's directory entry with the first sync. Off the real-time path and off the writer
/// thread, which never waits on it. Ends when `stop` is dropped or the recording stopped.
fn sync_loop(file: File, health: Arc<Health>, every: Duration, stop: Receiver<()>) {
    let mut first = true;
    loop {
        match stop.recv_timeout(every) {
            Err(RecvTimeoutError::Timeout) => {}
            Ok(()) | Err(RecvTimeoutError::Disconnected) => return,
        }
        if health.stopped() {
            return;
        }
        let bytes = health.bytes.load(Ordering::Relaxed);
        if !first && bytes == health.synced.load(Ordering::Relaxed) {
            continue;
        }
        if let Err(e) = file.sync_data() {
            health.stop("syncing", &e);
            return;
        }
        health.synced.store(bytes, Ordering::Relaxed);
        if first {
            first = false;
            let dir = match health.path.parent() {
                Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
                _ => PathBuf::from("."),
            };
            if let Err(e) = File::open(&dir).and_then(|d| d.sync_all()) {
                log::warn!(
                    "{}: syncing its directory failed ({e}): after a power cut the file may \
                     be missing",
                    health.path.display()
                );
            }
        }
    }
}

/// A recording in progress: the writer and sync threads and the way to finish them.
#[derive(Debug)]
pub struct Recorder {
    tap: Tap,
    path: PathBuf,
    thread: Option<JoinHandle<Result<[u64; STREAMS]>>>,
    sync_stop: Option<SyncSender<()>>,
    sync_thread: Option<JoinHandle<()>>,
}

impl Recorder {
    /// Creates the file `settings` names (refusing an existing one unless
    /// [`RecordSettings::overwrite`]), writes the header, schemas and channels, and starts the
    /// writer and sync threads.
    ///
    /// # Errors
    /// [`Error::Usage`] when the file exists and may not be replaced; [`Error::Io`] when it
    /// cannot be created or its start written.
    pub fn start(settings: &RecordSettings) -> Result<Recorder> {
        let health = Arc::new(Health::new(&settings.path));
        let writer = FileWriter::create(settings, health.clone())?;
        let thread_err = |source| Error::Io {
            path: PathBuf::from("<recording thread>"),
            source,
        };
        let sync_file = writer.file.try_clone().map_err(|source| Error::Io {
            path: settings.path.clone(),
            source,
        })?;
        let (tx, rx) = sync_channel(QUEUE_CAPACITY);
        let thread = std::thread::Builder::new()
            .name("sff_twin-record".into())
            .spawn(move || write_loop(writer, rx))
            .map_err(thread_err)?;
        let (sync_stop, stop_rx) = sync_channel(1);
        let every = Duration::from_secs_f64(settings.sync_s);
        let sync_health = health.clone();
        let sync_thread = std::thread::Builder::new()
            .name("sff_twin-sync".into())
            .spawn(move || sync_loop(sync_file, sync_health, every, stop_rx))
            .map_err(thread_err)?;
        Ok(Recorder {
            tap: Tap {
                tx,
                dropped: Arc::new(AtomicU64::new(0)),
                health,
            },
            path: settings.path.clone(),
            thread: Some(thread),
            sync_stop: Some(sync_stop),
            sync_thread: Some(sync_thread),
        })
    }

    /// A publish-side handle.
    pub fn tap(&self) -> Tap {
        self.tap.clone()
    }

    /// The recording's state, for `/diagnostics`.
    pub fn health(&self) -> RecordingHealth {
        RecordingHealth(self.tap.health.clone())
    }

    /// Writes what is queued, then the summary and footer, syncs and closes the file.
    /// Messages recorded through a [`Tap`] after this are dropped.
    ///
    /// # Errors
    /// [`Error::Io`] when writing failed, now or earlier (the file then ends with its last
    /// complete chunk; `sff_twin recover` completes it).
    pub fn finish(mut self) -> Result<RecordSummary> {
        self.finish_inner()
    }

    fn finish_inner(&mut self) -> Result<RecordSummary> {
        let Some(thread) = self.thread.take() else {
            return Err(Error::Io {
                path: self.path.clone(),
                source: std::io::Error::other("the recording was already finished"),
            });
        };
        // A blocking send: the queue drains in order, so everything before it is written.
        // (It fails only when the writer already stopped on an error.)
        let _ = self.tap.tx.send(Entry::Finish);
        let outcome = thread.join();
        self.sync_stop.take();
        if let Some(t) = self.sync_thread.take() {
            let _ = t.join();
        }
        let messages = outcome.map_err(|_| Error::Io {
            path: self.path.clone(),
            source: std::io::Error::other("the recording thread panicked"),
        })??;
        Ok(RecordSummary {
            path: self.path.clone(),
            messages,
            dropped: self.tap.dropped.load(Ordering::Relaxed),
            bytes: self.tap.health.bytes.load(Ordering::Relaxed),
        })
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if self.thread.is_some()
            && let Err(e) = self.finish_inner()
        {
            log::error!("recording not finished cleanly: {e}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros::msgs::{Header, JointState};

    #[test]
    fn definitions_list_each_dependency_once_after_the_separator() {
        let d = Stream::Diagnostics.definition();
        assert!(d.starts_with("std_msgs/Header header\n"), "{d}");
        for dep in [
            "MSG: std_msgs/Header\n",
            "MSG: builtin_interfaces/Time\n",
            "MSG: diagnostic_msgs/DiagnosticStatus\n",
            "MSG: diagnostic_msgs/KeyValue\n",
        ] {
            assert_eq!(d.matches(dep).count(), 1, "{dep} in {d}");
        }
        assert_eq!(d.matches(SEPARATOR).count(), 4);
        let t = Stream::TipDeflection.definition();
        assert!(t.contains("float64[] modal_coordinates"), "{t}");
        assert!(t.contains("MSG: geometry_msgs/Point\nfloat64 x"), "{t}");
        assert_eq!(Stream::Clock.topic("/arm1"), "/clock");
        assert_eq!(Stream::JointStates.topic("/arm1"), "/arm1/joint_states");
        assert_eq!(Stream::JointStates.topic("/"), "/joint_states");
    }

    #[test]
    fn cdr_bytes_carry_the_encapsulation_header_and_positional_fields() {
        let msg = JointState {
            header: Header {
                stamp: Time { sec: 2, nanosec: 5 },
                frame_id: String::new(),
            },
            name: vec!["a".into()],
            position: vec![1.5],
            velocity: vec![],
            effort: vec![],
        };
        let b = serialize_cdr(&msg).unwrap();
        assert_eq!(&b[..4], &CDR_LE_HEADER);
        // sec, nanosec, then the empty frame id: length 1 (the terminating NUL).
        assert_eq!(&b[4..8], &2_i32.to_le_bytes());
        assert_eq!(&b[8..12], &5_u32.to_le_bytes());
        assert_eq!(&b[12..16], &1_u32.to_le_bytes());
    }

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("sff_twin_rec_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(name);
        let _ = std::fs::remove_file(&path);
        path
    }

    fn clock(tap: &Tap, ns: u64) {
        let t = Time::from_nanos(ns as i64);
        tap.record(Stream::Clock, t, &crate::ros::msgs::Clock { clock: t });
    }

    /// (messages per chunk, span of each chunk [ns]) of the file as a stream reader reads it.
    fn chunks_of(path: &Path) -> (Vec<(usize, u64)>, recover::ScanEnd) {
        let mut chunks = Vec::new();
        let end = recover::scan(path, |p| {
            if let recover::Piece::Chunk { header, records } = p {
                let n = records
                    .iter()
                    .filter(|r| matches!(r, mcap::records::Record::Message { .. }))
                    .count();
                chunks.push((n, header.message_end_time - header.message_start_time));
            }
            Ok(())
        })
        .unwrap();
        (chunks, end)
    }

    #[test]
    fn a_finished_file_has_the_footer_magic_and_the_drop_count() {
        let path = scratch("unit.mcap");
        let rec = Recorder::start(&RecordSettings::new(&path)).unwrap();
        let tap = rec.tap();
        for k in 0..10 {
            clock(&tap, k * 1_000_000_000);
        }
        let summary = rec.finish().unwrap();
        assert_eq!(summary.messages[Stream::Clock.index()], 10);
        assert_eq!(summary.dropped, 0);
        // After the end: counted as dropped, not written.
        clock(&tap, 0);
        assert_eq!(tap.dropped.load(Ordering::Relaxed), 1);
        let bytes = std::fs::read(&path).unwrap();
        let magic = b"\x89MCAP0\r\n";
        assert_eq!(&bytes[..8], magic);
        assert_eq!(&bytes[bytes.len() - 8..], magic);
        assert_eq!(summary.bytes, bytes.len() as u64);
        // 10 messages over 9 s with 1 s chunks: the definitions, then one chunk per second.
        let (chunks, end) = chunks_of(&path);
        assert!(end.complete, "{end:?}");
        assert_eq!(
            chunks[0].0, 0,
            "the first chunk holds only schemas and channels"
        );
        assert_eq!(chunks[1..], vec![(1, 0); 10][..]);
        std::fs::remove_file(&path).unwrap();
    }

    /// A recording `name` with 0.5 s chunks of 3 s of message time at 100 Hz, queued within
    /// milliseconds of wall time.
    fn three_s_at_100_hz(name: &str) -> PathBuf {
        let path = scratch(name);
        let mut settings = RecordSettings::new(&path);
        settings.chunk_s = 0.5;
        let rec = Recorder::start(&settings).unwrap();
        let tap = rec.tap();
        for k in 0..300 {
            clock(&tap, k * 10_000_000);
        }
        rec.finish().unwrap();
        path
    }

    #[test]
    fn chunks_span_less_than_chunk_s_of_message_time() {
        let path = three_s_at_100_hz("span.mcap");
        let (chunks, _) = chunks_of(&path);
        assert_eq!(chunks[1..], vec![(50, 490_000_000); 6][..], "{chunks:?}");
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn an_open_chunk_is_written_after_chunk_s_of_wall_time() {
        let path = scratch("wall.mcap");
        let mut settings = RecordSettings::new(&path);
        settings.chunk_s = 0.2;
        settings.sync_s = 0.1;
        let rec = Recorder::start(&settings).unwrap();
        let tap = rec.tap();
        // A paused twin: the stamps do not advance, the wall clock closes the chunk.
        for _ in 0..10 {
            clock(&tap, 7_000_000_000);
        }
        std::thread::sleep(Duration::from_millis(600));
        // The file as a crash would leave it now: readable up to that chunk.
        let copy = scratch("wall_copy.mcap");
        std::fs::copy(&path, &copy).unwrap();
        let (chunks, end) = chunks_of(&copy);
        assert!(!end.complete);
        assert_eq!(chunks, vec![(0, 0), (10, 0)]);
        assert_eq!(end.readable_bytes, end.file_bytes, "{end:?}");
        let h = rec.health();
        let d = h.describe();
        assert!(
            d.contains("10 messages, last stamp 7.000 s")
                && d.contains(&format!("{} bytes synced", end.file_bytes)),
            "{d}"
        );
        rec.finish().unwrap();
        std::fs::remove_file(&path).unwrap();
        std::fs::remove_file(&copy).unwrap();
    }

    #[test]
    fn an_existing_file_is_refused_and_kept_unless_overwrite() {
        let path = scratch("exists.mcap");
        std::fs::write(&path, b"keep me").unwrap();
        let e = Recorder::start(&RecordSettings::new(&path)).unwrap_err();
        assert!(matches!(e, Error::Usage(_)), "{e:?}");
        assert!(e.to_string().contains("--record-overwrite"), "{e}");
        assert_eq!(std::fs::read(&path).unwrap(), b"keep me");
        let mut settings = RecordSettings::new(&path);
        settings.overwrite = true;
        Recorder::start(&settings).unwrap().finish().unwrap();
        assert_eq!(&std::fs::read(&path).unwrap()[..8], mcap::MAGIC);
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn a_failure_is_told_in_plain_words_and_raises_diagnostics_to_warn() {
        let h = Arc::new(Health::new(Path::new("/lab/run.mcap")));
        h.bytes.store(4096, Ordering::Relaxed);
        h.messages.store(123, Ordering::Relaxed);
        h.last_stamp_ns.store(2_500_000_000, Ordering::Relaxed);
        let health = RecordingHealth(h.clone());
        let status = |level: u8| DiagnosticArray {
            header: Default::default(),
            status: vec![DiagnosticStatus {
                level,
                message: "running".into(),
                ..Default::default()
            }],
        };
        let mut ok = status(DiagnosticStatus::OK);
        health.annotate(&mut ok);
        assert_eq!(ok.status[0].level, DiagnosticStatus::OK);
        h.stop("writing", &std::io::Error::from_raw_os_error(libc::ENOSPC));
        // A later failure does not replace the first.
        h.stop("syncing", &std::io::Error::from_raw_os_error(libc::EIO));
        let text = health.failure().unwrap();
        for w in [
            "writing /lab/run.mcap failed",
            "No space left on device",
            "4096 bytes, 123 messages, last stamp 2.500 s",
            "sff_twin recover /lab/run.mcap",
        ] {
            assert!(text.contains(w), "`{w}` in {text}");
        }
        let mut warn = status(DiagnosticStatus::OK);
        health.annotate(&mut warn);
        let s = &warn.status[0];
        assert_eq!(s.level, DiagnosticStatus::WARN);
        assert!(s.message.contains("stopped"), "{}", s.message);
        let kv = s.values.iter().find(|kv| kv.key == "recording").unwrap();
        assert_eq!(kv.value, text);
        let mut error = status(DiagnosticStatus::ERROR);
        health.annotate(&mut error);
        assert_eq!(error.status[0].level, DiagnosticStatus::ERROR);
        assert!(error.status[0].message.starts_with("running; recording"));
    }

    #[test]
    fn a_cut_file_recovers_every_complete_chunk_before_the_cut() {
        let path = three_s_at_100_hz("cut.mcap");
        let whole = std::fs::read(&path).unwrap();
        let cut = scratch("cut_part.mcap");
        let out = scratch("cut_out.mcap");
        let mut previous = 0;
        for len in (9..whole.len())
            .step_by(211)
            .chain([whole.len() - 1, whole.len()])
        {
            std::fs::write(&cut, &whole[..len]).unwrap();
            let mut opts = recover::RecoverOptions::new(&cut, Some(out.clone()));
            opts.overwrite = true;
            // Cut inside the header record: nothing to recover.
            let Ok(r) = recover::recover(&opts) else {
                assert!(len < 40 && previous == 0, "{len}");
                continue;
            };
            assert_eq!(r.messages % 50, 0, "whole chunks only: {r:?}");
            assert!(r.messages >= previous, "{len}: {r:?}");
            previous = r.messages;
            if !r.input_was_complete {
                assert_eq!(r.discarded_bytes + r.readable_bytes, len as u64, "{r:?}");
            }
            // The output is complete and holds what was kept, in the same chunks.
            let (chunks, end) = chunks_of(&out);
            assert!(end.complete, "{len}: {end:?}");
            assert_eq!(
                chunks.iter().map(|c| c.0 as u64).sum::<u64>(),
                r.messages,
                "{len}"
            );
        }
        assert_eq!(previous, 300);
        for p in [path, cut, out] {
            std::fs::remove_file(p).unwrap();
        }
    }
}
