//! Fixed-step integrator of the reduced model: the 2-stage Gauss–Legendre collocation method
//! (order 4) on the Hamiltonian form `y = (q, p)`.
//!
//! # Why this scheme
//! - **Momentum**: `θm` and `θ` are cyclic, so `p_θm + p_θ` obeys `ṗ = τ − bm θ̇m` with no
//!   dependence on the rest of the state. Every Runge–Kutta method keeps linear invariants: the
//!   update `y₁ = y₀ + h Σ bᵢ F(Yᵢ)` changes `p_θm + p_θ` by exactly `hτ − bm h Σ bᵢ θ̇m(Yᵢ)`,
//!   to round-off, whatever the accuracy of the stage solve (with motor friction, `Δθm` is
//!   that sum to the solve's round-off: the velocity form takes `q₁` from the stage velocities
//!   after their last correction).
//! - **Energy**: Gauss–Legendre methods are symplectic and keep every quadratic invariant
//!   exactly (so the linear modal dynamics conserve `E` to round-off); on the nonlinear model the
//!   energy error stays bounded, `O(h⁴)`, with no drift.
//! - **Stability and frequency error**: A-stable, so every retained mode is stable at any step;
//!   the phase error on a mode is `(hω)⁴/720` (`2·atan((hω/2)/(1 − (hω)²/12))` per step),
//!   3·10⁻⁶ relative for a 40 Hz mode at 1 ms, against ~5·10⁻³ for the implicit midpoint rule.
//!   The caller sub-steps so that `hω ≤ 0.6` on the highest retained mode (error ≤ 2·10⁻⁴).
//!
//! The measured order is 4 (test `dynamics_integrator_order`).
//!
//! # Stage solve
//! The collocation equations are solved for the **stage velocities** `Vᵢ`, with `Qᵢ = q₀ + h Σⱼ aᵢⱼ Vⱼ` and
//! the residual
//! ```text
//! Rᵢ(V) = M(Qᵢ) Vᵢ − p₀ − h Σⱼ aᵢⱼ g(Qⱼ, Vⱼ),     g(q, q̇) = ṗ = ∂T/∂q|_q̇ − ∂V/∂q + Q,
//! ```
//! then `y₁ = y₀ + h Σ bᵢ (Vᵢ, gᵢ)`, `p₁` written as `p₀ + Σ dᵢ (Pᵢ − p₀)`, `dᵀ = bᵀA⁻¹`,
//! through the stage momenta `Pᵢ` corrected to first order by the last iteration (so that it
//! misses only what that correction leaves, like `q₁`). It is the same Gauss–Legendre method
//! (the same solution as for the stage values of `(q, p)`, where `Vᵢ = M(Qᵢ)⁻¹Pᵢ`), but an
//! evaluation needs the momentum `M(q)q̇` instead of the velocity `M(q)⁻¹p` (no
//! factorisation), and the Newton system has `2d` unknowns instead of `4d`. Simplified Newton: `ΔV = −(I ⊗ Mᵢ⁻¹) N R`, with
//! `Mᵢ` each stage's mass matrix at its predicted value (factored once per sub-step, so the
//! `O(1)` change of `M` along the motion never slows the iteration) and `N` the inverse of
//! the iteration matrix in the variables `MᵢVᵢ`,
//! `I + h A ⊗ (∂(Mq̇)/∂q − ∂g/∂q̇)M⁻¹ − h² A² ⊗ (∂g/∂q)M⁻¹`, formed at rest
//! (`I + hA ⊗ Dv M₀⁻¹ + h²A² ⊗ K₀M₀⁻¹`: exact for the linear part, including the dissipation)
//! and inverted once in [`Integrator::new`] for each sub-step size. The stage velocities are
//! predicted by a cubic in `t` (error `O(h⁴)`): at the first sub-step of a step through the
//! velocity `q̇(y₀)`, which the previous step formed at its end (the twin's output), and three
//! of the previous two sub-steps' stage velocities; at later sub-steps through their four; by
//! the previous sub-step's alone after a restart. The error measured at each
//! iteration is block-wise relative (angles, `z`, and their momenta): for the coordinates the
//! change `h Σⱼ aᵢⱼ ΔVⱼ` the correction makes to the stage increments, for the momenta the
//! residual `R`, the disagreement of the stage momenta.
//!
//! Every size runs this scheme: the compiled sizes (2, 4, 6, 8 modes: 4, 6, 8, 10 degrees of
//! freedom) on fixed-size arrays (`fixed.rs`), the others (a custom basis, the full-FEM
//! reference) with the same predictor, iteration matrix, stopping rule and update on run-time
//! sizes (`dynamic.rs`). The tests solve the same method in its `(q, p)` form (`state_form.rs`)
//! and check both paths against it.
//!
//! Iterations stop at round-off: when the block-wise relative error is below 1e-13, or when
//! the error it leaves, estimated from the observed linear contraction rate
//! `θ = ‖Δzₖ‖/‖Δzₖ₋₁‖ < ½` as `‖Δzₖ‖·θ/(1 − θ)`, is below 1e-13 (this saves the last
//! iteration, whose correction would be at the rounding floor), or when it stops decreasing
//! while below 1e-8 (the rounding floor of a block that is tiny against the others) or while
//! the correction's relative energy norm `√(ΔVᵀMΔV / VᵀMV)` is below `16·ε·√cond(M₀)`
//! (the floor an ill-conditioned mass matrix sets, see below). When a
//! sub-step needs more than 8 iterations the level-0 iteration matrix is re-formed from a
//! finite-difference Jacobian at the current state. A step whose iteration fails (non-finite
//! state, no convergence) is retried with 2, 4, 8 and 16 times as many sub-steps before it is
//! reported as diverged.
//!
//! # At many modes
//! The flexible coordinates are the amplitudes of the free-motor modes' beam shapes, and
//! those shapes are nearly dependent once many are kept (the motor and hub take part in
//! every mode, so the beam parts of the low modes nearly combine into those of the rest):
//! `cond(M₀)` is 1.2e5 at 4 modes, 1e9 at 8, 1.9e10 at 10, 1.8e11 at 12, 5e12 at 16 and 6e13
//! at 20 (40 elements). A stage-momentum residual at its rounding floor `ε‖p‖` then gives
//! velocity corrections of up to `ε·cond(M)` of the coordinates in the directions the mass
//! matrix nearly annuls (they move almost no mass: their energy norm is `ε·√cond(M)`). Past
//! about 9 modes that floor is far above the coordinates' 1e-13, and the solve, which stopped
//! only there, cycled near 1e-7 until every retry level failed (12 modes diverged at t = 0
//! under 1 N·m). It now stops at the energy-norm floor: at 2–8 modes the coordinates' test is
//! met first, as before (the default configuration's outputs are bit-identical); at 12 modes
//! the step from rest takes 2–4 iterations per sub-step, the energy balance of a 10 s servo
//! spin-up to 82 rad/s closes to 6e-12 of the work.
//!
//! # Cost
//! For the compiled sizes the sub-step runs on stack arrays of fixed length, the Newton
//! correction is a sum of the stored inverse's columns scaled by the residual (a vector
//! operation) and two small triangular solves, and the inverse of a refreshed iteration
//! matrix is a fixed-size Gauss–Jordan elimination on whole rows. With AVX2 present those
//! paths are compiled a second time for 4-wide vectors: the same source and the same order of
//! every operation (no fused multiply-add), so the results are bit-identical with or without
//! it. At 4 modes in the bench state (free vibration at ≈ 8.6 rad/s) a step takes 3.2
//! iterations with no refresh in 1000 steps (contraction rate 0.001–0.007). The solve stops
//! once the error it leaves is below its tolerance, so the energy error it adds grows at most
//! like the number of steps times 1e-13: 3.3e-9 after 60 s of free motion at 9.3 rad/s. Step
//! times are in `benches/step.rs`.
//!
//! No allocation per step: every buffer is sized in [`Integrator::new`].

