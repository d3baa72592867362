//! Fixed-step integrator of the reduced model: the 2-stage Gauss–Legendre collocation method
//! (order 4) on the Hamiltonian form `y = (q, p)`.
//!
//! # Why this scheme
//! - **Momentum**: `θm` and `θ` are cyclic, so `p_θm + p_θ` obeys `ṗ = τ − bm θ̇m` with no
//!   dependence on the rest of the state. Every Runge–Kutta method keeps linear invariants: the
//!   update `y₁ = y₀ + h Σ bᵢ F(Yᵢ)` changes `p_θm + p_θ` by exactly `hτ − bm Δθm`, to
//!   round-off, whatever the accuracy of the stage solve.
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
//! Simplified Newton: the iteration matrix `I − h (A ⊗ J₀)` uses the Jacobian `J₀` of the
//! linearisation at rest (exact for the linear part, including the dissipation), inverted once
//! in [`Integrator::new`] for each sub-step size. The stage values are predicted by
//! extrapolating the previous step's collocation polynomial (error `O(h³)`). Iterations stop at
//! round-off: when the block-wise relative correction (angles, `z`, and their momenta) is
//! below 1e-13, or when the error it leaves, estimated from the observed linear contraction
//! rate `θ = ‖Δzₖ‖/‖Δzₖ₋₁‖ < ½` as `‖Δzₖ‖·θ/(1 − θ)`, is below 1e-13 (this saves the last
//! iteration, whose correction would be at the rounding floor), or when it stops decreasing
//! while below 1e-8 (the rounding floor of a block that is tiny against the others). When a sub-step needs more than 8 iterations the level-0 iteration
//! matrix is re-formed from a finite-difference Jacobian at the current state. A step whose iteration fails (non-finite state, no convergence) is retried with
//! 2, 4, 8 and 16 times as many sub-steps before it is reported as diverged.
//!
//! # Cost
//! For the compiled sizes (2, 4, 6, 8 modes: 4, 6, 8, 10 degrees of freedom) the sub-step runs
//! on stack arrays of fixed length, the Newton correction is a sum of the stored inverse's
//! columns scaled by the residual (a vector operation), and the inverse of a refreshed
//! iteration matrix is a fixed-size Gauss–Jordan elimination on whole rows. With AVX2
//! present those paths are compiled a second time for 4-wide vectors: the same source and
//! the same order of every operation (no fused multiply-add), so the results are
//! bit-identical with or without it. Measured at 4 modes in the bench state (free vibration
//! at ≈ 8.6 rad/s): 6.3 iterations per step, 41 refreshes per 1000 steps, ≈ 26k instructions
//! per physics step (102k before). The contraction rate of the simplified Newton iteration is
//! ≈ 0.003 just after a refresh and ≈ 0.1 twenty steps later; refreshing more often (after
//! more than 5 or 6 iterations instead of 8) lowers the iterations to 4.8 and 5.1 but costs
//! more than it saves (28.3k and 26.7k instructions per step), and a looser stopping
//! threshold (1e-12, 1e-11) saves at most 0.6 iterations, so both are kept as they are.
//!
//! No allocation per step: every buffer is sized in [`Integrator::new`].

use nalgebra::DMatrix;

use crate::model::ModelError;
use crate::model::reduced::{DampingForces, EvalWorkspace, ReducedModel};

