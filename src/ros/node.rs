//! [`run`]: the node. It builds the DDS context on the configured domain, the node with every
//! configuration value declared as a ROS parameter, the topics and services of
//! ROS_INTERFACE.md, and then runs:
//!
//! - the real-time loop ([`RtLoop`]) on a thread of its own, publishing `joint_states`,
//!   `tip_deflection`, `tip_position` (and `/clock`) at each publish instant;
//! - on a small tokio runtime: the spinner (discovery, parameter services), one task per
//!   command subscription and per service, `/diagnostics` at 1 Hz and `natural_frequencies`;
//! - a rebuild thread that prepares a new model after a payload change, for the loop to swap in.
//!
//! Nothing on the tokio side ever waits for the loop longer than a channel send, and nothing
//! slow runs on the loop thread.

use std::path::PathBuf;
use std::pin::pin;
use std::sync::atomic::{AtomicI64, Ordering};
use std::sync::mpsc::{Receiver, Sender, SyncSender, TrySendError, channel, sync_channel};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use futures::StreamExt;
use ros2_client::{
    Context, ContextOptions, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher,
    QosProfile, Server, ServiceMapping, ServiceTypeName,
    qos::{Durability, History, Reliability, WhenFull},
};

use crate::config::{ClockMode, Config, Live};
use crate::model::{
    Boundary, Centrifugal, FrequencyRequest, ModelError, Spectrum, natural_frequencies,
};
use crate::ros::msgs::{
    Clock, DiagnosticArray, DiagnosticStatus, Float64, Float64MultiArray,
    GetNaturalFrequenciesRequest, GetNaturalFrequenciesResponse, Header, JointState, KeyValue,
    NaturalFrequencies, Point, PointStamped, SetBoolRequest, SetBoolResponse, SetTorqueRequest,
    SetTorqueResponse, StepRequest, StepResponse, Time, TipDeflection, TriggerRequest,
    TriggerResponse,
};
use crate::ros::params::{self, LiveConfig};
use crate::ros::realtime::{
    CommandLimits, Control, Drive, Hold, IO_PRIORITY, Pacing, Plant, Rejected, RtLoop, Sample,
    Sink, Stats, TRANSPORT_PRIORITY, Timing, check_speed, check_torque, monotonic_ns, pin_threads,
    release_free_heap, request_fifo, request_fifo_for_threads, request_normal,
};
use crate::ros::record::{RecordSettings, Recorder, Stream, Tap};
use crate::ros::services::{Frequencies, Query, Solver};
use crate::ros::{guard, plant};
use crate::{Error, Result};

/// How the node presents itself: name, namespace, domain and the ROS-style overrides.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunOptions {
    /// Node name (default `sff_twin`).
    pub node_name: String,
    /// Absolute namespace, `/` or `/a[/b…]` (default `/`).
    pub namespace: String,
    /// DDS domain id (ROS_DOMAIN_ID), 0..=232.
    pub domain_id: u16,
    /// ROS 2 parameter files applied on top of the configuration, in order.
    pub params_files: Vec<PathBuf>,
    /// `name:=value` overrides applied after the files, in order.
    pub overrides: Vec<String>,
    /// Record every published topic into this MCAP file ([`crate::ros::record`]).
    pub record: Option<PathBuf>,
    /// Replace the `record` file if it exists (else starting is refused).
    pub record_overwrite: bool,
}

impl RunOptions {
    /// The default node name.
    pub const DEFAULT_NODE_NAME: &'static str = "sff_twin";

    /// Defaults: node `sff_twin` in `/`, domain 0, no overrides.
    pub fn new() -> Self {
        Self {
            node_name: Self::DEFAULT_NODE_NAME.to_string(),
            namespace: "/".to_string(),
            domain_id: 0,
            params_files: Vec::new(),
            overrides: Vec::new(),
            record: None,
            record_overwrite: false,
        }
    }

    /// Applies the parameter files, then the overrides, to `cfg`, and validates the result.
    ///
    /// # Errors
    /// [`Error::Io`] for an unreadable file; [`Error::Config`] for an invalid value, naming it.
    pub fn apply_to(&self, cfg: &mut Config) -> Result<()> {
        for path in &self.params_files {
            let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
                path: path.clone(),
                source,
            })?;
            cfg.apply_yaml(&text, &path.display().to_string())?;
        }
        for o in &self.overrides {
            cfg.apply_override(o)?;
        }
        cfg.validate()?;
        Ok(())
    }
}

impl Default for RunOptions {
    fn default() -> Self {
        Self::new()
    }
}

/// Capacity of the control channel into the loop (drained every physics step).
const CONTROL_CAPACITY: usize = 1024;

/// Most physics steps one `step` call may ask for (1000 s of simulation at 1 kHz).
pub const MAX_STEPS_PER_CALL: u32 = 1_000_000;

/// How often the `natural_frequencies` publisher looks at the hub speed.
const FREQUENCY_POLL: Duration = Duration::from_millis(50);

/// Returns a blocking-pool thread to normal scheduling before a long computation: blocking
/// threads are started by the real-time I/O workers and inherit their `SCHED_FIFO`.
fn lower_priority() {
    // Leaving real-time scheduling is never refused.
    let _ = request_normal();
}

/// How often the allocator's free pages are handed back to the system [s]
/// ([`release_free_heap`]).
const HEAP_TRIM_PERIOD_S: u64 = 10;

/// Longest interval between two `natural_frequencies` messages [ns].
const FREQUENCY_MAX_INTERVAL_NS: i64 = 1_000_000_000;

fn ros_err(e: impl std::fmt::Display) -> Error {
    Error::Ros(e.to_string())
}

/// The participant and node of a command-line tool (`sff_twin hz`, `sff_twin drive`) on
/// `domain_id`: node `/sff_twin_<role>_<pid>`, without rosout; with `fifo`, the participant's
/// middleware threads under `SCHED_FIFO` at that priority where the process may.
///
/// # Errors
/// [`Error::Ros`] when the middleware refuses.
pub(crate) fn tool_node(domain_id: u16, role: &str, fifo: Option<i32>) -> Result<(Context, Node)> {
    let context =
        Context::with_options(ContextOptions::new().domain_id(domain_id)).map_err(ros_err)?;
    if let Some(priority) = fifo {
        let _ = request_fifo_for_threads("RustDDS", priority);
    }
    let name =
        NodeName::new("/", &format!("sff_twin_{role}_{}", std::process::id())).map_err(ros_err)?;
    let node = context
        .new_node(name, NodeOptions::new().enable_rosout(false))
        .map_err(ros_err)?;
    Ok((context, node))
}

/// The loop's timing from the configuration.
pub fn timing_of(cfg: &Config) -> Timing {
    Timing {
        physics_rate_hz: cfg.sim.physics_rate_hz,
        publish_rate_hz: cfg.sim.publish_rate_hz,
        pacing: pacing_of(cfg),
        always_clock: cfg.sim.publish_clock,
        realtime_priority: true,
        cpu: usize::try_from(cfg.sim.cpu_affinity).ok(),
    }
}

