//! The real-time loop: one thread that advances the twin on absolute deadlines and hands each
//! publish instant's outputs, with what the simulated sensors report then, to a [`Sink`].
//!
//! The sensors ([`SensorSuite`]) are read at the publish instants: the plant's exact
//! [`Readings`] of that state, turned into what the sensors report (noise, bias,
//! quantization, their rate and delay on the publish instants). A sensor faster than the
//! publish rate reports at every instant; its noise is that of one sample.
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
//! The deadman (`command.timeout_s`) counts in simulation time, like every stamp the node
//! publishes: a paused twin holds its command, and a controller running on `/clock` sees the
//! timeout it configured.
//!
//! Numerical faults: a step whose state would turn non-finite
//! ([`ModelError::Diverged`](crate::model::ModelError::Diverged)), or a publish instant whose
//! outputs or sensor readings are not all finite ([`outputs_are_finite`],
//! [`readings_are_finite`]), is counted
//! (`Stats::divergences`, `Stats::withheld_samples`), recorded with its simulation time as the
//! last error (`/diagnostics` then reports ERROR), and the twin goes back to rest with zero
//! torque; non-finite outputs or readings are never handed to the [`Sink`].

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::sync::mpsc::{Receiver, RecvTimeoutError, TryRecvError};

use super::os::{
    FIFO_PRIORITY, monotonic_ns, pin_thread, request_fifo, request_normal, sleep_until,
    unpin_current_thread,
};
use super::protocol::{
    CommandLimits, Control, Hold, Pacing, Plant, Sink, Stats, Timing, outputs_are_finite,
    readings_are_finite,
};
use crate::model::{Command, Readings, SensorSuite};

/// The loop falls this far behind its deadlines before it stops catching up and re-anchors
/// (a stalled machine must not make the twin race through the backlog) [ns].
const MAX_LAG_NS: i64 = 100_000_000;

/// How often `/clock` is repeated while paused, for late joiners [ns].
const PAUSED_CLOCK_PERIOD_NS: i64 = 100_000_000;

/// The current command and its deadman / hold bookkeeping.
#[derive(Debug, Clone, Copy)]
struct Commanded {
    command: Command,
    /// Simulation time [s] after which the torque returns to zero, if any.
    expires_at: Option<f64>,
}

/// The loop itself; run it with [`RtLoop::run`] on a thread of its own.
#[derive(Debug)]
pub struct RtLoop<P: Plant, S: Sink> {
    plant: P,
    sink: S,
    sensors: SensorSuite,
    /// What the sensors reported at the last publish instant.
    sensed: Readings,
    rx: Receiver<Control<P::Model>>,
    stats: Arc<Stats>,
    timing: Timing,
    limits: CommandLimits,
    commanded: Commanded,
    paused: bool,
    /// Steps taken since the pacing anchor.
    anchor_steps: u64,
    /// Wall time of the pacing anchor [ns].
    anchor_ns: i64,
    /// Steps taken since start (the publish schedule counts these).
    total_steps: u64,
}