/// `√3/6`.
const SQRT3_6: f64 = 0.288_675_134_594_812_9;
/// Gauss–Legendre 2-stage Butcher matrix.
const A: [[f64; 2]; 2] = [[0.25, 0.25 - SQRT3_6], [0.25 + SQRT3_6, 0.25]];
/// Nodes `cᵢ`.
const C: [f64; 2] = [0.5 - SQRT3_6, 0.5 + SQRT3_6];
/// Number of retry levels (sub-step multipliers 2¹…2⁴).
const RETRY_LEVELS: usize = 4;
/// Most Newton iterations per sub-step before the step is retried finer.
const MAX_ITERATIONS: usize = 60;
/// Iterations above which the level-0 iteration matrix is re-formed at the current state.
const REFRESH_ITERATIONS: usize = 8;
/// Block-wise relative size of the stage error regarded as round-off.
const ROUND_OFF: f64 = 1e-13;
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
    /// Inverted iteration matrices at rest, one per retry level, column-major `(4d)²`.
    newton: Vec<Vec<f64>>,
    /// Inverted iteration matrix from the Jacobian at a recent state (level 0), column-major
    /// `(4d)²`.
    live: Vec<f64>,
    /// Row-major inverse being formed, `(4d)²`.
    jac_inv: Vec<f64>,
    live_valid: bool,
    /// Jacobian buffer `(2d)²`, finite-difference columns.
    jac: Vec<f64>,
    /// Matrix being inverted, `(4d)²`.
    scratch: Vec<f64>,
    fd_base: Vec<f64>,
    fd_y: Vec<f64>,
    refreshed: usize,
    work: EvalWorkspace,
    y0: Vec<f64>,
    z: Vec<f64>,
    f: Vec<f64>,
    ys: Vec<f64>,
    res: Vec<f64>,
    dz: Vec<f64>,
    prev_z: Vec<f64>,
    prev_inc: Vec<f64>,
    predictor_valid: bool,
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
            live: vec![0.0; 16 * d * d],
            jac_inv: vec![0.0; 16 * d * d],
            live_valid: false,
            jac: vec![0.0; 4 * d * d],
            scratch: vec![0.0; 16 * d * d],
            fd_base: vec![0.0; 2 * d],
            fd_y: vec![0.0; 2 * d],
            refreshed: 0,
            work: model.workspace(),
            y0: vec![0.0; 2 * d],
            z: vec![0.0; 4 * d],
            f: vec![0.0; 4 * d],
            ys: vec![0.0; 2 * d],
            res: vec![0.0; 4 * d],
            dz: vec![0.0; 4 * d],
            prev_z: vec![0.0; 4 * d],
            prev_inc: vec![0.0; 2 * d],
            predictor_valid: false,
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
        let minv = m0
            .clone()
            .cholesky()
            .ok_or(ModelError::NotPositiveDefinite {
                what: "mass matrix at rest",
                pivot: 0,
            })?
            .inverse();
        // Velocity damping matrix Dv: ṗ = … − Dv q̇.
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
        let mut jac = DMatrix::<f64>::zeros(2 * d, 2 * d);
        jac.view_mut((0, d), (d, d)).copy_from(&minv);
        jac.view_mut((d, 0), (d, d)).copy_from(&(-&k0));
        jac.view_mut((d, d), (d, d)).copy_from(&(-(&dv * &minv)));
        self.newton.clear();
        for level in 0..=RETRY_LEVELS {
            let h = self.substep(level);
            let s = 2 * d;
            let mut it = DMatrix::<f64>::identity(2 * s, 2 * s);
            for i in 0..2 {
                for j in 0..2 {
                    let block = -h * A[i][j] * &jac;
                    let mut v = it.view_mut((i * s, j * s), (s, s));
                    v += block;
                }
            }
            let inv = it.lu().try_inverse().ok_or(ModelError::NoConvergence {
                what: "Gauss-Legendre iteration matrix",
            })?;
            let mut flat = vec![0.0; 4 * s * s];
            for r in 0..2 * s {
                for col in 0..2 * s {
                    flat[col * 2 * s + r] = inv[(r, col)];
                }
            }
            self.newton.push(flat);
        }
        self.predictor_valid = false;
        self.live_valid = false;
        Ok(())
    }

    /// Re-forms the level-0 iteration matrix from a finite-difference Jacobian at `y`
    /// (allocation-free). Leaves the rest matrix in use if the state cannot be evaluated.
    fn refresh_live(
        &mut self,
        model: &ReducedModel,
        forces: &DampingForces,
        y: &[f64],
        torque: f64,
    ) {
        let d = self.dofs;
        let s = 2 * d;
        {
            let (q, p) = y.split_at(d);
            let (fq, fp) = self.fd_base.split_at_mut(d);
            if model
                .derivatives(q, p, torque, forces, fq, fp, &mut self.work)
                .is_none()
            {
                self.live_valid = false;
                return;
            }
        }
        for j in 0..s {
            self.fd_y.copy_from_slice(y);
            let delta = 1e-7 * (1.0 + y[j].abs());
            self.fd_y[j] += delta;
            let (q, p) = self.fd_y.split_at(d);
            let (fq, fp) = self.ys.split_at_mut(d);
            if model
                .derivatives(q, p, torque, forces, fq, fp, &mut self.work)
                .is_none()
            {
                self.live_valid = false;
                return;
            }
            for i in 0..s {
                self.jac[i * s + j] = (self.ys[i] - self.fd_base[i]) / delta;
            }
        }
        let h = self.substep(0);
        let m = 2 * s;
        for bi in 0..2 {
            for bj in 0..2 {
                for i in 0..s {
                    for j in 0..s {
                        let id = if bi == bj && i == j { 1.0 } else { 0.0 };
                        self.scratch[(bi * s + i) * m + bj * s + j] =
                            id - h * A[bi][bj] * self.jac[i * s + j];
                    }
                }
            }
        }
        self.live_valid = invert_sized(&mut self.scratch, &mut self.jac_inv, m);
        if self.live_valid {
            for r in 0..m {
                for c in 0..m {
                    self.live[c * m + r] = self.jac_inv[r * m + c];
                }
            }
        }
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
    }

    /// Advances `y = [q, p]` by one physics step with the torque `torque` (N·m) held constant.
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
                return Ok(report);
            }
        }
        y.copy_from_slice(&self.y0);
        self.predictor_valid = false;
        Err(ModelError::Diverged { t })
    }

    /// One sub-step at retry `level`, on the fixed-size path for the compiled sizes (AVX2
    /// build when the CPU has it: the same source and bit-identical results, no fused
    /// multiply-add), else on [`Integrator::substep_gl`].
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
            4 => self.substep_fixed::<4, 8, 16>(model, forces, y, torque, level),
            6 => self.substep_fixed::<6, 12, 24>(model, forces, y, torque, level),
            8 => self.substep_fixed::<8, 16, 32>(model, forces, y, torque, level),
            10 => self.substep_fixed::<10, 20, 40>(model, forces, y, torque, level),
            _ => self.substep_gl(model, forces, y, torque, level),
        }
    }

    /// [`Integrator::substep_gl`] for `D` degrees of freedom known at compile time
    /// (`S = 2D` state entries, `M = 4D` stage unknowns): the same arithmetic on stack arrays
    /// with loops of fixed length.
    #[inline(always)]
    fn substep_fixed<const D: usize, const S: usize, const M: usize>(
        &mut self,
        model: &ReducedModel,
        forces: &DampingForces,
        y: &mut [f64],
        torque: f64,
        level: usize,
    ) -> Option<(f64, usize)> {
        debug_assert!(D == self.dofs && S == 2 * D && M == 4 * D);
        let y: &mut [f64; S] = y.try_into().ok()?;
        let h = self.substep(level);
        let mut z = [0.0f64; M];
        if self.predictor_valid && level == 0 {
            let (c1, c2) = (C[0], C[1]);
            let prev_z = &self.prev_z[..M];
            let prev_inc = &self.prev_inc[..S];
            for i in 0..2 {
                let sg = 1.0 + C[i];
                let l1 = sg * (sg - c2) / (c1 * (c1 - c2));
                let l2 = sg * (sg - c1) / (c2 * (c2 - c1));
                for j in 0..S {
                    z[i * S + j] = l1 * prev_z[j] + l2 * prev_z[S + j] - prev_inc[j];
                }
            }
        }
        // Scale of each block (angles, z, their momenta) in y₀: the stage scale below is
        // the larger of this and the stage increment.
        const BLOCKS: usize = 4;
        let bounds = [(0, 2), (2, D), (D, D + 2), (D + 2, S)];
        let mut y_scale = [f64::MIN_POSITIVE; BLOCKS];
        for (b, &(lo, hi)) in bounds.iter().enumerate() {
            for r in lo..hi {
                y_scale[b] = y_scale[b].max(y[r].abs());
            }
        }
        let mut f = [0.0f64; M];
        let mut res = [0.0f64; M];
        let mut ys = [0.0f64; S];
        let mut diss = [0.0; 2];
        let mut last_err = f64::INFINITY;
        let mut converged = false;
        let mut iterations = 0;
        while iterations < MAX_ITERATIONS {
            iterations += 1;
            for i in 0..2 {
                for j in 0..S {
                    ys[j] = y[j] + z[i * S + j];
                }
                let (q, p) = ys.split_at(D);
                let (fq, fp) = f[i * S..(i + 1) * S].split_at_mut(D);
                diss[i] = model
                    .derivatives(q, p, torque, forces, fq, fp, &mut self.work)?
                    .dissipated;
            }
            let (a00, a01, a10, a11) = (h * A[0][0], h * A[0][1], h * A[1][0], h * A[1][1]);
            for j in 0..S {
                let (f0, f1) = (f[j], f[S + j]);
                res[j] = -z[j] + (a00 * f0 + a01 * f1);
                res[S + j] = -z[S + j] + (a10 * f0 + a11 * f1);
            }
            let newton = if level == 0 && self.live_valid {
                &self.live[..M * M]
            } else {
                &self.newton[level][..M * M]
            };
            // dz = N res as a sum of the columns of N scaled by res (vectorises).
            let mut dz = [0.0f64; M];
            let (cols, _) = newton.as_chunks::<M>();
            for (col, &rc) in cols.iter().zip(&res) {
                for r in 0..M {
                    dz[r] += rc * col[r];
                }
            }
            // Block-wise relative size of the correction: angles, z, their momenta.
            let mut err: f64 = 0.0;
            for (b, &(lo, hi)) in bounds.iter().enumerate() {
                let (mut num, mut den) = (0.0f64, y_scale[b]);
                for stage in 0..2 {
                    for r in lo..hi {
                        num = num.max(dz[stage * S + r].abs());
                        den = den.max(z[stage * S + r].abs());
                    }
                }
                err = err.max(num / den);
            }
            if !err.is_finite() {
                return None;
            }
            for r in 0..M {
                z[r] += dz[r];
            }
            if stage_solve_converged(err, last_err, iterations) {
                converged = true;
                break;
            }
            last_err = err;
        }
        if !converged {
            return None;
        }
        // y₁ = y₀ + h Σ bᵢ F(Yᵢ) (F at the last evaluated stages: keeps p_θm + p_θ exact).
        let half_h = 0.5 * h;
        let prev_inc = &mut self.prev_inc[..S];
        for j in 0..S {
            let inc = half_h * (f[j] + f[S + j]);
            prev_inc[j] = inc;
            y[j] += inc;
        }
        self.prev_z[..M].copy_from_slice(&z);
        self.predictor_valid = true;
        if level == 0 && iterations > REFRESH_ITERATIONS {
            self.refresh_live(model, forces, y, torque);
            self.refreshed += 1;
        }
        Some((half_h * (diss[0] + diss[1]), iterations))
    }

    /// One Gauss–Legendre sub-step at retry `level`; returns the dissipated energy and the
    /// iteration count, `None` on failure (then `y` is unchanged).
    fn substep_gl(
        &mut self,
        model: &ReducedModel,
        forces: &DampingForces,
        y: &mut [f64],
        torque: f64,
        level: usize,
    ) -> Option<(f64, usize)> {
        let d = self.dofs;
        let s = 2 * d;
        let h = self.substep(level);
        // Predictor.
        if self.predictor_valid && level == 0 {
            let (c1, c2) = (C[0], C[1]);
            for i in 0..2 {
                let sg = 1.0 + C[i];
                let l1 = sg * (sg - c2) / (c1 * (c1 - c2));
                let l2 = sg * (sg - c1) / (c2 * (c2 - c1));
                for j in 0..s {
                    self.z[i * s + j] =
                        l1 * self.prev_z[j] + l2 * self.prev_z[s + j] - self.prev_inc[j];
                }
            }
        } else {
            self.z.iter_mut().for_each(|v| *v = 0.0);
        }
        let mut diss = [0.0; 2];
        let mut last_err = f64::INFINITY;
        let mut converged = false;
        let mut iterations = 0;
        while iterations < MAX_ITERATIONS {
            iterations += 1;
            for i in 0..2 {
                for j in 0..s {
                    self.ys[j] = y[j] + self.z[i * s + j];
                }
                let (q, p) = self.ys.split_at(d);
                let (fq, fp) = self.f[i * s..(i + 1) * s].split_at_mut(d);
                diss[i] = model
                    .derivatives(q, p, torque, forces, fq, fp, &mut self.work)?
                    .dissipated;
            }
            for i in 0..2 {
                for j in 0..s {
                    self.res[i * s + j] =
                        -self.z[i * s + j] + h * (A[i][0] * self.f[j] + A[i][1] * self.f[s + j]);
                }
            }
            let newton = if level == 0 && self.live_valid {
                &self.live
            } else {
                &self.newton[level]
            };
            // dz = N res as a sum of the columns of N scaled by res (vectorises).
            self.dz.iter_mut().for_each(|v| *v = 0.0);
            for (col, &rc) in newton.chunks_exact(2 * s).zip(&self.res) {
                for (o, a) in self.dz.iter_mut().zip(col) {
                    *o += rc * a;
                }
            }
            // Block-wise relative size of the correction: angles, z, their momenta.
            let mut err: f64 = 0.0;
            for (lo, hi) in [(0, 2), (2, d), (d, d + 2), (d + 2, s)] {
                let (mut num, mut den) = (0.0f64, f64::MIN_POSITIVE);
                for stage in 0..2 {
                    for r in lo..hi {
                        num = num.max(self.dz[stage * s + r].abs());
                        den = den.max(y[r].abs()).max(self.z[stage * s + r].abs());
                    }
                }
                err = err.max(num / den);
            }
            if !err.is_finite() {
                return None;
            }
            for r in 0..2 * s {
                self.z[r] += self.dz[r];
            }
            if stage_solve_converged(err, last_err, iterations) {
                converged = true;
                break;
            }
            last_err = err;
        }
        if !converged {
            return None;
        }
        // y₁ = y₀ + h Σ bᵢ F(Yᵢ) (F at the last evaluated stages: keeps p_θm + p_θ exact).
        for j in 0..s {
            let inc = 0.5 * h * (self.f[j] + self.f[s + j]);
            self.prev_inc[j] = inc;
            y[j] += inc;
        }
        self.prev_z.copy_from_slice(&self.z);
        self.predictor_valid = true;
        if level == 0 && iterations > REFRESH_ITERATIONS {
            self.refresh_live(model, forces, y, torque);
            self.refreshed += 1;
        }
        Some((0.5 * h * (diss[0] + diss[1]), iterations))
    }
}

