//! The velocity-form sub-step for any number of degrees of freedom (a custom basis, the
//! full-FEM reference, the sizes not compiled into [`super::fixed`]): the same predictor,
//! iteration matrix, stopping rule and update, on buffers sized once in
//! [`Integrator::new`].

use super::{
    BLOCKS, C, CUBIC, ENDPOINT_CUBIC, Integrator, MAX_ITERATIONS, REFRESH_ITERATIONS, SQRT3,
    Substep, blocks, max_finite, relative_energy, stage_solve_converged, velocity_iteration_matrix,
};
use crate::model::linalg::{cholesky_in_place, cholesky_solve, invert_sized};
use crate::model::reduced::{DampingForces, EvalWorkspace, ReducedModel};

/// Buffers of [`Integrator::substep_dynamic`] and [`Integrator::refresh_dynamic`].
#[derive(Debug, Clone)]
pub(super) struct DynamicWork {
    /// Stage velocities `[V₁, V₂]`, their increments of `q` and of `p`, the stage momenta
    /// `M(Qᵢ)Vᵢ`, forces `g(Qᵢ, Vᵢ)`, residual, correction and momentum gap, `2d` each.
    v: Vec<f64>,
    zq: Vec<f64>,
    zp: Vec<f64>,
    mom: Vec<f64>,
    g: Vec<f64>,
    res: Vec<f64>,
    dv: Vec<f64>,
    gap: Vec<f64>,
    /// The correction of the stage momenta `ΔW = −N R`, `2d`.
    dw: Vec<f64>,
    row_err: Vec<f64>,
    row_inc: Vec<f64>,
    /// Dissipated power at the last evaluated stages.
    diss: [f64; 2],
    /// A stage's coordinates, `d`.
    qi: Vec<f64>,
    /// Cholesky factors of the two stages' arm mass matrices, row-major `(d − 1)²` each.
    facs: [Vec<f64>; 2],
    /// Finite-difference blocks of the refresh, row-major `d × d`: `I`, `Φq − gv`, `gq`.
    identity: Vec<f64>,
    phi_gv: Vec<f64>,
    g_q: Vec<f64>,
    /// Base and perturbed point of the refresh, and its momenta and forces, `d` each.
    q: Vec<f64>,
    qdot: Vec<f64>,
    mom0: Vec<f64>,
    g0: Vec<f64>,
    mom1: Vec<f64>,
    g1: Vec<f64>,
}

impl DynamicWork {
    /// Buffers for `d` degrees of freedom.
    pub(super) fn new(d: usize) -> Self {
        let s = 2 * d;
        let mut identity = vec![0.0; d * d];
        for i in 0..d {
            identity[i * d + i] = 1.0;
        }
        Self {
            v: vec![0.0; s],
            zq: vec![0.0; s],
            zp: vec![0.0; s],
            mom: vec![0.0; s],
            g: vec![0.0; s],
            res: vec![0.0; s],
            dv: vec![0.0; s],
            gap: vec![0.0; s],
            dw: vec![0.0; s],
            row_err: vec![0.0; s],
            row_inc: vec![0.0; s],
            diss: [0.0; 2],
            qi: vec![0.0; d],
            facs: [vec![0.0; (d - 1) * (d - 1)], vec![0.0; (d - 1) * (d - 1)]],
            identity,
            phi_gv: vec![0.0; d * d],
            g_q: vec![0.0; d * d],
            q: vec![0.0; d],
            qdot: vec![0.0; d],
            mom0: vec![0.0; d],
            g0: vec![0.0; d],
            mom1: vec![0.0; d],
            g1: vec![0.0; d],
        }
    }
}

/// `b ← M⁻¹ b` for the full mass matrix `diag(Jm, M_arm)`, `M_arm` given by its Cholesky
/// factor `fac` of size `n1`.
#[inline(always)]
fn mass_solve(inv_jm: f64, fac: &[f64], n1: usize, b: &mut [f64]) {
    b[0] *= inv_jm;
    cholesky_solve(fac, n1, &mut b[1..]);
}

