//! [`run`]: the node's wiring. It builds the DDS context on the configured domain, the node
//! with every configuration value declared as a ROS parameter ([`params`]), the topics and
//! services of ROS_INTERFACE.md (`topics::Endpoints`), and then runs:
//!
//! - the real-time loop ([`RtLoop`]) on a thread of its own, publishing `joint_states`,
//!   `tip_deflection`, `tip_position`, `sensors` (and `/clock`, and with
//!   `topic_hardware.enabled` the topic hardware interface's state topic) at each publish
//!   instant; in shadow mode (`twin.mode: shadow`) it advances the state estimator
//!   ([`Shadow`]) instead of the twin, fed by the `measured/*` subscriptions ([`measured`]),
//!   and publishes the estimate (`estimate` in place of `sensors`);
//! - on a small tokio runtime: the spinner (discovery, parameter services), one task per
//!   command subscription ([`commands`], [`topic_hardware`]) and per service, each request
//!   handed to its handler in [`services`], `/diagnostics` at 1 Hz ([`diagnostics`]) and
//!   `natural_frequencies` ([`natural_frequencies`](mod@crate::ros::natural_frequencies));
//! - a rebuild thread that prepares a new model after a payload change, for the loop to swap in.
//!
//! Nothing on the tokio side ever waits for the loop longer than a channel send, and nothing
//! slow runs on the loop thread.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::mpsc::sync_channel;
use std::time::Duration;

use ros2_client::{Context, ContextOptions, Node, NodeName};
use tokio::task::JoinHandle;

use crate::config::{Config, TwinMode};
use crate::model::{
    Boundary, Centrifugal, FrequencyRequest, ModelError, Spectrum, natural_frequencies,
};
use crate::ros::commands::{self, Commands, RateLimited};
use crate::ros::diagnostics::{self, Reporter};
use crate::ros::measured::{self, MeasuredInputs};
use crate::ros::natural_frequencies;
use crate::ros::params;
use crate::ros::record::{RecordSettings, Recorder};
use crate::ros::rt::RtLoop;
use crate::ros::rt::os::{
    IO_PRIORITY, TRANSPORT_PRIORITY, pin_threads, request_fifo, request_fifo_for_threads,
};
use crate::ros::rt::protocol::{
    CommandLimits, Control, Pacing, Plant, Sink, Stats, Timing, build_sensors, build_twin,
};
use crate::ros::rt::shadow::{INBOX_CAPACITY, Inbox, Shadow, ShadowStats};
use crate::ros::services::{self, Frequencies, Solver};
use crate::ros::state::{RosSink, StateFrames};
use crate::ros::topic_hardware::{self, HardwareJoints};
use crate::ros::topics::{Endpoints, Servers};
use crate::ros::{guard, ros_err};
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

/// The frequency front the node answers with: [`natural_frequencies()`] with the configured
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
    let mut applied = cfg.clone();
    opts.apply_to(&mut applied)?;
    match applied.mode {
        TwinMode::Simulate => run_with(cfg, opts, build_twin, Box::new(frequency_front)),
        TwinMode::Shadow => {
            let (inbox, rx) = sync_channel(INBOX_CAPACITY);
            let stats = Arc::new(ShadowStats::default());
            let for_plant = stats.clone();
            run_plant(
                cfg,
                opts,
                move |c| Shadow::new(c, rx, for_plant),
                Box::new(frequency_front),
                Some(ShadowLink { inbox, stats }),
            )
        }
    }
}

/// What shadow mode adds to the node: the loop's inbox for the measurement subscriptions, and
/// the filter's health for `/diagnostics`.
struct ShadowLink {
    inbox: Inbox,
    stats: Arc<ShadowStats>,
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
    run_plant(cfg, opts, build, solver, None)
}

/// [`run_with`], with shadow mode's wiring when `shadow` is given.
fn run_plant<P, B>(
    cfg: Config,
    opts: RunOptions,
    build: B,
    solver: Box<Solver>,
    shadow: Option<ShadowLink>,
) -> Result<()>
where
    P: Plant + 'static,
    B: FnOnce(&Config) -> std::result::Result<P, ModelError>,
{
    let mut cfg = cfg;
    opts.apply_to(&mut cfg)?;
    let plant = build(&cfg)?;
    // Real-time scheduling for the I/O workers, except when the loop runs unthrottled.
    let io_fifo = !Pacing::of(&cfg).unthrottled();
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
    runtime.block_on(serve_node(cfg, opts, plant, solver, shadow))
}