mod dynamic;
mod fixed;
#[cfg(test)]
mod state_form;

use nalgebra::DMatrix;

use crate::model::ModelError;
use crate::model::linalg::first_bad_pivot;
use crate::model::linalg::invert_in_place;
#[cfg(test)]
use crate::model::linalg::invert_sized;
use crate::model::reduced::{DampingForces, EvalWorkspace, ReducedModel};
use dynamic::DynamicWork;

/// `√3/6`.
const SQRT3_6: f64 = 0.288_675_134_594_812_9;
/// `√3`.
const SQRT3: f64 = 1.732_050_807_568_877_2;
/// Gauss–Legendre 2-stage Butcher matrix.
const A: [[f64; 2]; 2] = [[0.25, 0.25 - SQRT3_6], [0.25 + SQRT3_6, 0.25]];
/// Nodes `cᵢ`.
const C: [f64; 2] = [0.5 - SQRT3_6, 0.5 + SQRT3_6];

/// Weights of the cubic through the stage values at `t = c₁ − 2, c₂ − 2, c₁ − 1, c₂ − 1`
/// (the two previous sub-steps, in units of the sub-step) evaluated at `t = c₁` and `c₂`.
const CUBIC: [[f64; 4]; 2] = [
    cubic_weights(CUBIC_NODES, C[0]),
    cubic_weights(CUBIC_NODES, C[1]),
];
const CUBIC_NODES: [f64; 4] = [C[0] - 2.0, C[1] - 2.0, C[0] - 1.0, C[1] - 1.0];