impl Integrator {
    /// One Gauss–Legendre sub-step at retry `level` for any number of degrees of freedom,
    /// solved for the stage velocities as [`Integrator::substep_fixed`] does (see the module
    /// docs), in the same steps: the predictor, the stage iteration, the update; returns the
    /// dissipated energy and the iteration count, `None` if the iteration fails (then `y` is
    /// unchanged).
    #[inline(always)]
    pub(super) fn substep_dynamic(
        &mut self,
        model: &ReducedModel,
        forces: &DampingForces,
        y: &mut [f64],
        torque: f64,
        level: usize,
    ) -> Option<(f64, usize)> {
        let d = self.dofs;
        let step = self.start_substep(model, torque, level, block_scales(y, d));
        self.predict_dynamic(model, &step, y)?;
        let newton = if level == 0 && self.live_valid {
            &self.live[..]
        } else {
            &self.newton[level][..]
        };
        let iterations = solve_stages_dynamic(
            model,
            forces,
            &step,
            y,
            newton,
            &mut self.dynamic,
            &mut self.work,
        )?;
        Some(self.accept_dynamic(model, forces, y, &step, iterations))
    }

    /// The predicted stage velocities into the buffer `v`, as [`Integrator::predict_fixed`]
    /// forms them: a cubic in t through q̇(y₀) and three of the previous two sub-steps'
    /// stages, or their four; the previous one's alone; or q̇(y₀). `None` if q̇(y₀) cannot be
    /// formed.
    #[inline(always)]
    fn predict_dynamic(&mut self, model: &ReducedModel, step: &Substep, y: &[f64]) -> Option<()> {
        let d = self.dofs;
        let w = &mut self.dynamic;
        if step.warm && self.prev2_valid {
            let (older, prev) = (&self.prev2_v[..], &self.prev_v[..]);
            let (weights, third, fourth) = if step.start_v {
                (&ENDPOINT_CUBIC, &prev[d..], &self.end_v[..])
            } else {
                (&CUBIC, &prev[..d], &prev[d..])
            };
            for (i, wt) in weights.iter().enumerate() {
                for j in 0..d {
                    w.v[i * d + j] = wt[0] * older[j]
                        + wt[1] * older[d + j]
                        + wt[2] * third[j]
                        + wt[3] * fourth[j];
                }
            }
        } else if step.warm {
            for i in 0..2 {
                let w2 = (1.0 + C[i] - C[0]) / (C[1] - C[0]);
                let w1 = 1.0 - w2;
                for j in 0..d {
                    w.v[i * d + j] = w1 * self.prev_v[j] + w2 * self.prev_v[d + j];
                }
            }
        } else {
            let (q0, p0) = y.split_at(d);
            model
                .velocities_with(q0, p0, &mut w.v[..d], &mut self.work)
                .ok()?;
            w.v.copy_within(..d, d);
        }
        Some(())
    }

    /// The update of the fixed-size path ([`Integrator::accept_fixed`]): q₁ from the
    /// corrected stage velocities, p₁ from the forces and the corrected stage momenta, the
    /// predictor's history, and a refresh of the iteration matrix after a slow solve.
    #[inline(always)]
    fn accept_dynamic(
        &mut self,
        model: &ReducedModel,
        forces: &DampingForces,
        y: &mut [f64],
        step: &Substep,
        iterations: usize,
    ) -> (f64, usize) {
        let d = self.dofs;
        let w = &self.dynamic;
        let half_h = 0.5 * step.h;
        for j in 0..d {
            y[j] += half_h * (w.v[j] + w.v[d + j]);
            y[d + j] += half_h * (w.g[j] + w.g[d + j]) + SQRT3 * (w.gap[d + j] - w.gap[j]);
        }
        self.prev2_v.copy_from_slice(&self.prev_v);
        self.prev_v.copy_from_slice(&w.v);
        self.prev2_valid = step.warm;
        self.predictor_valid = true;
        let dissipated = half_h * (w.diss[0] + w.diss[1]);
        if step.level == 0 && iterations > REFRESH_ITERATIONS {
            self.refresh_dynamic(model, forces, y, step.torque);
            self.refreshed += 1;
        }
        (dissipated, iterations)
    }

