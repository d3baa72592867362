//! The real-time loop: one thread that advances the twin on absolute deadlines and hands each
//! publish instant's outputs to a [`Sink`].
//!
//! Physics runs at `sim.physics_rate_hz` (step `h`), outputs go out at `sim.publish_rate_hz`
//! of simulation time. In `realtime` mode step `n` is due at wall time `t0 + n·h`; in `fast`
//! mode at `t0 + n·h / real_time_factor`, or as fast as possible when the factor is 0. The
//! thread sleeps with `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)` to those deadlines, so
//! lateness never accumulates into drift, and asks for `SCHED_FIFO` priority 50 (falling back,
//! with a warning, when refused). Everything else — commands, pause / step / reset, live
//! parameter changes, model swaps — arrives as a [`Control`] on a bounded channel that the loop
//! drains once per tick without blocking; nothing slow (an eigen-solve, a model rebuild, a
//! service reply) ever runs on this thread.
//!
//! Commands reach the loop already validated ([`check_torque`], [`check_speed`]): a NaN, ±inf
//! or wrong-length command never gets here, so it cannot touch the state. The deadman
//! (`command.timeout_s`) counts in simulation time, like every stamp the node publishes: a
//! paused twin holds its command, and a controller running on `/clock` sees the timeout it
//! configured.
//!
//! Numerical faults: a step whose state would turn non-finite ([`ModelError::Diverged`]), or
//! a publish instant whose outputs are not all finite ([`sample_is_finite`]), is counted
//! (`Stats::divergences`, `Stats::withheld_samples`), recorded with its simulation time as the
//! last error (`/diagnostics` then reports ERROR), and the twin goes back to rest with zero
//! torque; a non-finite sample is never handed to the [`Sink`].

use std::sync::atomic::{AtomicBool, AtomicI64, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TryRecvError};
use std::sync::{Arc, Mutex};

use crate::config::Config;
use crate::model::{Damping, ModelError, ServoGains};

/// What drives the motor: a torque, or a set-point of the built-in speed servo.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drive {
    /// Motor torque τ [N·m].
    Torque(f64),
    /// Hub speed set-point of the speed servo [rad/s].
    Speed(f64),
}

/// One step's outputs, copied out of the plant into a buffer the loop owns (MODEL.md §5,
/// "Outputs"). Angles in rad, rates in rad/s, torques in N·m, lengths in m.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Sample {
    /// Simulation time \[s\].
    pub t: f64,
    /// Motor angle θm.
    pub motor_angle: f64,
    /// Motor rate θ̇m.
    pub motor_rate: f64,
    /// Hub angle θ.
    pub hub_angle: f64,
    /// Hub rate θ̇.
    pub hub_rate: f64,
    /// Torque applied to the motor (after saturation, or the servo's output).
    pub applied_torque: f64,
    /// Joint spring torque k(θm − θ).
    pub spring_torque: f64,
    /// Tip deflection w(L) in the tangential frame.
    pub tip_deflection: f64,
    /// Tip deflection rate ẇ(L) [m/s].
    pub tip_deflection_rate: f64,
    /// Tip slope w'(L) \[rad\].
    pub tip_slope: f64,
    /// Tip position in the base frame, x.
    pub tip_x: f64,
    /// Tip position in the base frame, y.
    pub tip_y: f64,
    /// The reduced model's modal coordinates.
    pub modal: Vec<f64>,
}

/// The physics the loop advances: the twin, seen through what the node needs of it.
pub trait Plant: Send {
    /// A prepared replacement model (built off the loop thread, swapped in on it).
    type Model: Send + 'static;

    /// Advances one physics step under `drive`.
    ///
    /// # Errors
    /// [`ModelError::Diverged`] when the state would turn non-finite; the plant then keeps its
    /// last finite state.
    fn step(&mut self, drive: Drive) -> Result<(), ModelError>;
    /// Simulation time \[s\].
    fn time(&self) -> f64;
    /// Copies the current outputs into `out` (whose `modal` buffer is reused).
    fn sample(&self, out: &mut Sample);
    /// Back to rest (angles, rates, modal state and servo integrator zero); time keeps running.
    fn reset(&mut self);
    /// Replaces the model, carrying the physical state over.
    ///
    /// # Errors
    /// The model's refusal; the plant is then unchanged.
    fn swap_model(&mut self, model: Self::Model) -> Result<(), ModelError>;
    /// Changes the dissipation.
    ///
    /// # Errors
    /// The model's refusal; the plant is then unchanged.
    fn set_damping(&mut self, damping: Damping) -> Result<(), ModelError>;
    /// Changes the speed-servo gains and limit.
    ///
    /// # Errors
    /// The model's refusal; the plant is then unchanged.
    fn set_servo(&mut self, servo: ServoGains) -> Result<(), ModelError>;
    /// Builds a replacement model for `cfg` (slow: run it off the loop thread).
    ///
    /// # Errors
    /// The model's refusal of the parameters.
    fn prepare(cfg: &Config) -> Result<Self::Model, ModelError>
    where
        Self: Sized;
}

/// Where the loop's outputs go (the node's publishers, or a recorder in tests).
pub trait Sink: Send {
    /// One publish instant: `sample` at simulation time `sample.t`; `clock` asks for a
    /// `/clock` message too.
    fn publish(&mut self, sample: &Sample, clock: bool);
    /// Only `/clock` (while paused), at simulation time `t` \[s\].
    fn publish_clock(&mut self, t: f64);
}

/// How the loop paces simulation time against the wall clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pacing {
    /// One simulated second per wall second.
    Realtime,
    /// `factor` simulated seconds per wall second; `0` runs as fast as possible.
    Fast {
        /// Real-time factor, `>= 0`.
        factor: f64,
    },
}

/// Timing of the loop (from the `sim.*` settings).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    /// Physics rate \[Hz\].
    pub physics_rate_hz: f64,
    /// Publish rate \[Hz\] of simulation time (`<=` the physics rate).
    pub publish_rate_hz: f64,
    /// Pacing against the wall clock.
    pub pacing: Pacing,
    /// Publish `/clock` even at 1× real time.
    pub always_clock: bool,
    /// Ask for `SCHED_FIFO` on the loop thread.
    pub realtime_priority: bool,
    /// Pin the loop, while under `SCHED_FIFO`, to this CPU (`sim.cpu_affinity`, see
    /// [`pin_thread`]).
    pub cpu: Option<usize>,
}

/// Command handling (from the `command.*` settings).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandLimits {
    /// Deadman timeout \[s\] of simulation time; 0 disables it.
    pub timeout_s: f64,
    /// Torque saturation [N·m], `> 0`.
    pub torque_limit: f64,
}

