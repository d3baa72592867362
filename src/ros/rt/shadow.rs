//! Shadow mode (`twin.mode: shadow`): the plant the loop advances is the state estimator, fed
//! by the real arm's measurements and the commanded torque, instead of the twin's own physics.
//!
//! # Time
//! The estimate lives in the measurements' time base: the filter starts, at rest with its
//! initial uncertainty, at the stamp of the first measurement, and steps on the physics grid
//! from there, to each measurement's stamp as it comes. A stamp is a driver's, integer
//! nanoseconds of its clock (the ROS clock: ≈ 1.8e9 s since 1970); the filter runs on the
//! seconds since the first stamp ([`TimeBase`]: the difference taken in integers), so
//! every comparison of stamps below (late, stale, a clock jump, the arm's present time, the
//! publish instants) is the same at any epoch. The estimate is published as soon
//! as the measurement it rests on has arrived (it never predicts past a stamp it has not
//! seen, so no reading has to re-run the history for being a little late). Only when none has come for
//! `shadow.measurement_timeout_s` does the filter predict on by itself, to where the arm's
//! clock is now (below), so the estimate goes on through a gap. Each tick takes at most [`STEP_BUDGET`] prediction steps: a burst of
//! measurements after a stall is worked off over the next ticks, and the loop does not
//! overrun. A measurement is used at its stamp taken to the nearest physics step (±h/2:
//! ±0.5 ms at 1 kHz), so every prediction is a whole step and nothing allocates; one that
//! arrives after the filter passed its stamp (another topic's, a reordered one) is used there
//! by the filter's re-run of its history (`estimator.history_s`, see [`Estimator`]); an older
//! one is refused as out of order. A stamp more than [`MAX_LEAD_S`] behind or ahead of the
//! filter is a jump of the arm's clock (a restarted driver or simulation): refused and
//! counted, and after [`JUMP_RESTART`] of them on end the filter starts again at the new time
//! base.
//!
//! # Torque
//! A command takes effect at the arm's clock's present time, on the grid: the controller
//! sends the same torque to the arm, which applies it on arrival. The arm's clock is the
//! stamp of the least-delayed reading plus the wall time since it arrived
//! (`Shadow::arm_time_now`): a relay that stalls delays the readings, not the clock. A
//! speed set-point runs the twin's speed servo on the estimated motor speed.
//!
//! # What the node does with it
//! The outputs of the estimate (with their standard deviations, [`Estimate`]) are published
//! as `joint_states`, `tip_deflection`, `tip_position` and `estimate`, stamped in the
//! measurements' time base to the nanosecond ([`Estimate::stamp_ns`]), once the filter has
//! started, at the multiples of the publish period from the first stamp (the instants of the
//! arm's own samples at that rate; the loop offers every step, [`Plant::observe`] picks); the
//! filter's health ([`ShadowStats`]) goes to `/diagnostics`, which is woken at once when the
//! arm's agreement with the model changes.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicI64, AtomicU8, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender};

use tokio::sync::Notify;

use super::os::monotonic_ns;
use super::protocol::Plant;
use crate::config::Config;
use crate::model::estimator::{Agreement, Counts, Estimator, Measurement, NisMonitor, TimeBase};
use crate::model::{Command, Damping, ModelError, Outputs, Readings, ServoGains, SpeedServo, Twin};

/// How far a stamp may be from the filter's time, behind or ahead, before it counts as a jump
/// of the arm's clock, s (a whole second of measurements held up or lost in transit is not a
/// delay but a new time base).
pub const MAX_LEAD_S: f64 = 1.0;

/// How fast the wall-to-arm clock mapping ages, s per s: the least-delayed reading keeps the
/// mapping for as long as no later reading gives a later arm time, less 1 ms a second (see
/// the module docs, "Torque").
pub const CLOCK_DRIFT: f64 = 1e-3;

/// Jumped stamps on end after which the filter restarts at the new time base.
pub const JUMP_RESTART: u32 = 20;

/// Prediction steps the filter may take per tick of the loop (≈ 0.2 ms at 4 modes): three
/// times real time to catch up after a stall, never near a tick long.
pub const STEP_BUDGET: f64 = 3.0;

/// Most measurements waiting for the loop (a second of three 1 kHz streams); a full inbox
/// drops the newest, counted.
pub const INBOX_CAPACITY: usize = 3000;

/// A measurement as the subscriptions hand it to the loop: its stamp exact, and its readings
/// (whose own `stamp` the shadow sets, on the filter's time base).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stamped {
    /// The header's stamp, ns of the arm's clock (`sec·10⁹ + nanosec`).
    pub stamp_ns: i64,
    /// The readings.
    pub readings: Measurement,
}

/// Where the measurement subscriptions hand the arm's readings to the loop.
pub type Inbox = SyncSender<Stamped>;