/// Weights of the cubic through the stage values at `t = c₁ − 2, c₂ − 2, c₂ − 1` and the
/// velocity `q̇(y₀)` at `t = 0`, evaluated at `t = c₁` and `c₂`. Of the cubics and quartics
/// through `q̇(y₀)` and some of the previous two sub-steps' stages, this one predicted best
/// (at 2 and 4 modes: free vibration at 8.6 rad/s, spin-up under 3 N·m, slow motion; 4 modes
/// in the bench state 3.2 iterations per step against 3.8 for [`CUBIC`], the quartic through
/// all five 3.7).
const ENDPOINT_CUBIC: [[f64; 4]; 2] = [
    cubic_weights(ENDPOINT_NODES, C[0]),
    cubic_weights(ENDPOINT_NODES, C[1]),
];
const ENDPOINT_NODES: [f64; 4] = [C[0] - 2.0, C[1] - 2.0, C[1] - 1.0, 0.0];

/// Lagrange weights at `s` of the nodes `t`.
const fn cubic_weights(t: [f64; 4], s: f64) -> [f64; 4] {
    let mut w = [1.0; 4];
    let mut k = 0;
    while k < 4 {
        let mut m = 0;
        while m < 4 {
            if m != k {
                w[k] *= (s - t[m]) / (t[k] - t[m]);
            }
            m += 1;
        }
        k += 1;
    }
    w
}

/// Number of retry levels (sub-step multipliers 2¹…2⁴).
const RETRY_LEVELS: usize = 4;
/// Most Newton iterations per sub-step before the step is retried finer.
const MAX_ITERATIONS: usize = 60;
/// Iterations above which the level-0 iteration matrix is re-formed at the current state.
const REFRESH_ITERATIONS: usize = 8;
/// Block-wise relative size of the stage error regarded as round-off.
const ROUND_OFF: f64 = 1e-13;
/// Margin of the energy-norm rounding floor over its estimate `ε·√cond(M₀)`
/// ([`rounding_floor`]).
const ROUNDING_MARGIN: f64 = 16.0;
/// Largest `hω` on the highest retained mode the sub-step choice allows.
pub const MAX_H_OMEGA: f64 = 0.6;

/// What one physics step did, for the energy balance.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepReport {
    /// Energy dissipated over the step by the scheme's own quadrature, `h Σ bᵢ D(Yᵢ)`, in J.
    pub dissipated: f64,
    /// Number of sub-steps taken.
    pub substeps: usize,
    /// Total simplified-Newton iterations.
    pub iterations: usize,
    /// Times the iteration matrix was re-formed at the current state.
    pub refreshes: usize,
}

/// The Gauss–Legendre integrator with its preallocated workspace.
#[derive(Debug, Clone)]
pub struct Integrator {
    dofs: usize,
    step: f64,
    base_substeps: usize,
    /// Inverted iteration matrices at rest, one per retry level, column-major `(2d)²`.
    newton: Vec<Vec<f64>>,
    /// Inverted iteration matrix from a recent state (level 0), column-major `(2d)²`.
    live: Vec<f64>,
    live_valid: bool,
    /// Matrix being inverted and its row-major inverse, `(2d)²` each.
    scratch: Vec<f64>,
    inv: Vec<f64>,
    refreshed: usize,
    /// The energy-norm rounding floor of the stage solve ([`rounding_floor`]).
    energy_floor: f64,
    work: EvalWorkspace,
    y0: Vec<f64>,
    predictor_valid: bool,
    /// The previous sub-step's stage velocities, `2d`.
    prev_v: Vec<f64>,
    /// The stage velocities of the sub-step before, `2d`, and whether they are of the
    /// sub-step just before the previous one at the same size.
    prev2_v: Vec<f64>,
    prev2_valid: bool,
    /// `q̇` at the state the last [`Integrator::advance`] ended in, `d`, and whether it is
    /// (cleared by the first sub-step that uses it).
    end_v: Vec<f64>,
    end_v_valid: bool,
    /// `[q, p]` of a state given as `[q, q̇]` ([`Integrator::advance_state`]), `2d`.
    state_y: Vec<f64>,
    /// Buffers of the dynamic-size path.
    dynamic: DynamicWork,
}