/// How a command was sent: topics are watched by the deadman, `set_torque` holds for its own
/// duration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Hold {
    /// From a topic: held until the next command or the deadman timeout.
    UntilTimeout,
    /// From `set_torque` with a duration: held for this long \[s\], then torque 0.
    For(f64),
    /// From `set_torque` with duration 0: held until the next command.
    UntilNext,
}

/// A request to the loop thread.
#[derive(Debug)]
pub enum Control<M> {
    /// A validated command.
    Command {
        /// What to drive.
        drive: Drive,
        /// How long it holds.
        hold: Hold,
    },
    /// Back to rest, commands cleared.
    Reset,
    /// `true` pauses, `false` resumes.
    Pause(bool),
    /// While paused, advance exactly `steps` steps and publish the state reached (once); the
    /// reply is the new simulation time \[s\] or the reason for refusing.
    Step {
        /// Number of physics steps.
        steps: u32,
        /// Where the answer goes.
        reply: SyncSender<Result<f64, String>>,
    },
    /// A prepared model to swap in.
    Swap(Box<M>),
    /// New dissipation.
    Damping(Damping),
    /// New speed-servo gains.
    Servo(ServoGains),
    /// New pacing (the real-time factor changed).
    Pacing(Pacing),
    /// New command handling.
    Limits(CommandLimits),
    /// Ends the loop.
    Shutdown,
}

/// A command refused before it reaches the loop.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Rejected {
    /// NaN or ±inf.
    #[error("{what} must be finite, got {value}")]
    NonFinite {
        /// Which value.
        what: &'static str,
        /// The value given.
        value: f64,
    },
    /// A `Float64MultiArray` command without exactly one element.
    #[error("effort command must have exactly 1 element, got {len}")]
    WrongLength {
        /// Number of elements received.
        len: usize,
    },
}

/// Validates and saturates a torque command: `Ok((τ_applied, saturated))`.
///
/// # Errors
/// [`Rejected::NonFinite`] for NaN / ±inf.
pub fn check_torque(torque: f64, limit: f64) -> Result<(f64, bool), Rejected> {
    if !torque.is_finite() {
        return Err(Rejected::NonFinite {
            what: "torque",
            value: torque,
        });
    }
    let applied = torque.clamp(-limit, limit);
    Ok((applied, applied != torque))
}

/// Validates a hub-speed set-point.
///
/// # Errors
/// [`Rejected::NonFinite`] for NaN / ±inf.
pub fn check_speed(speed: f64) -> Result<f64, Rejected> {
    if speed.is_finite() {
        Ok(speed)
    } else {
        Err(Rejected::NonFinite {
            what: "hub speed",
            value: speed,
        })
    }
}

/// Live figures of the loop, shared with the diagnostics and the frequency publisher.
#[derive(Debug, Default)]
pub struct Stats {
    /// Physics steps taken.
    pub steps: AtomicU64,
    /// Publish instants handled.
    pub publishes: AtomicU64,
    /// Ticks whose work ended after the next deadline.
    pub overruns: AtomicU64,
    /// Times the loop fell so far behind that it re-anchored its deadlines.
    pub resyncs: AtomicU64,
    /// Simulation time \[ns\].
    pub sim_time_ns: AtomicI64,
    /// Hub rate θ̇ [rad/s], as `f64` bits.
    pub hub_rate_bits: AtomicU64,
    /// Whether the last command was a speed set-point.
    pub speed_mode: AtomicBool,
    /// Speed set-point of speed mode [rad/s], as `f64` bits.
    pub speed_setpoint_bits: AtomicU64,
    /// Applied torque [N·m], as `f64` bits.
    pub applied_torque_bits: AtomicU64,
    /// Non-finite commands rejected.
    pub rejected_non_finite: AtomicU64,
    /// Wrong-length array commands rejected.
    pub rejected_length: AtomicU64,
    /// Commands saturated to the torque limit.
    pub saturated: AtomicU64,
    /// Times the deadman zeroed the torque.
    pub deadman_trips: AtomicU64,
    /// Whether the deadman currently holds the torque at zero.
    pub deadman_active: AtomicBool,
    /// Whether the twin is paused.
    pub paused: AtomicBool,
    /// Publications the middleware refused (send window full).
    pub publish_failures: AtomicU64,
    /// Model refusals: diverged steps, refused swaps or setting changes.
    pub model_errors: AtomicU64,
    /// Valid commands that reached the loop.
    pub commands_received: AtomicU64,
    /// Models swapped in (payload changes applied).
    pub model_swaps: AtomicU64,
    /// Worst lateness of a wake-up over the current diagnostics window \[ns\].
    pub max_late_ns: AtomicI64,
    /// Whether the loop runs under `SCHED_FIFO`.
    pub realtime_scheduling: AtomicBool,
    /// The last model error, if any.
    pub last_error: Mutex<Option<String>>,
    /// Simulation time of the last model error \[s\], as `f64` bits (meaningful once
    /// `last_error` is set).
    pub last_error_time_bits: AtomicU64,
    /// Non-finite states caught (a diverged step, or a non-finite output withheld): each
    /// returned the twin to rest.
    pub divergences: AtomicU64,
    /// Publish instants whose outputs were non-finite and so were not published.
    pub withheld_samples: AtomicU64,
    /// Parameter changes refused (unknown name, wrong type, out of range, read-only).
    pub rejected_parameters: AtomicU64,
    /// Service requests refused for their content (NaN or absurd values, unknown codes).
    pub rejected_requests: AtomicU64,
}

impl Stats {
    /// Simulation time \[s\].
    pub fn sim_time(&self) -> f64 {
        self.sim_time_ns.load(Ordering::Relaxed) as f64 * 1e-9
    }

    /// Hub rate [rad/s].
    pub fn hub_rate(&self) -> f64 {
        f64::from_bits(self.hub_rate_bits.load(Ordering::Relaxed))
    }

    /// The speed set-point in speed mode [rad/s], `None` in torque mode.
    pub fn speed_setpoint(&self) -> Option<f64> {
        self.speed_mode
            .load(Ordering::Relaxed)
            .then(|| f64::from_bits(self.speed_setpoint_bits.load(Ordering::Relaxed)))
    }

    fn set_drive(&self, drive: Drive) {
        match drive {
            Drive::Speed(s) => {
                self.speed_setpoint_bits
                    .store(s.to_bits(), Ordering::Relaxed);
                self.speed_mode.store(true, Ordering::Relaxed);
            }
            Drive::Torque(_) => self.speed_mode.store(false, Ordering::Relaxed),
        }
    }

    /// Applied torque [N·m].
    pub fn applied_torque(&self) -> f64 {
        f64::from_bits(self.applied_torque_bits.load(Ordering::Relaxed))
    }

    /// Simulation time of the last model error \[s\], `None` before any.
    pub fn last_error_time(&self) -> Option<f64> {
        let set = self.last_error.lock().map(|e| e.is_some()).unwrap_or(false);
        set.then(|| f64::from_bits(self.last_error_time_bits.load(Ordering::Relaxed)))
    }
}