/// The loop's pacing from the configuration: `realtime` at a factor other than 1 paces at
/// that factor (and so publishes `/clock`).
pub fn pacing_of(cfg: &Config) -> Pacing {
    match cfg.sim.clock_mode {
        ClockMode::Realtime if cfg.sim.real_time_factor == 1.0 => Pacing::Realtime,
        _ => Pacing::Fast {
            factor: cfg.sim.real_time_factor,
        },
    }
}

/// The command handling from the configuration.
pub fn limits_of(cfg: &Config) -> CommandLimits {
    CommandLimits {
        timeout_s: cfg.command.timeout_s,
        torque_limit: cfg.command.torque_limit,
    }
}

/// Pushes an accepted parameter change to where it takes effect.
fn dispatch<M>(effect: Live, cfg: &Config, ctl: &SyncSender<Control<M>>, rebuild: &Sender<Config>) {
    let control = match effect {
        Live::Payload => {
            if rebuild.send(cfg.clone()).is_err() {
                log::error!("model rebuild worker is gone; the payload change is not applied");
            }
            return;
        }
        Live::Damping => Control::Damping(cfg.damping),
        Live::Servo => Control::Servo(cfg.servo),
        Live::Limits => Control::Limits(limits_of(cfg)),
        Live::Pacing => Control::Pacing(pacing_of(cfg)),
        // Refused while running, or read where it is used.
        Live::ReadOnly | Live::ReadWhereUsed => return,
    };
    send_control(ctl, control);
}

fn send_control<M>(ctl: &SyncSender<Control<M>>, control: Control<M>) -> bool {
    match ctl.try_send(control) {
        Ok(()) => true,
        Err(TrySendError::Full(_)) => {
            log::error!("real-time loop control channel full; a request was dropped");
            false
        }
        Err(TrySendError::Disconnected(_)) => false,
    }
}

/// Builds each replacement model off the loop thread; only the latest request counts.
fn rebuild_worker<P: Plant>(rx: Receiver<Config>, ctl: SyncSender<Control<P::Model>>) {
    while let Ok(mut cfg) = rx.recv() {
        while let Ok(newer) = rx.try_recv() {
            cfg = newer;
        }
        let t0 = monotonic_ns();
        match P::prepare(&cfg) {
            Ok(model) => {
                log::info!(
                    "model rebuilt for payload {} kg, {} kg·m² in {:.1} ms",
                    cfg.arm.payload_mass,
                    cfg.arm.payload_inertia,
                    (monotonic_ns() - t0) as f64 * 1e-6
                );
                if ctl.send(Control::Swap(Box::new(model))).is_err() {
                    return;
                }
            }
            Err(e) => log::error!("model rebuild failed, the previous model stays: {e}"),
        }
    }
}

/// At most one log line per second for a recurring event.
#[derive(Debug, Default)]
struct RateLimited {
    last_ns: AtomicI64,
}

impl RateLimited {
    fn ready(&self) -> bool {
        let now = monotonic_ns();
        let last = self.last_ns.load(Ordering::Relaxed);
        (last == 0 || now - last >= 1_000_000_000)
            && self
                .last_ns
                .compare_exchange(last, now, Ordering::Relaxed, Ordering::Relaxed)
                .is_ok()
    }
}

/// The command path shared by the topics and `set_torque`: validation, saturation, counting.
struct Commands<M> {
    ctl: SyncSender<Control<M>>,
    stats: Arc<Stats>,
    live: Arc<LiveConfig>,
    log: RateLimited,
}

impl<M> Commands<M> {
    fn reject(&self, source: &str, r: Rejected) {
        let counter = match r {
            Rejected::NonFinite { .. } => &self.stats.rejected_non_finite,
            Rejected::WrongLength { .. } => &self.stats.rejected_length,
        };
        counter.fetch_add(1, Ordering::Relaxed);
        if self.log.ready() {
            log::warn!("{source}: command rejected: {r}");
        }
    }

    /// Validates, saturates and forwards a torque; the applied value, or the reason.
    fn torque(
        &self,
        source: &str,
        torque: f64,
        hold: Hold,
    ) -> std::result::Result<(f64, bool), String> {
        let limit = self.live.snapshot().command.torque_limit;
        match check_torque(torque, limit) {
            Ok((applied, saturated)) => {
                if saturated {
                    self.stats.saturated.fetch_add(1, Ordering::Relaxed);
                    if self.log.ready() {
                        log::warn!(
                            "{source}: torque {torque} N·m saturated to {applied} N·m \
                             (command.torque_limit)"
                        );
                    }
                }
                if send_control(
                    &self.ctl,
                    Control::Command {
                        drive: Drive::Torque(applied),
                        hold,
                    },
                ) {
                    Ok((applied, saturated))
                } else {
                    Err("the real-time loop is not accepting commands".into())
                }
            }
            Err(r) => {
                self.reject(source, r);
                Err(r.to_string())
            }
        }
    }

    fn speed(&self, speed: f64) {
        match check_speed(speed) {
            Ok(s) => {
                send_control(
                    &self.ctl,
                    Control::Command {
                        drive: Drive::Speed(s),
                        hold: Hold::UntilTimeout,
                    },
                );
            }
            Err(r) => self.reject("hub_speed_cmd", r),
        }
    }
}

/// The loop's publishers.
struct RosSink {
    joint_states: Publisher<JointState>,
    tip_deflection: Publisher<TipDeflection>,
    tip_position: Publisher<PointStamped>,
    clock: Publisher<Clock>,
    frames: StateFrames,
    stats: Arc<Stats>,
    tap: Option<Tap>,
}

