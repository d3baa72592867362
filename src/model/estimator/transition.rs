//! The filter's prediction: the twin's own physics step from a given state,
//! `x⁺ = Φ(x, τ)`, its Jacobians `F = ∂Φ/∂x` and `G = ∂Φ/∂τ` by central differences, and
//! the process noise `Q` of the step.
//!
//! The Gauss–Legendre integrator has no linearisation of its own (its Newton matrix is
//! formed at rest, for the stage solve only), so `F` and `G` are central differences of
//! [`Integrator::advance_state`], which forgets its predictor before each step and so is a
//! function of `(x, τ)` alone: the differences see no history. Coordinate `j` moves by
//! `εⱼ = δ·max(|xⱼ|, sⱼ)` with `δ = 1e-4` and `sⱼ` its typical size (0.1 rad, 1 rad/s, 1 mm
//! of tip deflection per mode and that times the mode's circular frequency per second), the
//! torque by `δ·max(|τ|, 0.1 N·m)`. The stage solve stops at `1e-13` of each block, an error
//! the difference divides by `ε`: at `δ = 1e-6` that left 1e-4 of an entry of `F` and `G`
//! (measured against ten times the step); at `1e-4` it is near 1e-6, and the truncation
//! error, `O(ε²)` against the model's nonlinearity (deflection over length), far below it.
//!
//! Steps shorter than the physics step (to a measurement's stamp between grid points) run
//! on integrators built for that length and kept (the last three lengths), so
//! regular sampling between grid points builds them once.

use nalgebra::DMatrix;

use crate::model::integrator::Integrator;
use crate::model::reduced::{DampingForces, ReducedModel};
use crate::model::{Damping, ModelError};

use super::EstimatorSettings;

/// Relative finite-difference step `δ` of the Jacobians.
pub(super) const RELATIVE_STEP: f64 = 1e-4;
/// Partial-step integrators kept.
const PARTIAL_KEPT: usize = 3;
/// Steps this close to the physics step (relative) are taken as one.
pub(super) const STEP_TOLERANCE: f64 = 1e-9;

/// The transition map of the reduced model over one step, and its linearisation.
#[derive(Debug, Clone)]
pub(super) struct Transition {
    model: ReducedModel,
    forces: DampingForces,
    step: f64,
    full: Integrator,
    /// `(length, integrator)` of recent partial steps, most recent last.
    partial: Vec<(f64, Integrator)>,
    /// Typical size `sⱼ` of each state coordinate.
    scale: Vec<f64>,
    /// Density of the white acceleration noise on each coordinate (`d`).
    acceleration_noise: Vec<f64>,
    torque_noise: f64,
    plus: Vec<f64>,
    minus: Vec<f64>,
}

impl Transition {
    /// The transition of `model` with `damping` over the physics step `step` (s), with the
    /// process noise of `settings`.
    ///
    /// # Errors
    /// As [`Integrator::new`] and [`ReducedModel::damping_forces`].
    pub(super) fn new(
        model: ReducedModel,
        damping: &Damping,
        step: f64,
        settings: &EstimatorSettings,
    ) -> Result<Self, ModelError> {
        let forces = model.damping_forces(damping)?;
        let full = Integrator::new(&model, &forces, step)?;
        let d = model.dofs();
        let n = model.flexible_coordinates();
        let tip = model.tensors().tip_w;
        let tip_max = tip.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let omega = mode_omegas(&model);
        let mut scale = vec![0.0; 2 * d];
        let mut acceleration_noise = vec![0.0; d];
        scale[0] = 0.1;
        scale[1] = 0.1;
        scale[d] = 1.0;
        scale[d + 1] = 1.0;
        acceleration_noise[0] = settings.rigid_acceleration_noise[0];
        acceleration_noise[1] = settings.rigid_acceleration_noise[1];
        for i in 0..n {
            // Coordinates whose tip deflection is tiny are scaled as a thousandth of the
            // largest: a mode is never taken as free of tip motion.
            let per_tip = 1.0 / tip[i].abs().max(1e-3 * tip_max);
            scale[2 + i] = 1e-3 * per_tip;
            scale[d + 2 + i] = 1e-3 * per_tip * omega[i];
            // The modes are scaled to unit link mass, so a distributed random force drives
            // each with the same modal acceleration: the density is given as the tip
            // acceleration of the mode that moves the tip most.
            acceleration_noise[2 + i] = settings.modal_noise(i) / tip_max;
        }
        Ok(Self {
            model,
            forces,
            step,
            full,
            partial: Vec::with_capacity(PARTIAL_KEPT),
            scale,
            acceleration_noise,
            torque_noise: settings.torque_noise,
            plus: vec![0.0; 2 * d],
            minus: vec![0.0; 2 * d],
        })
    }

    /// The model.
    pub(super) fn model(&self) -> &ReducedModel {
        &self.model
    }

    /// The dissipative forces of the model.
    pub(super) fn forces(&self) -> &DampingForces {
        &self.forces
    }

    /// The physics step `h`, s.
    pub(super) fn step(&self) -> f64 {
        self.step
    }

    /// Typical size of each state coordinate (the scale of its finite-difference step).
    pub(super) fn scale(&self) -> &[f64] {
        &self.scale
    }