/// Whether every number of `s` is finite (what may be published).
pub fn sample_is_finite(s: &Sample) -> bool {
    [
        s.t,
        s.motor_angle,
        s.motor_rate,
        s.hub_angle,
        s.hub_rate,
        s.applied_torque,
        s.spring_torque,
        s.tip_deflection,
        s.tip_deflection_rate,
        s.tip_slope,
        s.tip_x,
        s.tip_y,
    ]
    .iter()
    .chain(&s.modal)
    .all(|v| v.is_finite())
}

/// Monotonic clock reading \[ns\].
pub fn monotonic_ns() -> i64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec * 1_000_000_000 + ts.tv_nsec
}

/// Sleeps until the monotonic clock reads `deadline_ns` (absolute, so no drift).
pub(crate) fn sleep_until(deadline_ns: i64) {
    let ts = libc::timespec {
        tv_sec: deadline_ns.div_euclid(1_000_000_000),
        tv_nsec: deadline_ns.rem_euclid(1_000_000_000),
    };
    loop {
        // SAFETY: `ts` is a valid timespec; the remaining-time pointer may be null with
        // TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            break;
        }
    }
}

/// Asks for `SCHED_FIFO` priority `priority` on the calling thread.
///
/// # Errors
/// The OS error when refused (no privilege, or a container without real-time budget).
pub fn request_fifo(priority: i32) -> std::io::Result<()> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: `pthread_self` is the calling thread; `param` is a valid sched_param.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::from_raw_os_error(rc))
    }
}

/// Returns the calling thread to normal (`SCHED_OTHER`) scheduling.
///
/// # Errors
/// The OS error when refused.
pub fn request_normal() -> std::io::Result<()> {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: `pthread_self` is the calling thread; `param` is a valid sched_param.
    let rc =
        unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_OTHER, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::from_raw_os_error(rc))
    }
}

/// `SCHED_FIFO` priority of the loop, as ros2_control's controller manager uses.
pub const FIFO_PRIORITY: i32 = 50;

/// `SCHED_FIFO` priority of the middleware threads that put the loop's samples on the wire:
/// just below the loop, so a send never waits behind ordinary work but never delays a step.
pub const TRANSPORT_PRIORITY: i32 = 49;

/// `SCHED_FIFO` priority of the node's I/O workers (command subscriptions, services,
/// parameters): below the transport, so a command or a request is taken off the middleware
/// as soon as it arrives rather than when ordinary work on the machine lets it. Solves that
/// take long leave this priority first (they run on blocking threads at normal priority).
pub const IO_PRIORITY: i32 = 48;

/// The threads of this process whose name starts with `prefix` (Linux names are at most 15
/// bytes).
fn threads_named(prefix: &str) -> std::io::Result<Vec<libc::pid_t>> {
    let mut tids = Vec::new();
    for entry in std::fs::read_dir("/proc/self/task")? {
        let entry = entry?;
        let Ok(name) = std::fs::read_to_string(entry.path().join("comm")) else {
            continue;
        };
        if let Some(tid) = name
            .trim_end()
            .starts_with(prefix)
            .then(|| entry.file_name().to_str()?.parse::<libc::pid_t>().ok())
            .flatten()
        {
            tids.push(tid);
        }
    }
    Ok(tids)
}

/// Asks for `SCHED_FIFO` `priority` on every thread of this process whose name starts with
/// `prefix`; returns how many threads got it.
///
/// # Errors
/// The first refusal (no privilege); threads already changed keep their new policy.
pub fn request_fifo_for_threads(prefix: &str, priority: i32) -> std::io::Result<usize> {
    let tids = threads_named(prefix)?;
    for &tid in &tids {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: `tid` is a thread of this process; `param` is a valid sched_param.
        if unsafe { libc::sched_setscheduler(tid, libc::SCHED_FIFO, &param) } != 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(tids.len())
}

/// The CPUs thread `tid` (0: the calling thread) may run on.
fn affinity(tid: libc::pid_t) -> std::io::Result<libc::cpu_set_t> {
    // SAFETY: a zeroed cpu_set_t is a valid (empty) set, filled by sched_getaffinity with
    // its size.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(tid, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Err(std::io::Error::last_os_error());
        }
        Ok(set)
    }
}

