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

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;

use mcap::records::MessageHeader;
use serde::Serialize;

use crate::ros::msgs::Time;
use crate::{Error, Result};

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
}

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

impl Stream {
    /// Every stream, in channel order.
    pub const ALL: [Stream; 6] = [
        Stream::JointStates,
        Stream::TipDeflection,
        Stream::TipPosition,
        Stream::NaturalFrequencies,
        Stream::Diagnostics,
        Stream::Clock,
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

/// What a finished recording holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordSummary {
    /// The file written.
    pub path: PathBuf,
    /// Messages written, per stream in [`Stream::ALL`] order.
    pub messages: [u64; 6],
    /// Messages the publish side dropped because the writer fell behind.
    pub dropped: u64,
}

/// The publish side of a recording: cheap to clone, never blocks.
#[derive(Debug, Clone)]
pub struct Tap {
    tx: SyncSender<Entry>,
    dropped: Arc<AtomicU64>,
}

impl Tap {
    /// Queues `msg`, published on `stream` with stamp `stamp`, for the file. Never waits:
    /// when the writer is behind (or already finished) the message is counted as dropped.
    pub fn record<M: Serialize>(&self, stream: Stream, stamp: Time, msg: &M) {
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

/// A recording in progress: the writer thread and the way to finish it.
#[derive(Debug)]
pub struct Recorder {
    tap: Tap,
    path: PathBuf,
    thread: Option<JoinHandle<Result<[u64; 6]>>>,
}

fn mcap_err(path: &Path, e: mcap::McapError) -> Error {
    Error::Io {
        path: path.to_path_buf(),
        source: std::io::Error::other(e),
    }
}

/// Opens the file, writes the header, schemas and channels.
fn open_writer(path: &Path, namespace: &str) -> Result<(mcap::Writer<BufWriter<File>>, [u16; 6])> {
    let file = File::create(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut writer = mcap::WriteOptions::new()
        .profile("ros2")
        .library(concat!("sff_twin ", env!("CARGO_PKG_VERSION")))
        .compression(None)
        .create(BufWriter::new(file))
        .map_err(|e| mcap_err(path, e))?;
    let mut channels = [0_u16; 6];
    for s in Stream::ALL {
        let schema = writer
            .add_schema(s.type_name(), "ros2msg", s.definition().as_bytes())
            .map_err(|e| mcap_err(path, e))?;
        channels[s.index()] = writer
            .add_channel(schema, &s.topic(namespace), "cdr", &BTreeMap::new())
            .map_err(|e| mcap_err(path, e))?;
    }
    Ok((writer, channels))
}

/// The writer thread: writes each queued message until [`Entry::Finish`] or until every
/// sender is gone, then finishes the file.
fn write_loop(
    path: &Path,
    mut writer: mcap::Writer<BufWriter<File>>,
    channels: [u16; 6],
    rx: Receiver<Entry>,
) -> Result<[u64; 6]> {
    let mut counts = [0_u64; 6];
    let mut sequence = [0_u32; 6];
    while let Ok(Entry::Message {
        stream,
        time_ns,
        data,
    }) = rx.recv()
    {
        let i = stream.index();
        sequence[i] = sequence[i].wrapping_add(1);
        writer
            .write_to_known_channel(
                &MessageHeader {
                    channel_id: channels[i],
                    sequence: sequence[i],
                    log_time: time_ns,
                    publish_time: time_ns,
                },
                &data,
            )
            .map_err(|e| mcap_err(path, e))?;
        counts[i] += 1;
    }
    writer.finish().map_err(|e| mcap_err(path, e))?;
    drop(writer);
    Ok(counts)
}

impl Recorder {
    /// Creates `path` and starts the writer thread for the node in `namespace`.
    ///
    /// # Errors
    /// [`Error::Io`] when the file cannot be created or its header written.
    pub fn start(path: &Path, namespace: &str) -> Result<Recorder> {
        let (writer, channels) = open_writer(path, namespace)?;
        let (tx, rx) = sync_channel(QUEUE_CAPACITY);
        let owned = path.to_path_buf();
        let thread = std::thread::Builder::new()
            .name("sff_twin-record".into())
            .spawn(move || write_loop(&owned, writer, channels, rx))
            .map_err(|source| Error::Io {
                path: PathBuf::from("<recording thread>"),
                source,
            })?;
        Ok(Recorder {
            tap: Tap {
                tx,
                dropped: Arc::new(AtomicU64::new(0)),
            },
            path: path.to_path_buf(),
            thread: Some(thread),
        })
    }

    /// A publish-side handle.
    pub fn tap(&self) -> Tap {
        self.tap.clone()
    }

    /// Writes what is queued, then the summary and footer, and closes the file. Messages
    /// recorded through a [`Tap`] after this are dropped.
    ///
    /// # Errors
    /// [`Error::Io`] when writing failed (the file is then incomplete).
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
        let _ = self.tap.tx.send(Entry::Finish);
        let messages = thread.join().map_err(|_| Error::Io {
            path: self.path.clone(),
            source: std::io::Error::other("the recording thread panicked"),
        })??;
        Ok(RecordSummary {
            path: self.path.clone(),
            messages,
            dropped: self.tap.dropped.load(Ordering::Relaxed),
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

    #[test]
    fn a_finished_file_has_the_footer_magic_and_the_drop_count() {
        let dir = std::env::temp_dir().join(format!("sff_twin_rec_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("unit.mcap");
        let rec = Recorder::start(&path, "/").unwrap();
        let tap = rec.tap();
        for k in 0..10 {
            tap.record(
                Stream::Clock,
                Time { sec: k, nanosec: 0 },
                &crate::ros::msgs::Clock {
                    clock: Time { sec: k, nanosec: 0 },
                },
            );
        }
        let summary = rec.finish().unwrap();
        assert_eq!(summary.messages[Stream::Clock.index()], 10);
        assert_eq!(summary.dropped, 0);
        // After the end: counted as dropped, not written.
        tap.record(
            Stream::Clock,
            Time::default(),
            &crate::ros::msgs::Clock::default(),
        );
        assert_eq!(tap.dropped.load(Ordering::Relaxed), 1);
        let bytes = std::fs::read(&path).unwrap();
        let magic = b"\x89MCAP0\r\n";
        assert_eq!(&bytes[..8], magic);
        assert_eq!(&bytes[bytes.len() - 8..], magic);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