impl Integrator {
    /// Builds the integrator for `model` with dissipation `forces` and physics step `step` (s).
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] if `step` is not finite and positive;
    /// [`ModelError::NotPositiveDefinite`] / [`ModelError::NoConvergence`] if the iteration
    /// matrix cannot be formed.
    pub fn new(
        model: &ReducedModel,
        forces: &DampingForces,
        step: f64,
    ) -> Result<Self, ModelError> {
        if !(step.is_finite() && step > 0.0 && step <= 1.0) {
            return Err(ModelError::InvalidParameter {
                name: "sim.physics_rate_hz",
                range: "finite, >= 1 (physics step <= 1 s)",
                value: 1.0 / step,
            });
        }
        let f_max = model
            .retained_frequencies_hz()
            .iter()
            .copied()
            .fold(0.0, f64::max);
        let h_omega = step * 2.0 * std::f64::consts::PI * f_max;
        let base_substeps = ((h_omega / MAX_H_OMEGA).ceil() as usize).max(1);
        let d = model.dofs();
        let mut me = Self {
            dofs: d,
            step,
            base_substeps,
            newton: Vec::new(),
            live: vec![0.0; 4 * d * d],
            live_valid: false,
            scratch: vec![0.0; 4 * d * d],
            inv: vec![0.0; 4 * d * d],
            refreshed: 0,
            energy_floor: 0.0,
            work: model.workspace(),
            y0: vec![0.0; 2 * d],
            predictor_valid: false,
            prev_v: vec![0.0; 2 * d],
            prev2_v: vec![0.0; 2 * d],
            prev2_valid: false,
            end_v: vec![0.0; d],
            end_v_valid: false,
            state_y: vec![0.0; 2 * d],
            dynamic: DynamicWork::new(d),
        };
        me.rebuild(model, forces)?;
        Ok(me)
    }

    /// Re-forms the iteration matrices (after a change of model or damping).
    ///
    /// # Errors
    /// As [`Integrator::new`].
    pub fn rebuild(
        &mut self,
        model: &ReducedModel,
        forces: &DampingForces,
    ) -> Result<(), ModelError> {
        let d = model.dofs();
        assert_eq!(d, self.dofs, "model size changed; build a new Integrator");
        let (m0, k0) = model.linearised(0.0);
        let dv = velocity_damping(forces, d);
        let minv = m0
            .clone()
            .cholesky()
            .ok_or_else(|| ModelError::NotPositiveDefinite {
                what: "mass matrix at rest",
                pivot: first_bad_pivot(&m0),
            })?
            .inverse();
        // At rest: P = I, C = Dv M0⁻¹, G = −K0 M0⁻¹.
        let row_major = |m: &DMatrix<f64>| m.transpose().as_slice().to_vec();
        let p = row_major(&DMatrix::<f64>::identity(d, d));
        let c = row_major(&(&dv * &minv));
        let g = row_major(&(-(&k0 * &minv)));
        let s = 2 * d;
        self.energy_floor = rounding_floor(&m0);
        self.newton.clear();
        for level in 0..=RETRY_LEVELS {
            let h = self.substep(level);
            let mut it = vec![0.0; s * s];
            velocity_iteration_matrix(d, h, &p, &c, &g, &mut it);
            let mut inv = vec![0.0; s * s];
            if invert_in_place(&mut it, &mut inv, s).is_err() {
                return Err(ModelError::NoConvergence {
                    what: "Gauss-Legendre iteration matrix",
                });
            }
            let mut flat = vec![0.0; s * s];
            for r in 0..s {
                for col in 0..s {
                    flat[col * s + r] = inv[r * s + col];
                }
            }
            self.newton.push(flat);
        }
        self.predictor_valid = false;
        self.live_valid = false;
        Ok(())
    }

    /// The physics step `h` in s.
    pub fn step_size(&self) -> f64 {
        self.step
    }

    /// Sub-steps per physics step in normal operation.
    pub fn base_substeps(&self) -> usize {
        self.base_substeps
    }

    fn substep(&self, level: usize) -> f64 {
        self.step / (self.base_substeps << level) as f64
    }

    /// Forgets the stage predictor (after a jump of the state).
    pub fn invalidate_predictor(&mut self) {
        self.predictor_valid = false;
        self.end_v_valid = false;
    }

    /// The velocities `q̇ = M(q)⁻¹p` at the state the last successful
    /// [`Integrator::advance`] ended in (formed there: the next step's predictor uses them);
    /// `None` if that state's mass matrix could not be factored or they are not finite.
    pub fn end_velocities(&self) -> Option<&[f64]> {
        self.end_v_valid.then_some(&self.end_v[..])
    }

    /// Advances `y = [q, p]` by one physics step with the torque `torque` (N·m) held constant,
    /// and forms the velocities at the new state ([`Integrator::end_velocities`]).
    /// On error `y` is left unchanged.
    ///
    /// # Errors
    /// [`ModelError::Diverged`] (with `t`, the step's start time) if the step fails even at the
    /// finest retry level.
    pub fn advance(
        &mut self,
        model: &ReducedModel,
        forces: &DampingForces,
        y: &mut [f64],
        torque: f64,
        t: f64,
    ) -> Result<StepReport, ModelError> {
        self.y0.copy_from_slice(y);
        self.refreshed = 0;
        for level in 0..=RETRY_LEVELS {
            let count = self.base_substeps << level;
            let mut report = StepReport {
                substeps: count,
                ..StepReport::default()
            };
            if level > 0 {
                y.copy_from_slice(&self.y0);
                self.predictor_valid = false;
            }
            let mut ok = true;
            for _ in 0..count {
                let done = self.substep_any(model, forces, y, torque, level);
                match done {
                    Some((diss, its)) => {
                        report.dissipated += diss;
                        report.iterations += its;
                    }
                    None => {
                        ok = false;
                        break;
                    }
                }
            }
            if ok && y.iter().all(|v| v.is_finite()) {
                if level > 0 {
                    // The predictor holds the finer step's stages.
                    self.predictor_valid = false;
                }
                report.refreshes = self.refreshed;
                let (q, p) = y.split_at(self.dofs);
                self.end_v_valid = model
                    .velocities_with(q, p, &mut self.end_v, &mut self.work)
                    .is_ok()
                    && self.end_v.iter().all(|v| v.is_finite());
                return Ok(report);
            }
        }
        y.copy_from_slice(&self.y0);
        self.predictor_valid = false;
        self.end_v_valid = false;
        Err(ModelError::Diverged { t })
    }

    /// Advances a given state `x = [q, q̇]` (velocities, not momenta) by one physics step with
    /// `torque` (N·m) held, and writes the state reached into `x`: the transition map
    /// `x⁺ = Φ(x, τ)` of the twin's step from any state, e.g. for an estimator's prediction.
    ///
    /// The stage predictor and the iteration matrix of a recent state are forgotten first, so
    /// the result is a function of `x` and `torque` alone (the same state gives the same bits
    /// whatever was stepped before), as a finite-difference Jacobian of `Φ` needs; it agrees
    /// with [`Integrator::advance`] from the same state to the stage solve's round-off. An
    /// integrator that steps the twin is not disturbed by a clone of it that does this.
    /// No allocation.
    ///
    /// # Errors
    /// As [`Integrator::advance`]; also [`ModelError::Diverged`] if the velocities at the new
    /// state cannot be formed. On error `x` is left unchanged.
    pub fn advance_state(
        &mut self,
        model: &ReducedModel,
        forces: &DampingForces,
        x: &mut [f64],
        torque: f64,
        t: f64,
    ) -> Result<StepReport, ModelError> {
        let d = self.dofs;
        assert_eq!(x.len(), 2 * d, "x = [q, q̇] of the integrator's model");
        let mut y = std::mem::take(&mut self.state_y);
        {
            let (q, qdot) = x.split_at(d);
            let (yq, yp) = y.split_at_mut(d);
            yq.copy_from_slice(q);
            // `end_v` is scratch here: the step below forms it anew.
            model.momenta_forces(q, qdot, 0.0, forces, yp, &mut self.end_v, &mut self.work);
        }
        self.invalidate_predictor();
        self.live_valid = false;
        let result = self.advance(model, forces, &mut y, torque, t);
        let result = match (result, self.end_velocities()) {
            (Ok(report), Some(v)) => {
                x[..d].copy_from_slice(&y[..d]);
                x[d..].copy_from_slice(v);
                Ok(report)
            }
            (Ok(_), None) => Err(ModelError::Diverged { t }),
            (Err(e), _) => Err(e),
        };
        self.state_y = y;
        result
    }

    /// One sub-step at retry `level`, on the fixed-size path for the compiled sizes (AVX2
    /// build when the CPU has it: the same source and bit-identical results, no fused
    /// multiply-add), else on [`Integrator::substep_dynamic`].
    #[inline]
    fn substep_any(
        &mut self,
        model: &ReducedModel,
        forces: &DampingForces,
        y: &mut [f64],
        torque: f64,
        level: usize,
    ) -> Option<(f64, usize)> {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { self.substep_avx2(model, forces, y, torque, level) };
        }
        self.substep_sized(model, forces, y, torque, level)
    }

    /// [`Integrator::substep_sized`] compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn substep_avx2(
        &mut self,
        model: &ReducedModel,
        forces: &DampingForces,
        y: &mut [f64],
        torque: f64,
        level: usize,
    ) -> Option<(f64, usize)> {
        self.substep_sized(model, forces, y, torque, level)
    }

    /// Dispatch on the number of degrees of freedom.
    #[inline(always)]
    fn substep_sized(
        &mut self,
        model: &ReducedModel,
        forces: &DampingForces,
        y: &mut [f64],
        torque: f64,
        level: usize,
    ) -> Option<(f64, usize)> {
        match self.dofs {
            4 => self.substep_fixed::<4, 8, 2, 3>(model, forces, y, torque, level),
            6 => self.substep_fixed::<6, 12, 4, 5>(model, forces, y, torque, level),
            8 => self.substep_fixed::<8, 16, 6, 7>(model, forces, y, torque, level),
            10 => self.substep_fixed::<10, 20, 8, 9>(model, forces, y, torque, level),
            _ => self.substep_dynamic(model, forces, y, torque, level),
        }
    }
}

