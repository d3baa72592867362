//! The extended Kalman filter: time, prediction, update, late measurements and outputs.
//!
//! # Time
//! The filter steps on the twin's grid `t₀ + k h`, and also stops at every torque change and
//! measurement stamp between grid points (with a partial step to it; the next step completes
//! the interval to the grid point). The torque of a step is the last one given at or before
//! its start (zero-order hold). A step from one grid point to the next is a whole physics
//! step whatever the round-off of `t₀ + k h`, so a run of hours never takes it for a partial
//! one.
//!
//! Its times are `f64` seconds of the caller's time base, which must keep them small: a
//! driver's stamps (the ROS clock, ≈ 1.8e9 s, where an `f64` resolves only 0.24 µs) are given
//! as seconds since an origin of their own, the integer difference of the stamps
//! ([`TimeBase`](super::TimeBase)); the same readings then give the same estimates at any
//! epoch.
//!
//! # Late measurements
//! After each prediction step and each update the filter keeps a checkpoint (time, state,
//! covariance, measurements applied so far) for [`EstimatorSettings::history_s`], with the
//! measurements and torques of that span. A measurement stamped before the filter's time but
//! within that span is inserted among the kept ones in stamp order (after those of the same
//! stamp that came before it); the filter goes back to the last checkpoint before it and runs
//! forward again over the same steps, applying every kept measurement at its stamp, to the
//! time it had reached. The result is the one the same data in stamp order give (to the bit
//! when the stamps fall on the grid: the steps are the same and the transition is a function
//! of its arguments). A late measurement costs a re-run of up to the whole span.
//!
//! # Refusals
//! A measurement with a non-finite stamp or reading, none read, stamped before the span
//! kept (or the filter's start), read on a channel that already has a reading at that stamp
//! (stale: a held or repeated sample), or whose update is numerically impossible (an
//! innovation covariance that is not positive definite, a non-finite result) is refused,
//! counted in [`Counts`], and changes nothing.
//!
//! # Update
//! `ν = (y − bias) − h(x)`, `S = H P Hᵀ + R`, `K = P Hᵀ S⁻¹` (Cholesky of `S`), `x ← x + Kν`
//! and the Joseph form `P ← (I − KH) P (I − KH)ᵀ + K R Kᵀ`, symmetrised: symmetric and
//! positive semi-definite for any gain, so round-off cannot make `P` indefinite.

use std::collections::VecDeque;

use nalgebra::DMatrix;

use crate::model::linalg::{cholesky_in_place, cholesky_solve};
use crate::model::{Damping, ModelError, Outputs, ReducedModel, Twin};

use super::measurement::{Measurement, MeasurementModel};
use super::settings::{CHANNELS, Channel, EstimatorSettings};
use super::transition::{RELATIVE_STEP, STEP_TOLERANCE, Transition, mode_omegas};

/// What one update did: the innovation, its covariance and the NIS.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Innovation {
    /// The measurement's stamp, s of the filter's time base.
    pub stamp: f64,
    /// The channels read, the first [`Innovation::len`] entries in [`Channel::ALL`] order.
    pub channels: [Channel; CHANNELS],
    /// Number of channels read, `m`.
    pub len: usize,
    /// The innovation `ν = (y − bias) − h(x⁻)`, in each channel's unit.
    pub values: [f64; CHANNELS],
    /// Its covariance `S = H P⁻ Hᵀ + R` (the first `m × m`).
    pub covariance: [[f64; CHANNELS]; CHANNELS],
    /// `νᵀS⁻¹ν`, `χ²(m)` for a right model.
    pub nis: f64,
    /// Whether the measurement came after the filter had passed its stamp.
    pub late: bool,
}

/// Why a measurement was refused (it changed nothing).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum Refusal {
    /// A stamp or reading is NaN or infinite.
    #[error("a stamp or reading is not finite")]
    NonFinite,
    /// No channel is read.
    #[error("no channel is read")]
    Empty,
    /// Stamped before the history the filter keeps (or before its start).
    #[error("stamped before the history kept (estimator.history_s)")]
    BeyondHorizon,
    /// A channel already has a reading at that stamp.
    #[error("a channel already has a reading at this stamp")]
    Stale,
    /// The update is numerically impossible (innovation covariance not positive definite,
    /// a non-finite result, a prediction that diverged).
    #[error("the update is numerically impossible")]
    Numerical,
}

