//! The measurement equations: what the sensors read in a state, `h(x)`, and its Jacobian
//! `H = ∂h/∂x`, for any subset of the channels, from [`ReducedModel::readings`].
//!
//! The encoders and the strain gauge read linear functions of the state (`θm`, `θ`,
//! `EI ψ''(0)ᵀz`): their rows of `H` are formed once, from `readings` of the unit states, and
//! `h = H x` is then exact and costs no model evaluation. The accelerometer reads the tip's
//! specific force, which needs the accelerations `q̈(x, τ)` (with the torque applied over the
//! step that ends at the stamp): its `h` is `readings` with
//! [`ReducedModel::accelerations_with`], its rows of `H` central differences of it with the
//! transition's coordinate steps (`4d` more evaluations). No update allocates.

use nalgebra::DMatrix;

use crate::model::reduced::{AccelerationWorkspace, DampingForces, ReducedModel};
use crate::model::{ModelError, Readings};

use super::settings::{CHANNELS, Channel};
use super::transition::RELATIVE_STEP;

/// Readings of some of the channels at one stamp.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// When the readings were taken, s of the filter's time base (a driver's stamps as
    /// seconds since an origin: [`TimeBase`](super::TimeBase)).
    pub stamp: f64,
    /// The reading of each channel in [`Channel::ALL`] order, `None` where not read, as the
    /// sensor reported it (bias included; the filter subtracts the configured bias).
    pub values: [Option<f64>; CHANNELS],
}

impl Measurement {
    /// A measurement at `stamp` with no channel read yet.
    pub fn new(stamp: f64) -> Self {
        Self {
            stamp,
            values: [None; CHANNELS],
        }
    }

    /// The same with `channel` read as `value`.
    #[must_use]
    pub fn with(mut self, channel: Channel, value: f64) -> Self {
        self.values[channel.index()] = Some(value);
        self
    }

    /// The channels read, in [`Channel::ALL`] order.
    pub fn channels(&self) -> impl Iterator<Item = Channel> + '_ {
        Channel::ALL
            .into_iter()
            .filter(|c| self.values[c.index()].is_some())
    }

    /// Whether any channel is read.
    pub fn is_empty(&self) -> bool {
        self.values.iter().all(Option::is_none)
    }

    /// Whether the stamp and every reading are finite.
    pub fn is_finite(&self) -> bool {
        self.stamp.is_finite() && self.values.iter().flatten().all(|v| v.is_finite())
    }
}

/// The value of `channel` in `readings`.
pub(super) fn channel_value(channel: Channel, r: &Readings) -> f64 {
    match channel {
        Channel::MotorAngle => r.motor_angle,
        Channel::HubAngle => r.hub_angle,
        Channel::RootMoment => r.root_moment,
        Channel::TipAccelerationTangential => r.tip_acceleration[0],
        Channel::TipAccelerationNormal => r.tip_acceleration[1],
    }
}

/// Whether `channel` is a linear function of the state.
fn is_linear(channel: Channel) -> bool {
    matches!(
        channel,
        Channel::MotorAngle | Channel::HubAngle | Channel::RootMoment
    )
}

/// The measurement model of one filter: the constant rows of the linear channels and
/// buffers for the accelerometer's.
#[derive(Debug, Clone)]
pub(super) struct MeasurementModel {
    /// Rows of `H` of every channel, `CHANNELS × 2d` (the accelerometer's rows are rewritten
    /// at each use).
    rows: DMatrix<f64>,
    work: AccelerationWorkspace,
    qddot: Vec<f64>,
    shifted: Vec<f64>,
}

impl MeasurementModel {
    /// The measurement model of `model`.
    pub(super) fn new(model: &ReducedModel) -> Self {
        let d = model.dofs();
        let mut rows = DMatrix::zeros(CHANNELS, 2 * d);
        let zero = vec![0.0; d];
        let mut q = vec![0.0; d];
        for j in 0..d {
            q[j] = 1.0;
            let r = model.readings(&q, &zero, &zero);
            for c in Channel::ALL.into_iter().filter(|c| is_linear(*c)) {
                rows[(c.index(), j)] = channel_value(c, &r);
            }
            q[j] = 0.0;
        }
        Self {
            rows,
            work: model.acceleration_workspace(),
            qddot: zero,
            shifted: vec![0.0; 2 * d],
        }
    }

    /// The exact readings in `x = [q, q̇]` under `torque` (N·m).
    ///
    /// # Errors
    /// As [`ReducedModel::accelerations_with`].
    fn readings(
        &mut self,
        model: &ReducedModel,
        forces: &DampingForces,
        x: &[f64],
        torque: f64,
    ) -> Result<Readings, ModelError> {
        let d = model.dofs();
        let (q, qdot) = x.split_at(d);
        model.accelerations_with(q, qdot, torque, forces, &mut self.qddot, &mut self.work)?;
        Ok(model.readings(q, qdot, &self.qddot))
    }

    /// Writes `h(x)` of `channels` into `h` and their rows of `H` into the first rows of
    /// `jac` (`CHANNELS × 2d`), with `scale` the coordinates' finite-difference scales.
    ///
    /// # Errors
    /// As [`ReducedModel::accelerations`] (the accelerometer only).
    pub(super) fn evaluate(
        &mut self,
        model: &ReducedModel,
        forces: &DampingForces,
        x: &[f64],
        torque: f64,
        channels: &[Channel],
        scale: &[f64],
        h: &mut [f64],
        jac: &mut DMatrix<f64>,
    ) -> Result<(), ModelError> {
        let s = x.len();
        let nonlinear = channels.iter().any(|c| !is_linear(*c));
        let exact = if nonlinear {
            Some(self.readings(model, forces, x, torque)?)
        } else {
            None
        };
        for (r, &c) in channels.iter().enumerate() {
            if is_linear(c) {
                h[r] = (0..s)
                    .map(|j| self.rows[(c.index(), j)] * x[j])
                    .sum::<f64>();
                for j in 0..s {
                    jac[(r, j)] = self.rows[(c.index(), j)];
                }
            } else if let Some(e) = &exact {
                h[r] = channel_value(c, e);
            }
        }
        if !nonlinear {
            return Ok(());
        }
        let mut shifted = std::mem::take(&mut self.shifted);
        shifted.copy_from_slice(x);
        for j in 0..s {
            let eps = RELATIVE_STEP * x[j].abs().max(scale[j]);
            shifted[j] = x[j] + eps;
            let plus = self.readings(model, forces, &shifted, torque);
            shifted[j] = x[j] - eps;
            let minus = self.readings(model, forces, &shifted, torque);
            shifted[j] = x[j];
            let (plus, minus) = match (plus, minus) {
                (Ok(p), Ok(m)) => (p, m),
                (Err(e), _) | (_, Err(e)) => {
                    self.shifted = shifted;
                    return Err(e);
                }
            };
            for (r, &c) in channels.iter().enumerate() {
                if !is_linear(c) {
                    jac[(r, j)] =
                        (channel_value(c, &plus) - channel_value(c, &minus)) / (2.0 * eps);
                }
            }
        }
        self.shifted = shifted;
        Ok(())
    }
}