/// The row-major `2d × 2d` iteration matrix of the velocity form for the stage size `h`, in
/// the variables `M·Vᵢ` (see the module docs): block `(i, k)` is
/// `δᵢₖ P + h aᵢₖ C − h² (A²)ᵢₖ G`, from row-major `d × d` blocks `P` (`I`, or `M M⁻¹` for a
/// mass matrix other than the scaling one), `C = (∂(M q̇)/∂q − ∂ṗ/∂q̇) M⁻¹` and
/// `G = (∂ṗ/∂q) M⁻¹`.
fn velocity_iteration_matrix(d: usize, h: f64, p: &[f64], c: &[f64], g: &[f64], out: &mut [f64]) {
    let s = 2 * d;
    for bi in 0..2 {
        for bk in 0..2 {
            let a = h * A[bi][bk];
            let a2 = h * h * (A[bi][0] * A[0][bk] + A[bi][1] * A[1][bk]);
            let diag = if bi == bk { 1.0 } else { 0.0 };
            for r in 0..d {
                for col in 0..d {
                    let k = r * d + col;
                    out[(bi * d + r) * s + bk * d + col] = diag * p[k] + a * c[k] - a2 * g[k];
                }
            }
        }
    }
}

/// The velocity damping matrix `Dv` of `forces` on `d` degrees of freedom: `ṗ = … − Dv q̇`.
fn velocity_damping(forces: &DampingForces, d: usize) -> DMatrix<f64> {
    let mut dv = DMatrix::<f64>::zeros(d, d);
    let (c, bm) = (forces.joint, forces.motor);
    dv[(0, 0)] = c + bm;
    dv[(0, 1)] = -c;
    dv[(1, 0)] = -c;
    dv[(1, 1)] = c;
    let n = d - 2;
    if !forces.link.is_empty() {
        for i in 0..n {
            for j in 0..n {
                dv[(2 + i, 2 + j)] = forces.link[i * n + j];
            }
        }
    }
    dv
}