/// The filter's health, shared with `/diagnostics` and the measurement subscriptions.
#[derive(Debug, Default)]
pub struct ShadowStats {
    /// Whether the filter has started (a first measurement arrived).
    pub started: AtomicBool,
    /// Messages received on `measured/joint_states` and `measured/sensors`.
    pub received: AtomicU64,
    /// Messages that carried none of the sensors used (no `names.motor_joint` /
    /// `names.hub_joint`, positions shorter than the names).
    pub unusable: AtomicU64,
    /// Measurements dropped because the loop's inbox was full.
    pub dropped: AtomicU64,
    /// Measurements used.
    pub used: AtomicU64,
    /// Of those, used after the filter had passed their stamp.
    pub late: AtomicU64,
    /// Refused: a stamp or reading not finite.
    pub refused_non_finite: AtomicU64,
    /// Refused: a repeat of a reading at the same stamp, or stamped before the history kept
    /// (out of order by more than `estimator.history_s`).
    pub refused_stale: AtomicU64,
    /// Refused: the update was numerically impossible.
    pub refused_numerical: AtomicU64,
    /// Refused: a jump of the arm's clock.
    pub refused_jump: AtomicU64,
    /// Times the filter started again (a clock jump, a reset).
    pub restarts: AtomicU64,
    /// Wall time of the newest measurement taken by the loop \[ns, monotonic\].
    pub last_measurement_ns: AtomicI64,
    /// The last update's NIS, as `f64` bits.
    pub last_nis_bits: AtomicU64,
    /// NIS summed over `shadow.nis_window_s`, as `f64` bits.
    pub window_nis_bits: AtomicU64,
    /// Its 99.9 % bound, as `f64` bits.
    pub window_bound_bits: AtomicU64,
    /// Its degrees of freedom.
    pub window_dof: AtomicU64,
    /// The evidence against the model (the mismatch test's CUSUM) \[nats\], as `f64` bits.
    pub evidence_bits: AtomicU64,
    /// [`Agreement::code`] of the arm with the model.
    pub agreement: AtomicU8,
    /// Time on the arm's clock the evidence of the present suspicion or mismatch began to
    /// gather \[s\], as `f64` bits.
    pub agreement_since_bits: AtomicU64,
    /// Times the agreement turned to mismatch.
    pub mismatches: AtomicU64,
    /// The tip deflection's standard deviation \[m\], as `f64` bits.
    pub tip_deflection_std_bits: AtomicU64,
    /// Woken when the agreement changes, so `/diagnostics` reports it at once.
    pub changed: Notify,
}

fn load_f64(a: &AtomicU64) -> f64 {
    f64::from_bits(a.load(Ordering::Relaxed))
}

fn store_f64(a: &AtomicU64, v: f64) {
    a.store(v.to_bits(), Ordering::Relaxed);
}

impl ShadowStats {
    /// The last update's NIS.
    pub fn last_nis(&self) -> f64 {
        load_f64(&self.last_nis_bits)
    }

    /// The windowed NIS, its bound and its degrees of freedom.
    pub fn window(&self) -> (f64, f64, u64) {
        (
            load_f64(&self.window_nis_bits),
            load_f64(&self.window_bound_bits),
            self.window_dof.load(Ordering::Relaxed),
        )
    }

    /// The evidence against the model, nats.
    pub fn evidence(&self) -> f64 {
        load_f64(&self.evidence_bits)
    }

    /// The agreement code and the filter time its evidence began to gather.
    pub fn agreement(&self) -> (u8, f64) {
        (
            self.agreement.load(Ordering::Relaxed),
            load_f64(&self.agreement_since_bits),
        )
    }

    /// Every refusal.
    pub fn refused(&self) -> u64 {
        [
            &self.refused_non_finite,
            &self.refused_stale,
            &self.refused_numerical,
            &self.refused_jump,
        ]
        .iter()
        .map(|a| a.load(Ordering::Relaxed))
        .sum()
    }

    /// Seconds of wall time since the newest measurement, `None` before the first.
    pub fn silence_s(&self, now_ns: i64) -> Option<f64> {
        self.started
            .load(Ordering::Relaxed)
            .then(|| (now_ns - self.last_measurement_ns.load(Ordering::Relaxed)) as f64 * 1e-9)
    }

    fn publish_counts(&self, c: Counts) {
        let set = |a: &AtomicU64, v: usize| a.store(v as u64, Ordering::Relaxed);
        set(&self.used, c.used);
        set(&self.late, c.late);
        set(&self.refused_non_finite, c.non_finite);
        set(&self.refused_stale, c.stale + c.beyond_horizon + c.empty);
        set(&self.refused_numerical, c.numerical);
    }
}

/// What the node publishes beside the outputs in shadow mode: their standard deviations and
/// the filter's health at the same instant.
#[derive(Debug, Clone)]
pub struct Estimate {
    /// The estimate's stamp, ns of the arm's clock (exact: the outputs' `time` is an `f64`).
    pub stamp_ns: i64,
    /// The standard deviation of each output (`time` and `torque` are the estimate's).
    pub std: Outputs,
    /// The last update's NIS.
    pub nis: f64,
    /// Its readings.
    pub nis_degrees_of_freedom: u32,
    /// NIS summed over `shadow.nis_window_s`.
    pub window_nis: f64,
    /// Its 99.9 % χ² bound.
    pub window_nis_bound: f64,
    /// [`Agreement::code`].
    pub agreement: u8,
}