fn set_affinity(tid: libc::pid_t, set: &libc::cpu_set_t) -> std::io::Result<()> {
    // SAFETY: `set` is a valid cpu_set_t of the size passed.
    if unsafe { libc::sched_setaffinity(tid, std::mem::size_of::<libc::cpu_set_t>(), set) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

/// Restricts thread `tid` (0: the calling thread) to `cpu`.
///
/// With `sim.cpu_affinity` the node pins the real-time loop and the middleware's event-loop
/// thread to one CPU. A tick publishes three samples (`joint_states`, `tip_deflection`,
/// `tip_position`); on one CPU the loop (`SCHED_FIFO` [`FIFO_PRIORITY`]) hands all three
/// over before the event loop ([`TRANSPORT_PRIORITY`]) runs, and one wake-up sends them; on
/// two CPUs the event loop wakes for each sample, each wake-up an inter-processor interrupt,
/// which a virtual machine makes expensive. Measured at 1 kHz with a subscriber: node CPU
/// 19 % of a core unpinned, 13–15 % pinned. Not the default: every twin on a machine would
/// pick the same CPU, and several twins (or a twin and a controller) pinned together share
/// one CPU while the others idle.
///
/// # Errors
/// The refusal of `sched_setaffinity`.
pub fn pin_thread(tid: libc::pid_t, cpu: usize) -> std::io::Result<()> {
    // SAFETY: a zeroed cpu_set_t is an empty set; `cpu` is checked against its size.
    let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
    if cpu >= libc::CPU_SETSIZE as usize {
        return Err(std::io::Error::from(std::io::ErrorKind::InvalidInput));
    }
    // SAFETY: `cpu` is below CPU_SETSIZE.
    unsafe { libc::CPU_SET(cpu, &mut set) };
    set_affinity(tid, &set)
}

/// Lets the calling thread run on every CPU the process's main thread may run on again.
///
/// # Errors
/// The refusal of `sched_getaffinity` / `sched_setaffinity`.
pub fn unpin_current_thread() -> std::io::Result<()> {
    // SAFETY: getpid has no preconditions.
    let set = affinity(unsafe { libc::getpid() })?;
    set_affinity(0, &set)
}

/// Restricts every thread of this process whose name starts with `prefix` to `cpu`; returns
/// how many.
///
/// # Errors
/// The first refusal.
pub fn pin_threads(prefix: &str, cpu: usize) -> std::io::Result<usize> {
    let tids = threads_named(prefix)?;
    for &tid in &tids {
        pin_thread(tid, cpu)?;
    }
    Ok(tids.len())
}

/// Returns heap pages the allocator keeps on its free lists to the system (glibc's
/// `malloc_trim`) and says how long that took, in ns.
///
/// The node's heap is flat at steady state (a saw-tooth of a few MB as the DDS caches fill and
/// are cleaned), but glibc's per-thread arenas keep the freed pages, so the resident size
/// creeps by about 1 KB/s at 1 kHz publishing and never shrinks. Called every few seconds from
/// a non-real-time task, this keeps the resident size flat and equal to what is in use. The
/// real-time loop does not allocate per step, so the arena locks taken here do not stall it.
pub fn release_free_heap() -> i64 {
    let t0 = monotonic_ns();
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only walks the allocator's own free lists under its own locks.
    unsafe {
        libc::malloc_trim(0);
    }
    monotonic_ns() - t0
}

/// The loop falls this far behind its deadlines before it stops catching up and re-anchors
/// (a stalled machine must not make the twin race through the backlog) [ns].
const MAX_LAG_NS: i64 = 100_000_000;

/// How often `/clock` is repeated while paused, for late joiners [ns].
const PAUSED_CLOCK_PERIOD_NS: i64 = 100_000_000;

/// The current command and its deadman / hold bookkeeping.
#[derive(Debug, Clone, Copy)]
struct Commanded {
    drive: Drive,
    /// Simulation time [s] after which the torque returns to zero, if any.
    expires_at: Option<f64>,
}

/// The loop itself; run it with [`RtLoop::run`] on a thread of its own.
#[derive(Debug)]
pub struct RtLoop<P: Plant, S: Sink> {
    plant: P,
    sink: S,
    rx: Receiver<Control<P::Model>>,
    stats: Arc<Stats>,
    timing: Timing,
    limits: CommandLimits,
    commanded: Commanded,
    paused: bool,
    sample: Sample,
    /// Steps taken since the pacing anchor.
    anchor_steps: u64,
    /// Wall time of the pacing anchor [ns].
    anchor_ns: i64,
    /// Steps taken since start (the publish schedule counts these).
    total_steps: u64,
}

impl<P: Plant, S: Sink> RtLoop<P, S> {
    /// A loop over `plant`, publishing into `sink`, controlled through `rx`.
    pub fn new(
        plant: P,
        sink: S,
        rx: Receiver<Control<P::Model>>,
        stats: Arc<Stats>,
        timing: Timing,
        limits: CommandLimits,
    ) -> Self {
        let mut sample = Sample::default();
        plant.sample(&mut sample);
        Self {
            plant,
            sink,
            rx,
            stats,
            timing,
            limits,
            commanded: Commanded {
                drive: Drive::Torque(0.0),
                expires_at: None,
            },
            paused: false,
            sample,
            anchor_steps: 0,
            anchor_ns: 0,
            total_steps: 0,
        }
    }

    /// Wall-clock nanoseconds per physics step under the pacing, `None` when unpaced.
    fn period_ns(&self) -> Option<f64> {
        let h_ns = 1e9 / self.timing.physics_rate_hz;
        match self.timing.pacing {
            Pacing::Realtime => Some(h_ns),
            Pacing::Fast { factor } if factor > 0.0 => Some(h_ns / factor),
            Pacing::Fast { .. } => None,
        }
    }

    fn clock_wanted(&self) -> bool {
        self.timing.always_clock || !matches!(self.timing.pacing, Pacing::Realtime)
    }

    /// Runs until [`Control::Shutdown`] or until every sender is gone.
    pub fn run(mut self) {
        self.apply_scheduling();
        self.publish_now();
        self.anchor(monotonic_ns());
        let mut last_paused_clock = 0_i64;
        loop {
            if self.paused {
                match self.rx.recv_timeout(std::time::Duration::from_millis(20)) {
                    Ok(c) => {
                        if !self.handle(c) {
                            return;
                        }
                    }
                    Err(RecvTimeoutError::Timeout) => {}
                    Err(RecvTimeoutError::Disconnected) => return,
                }
                let now = monotonic_ns();
                if self.paused && now - last_paused_clock >= PAUSED_CLOCK_PERIOD_NS {
                    self.sink.publish_clock(self.plant.time());
                    last_paused_clock = now;
                }
                if !self.paused {
                    self.anchor(monotonic_ns());
                }
                continue;
            }
            if !self.drain() {
                return;
            }
            if self.paused {
                continue;
            }
            self.tick(true);
            if let Some(period) = self.period_ns() {
                let due = self.anchor_ns + (self.anchor_steps as f64 * period) as i64;
                let now = monotonic_ns();
                if now > due {
                    let late = now - due;
                    if late > period as i64 {
                        self.stats.overruns.fetch_add(1, Ordering::Relaxed);
                    }
                    if late > MAX_LAG_NS {
                        self.stats.resyncs.fetch_add(1, Ordering::Relaxed);
                        self.anchor(now);
                    }
                } else {
                    sleep_until(due);
                    let late = monotonic_ns() - due;
                    self.stats.max_late_ns.fetch_max(late, Ordering::Relaxed);
                }
            }
        }
    }

    /// `SCHED_FIFO` while the loop is paced (it sleeps between steps, so it only takes the
    /// CPU when a step is due); normal scheduling when it runs as fast as possible, where a
    /// real-time thread that never sleeps would starve every other process on the machine.
    fn apply_scheduling(&mut self) {
        let want_fifo = self.timing.realtime_priority && self.period_ns().is_some();
        let have_fifo = self.stats.realtime_scheduling.load(Ordering::Relaxed);
        if want_fifo == have_fifo {
            return;
        }
        let result = if want_fifo {
            request_fifo(FIFO_PRIORITY)
        } else {
            request_normal()
        };
        match (want_fifo, result) {
            (true, Ok(())) => {
                self.stats
                    .realtime_scheduling
                    .store(true, Ordering::Relaxed);
                let cpu = self.timing.cpu;
                match cpu.map(|c| pin_thread(0, c)) {
                    Some(Ok(())) => log::info!(
                        "real-time loop runs under SCHED_FIFO priority {FIFO_PRIORITY} on CPU {}",
                        cpu.unwrap_or_default()
                    ),
                    Some(Err(e)) => log::warn!(
                        "real-time loop runs under SCHED_FIFO priority {FIFO_PRIORITY}; \
                         sim.cpu_affinity {}: pinning refused ({e}), not pinned",
                        cpu.unwrap_or_default()
                    ),
                    None => {
                        log::info!("real-time loop runs under SCHED_FIFO priority {FIFO_PRIORITY}")
                    }
                }
            }
            (true, Err(e)) => log::warn!(
                "SCHED_FIFO priority {FIFO_PRIORITY} refused ({e}); the loop runs at normal \
                 priority and its timing jitter will be larger"
            ),
            (false, Ok(())) => {
                self.stats
                    .realtime_scheduling
                    .store(false, Ordering::Relaxed);
                if let Err(e) = unpin_current_thread() {
                    log::warn!("could not let the loop run on every CPU again: {e}");
                }
                log::info!("unthrottled loop runs at normal priority, on any CPU");
            }
            (false, Err(e)) => log::warn!("could not return the loop to normal priority: {e}"),
        }
    }

    fn anchor(&mut self, now_ns: i64) {
        self.anchor_ns = now_ns;
        self.anchor_steps = 0;
    }

    /// Handles every pending control; `false` on shutdown.
    fn drain(&mut self) -> bool {
        loop {
            match self.rx.try_recv() {
                Ok(c) => {
                    if !self.handle(c) {
                        return false;
                    }
                }
                Err(TryRecvError::Empty) => return true,
                Err(TryRecvError::Disconnected) => return false,
            }
        }
    }

    /// Applies one control; `false` on shutdown.
    fn handle(&mut self, control: Control<P::Model>) -> bool {
        match control {
            Control::Command { drive, hold } => {
                let now = self.plant.time();
                let expires_at = match (drive, hold) {
                    (_, Hold::UntilTimeout) if self.limits.timeout_s > 0.0 => {
                        Some(now + self.limits.timeout_s)
                    }
                    (_, Hold::For(d)) => Some(now + d),
                    _ => None,
                };
                self.commanded = Commanded { drive, expires_at };
                self.stats.commands_received.fetch_add(1, Ordering::Relaxed);
                self.stats.deadman_active.store(false, Ordering::Relaxed);
                self.stats.set_drive(drive);
            }
            Control::Reset => {
                self.plant.reset();
                self.commanded = Commanded {
                    drive: Drive::Torque(0.0),
                    expires_at: None,
                };
                self.stats.set_drive(Drive::Torque(0.0));
                self.stats.deadman_active.store(false, Ordering::Relaxed);
                self.publish_now();
            }
            Control::Pause(p) => {
                self.paused = p;
                self.stats.paused.store(p, Ordering::Relaxed);
                if p {
                    self.sink.publish_clock(self.plant.time());
                }
            }
            Control::Step { steps, reply } => {
                let answer = if self.paused {
                    // One publication for the whole batch: a burst of intermediate samples
                    // would overrun the reliable send window and could drop the final one.
                    for _ in 0..steps {
                        self.tick(false);
                    }
                    self.publish_now();
                    Ok(self.plant.time())
                } else {
                    Err("not paused: call pause with data: true first".to_string())
                };
                // The requester may have given up waiting; nothing to do then.
                let _ = reply.try_send(answer);
            }
            Control::Swap(model) => {
                match self.plant.swap_model(*model) {
                    Ok(()) => self.stats.model_swaps.fetch_add(1, Ordering::Relaxed),
                    Err(e) => {
                        self.note_error(&format!("model swap refused: {e}"));
                        0
                    }
                };
                self.publish_now();
            }
            Control::Damping(d) => {
                if let Err(e) = self.plant.set_damping(d) {
                    self.note_error(&format!("damping change refused: {e}"));
                }
            }
            Control::Servo(g) => {
                if let Err(e) = self.plant.set_servo(g) {
                    self.note_error(&format!("servo change refused: {e}"));
                }
            }
            Control::Pacing(p) => {
                self.timing.pacing = p;
                self.apply_scheduling();
                self.anchor(monotonic_ns());
            }
            Control::Limits(l) => self.limits = l,
            Control::Shutdown => return false,
        }
        true
    }

    /// The drive for the next step, after the deadman / hold check.
    fn current_drive(&mut self) -> Drive {
        if let Some(t) = self.commanded.expires_at
            && self.plant.time() >= t - 1e-12
        {
            self.commanded = Commanded {
                drive: Drive::Torque(0.0),
                expires_at: None,
            };
            self.stats.deadman_trips.fetch_add(1, Ordering::Relaxed);
            self.stats.deadman_active.store(true, Ordering::Relaxed);
            self.stats.set_drive(Drive::Torque(0.0));
        }
        self.commanded.drive
    }

    /// Counts and records a model refusal (logging is off the hot path: it only happens on
    /// an error).
    fn note_error(&self, what: &str) {
        self.stats.model_errors.fetch_add(1, Ordering::Relaxed);
        log::error!("{what}");
        self.stats
            .last_error_time_bits
            .store(self.plant.time().to_bits(), Ordering::Relaxed);
        if let Ok(mut last) = self.stats.last_error.lock() {
            *last = Some(what.to_string());
        }
    }

    /// A non-finite state was caught (`what` says where): the error is recorded with its
    /// simulation time, the twin goes back to rest and the command to zero torque. Rest, not
    /// the last finite state: that state is the edge of the divergence (e.g. rates of
    /// 1e150 rad/s), and stepping on from it would diverge again on the next tick.
    fn recover_from_non_finite(&mut self, what: &str) {
        self.stats.divergences.fetch_add(1, Ordering::Relaxed);
        self.note_error(&format!(
            "{what}; the twin is back at rest and the command is zero torque"
        ));
        self.plant.reset();
        self.commanded = Commanded {
            drive: Drive::Torque(0.0),
            expires_at: None,
        };
        self.stats.set_drive(Drive::Torque(0.0));
    }

    /// One physics step, and (with `publish`) a publication when the schedule says so.
    fn tick(&mut self, publish: bool) {
        let drive = self.current_drive();
        if let Err(e) = self.plant.step(drive) {
            self.recover_from_non_finite(&e.to_string());
        }
        self.total_steps += 1;
        self.anchor_steps += 1;
        self.stats.steps.fetch_add(1, Ordering::Relaxed);
        // Publish when step n crosses a multiple of the publish period (average rate exact,
        // jitter at most one physics step when the rates are not commensurate).
        let ratio = self.timing.publish_rate_hz / self.timing.physics_rate_hz;
        let n = self.total_steps as f64;
        if publish && (n * ratio + 1e-9).floor() > ((n - 1.0) * ratio + 1e-9).floor() {
            self.publish_now();
        } else {
            self.update_stats_only();
        }
    }

    fn update_stats_only(&mut self) {
        let t = self.plant.time();
        self.stats
            .sim_time_ns
            .store((t * 1e9).round() as i64, Ordering::Relaxed);
    }

    fn publish_now(&mut self) {
        self.plant.sample(&mut self.sample);
        if !sample_is_finite(&self.sample) {
            self.stats.withheld_samples.fetch_add(1, Ordering::Relaxed);
            let t = self.sample.t;
            self.recover_from_non_finite(&format!("non-finite output at t = {t} s withheld"));
            self.plant.sample(&mut self.sample);
            if !sample_is_finite(&self.sample) {
                // Not even the rest state is finite: publish nothing rather than NaN.
                return;
            }
        }
        let s = &self.sample;
        self.stats
            .sim_time_ns
            .store((s.t * 1e9).round() as i64, Ordering::Relaxed);
        self.stats
            .hub_rate_bits
            .store(s.hub_rate.to_bits(), Ordering::Relaxed);
        self.stats
            .applied_torque_bits
            .store(s.applied_torque.to_bits(), Ordering::Relaxed);
        self.stats.publishes.fetch_add(1, Ordering::Relaxed);
        let clock = self.clock_wanted() || self.paused;
        self.sink.publish(&self.sample, clock);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::mpsc::sync_channel;

    /// Resident set size of this process [bytes] (`/proc/self/statm`, second field, pages).
    fn resident_bytes() -> u64 {
        let statm = std::fs::read_to_string("/proc/self/statm").expect("procfs");
        let pages: u64 = statm.split_whitespace().nth(1).unwrap().parse().unwrap();
        // SAFETY: sysconf has no preconditions.
        pages * unsafe { libc::sysconf(libc::_SC_PAGESIZE) } as u64
    }

    #[test]
    fn a_pinned_thread_runs_only_on_its_cpu_until_unpinned() {
        let count = |set: &libc::cpu_set_t| {
            // SAFETY: CPU_COUNT reads a valid set.
            unsafe { libc::CPU_COUNT(set) as usize }
        };
        // SAFETY: getpid has no preconditions.
        let set = affinity(unsafe { libc::getpid() }).expect("affinity");
        let process = count(&set);
        // The last CPU the process may run on.
        // SAFETY: `c` is below CPU_SETSIZE.
        let cpu = (0..libc::CPU_SETSIZE as usize)
            .rfind(|&c| unsafe { libc::CPU_ISSET(c, &set) })
            .expect("a CPU");
        std::thread::spawn(move || {
            pin_thread(0, cpu).expect("pin");
            let set = affinity(0).expect("affinity");
            // SAFETY: `cpu` is below CPU_SETSIZE.
            assert!(count(&set) == 1 && unsafe { libc::CPU_ISSET(cpu, &set) });
            std::thread::yield_now();
            // SAFETY: sched_getcpu has no preconditions.
            assert_eq!(unsafe { libc::sched_getcpu() }, cpu as i32);
            unpin_current_thread().expect("unpin");
            assert_eq!(count(&affinity(0).expect("affinity")), process);
        })
        .join()
        .expect("the pinned thread");
        assert!(pin_thread(0, libc::CPU_SETSIZE as usize).is_err());
    }

    #[test]
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    fn releasing_the_free_heap_returns_freed_pages_to_the_system() {
        // 32 MiB in 4 KiB blocks (below glibc's mmap threshold, so they live on the heap, and
        // within one 64 MiB heap of a thread arena), filled so that every page is resident.
        // The last block allocated, above the others, stays: freeing the rest leaves a hole
        // the allocator keeps (it can only give back the top of a heap by itself), so the
        // resident size stays up until the pages are handed back.
        const BLOCKS: usize = 8 * 1024;
        let mut blocks: Vec<Vec<u8>> = (0..BLOCKS)
            .map(|i| vec![1 + (i % 255) as u8; 4096])
            .collect();
        let pin = blocks.pop().expect("blocks");
        let full = resident_bytes();
        blocks.clear();
        blocks.shrink_to_fit();
        let before = resident_bytes();
        release_free_heap();
        let after = resident_bytes();
        assert_eq!(
            std::hint::black_box(&pin)[0],
            1 + ((BLOCKS - 1) % 255) as u8
        );
        let mib = |b: u64| b >> 20;
        assert!(
            before + 8 * 1024 * 1024 > full,
            "precondition: freeing alone gave back the pages ({} MiB resident full, {} MiB \
             after free), so the release cannot be seen",
            mib(full),
            mib(before)
        );
        assert!(
            before > after + 16 * 1024 * 1024,
            "resident {} MiB full, {} MiB after free, {} MiB after release: less than 16 MiB \
             released",
            mib(full),
            mib(before),
            mib(after)
        );
    }

    /// Two inertias on a spring (the rigid-link limit of the arm: Jm θ̈m = τ − k(θm − θ),
    /// J θ̈ = k(θm − θ)), semi-implicit Euler; enough to check the loop's bookkeeping.
    #[derive(Debug)]
    struct TwoMass {
        t: f64,
        h: f64,
        x: [f64; 4],
        tau: f64,
        damping: f64,
        stiffness: f64,
    }

    impl TwoMass {
        fn new(h: f64) -> Self {
            Self {
                t: 0.0,
                h,
                x: [0.0; 4],
                tau: 0.0,
                damping: 0.0,
                stiffness: 50.0,
            }
        }
    }

    impl Plant for TwoMass {
        type Model = f64;
        fn step(&mut self, drive: Drive) -> Result<(), ModelError> {
            let tau = match drive {
                Drive::Torque(t) => t,
                Drive::Speed(w) => 0.5 * (w - self.x[1]),
            };
            if tau.abs() > 1e6 {
                return Err(ModelError::Diverged { t: self.t });
            }
            self.tau = tau;
            let spring = self.stiffness * (self.x[0] - self.x[2]);
            self.x[1] += self.h * (tau - spring - self.damping * self.x[1]) / 0.016;
            self.x[3] += self.h * spring / 0.1;
            self.x[0] += self.h * self.x[1];
            self.x[2] += self.h * self.x[3];
            self.t += self.h;
            Ok(())
        }
        fn time(&self) -> f64 {
            self.t
        }
        fn sample(&self, out: &mut Sample) {
            out.t = self.t;
            out.motor_angle = self.x[0];
            out.motor_rate = self.x[1];
            out.hub_angle = self.x[2];
            out.hub_rate = self.x[3];
            out.applied_torque = self.tau;
        }
        fn reset(&mut self) {
            self.x = [0.0; 4];
            self.tau = 0.0;
        }
        fn swap_model(&mut self, stiffness: f64) -> Result<(), ModelError> {
            self.stiffness = stiffness;
            Ok(())
        }
        fn set_damping(&mut self, d: Damping) -> Result<(), ModelError> {
            self.damping = d.motor_friction;
            Ok(())
        }
        fn set_servo(&mut self, _: ServoGains) -> Result<(), ModelError> {
            Ok(())
        }
        fn prepare(cfg: &Config) -> Result<f64, ModelError> {
            Ok(cfg.arm.joint_stiffness)
        }
    }

    #[derive(Debug, Clone, Default)]
    struct Recorder(Arc<Mutex<Vec<(Sample, bool)>>>);
    impl Sink for Recorder {
        fn publish(&mut self, s: &Sample, clock: bool) {
            self.0.lock().unwrap().push((s.clone(), clock));
        }
        fn publish_clock(&mut self, _t: f64) {}
    }

    fn timing(pacing: Pacing) -> Timing {
        Timing {
            physics_rate_hz: 1000.0,
            publish_rate_hz: 200.0,
            pacing,
            always_clock: false,
            realtime_priority: false,
            cpu: None,
        }
    }

    const LIMITS: CommandLimits = CommandLimits {
        timeout_s: 0.5,
        torque_limit: 5.0,
    };

    struct Harness {
        tx: SyncSender<Control<f64>>,
        rec: Recorder,
        stats: Arc<Stats>,
        handle: std::thread::JoinHandle<()>,
    }

    fn start(pacing: Pacing, limits: CommandLimits, paused: bool) -> Harness {
        let (tx, rx) = sync_channel(64);
        let rec = Recorder::default();
        let stats = Arc::new(Stats::default());
        if paused {
            tx.send(Control::Pause(true)).unwrap();
        }
        let lp = RtLoop::new(
            TwoMass::new(1e-3),
            rec.clone(),
            rx,
            stats.clone(),
            timing(pacing),
            limits,
        );
        let handle = std::thread::spawn(move || lp.run());
        Harness {
            tx,
            rec,
            stats,
            handle,
        }
    }

    fn step(h: &Harness, n: u32) -> Result<f64, String> {
        let (rtx, rrx) = sync_channel(1);
        h.tx.send(Control::Step {
            steps: n,
            reply: rtx,
        })
        .unwrap();
        rrx.recv_timeout(std::time::Duration::from_secs(10))
            .unwrap()
    }

    fn wait_paused(h: &Harness) {
        for _ in 0..500 {
            if h.stats.paused.load(Ordering::Relaxed) {
                return;
            }
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        panic!("loop never paused");
    }

    #[test]
    fn bad_commands_are_refused_and_limits_saturate() {
        assert!(matches!(
            check_torque(f64::NAN, 5.0),
            Err(Rejected::NonFinite { .. })
        ));
        assert!(check_torque(f64::INFINITY, 5.0).is_err());
        assert_eq!(check_torque(7.0, 5.0).unwrap(), (5.0, true));
        assert_eq!(check_torque(-0.2, 5.0).unwrap(), (-0.2, false));
        assert!(check_speed(f64::NEG_INFINITY).is_err());
        let msg = check_torque(f64::NAN, 1.0).unwrap_err().to_string();
        assert!(msg.contains("torque") && msg.contains("NaN"), "{msg}");
    }

    #[test]
    fn paused_step_advances_exactly_and_refuses_when_running() {
        let h = start(Pacing::Realtime, LIMITS, true);
        wait_paused(&h);
        let t0 = h.stats.sim_time();
        let t = step(&h, 250).unwrap();
        assert!((t - t0 - 0.25).abs() < 1e-9, "t0 {t0}, t {t}");
        // Paused: the time stays where the steps left it.
        std::thread::sleep(std::time::Duration::from_millis(50));
        assert!((h.stats.sim_time() - t).abs() < 1e-12);
        h.tx.send(Control::Pause(false)).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(30));
        assert!(step(&h, 1).unwrap_err().contains("not paused"));
        h.tx.send(Control::Shutdown).unwrap();
        h.handle.join().unwrap();
    }

    #[test]
    fn deadman_zeroes_the_torque_after_the_timeout_in_sim_time() {
        let h = start(Pacing::Realtime, LIMITS, true);
        wait_paused(&h);
        h.tx.send(Control::Command {
            drive: Drive::Torque(0.2),
            hold: Hold::UntilTimeout,
        })
        .unwrap();
        step(&h, 400).unwrap();
        assert_eq!(h.stats.applied_torque(), 0.2);
        assert!(!h.stats.deadman_active.load(Ordering::Relaxed));
        step(&h, 200).unwrap();
        assert_eq!(h.stats.applied_torque(), 0.0);
        assert!(h.stats.deadman_active.load(Ordering::Relaxed));
        assert_eq!(h.stats.deadman_trips.load(Ordering::Relaxed), 1);
        // A timed hold ends exactly after its duration; a zero-duration one does not end.
        h.tx.send(Control::Command {
            drive: Drive::Torque(0.1),
            hold: Hold::For(0.05),
        })
        .unwrap();
        step(&h, 49).unwrap();
        assert_eq!(h.stats.applied_torque(), 0.1);
        step(&h, 2).unwrap();
        assert_eq!(h.stats.applied_torque(), 0.0);
        h.tx.send(Control::Command {
            drive: Drive::Torque(0.3),
            hold: Hold::UntilNext,
        })
        .unwrap();
        step(&h, 2000).unwrap();
        assert_eq!(h.stats.applied_torque(), 0.3);
        h.tx.send(Control::Shutdown).unwrap();
        h.handle.join().unwrap();
    }

    #[test]
    fn reset_returns_to_rest_and_time_keeps_running() {
        let h = start(Pacing::Realtime, LIMITS, true);
        wait_paused(&h);
        h.tx.send(Control::Command {
            drive: Drive::Torque(1.0),
            hold: Hold::UntilNext,
        })
        .unwrap();
        let t1 = step(&h, 100).unwrap();
        h.tx.send(Control::Reset).unwrap();
        let t2 = step(&h, 1).unwrap();
        assert!(t2 > t1);
        let rec = h.rec.0.lock().unwrap();
        let last = &rec.last().unwrap().0;
        assert_eq!(last.motor_angle, 0.0);
        assert_eq!(last.applied_torque, 0.0);
        drop(rec);
        h.tx.send(Control::Shutdown).unwrap();
        h.handle.join().unwrap();
    }

    #[test]
    fn realtime_pacing_follows_the_wall_clock_and_publishes_at_the_rate() {
        let h = start(Pacing::Realtime, LIMITS, false);
        let w0 = monotonic_ns();
        std::thread::sleep(std::time::Duration::from_millis(500));
        let sim = h.stats.sim_time();
        let wall = (monotonic_ns() - w0) as f64 * 1e-9;
        h.tx.send(Control::Shutdown).unwrap();
        h.handle.join().unwrap();
        // 1× real time within a few ms of the wall clock (start-up and one period).
        assert!((sim - wall).abs() < 0.02, "sim {sim} s vs wall {wall} s");
        let rec = h.rec.0.lock().unwrap();
        // Publish instants every 5 ms of simulation time.
        let ts: Vec<f64> = rec.iter().map(|(s, _)| s.t).collect();
        for w in ts.windows(2).skip(1) {
            assert!((w[1] - w[0] - 0.005).abs() < 1e-9, "{w:?}");
        }
        assert!(rec.iter().skip(1).all(|(_, clock)| !clock));
    }

    #[test]
    fn fast_mode_runs_faster_than_real_time_with_clock() {
        let h = start(Pacing::Fast { factor: 0.0 }, LIMITS, false);
        let w0 = monotonic_ns();
        std::thread::sleep(std::time::Duration::from_millis(200));
        let sim = h.stats.sim_time();
        let wall = (monotonic_ns() - w0) as f64 * 1e-9;
        h.tx.send(Control::Shutdown).unwrap();
        h.handle.join().unwrap();
        assert!(sim > 5.0 * wall, "sim {sim} s in wall {wall} s");
        assert!(h.rec.0.lock().unwrap().iter().all(|(_, clock)| *clock));

        let h = start(Pacing::Fast { factor: 4.0 }, LIMITS, false);
        let w0 = monotonic_ns();
        std::thread::sleep(std::time::Duration::from_millis(300));
        let sim = h.stats.sim_time();
        let wall = (monotonic_ns() - w0) as f64 * 1e-9;
        h.tx.send(Control::Shutdown).unwrap();
        h.handle.join().unwrap();
        assert!((sim / wall - 4.0).abs() < 0.4, "factor {}", sim / wall);
    }

    #[test]
    fn a_prepared_model_is_swapped_in_on_the_loop() {
        let h = start(Pacing::Realtime, LIMITS, true);
        wait_paused(&h);
        let cfg = Config::default();
        let model = TwoMass::prepare(&cfg).unwrap();
        h.tx.send(Control::Swap(Box::new(model * 2.0))).unwrap();
        step(&h, 1).unwrap();
        assert_eq!(h.stats.model_swaps.load(Ordering::Relaxed), 1);
        h.tx.send(Control::Shutdown).unwrap();
        h.handle.join().unwrap();
    }

    #[test]
    fn divergence_returns_to_rest_records_the_time_and_publishes_nothing_non_finite() {
        let h = start(Pacing::Realtime, LIMITS, true);
        wait_paused(&h);
        h.tx.send(Control::Command {
            drive: Drive::Torque(1.0),
            hold: Hold::UntilNext,
        })
        .unwrap();
        let t_before = step(&h, 100).unwrap();
        // Above 1e6 N·m the test plant reports Diverged (see TwoMass::step).
        h.tx.send(Control::Command {
            drive: Drive::Torque(2e6),
            hold: Hold::UntilNext,
        })
        .unwrap();
        step(&h, 3).unwrap();
        assert_eq!(h.stats.model_errors.load(Ordering::Relaxed), 1);
        assert_eq!(h.stats.divergences.load(Ordering::Relaxed), 1);
        let err = h.stats.last_error.lock().unwrap().clone().unwrap();
        assert!(err.contains("non-finite") && err.contains("rest"), "{err}");
        // The error's time is the step that diverged: right after the 100 good steps.
        let t_err = h.stats.last_error_time().unwrap();
        assert!((t_err - t_before).abs() < 1e-9, "{t_err} vs {t_before}");
        // Back at rest, zero torque, and the loop goes on stepping from there.
        assert_eq!(h.stats.applied_torque(), 0.0);
        let rec = h.rec.0.lock().unwrap();
        let last = &rec.last().unwrap().0;
        assert_eq!((last.motor_angle, last.motor_rate), (0.0, 0.0));
        assert!(rec.iter().all(|(s, _)| sample_is_finite(s)));
        drop(rec);
        h.tx.send(Control::Shutdown).unwrap();
        h.handle.join().unwrap();
    }

    /// A plant whose outputs turn NaN from `poison_at` seconds of simulation time on (until
    /// reset), while its steps keep succeeding: the case the step check cannot see.
    #[derive(Debug)]
    struct PoisonedOutputs {
        inner: TwoMass,
        poison_at: f64,
        poisoned: bool,
    }

    impl Plant for PoisonedOutputs {
        type Model = f64;
        fn step(&mut self, drive: Drive) -> Result<(), ModelError> {
            self.inner.step(drive)?;
            if self.inner.t >= self.poison_at - 1e-12 {
                self.poisoned = true;
            }
            Ok(())
        }
        fn time(&self) -> f64 {
            self.inner.time()
        }
        fn sample(&self, out: &mut Sample) {
            // The inner plant leaves these untouched: write them every time.
            self.inner.sample(out);
            out.tip_deflection = 0.0;
            out.modal.clear();
            if self.poisoned {
                out.tip_deflection = f64::NAN;
                out.modal = vec![f64::INFINITY];
            }
        }
        fn reset(&mut self) {
            self.inner.reset();
            self.poisoned = false;
            self.poison_at = f64::INFINITY;
        }
        fn swap_model(&mut self, m: f64) -> Result<(), ModelError> {
            self.inner.swap_model(m)
        }
        fn set_damping(&mut self, d: Damping) -> Result<(), ModelError> {
            self.inner.set_damping(d)
        }
        fn set_servo(&mut self, g: ServoGains) -> Result<(), ModelError> {
            self.inner.set_servo(g)
        }
        fn prepare(cfg: &Config) -> Result<f64, ModelError> {
            TwoMass::prepare(cfg)
        }
    }

    #[test]
    fn non_finite_outputs_are_withheld_and_the_twin_returns_to_rest() {
        let (tx, rx) = sync_channel(64);
        let rec = Recorder::default();
        let stats = Arc::new(Stats::default());
        let plant = PoisonedOutputs {
            inner: TwoMass::new(1e-3),
            poison_at: 0.05,
            poisoned: false,
        };
        // Fast pacing (factor 0): runs through 0.05 s at once.
        let lp = RtLoop::new(
            plant,
            rec.clone(),
            rx,
            stats.clone(),
            timing(Pacing::Fast { factor: 0.0 }),
            LIMITS,
        );
        tx.send(Control::Command {
            drive: Drive::Torque(0.5),
            hold: Hold::UntilNext,
        })
        .unwrap();
        let handle = std::thread::spawn(move || lp.run());
        std::thread::sleep(std::time::Duration::from_millis(100));
        tx.send(Control::Shutdown).unwrap();
        handle.join().unwrap();
        assert_eq!(stats.withheld_samples.load(Ordering::Relaxed), 1);
        assert_eq!(stats.divergences.load(Ordering::Relaxed), 1);
        let t_err = stats.last_error_time().unwrap();
        assert!((t_err - 0.05).abs() < 1e-9, "error at t = {t_err}");
        let err = stats.last_error.lock().unwrap().clone().unwrap();
        assert!(err.contains("withheld"), "{err}");
        let rec = rec.0.lock().unwrap();
        assert!(rec.len() > 20, "the loop went on publishing: {}", rec.len());
        assert!(rec.iter().all(|(s, _)| sample_is_finite(s)));
        // The first sample after the fault is the rest state at the fault's time.
        let after = rec
            .iter()
            .find(|(s, _)| s.t >= t_err - 1e-12)
            .expect("a sample after the fault");
        assert_eq!((after.0.motor_angle, after.0.applied_torque), (0.0, 0.0));
    }
}
