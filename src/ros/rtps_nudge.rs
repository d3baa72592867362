//! The node's answer to a sample RustDDS drops on a new Fast DDS writer: one RTPS ACKNACK,
//! sent by the node itself, that asks the writer for its first sample again.
//!
//! # What goes wrong without it
//!
//! A Fast DDS writer that already knows one of the node's readers sends its first HEARTBEAT
//! and DATA about 1 ms after announcing itself. RustDDS 0.15 drops both while it has no proxy
//! for that writer (`rtps/reader.rs`, `Reader::process_received_data`, the no-proxy branch,
//! and `Reader::handle_heartbeat_msg`). When it then matches the writer it sends a
//! pre-emptive ACKNACK with base 1 and an empty set (`Reader::send_preemptive_acknack_to`),
//! which Fast DDS does not take as a request for anything: it only restarts its periodic
//! heartbeat, and the lost sample comes back 3 s later, after `ros2 topic pub --once` or a
//! service client's first call has given up or exited. docs/UPSTREAM_RUSTDDS.md has the
//! trace and the numbers.
//!
//! # What the node does
//!
//! As soon as a remote writer on one of the node's command topics or service request topics
//! is matched, [`Nudger`] sends it, to the unicast UDP locators it announced in discovery, one
//! datagram built here ([`acknack_datagram`]): the RTPS header with this participant's GUID
//! prefix, INFO_DST with the writer's prefix, and an ACKNACK from the node's reader to the
//! writer, without the final flag, asking for sequence number 1, and the same again
//! [`REPEAT_AFTER`] later with the next count. A writer that holds sample 1 resends it at
//! once; one that has written nothing yet ignores the request; one whose history no longer
//! holds 1 answers with a GAP for it, which is the truth.
//!
//! The match is seen through the node's graph events (each RustDDS `RemoteWriterMatched`
//! becomes one, after the writer proxy exists); a scan of the discovery database every
//! [`SCAN_PERIOD`] catches a writer whose event was dropped from a full channel.
//!
//! # The ACKNACK count
//!
//! Fast DDS accepts an ACKNACK from a reader only if its count is above the last one it
//! accepted from that reader. RustDDS numbers its ACKNACKs to a writer 0, 1, 2, …, and its
//! 0 is the useless pre-emptive one. The nudge uses [`NUDGE_COUNT`] = 1 and its repeat 2: the
//! first is accepted whether it arrives before or after RustDDS's 0, and the pair costs RustDDS
//! its next two ACKNACKs (counts 1 and 2, positive acknowledgements of what the nudge brought,
//! which the writer then learns from the next one, at its next heartbeat).
//!
//! # Duplicates
//!
//! A sample the nudge makes the writer resend can reach the node twice only if the writer
//! also retransmits it on its own. RustDDS keeps, per writer proxy, the sequence numbers it
//! has received and drops a repeated one before it reaches any reader cache
//! (`rtps/reader.rs`, `process_received_data` → `RtpsWriterProxy::should_ignore_change`), so
//! a `set_torque` or `reset` request is never handed to the node twice. A proxy is made anew
//! only if the writer is lost and rediscovered; the nudger nudges each writer GUID once in
//! the life of the node, so it never asks a rediscovered writer for an old sample.
//!
//! # Which reader speaks
//!
//! A subscription's reader GUID is known exactly. ros2-client gives no access to the reader
//! of a service server, so for a service request writer the ACKNACK goes out once from each
//! reader of the node that is not a subscription (the node's readers as it announces them on
//! `ros_discovery_info`). The writer's participant looks the reader up among the readers it
//! has matched and ignores the others, so only the service's own request reader takes effect.

use std::collections::{HashMap, HashSet, VecDeque};
use std::net::{Ipv4Addr, Ipv6Addr, SocketAddr, UdpSocket};
use std::time::Duration;

use tokio::time::Instant;

use futures::StreamExt;
use futures::stream::BoxStream;
use ros2_client::dds::rustdds::GUID;
use ros2_client::dds::rustdds::discovery::DiscoveredWriterData;
use ros2_client::{Context, EntityKind, GraphEvent, Node, NodeEvent};

use crate::{Error, Result};

/// How often the discovery database is scanned for a matched writer whose graph event was
/// missed. A writer found by the scan is nudged at the second scan that sees it, so that its
/// proxy certainly exists by then.
pub const SCAN_PERIOD: Duration = Duration::from_millis(20);