impl<P: Plant, S: Sink> RtLoop<P, S> {
    /// A loop over `plant`, publishing into `sink` with what `sensors` report, controlled
    /// through `rx`.
    pub fn new(
        plant: P,
        sink: S,
        sensors: SensorSuite,
        rx: Receiver<Control<P::Model>>,
        stats: Arc<Stats>,
        timing: Timing,
        limits: CommandLimits,
    ) -> Self {
        Self {
            plant,
            sink,
            sensors,
            sensed: Readings::default(),
            rx,
            stats,
            timing,
            limits,
            commanded: Commanded {
                command: Command::Torque(0.0),
                expires_at: None,
            },
            paused: false,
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
            Control::Command { command, hold } => {
                let now = self.plant.time();
                let expires_at = match (command, hold) {
                    (_, Hold::UntilTimeout) if self.limits.timeout_s > 0.0 => {
                        Some(now + self.limits.timeout_s)
                    }
                    (_, Hold::For(d)) => Some(now + d),
                    _ => None,
                };
                self.commanded = Commanded {
                    command,
                    expires_at,
                };
                self.stats.commands_received.fetch_add(1, Ordering::Relaxed);
                self.stats.deadman_active.store(false, Ordering::Relaxed);
                self.stats.set_command(command);
            }
            Control::Reset => {
                self.plant.reset();
                self.commanded = Commanded {
                    command: Command::Torque(0.0),
                    expires_at: None,
                };
                self.stats.set_command(Command::Torque(0.0));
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
            Control::Sensors(specs) => {
                if let Err(e) = self.sensors.set_measurement_errors(&specs) {
                    self.note_error(&format!("sensor change refused: {e}"));
                }
            }
            Control::Shutdown => return false,
        }
        true
    }

    /// The command for the next step, after the deadman / hold check.
    fn current_command(&mut self) -> Command {
        if let Some(t) = self.commanded.expires_at
            && self.plant.time() >= t - 1e-12
        {
            self.commanded = Commanded {
                command: Command::Torque(0.0),
                expires_at: None,
            };
            self.stats.deadman_trips.fetch_add(1, Ordering::Relaxed);
            self.stats.deadman_active.store(true, Ordering::Relaxed);
            self.stats.set_command(Command::Torque(0.0));
        }
        self.commanded.command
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
            command: Command::Torque(0.0),
            expires_at: None,
        };
        self.stats.set_command(Command::Torque(0.0));
    }