    /// Re-forms the level-0 iteration matrix at the state `y` as
    /// [`Integrator::refresh_fixed`] does, scaled by the last stage's mass factor; leaves
    /// the rest matrix in use if it cannot be inverted.
    #[inline(always)]
    pub(super) fn refresh_dynamic(
        &mut self,
        model: &ReducedModel,
        forces: &DampingForces,
        y: &[f64],
        torque: f64,
    ) {
        self.live_valid = false;
        let d = self.dofs;
        let (s, n1) = (2 * d, d - 1);
        let h = self.substep(0);
        let inv_jm = 1.0 / model.arm().motor_inertia;
        let w = &mut self.dynamic;
        let fac = &w.facs[1];
        w.q.copy_from_slice(&y[..d]);
        w.qdot.copy_from_slice(&y[d..]);
        mass_solve(inv_jm, fac, n1, &mut w.qdot);
        let work = &mut self.work;
        model.momenta_forces(&w.q, &w.qdot, torque, forces, &mut w.mom0, &mut w.g0, work);
        for j in 0..d {
            let saved = w.q[j];
            let delta = 1e-7 * (1.0 + saved.abs());
            w.q[j] = saved + delta;
            model.momenta_forces(&w.q, &w.qdot, torque, forces, &mut w.mom1, &mut w.g1, work);
            w.q[j] = saved;
            for i in 0..d {
                w.phi_gv[i * d + j] = (w.mom1[i] - w.mom0[i]) / delta;
                w.g_q[i * d + j] = (w.g1[i] - w.g0[i]) / delta;
            }
            let saved = w.qdot[j];
            let delta = 1e-7 * (1.0 + saved.abs());
            w.qdot[j] = saved + delta;
            model.momenta_forces(&w.q, &w.qdot, torque, forces, &mut w.mom1, &mut w.g1, work);
            w.qdot[j] = saved;
            for i in 0..d {
                w.phi_gv[i * d + j] -= (w.g1[i] - w.g0[i]) / delta;
            }
        }
        for row in w
            .phi_gv
            .chunks_exact_mut(d)
            .chain(w.g_q.chunks_exact_mut(d))
        {
            mass_solve(inv_jm, fac, n1, row);
        }
        velocity_iteration_matrix(d, h, &w.identity, &w.phi_gv, &w.g_q, &mut self.scratch);
        if invert_sized(&mut self.scratch, &mut self.inv, s).is_ok()
            && self.inv.iter().all(|x| x.is_finite())
        {
            for r in 0..s {
                for c in 0..s {
                    self.live[c * s + r] = self.inv[r * s + c];
                }
            }
            self.live_valid = true;
        }
    }
}

/// Scale of each block of `y` (see [`blocks`]) for `d` degrees of freedom, at least the
/// smallest positive number.
#[inline(always)]
fn block_scales(y: &[f64], d: usize) -> [f64; BLOCKS] {
    let mut y_scale = [f64::MIN_POSITIVE; BLOCKS];
    for (b, &(lo, hi)) in blocks(d).iter().enumerate() {
        for r in lo..hi {
            y_scale[b] = max_finite(y_scale[b], y[r].abs());
        }
    }
    y_scale
}

/// The simplified-Newton iteration on the stage velocities `w.v` from the start state `y`
/// with the inverse iteration matrix `newton` (column-major), as
/// [`super::fixed`]'s `solve_stages_fixed`; returns the iteration count, `None` if the
/// iteration fails.
#[inline(always)]
fn solve_stages_dynamic(
    model: &ReducedModel,
    forces: &DampingForces,
    step: &Substep,
    y: &[f64],
    newton: &[f64],
    w: &mut DynamicWork,
    work: &mut EvalWorkspace,
) -> Option<usize> {
    let mut last_err = f64::INFINITY;
    let mut iterations = 0;
    while iterations < MAX_ITERATIONS {
        iterations += 1;
        stage_increments(step, w);
        evaluate_stages(model, forces, step, y, w, work, iterations)?;
        stage_residual(step, y, w)?;
        let correction_work = stage_correction(step, newton, w);
        let err = stage_error(step, w)?;
        let mut kinetic = 0.0;
        for ((x, dx), m) in w.v.iter_mut().zip(&w.dv).zip(&w.mom) {
            kinetic += *x * m;
            *x += dx;
        }
        let energy = relative_energy(correction_work, kinetic);
        if stage_solve_converged(err, last_err, energy, step.energy_floor, iterations) {
            return Some(iterations);
        }
        last_err = err;
    }
    None
}

/// Stage increments of q into `w.zq`: Zᵢ = h Σⱼ aᵢⱼ Vⱼ.
#[inline(always)]
fn stage_increments(step: &Substep, w: &mut DynamicWork) {
    let d = w.qi.len();
    for j in 0..d {
        let (v0, v1) = (w.v[j], w.v[d + j]);
        w.zq[j] = step.a00 * v0 + step.a01 * v1;
        w.zq[d + j] = step.a10 * v0 + step.a11 * v1;
    }
}