/// The wall clock the shadow maps the arm's clock on: the monotonic clock, or in tests one
/// they set.
#[derive(Debug, Clone, Default)]
enum WallClock {
    #[default]
    Monotonic,
    #[cfg(test)]
    Manual(Arc<AtomicI64>),
}

impl WallClock {
    fn now_ns(&self) -> i64 {
        match self {
            WallClock::Monotonic => monotonic_ns(),
            #[cfg(test)]
            WallClock::Manual(t) => t.load(Ordering::Relaxed),
        }
    }
}

/// The estimator as the loop's plant (see the module docs).
#[derive(Debug)]
pub struct Shadow {
    clock: WallClock,
    ekf: Estimator,
    servo: SpeedServo,
    inbox: Receiver<Stamped>,
    monitor: NisMonitor,
    stats: Arc<ShadowStats>,
    started: bool,
    /// The arm's clock as the filter's seconds: since the stamp it started at.
    base: TimeBase,
    /// The newest stamp used and the wall time it arrived \[s, ns\].
    newest: Option<(f64, i64)>,
    /// The stamp and arrival \[s, ns\] that map the wall clock on the arm's: the reading
    /// with the least transport delay seen, aged by [`CLOCK_DRIFT`] (see `arm_time_now`).
    anchor: Option<(f64, i64)>,
    /// Jumped stamps on end.
    jumps: u32,
    /// Measurements taken from the inbox, waiting for the step budget, with the wall time
    /// \[ns\] they were taken at.
    pending: VecDeque<(Stamped, i64)>,
    /// `shadow.measurement_timeout_s`, in ns.
    timeout_ns: i64,
    /// Time of the last torque given to the filter \[s\].
    last_input: f64,
    /// The torque given to the filter last.
    torque: f64,
    /// The publish rate \[Hz\] of the arm's clock (`sim.publish_rate_hz`).
    publish_rate_hz: f64,
    /// Publish period index (`⌊t · rate⌋`) of the outputs last read.
    observed: f64,
    outputs: Outputs,
    estimate: Estimate,
}

impl Shadow {
    /// The estimator for `cfg` (`estimator.*`, `sensors.*` as the measurement noise), fed
    /// through the receiving end of its inbox, reporting into `stats`.
    ///
    /// # Errors
    /// The model's or the estimator's refusal of the configuration.
    pub fn new(
        cfg: &Config,
        inbox: Receiver<Stamped>,
        stats: Arc<ShadowStats>,
    ) -> Result<Self, ModelError> {
        let ekf = Self::prepare_filter(cfg)?;
        let modes = ekf.model().flexible_coordinates();
        Ok(Self {
            clock: WallClock::default(),
            ekf,
            servo: SpeedServo::new(cfg.servo)?,
            inbox,
            monitor: NisMonitor::new(cfg.mismatch_test()),
            stats,
            started: false,
            base: TimeBase::default(),
            newest: None,
            anchor: None,
            jumps: 0,
            pending: VecDeque::with_capacity(INBOX_CAPACITY),
            timeout_ns: (cfg.shadow.measurement_timeout_s * 1e9) as i64,
            last_input: f64::NEG_INFINITY,
            torque: 0.0,
            publish_rate_hz: cfg.sim.publish_rate_hz,
            observed: f64::NEG_INFINITY,
            outputs: Outputs::zeros(modes),
            estimate: Estimate {
                stamp_ns: 0,
                std: Outputs::zeros(modes),
                nis: 0.0,
                nis_degrees_of_freedom: 0,
                window_nis: 0.0,
                window_nis_bound: f64::INFINITY,
                agreement: 0,
            },
        })
    }

    /// A filter for `cfg`, not started (built off the loop: it solves the FEM basis).
    fn prepare_filter(cfg: &Config) -> Result<Estimator, ModelError> {
        let model = Twin::prepare(&cfg.arm, cfg.model.modes, cfg.model.elements)?;
        Estimator::new(
            model,
            &cfg.damping,
            1.0 / cfg.sim.physics_rate_hz,
            &cfg.estimator_settings(),
            0.0,
        )
    }

    /// The stamp taken to the nearest step of the filter's grid.
    fn on_grid(&self, stamp: f64) -> f64 {
        self.ekf.grid_time(self.ekf.grid_index(stamp).round())
    }

    /// Starts (again) with the time base at the stamp `stamp_ns`.
    fn start_on(&mut self, stamp_ns: i64) {
        self.base = TimeBase::at(stamp_ns);
        self.start_at(0.0);
    }

    /// Starts (again) at `stamp`, s of the time base.
    fn start_at(&mut self, stamp: f64) {
        if self.ekf.restart(stamp).is_ok() {
            if self.started {
                self.stats.restarts.fetch_add(1, Ordering::Relaxed);
            }
            self.started = true;
            self.stats.started.store(true, Ordering::Relaxed);
            self.newest = None;
            self.anchor = None;
            self.jumps = 0;
            self.observed = f64::NEG_INFINITY;
            self.monitor.clear();
            self.servo.reset();
            self.last_input = stamp;
            let _ = self.ekf.input(stamp, self.torque);
            self.report_agreement();
        }
    }