    /// One physics step, and (with `publish`) a publication when the schedule says so.
    fn tick(&mut self, publish: bool) {
        let command = self.current_command();
        if let Err(e) = self.plant.step(command) {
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

    /// Reads the sensors in the current state into `sensed`; whether the outputs and the
    /// readings are all finite (nothing is read from a state that is not).
    fn sample(&mut self) -> bool {
        if !outputs_are_finite(self.plant.outputs()) {
            return false;
        }
        match self.plant.readings() {
            Ok(exact) if readings_are_finite(&exact) => {
                self.sensed = self.sensors.observe(self.plant.time(), &exact);
                readings_are_finite(&self.sensed)
            }
            _ => false,
        }
    }

    fn publish_now(&mut self) {
        if !self.plant.observe() {
            self.update_stats_only();
            return;
        }
        if !self.sample() {
            self.stats.withheld_samples.fetch_add(1, Ordering::Relaxed);
            let t = self.plant.outputs().time;
            self.recover_from_non_finite(&format!("non-finite output at t = {t} s withheld"));
            if !self.sample() {
                // Not even the rest state is finite: publish nothing rather than NaN.
                return;
            }
        }
        let o = self.plant.outputs();
        self.stats
            .sim_time_ns
            .store((o.time * 1e9).round() as i64, Ordering::Relaxed);
        self.stats
            .hub_rate_bits
            .store(o.hub_speed.to_bits(), Ordering::Relaxed);
        self.stats
            .applied_torque_bits
            .store(o.torque.to_bits(), Ordering::Relaxed);
        self.stats.publishes.fetch_add(1, Ordering::Relaxed);
        let clock = self.clock_wanted() || self.paused;
        self.sink
            .publish(o, &self.sensed, self.plant.estimate(), clock);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::model::{Damping, ModelError, Outputs, SensorSpec, ServoGains};
    use std::sync::Mutex;
    use std::sync::mpsc::{SyncSender, sync_channel};

    /// Two inertias on a spring (the rigid-link limit of the arm: Jm θ̈m = τ − k(θm − θ),
    /// J θ̈ = k(θm − θ)), semi-implicit Euler; enough to check the loop's bookkeeping.
    /// The outputs at rest at `t = 0`.
    fn at_rest() -> Outputs {
        Outputs::zeros(0)
    }

    #[derive(Debug)]
    struct TwoMass {
        out: Outputs,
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
                out: at_rest(),
                t: 0.0,
                h,
                x: [0.0; 4],
                tau: 0.0,
                damping: 0.0,
                stiffness: 50.0,
            }
        }
    }

    impl TwoMass {
        /// The outputs of the current state.
        fn refresh(&mut self) {
            self.out.time = self.t;
            self.out.motor_angle = self.x[0];
            self.out.motor_speed = self.x[1];
            self.out.hub_angle = self.x[2];
            self.out.hub_speed = self.x[3];
            self.out.torque = self.tau;
        }
    }

    impl Plant for TwoMass {
        type Model = f64;
        fn step(&mut self, command: Command) -> Result<(), ModelError> {
            let tau = match command {
                Command::Torque(t) => t,
                Command::Speed(w) => 0.5 * (w - self.x[1]),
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
            self.refresh();
            Ok(())
        }
        fn time(&self) -> f64 {
            self.t
        }
        fn outputs(&self) -> &Outputs {
            &self.out
        }
        fn readings(&mut self) -> Result<Readings, ModelError> {
            Ok(Readings {
                motor_angle: self.x[0],
                hub_angle: self.x[2],
                root_moment: self.stiffness * (self.x[0] - self.x[2]),
                tip_acceleration: [0.0, self.x[3]],
            })
        }
        fn reset(&mut self) {
            self.x = [0.0; 4];
            self.tau = 0.0;
            self.refresh();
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
    struct Recorder(Arc<Mutex<Vec<(Outputs, bool)>>>, Arc<Mutex<Vec<Readings>>>);
    impl Sink for Recorder {
        fn publish(
            &mut self,
            s: &Outputs,
            sensed: &Readings,
            _estimate: Option<&crate::ros::rt::shadow::Estimate>,
            clock: bool,
        ) {
            self.0.lock().unwrap().push((s.clone(), clock));
            self.1.lock().unwrap().push(*sensed);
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

    /// Sensors that report the plant's readings unchanged at every publish instant.
    fn exact_sensors() -> SensorSuite {
        SensorSuite::new([SensorSpec::exact(1000.0); 4], 0).unwrap()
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
            exact_sensors(),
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
    fn each_publish_carries_the_sensors_of_its_state_and_a_noise_change_reaches_them() {
        let h = start(Pacing::Realtime, LIMITS, true);
        wait_paused(&h);
        h.tx.send(Control::Command {
            command: Command::Torque(0.5),
            hold: Hold::UntilNext,
        })
        .unwrap();
        for _ in 0..3 {
            step(&h, 7).unwrap();
        }
        let biased = SensorSpec {
            bias: 0.25,
            ..SensorSpec::exact(1.0)
        };
        h.tx.send(Control::Sensors([biased; 4])).unwrap();
        step(&h, 7).unwrap();
        // A refused change is reported and changes nothing.
        let bad = SensorSpec {
            resolution: f64::NAN,
            ..biased
        };
        h.tx.send(Control::Sensors([biased, biased, bad, biased]))
            .unwrap();
        step(&h, 7).unwrap();
        h.tx.send(Control::Shutdown).unwrap();
        h.handle.join().unwrap();
        let outputs = h.rec.0.lock().unwrap();
        let sensed = h.rec.1.lock().unwrap();
        assert_eq!(outputs.len(), sensed.len());
        let n = outputs.len();
        assert!(n >= 6, "{n} publications");
        for (k, ((o, _), r)) in outputs.iter().zip(sensed.iter()).enumerate() {
            let bias = if k + 2 >= n { 0.25 } else { 0.0 };
            assert_eq!(r.motor_angle, o.motor_angle + bias, "publication {k}");
            assert_eq!(r.hub_angle, o.hub_angle + bias, "publication {k}");
        }
        assert!(outputs[n - 1].0.motor_angle > 0.0, "the arm moved");
        assert_eq!(h.stats.model_errors.load(Ordering::Relaxed), 1);
        let err = h.stats.last_error.lock().unwrap().clone().unwrap();
        assert!(err.contains("sensors.root_moment.resolution"), "{err}");
    }

    #[test]
    fn deadman_zeroes_the_torque_after_the_timeout_in_sim_time() {
        let h = start(Pacing::Realtime, LIMITS, true);
        wait_paused(&h);
        h.tx.send(Control::Command {
            command: Command::Torque(0.2),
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
            command: Command::Torque(0.1),
            hold: Hold::For(0.05),
        })
        .unwrap();
        step(&h, 49).unwrap();
        assert_eq!(h.stats.applied_torque(), 0.1);
        step(&h, 2).unwrap();
        assert_eq!(h.stats.applied_torque(), 0.0);
        h.tx.send(Control::Command {
            command: Command::Torque(0.3),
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
            command: Command::Torque(1.0),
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
        assert_eq!(last.torque, 0.0);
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
        let ts: Vec<f64> = rec.iter().map(|(s, _)| s.time).collect();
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
            command: Command::Torque(1.0),
            hold: Hold::UntilNext,
        })
        .unwrap();
        let t_before = step(&h, 100).unwrap();
        // Above 1e6 N·m the test plant reports Diverged (see TwoMass::step).
        h.tx.send(Control::Command {
            command: Command::Torque(2e6),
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
        assert_eq!((last.motor_angle, last.motor_speed), (0.0, 0.0));
        assert!(rec.iter().all(|(s, _)| outputs_are_finite(s)));
        drop(rec);
        h.tx.send(Control::Shutdown).unwrap();
        h.handle.join().unwrap();
    }

    /// A plant whose outputs turn NaN from `poison_at` seconds of simulation time on (until
    /// reset), while its steps keep succeeding: the case the step check cannot see.
    #[derive(Debug)]
    struct PoisonedOutputs {
        inner: TwoMass,
        out: Outputs,
        poison_at: f64,
        poisoned: bool,
    }

    impl PoisonedOutputs {
        /// The inner plant's outputs, poisoned once the time has come.
        fn refresh(&mut self) {
            self.out.clone_from(self.inner.outputs());
            if self.poisoned {
                self.out.tip_deflection = f64::NAN;
                self.out.modal = vec![f64::INFINITY];
            }
        }
    }

    impl Plant for PoisonedOutputs {
        type Model = f64;
        fn step(&mut self, command: Command) -> Result<(), ModelError> {
            self.inner.step(command)?;
            if self.inner.t >= self.poison_at - 1e-12 {
                self.poisoned = true;
            }
            self.refresh();
            Ok(())
        }
        fn time(&self) -> f64 {
            self.inner.time()
        }
        fn outputs(&self) -> &Outputs {
            &self.out
        }
        fn readings(&mut self) -> Result<Readings, ModelError> {
            self.inner.readings()
        }
        fn reset(&mut self) {
            self.inner.reset();
            self.poisoned = false;
            self.poison_at = f64::INFINITY;
            self.refresh();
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
            out: at_rest(),
            poison_at: 0.05,
            poisoned: false,
        };
        // Fast pacing (factor 0): runs through 0.05 s at once.
        let lp = RtLoop::new(
            plant,
            rec.clone(),
            exact_sensors(),
            rx,
            stats.clone(),
            timing(Pacing::Fast { factor: 0.0 }),
            LIMITS,
        );
        tx.send(Control::Command {
            command: Command::Torque(0.5),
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
        assert!(rec.iter().all(|(s, _)| outputs_are_finite(s)));
        // The first sample after the fault is the rest state at the fault's time.
        let after = rec
            .iter()
            .find(|(s, _)| s.time >= t_err - 1e-12)
            .expect("a sample after the fault");
        assert_eq!((after.0.motor_angle, after.0.torque), (0.0, 0.0));
    }
}