/// The count field of the first nudge (see the module docs: accepted by Fast DDS after
/// RustDDS's pre-emptive ACKNACK 0, and above it); the repeat carries the next count.
pub const NUDGE_COUNT: i32 = 1;

/// When the nudge is repeated, after the first one. A writer whose event thread is late may
/// still count its first transmission as under way when the first nudge arrives, and then
/// ignores the request; the repeat finds it acknowledgeable. A sample that the two bring
/// twice is dropped by RustDDS (see "Duplicates").
pub const REPEAT_AFTER: Duration = Duration::from_millis(30);

/// The sequence number every nudge asks for: the first one a writer ever writes.
pub const FIRST_SEQUENCE_NUMBER: u32 = 1;

/// Length of one nudge datagram \[bytes\]: RTPS header 20, INFO_DST 16, ACKNACK 32.
pub const DATAGRAM_LEN: usize = 68;

/// RTPS protocol version written in the header (2.4, what RustDDS 0.15 writes).
const PROTOCOL_VERSION: [u8; 2] = [2, 4];
/// Vendor id written in the header: the one RustDDS uses for this participant (Atostek).
const VENDOR_ID: [u8; 2] = [0x01, 0x12];
/// Submessage ids (RTPS 2.5, table 9.9).
const INFO_DST: u8 = 0x0e;
const ACKNACK: u8 = 0x06;
/// Submessage flag E: the submessage is little endian.
const FLAG_LITTLE_ENDIAN: u8 = 0x01;

/// The datagram that asks `writer` to send `reader` its sample [`FIRST_SEQUENCE_NUMBER`]:
/// RTPS header (`our_prefix`), INFO_DST (`writer`'s prefix), ACKNACK without the final flag
/// (reader and writer entity ids, SequenceNumberSet base 1 with bit 0 set, `count`), all
/// little endian.
pub fn acknack_datagram(our_prefix: [u8; 12], reader: GUID, writer: GUID, count: i32) -> Vec<u8> {
    let reader = reader.to_bytes();
    let writer = writer.to_bytes();
    let mut m = Vec::with_capacity(DATAGRAM_LEN);
    // Header: "RTPS", version, vendor, GUID prefix of the sender.
    m.extend_from_slice(b"RTPS");
    m.extend_from_slice(&PROTOCOL_VERSION);
    m.extend_from_slice(&VENDOR_ID);
    m.extend_from_slice(&our_prefix);
    // INFO_DST: the following submessage is for the writer's participant.
    m.extend_from_slice(&[INFO_DST, FLAG_LITTLE_ENDIAN]);
    m.extend_from_slice(&12u16.to_le_bytes());
    m.extend_from_slice(&writer[..12]);
    // ACKNACK: readerId, writerId, readerSNState, count.
    m.extend_from_slice(&[ACKNACK, FLAG_LITTLE_ENDIAN]);
    m.extend_from_slice(&28u16.to_le_bytes());
    m.extend_from_slice(&reader[12..]);
    m.extend_from_slice(&writer[12..]);
    // SequenceNumberSet: base (high i32, low u32), numBits, one bitmap word whose most
    // significant bit stands for `base` itself.
    m.extend_from_slice(&0i32.to_le_bytes());
    m.extend_from_slice(&FIRST_SEQUENCE_NUMBER.to_le_bytes());
    m.extend_from_slice(&1u32.to_le_bytes());
    m.extend_from_slice(&0x8000_0000u32.to_le_bytes());
    m.extend_from_slice(&count.to_le_bytes());
    m
}

/// Where a nudge may go: the unicast UDP addresses among `locators`, never a multicast or an
/// unspecified one.
fn unicast_targets(w: &DiscoveredWriterData) -> Vec<SocketAddr> {
    w.writer_proxy
        .unicast_locator_list
        .iter()
        .filter(|l| l.is_udp())
        .map(|l| SocketAddr::from(*l))
        .filter(|a| !a.ip().is_multicast() && !a.ip().is_unspecified() && a.port() != 0)
        .collect()
}

/// One datagram and where it goes.
type Addressed = (Vec<u8>, SocketAddr);

/// The readers of one node and the writers that must be nudged toward them.
#[derive(Debug)]
struct Watch {
    /// This participant's GUID prefix.
    prefix: [u8; 12],
    /// DDS topic name of each command subscription → its reader.
    subscriptions: HashMap<String, GUID>,
    /// DDS topic names of the service request topics.
    requests: HashSet<String>,
    /// The node's readers that are not subscriptions (the request readers among them).
    request_readers: Vec<GUID>,
}