/// The larger of `a` and `b`, one instruction: for the stage error measures, whose inputs
/// are finite (the residual is checked before, the correction after).
/// Unlike `f64::max` it does not skip a NaN in `b` (it returns it), nor propagate one in `a`.
#[inline(always)]
fn max_finite(a: f64, b: f64) -> f64 {
    if a > b { a } else { b }
}

/// The stopping rule of the stage solve (see the module docs): the correction `err` of
/// iteration `iterations` (block-wise relative) is at round-off, or the error it leaves under
/// linear convergence at the observed rate `θ = err/last_err < ½` (at most
/// `err·θ/(1 − θ) = err²/(last_err − err)`, the standard simplified-Newton estimate, compared
/// without a division) is, or it stopped decreasing at a rounding floor: below 1e-8 (a block
/// that is tiny against the others), or with the correction's relative energy norm `energy`
/// below `energy_floor`, the floor `ε·√cond(M)` an ill-conditioned mass matrix leaves there
/// (see [`rounding_floor`]).
#[inline(always)]
fn stage_solve_converged(
    err: f64,
    last_err: f64,
    energy: f64,
    energy_floor: f64,
    iterations: usize,
) -> bool {
    let linear = iterations >= 2 && 2.0 * err < last_err;
    err <= ROUND_OFF
        || (linear && err * err <= ROUND_OFF * (last_err - err))
        || (iterations >= 3 && err >= 0.5 * last_err && (err < 1e-8 || energy <= energy_floor))
}

/// The relative energy norm of a stage correction below which rounding, not the iteration,
/// sets it, for a mass matrix at rest `m0`: `ROUNDING_MARGIN · ε · √cond(M₀)`. A residual
/// of the stage momenta at its floor, `ε·‖p‖`, gives a velocity correction whose energy norm
/// is up to `ε‖p‖/√λ_min` against the stages' `‖p‖/√λ_max`. The flexible basis (the beam
/// parts of the free-motor modes) is nearly dependent at many modes (cond(M₀) 1.2e5 at 4
/// modes, 1e9 at 8, 1.8e11 at 12, 6e13 at 20 on 40 elements), so that floor rises with the
/// modes, and past about 9 modes it is far above the coordinates' 1e-13.
fn rounding_floor(m0: &DMatrix<f64>) -> f64 {
    let eig = m0.clone().symmetric_eigen().eigenvalues;
    let (lo, hi) = (eig.min(), eig.max());
    if lo > 0.0 && hi.is_finite() {
        ROUNDING_MARGIN * f64::EPSILON * (hi / lo).sqrt()
    } else {
        0.0
    }
}

/// The relative energy norm of a stage correction: `√(ΔVᵀMΔV / VᵀMV)` from twice the
/// correction's kinetic energy `work` and twice the stages' `kinetic` (summed over the
/// stages). Unlike the coordinates' block-wise measure it does not see the directions of the
/// velocity space the mass matrix nearly annuls (what rounding leaves in them, `ε·cond(M)`
/// relative, moves no mass). Zero for a zero correction.
#[inline(always)]
fn relative_energy(work: f64, kinetic: f64) -> f64 {
    (max_finite(0.0, work) / max_finite(f64::MIN_POSITIVE, kinetic)).sqrt()
}

/// Blocks of the rows of `y` whose stage errors are measured relative to each other: the
/// angles `θm, θ`, the deflections `z`, and their momenta.
const BLOCKS: usize = 4;

/// The row ranges of the [`BLOCKS`] blocks of `y` for `d` degrees of freedom.
#[inline(always)]
fn blocks(d: usize) -> [(usize, usize); BLOCKS] {
    [(0, 2), (2, d), (d, d + 2), (d + 2, 2 * d)]
}