    /// The measurement with its stamp on the time base's grid, or `None` for a jump of the
    /// arm's clock (refused and counted; the filter restarts after [`JUMP_RESTART`] on end).
    /// Starts the filter on the first finite one.
    fn admit(&mut self, s: Stamped) -> Option<Measurement> {
        let mut m = s.readings;
        m.stamp = self.base.seconds(s.stamp_ns);
        if !m.is_finite() {
            // The filter refuses it and counts it.
            return Some(m);
        }
        if !self.started {
            self.start_on(s.stamp_ns);
            m.stamp = 0.0;
        }
        m.stamp = self.on_grid(m.stamp);
        let t = self.ekf.time();
        // Older than the history but within a second: a reading held up in transit, which the
        // filter refuses as out of order; a second or more either way: another time base.
        if (m.stamp - t).abs() > MAX_LEAD_S {
            self.jumps += 1;
            if self.jumps < JUMP_RESTART {
                self.stats.refused_jump.fetch_add(1, Ordering::Relaxed);
                return None;
            }
            self.start_on(s.stamp_ns);
            m.stamp = 0.0;
        } else {
            self.jumps = 0;
        }
        Some(m)
    }

    /// Uses one admitted measurement taken from the inbox at wall time `now_ns`.
    fn take(&mut self, m: Measurement, now_ns: i64) {
        if let Ok(innovation) = self.ekf.measure(&m) {
            let before = self.monitor.agreement().code();
            self.monitor
                .push(innovation.stamp, innovation.nis, innovation.len);
            store_f64(&self.stats.last_nis_bits, innovation.nis);
            self.estimate.nis = innovation.nis;
            self.estimate.nis_degrees_of_freedom = innovation.len as u32;
            if self.newest.is_none_or(|(s, _)| m.stamp > s) {
                self.newest = Some((m.stamp, now_ns));
            }
            if self.anchor_time(now_ns).is_none_or(|t| m.stamp > t) {
                self.anchor = Some((m.stamp, now_ns));
            }
            self.stats
                .last_measurement_ns
                .store(now_ns, Ordering::Relaxed);
            if self.monitor.agreement().code() != before {
                self.report_agreement();
            }
        }
        self.stats.publish_counts(self.ekf.counts());
    }

    /// Shares the monitor's verdict and wakes `/diagnostics`.
    fn report_agreement(&mut self) {
        let a = self.monitor.agreement();
        let since = match a {
            Agreement::Consistent => f64::NAN,
            Agreement::Suspect { since } | Agreement::Mismatch { since } => since,
        };
        self.stats.agreement.store(a.code(), Ordering::Relaxed);
        store_f64(
            &self.stats.agreement_since_bits,
            self.base.clock_seconds(since),
        );
        self.stats
            .mismatches
            .store(self.monitor.mismatches(), Ordering::Relaxed);
        self.stats.changed.notify_one();
    }

    /// The arm's clock at wall time `now_ns` by the anchor: its stamp plus the wall time
    /// since it arrived, less [`CLOCK_DRIFT`] of that.
    fn anchor_time(&self, now_ns: i64) -> Option<f64> {
        let (stamp, at) = self.anchor?;
        Some(stamp + (1.0 - CLOCK_DRIFT) * (now_ns - at) as f64 * 1e-9)
    }

    /// Where the arm's clock is now, on the grid (rounded down). A reading's stamp plus the
    /// wall time since it arrived is the arm's clock less that reading's transport delay;
    /// the anchor is the reading that gives the latest such time, the least delayed, so a
    /// relay's stall or jitter does not hold the clock back (which would apply commands
    /// early by the delay). Aged by [`CLOCK_DRIFT`], the anchor gives way to a newer
    /// reading within seconds when the delay grows for good or the clocks drift apart.
    fn arm_time_now(&self, now_ns: i64) -> Option<f64> {
        let t = self.anchor_time(now_ns)?;
        Some(self.ekf.grid_time((self.ekf.grid_index(t) + 1e-6).floor()))
    }
}

/// The estimator as the loop sees it.
impl Plant for Shadow {
    type Model = Estimator;

