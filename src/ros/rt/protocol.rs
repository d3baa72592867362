//! What crosses between the real-time loop and the node: the [`Plant`] the loop advances, the
//! [`Sink`] its outputs and the sensors' readings go to, the [`Control`] requests it drains
//! once per tick, its [`Timing`] and [`CommandLimits`], and the [`Stats`] it shares with the
//! node.
//!
//! Commands reach the loop already validated ([`check_torque`](crate::ros::commands::check_torque),
//! [`check_speed`](crate::ros::commands::check_speed)): a NaN, ±inf or wrong-length command
//! never gets here, so it cannot touch the state.

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicI64, AtomicU64, Ordering};
use std::sync::mpsc::SyncSender;

use super::shadow::Estimate;
use crate::config::{ClockMode, Config};
use crate::model::{
    Command, Damping, ModelError, Outputs, Readings, ReducedModel, SensorSpec, SensorSuite,
    ServoGains, Twin,
};

/// The physics the loop advances: the twin, seen through what the node needs of it.
pub trait Plant: Send {
    /// A prepared replacement model (built off the loop thread, swapped in on it).
    type Model: Send + 'static;

    /// Advances one physics step under `command`.
    ///
    /// # Errors
    /// [`ModelError::Diverged`] when the state would turn non-finite; the plant then keeps its
    /// last finite state.
    fn step(&mut self, command: Command) -> Result<(), ModelError>;
    /// Simulation time \[s\].
    fn time(&self) -> f64;
    /// The outputs of the current state (MODEL.md §5, "Outputs"), read in place at each
    /// publish instant: the loop copies nothing on its way to the [`Sink`].
    fn outputs(&self) -> &Outputs;
    /// What the rig's sensors read, exactly, in the current state (MODEL.md §7), at each
    /// publish instant; the loop's [`SensorSuite`] turns it into what they report. No
    /// allocation.
    ///
    /// # Errors
    /// The model's refusal of a state that is not finite.
    fn readings(&mut self) -> Result<Readings, ModelError>;
    /// Brings [`Plant::outputs`] up to date for a publish instant; `false` when there is
    /// nothing new to publish (the twin always has; the shadow's estimator before its first
    /// measurement, or when it has not moved on since the last instant, has not).
    fn observe(&mut self) -> bool {
        true
    }
    /// The standard deviations and the health of the outputs, for a plant that estimates
    /// them (shadow mode); `None` for the twin, whose outputs are exact.
    fn estimate(&self) -> Option<&Estimate> {
        None
    }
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
    /// One publish instant: `outputs` at simulation time `outputs.time`, what the simulated
    /// sensors report then (`sensed`), and in shadow mode the estimate's standard deviations
    /// and health (`estimate`); `clock` asks for a `/clock` message too.
    fn publish(
        &mut self,
        outputs: &Outputs,
        sensed: &Readings,
        estimate: Option<&Estimate>,
        clock: bool,
    );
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

impl Pacing {
    /// From the configuration: `realtime` at a factor other than 1 paces at that factor (and
    /// so publishes `/clock`).
    pub fn of(cfg: &Config) -> Self {
        match cfg.sim.clock_mode {
            ClockMode::Realtime if cfg.sim.real_time_factor == 1.0 => Self::Realtime,
            _ => Self::Fast {
                factor: cfg.sim.real_time_factor,
            },
        }
    }

    /// Whether the loop runs as fast as it can (`fast` at factor 0): then nothing but the loop
    /// may run under `SCHED_FIFO`, since a real-time thread that never rests would starve the
    /// machine.
    pub fn unthrottled(self) -> bool {
        matches!(self, Self::Fast { factor } if factor == 0.0)
    }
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
    /// [`pin_thread`](super::os::pin_thread)).
    pub cpu: Option<usize>,
}

impl Timing {
    /// From the configuration's `sim.*`.
    pub fn of(cfg: &Config) -> Self {
        Self {
            physics_rate_hz: cfg.sim.physics_rate_hz,
            publish_rate_hz: cfg.sim.publish_rate_hz,
            pacing: Pacing::of(cfg),
            always_clock: cfg.sim.publish_clock,
            realtime_priority: true,
            cpu: usize::try_from(cfg.sim.cpu_affinity).ok(),
        }
    }
}

/// Command handling (from the `command.*` settings).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandLimits {
    /// Deadman timeout \[s\] of simulation time; 0 disables it.
    pub timeout_s: f64,
    /// Torque saturation [N·m], `> 0`.
    pub torque_limit: f64,
}