/// What the stage solve of one sub-step is formed from: its size, the Butcher matrix scaled
/// by it, the torque, the retry level, how the stages are predicted, and the scale of each
/// block of `y₀`.
#[derive(Debug, Clone, Copy)]
struct Substep {
    /// The sub-step size `h`.
    h: f64,
    /// `h aᵢⱼ`.
    a00: f64,
    a01: f64,
    a10: f64,
    a11: f64,
    /// `1 / Jm`.
    inv_jm: f64,
    torque: f64,
    level: usize,
    /// The stages are extrapolated from the previous sub-steps' (level 0, after a sub-step).
    warm: bool,
    /// `q̇(y₀)` is known (the previous step formed it) and joins the extrapolation.
    start_v: bool,
    /// Scale of each block of `y₀`: the floor of the relative size of a stage error.
    y_scale: [f64; BLOCKS],
    /// The energy-norm rounding floor of the stage solve.
    energy_floor: f64,
}

impl Integrator {
    /// The [`Substep`] at retry `level` from a state with the block scales `y_scale`; `q̇(y₀)`
    /// from the previous step serves this sub-step only.
    #[inline(always)]
    fn start_substep(
        &mut self,
        model: &ReducedModel,
        torque: f64,
        level: usize,
        y_scale: [f64; BLOCKS],
    ) -> Substep {
        let h = self.substep(level);
        let warm = self.predictor_valid && level == 0;
        let start_v = warm && self.end_v_valid;
        self.end_v_valid = false;
        Substep {
            h,
            a00: h * A[0][0],
            a01: h * A[0][1],
            a10: h * A[1][0],
            a11: h * A[1][1],
            inv_jm: 1.0 / model.arm().motor_inertia,
            torque,
            level,
            warm,
            start_v,
            y_scale,
            energy_floor: self.energy_floor,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::state_form::StateForm;
    use super::*;
    use crate::model::{ArmParams, Damping};

    /// A model of `modes` with every dissipation on, its forces, an integrator at 1 ms and a
    /// state after 0.3 s of 2 N·m from rest (hub turning, link bent and vibrating).
    fn moving(modes: usize) -> (ReducedModel, DampingForces, Integrator, Vec<f64>) {
        let model = ReducedModel::new(&ArmParams::default(), modes, 10).unwrap();
        let damping = Damping {
            link_damping_ratio: 0.02,
            joint_damping: 0.05,
            motor_friction: 0.01,
        };
        let forces = model.damping_forces(&damping).unwrap();
        let mut integrator = Integrator::new(&model, &forces, 1e-3).unwrap();
        let mut y = vec![0.0; 2 * model.dofs()];
        for k in 0..300 {
            integrator
                .advance(&model, &forces, &mut y, 2.0, k as f64 * 1e-3)
                .unwrap();
        }
        (model, forces, integrator, y)
    }

    /// The largest difference of `y` from `reference` over `range`, relative to the block's
    /// largest entry in `reference`.
    fn block_difference(y: &[f64], reference: &[f64], range: std::ops::Range<usize>) -> f64 {
        let scale = reference[range.clone()]
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()));
        range
            .map(|i| (y[i] - reference[i]).abs() / scale)
            .fold(0.0f64, f64::max)
    }