/// Measurements used and refused so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Counts {
    /// Measurements used.
    pub used: usize,
    /// Of those, used after the filter had passed their stamp.
    pub late: usize,
    /// Refused: non-finite.
    pub non_finite: usize,
    /// Refused: no channel read.
    pub empty: usize,
    /// Refused: before the history kept.
    pub beyond_horizon: usize,
    /// Refused: a repeat of a reading at the same stamp.
    pub stale: usize,
    /// Refused: numerically impossible.
    pub numerical: usize,
}

impl Counts {
    /// Every refusal.
    pub fn refused(&self) -> usize {
        self.non_finite + self.empty + self.beyond_horizon + self.stale + self.numerical
    }

    fn count(&mut self, refusal: Refusal) {
        match refusal {
            Refusal::NonFinite => self.non_finite += 1,
            Refusal::Empty => self.empty += 1,
            Refusal::BeyondHorizon => self.beyond_horizon += 1,
            Refusal::Stale => self.stale += 1,
            Refusal::Numerical => self.numerical += 1,
        }
    }
}

/// The filter's state at one time, to go back to.
#[derive(Debug, Clone)]
struct Checkpoint {
    time: f64,
    /// Whether `time` is a grid point.
    on_grid: bool,
    /// Measurements of the log applied (a global index: the next to apply).
    applied: u64,
    x: Vec<f64>,
    p: DMatrix<f64>,
}

/// The scalar outputs that get a standard deviation, in this order.
const OUTPUT_FIELDS: usize = 11;

fn output_fields(o: &Outputs) -> [f64; OUTPUT_FIELDS] {
    [
        o.motor_angle,
        o.motor_speed,
        o.hub_angle,
        o.hub_speed,
        o.spring_torque,
        o.tip_deflection,
        o.tip_deflection_rate,
        o.tip_slope,
        o.tip_foreshortening,
        o.tip_position[0],
        o.tip_position[1],
    ]
}

fn set_output_fields(o: &mut Outputs, v: [f64; OUTPUT_FIELDS]) {
    o.motor_angle = v[0];
    o.motor_speed = v[1];
    o.hub_angle = v[2];
    o.hub_speed = v[3];
    o.spring_torque = v[4];
    o.tip_deflection = v[5];
    o.tip_deflection_rate = v[6];
    o.tip_slope = v[7];
    o.tip_foreshortening = v[8];
    o.tip_position = [v[9], v[10]];
}

/// An extended Kalman filter on the reduced model's state `x = (q, q̇)` (see the module docs
/// of [`estimator`](super)).
#[derive(Debug, Clone)]
pub struct Estimator {
    transition: Transition,
    measurement: MeasurementModel,
    settings: EstimatorSettings,
    /// Origin of the step grid, s.
    start: f64,
    time: f64,
    /// Whether `time` is a grid point (to the time tolerance).
    on_grid: bool,
    x: Vec<f64>,
    p: DMatrix<f64>,
    /// The initial covariance (the arm at rest, the settings' uncertainty).
    p0: DMatrix<f64>,
    /// `(time, torque)` from each time on, oldest first.
    inputs: VecDeque<(f64, f64)>,
    /// Measurements applied within the history, in stamp order.
    log: VecDeque<Measurement>,
    /// Global index of `log[0]`.
    log_base: u64,
    /// Global index of the next measurement of the log to apply.
    applied: u64,
    checkpoints: VecDeque<Checkpoint>,
    spare: Vec<Checkpoint>,
    counts: Counts,
    last: Option<Innovation>,
    // Buffers of the prediction and update.
    f: DMatrix<f64>,
    tmp: DMatrix<f64>,
    g: Vec<f64>,
    x_prev: Vec<f64>,
    p_prev: DMatrix<f64>,
    jac: DMatrix<f64>,
    pht: DMatrix<f64>,
    gain: DMatrix<f64>,
    // Buffers of the outputs.
    estimate: Outputs,
    estimate_std: Outputs,
    state_std: Vec<f64>,
    probe: [Outputs; 2],
    output_grad: DMatrix<f64>,
    shifted: Vec<f64>,
}