/// [`invert_in_place`], on the fixed-size path for the compiled sizes (AVX2 build when the
/// CPU has it: same source, bit-identical results).
fn invert_sized(a: &mut [f64], out: &mut [f64], n: usize) -> bool {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2 (checked just above).
        return unsafe { invert_avx2(a, out, n) };
    }
    invert_match(a, out, n)
}

/// [`invert_match`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn invert_avx2(a: &mut [f64], out: &mut [f64], n: usize) -> bool {
    invert_match(a, out, n)
}

/// Dispatch of [`invert_fixed`] on the iteration-matrix sizes `4·dofs` of the compiled sizes.
#[inline(always)]
fn invert_match(a: &mut [f64], out: &mut [f64], n: usize) -> bool {
    match n {
        16 => invert_fixed::<16>(a, out),
        24 => invert_fixed::<24>(a, out),
        32 => invert_fixed::<32>(a, out),
        40 => invert_fixed::<40>(a, out),
        _ => invert_in_place(a, out, n),
    }
}

/// [`invert_in_place`] for a size `M` known at compile time: whole rows of fixed length, the
/// pivot row copied out so that every row update is a plain vector operation.
#[inline(always)]
fn invert_fixed<const M: usize>(a: &mut [f64], out: &mut [f64]) -> bool {
    let (a, _) = a.as_chunks_mut::<M>();
    let (o, _) = out.as_chunks_mut::<M>();
    let (a, o) = (&mut a[..M], &mut o[..M]);
    for (i, row) in o.iter_mut().enumerate() {
        *row = [0.0; M];
        row[i] = 1.0;
    }
    for c in 0..M {
        let mut piv = c;
        for r in c + 1..M {
            if a[r][c].abs() > a[piv][c].abs() {
                piv = r;
            }
        }
        let p = a[piv][c];
        if p == 0.0 || !p.is_finite() {
            return false;
        }
        if piv != c {
            a.swap(piv, c);
            o.swap(piv, c);
        }
        let inv = 1.0 / p;
        for j in 0..M {
            a[c][j] *= inv;
            o[c][j] *= inv;
        }
        let (pa, po) = (a[c], o[c]);
        for r in 0..M {
            if r == c {
                continue;
            }
            let f = a[r][c];
            if f != 0.0 {
                for j in 0..M {
                    a[r][j] -= f * pa[j];
                    o[r][j] -= f * po[j];
                }
            }
        }
    }
    true
}