impl Watch {
    /// The readers `w` must hear from, or none when `w` is not on a watched topic or is one
    /// of this participant's own writers.
    fn readers_for(&self, w: &DiscoveredWriterData) -> Vec<GUID> {
        if w.writer_proxy.remote_writer_guid.prefix.as_ref() == self.prefix {
            return Vec::new();
        }
        let topic = &w.publication_topic_data.topic_name;
        if let Some(r) = self.subscriptions.get(topic) {
            vec![*r]
        } else if self.requests.contains(topic) {
            self.request_readers.clone()
        } else {
            Vec::new()
        }
    }
}

/// Sends each newly matched writer on the node's command and request topics the ACKNACK of
/// the module docs, once. Made by [`Nudger::new`], run by [`Nudger::run`].
pub struct Nudger {
    context: Context,
    watch: Watch,
    socket_v4: UdpSocket,
    socket_v6: Option<UdpSocket>,
    /// Writers already nudged (for the life of the node; see "Duplicates").
    nudged: HashSet<GUID>,
    /// Writers on watched topics seen by the last scan and not yet nudged.
    pending: HashSet<GUID>,
    /// The node's graph events.
    events: BoxStream<'static, NodeEvent>,
    /// Repeats still to send: when, and the datagrams with their destinations.
    repeats: VecDeque<(Instant, Vec<Addressed>)>,
    /// Datagrams sent so far.
    sent: u64,
}

impl std::fmt::Debug for Nudger {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Nudger")
            .field("watch", &self.watch)
            .field("nudged", &self.nudged.len())
            .field("sent", &self.sent)
            .finish_non_exhaustive()
    }
}

/// The reader GUIDs `node` announces on `ros_discovery_info` (ros2-client keeps them
/// private to its `NodeEntitiesInfo`, whose serialized form is the ROS message
/// `rmw_dds_common/NodeEntitiesInfo`, field `reader_gid_seq`).
fn node_readers(context: &Context, node: &Node) -> Result<Vec<GUID>> {
    let info = context.participant_entities_info();
    let me = node.fully_qualified_name();
    let entry = info
        .nodes()
        .iter()
        .find(|n| n.fully_qualified_name() == me)
        .ok_or_else(|| Error::Ros(format!("node {me} is not in its own participant's info")))?;
    let value = serde_json::to_value(entry).map_err(|e| Error::Ros(format!("{me}: {e}")))?;
    let gids = value["reader_gid_seq"]
        .as_array()
        .ok_or_else(|| Error::Ros(format!("{me}: entities info has no reader_gid_seq")))?;
    gids.iter()
        .map(|g| {
            let bytes: Vec<u8> = serde_json::from_value(g.clone())
                .map_err(|e| Error::Ros(format!("{me}: reader gid {g}: {e}")))?;
            let first: [u8; 16] =
                bytes
                    .get(..16)
                    .and_then(|b| b.try_into().ok())
                    .ok_or_else(|| {
                        Error::Ros(format!(
                            "{me}: reader gid of {} bytes, expected at least 16",
                            bytes.len()
                        ))
                    })?;
            Ok(GUID::from_bytes(first))
        })
        .collect()
}

/// `/ns/path` for `path` relative to `namespace` (`/` or `/a[/b…]`).
fn full_name(namespace: &str, path: &str) -> String {
    if namespace == "/" {
        format!("/{path}")
    } else {
        format!("{namespace}/{path}")
    }
}