impl Estimator {
    /// A filter for `model` with `damping`, stepping by the physics step `step` (s) from
    /// `start` (s), the arm at rest with the initial uncertainty of `settings`.
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] naming an invalid setting, a non-finite `start`; the
    /// errors of [`Integrator::new`](crate::model::Integrator::new).
    pub fn new(
        model: ReducedModel,
        damping: &Damping,
        step: f64,
        settings: &EstimatorSettings,
        start: f64,
    ) -> Result<Self, ModelError> {
        settings.validate(model.flexible_coordinates())?;
        if !start.is_finite() {
            return Err(ModelError::InvalidParameter {
                name: "estimator start time",
                range: "finite",
                value: start,
            });
        }
        let d = model.dofs();
        let n = model.flexible_coordinates();
        let s = 2 * d;
        let mut p = DMatrix::zeros(s, s);
        let tip = model.tensors().tip_w;
        let tip_max = tip.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let omega = mode_omegas(&model);
        let (a, w) = (settings.initial_angle_std, settings.initial_speed_std);
        p[(0, 0)] = a * a;
        p[(1, 1)] = a * a;
        p[(d, d)] = w * w;
        p[(d + 1, d + 1)] = w * w;
        for i in 0..n {
            // A static load deflects mode i in proportion to 1/ωᵢ² (unit-mass modes): the
            // first mode gets the configured tip deflection, the others less.
            let z = settings.initial_tip_deflection_std / tip_max * (omega[0] / omega[i]).powi(2);
            p[(2 + i, 2 + i)] = z * z;
            p[(d + 2 + i, d + 2 + i)] = (z * omega[i]).powi(2);
        }
        let measurement = MeasurementModel::new(&model);
        let transition = Transition::new(model, damping, step, settings)?;
        // Room for two checkpoints (a step and an update) per step of the history, so a run
        // at one measurement per step never allocates.
        let kept = 2 * (settings.history_s / step).ceil() as usize + 8;
        let blank = Checkpoint {
            time: start,
            on_grid: true,
            applied: 0,
            x: vec![0.0; s],
            p: DMatrix::zeros(s, s),
        };
        let mut me = Self {
            transition,
            measurement,
            settings: settings.clone(),
            start,
            time: start,
            on_grid: true,
            x: vec![0.0; s],
            p0: p.clone(),
            p,
            inputs: VecDeque::with_capacity(kept),
            log: VecDeque::with_capacity(kept),
            log_base: 0,
            applied: 0,
            checkpoints: VecDeque::with_capacity(kept + 1),
            spare: vec![blank; kept],
            counts: Counts::default(),
            last: None,
            f: DMatrix::zeros(s, s),
            tmp: DMatrix::zeros(s, s),
            g: vec![0.0; s],
            x_prev: vec![0.0; s],
            p_prev: DMatrix::zeros(s, s),
            jac: DMatrix::zeros(CHANNELS, s),
            pht: DMatrix::zeros(s, CHANNELS),
            gain: DMatrix::zeros(s, CHANNELS),
            estimate: Outputs::zeros(n),
            estimate_std: Outputs::zeros(n),
            state_std: vec![0.0; s],
            probe: [Outputs::zeros(n), Outputs::zeros(n)],
            output_grad: DMatrix::zeros(OUTPUT_FIELDS, s),
            shifted: vec![0.0; s],
        };
        me.checkpoint();
        Ok(me)
    }

    /// A filter for the model, damping and step `twin` runs, from the twin's time, the arm
    /// at rest with the initial uncertainty of `settings`. The twin is not touched.
    ///
    /// # Errors
    /// As [`Estimator::new`].
    pub fn for_twin(twin: &Twin, settings: &EstimatorSettings) -> Result<Self, ModelError> {
        Self::new(
            twin.model().clone(),
            &twin.damping(),
            twin.step_size(),
            settings,
            twin.time(),
        )
    }

    /// Replaces the state and its covariance (`2d` and `2d × 2d`, the covariance symmetric
    /// positive semi-definite), keeping the time; the history restarts there.
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] for a non-finite entry; the filter is unchanged.
    pub fn set_state(&mut self, x: &[f64], p: &DMatrix<f64>) -> Result<(), ModelError> {
        let s = self.x.len();
        assert!(
            x.len() == s && p.nrows() == s && p.ncols() == s,
            "state of size 2d"
        );
        if let Some(v) = x.iter().chain(p.iter()).find(|v| !v.is_finite()) {
            return Err(ModelError::InvalidParameter {
                name: "estimator state",
                range: "finite",
                value: *v,
            });
        }
        self.x.copy_from_slice(x);
        self.p.copy_from(p);
        symmetrise(&mut self.p);
        self.forget_history();
        Ok(())
    }

    /// Starts again at `t` (s): the arm at rest with the initial uncertainty, the step grid
    /// from `t`, the kept history and the torques forgotten (the counts stay). No allocation.
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] for a non-finite `t`; the filter is unchanged.
    pub fn restart(&mut self, t: f64) -> Result<(), ModelError> {
        if !t.is_finite() {
            return Err(ModelError::InvalidParameter {
                name: "estimator start time",
                range: "finite",
                value: t,
            });
        }
        self.start = t;
        self.time = t;
        self.on_grid = true;
        self.x.fill(0.0);
        self.p.copy_from(&self.p0);
        self.inputs.clear();
        self.last = None;
        self.forget_history();
        Ok(())
    }

    /// Takes over the step grid, time, state, covariance and torques of `old`, a filter of
    /// the same arm with another model or tuning (a payload or a damping changed); the
    /// history restarts there, the counts carry on. No allocation.
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] when `old` has another number of modes; nothing
    /// changes.
    pub fn take_over(&mut self, old: &Estimator) -> Result<(), ModelError> {
        if old.x.len() != self.x.len() {
            return Err(ModelError::InvalidParameter {
                name: "model.modes",
                range: "the running filter's",
                value: (self.x.len() / 2 - 2) as f64,
            });
        }
        self.start = old.start;
        self.time = old.time;
        self.on_grid = old.on_grid;
        self.x.copy_from_slice(&old.x);
        self.p.copy_from(&old.p);
        self.inputs.clear();
        self.inputs.extend(old.inputs.iter().copied());
        self.counts = old.counts;
        self.last = old.last;
        self.forget_history();
        Ok(())
    }

    /// Drops the kept checkpoints and measurements; the present state is the one checkpoint.
    fn forget_history(&mut self) {
        while let Some(c) = self.checkpoints.pop_front() {
            self.spare.push(c);
        }
        self.log_base += self.log.len() as u64;
        self.log.clear();
        self.applied = self.log_base;
        self.checkpoint();
    }

    /// The filter's time, s.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The physics step the filter predicts by, s.
    pub fn step_size(&self) -> f64 {
        self.transition.step()
    }

    /// Where `t` (s) is on the step grid: `(t − t₀)/h`, in steps from its origin.
    pub fn grid_index(&self, t: f64) -> f64 {
        (t - self.start) / self.transition.step()
    }

    /// The time of step `k` of the grid, `t₀ + k h` (s): the grid points the filter steps to.
    pub fn grid_time(&self, k: f64) -> f64 {
        self.start + k * self.transition.step()
    }

    /// The state estimate `x = [q, q̇]`.
    pub fn state(&self) -> &[f64] {
        &self.x
    }

    /// The state's covariance `P`.
    pub fn covariance(&self) -> &DMatrix<f64> {
        &self.p
    }

    /// The standard deviation of each state coordinate, `√Pᵢᵢ`.
    pub fn state_std(&mut self) -> &[f64] {
        for i in 0..self.x.len() {
            self.state_std[i] = self.p[(i, i)].max(0.0).sqrt();
        }
        &self.state_std
    }

    /// The model the filter runs.
    pub fn model(&self) -> &ReducedModel {
        self.transition.model()
    }

    /// The settings.
    pub fn settings(&self) -> &EstimatorSettings {
        &self.settings
    }

    /// Measurements used and refused so far.
    pub fn counts(&self) -> Counts {
        self.counts
    }

    /// The last update's innovation.
    pub fn last_innovation(&self) -> Option<&Innovation> {
        self.last.as_ref()
    }

    /// Tolerance on times, s: a part in 1e9 of the step, or where the filter's time is so
    /// large (days into its time base) that a few of its `f64` units are more, those.
    fn time_tolerance(&self) -> f64 {
        (STEP_TOLERANCE * self.transition.step()).max(8.0 * f64::EPSILON * self.time.abs())
    }

    /// The torque given for time `t` (the last at or before it; 0 before the first).
    fn torque_at(&self, t: f64) -> f64 {
        let eps = self.time_tolerance();
        self.inputs
            .iter()
            .rev()
            .find(|(ti, _)| *ti <= t + eps)
            .map_or(0.0, |(_, v)| *v)
    }

    /// The torque applied over the step that ends at `t`.
    fn torque_before(&self, t: f64) -> f64 {
        let eps = self.time_tolerance();
        self.inputs
            .iter()
            .rev()
            .find(|(ti, _)| *ti < t - eps)
            .map_or(0.0, |(_, v)| *v)
    }

    /// Sets the motor torque (N·m) applied from `t` (s) on, held until the next.
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] for a non-finite torque or time, or a time before the
    /// filter's or the previous torque's; nothing changes.
    pub fn input(&mut self, t: f64, torque: f64) -> Result<(), ModelError> {
        if !torque.is_finite() {
            return Err(ModelError::InvalidParameter {
                name: "torque",
                range: "finite",
                value: torque,
            });
        }
        let eps = self.time_tolerance();
        let last = self.inputs.back().map_or(f64::NEG_INFINITY, |(ti, _)| *ti);
        if !(t.is_finite() && t >= self.time - eps && t >= last - eps) {
            return Err(ModelError::InvalidParameter {
                name: "torque time",
                range: "finite, not before the filter's time nor the previous torque's",
                value: t,
            });
        }
        if (t - last).abs() <= eps {
            if let Some(back) = self.inputs.back_mut() {
                back.1 = torque;
            }
        } else {
            self.inputs.push_back((t, torque));
        }
        Ok(())
    }

    /// Predicts forward to `t` (s; nothing for a time not after the filter's).
    ///
    /// # Errors
    /// [`ModelError::Diverged`] if a prediction turns non-finite; the filter stays at the
    /// last finite step.
    pub fn advance_to(&mut self, t: f64) -> Result<(), ModelError> {
        let eps = self.time_tolerance();
        while self.time < t - eps {
            let grid = self.grid_time((self.grid_index(self.time) + 1e-6).floor() + 1.0);
            let mut next = grid.min(t);
            if let Some((ti, _)) = self.inputs.iter().find(|(ti, _)| *ti > self.time + eps) {
                next = next.min(*ti);
            }
            let torque = self.torque_at(self.time);
            self.predict(torque, next, (next - grid).abs() <= eps)?;
            self.checkpoint();
        }
        Ok(())
    }

    /// One prediction step from the filter's time to `next`, a grid point when `to_grid`.
    fn predict(&mut self, torque: f64, next: f64, to_grid: bool) -> Result<(), ModelError> {
        let dt = next - self.time;
        // Grid point to grid point is the whole physics step (the integrator built for it),
        // even where the round-off of the times exceeds the time tolerance.
        let length = if self.on_grid && to_grid {
            self.transition.step()
        } else {
            dt
        };
        self.x_prev.copy_from_slice(&self.x);
        self.p_prev.copy_from(&self.p);
        self.transition.linearise(
            &mut self.x,
            torque,
            length,
            self.time,
            &mut self.f,
            &mut self.g,
        )?;
        congruence(&self.f, &mut self.p, &mut self.tmp);
        self.transition.add_process_noise(&mut self.p, &self.g, dt);
        symmetrise(&mut self.p);
        if !(self.x.iter().all(|v| v.is_finite()) && self.p.iter().all(|v| v.is_finite())) {
            self.x.copy_from_slice(&self.x_prev);
            self.p.copy_from(&self.p_prev);
            return Err(ModelError::Diverged { t: self.time });
        }
        self.time = next;
        self.on_grid = to_grid;
        Ok(())
    }

    /// Uses a measurement at its stamp (see the module docs): predicts to it and updates, or,
    /// for a late one, re-runs the history with it.
    ///
    /// # Errors
    /// The [`Refusal`], counted; the filter is unchanged.
    pub fn measure(&mut self, m: &Measurement) -> Result<Innovation, Refusal> {
        let result = self.try_measure(m);
        match &result {
            Ok(innovation) => {
                self.counts.used += 1;
                if innovation.late {
                    self.counts.late += 1;
                }
                self.last = Some(*innovation);
            }
            Err(refusal) => self.counts.count(*refusal),
        }
        result
    }

    fn try_measure(&mut self, m: &Measurement) -> Result<Innovation, Refusal> {
        if !m.is_finite() {
            return Err(Refusal::NonFinite);
        }
        if m.is_empty() {
            return Err(Refusal::Empty);
        }
        let eps = self.time_tolerance();
        let oldest = self.checkpoints.front().map_or(self.time, |c| c.time);
        if m.stamp < oldest - eps {
            return Err(Refusal::BeyondHorizon);
        }
        let stale = self.log.iter().any(|e| {
            (e.stamp - m.stamp).abs() <= eps && m.channels().any(|c| e.values[c.index()].is_some())
        });
        if stale {
            return Err(Refusal::Stale);
        }
        if m.stamp >= self.time - eps {
            return self.measure_in_order(m);
        }
        self.measure_late(m)
    }

    /// A measurement at or after the filter's time.
    fn measure_in_order(&mut self, m: &Measurement) -> Result<Innovation, Refusal> {
        self.advance_to(m.stamp).map_err(|_| Refusal::Numerical)?;
        let innovation = self.update(m)?;
        self.log.push_back(*m);
        self.applied += 1;
        self.checkpoint();
        Ok(innovation)
    }

    /// A measurement stamped before the filter's time, within the history.
    fn measure_late(&mut self, m: &Measurement) -> Result<Innovation, Refusal> {
        let eps = self.time_tolerance();
        let pos = self.log.partition_point(|e| e.stamp <= m.stamp + eps);
        let index = self.log_base + pos as u64;
        let Some(from) = self
            .checkpoints
            .iter()
            .rposition(|c| c.time <= m.stamp + eps && c.applied <= index)
        else {
            return Err(Refusal::BeyondHorizon);
        };
        let end = self.time;
        self.log.insert(pos, *m);
        match self.replay(from, end, Some(index)) {
            Ok(Some(mut innovation)) => {
                innovation.late = true;
                Ok(innovation)
            }
            Ok(None) | Err(_) => {
                // Back to the run without it: the same steps that succeeded before.
                let _ = self.log.remove(pos);
                // Checkpoint `from` is before the insertion and still kept.
                let _ = self.replay(from, end, None);
                Err(Refusal::Numerical)
            }
        }
    }

    /// Goes back to checkpoint `from` and runs forward to `end`, applying the kept
    /// measurements at their stamps; returns the innovation of log entry `wanted`.
    fn replay(
        &mut self,
        from: usize,
        end: f64,
        wanted: Option<u64>,
    ) -> Result<Option<Innovation>, Refusal> {
        while self.checkpoints.len() > from + 1 {
            if let Some(c) = self.checkpoints.pop_back() {
                self.spare.push(c);
            }
        }
        let c = &self.checkpoints[from];
        self.time = c.time;
        self.on_grid = c.on_grid;
        self.applied = c.applied;
        self.x.copy_from_slice(&c.x);
        self.p.copy_from(&c.p);
        let mut found = None;
        while self.applied < self.log_base + self.log.len() as u64 {
            let m = self.log[(self.applied - self.log_base) as usize];
            self.advance_to(m.stamp).map_err(|_| Refusal::Numerical)?;
            let innovation = self.update(&m)?;
            if Some(self.applied) == wanted {
                found = Some(innovation);
            }
            self.applied += 1;
            self.checkpoint();
        }
        self.advance_to(end).map_err(|_| Refusal::Numerical)?;
        Ok(found)
    }

    /// The update with `m` at the filter's time (Joseph form, see the module docs).
    fn update(&mut self, m: &Measurement) -> Result<Innovation, Refusal> {
        let mut channels = [Channel::MotorAngle; CHANNELS];
        let mut len = 0;
        for (k, c) in m.channels().enumerate() {
            channels[k] = c;
            len = k + 1;
        }
        let s = self.x.len();
        let torque = self.torque_before(self.time);
        let mut h = [0.0; CHANNELS];
        self.measurement
            .evaluate(
                self.transition.model(),
                self.transition.forces(),
                &self.x,
                torque,
                &channels[..len],
                self.transition.scale(),
                &mut h,
                &mut self.jac,
            )
            .map_err(|_| Refusal::Numerical)?;
        let mut nu = [0.0; CHANNELS];
        let mut r = [0.0; CHANNELS];
        for (k, &c) in channels[..len].iter().enumerate() {
            let y = m.values[c.index()].unwrap_or(0.0);
            nu[k] = y - self.settings.spec(c).bias - h[k];
            r[k] = self.settings.variance(c);
        }
        // P Hᵀ, S = H P Hᵀ + R.
        for i in 0..s {
            for k in 0..len {
                self.pht[(i, k)] = (0..s)
                    .map(|j| self.p[(i, j)] * self.jac[(k, j)])
                    .sum::<f64>();
            }
        }
        let mut cov = [[0.0; CHANNELS]; CHANNELS];
        for a in 0..len {
            for b in 0..len {
                cov[a][b] = (0..s)
                    .map(|j| self.jac[(a, j)] * self.pht[(j, b)])
                    .sum::<f64>();
            }
        }
        let mut chol = [0.0; CHANNELS * CHANNELS];
        for a in 0..len {
            cov[a][a] += r[a];
            for b in 0..a {
                let v = 0.5 * (cov[a][b] + cov[b][a]);
                cov[a][b] = v;
                cov[b][a] = v;
            }
        }
        for a in 0..len {
            for b in 0..len {
                chol[a * len + b] = cov[a][b];
            }
        }
        cholesky_in_place(&mut chol[..len * len], len).map_err(|_| Refusal::Numerical)?;
        // K: each row solves S kᵢ = (P Hᵀ)ᵢ (S symmetric).
        let mut row = [0.0; CHANNELS];
        for i in 0..s {
            for k in 0..len {
                row[k] = self.pht[(i, k)];
            }
            cholesky_solve(&chol[..len * len], len, &mut row[..len]);
            for k in 0..len {
                self.gain[(i, k)] = row[k];
            }
        }
        let mut w = nu;
        cholesky_solve(&chol[..len * len], len, &mut w[..len]);
        let nis: f64 = (0..len).map(|k| nu[k] * w[k]).sum();
        self.x_prev.copy_from_slice(&self.x);
        self.p_prev.copy_from(&self.p);
        for i in 0..s {
            self.x[i] += (0..len).map(|k| self.gain[(i, k)] * nu[k]).sum::<f64>();
        }
        // Joseph form: A = I − K H (in `f`), P ← A P Aᵀ + K R Kᵀ.
        for i in 0..s {
            for j in 0..s {
                let kh: f64 = (0..len).map(|k| self.gain[(i, k)] * self.jac[(k, j)]).sum();
                let identity = if i == j { 1.0 } else { 0.0 };
                self.f[(i, j)] = identity - kh;
            }
        }
        congruence(&self.f, &mut self.p, &mut self.tmp);
        for i in 0..s {
            for j in 0..s {
                self.p[(i, j)] += (0..len)
                    .map(|k| self.gain[(i, k)] * r[k] * self.gain[(j, k)])
                    .sum::<f64>();
            }
        }
        symmetrise(&mut self.p);
        let finite = nis.is_finite()
            && self.x.iter().all(|v| v.is_finite())
            && self.p.iter().all(|v| v.is_finite());
        if !finite {
            self.x.copy_from_slice(&self.x_prev);
            self.p.copy_from(&self.p_prev);
            return Err(Refusal::Numerical);
        }
        Ok(Innovation {
            stamp: m.stamp,
            channels,
            len,
            values: nu,
            covariance: cov,
            nis,
            late: false,
        })
    }

    /// Keeps the present state as a checkpoint and drops what the history no longer needs.
    fn checkpoint(&mut self) {
        let s = self.x.len();
        let mut c = self.spare.pop().unwrap_or_else(|| Checkpoint {
            time: 0.0,
            on_grid: true,
            applied: 0,
            x: vec![0.0; s],
            p: DMatrix::zeros(s, s),
        });
        c.time = self.time;
        c.on_grid = self.on_grid;
        c.applied = self.applied;
        c.x.copy_from_slice(&self.x);
        c.p.copy_from(&self.p);
        self.checkpoints.push_back(c);
        let horizon = self.time - self.settings.history_s - self.time_tolerance();
        while self.checkpoints.len() > 1 && self.checkpoints[1].time <= horizon {
            if let Some(old) = self.checkpoints.pop_front() {
                self.spare.push(old);
            }
        }
        let (oldest_time, oldest_applied) = {
            let front = &self.checkpoints[0];
            (front.time, front.applied)
        };
        while self.log_base < oldest_applied {
            self.log.pop_front();
            self.log_base += 1;
        }
        let eps = self.time_tolerance();
        while self.inputs.len() >= 2 && self.inputs[1].0 <= oldest_time + eps {
            self.inputs.pop_front();
        }
    }

    /// The standard deviation of a scalar function `f` of the state, `√(∇fᵀ P ∇f)`, with
    /// `∇f` by central differences on the transition's coordinate steps.
    pub fn std_of(&mut self, mut f: impl FnMut(&[f64]) -> f64) -> f64 {
        let s = self.x.len();
        let mut grad = std::mem::take(&mut self.g);
        let mut shifted = std::mem::take(&mut self.shifted);
        shifted.copy_from_slice(&self.x);
        for j in 0..s {
            let eps = RELATIVE_STEP * self.x[j].abs().max(self.transition.scale()[j]);
            shifted[j] = self.x[j] + eps;
            let plus = f(&shifted);
            shifted[j] = self.x[j] - eps;
            let minus = f(&shifted);
            shifted[j] = self.x[j];
            grad[j] = (plus - minus) / (2.0 * eps);
        }
        let var = quadratic_form(&self.p, &grad);
        self.g = grad;
        self.shifted = shifted;
        var.max(0.0).sqrt()
    }

    /// The twin's outputs at the filter's time from the state estimate, and their standard
    /// deviations (through the outputs' Jacobian, by central differences; `time` and `torque`
    /// of the second are the estimate's; `torque` is the one applied over the step that ended
    /// at the filter's time). No allocation.
    pub fn outputs(&mut self) -> (&Outputs, &Outputs) {
        let s = self.x.len();
        let d = s / 2;
        let torque = self.torque_before(self.time);
        let model = self.transition.model();
        self.estimate
            .fill(model, self.time, torque, &self.x[..d], &self.x[d..]);
        self.shifted.copy_from_slice(&self.x);
        for j in 0..s {
            let eps = RELATIVE_STEP * self.x[j].abs().max(self.transition.scale()[j]);
            for (probe, sign) in self.probe.iter_mut().zip([1.0, -1.0]) {
                self.shifted[j] = self.x[j] + sign * eps;
                probe.fill(
                    model,
                    self.time,
                    torque,
                    &self.shifted[..d],
                    &self.shifted[d..],
                );
            }
            self.shifted[j] = self.x[j];
            let (plus, minus) = (output_fields(&self.probe[0]), output_fields(&self.probe[1]));
            for k in 0..OUTPUT_FIELDS {
                self.output_grad[(k, j)] = (plus[k] - minus[k]) / (2.0 * eps);
            }
        }
        let mut std = [0.0; OUTPUT_FIELDS];
        for (k, v) in std.iter_mut().enumerate() {
            let mut var = 0.0;
            for i in 0..s {
                for j in 0..s {
                    var += self.output_grad[(k, i)] * self.p[(i, j)] * self.output_grad[(k, j)];
                }
            }
            *v = var.max(0.0).sqrt();
        }
        let e = &mut self.estimate_std;
        e.time = self.time;
        e.torque = torque;
        set_output_fields(e, std);
        for i in 0..d - 2 {
            e.modal[i] = self.p[(2 + i, 2 + i)].max(0.0).sqrt();
            e.modal_rates[i] = self.p[(d + 2 + i, d + 2 + i)].max(0.0).sqrt();
        }
        (&self.estimate, &self.estimate_std)
    }
}