    #[test]
    fn velocity_form_is_the_same_method_as_the_state_form() {
        // The stage solves converge to the same Gauss–Legendre solution: from the same
        // state, 50 steps of the integrator (the fixed-size path at 2, 4, 6, 8 modes, the
        // dynamic one at 1, 3, 5), of the dynamic path on its own and of the (q, p) form
        // agree to the solves' accumulated round-off, far closer than the same steps taken at
        // a quarter of the sub-step, which move the state by the scheme's truncation error.
        for modes in [2, 4, 6, 8, 1, 3, 5] {
            let (model, forces, mut fast, y0) = moving(modes);
            fast.invalidate_predictor();
            let mut dynamic = fast.clone();
            let h = fast.substep(0);
            let mut state_form = StateForm::new(&model, &forces, h);
            let mut quarter =
                Integrator::new(&model, &forces, 0.25e-3 / fast.base_substeps() as f64).unwrap();
            let (mut ya, mut yb, mut yc, mut yd) = (y0.clone(), y0.clone(), y0.clone(), y0);
            for k in 0..50 * fast.base_substeps() {
                fast.substep_sized(&model, &forces, &mut ya, 0.5, 0)
                    .unwrap();
                dynamic
                    .substep_dynamic(&model, &forces, &mut yd, 0.5, 0)
                    .unwrap();
                state_form.substep(&model, &forces, &mut yb, 0.5).unwrap();
                for j in 0..4 {
                    quarter
                        .advance(&model, &forces, &mut yc, 0.5, (4 * k + j) as f64)
                        .unwrap();
                }
            }
            let d = model.dofs();
            for (block, range) in [("q", 0..d), ("p", d..2 * d)] {
                let forms = block_difference(&ya, &yb, range.clone());
                let paths = block_difference(&ya, &yd, range.clone());
                let truncation = block_difference(&yc, &yb, range.clone());
                eprintln!(
                    "{modes} modes, {block}: the (q, p) form differs by {forms:.1e}, the \
                     dynamic path by {paths:.1e}, a quarter sub-step moves it by \
                     {truncation:.1e}"
                );
                assert!(
                    forms <= 5e-10 && forms < 0.1 * truncation,
                    "{modes} modes, {block}: the forms differ by {forms:.1e} of the block, \
                     a quarter sub-step by {truncation:.1e}"
                );
                assert!(
                    paths <= 5e-10 && paths < 0.1 * truncation,
                    "{modes} modes, {block}: the paths differ by {paths:.1e} of the block"
                );
            }
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx2_build_gives_the_same_bits() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            eprintln!("no AVX2 on this CPU: nothing to compare");
            return;
        }
        for modes in [2, 4, 6, 8] {
            let (model, forces, integrator, y0) = moving(modes);
            let (mut base, mut wide) = (integrator.clone(), integrator);
            let (mut ya, mut yb) = (y0.clone(), y0);
            for _ in 0..200 {
                base.substep_sized(&model, &forces, &mut ya, 1.0, 0)
                    .unwrap();
                // SAFETY: AVX2 is present (checked above).
                unsafe { wide.substep_avx2(&model, &forces, &mut yb, 1.0, 0) }.unwrap();
            }
            for (i, (a, b)) in ya.iter().zip(&yb).enumerate() {
                assert_eq!(a.to_bits(), b.to_bits(), "{modes} modes: y[{i}] {a} vs {b}");
            }
        }
    }

    #[test]
    fn fixed_size_inverse_is_the_inverse() {
        // A diagonally weighted, non-symmetric test matrix of each compiled iteration size
        // (and one other size on the general path): A·A⁻¹ must be I to round-off, and the
        // fixed-size elimination must agree with the general one.
        for n in [16, 24, 32, 40, 12] {
            let a: Vec<f64> = (0..n * n)
                .map(|k| {
                    let (i, j) = (k / n, k % n);
                    let off = ((i * 7 + j * 3) % 11) as f64 / 11.0 - 0.5;
                    if i == j { 3.0 + off } else { off / n as f64 }
                })
                .collect();
            let (mut s1, mut s2) = (a.clone(), a.clone());
            let (mut inv1, mut inv2) = (vec![0.0; n * n], vec![0.0; n * n]);
            assert_eq!(invert_sized(&mut s1, &mut inv1, n), Ok(()));
            assert_eq!(invert_in_place(&mut s2, &mut inv2, n), Ok(()));
            for i in 0..n {
                for j in 0..n {
                    let prod: f64 = (0..n).map(|k| a[i * n + k] * inv1[k * n + j]).sum();
                    let id = if i == j { 1.0 } else { 0.0 };
                    assert!(
                        (prod - id).abs() < 1e-13,
                        "n {n}: (A A⁻¹)[{i}][{j}] = {prod}"
                    );
                    assert!((inv1[i * n + j] - inv2[i * n + j]).abs() < 1e-13);
                }
            }
            // A zero column stays exactly zero through the elimination, and a NaN entry
            // poisons its column: both paths stop at that column and name it.
            let mut singular = a.clone();
            for r in 0..n {
                singular[r * n + 5] = 0.0;
            }
            let mut nan = a.clone();
            nan[3 * n + 3] = f64::NAN;
            for (mut m, want) in [(singular, 5), (nan, 3)] {
                let mut m2 = m.clone();
                assert_eq!(invert_sized(&mut m, &mut inv1, n), Err(want), "n {n}");
                assert_eq!(invert_in_place(&mut m2, &mut inv2, n), Err(want), "n {n}");
            }
        }
    }

    #[test]
    fn end_velocities_are_those_of_the_new_state() {
        // The twin's output velocities come from the integrator: they must be M(q)⁻¹p at the
        // state the step ended in, for every size (compiled and general), bit for bit.
        for modes in [2, 4, 3] {
            let (model, forces, mut integrator, mut y) = moving(modes);
            integrator
                .advance(&model, &forces, &mut y, 1.0, 0.3)
                .unwrap();
            let d = model.dofs();
            let mut qdot = vec![0.0; d];
            let mut work = model.workspace();
            model
                .velocities_with(&y[..d], &y[d..], &mut qdot, &mut work)
                .unwrap();
            assert_eq!(
                integrator.end_velocities(),
                Some(&qdot[..]),
                "{modes} modes"
            );
            assert!(qdot.iter().any(|v| v.abs() > 1e-3), "a moving state");
            // A jump of the state forgets them.
            integrator.invalidate_predictor();
            assert_eq!(integrator.end_velocities(), None);
        }
    }
}