impl Nudger {
    /// Watches `node`: `subscriptions` are (topic path relative to the node's namespace, the
    /// subscription's reader GUID), `services` the service names relative to it (their
    /// request topics `rq/<ns>/<name>Request` are watched). Call after [`Node::spinner`]
    /// (the graph events come from the spinner) and after every reader is created.
    ///
    /// # Errors
    /// [`Error::Ros`] when the node's readers cannot be read from its participant's entities
    /// info, or [`Error::Io`] when no UDP socket can be opened.
    pub fn new(
        context: &Context,
        node: &Node,
        subscriptions: &[(&str, GUID)],
        services: &[&str],
    ) -> Result<Self> {
        let ns = node.namespace();
        let subs: HashMap<String, GUID> = subscriptions
            .iter()
            .map(|(path, guid)| (format!("rt{}", full_name(ns, path)), *guid))
            .collect();
        let requests = services
            .iter()
            .map(|s| format!("rq{}Request", full_name(ns, s)))
            .collect();
        let own: HashSet<GUID> = subs.values().copied().collect();
        let request_readers = node_readers(context, node)?
            .into_iter()
            .filter(|g| !own.contains(g))
            .collect();
        let prefix_guid =
            ros2_client::dds::rustdds::RTPSEntity::guid(&context.domain_participant());
        let mut prefix = [0u8; 12];
        prefix.copy_from_slice(prefix_guid.prefix.as_ref());
        let events = node
            .status_receiver()
            .ok_or_else(|| Error::Ros("the nudger needs the node's spinner to exist".into()))?;
        let socket_v4 = open(SocketAddr::from((Ipv4Addr::UNSPECIFIED, 0)))?;
        // An IPv6 socket only where IPv6 exists; the node speaks IPv4 otherwise.
        let socket_v6 = open(SocketAddr::from((Ipv6Addr::UNSPECIFIED, 0))).ok();
        Ok(Self {
            context: context.clone(),
            watch: Watch {
                prefix,
                subscriptions: subs,
                requests,
                request_readers,
            },
            socket_v4,
            socket_v6,
            nudged: HashSet::new(),
            pending: HashSet::new(),
            events: events.boxed(),
            repeats: VecDeque::new(),
            sent: 0,
        })
    }

    /// Runs [`Nudger::run`] on a thread of its own, under `SCHED_FIFO` at `priority` when the
    /// process may (the middleware's own priority: a nudge that waits behind a loaded machine
    /// reaches a one-shot writer after it has gone). The thread ends with the node.
    ///
    /// # Errors
    /// [`Error::Io`] when the thread or its timer runtime cannot be made.
    pub fn spawn(self, priority: i32) -> Result<std::thread::JoinHandle<()>> {
        let io = |source| Error::Io {
            path: "<nudge thread>".into(),
            source,
        };
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .build()
            .map_err(io)?;
        std::thread::Builder::new()
            .name("sff_twin-nudge".into())
            .spawn(move || {
                let param = libc::sched_param {
                    sched_priority: priority,
                };
                // SAFETY: pid 0 is this thread; `param` is a valid sched_param.
                if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
                    log::debug!(
                        "nudge thread at normal priority: {}",
                        std::io::Error::last_os_error()
                    );
                }
                runtime.block_on(self.run());
            })
            .map_err(io)
    }

    /// Nudges until the node's event stream ends (the node is dropped) or the task is
    /// aborted.
    pub async fn run(mut self) {
        let mut scan = tokio::time::interval(SCAN_PERIOD);
        scan.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            let next_repeat = self.repeats.front().map(|(at, _)| *at);
            tokio::select! {
                event = self.events.next() => match event {
                    Some(NodeEvent::Graph(GraphEvent::EntityDeclared(e)))
                        if e.kind == EntityKind::Publisher =>
                    {
                        self.on_matched(&e.node_name);
                    }
                    Some(_) => {}
                    None => break,
                },
                _ = scan.tick() => self.scan(),
                _ = tokio::time::sleep_until(next_repeat.unwrap_or_else(Instant::now)),
                    if next_repeat.is_some() =>
                {
                    if let Some((_, datagrams)) = self.repeats.pop_front() {
                        for (datagram, to) in &datagrams {
                            self.send(datagram, to);
                        }
                    }
                }
            }
        }
        log::debug!("nudger stopped after {} datagrams", self.sent);
    }

    /// A writer was matched: `label` is ros2-client's `guid:<GUID as Debug>` for it.
    fn on_matched(&mut self, label: &str) {
        let writers = self.context.domain_participant().discovered_writers();
        if let Some(w) = writers
            .iter()
            .find(|w| format!("guid:{:?}", w.writer_proxy.remote_writer_guid) == label)
        {
            self.nudge(w);
        }
    }

    /// Nudges the watched writers seen by the previous scan too and not nudged yet.
    fn scan(&mut self) {
        let writers = self.context.domain_participant().discovered_writers();
        let mut still = HashSet::new();
        for w in &writers {
            let guid = w.writer_proxy.remote_writer_guid;
            if self.nudged.contains(&guid) || self.watch.readers_for(w).is_empty() {
                continue;
            }
            if self.pending.contains(&guid) {
                self.nudge(w);
            } else {
                still.insert(guid);
            }
        }
        self.pending = still;
    }

    /// Sends `w` one ACKNACK from each reader it must hear from, once in the node's life.
    fn nudge(&mut self, w: &DiscoveredWriterData) {
        let writer = w.writer_proxy.remote_writer_guid;
        let readers = self.watch.readers_for(w);
        if readers.is_empty() || !self.nudged.insert(writer) {
            return;
        }
        self.pending.remove(&writer);
        let targets = unicast_targets(w);
        if targets.is_empty() {
            log::debug!(
                "writer {writer:?} on {} announced no unicast UDP locator; not nudged",
                w.publication_topic_data.topic_name
            );
            return;
        }
        let mut repeat = Vec::new();
        for reader in readers {
            let first = acknack_datagram(self.watch.prefix, reader, writer, NUDGE_COUNT);
            let again = acknack_datagram(self.watch.prefix, reader, writer, NUDGE_COUNT + 1);
            for to in &targets {
                self.send(&first, to);
                repeat.push((again.clone(), *to));
            }
        }
        self.repeats
            .push_back((Instant::now() + REPEAT_AFTER, repeat));
        log::debug!(
            "nudged writer {writer:?} on {} at {targets:?}",
            w.publication_topic_data.topic_name
        );
    }
}