    /// `x ← Φ(x, τ)` over `dt` (s, at most the physics step) from time `t`.
    ///
    /// # Errors
    /// As [`Integrator::advance_state`]; `x` is unchanged on error.
    pub(super) fn advance(
        &mut self,
        x: &mut [f64],
        torque: f64,
        dt: f64,
        t: f64,
    ) -> Result<(), ModelError> {
        let integrator = integrator_for(
            &mut self.full,
            &mut self.partial,
            &self.model,
            &self.forces,
            self.step,
            dt,
        )?;
        integrator
            .advance_state(&self.model, &self.forces, x, torque, t)
            .map(|_| ())
    }

    /// `x ← Φ(x, τ)` over `dt` with `F = ∂Φ/∂x` (`2d × 2d`) and `G = ∂Φ/∂τ` (`2d`) at the
    /// start state, by central differences (see the module docs). No allocation once the
    /// integrator for `dt` is built.
    ///
    /// # Errors
    /// As [`Transition::advance`]; `x` is unchanged on error.
    pub(super) fn linearise(
        &mut self,
        x: &mut [f64],
        torque: f64,
        dt: f64,
        t: f64,
        f: &mut DMatrix<f64>,
        g: &mut [f64],
    ) -> Result<(), ModelError> {
        let mut plus = std::mem::take(&mut self.plus);
        let mut minus = std::mem::take(&mut self.minus);
        let result = self.differences(x, torque, dt, t, f, g, &mut plus, &mut minus);
        self.plus = plus;
        self.minus = minus;
        result?;
        self.advance(x, torque, dt, t)
    }

    /// The columns of `F` and `G` of [`Transition::linearise`], on the buffers `plus` and
    /// `minus`.
    fn differences(
        &mut self,
        x: &[f64],
        torque: f64,
        dt: f64,
        t: f64,
        f: &mut DMatrix<f64>,
        g: &mut [f64],
        plus: &mut [f64],
        minus: &mut [f64],
    ) -> Result<(), ModelError> {
        let s = x.len();
        for j in 0..s {
            let eps = RELATIVE_STEP * x[j].abs().max(self.scale[j]);
            plus.copy_from_slice(x);
            minus.copy_from_slice(x);
            plus[j] += eps;
            minus[j] -= eps;
            self.advance(plus, torque, dt, t)?;
            self.advance(minus, torque, dt, t)?;
            for i in 0..s {
                f[(i, j)] = (plus[i] - minus[i]) / (2.0 * eps);
            }
        }
        let eps = RELATIVE_STEP * torque.abs().max(0.1);
        plus.copy_from_slice(x);
        minus.copy_from_slice(x);
        self.advance(plus, torque + eps, dt, t)?;
        self.advance(minus, torque - eps, dt, t)?;
        for i in 0..s {
            g[i] = (plus[i] - minus[i]) / (2.0 * eps);
        }
        Ok(())
    }

    /// Adds the process noise of a step of `dt` to `p`: the torque noise through the input,
    /// `(σ_τ²/dt) G Gᵀ` (a white torque error held over the step), and on each coordinate `i`
    /// a white acceleration error of density `σᵢ`, whose exact discretisation on `(qᵢ, q̇ᵢ)` is
    /// `σᵢ² [[dt³/3, dt²/2], [dt²/2, dt]]`.
    pub(super) fn add_process_noise(&self, p: &mut DMatrix<f64>, g: &[f64], dt: f64) {
        let s = g.len();
        let d = s / 2;
        let torque_var = self.torque_noise * self.torque_noise / dt;
        for i in 0..s {
            for j in 0..s {
                p[(i, j)] += torque_var * g[i] * g[j];
            }
        }
        for (i, sigma) in self.acceleration_noise.iter().enumerate() {
            let v = sigma * sigma;
            p[(i, i)] += v * dt * dt * dt / 3.0;
            p[(i, d + i)] += v * dt * dt / 2.0;
            p[(d + i, i)] += v * dt * dt / 2.0;
            p[(d + i, d + i)] += v * dt;
        }
    }
}

/// The integrator for a step of `dt`: the physics step's, or a kept or new partial one.
fn integrator_for<'a>(
    full: &'a mut Integrator,
    partial: &'a mut Vec<(f64, Integrator)>,
    model: &ReducedModel,
    forces: &DampingForces,
    step: f64,
    dt: f64,
) -> Result<&'a mut Integrator, ModelError> {
    if (dt - step).abs() <= STEP_TOLERANCE * step {
        return Ok(full);
    }
    let found = partial
        .iter()
        .position(|(len, _)| (len - dt).abs() <= STEP_TOLERANCE * step);
    let k = match found {
        Some(k) => k,
        None => {
            let built = Integrator::new(model, forces, dt)?;
            if partial.len() == PARTIAL_KEPT {
                partial.remove(0);
            }
            partial.push((dt, built));
            partial.len() - 1
        }
    };
    Ok(&mut partial[k].1)
}

/// The circular frequency of each retained mode, rad/s (10 Hz for a basis without them).
pub(super) fn mode_omegas(model: &ReducedModel) -> Vec<f64> {
    let hz = model.retained_frequencies_hz();
    (0..model.flexible_coordinates())
        .map(|i| 2.0 * std::f64::consts::PI * hz.get(i).copied().unwrap_or(10.0))
        .collect()
}