    fn step(&mut self, command: Command) -> Result<(), ModelError> {
        let now = self.clock.now_ns();
        while let Ok(m) = self.inbox.try_recv() {
            if self.pending.len() == INBOX_CAPACITY {
                self.pending.pop_front();
                self.stats.dropped.fetch_add(1, Ordering::Relaxed);
            }
            self.pending.push_back((m, now));
        }
        let h = self.ekf.step_size();
        if self.started {
            let torque = match command {
                Command::Torque(t) => t,
                Command::Speed(w) => {
                    let speed = self.ekf.state()[self.ekf.state().len() / 2];
                    self.servo.torque(w, speed, h)
                }
            };
            if torque != self.torque {
                self.torque = torque;
                // The arm applies it now on its clock; on the grid, never before the filter's
                // time or the previous torque's (nothing for the filter to refuse: commands
                // are finite before they reach the loop).
                let arm_now = self.arm_time_now(now).unwrap_or(f64::NEG_INFINITY);
                let t = self
                    .on_grid(arm_now)
                    .max(self.ekf.time())
                    .max(self.last_input);
                if self.ekf.input(t, torque).is_ok() {
                    self.last_input = t;
                }
            }
        } else {
            self.torque = match command {
                Command::Torque(t) => t,
                Command::Speed(_) => 0.0,
            };
        }
        // The measurements in their order, within the tick's budget of prediction steps: a
        // burst after a stall is worked off over the next ticks instead of overrunning this
        // one.
        let mut budget = STEP_BUDGET;
        while budget > 0.0
            && let Some(&(m, at)) = self.pending.front()
        {
            let Some(m) = self.admit(m) else {
                self.pending.pop_front();
                continue;
            };
            let ahead = ((m.stamp - self.ekf.time()) / h).round();
            if ahead > budget {
                let t = self.ekf.time() + budget * h;
                self.ekf.advance_to(t)?;
                budget = 0.0;
                break;
            }
            // A late one costs its re-run of the history.
            budget -= ahead.abs().max(1.0);
            self.pending.pop_front();
            self.take(m, at);
        }
        // No measurement for longer than the timeout: the estimate goes on as a prediction,
        // on the arm's clock.
        if budget > 0.0
            && self.pending.is_empty()
            && let Some((_, at)) = self.newest
            && now - at > self.timeout_ns
            && let Some(t) = self.arm_time_now(now)
        {
            self.ekf.advance_to(t.min(self.ekf.time() + budget * h))?;
        }
        Ok(())
    }

    fn time(&self) -> f64 {
        self.base.clock_seconds(self.ekf.time())
    }

    fn outputs(&self) -> &Outputs {
        &self.outputs
    }

    fn observe(&mut self) -> bool {
        // Publish instants on the arm's clock: the multiples of the publish period from the
        // first stamp, so the estimates carry the stamps the arm's own samples of the same
        // rate carry.
        let t = self.ekf.time();
        let period = (t * self.publish_rate_hz + 1e-6).floor();
        if !self.started || period <= self.observed {
            return false;
        }
        self.observed = period;
        let (estimate, std) = self.ekf.outputs();
        self.outputs.copy_from(estimate);
        self.estimate.std.copy_from(std);
        let clock = self.base.clock_seconds(t);
        self.outputs.time = clock;
        self.estimate.std.time = clock;
        self.estimate.stamp_ns = self.base.stamp_ns(t);
        self.estimate.window_nis = self.monitor.window_nis();
        self.estimate.window_nis_bound = self.monitor.bound();
        self.estimate.agreement = self.monitor.agreement().code();
        let s = &self.stats;
        store_f64(&s.window_nis_bits, self.estimate.window_nis);
        store_f64(&s.window_bound_bits, self.estimate.window_nis_bound);
        store_f64(&s.evidence_bits, self.monitor.evidence());
        s.window_dof.store(
            self.monitor.window_degrees_of_freedom() as u64,
            Ordering::Relaxed,
        );
        store_f64(&s.tip_deflection_std_bits, self.estimate.std.tip_deflection);
        true
    }

    fn estimate(&self) -> Option<&Estimate> {
        Some(&self.estimate)
    }

    fn readings(&mut self) -> Result<Readings, ModelError> {
        // The arm's own sensors are on measured/sensors; shadow mode publishes no readings.
        Ok(Readings::default())
    }

    fn reset(&mut self) {
        // Forget the estimate: the filter starts again from rest with its initial
        // uncertainty at its present time, and converges again on the next measurements.
        if self.started {
            let t = self.ekf.time();
            self.start_at(t);
            let now = self.clock.now_ns();
            self.newest = Some((t, now));
            self.anchor = Some((t, now));
        }
    }

    fn swap_model(&mut self, mut model: Estimator) -> Result<(), ModelError> {
        model.take_over(&self.ekf)?;
        self.ekf = model;
        // The evidence was against the old model: the new one starts with none.
        self.monitor.clear();
        self.report_agreement();
        Ok(())
    }

    fn set_damping(&mut self, _damping: Damping) -> Result<(), ModelError> {
        // Shadow mode rebuilds the filter for a damping change (see params::dispatch).
        Err(ModelError::InvalidParameter {
            name: "damping",
            range: "changed through a rebuilt filter in shadow mode",
            value: f64::NAN,
        })
    }

    fn set_servo(&mut self, servo: ServoGains) -> Result<(), ModelError> {
        self.servo.set_gains(servo)
    }