async fn serve_node<P: Plant + 'static>(
    cfg: Config,
    opts: RunOptions,
    plant: P,
    solver: Box<Solver>,
    shadow: Option<ShadowLink>,
) -> Result<()> {
    let (ctl_tx, ctl_rx) = sync_channel::<Control<P::Model>>(CONTROL_CAPACITY);
    let stats = Arc::new(Stats::default());
    let live = params::start_live::<P>(&cfg, &ctl_tx)?;

    let recorder = start_recording(&opts, &cfg)?;
    let context =
        Context::with_options(ContextOptions::new().domain_id(opts.domain_id)).map_err(ros_err)?;
    raise_middleware_priority(&cfg);
    // After the middleware's threads were made real-time: the probe's own participant stays at
    // normal priority.
    let guard_status = Arc::new(guard::Status::default());
    guard::spawn(&context, guard::Limits::of(&cfg), guard_status.clone()).map_err(|source| {
        Error::Io {
            path: PathBuf::from("<guard thread>"),
            source,
        }
    })?;
    let node_name = NodeName::new(&opts.namespace, &opts.node_name).map_err(ros_err)?;
    let mut node: Node = context
        .new_node(node_name, params::node_options(&cfg, &live, &stats))
        .map_err(ros_err)?;
    let Endpoints {
        torque_cmd,
        effort_cmd,
        hub_speed_cmd,
        hardware_commands,
        hardware_states,
        joint_states,
        tip_deflection,
        tip_position,
        sensors,
        estimate,
        measured_joint_states,
        measured_sensors,
        clock,
        natural_frequencies,
        diagnostics,
        servers,
    } = Endpoints::create(&mut node, &opts.namespace, &cfg)?;
    let sink = RosSink {
        joint_states,
        hardware_states,
        tip_deflection,
        tip_position,
        sensors,
        estimate,
        clock,
        frames: StateFrames::of(&cfg),
        stats: stats.clone(),
        tap: recorder.as_ref().map(Recorder::tap),
    };

    let spinner = node.spinner().map_err(ros_err)?;
    // Every task holds DDS entities: they end before the node and the context are dropped.
    let mut tasks: Vec<JoinHandle<()>> = Vec::new();
    let spin_task = tokio::spawn(async move {
        if let Err(e) = spinner.spin().await {
            log::error!("ROS spinner stopped: {e}");
        }
    });

    let mut timing = Timing::of(&cfg);
    if cfg.mode == TwinMode::Shadow {
        // The shadow picks its publish instants on the arm's clock (`Shadow`'s
        // `Plant::observe`): the loop offers it every step.
        timing.publish_rate_hz = timing.physics_rate_hz;
    }
    let rt_loop = RtLoop::new(
        plant,
        sink,
        build_sensors(&cfg)?,
        ctl_rx,
        stats.clone(),
        timing,
        CommandLimits::of(&cfg),
    );
    let rt_thread = spawn_rt_thread(rt_loop)?;

    let commands = Arc::new(Commands {
        ctl: ctl_tx.clone(),
        stats: stats.clone(),
        live: live.clone(),
        log: RateLimited::default(),
    });
    tasks.extend([
        tokio::spawn(commands::follow_torque(torque_cmd, commands.clone())),
        tokio::spawn(commands::follow_effort(effort_cmd, commands.clone())),
        tokio::spawn(commands::follow_speed(hub_speed_cmd, commands.clone())),
    ]);
    if let Some(sub) = hardware_commands {
        tasks.push(tokio::spawn(topic_hardware::follow_commands(
            sub,
            commands.clone(),
            HardwareJoints::of(&cfg),
            cfg.topic_hardware.command_topic.clone(),
        )));
    }

    let shadow_stats = shadow.as_ref().map(|s| s.stats.clone());
    if let Some(link) = shadow {
        let inputs = Arc::new(MeasuredInputs::new(&cfg, link.inbox, link.stats));
        if let Some(sub) = measured_joint_states {
            tasks.push(tokio::spawn(measured::follow_joint_states(
                sub,
                inputs.clone(),
            )));
        }
        if let Some(sub) = measured_sensors {
            tasks.push(tokio::spawn(measured::follow_sensors(sub, inputs)));
        }
    }

    let frequencies = Arc::new(Frequencies::new(solver));
    tasks.extend(serve_requests(servers, &commands, &frequencies));
    tasks.push(tokio::spawn(natural_frequencies::publish(
        frequencies.clone(),
        live.clone(),
        stats.clone(),
        recorder.as_ref().map(Recorder::tap),
        natural_frequencies,
    )));
    tasks.push(tokio::spawn(diagnostics::publish_every_second(Reporter {
        stats: stats.clone(),
        guard: guard_status.clone(),
        live: live.clone(),
        name: format!("{}: twin", opts.node_name),
        // The node's fully qualified name: "/sff_twin" in the root namespace, "/t0/sff_twin"
        // in "/t0".
        hardware_id: format!(
            "{}/{}",
            node.namespace().trim_end_matches('/'),
            opts.node_name
        ),
        tap: recorder.as_ref().map(Recorder::tap),
        health: recorder.as_ref().map(Recorder::health),
        shadow: shadow_stats,
        publisher: diagnostics,
    })));

    log::info!(
        "{} running on domain {}: {} mode, physics {} Hz, publish {} Hz, {} clock",
        node.fully_qualified_name(),
        opts.domain_id,
        cfg.mode.name(),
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

/// Starts the real-time loop on its own thread, `sff_twin-rt`.
fn spawn_rt_thread<P, S>(rt_loop: RtLoop<P, S>) -> Result<std::thread::JoinHandle<()>>
where
    P: Plant + 'static,
    S: Sink + 'static,
{
    std::thread::Builder::new()
        .name("sff_twin-rt".into())
        .spawn(move || rt_loop.run())
        .map_err(|source| Error::Io {
            path: PathBuf::from("<real-time thread>"),
            source,
        })
}

/// One task per service server, each request handed to its handler in [`services`].
fn serve_requests<M: Send + 'static>(
    servers: Servers,
    commands: &Arc<Commands<M>>,
    frequencies: &Arc<Frequencies>,
) -> Vec<JoinHandle<()>> {
    let Servers {
        get_natural_frequencies,
        set_torque,
        reset,
        pause,
        step,
    } = servers;
    let mut handles = Vec::new();
    handles.push(tokio::spawn(services::serve(
        get_natural_frequencies,
        "get_natural_frequencies",
        {
            let (f, c) = (frequencies.clone(), commands.clone());
            move |req| {
                let (f, cfg, st) = (f.clone(), c.live.snapshot(), c.stats.clone());
                services::get_natural_frequencies(f, cfg, st, req)
            }
        },
    )));
    handles.push(tokio::spawn(services::serve(set_torque, "set_torque", {
        let c = commands.clone();
        move |req| std::future::ready(services::set_torque(&c, &req))
    })));
    handles.push(tokio::spawn(services::serve(reset, "reset", {
        let c = commands.clone();
        move |_| std::future::ready(services::reset(&c))
    })));
    handles.push(tokio::spawn(services::serve(pause, "pause", {
        let c = commands.clone();
        move |req| std::future::ready(services::pause(&c, &req))
    })));
    handles.push(tokio::spawn(services::serve(step, "step", {
        let c = commands.clone();
        move |req| {
            let c = c.clone();
            async move { services::step(&c, &req).await }
        }
    })));
    handles
}

/// RustDDS sends every sample from its participant event-loop thread: at normal priority on a
/// loaded machine that thread, not the loop, decides when samples reach the wire, so it runs
/// under `SCHED_FIFO` [`TRANSPORT_PRIORITY`] (pinned beside the loop with `sim.cpu_affinity`,
/// see [`pin_thread`](crate::ros::rt::os::pin_thread)). Not when the loop runs unthrottled:
/// the middleware is then busy all the time (see [`Pacing::unthrottled`]).
fn raise_middleware_priority(cfg: &Config) {
    if Pacing::of(cfg).unthrottled() {
        return;
    }
    match request_fifo_for_threads("RustDDS", TRANSPORT_PRIORITY) {
        Ok(n) => match Timing::of(cfg)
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
            None => log::info!("{n} middleware threads run under SCHED_FIFO {TRANSPORT_PRIORITY}"),
        },
        Err(e) => log::warn!(
            "SCHED_FIFO {TRANSPORT_PRIORITY} refused for the middleware threads ({e}); \
             samples may reach the wire late under load"
        ),
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ClockMode;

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
}