/// `P ← A P Aᵀ` on the buffer `tmp` (written out: nalgebra's product allocates packing
/// buffers at these sizes).
fn congruence(a: &DMatrix<f64>, p: &mut DMatrix<f64>, tmp: &mut DMatrix<f64>) {
    let s = p.nrows();
    for i in 0..s {
        for j in 0..s {
            tmp[(i, j)] = (0..s).map(|k| a[(i, k)] * p[(k, j)]).sum::<f64>();
        }
    }
    for i in 0..s {
        for j in 0..s {
            p[(i, j)] = (0..s).map(|k| tmp[(i, k)] * a[(j, k)]).sum::<f64>();
        }
    }
}

/// `vᵀ P v`.
fn quadratic_form(p: &DMatrix<f64>, v: &[f64]) -> f64 {
    let s = v.len();
    let mut sum = 0.0;
    for i in 0..s {
        for j in 0..s {
            sum += v[i] * p[(i, j)] * v[j];
        }
    }
    sum
}

/// `P ← (P + Pᵀ)/2`.
fn symmetrise(p: &mut DMatrix<f64>) {
    let s = p.nrows();
    for i in 0..s {
        for j in 0..i {
            let v = 0.5 * (p[(i, j)] + p[(j, i)]);
            p[(i, j)] = v;
            p[(j, i)] = v;
        }
    }
}