impl Nudger {
    /// Sends one datagram to `to` from the socket of its address family.
    fn send(&mut self, datagram: &[u8], to: &SocketAddr) {
        let socket = match to {
            SocketAddr::V4(_) => Some(&self.socket_v4),
            SocketAddr::V6(_) => self.socket_v6.as_ref(),
        };
        let Some(socket) = socket else { return };
        match socket.send_to(datagram, to) {
            Ok(_) => self.sent += 1,
            Err(e) => log::debug!("nudge to {to} not sent: {e}"),
        }
    }
}

/// A non-blocking UDP socket bound to `addr` (an unspecified address, port chosen by the
/// system).
fn open(addr: SocketAddr) -> Result<UdpSocket> {
    let io = |source| Error::Io {
        path: format!("<udp socket {addr}>").into(),
        source,
    };
    let s = UdpSocket::bind(addr).map_err(io)?;
    s.set_nonblocking(true).map_err(io)?;
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn guid(prefix: u8, entity: [u8; 4]) -> GUID {
        let mut b = [prefix; 16];
        b[12..].copy_from_slice(&entity);
        GUID::from_bytes(b)
    }

    /// Byte layout from the RTPS 2.5 specification: header (8.3.3, 9.4.4), INFO_DST
    /// (8.3.7.7, 9.4.5.8), ACKNACK (8.3.7.1, 9.4.5.2), SequenceNumberSet (9.4.2.6: base as
    /// high/low, numBits, bitmap words with bit 0 as the MSB), little endian (flag E).
    #[test]
    fn acknack_datagram_layout() {
        let ours = [0xa0; 12];
        // A user reader (kind 0x04, no key) and a Fast DDS user writer (kind 0x03).
        let reader = guid(0xa0, [0x00, 0x00, 0x12, 0x04]);
        let writer = guid(0x01, [0x00, 0x00, 0x15, 0x03]);
        let m = acknack_datagram(ours, reader, writer, 7);
        assert_eq!(m.len(), DATAGRAM_LEN);
        assert_eq!(&m[0..8], b"RTPS\x02\x04\x01\x12");
        assert_eq!(&m[8..20], &ours);
        assert_eq!(&m[20..24], &[0x0e, 0x01, 12, 0]);
        assert_eq!(&m[24..36], &[0x01; 12]);
        // ACKNACK without the final flag (0x02): the writer must respond.
        assert_eq!(&m[36..40], &[0x06, 0x01, 28, 0]);
        assert_eq!(&m[40..44], &[0x00, 0x00, 0x12, 0x04]);
        assert_eq!(&m[44..48], &[0x00, 0x00, 0x15, 0x03]);
        assert_eq!(&m[48..56], &[0, 0, 0, 0, 1, 0, 0, 0], "base = 1");
        assert_eq!(&m[56..60], &[1, 0, 0, 0], "numBits = 1");
        assert_eq!(&m[60..64], &[0, 0, 0, 0x80], "bit for sequence number 1");
        assert_eq!(&m[64..68], &[7, 0, 0, 0], "count");
        // The submessage lengths add up to the datagram.
        assert_eq!(20 + 4 + 12 + 4 + 28, m.len());
    }

    #[test]
    fn names_follow_the_ros_topic_mapping() {
        assert_eq!(
            format!("rt{}", full_name("/", "torque_cmd")),
            "rt/torque_cmd"
        );
        assert_eq!(
            format!("rq{}Request", full_name("/arm", "set_torque")),
            "rq/arm/set_torqueRequest"
        );
    }
}