/// The stage momenta, forces and dissipated power at `Qᵢ = q₀ + Zᵢ` into `w`, and at the
/// first iteration each stage's mass factor; `None` if a mass matrix cannot be factored.
#[inline(always)]
fn evaluate_stages(
    model: &ReducedModel,
    forces: &DampingForces,
    step: &Substep,
    y: &[f64],
    w: &mut DynamicWork,
    work: &mut EvalWorkspace,
    iterations: usize,
) -> Option<()> {
    let d = w.qi.len();
    for i in 0..2 {
        for j in 0..d {
            w.qi[j] = y[j] + w.zq[i * d + j];
        }
        let stage = i * d..(i + 1) * d;
        let (power, mass) = model.momenta_forces(
            &w.qi,
            &w.v[stage.clone()],
            step.torque,
            forces,
            &mut w.mom[stage.clone()],
            &mut w.g[stage],
            work,
        );
        w.diss[i] = power;
        if iterations == 1 {
            w.facs[i].copy_from_slice(mass);
            cholesky_in_place(&mut w.facs[i], d - 1).ok()?;
        }
    }
    Some(())
}

/// The residual `w.res` and the momentum increments `w.zp`, as the fixed-size path forms
/// them; `None` if the residual is not finite.
#[inline(always)]
fn stage_residual(step: &Substep, y: &[f64], w: &mut DynamicWork) -> Option<()> {
    let d = w.qi.len();
    let mut total = 0.0;
    for j in 0..d {
        let (g0, g1) = (w.g[j], w.g[d + j]);
        w.zp[j] = step.a00 * g0 + step.a01 * g1;
        w.zp[d + j] = step.a10 * g0 + step.a11 * g1;
        w.res[j] = w.mom[j] - y[d + j] - w.zp[j];
        w.res[d + j] = w.mom[d + j] - y[d + j] - w.zp[d + j];
        total += w.res[j] + w.res[d + j];
    }
    total.is_finite().then_some(())
}

/// The correction `w.dv` = −(I ⊗ M⁻¹) N R and the momentum gap `w.gap` = R + ΔW; returns
/// `Σᵢ ΔWᵢ·ΔVᵢ`, twice the correction's kinetic energy.
#[inline(always)]
fn stage_correction(step: &Substep, newton: &[f64], w: &mut DynamicWork) -> f64 {
    let (d, s) = (w.qi.len(), w.dv.len());
    w.dv.iter_mut().for_each(|x| *x = 0.0);
    for (col, &rc) in newton.chunks_exact(s).zip(&w.res) {
        for (x, a) in w.dv.iter_mut().zip(col) {
            *x -= rc * a;
        }
    }
    for r in 0..s {
        w.gap[r] = w.res[r] + w.dv[r];
    }
    w.dw.copy_from_slice(&w.dv);
    for (stage, fac) in w.dv.chunks_exact_mut(d).zip(&w.facs) {
        mass_solve(step.inv_jm, fac, d - 1, stage);
    }
    w.dw.iter().zip(&w.dv).map(|(a, b)| a * b).sum()
}

/// The block-wise relative size of the stage error, as the fixed-size path measures it;
/// `None` if the error or the correction is not finite.
#[inline(always)]
fn stage_error(step: &Substep, w: &mut DynamicWork) -> Option<f64> {
    let d = w.qi.len();
    let mut dv_sum = 0.0;
    for j in 0..d {
        let (d0, d1) = (w.dv[j], w.dv[d + j]);
        dv_sum += d0 + d1;
        let (e0, e1) = (step.a00 * d0 + step.a01 * d1, step.a10 * d0 + step.a11 * d1);
        w.row_err[j] = max_finite(e0.abs(), e1.abs());
        w.row_inc[j] = max_finite(w.zq[j].abs(), w.zq[d + j].abs());
        w.row_err[d + j] = max_finite(w.res[j].abs(), w.res[d + j].abs());
        w.row_inc[d + j] = max_finite(w.zp[j].abs(), w.zp[d + j].abs());
    }
    let mut err: f64 = 0.0;
    for (b, &(lo, hi)) in blocks(d).iter().enumerate() {
        let (mut num, mut den) = (0.0f64, step.y_scale[b]);
        for r in lo..hi {
            num = max_finite(num, w.row_err[r]);
            den = max_finite(den, w.row_inc[r]);
        }
        err = max_finite(err, num / den);
    }
    (err.is_finite() && dv_sum.is_finite()).then_some(err)
}