impl RosSink {
    fn count<T>(&self, r: std::result::Result<(), T>) {
        if r.is_err() {
            self.stats.publish_failures.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Hands `msg` to the recording, when there is one (never blocks).
    fn tee<M: serde::Serialize>(&self, stream: Stream, stamp: Time, msg: &M) {
        if let Some(tap) = &self.tap {
            tap.record(stream, stamp, msg);
        }
    }
}

/// Starts the recording `opts.record` names, if any, with the `record.*` timing of `cfg`.
fn start_recording(opts: &RunOptions, cfg: &Config) -> Result<Option<Recorder>> {
    let Some(path) = &opts.record else {
        return Ok(None);
    };
    let recorder = Recorder::start(&RecordSettings {
        path: path.clone(),
        namespace: opts.namespace.clone(),
        overwrite: opts.record_overwrite,
        chunk_s: cfg.record.chunk_s,
        sync_s: cfg.record.sync_s,
    })?;
    log::info!("recording every published topic to {}", path.display());
    Ok(Some(recorder))
}

/// Finishes the recording and logs what it holds.
fn finish_recording(recorder: Option<Recorder>) -> Result<()> {
    if let Some(r) = recorder {
        let s = r.finish()?;
        log::info!(
            "recording {} finished: {} messages, {} bytes, {} dropped",
            s.path.display(),
            s.messages.iter().sum::<u64>(),
            s.bytes,
            s.dropped
        );
    }
    Ok(())
}

fn stamp_of(t: f64) -> Time {
    Time::from_nanos((t * 1e9).round() as i64)
}

/// The names and frames the state messages carry (from `names.*`).
#[derive(Debug, Clone, PartialEq)]
pub struct StateFrames {
    /// `joint_states` names: motor joint, hub joint.
    pub joint_names: Vec<String>,
    /// Frame of `tip_position`.
    pub base_frame: String,
    /// Frame of `tip_deflection`.
    pub link_frame: String,
}

/// The state messages of one publish instant.
#[derive(Debug, Clone, PartialEq)]
pub struct StateMessages {
    /// `joint_states`.
    pub joint_states: JointState,
    /// `tip_deflection`.
    pub tip_deflection: TipDeflection,
    /// `tip_position`.
    pub tip_position: PointStamped,
}

impl StateFrames {
    /// From the configuration's `names.*`.
    pub fn of(cfg: &Config) -> Self {
        Self {
            joint_names: vec![cfg.names.motor_joint.clone(), cfg.names.hub_joint.clone()],
            base_frame: cfg.names.base_frame.clone(),
            link_frame: cfg.names.link_frame.clone(),
        }
    }

    /// The messages the node publishes for `s`, stamped with its simulation time.
    pub fn messages(&self, s: &Sample) -> StateMessages {
        let stamp = stamp_of(s.t);
        let header = |frame: &str| Header {
            stamp,
            frame_id: frame.to_owned(),
        };
        let tip = Point {
            x: s.tip_x,
            y: s.tip_y,
            z: 0.0,
        };
        StateMessages {
            joint_states: JointState {
                header: header(""),
                name: self.joint_names.clone(),
                position: vec![s.motor_angle, s.hub_angle],
                velocity: vec![s.motor_rate, s.hub_rate],
                effort: vec![s.applied_torque, s.spring_torque],
            },
            tip_deflection: TipDeflection {
                header: header(&self.link_frame),
                deflection: s.tip_deflection,
                deflection_rate: s.tip_deflection_rate,
                slope: s.tip_slope,
                position: tip,
                modal_coordinates: s.modal.clone(),
            },
            tip_position: PointStamped {
                header: header(&self.base_frame),
                point: tip,
            },
        }
    }
}

impl Sink for RosSink {
    fn publish(&mut self, s: &Sample, clock: bool) {
        let m = self.frames.messages(s);
        let stamp = m.joint_states.header.stamp;
        self.tee(Stream::JointStates, stamp, &m.joint_states);
        let r = self.joint_states.publish(m.joint_states);
        self.count(r);
        self.tee(Stream::TipDeflection, stamp, &m.tip_deflection);
        let r = self.tip_deflection.publish(m.tip_deflection);
        self.count(r);
        self.tee(Stream::TipPosition, stamp, &m.tip_position);
        let r = self.tip_position.publish(m.tip_position);
        self.count(r);
        if clock {
            self.publish_clock(s.t);
        }
    }

    fn publish_clock(&mut self, t: f64) {
        let c = Clock { clock: stamp_of(t) };
        self.tee(Stream::Clock, c.clock, &c);
        let r = self.clock.publish(c);
        self.count(r);
    }
}

fn qos(reliable: bool, durability: Durability, depth: usize, when_full: WhenFull) -> QosProfile {
    let r = if reliable {
        Reliability::Reliable { when_full }
    } else {
        Reliability::BestEffort
    };
    QosProfile::publisher_default()
        .reliability(r)
        .durability(durability)
        .history(History::KeepLast { depth })
}

/// A service server `base` of type `ty` (`std_srvs` for Trigger / SetBool, else
/// `sff_twin_msgs`), with the Enhanced mapping `rmw_fastrtps_cpp` clients need.
fn server<Req, Resp>(
    node: &mut Node,
    names: &TopicNames<'_>,
    base: &str,
    ty: &str,
    qos: &QosProfile,
) -> Result<Server<Req, Resp>>
where
    Req: ros2_client::Message + Clone + 'static,
    Resp: ros2_client::Message + 'static,
{
    let pkg = if matches!(ty, "Trigger" | "SetBool") {
        "std_srvs"
    } else {
        "sff_twin_msgs"
    };
    node.create_server::<Req, Resp>(
        ServiceMapping::Enhanced,
        &names.rel(base)?,
        &ServiceTypeName::new(pkg, ty),
        qos.clone(),
        qos.clone(),
    )
    .map_err(ros_err)
}

/// Topic and service names in the node's namespace (`/ns/base`) or absolute (`/base`); not
/// to be confused with [`crate::config::Names`], the joint and frame names in messages.
struct TopicNames<'a> {
    namespace: &'a str,
}

impl TopicNames<'_> {
    fn rel(&self, path: &str) -> Result<Name> {
        let full = if self.namespace == "/" {
            format!("/{path}")
        } else {
            format!("{}/{path}", self.namespace)
        };
        Name::parse(&full).map_err(|e| Error::Ros(format!("name `{full}`: {e}")))
    }

    fn abs(&self, base: &str) -> Result<Name> {
        Name::new("/", base).map_err(|e| Error::Ros(format!("name `/{base}`: {e}")))
    }
}