impl CommandLimits {
    /// From the configuration's `command.*`.
    pub fn of(cfg: &Config) -> Self {
        Self {
            timeout_s: cfg.command.timeout_s,
            torque_limit: cfg.command.torque_limit,
        }
    }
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
        /// What drives the motor: a torque, or a set-point of the speed servo.
        command: Command,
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
    /// New noise, bias or resolution of the simulated sensors (in
    /// [`Sensor::ALL`](crate::model::Sensor::ALL) order; their rates and delays stay).
    Sensors([SensorSpec; 4]),
    /// Ends the loop.
    Shutdown,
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
    /// Topic-hardware command messages refused for their joints or interfaces (unknown,
    /// repeated or state-only joint, no motor joint, position, arrays of neither form, both
    /// effort and velocity, or neither), or stamped before the last command taken.
    pub rejected_joint: AtomicU64,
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

    pub(crate) fn set_command(&self, command: Command) {
        match command {
            Command::Speed(s) => {
                self.speed_setpoint_bits
                    .store(s.to_bits(), Ordering::Relaxed);
                self.speed_mode.store(true, Ordering::Relaxed);
            }
            Command::Torque(_) => self.speed_mode.store(false, Ordering::Relaxed),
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

/// Whether every published number of `o` is finite (what may be published): the state, the
/// torques, the tip's deflection, slope and position, and the modal coordinates.
pub fn outputs_are_finite(o: &Outputs) -> bool {
    [
        o.time,
        o.motor_angle,
        o.motor_speed,
        o.hub_angle,
        o.hub_speed,
        o.torque,
        o.spring_torque,
        o.tip_deflection,
        o.tip_deflection_rate,
        o.tip_slope,
        o.tip_position[0],
        o.tip_position[1],
    ]
    .iter()
    .chain(&o.modal)
    .all(|v| v.is_finite())
}

/// Whether every reading of `r` is finite (what may be published).
pub fn readings_are_finite(r: &Readings) -> bool {
    [
        r.motor_angle,
        r.hub_angle,
        r.root_moment,
        r.tip_acceleration[0],
        r.tip_acceleration[1],
    ]
    .iter()
    .all(|v| v.is_finite())
}

/// The simulated sensors the loop reads at each publish instant (`sensors.*`), with room for
/// the delay history at the physics rate (the most publish instants there can be: lock-step
/// `step` calls publish after as little as one step), so that reading them never allocates.
///
/// # Errors
/// The model's refusal of a sensor's specification, naming it.
pub fn build_sensors(cfg: &Config) -> Result<SensorSuite, ModelError> {
    let mut suite = SensorSuite::new(cfg.sensor_specs(), cfg.sensors.seed)?;
    suite.reserve(cfg.sim.physics_rate_hz);
    Ok(suite)
}

/// Builds the twin the node runs for `cfg`, at rest at `t = 0`.
///
/// # Errors
/// The model's refusal of the configuration.
pub fn build_twin(cfg: &Config) -> Result<Twin, ModelError> {
    Twin::new(&cfg.twin_settings())
}

/// The twin as the loop sees it: every method is the model's own.
impl Plant for Twin {
    type Model = ReducedModel;

    fn step(&mut self, command: Command) -> Result<(), ModelError> {
        Twin::step(self, command)
    }

    fn time(&self) -> f64 {
        Twin::time(self)
    }

    fn outputs(&self) -> &Outputs {
        Twin::outputs(self)
    }

    fn readings(&mut self) -> Result<Readings, ModelError> {
        Twin::readings(self)
    }

    fn reset(&mut self) {
        Twin::reset(self);
    }

    fn swap_model(&mut self, model: ReducedModel) -> Result<(), ModelError> {
        Twin::swap_model(self, model)
    }

    fn set_damping(&mut self, damping: Damping) -> Result<(), ModelError> {
        Twin::set_damping(self, damping)
    }

    fn set_servo(&mut self, servo: ServoGains) -> Result<(), ModelError> {
        self.set_servo_gains(servo)
    }

    fn prepare(cfg: &Config) -> Result<ReducedModel, ModelError> {
        Twin::prepare(&cfg.arm, cfg.model.modes, cfg.model.elements)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pacing_follows_clock_mode_and_factor() {
        let mut cfg = Config::default();
        assert_eq!(Pacing::of(&cfg), Pacing::Realtime);
        cfg.sim.clock_mode = ClockMode::Fast;
        cfg.sim.real_time_factor = 0.0;
        assert_eq!(Pacing::of(&cfg), Pacing::Fast { factor: 0.0 });
        assert!(Pacing::of(&cfg).unthrottled());
        cfg.sim.clock_mode = ClockMode::Realtime;
        cfg.sim.real_time_factor = 2.0;
        assert_eq!(Pacing::of(&cfg), Pacing::Fast { factor: 2.0 });
        assert!(!Pacing::of(&cfg).unthrottled());
    }
}