    fn prepare(cfg: &Config) -> Result<Estimator, ModelError> {
        Self::prepare_filter(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::estimator::Channel;
    use crate::model::{SensorSuite, Twin};
    use std::sync::mpsc::sync_channel;

    /// One publish instant: time since the first stamp, the arm's true tip deflection, the
    /// estimate, its standard deviation and the agreement.
    type Row = (f64, f64, f64, f64, u8);

    /// A driver's clock at the present epoch: 2026-12-24T00:00:00Z (`date -u +%s`) and an odd
    /// fraction of a second, in ns since 1970.
    const PRESENT_NS: i64 = 1_798_070_400_123_456_789;
    /// 2100-01-01T00:00:00Z, in ns since 1970.
    const Y2100_NS: i64 = 4_102_444_800_000_000_000;

    /// `m` stamped `t` s after the driver's clock read `epoch_ns`, to the nanosecond.
    fn stamped(epoch_ns: i64, t: f64, m: Measurement) -> Stamped {
        Stamped {
            stamp_ns: epoch_ns + (t * 1e9).round() as i64,
            readings: m,
        }
    }

    /// Encoder readings of an arm at rest (the readings' own stamp is the shadow's to set).
    fn at_rest() -> Measurement {
        Measurement::new(0.0)
            .with(Channel::MotorAngle, 0.0)
            .with(Channel::HubAngle, 0.0)
    }

    thread_local! {
        /// The most prediction steps one tick of [`follow`] took, after its first 0.1 s.
        static MOST_STEPS: std::cell::Cell<f64> = const { std::cell::Cell::new(0.0) };
    }

    /// [`follow_from`] a driver's clock at the present epoch.
    fn follow(cfg: &Config, mass: f64, then: (f64, f64), seconds: f64) -> (Shadow, Vec<Row>) {
        follow_from(PRESENT_NS, cfg, mass, then, seconds)
    }

    /// A twin with payload `mass` played as the real arm, its payload changed to `then.1` at
    /// `then.0` s, sampled at 200 Hz by its default (noisy, quantized) encoders under a
    /// 1 N·m, 1 Hz sine, stamped as a driver does from its clock at `epoch_ns`; each sample
    /// handed to a shadow of `cfg`, stepped in lock-step. Every estimate is checked to be
    /// stamped, to the nanosecond, at an instant of the arm's samples the arm has passed.
    fn follow_from(
        epoch_ns: i64,
        cfg: &Config,
        mass: f64,
        then: (f64, f64),
        seconds: f64,
    ) -> (Shadow, Vec<Row>) {
        let mut arm_cfg = Config::default();
        arm_cfg.arm.payload_mass = mass;
        let mut arm = Twin::new(&arm_cfg.twin_settings()).unwrap();
        let mut sensors = SensorSuite::new(arm_cfg.sensor_specs(), 3).unwrap();
        let (tx, rx) = sync_channel(INBOX_CAPACITY);
        let mut shadow = Shadow::new(cfg, rx, Arc::new(ShadowStats::default())).unwrap();
        let wall = Arc::new(AtomicI64::new(0));
        shadow.clock = WallClock::Manual(wall.clone());
        let mut rows = Vec::new();
        // The arm's true tip deflection at each step.
        let mut truth = Vec::new();
        let steps = (seconds * 1000.0) as usize;
        for k in 0..steps {
            let t = k as f64 * 1e-3;
            // Each sample arrives 0.3 ms after it was taken, the loop ticks on the step.
            wall.store(k as i64 * 1_000_000 + 300_000, Ordering::Relaxed);
            if k == (then.0 * 1000.0) as usize {
                arm_cfg.arm.payload_mass = then.1;
                let model = Twin::prepare(&arm_cfg.arm, 4, 40).unwrap();
                arm.swap_model(model).unwrap();
            }
            let tau = (std::f64::consts::TAU * t).sin();
            if k % 5 == 0 {
                let exact = arm.readings().unwrap();
                let r = sensors.observe(arm.time(), &exact);
                let m = Measurement::new(0.0)
                    .with(Channel::MotorAngle, r.motor_angle)
                    .with(Channel::HubAngle, r.hub_angle);
                tx.send(stamped(epoch_ns, arm.time(), m)).unwrap();
            }
            let before = shadow.ekf.time();
            shadow.step(Command::Torque(tau)).unwrap();
            if t >= 0.1 {
                MOST_STEPS.with(|m| m.set(m.get().max((shadow.ekf.time() - before) / 1e-3)));
            }
            truth.push(arm.outputs().tip_deflection);
            if shadow.observe() {
                let o = shadow.outputs();
                let e = shadow.estimate().unwrap();
                // The estimate of an instant of the arm's 200 Hz samples it has passed, at
                // most a few steps ago, stamped to the nanosecond on the driver's clock.
                let since = e.stamp_ns - epoch_ns;
                assert_eq!(since % 5_000_000, 0, "stamp {} ns", e.stamp_ns);
                let k = (since / 1_000_000) as usize;
                assert!(k < truth.len(), "{since} ns after the first stamp");
                assert!(
                    (o.time - (epoch_ns as f64 * 1e-9 + k as f64 * 1e-3)).abs() < 1e-6,
                    "{}",
                    o.time
                );
                rows.push((
                    k as f64 * 1e-3,
                    truth[k],
                    o.tip_deflection,
                    e.std.tip_deflection,
                    e.agreement,
                ));
            }
            arm.step(Command::Torque(tau)).unwrap();
        }
        (shadow, rows)
    }

    #[test]
    fn the_shadow_follows_an_arm_with_a_payload_it_was_not_told() {
        let started = std::time::Instant::now();
        let (shadow, rows) = follow(&Config::default(), 0.55, (f64::INFINITY, 0.0), 10.0);
        eprintln!("10 s of arm in {:?}", started.elapsed());
        let after: Vec<_> = rows.iter().filter(|r| r.0 >= 1.0).collect();
        let rms = |f: &dyn Fn(&Row) -> f64| {
            (after.iter().map(|r| f(r).powi(2)).sum::<f64>() / after.len() as f64).sqrt()
        };
        let err = rms(&|r| r.2 - r.1);
        let truth = rms(&|r| r.1);
        let inside = after
            .iter()
            .filter(|r| (r.2 - r.1).abs() <= 3.0 * r.3)
            .count() as f64
            / after.len() as f64;
        eprintln!("rms error {err:e} of {truth:e}; inside 3σ {inside}");
        assert!(err < 0.1 * truth, "{err} {truth}");
        assert!(inside >= 0.95, "{inside}");
        assert_eq!(shadow.monitor.mismatches(), 0);
        assert_eq!(shadow.ekf.counts().refused(), 0);
        // Never more than the budget in a tick (a reading 5 steps on is reached in two).
        let most = MOST_STEPS.with(std::cell::Cell::get);
        assert!(most <= STEP_BUDGET + 1e-6, "{most} steps in one tick");
    }

    #[test]
    fn the_same_readings_stamped_from_any_epoch_give_the_same_estimates() {
        // 1970, 1e6 s, the present and 2100 (an f64 of seconds since 1970 resolves 0.95 µs
        // there): the filter's time base is the seconds since the first stamp.
        let cfg = Config::default();
        let epochs = [0, 1_000_000_000_000_000, PRESENT_NS, Y2100_NS];
        let runs: Vec<Vec<Row>> = epochs
            .iter()
            .map(|&e| follow_from(e, &cfg, 0.55, (1.0, 0.8), 2.0).1)
            .collect();
        let reference = &runs[0];
        assert!(reference.len() > 350, "{} estimates", reference.len());
        let mut worst = 0.0f64;
        for (epoch, rows) in epochs.iter().zip(&runs) {
            assert_eq!(rows.len(), reference.len(), "epoch {epoch} ns");
            for (a, b) in rows.iter().zip(reference) {
                assert_eq!((a.0, a.1, a.4), (b.0, b.1, b.4), "epoch {epoch} ns");
                for (x, y) in [(a.2, b.2), (a.3, b.3)] {
                    worst = worst.max((x - y).abs() / y.abs().max(1e-6));
                    assert!(
                        (x - y).abs() <= 1e-9 * y.abs().max(1e-6),
                        "epoch {epoch} ns, at {} s: {x} against {y}",
                        a.0
                    );
                }
            }
        }
        eprintln!("estimates from four epochs: largest relative difference {worst:e}");
    }

    #[test]
    fn a_payload_change_is_a_mismatch_within_a_second_and_the_unknown_small_one_never_is() {
        let cfg = Config::default();
        // 60 s beside an arm whose payload is 10 % off what the shadow was told.
        let (shadow, rows) = follow(&cfg, 0.55, (f64::INFINITY, 0.0), 60.0);
        assert_eq!(shadow.monitor.mismatches(), 0);
        assert!(rows.iter().all(|r| r.4 != 2));
        // The payload doubled on the arm at four phases of the sine.
        for change in [5.0, 5.13, 5.27, 5.41] {
            let (_, rows) = follow(&cfg, 0.55, (change, 1.0), change + 2.0);
            let before = rows.iter().filter(|r| r.0 < change).all(|r| r.4 != 2);
            let first = rows.iter().find(|r| r.0 >= change && r.4 == 2);
            let delay = first.map_or(f64::INFINITY, |r| r.0 - change);
            eprintln!("payload doubled at {change} s: mismatch after {delay:.3} s");
            assert!(
                before && delay < 1.0,
                "change at {change} s: mismatch after {delay} s"
            );
        }
    }

    #[test]
    fn a_burst_after_a_stall_of_the_loop_is_worked_off_within_the_step_budget() {
        let cfg = Config::default();
        let mut arm = Twin::new(&cfg.twin_settings()).unwrap();
        let (tx, rx) = sync_channel(INBOX_CAPACITY);
        let mut shadow = Shadow::new(&cfg, rx, Arc::new(ShadowStats::default())).unwrap();
        let wall = Arc::new(AtomicI64::new(0));
        shadow.clock = WallClock::Manual(wall.clone());
        let mut sent = 0;
        let mut worst = 0.0f64;
        let mut caught_up_after = None;
        let mut most_evidence = 0.0f64;
        for k in 0..2000 {
            let t = k as f64 * 1e-3;
            wall.store(k as i64 * 1_000_000 + 300_000, Ordering::Relaxed);
            let tau = (std::f64::consts::TAU * t).sin();
            if k % 5 == 0 {
                let o = arm.outputs();
                let m = Measurement::new(0.0)
                    .with(Channel::MotorAngle, o.motor_angle)
                    .with(Channel::HubAngle, o.hub_angle);
                tx.send(stamped(PRESENT_NS, o.time, m)).unwrap();
                sent += 1;
            }
            // The loop stalls for 50 ms at 1 s: the measurements wait in the inbox.
            if !(1000..1050).contains(&k) {
                let before = shadow.ekf.time();
                shadow.step(Command::Torque(tau)).unwrap();
                worst = worst.max((shadow.ekf.time() - before) / 1e-3);
                most_evidence = most_evidence.max(shadow.monitor.evidence());
                if k >= 1050 && caught_up_after.is_none() && shadow.pending.is_empty() {
                    caught_up_after = Some(k - 1050);
                }
            }
            arm.step(Command::Torque(tau)).unwrap();
        }
        assert!(worst <= STEP_BUDGET + 1e-6, "{worst} steps in one tick");
        // 50 ms behind, gaining 2 ms on the arm's clock a tick: 25 ticks.
        let ticks = caught_up_after.expect("caught up");
        assert!((22..=28).contains(&ticks), "caught up after {ticks} ticks");
        assert_eq!(shadow.ekf.counts().used, sent, "every measurement used");
        eprintln!("the most evidence against the model: {most_evidence} nats");
        assert_eq!(shadow.monitor.mismatches(), 0);
    }

    #[test]
    fn readings_held_up_beyond_the_history_are_refused_and_only_a_lasting_jump_restarts() {
        let cfg = Config::default();
        let (tx, rx) = sync_channel(INBOX_CAPACITY);
        let stats = Arc::new(ShadowStats::default());
        let mut shadow = Shadow::new(&cfg, rx, stats.clone()).unwrap();
        let wall = Arc::new(AtomicI64::new(0));
        shadow.clock = WallClock::Manual(wall.clone());
        let at_rest = |t: f64| stamped(PRESENT_NS, t, at_rest());
        // 1 s at 200 Hz, then 50 readings from 0.3 s before (held up in transit), then 5 s
        // before (another time base, 19 of them: not yet a restart).
        for k in 0..200 {
            tx.send(at_rest(k as f64 * 0.005)).unwrap();
            wall.store(k * 5_000_000, Ordering::Relaxed);
            for _ in 0..5 {
                shadow.step(Command::Torque(0.0)).unwrap();
            }
        }
        for k in 0..50 {
            tx.send(at_rest(0.695 + k as f64 * 0.001)).unwrap();
        }
        // Within the history: a reading between two samples, 9 ms behind on the grid (used
        // late, there), and a repeat of the 0.99 s sample (stale).
        tx.send(at_rest(0.9856)).unwrap();
        tx.send(at_rest(0.99)).unwrap();
        for _ in 0..19 {
            tx.send(at_rest(-4.0)).unwrap();
        }
        for _ in 0..80 {
            shadow.step(Command::Torque(0.0)).unwrap();
        }
        let load = |a: &AtomicU64| a.load(Ordering::Relaxed);
        assert_eq!(load(&stats.refused_stale), 50 + 1);
        assert_eq!(load(&stats.refused_jump), 19);
        assert_eq!(load(&stats.restarts), 0);
        assert_eq!(load(&stats.used), 201);
        assert_eq!(load(&stats.late), 1);
        assert!(
            (shadow.ekf.time() - 0.995).abs() < 1e-9,
            "{}",
            shadow.ekf.time()
        );
        // Twenty on end are a new time base: the filter starts again at it.
        for _ in 0..20 {
            tx.send(at_rest(-4.0)).unwrap();
        }
        for _ in 0..20 {
            shadow.step(Command::Torque(0.0)).unwrap();
        }
        // The twentieth restarts the filter and is used there; the rest repeat its stamp.
        assert_eq!(load(&stats.restarts), 1);
        assert_eq!(load(&stats.refused_jump), 19);
        assert_eq!(load(&stats.refused_stale), 51 + 19);
        assert_eq!(load(&stats.used), 202);
        assert_eq!(shadow.base.origin_ns(), PRESENT_NS - 4_000_000_000);
        assert_eq!(shadow.ekf.time(), 0.0);
    }

    #[test]
    fn a_command_lands_on_the_arm_s_clock_when_the_readings_come_late() {
        // Readings arrive 0.3 ms after their stamps for 1 s, then 20 ms late (a relay fallen
        // behind). A torque commanded at 1.3 s of wall time is applied at the arm's 1.3 s
        // (within the aging of the least-delayed reading, 0.3 ms, and a step), not 20 ms
        // early as the newest reading's stamp plus its age would put it.
        let cfg = Config::default();
        let (tx, rx) = sync_channel(INBOX_CAPACITY);
        let mut shadow = Shadow::new(&cfg, rx, Arc::new(ShadowStats::default())).unwrap();
        let wall = Arc::new(AtomicI64::new(0));
        shadow.clock = WallClock::Manual(wall.clone());
        let mut queue = std::collections::VecDeque::new();
        for k in 0..1300_i64 {
            let stamp = k as f64 * 1e-3;
            if k % 5 == 0 {
                let delay_us = if k < 1000 { 300 } else { 20_000 };
                queue.push_back((k * 1000 + delay_us, stamped(PRESENT_NS, stamp, at_rest())));
            }
            let now_us = k * 1000 + 500;
            while queue.front().is_some_and(|(due, _)| *due <= now_us) {
                tx.send(queue.pop_front().unwrap().1).unwrap();
            }
            wall.store(now_us * 1000, Ordering::Relaxed);
            shadow.step(Command::Torque(0.0)).unwrap();
        }
        wall.store(1_300_500_000, Ordering::Relaxed);
        shadow.step(Command::Torque(0.3)).unwrap();
        assert!(
            (shadow.last_input - 1.3).abs() <= 1.5e-3,
            "applied at {}",
            shadow.last_input
        );
    }
}