/// Serves one service: each request answered by `handle` (which may await), errors logged.
async fn serve<Req, Resp, F, Fut>(server: Server<Req, Resp>, what: &'static str, handle: F)
where
    Req: ros2_client::Message + Clone + 'static,
    Resp: ros2_client::Message + 'static,
    F: Fn(Req) -> Fut,
    Fut: std::future::Future<Output = Resp>,
{
    let mut requests = pin!(server.receive_request_stream());
    while let Some(r) = requests.next().await {
        match r {
            Ok((id, req)) => {
                let resp = handle(req).await;
                if let Err(e) = server.async_send_response(id, resp).await {
                    log::warn!("{what}: response not sent: {e:?}");
                }
            }
            Err(e) => log::warn!("{what}: bad request: {e:?}"),
        }
    }
}

/// The frequency front the node answers with: [`natural_frequencies`] with the configured
/// element count and the method it picks (exact at rest, FEM when rotating), exactly as
/// `sff_twin frequencies` asks it.
///
/// # Errors
/// The front's refusal (an absurd speed, an invalid arm) or a solver failure.
pub fn frequency_front(
    cfg: &Config,
    hub_speed_rad_s: f64,
    boundary: Boundary,
    centrifugal: Centrifugal,
    modes: usize,
) -> std::result::Result<Spectrum, ModelError> {
    natural_frequencies(
        &cfg.arm,
        &FrequencyRequest {
            hub_speed_rad_s,
            boundary,
            centrifugal,
            modes,
            elements: cfg.model.elements,
            method: None,
        },
    )
}

/// Starts the twin's node on `cfg` (the default configuration with `--config` and `-p`
/// applied) with `opts`, and runs until SIGINT or SIGTERM.
///
/// # Errors
/// Invalid options or configuration, a model that cannot be built, or a DDS failure while
/// setting up.
pub fn run(cfg: Config, opts: RunOptions) -> Result<()> {
    run_with(cfg, opts, plant::build, Box::new(frequency_front))
}

/// Starts the node on `cfg` (the base configuration) with `opts`, and runs until SIGINT or
/// SIGTERM, advancing the plant that `build` makes and answering frequency questions with
/// `solver`.
///
/// # Errors
/// Invalid options or configuration, a plant that cannot be built, or a DDS failure while
/// setting up.
pub fn run_with<P, B>(cfg: Config, opts: RunOptions, build: B, solver: Box<Solver>) -> Result<()>
where
    P: Plant + 'static,
    B: FnOnce(&Config) -> std::result::Result<P, ModelError>,
{
    let mut cfg = cfg;
    opts.apply_to(&mut cfg)?;
    let plant = build(&cfg)?;
    // Real-time scheduling for the I/O workers, except when the loop runs unthrottled (see
    // the middleware threads below for why).
    let io_fifo = !matches!(pacing_of(&cfg), Pacing::Fast { factor } if factor == 0.0);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name("sff_twin-io")
        .on_thread_start(move || {
            if io_fifo && let Err(e) = request_fifo(IO_PRIORITY) {
                static REFUSED: std::sync::Once = std::sync::Once::new();
                REFUSED.call_once(|| {
                    log::warn!(
                        "SCHED_FIFO {IO_PRIORITY} refused for the I/O workers ({e}); commands \
                         and service requests may wait for ordinary work under load"
                    )
                });
            }
        })
        .enable_all()
        .build()
        .map_err(|source| Error::Io {
            path: PathBuf::from("<tokio runtime>"),
            source,
        })?;
    runtime.block_on(serve_node(cfg, opts, plant, solver))
}

async fn serve_node<P: Plant + 'static>(
    cfg: Config,
    opts: RunOptions,
    plant: P,
    solver: Box<Solver>,
) -> Result<()> {
    let (ctl_tx, ctl_rx) = sync_channel::<Control<P::Model>>(CONTROL_CAPACITY);
    let (rebuild_tx, rebuild_rx) = channel::<Config>();
    let stats = Arc::new(Stats::default());
    let live = {
        let ctl = ctl_tx.clone();
        let rebuild = Mutex::new(rebuild_tx);
        LiveConfig::new(
            cfg.clone(),
            Box::new(move |effect, cfg| {
                let rebuild = rebuild.lock().unwrap_or_else(|e| e.into_inner());
                dispatch(effect, cfg, &ctl, &rebuild);
            }),
        )
    };
    {
        let ctl = ctl_tx.clone();
        std::thread::Builder::new()
            .name("sff_twin-rebuild".into())
            .spawn(move || rebuild_worker::<P>(rebuild_rx, ctl))
            .map_err(|source| Error::Io {
                path: PathBuf::from("<rebuild thread>"),
                source,
            })?;
    }

    let recorder = start_recording(&opts, &cfg)?;
    let context =
        Context::with_options(ContextOptions::new().domain_id(opts.domain_id)).map_err(ros_err)?;
    // RustDDS sends every sample from its participant event-loop thread: at normal priority
    // on a loaded machine that thread, not the loop, decides when samples reach the wire. Not
    // when the loop runs unthrottled: the middleware is then busy all the time, and a
    // real-time thread that never rests would starve the machine.
    if !matches!(pacing_of(&cfg), Pacing::Fast { factor } if factor == 0.0) {
        match request_fifo_for_threads("RustDDS", TRANSPORT_PRIORITY) {
            Ok(n) => {
                // Beside the loop, with `sim.cpu_affinity` (see `pin_thread`).
                match timing_of(&cfg)
                    .cpu
                    .map(|cpu| (cpu, pin_threads("RustDDS", cpu)))
                {
                    Some((cpu, Ok(_))) => log::info!(
                        "{n} middleware threads run under SCHED_FIFO {TRANSPORT_PRIORITY} on \
                         CPU {cpu}, with the loop"
                    ),
                    Some((cpu, Err(e))) => log::warn!(
                        "{n} middleware threads run under SCHED_FIFO {TRANSPORT_PRIORITY}; \
                         sim.cpu_affinity {cpu}: pinning refused ({e}), not pinned"
                    ),
                    None => log::info!(
                        "{n} middleware threads run under SCHED_FIFO {TRANSPORT_PRIORITY}"
                    ),
                }
            }
            Err(e) => log::warn!(
                "SCHED_FIFO {TRANSPORT_PRIORITY} refused for the middleware threads ({e}); \
                 samples may reach the wire late under load"
            ),
        }
    }
    // After the middleware's threads were made real-time: the probe's own participant stays at
    // normal priority.
    let guard_status = Arc::new(guard::Status::default());
    guard::spawn(&context, guard::Limits::of(&cfg), guard_status.clone()).map_err(|source| {
        Error::Io {
            path: PathBuf::from("<guard thread>"),
            source,
        }
    })?;
    let mut node_options = NodeOptions::new().enable_rosout(true);
    for (name, value) in params::declared(&cfg) {
        node_options = node_options.declare_parameter(name, value);
    }
    let lv = live.clone();
    let la = live.clone();
    let (sv, sa) = (stats.clone(), stats.clone());
    // Every set goes through the validator, which knows every parameter's type and refuses
    // unknown names itself: otherwise the middleware would refuse a wrong type or an unknown
    // name before it, and that refusal could not be counted in /diagnostics.
    node_options = node_options
        .allow_undeclared_parameters(true)
        .parameter_validator(Box::new(move |n, v| {
            count_refusal(
                &sv.rejected_parameters,
                declared_type(n, v).and_then(|()| lv.validate(n, v)),
            )
        }))
        .parameter_set_action(Box::new(move |n, v| {
            count_refusal(&sa.rejected_parameters, la.apply(n, v))
        }));
    let node_name = NodeName::new(&opts.namespace, &opts.node_name).map_err(ros_err)?;
    let mut node: Node = context.new_node(node_name, node_options).map_err(ros_err)?;
    let names = TopicNames {
        namespace: &opts.namespace,
    };

    // Topics.
    let cmd_qos = qos(
        cfg.command.reliable,
        Durability::Volatile,
        10,
        WhenFull::DEFAULT,
    );
    let state_qos = qos(true, Durability::Volatile, 10, WhenFull::Fail);
    let clock_qos = qos(true, Durability::Volatile, 1, WhenFull::Fail);
    let latched_qos = qos(true, Durability::TransientLocal, 1, WhenFull::DEFAULT);
    let diag_qos = qos(true, Durability::Volatile, 10, WhenFull::DEFAULT);
    let service_qos = qos(true, Durability::Volatile, 10, WhenFull::DEFAULT);

    let topic = |node: &Node, name: Name, pkg: &str, ty: &str, q: &QosProfile| {
        node.create_topic(&name, MessageTypeName::new(pkg, ty), q)
            .map_err(ros_err)
    };
    let t_torque = topic(
        &node,
        names.rel("torque_cmd")?,
        "std_msgs",
        "Float64",
        &cmd_qos,
    )?;
    let t_effort = topic(
        &node,
        names.rel("effort_controller/commands")?,
        "std_msgs",
        "Float64MultiArray",
        &cmd_qos,
    )?;
    let t_speed = topic(
        &node,
        names.rel("hub_speed_cmd")?,
        "std_msgs",
        "Float64",
        &cmd_qos,
    )?;
    let t_joint = topic(
        &node,
        names.rel("joint_states")?,
        "sensor_msgs",
        "JointState",
        &state_qos,
    )?;
    let t_tip = topic(
        &node,
        names.rel("tip_deflection")?,
        "sff_twin_msgs",
        "TipDeflection",
        &state_qos,
    )?;
    let t_pos = topic(
        &node,
        names.rel("tip_position")?,
        "geometry_msgs",
        "PointStamped",
        &state_qos,
    )?;
    let t_freq = topic(
        &node,
        names.rel("natural_frequencies")?,
        "sff_twin_msgs",
        "NaturalFrequencies",
        &latched_qos,
    )?;
    let t_diag = topic(
        &node,
        names.abs("diagnostics")?,
        "diagnostic_msgs",
        "DiagnosticArray",
        &diag_qos,
    )?;
    let t_clock = topic(
        &node,
        names.abs("clock")?,
        "rosgraph_msgs",
        "Clock",
        &clock_qos,
    )?;

    let sub_torque = node
        .create_subscription::<Float64>(&t_torque, Some(cmd_qos.clone()))
        .map_err(ros_err)?;
    let sub_effort = node
        .create_subscription::<Float64MultiArray>(&t_effort, Some(cmd_qos.clone()))
        .map_err(ros_err)?;
    let sub_speed = node
        .create_subscription::<Float64>(&t_speed, Some(cmd_qos.clone()))
        .map_err(ros_err)?;
    let sink = RosSink {
        joint_states: node
            .create_publisher(&t_joint, Some(state_qos.clone()))
            .map_err(ros_err)?,
        tip_deflection: node
            .create_publisher(&t_tip, Some(state_qos.clone()))
            .map_err(ros_err)?,
        tip_position: node
            .create_publisher(&t_pos, Some(state_qos.clone()))
            .map_err(ros_err)?,
        clock: node
            .create_publisher(&t_clock, Some(clock_qos.clone()))
            .map_err(ros_err)?,
        frames: StateFrames::of(&cfg),
        stats: stats.clone(),
        tap: recorder.as_ref().map(Recorder::tap),
    };
    let pub_freq: Publisher<NaturalFrequencies> = node
        .create_publisher(&t_freq, Some(latched_qos.clone()))
        .map_err(ros_err)?;
    let pub_diag: Publisher<DiagnosticArray> = node
        .create_publisher(&t_diag, Some(diag_qos.clone()))
        .map_err(ros_err)?;

    // Services.
    let srv_freq = server::<GetNaturalFrequenciesRequest, GetNaturalFrequenciesResponse>(
        &mut node,
        &names,
        "get_natural_frequencies",
        "GetNaturalFrequencies",
        &service_qos,
    )?;
    let srv_torque = server::<SetTorqueRequest, SetTorqueResponse>(
        &mut node,
        &names,
        "set_torque",
        "SetTorque",
        &service_qos,
    )?;
    let srv_reset = server::<TriggerRequest, TriggerResponse>(
        &mut node,
        &names,
        "reset",
        "Trigger",
        &service_qos,
    )?;
    let srv_pause = server::<SetBoolRequest, SetBoolResponse>(
        &mut node,
        &names,
        "pause",
        "SetBool",
        &service_qos,
    )?;
    let srv_step =
        server::<StepRequest, StepResponse>(&mut node, &names, "step", "Step", &service_qos)?;

    let spinner = node.spinner().map_err(ros_err)?;
    // Every task holds DDS entities: they end before the node and the context are dropped.
    let mut tasks: Vec<tokio::task::JoinHandle<()>> = Vec::new();
    let spin_task = tokio::spawn(async move {
        if let Err(e) = spinner.spin().await {
            log::error!("ROS spinner stopped: {e}");
        }
    });

    // The real-time loop.
    let rt_loop = RtLoop::new(
        plant,
        sink,
        ctl_rx,
        stats.clone(),
        timing_of(&cfg),
        limits_of(&cfg),
    );
    let rt_thread = std::thread::Builder::new()
        .name("sff_twin-rt".into())
        .spawn(move || rt_loop.run())
        .map_err(|source| Error::Io {
            path: PathBuf::from("<real-time thread>"),
            source,
        })?;

    let commands = Arc::new(Commands {
        ctl: ctl_tx.clone(),
        stats: stats.clone(),
        live: live.clone(),
        log: RateLimited::default(),
    });

    // Command subscriptions.
    {
        let c = commands.clone();
        tasks.push(tokio::spawn(async move {
            let mut s = pin!(sub_torque.async_stream());
            while let Some(r) = s.next().await {
                match r {
                    Ok((m, _)) => {
                        let _ = c.torque("torque_cmd", m.data, Hold::UntilTimeout);
                    }
                    Err(e) => log::warn!("torque_cmd: {e:?}"),
                }
            }
        }));
        let c = commands.clone();
        tasks.push(tokio::spawn(async move {
            let mut s = pin!(sub_effort.async_stream());
            while let Some(r) = s.next().await {
                match r {
                    Ok((m, _)) => match m.data.as_slice() {
                        [tau] => {
                            let _ =
                                c.torque("effort_controller/commands", *tau, Hold::UntilTimeout);
                        }
                        other => c.reject(
                            "effort_controller/commands",
                            Rejected::WrongLength { len: other.len() },
                        ),
                    },
                    Err(e) => log::warn!("effort_controller/commands: {e:?}"),
                }
            }
        }));
        let c = commands.clone();
        tasks.push(tokio::spawn(async move {
            let mut s = pin!(sub_speed.async_stream());
            while let Some(r) = s.next().await {
                match r {
                    Ok((m, _)) => c.speed(m.data),
                    Err(e) => log::warn!("hub_speed_cmd: {e:?}"),
                }
            }
        }));
    }

    // Services.
    let frequencies = Arc::new(Frequencies::new(solver));
    {
        let f = frequencies.clone();
        let lv = live.clone();
        let st = stats.clone();
        tasks.push(tokio::spawn(serve(
            srv_freq,
            "get_natural_frequencies",
            move |req| {
                let (f, cfg, st) = (f.clone(), lv.snapshot(), st.clone());
                async move {
                    // A cached answer is immediate; only a solve goes to a blocking thread.
                    if f.answers_at_once(&cfg, &req, &st) {
                        return f.answer(&cfg, &req, &st);
                    }
                    tokio::task::spawn_blocking(move || {
                        lower_priority();
                        f.answer(&cfg, &req, &st)
                    })
                    .await
                    .unwrap_or_else(|e| GetNaturalFrequenciesResponse {
                        success: false,
                        message: format!("frequency computation failed: {e}"),
                        ..Default::default()
                    })
                }
            },
        )));
    }
    {
        let c = commands.clone();
        tasks.push(tokio::spawn(serve(
            srv_torque,
            "set_torque",
            move |req: SetTorqueRequest| {
                let c = c.clone();
                async move {
                    if !(req.duration.is_finite() && req.duration >= 0.0) {
                        c.reject(
                            "set_torque",
                            Rejected::NonFinite {
                                what: "duration",
                                value: req.duration,
                            },
                        );
                        return SetTorqueResponse {
                            success: false,
                            message: format!(
                                "duration: allowed finite, >= 0 s, got {}",
                                req.duration
                            ),
                        };
                    }
                    let hold = if req.duration == 0.0 {
                        Hold::UntilNext
                    } else {
                        Hold::For(req.duration)
                    };
                    match c.torque("set_torque", req.torque, hold) {
                        Ok((applied, saturated)) => SetTorqueResponse {
                            success: true,
                            message: match (saturated, req.duration) {
                                (true, d) if d > 0.0 => format!(
                                    "torque {} N·m saturated to {applied} N·m, held {d} s",
                                    req.torque
                                ),
                                (true, _) => format!(
                                    "torque {} N·m saturated to {applied} N·m, held until the next \
                                 command",
                                    req.torque
                                ),
                                (false, d) if d > 0.0 => format!("{applied} N·m held {d} s"),
                                (false, _) => {
                                    format!("{applied} N·m held until the next command")
                                }
                            },
                        },
                        Err(message) => SetTorqueResponse {
                            success: false,
                            message,
                        },
                    }
                }
            },
        )));
    }
    {
        let ctl = ctl_tx.clone();
        let st = stats.clone();
        tasks.push(tokio::spawn(serve(
            srv_reset,
            "reset",
            move |_req: TriggerRequest| {
                let ok = send_control(&ctl, Control::Reset);
                let t = st.sim_time();
                async move {
                    TriggerResponse {
                        success: ok,
                        message: if ok {
                            format!("reset to rest at t = {t} s")
                        } else {
                            "the real-time loop is not accepting requests".into()
                        },
                    }
                }
            },
        )));
    }
    {
        let ctl = ctl_tx.clone();
        tasks.push(tokio::spawn(serve(
            srv_pause,
            "pause",
            move |req: SetBoolRequest| {
                let ok = send_control(&ctl, Control::Pause(req.data));
                async move {
                    SetBoolResponse {
                        success: ok,
                        message: match (ok, req.data) {
                            (true, true) => "paused".into(),
                            (true, false) => "running".into(),
                            (false, _) => "the real-time loop is not accepting requests".into(),
                        },
                    }
                }
            },
        )));
    }
    {
        let ctl = ctl_tx.clone();
        let st = stats.clone();
        tasks.push(tokio::spawn(serve(
            srv_step,
            "step",
            move |req: StepRequest| {
                let ctl = ctl.clone();
                let st = st.clone();
                async move {
                    if req.steps > MAX_STEPS_PER_CALL {
                        st.rejected_requests.fetch_add(1, Ordering::Relaxed);
                        return StepResponse {
                            success: false,
                            message: format!(
                                "steps: allowed 0 to {MAX_STEPS_PER_CALL}, got {}",
                                req.steps
                            ),
                            sim_time: st.sim_time(),
                        };
                    }
                    let (reply_tx, reply_rx) = sync_channel(1);
                    if !send_control(
                        &ctl,
                        Control::Step {
                            steps: req.steps,
                            reply: reply_tx,
                        },
                    ) {
                        return StepResponse {
                            success: false,
                            message: "the real-time loop is not accepting requests".into(),
                            sim_time: st.sim_time(),
                        };
                    }
                    let answer = tokio::task::spawn_blocking(move || {
                        reply_rx.recv_timeout(Duration::from_secs(600))
                    })
                    .await;
                    match answer {
                        Ok(Ok(Ok(t))) => StepResponse {
                            success: true,
                            message: format!("{} steps taken", req.steps),
                            sim_time: t,
                        },
                        Ok(Ok(Err(message))) => StepResponse {
                            success: false,
                            message,
                            sim_time: st.sim_time(),
                        },
                        _ => StepResponse {
                            success: false,
                            message: "the real-time loop did not answer".into(),
                            sim_time: st.sim_time(),
                        },
                    }
                }
            },
        )));
    }

    // natural_frequencies: at start, after each hub-speed move beyond the step, and at
    // least every second.
    {
        let f = frequencies.clone();
        let lv = live.clone();
        let st = stats.clone();
        let freq_tap = recorder.as_ref().map(Recorder::tap);
        tasks.push(tokio::spawn(async move {
            let mut last: Option<(f64, i64)> = None;
            let mut tick = tokio::time::interval(FREQUENCY_POLL);
            loop {
                tick.tick().await;
                let cfg = lv.snapshot();
                let speed = st.hub_rate();
                let now = monotonic_ns();
                let due = match last {
                    None => true,
                    Some((w, t)) => {
                        (speed - w).abs() > cfg.frequencies.republish_step
                            || now - t >= FREQUENCY_MAX_INTERVAL_NS
                    }
                };
                if !due || !speed.is_finite() {
                    continue;
                }
                last = Some((speed, now));
                let q = Query {
                    hub_speed: speed,
                    boundary: Boundary::FreeMotor,
                    centrifugal: Centrifugal::from_softening(cfg.model.softening),
                    modes: cfg.model.modes,
                };
                let f2 = f.clone();
                let cfg2 = cfg.clone();
                let spectrum = tokio::task::spawn_blocking(move || {
                    lower_priority();
                    f2.spectrum_once(&cfg2, &q)
                })
                .await;
                match spectrum {
                    Ok(Ok(s)) => {
                        let msg = NaturalFrequencies {
                            header: Header {
                                stamp: stamp_of(st.sim_time()),
                                frame_id: cfg.names.link_frame.clone(),
                            },
                            hub_speed: speed,
                            boundary: GetNaturalFrequenciesRequest::BOUNDARY_FREE_MOTOR,
                            softening: q.centrifugal.softening(),
                            stable: s.stable,
                            frequencies_hz: s.frequencies_hz.clone(),
                        };
                        if let Some(tap) = &freq_tap {
                            tap.record(Stream::NaturalFrequencies, msg.header.stamp, &msg);
                        }
                        if let Err(e) = pub_freq.publish(msg) {
                            log::warn!("natural_frequencies: not published: {e:?}");
                        }
                    }
                    Ok(Err(e)) => log::warn!("natural_frequencies at {speed} rad/s: {e}"),
                    Err(e) => log::warn!("natural_frequencies: {e}"),
                }
            }
        }));
    }

    // /diagnostics at 1 Hz of wall time.
    {
        let st = stats.clone();
        let guard = guard_status.clone();
        let lv = live.clone();
        // The node's fully qualified name: "/sff_twin" in the root namespace, "/t0/sff_twin"
        // in "/t0".
        let hardware_id = format!(
            "{}/{}",
            node.namespace().trim_end_matches('/'),
            opts.node_name
        );
        let status_name = format!("{}: twin", opts.node_name);
        let diag_tap = recorder.as_ref().map(Recorder::tap);
        let record_health = recorder.as_ref().map(Recorder::health);
        tasks.push(tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_secs(1));
            let mut prev = Previous::at(monotonic_ns());
            let mut seconds = 0_u64;
            loop {
                tick.tick().await;
                seconds += 1;
                if seconds.is_multiple_of(HEAP_TRIM_PERIOD_S) {
                    let took = release_free_heap();
                    log::debug!("free heap pages returned in {} µs", took / 1000);
                }
                let cfg = lv.snapshot();
                let mut msg = diagnostics(&st, &guard, &cfg, &mut prev, &status_name, &hardware_id);
                if let Some(h) = &record_health {
                    h.annotate(&mut msg);
                }
                if let Some(tap) = &diag_tap {
                    tap.record(Stream::Diagnostics, msg.header.stamp, &msg);
                }
                let level = msg.status[0].level;
                match pub_diag.publish(msg) {
                    Ok(()) => guard.published(level),
                    Err(e) => log::warn!("/diagnostics: not published: {e:?}"),
                }
            }
        }));
    }

    log::info!(
        "{} running on domain {}: physics {} Hz, publish {} Hz, {} clock",
        node.fully_qualified_name(),
        opts.domain_id,
        cfg.sim.physics_rate_hz,
        cfg.sim.publish_rate_hz,
        cfg.sim.clock_mode.name()
    );

    wait_for_shutdown().await;
    log::info!("shutting down");
    let _ = ctl_tx.send(Control::Shutdown);
    let _ = tokio::task::spawn_blocking(move || rt_thread.join()).await;
    for t in &tasks {
        t.abort();
    }
    for t in tasks {
        let _ = t.await;
    }
    // Dropping the node tells its spinner to stop.
    drop(node);
    let _ = tokio::time::timeout(Duration::from_secs(2), spin_task).await;
    drop(context);
    finish_recording(recorder)
}