/// Inverts the row-major `n × n` matrix `a` into `out` by Gauss–Jordan elimination with
/// partial pivoting (`a` is destroyed). Returns `false` if `a` is singular or not finite.
/// The stopping rule of the stage solve (see the module docs): the correction `err` of
/// iteration `iterations` is at round-off, or the error it leaves under linear convergence at
/// the observed rate `θ = err/last_err` (at most `err·θ/(1 − θ)`, the standard
/// simplified-Newton estimate) is, or it stopped decreasing at the rounding floor of a tiny
/// block.
#[inline]
fn stage_solve_converged(err: f64, last_err: f64, iterations: usize) -> bool {
    let rate = err / last_err;
    let remaining = if iterations >= 2 && rate < 0.5 {
        err * rate / (1.0 - rate)
    } else {
        f64::INFINITY
    };
    err <= ROUND_OFF
        || remaining <= ROUND_OFF
        || (iterations >= 3 && err >= 0.5 * last_err && err < 1e-8)
}

fn invert_in_place(a: &mut [f64], out: &mut [f64], n: usize) -> bool {
    for i in 0..n {
        for j in 0..n {
            out[i * n + j] = if i == j { 1.0 } else { 0.0 };
        }
    }
    for c in 0..n {
        let mut piv = c;
        for r in c + 1..n {
            if a[r * n + c].abs() > a[piv * n + c].abs() {
                piv = r;
            }
        }
        let p = a[piv * n + c];
        if p == 0.0 || !p.is_finite() {
            return false;
        }
        if piv != c {
            for j in 0..n {
                a.swap(piv * n + j, c * n + j);
                out.swap(piv * n + j, c * n + j);
            }
        }
        let inv = 1.0 / p;
        for j in 0..n {
            a[c * n + j] *= inv;
            out[c * n + j] *= inv;
        }
        for r in 0..n {
            if r == c {
                continue;
            }
            let f = a[r * n + c];
            if f != 0.0 {
                // Columns ≤ c of `a` are never read again: only the rest is eliminated.
                let (row, pivot) = two_rows(a, r, c, n);
                for (x, p) in row[c + 1..].iter_mut().zip(&pivot[c + 1..]) {
                    *x -= f * p;
                }
                let (row, pivot) = two_rows(out, r, c, n);
                for (x, p) in row.iter_mut().zip(pivot) {
                    *x -= f * p;
                }
            }
        }
    }
    true
}

/// Row `r` (mutable) and row `c` (shared) of the row-major `n`-column matrix `a`, `r ≠ c`.
fn two_rows(a: &mut [f64], r: usize, c: usize, n: usize) -> (&mut [f64], &[f64]) {
    if r < c {
        let (lo, hi) = a.split_at_mut(c * n);
        (&mut lo[r * n..(r + 1) * n], &hi[..n])
    } else {
        let (lo, hi) = a.split_at_mut(r * n);
        (&mut hi[..n], &lo[c * n..(c + 1) * n])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
            assert!(invert_sized(&mut s1, &mut inv1, n));
            assert!(invert_in_place(&mut s2, &mut inv2, n));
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
        }
    }
}