/// Refuses a value whose ROS type is not the parameter's declared type (an integer for a
/// double too: the parameter keeps the type it was declared with). Unknown names pass here;
/// the configuration refuses them by name.
fn declared_type(
    name: &str,
    value: &ros2_client::ParameterValue,
) -> std::result::Result<(), String> {
    use crate::config::ParamKind;
    use ros2_client::ParameterValue as V;
    let Ok(spec) = crate::config::spec(name) else {
        return Ok(());
    };
    let same = matches!(
        (spec.kind(), value),
        (ParamKind::Bool, V::Boolean(_))
            | (ParamKind::Integer, V::Integer(_))
            | (ParamKind::Double, V::Double(_))
            | (ParamKind::String, V::String(_))
    );
    if same {
        Ok(())
    } else {
        Err(format!(
            "invalid parameter `{name}`: expected {}, got {value:?}",
            spec.kind().name()
        ))
    }
}

/// Counts `result` in `counter` when it is a refusal, and passes it on.
fn count_refusal<T, E>(
    counter: &std::sync::atomic::AtomicU64,
    result: std::result::Result<T, E>,
) -> std::result::Result<T, E> {
    if result.is_err() {
        counter.fetch_add(1, Ordering::Relaxed);
    }
    result
}

/// Waits for SIGINT or SIGTERM.
async fn wait_for_shutdown() {
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(e) => {
                log::warn!("SIGTERM handler not installed: {e}");
                std::future::pending::<()>().await;
            }
        }
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = term => {}
    }
}

/// The counters of the previous `/diagnostics` message, for rates over the last interval.
#[derive(Debug, Clone, Copy)]
struct Previous {
    wall_ns: i64,
    publishes: u64,
    sim_time: f64,
    publish_failures: u64,
}

impl Previous {
    fn at(wall_ns: i64) -> Self {
        Self {
            wall_ns,
            publishes: 0,
            sim_time: 0.0,
            publish_failures: 0,
        }
    }
}

/// One `/diagnostics` message; `prev` holds the counters of the previous one.
fn diagnostics(
    st: &Stats,
    guard: &guard::Status,
    cfg: &Config,
    prev: &mut Previous,
    name: &str,
    hardware_id: &str,
) -> DiagnosticArray {
    let now = monotonic_ns();
    let publishes = st.publishes.load(Ordering::Relaxed);
    let sim = st.sim_time();
    let failures = st.publish_failures.load(Ordering::Relaxed);
    let wall = ((now - prev.wall_ns) as f64 * 1e-9).max(1e-9);
    let rate = (publishes - prev.publishes) as f64 / wall;
    let rtf = (sim - prev.sim_time) / wall;
    let refused_now = failures - prev.publish_failures;
    *prev = Previous {
        wall_ns: now,
        publishes,
        sim_time: sim,
        publish_failures: failures,
    };

    let load = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::Relaxed);
    let paused = st.paused.load(Ordering::Relaxed);
    let deadman = st.deadman_active.load(Ordering::Relaxed);
    let rejected = load(&st.rejected_non_finite) + load(&st.rejected_length);
    let last_error = st.last_error.lock().map(|e| e.clone()).unwrap_or_default();
    let last_error_time = st.last_error_time();
    let (level, message) = if last_error.is_some() {
        (
            DiagnosticStatus::ERROR,
            format!(
                "model error at t = {} s (see last_error)",
                last_error_time.unwrap_or(f64::NAN)
            ),
        )
    } else if deadman {
        (
            DiagnosticStatus::WARN,
            format!(
                "no command for {} s: deadman holds the torque at 0",
                cfg.command.timeout_s
            ),
        )
    } else if refused_now > 0 {
        // The middleware's reliable send window is full: a matched subscriber stopped
        // acknowledging (killed, or stalled), and until it is dropped (its participant's
        // lease, 20 s for Fast DDS) no subscriber of that topic gets new samples.
        (
            DiagnosticStatus::WARN,
            format!(
                "{refused_now} samples refused by the middleware since the last report: a \
                 subscriber stopped acknowledging; its topic is stalled until the subscriber \
                 is dropped"
            ),
        )
    } else if paused {
        (DiagnosticStatus::OK, "paused".to_string())
    } else {
        (DiagnosticStatus::OK, "running".to_string())
    };
    // The guard's findings (memory, middleware, real-time budget) outrank the twin's own
    // of the same level: they concern the process, not the model.
    let (level, message) = match guard.finding() {
        Some((l, m)) if l >= level => (l, m),
        _ => (level, message),
    };
    let mode = match st.speed_setpoint() {
        Some(_) => "speed",
        None => "torque",
    };
    let kv = |k: &str, v: String| KeyValue {
        key: k.to_string(),
        value: v,
    };
    let values = vec![
        kv("sim_time_s", format!("{sim:.6}")),
        kv("state", if paused { "paused" } else { "running" }.into()),
        kv("mode", mode.into()),
        kv("applied_torque_nm", format!("{}", st.applied_torque())),
        kv("hub_speed_rad_s", format!("{}", st.hub_rate())),
        kv(
            "speed_setpoint_rad_s",
            format!("{}", st.speed_setpoint().unwrap_or(f64::NAN)),
        ),
        kv("commands_received", load(&st.commands_received).to_string()),
        kv("rejected_commands", rejected.to_string()),
        kv(
            "rejected_non_finite",
            load(&st.rejected_non_finite).to_string(),
        ),
        kv(
            "rejected_wrong_length",
            load(&st.rejected_length).to_string(),
        ),
        kv("saturated_commands", load(&st.saturated).to_string()),
        kv(
            "deadman",
            if deadman { "active" } else { "inactive" }.into(),
        ),
        kv("deadman_trips", load(&st.deadman_trips).to_string()),
        kv("command_timeout_s", format!("{}", cfg.command.timeout_s)),
        kv("loop_overruns", load(&st.overruns).to_string()),
        kv("loop_resyncs", load(&st.resyncs).to_string()),
        kv(
            "max_wake_latency_us",
            format!(
                "{:.1}",
                st.max_late_ns.swap(0, Ordering::Relaxed) as f64 * 1e-3
            ),
        ),
        kv(
            "realtime_scheduling",
            if st.realtime_scheduling.load(Ordering::Relaxed) {
                "SCHED_FIFO"
            } else {
                "normal"
            }
            .into(),
        ),
        kv("achieved_publish_rate_hz", format!("{rate:.1}")),
        kv("publish_rate_hz", format!("{}", cfg.sim.publish_rate_hz)),
        kv("physics_rate_hz", format!("{}", cfg.sim.physics_rate_hz)),
        kv("real_time_factor", format!("{rtf:.3}")),
        kv("publish_failures", load(&st.publish_failures).to_string()),
        kv("model_errors", load(&st.model_errors).to_string()),
        kv("model_swaps", load(&st.model_swaps).to_string()),
        kv("last_error", last_error.unwrap_or_default()),
        kv(
            "last_error_sim_time_s",
            last_error_time
                .map(|t| format!("{t:.6}"))
                .unwrap_or_default(),
        ),
        kv("divergences", load(&st.divergences).to_string()),
        kv("withheld_samples", load(&st.withheld_samples).to_string()),
        kv(
            "rejected_parameters",
            load(&st.rejected_parameters).to_string(),
        ),
        kv("rejected_requests", load(&st.rejected_requests).to_string()),
        kv(
            "resident_memory_mb",
            format!("{:.1}", load(&guard.rss_kib) as f64 / 1024.0),
        ),
        kv("max_rss_mb", format!("{}", cfg.sim.max_rss_mb)),
        kv(
            "middleware_silence_s",
            format!("{:.1}", load(&guard.probe_silence_ms) as f64 * 1e-3),
        ),
        kv(
            "middleware_stall_s",
            format!("{}", cfg.sim.middleware_stall_s),
        ),
        kv("rt_threads_demoted", load(&guard.rt_demotions).to_string()),
    ];
    DiagnosticArray {
        header: Header {
            stamp: stamp_of(sim),
            frame_id: String::new(),
        },
        status: vec![DiagnosticStatus {
            level,
            name: name.to_string(),
            message,
            hardware_id: hardware_id.to_string(),
            values,
        }],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn options_apply_files_then_overrides() {
        let dir = std::env::temp_dir().join(format!("sff_twin_params_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("p.yaml");
        std::fs::write(
            &file,
            "/**:\n  ros__parameters:\n    payload:\n      mass: 0.9\n    sim:\n      clock_mode: fast\n",
        )
        .unwrap();
        let opts = RunOptions {
            params_files: vec![file.clone()],
            overrides: vec!["payload.mass:=1.1".into()],
            ..RunOptions::new()
        };
        let mut cfg = Config::default();
        opts.apply_to(&mut cfg).unwrap();
        assert_eq!(cfg.arm.payload_mass, 1.1);
        assert_eq!(cfg.sim.clock_mode, ClockMode::Fast);
        let bad = RunOptions {
            params_files: vec![dir.join("missing.yaml")],
            ..RunOptions::new()
        };
        let e = bad
            .apply_to(&mut Config::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing.yaml"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn pacing_follows_clock_mode_and_factor() {
        let mut cfg = Config::default();
        assert_eq!(pacing_of(&cfg), Pacing::Realtime);
        cfg.sim.clock_mode = ClockMode::Fast;
        cfg.sim.real_time_factor = 0.0;
        assert_eq!(pacing_of(&cfg), Pacing::Fast { factor: 0.0 });
        cfg.sim.clock_mode = ClockMode::Realtime;
        cfg.sim.real_time_factor = 2.0;
        assert_eq!(pacing_of(&cfg), Pacing::Fast { factor: 2.0 });
    }

    /// The value of `key` in `s`.
    fn value_of(s: &DiagnosticStatus, key: &str) -> String {
        s.values
            .iter()
            .find(|kv| kv.key == key)
            .unwrap_or_else(|| panic!("no key {key}"))
            .value
            .clone()
    }

    #[test]
    fn diagnostics_report_the_counters() {
        let st = Stats::default();
        st.rejected_non_finite.store(2, Ordering::Relaxed);
        st.rejected_length.store(1, Ordering::Relaxed);
        st.deadman_active.store(true, Ordering::Relaxed);
        let mut prev = Previous::at(monotonic_ns());
        let d = diagnostics(
            &st,
            &guard::Status::default(),
            &Config::default(),
            &mut prev,
            "sff_twin: twin",
            "/sff_twin",
        );
        let s = &d.status[0];
        assert_eq!(s.level, DiagnosticStatus::WARN);
        let get = |k: &str| value_of(s, k);
        assert_eq!(get("rejected_commands"), "3");
        assert_eq!(get("rejected_non_finite"), "2");
        assert_eq!(get("rejected_wrong_length"), "1");
        assert_eq!(get("deadman"), "active");
    }

    #[test]
    fn a_guard_error_outranks_the_twins_warnings_and_its_figures_are_reported() {
        let st = Stats::default();
        st.deadman_active.store(true, Ordering::Relaxed);
        let guard = guard::Status::default();
        guard.rss_kib.store(600 * 1024, Ordering::Relaxed);
        let cfg = Config::default();
        let mut prev = Previous::at(monotonic_ns());
        let report = |prev: &mut Previous| {
            diagnostics(&st, &guard, &cfg, prev, "sff_twin: twin", "/sff_twin").status[0].clone()
        };
        assert_eq!(report(&mut prev).level, DiagnosticStatus::WARN);
        guard.set(Some((
            DiagnosticStatus::ERROR,
            "resident memory over".into(),
        )));
        let s = report(&mut prev);
        assert_eq!(s.level, DiagnosticStatus::ERROR);
        assert_eq!(s.message, "resident memory over");
        assert_eq!(value_of(&s, "resident_memory_mb"), "600.0");
        assert_eq!(value_of(&s, "max_rss_mb"), "512");
        // Cleared, the twin's own finding is back.
        guard.set(None);
        assert_eq!(report(&mut prev).level, DiagnosticStatus::WARN);
    }

    #[test]
    fn refused_publishes_warn_only_while_they_happen() {
        let st = Stats::default();
        let guard = guard::Status::default();
        let cfg = Config::default();
        let mut prev = Previous::at(monotonic_ns());
        let report = |prev: &mut Previous| {
            diagnostics(&st, &guard, &cfg, prev, "sff_twin: twin", "/sff_twin").status[0].clone()
        };
        assert_eq!(report(&mut prev).level, DiagnosticStatus::OK);
        st.publish_failures.store(40, Ordering::Relaxed);
        let s = report(&mut prev);
        assert_eq!(s.level, DiagnosticStatus::WARN);
        assert!(s.message.starts_with("40 samples refused"), "{}", s.message);
        // No new refusal since: back to OK, the total still reported.
        let s = report(&mut prev);
        assert_eq!(s.level, DiagnosticStatus::OK);
        let total = s.values.iter().find(|kv| kv.key == "publish_failures");
        assert_eq!(total.map(|kv| kv.value.as_str()), Some("40"));
    }
}
