//! The fast path: the velocity-form sub-step for a number of degrees of freedom known at
//! compile time, on stack arrays with loops of fixed length.

use super::{
    BLOCKS, C, CUBIC, ENDPOINT_CUBIC, Integrator, MAX_ITERATIONS, REFRESH_ITERATIONS, SQRT3,
    Substep, blocks, max_finite, relative_energy, stage_solve_converged, velocity_iteration_matrix,
};
use crate::model::linalg::{LdltFixed, invert_fixed};
use crate::model::reduced::{DampingForces, ReducedModel};

/// The stages of a sub-step as the stage iteration leaves them.
struct Stages<const S: usize, const N1: usize> {
    /// Stage velocities `V = [V₁, V₂]`, with the last correction applied.
    v: [f64; S],
    /// Forces `g(Qᵢ, Vᵢ)` at the last evaluated stages.
    g: [f64; S],
    /// `R + ΔW`, `ΔW = −N R` the last correction of the stage momenta: what they miss once
    /// corrected, to first order.
    gap: [f64; S],
    /// Each stage's arm mass matrix at the first (predicted) stage values, factored: what
    /// its corrections are scaled by.
    facs: [LdltFixed<N1>; 2],
    /// Dissipated power at the last evaluated stages.
    diss: [f64; 2],
}

impl Integrator {
    /// One Gauss–Legendre sub-step for `D` degrees of freedom known at compile time
    /// (`S = 2D` stage unknowns, `N = D − 2` flexible coordinates, `N1 = N + 1`), solved for
    /// the stage velocities (see the module docs), on stack arrays with loops of fixed length:
    /// the predictor, the simplified-Newton stage iteration, and the update of `y` (which may
    /// refresh the iteration matrix).
    #[inline(always)]
    pub(super) fn substep_fixed<const D: usize, const S: usize, const N: usize, const N1: usize>(
        &mut self,
        model: &ReducedModel,
        forces: &DampingForces,
        y: &mut [f64],
        torque: f64,
        level: usize,
    ) -> Option<(f64, usize)> {
        debug_assert!(D == self.dofs && S == 2 * D && N + 2 == D && N1 == N + 1);
        let y: &mut [f64; S] = y.try_into().ok()?;
        let step = self.start_substep(model, torque, level, block_scales::<D, S>(y));
        let mut q0 = [0.0f64; D];
        let mut p0 = [0.0f64; D];
        q0.copy_from_slice(&y[..D]);
        p0.copy_from_slice(&y[D..]);
        let mut stages = Stages {
            v: self.predict_fixed::<D, S, N, N1>(model, &step, &q0, &p0)?,
            g: [0.0; S],
            gap: [0.0; S],
            facs: [LdltFixed::<N1> {
                l: [[0.0; N1]; N1],
                inv_d: [0.0; N1],
            }; 2],
            diss: [0.0; 2],
        };
        let newton = if level == 0 && self.live_valid {
            &self.live[..S * S]
        } else {
            &self.newton[level][..S * S]
        };
        let (cols, _) = newton.as_chunks::<S>();
        let iterations =
            solve_stages_fixed::<D, S, N, N1>(model, forces, &step, (&q0, &p0), cols, &mut stages)?;
        Some(self.accept_fixed::<D, S, N, N1>(model, forces, y, &step, &stages, iterations))
    }

    /// The predicted stage velocities `V = [V₁, V₂]`: extrapolated by a cubic in t (error
    /// O(h⁴)) through q̇(y₀) and three of the previous two sub-steps' stages when q̇(y₀) is
    /// known, else through their four stages; from the previous one's stages (the derivative
    /// of its collocation polynomial, linear in t) if it is the only one, else both at q̇(y₀).
    /// `None` if the mass matrix at `q0` cannot be factored.
    #[inline(always)]
    fn predict_fixed<const D: usize, const S: usize, const N: usize, const N1: usize>(
        &self,
        model: &ReducedModel,
        step: &Substep,
        q0: &[f64; D],
        p0: &[f64; D],
    ) -> Option<[f64; S]> {
        let mut v = [0.0f64; S];
        if step.warm && self.prev2_valid {
            let (older, prev) = (&self.prev2_v[..S], &self.prev_v[..S]);
            let (weights, third, fourth) = if step.start_v {
                (&ENDPOINT_CUBIC, &prev[D..], &self.end_v[..D])
            } else {
                (&CUBIC, &prev[..D], &prev[D..])
            };
            for (i, w) in weights.iter().enumerate() {
                for j in 0..D {
                    v[i * D + j] =
                        w[0] * older[j] + w[1] * older[D + j] + w[2] * third[j] + w[3] * fourth[j];
                }
            }
        } else if step.warm {
            let prev = &self.prev_v[..S];
            for i in 0..2 {
                let w2 = (1.0 + C[i] - C[0]) / (C[1] - C[0]);
                let w1 = 1.0 - w2;
                for j in 0..D {
                    v[i * D + j] = w1 * prev[j] + w2 * prev[D + j];
                }
            }
        } else {
            let fac = LdltFixed::<N1>::new(model.arm_mass_fixed::<N, N1>(q0)).ok()?;
            let mut v0 = *p0;
            v0[0] *= step.inv_jm;
            fac.solve(&mut v0[1..]);
            v[..D].copy_from_slice(&v0);
            v[D..].copy_from_slice(&v0);
        }
        Some(v)
    }

    /// The update of `y` from the converged stages, and the predictor's history. q₁ = q₀ +
    /// h Σ bᵢ Vᵢ with the last correction applied, so that q₁ carries only the error that
    /// correction leaves. p₁ = p₀ + Σ dᵢ (Pᵢ − p₀), d = bᵀA⁻¹ = (−√3, √3), from the corrected
    /// stage momenta Pᵢ ≈ M(Qᵢ)Vᵢ + ΔWᵢ = p₀ + h Σⱼ aᵢⱼ gⱼ + Rᵢ + ΔWᵢ: h Σ bᵢ gᵢ at the last
    /// evaluated stages plus Σ dᵢ (Rᵢ + ΔWᵢ), so that p₁, too, misses only what the last
    /// correction leaves (the forces alone, evaluated before it, miss that correction times
    /// hJ). p_θm + p_θ changes by hτ − bm Δθm to round-off: the rest iteration matrix is
    /// exact on that linear row. A slow solve at level 0 re-forms the iteration matrix at the
    /// new state. Returns the dissipated energy and the iteration count.
    #[inline(always)]
    fn accept_fixed<const D: usize, const S: usize, const N: usize, const N1: usize>(
        &mut self,
        model: &ReducedModel,
        forces: &DampingForces,
        y: &mut [f64; S],
        step: &Substep,
        stages: &Stages<S, N1>,
        iterations: usize,
    ) -> (f64, usize) {
        let (v, g, gap) = (&stages.v, &stages.g, &stages.gap);
        let half_h = 0.5 * step.h;
        for j in 0..D {
            y[j] += half_h * (v[j] + v[D + j]);
            y[D + j] += half_h * (g[j] + g[D + j]) + SQRT3 * (gap[D + j] - gap[j]);
        }
        self.prev2_v[..S].copy_from_slice(&self.prev_v[..S]);
        self.prev_v[..S].copy_from_slice(v);
        self.prev2_valid = step.warm;
        self.predictor_valid = true;
        if step.level == 0 && iterations > REFRESH_ITERATIONS {
            self.refresh_fixed::<D, S, N, N1>(model, forces, y, step.torque, &stages.facs[1]);
            self.refreshed += 1;
        }
        (half_h * (stages.diss[0] + stages.diss[1]), iterations)
    }

    /// Re-forms the level-0 velocity-form iteration matrix at the state `y` (see the module
    /// docs) from finite differences of the momenta and forces, scaled by the mass factor
    /// `fac` the corrections will be scaled by; leaves the rest matrix in use if the state
    /// cannot be evaluated.
    #[inline(always)]
    pub(super) fn refresh_fixed<const D: usize, const S: usize, const N: usize, const N1: usize>(
        &mut self,
        model: &ReducedModel,
        forces: &DampingForces,
        y: &[f64; S],
        torque: f64,
        fac: &LdltFixed<N1>,
    ) {
        self.live_valid = false;
        let inv_jm = 1.0 / model.arm().motor_inertia;
        let mut q = [0.0f64; D];
        let mut v = [0.0f64; D];
        q.copy_from_slice(&y[..D]);
        v.copy_from_slice(&y[D..]);
        v[0] *= inv_jm;
        fac.solve(&mut v[1..]);
        let (mut mom, mut g) = ([0.0f64; D], [0.0f64; D]);
        model.momenta_forces_fixed::<N, N1>(&q, &v, torque, forces, &mut mom, &mut g);
        // ∂(M q̇, ṗ)/∂q and ∂ṗ/∂q̇ by columns, row-major D × D: Φq − gv and gq.
        let mut phi_gv = [[0.0f64; D]; D];
        let mut g_q = [[0.0f64; D]; D];
        let (mut m1, mut g1) = ([0.0f64; D], [0.0f64; D]);
        for j in 0..D {
            let saved = q[j];
            let delta = 1e-7 * (1.0 + saved.abs());
            q[j] = saved + delta;
            model.momenta_forces_fixed::<N, N1>(&q, &v, torque, forces, &mut m1, &mut g1);
            q[j] = saved;
            for i in 0..D {
                phi_gv[i][j] = (m1[i] - mom[i]) / delta;
                g_q[i][j] = (g1[i] - g[i]) / delta;
            }
            let saved = v[j];
            let delta = 1e-7 * (1.0 + saved.abs());
            v[j] = saved + delta;
            model.momenta_forces_fixed::<N, N1>(&q, &v, torque, forces, &mut m1, &mut g1);
            v[j] = saved;
            for i in 0..D {
                phi_gv[i][j] -= (g1[i] - g[i]) / delta;
            }
        }
        // Right-multiplied by M⁻¹ (M symmetric: each row through the factor).
        for row in phi_gv.iter_mut().chain(g_q.iter_mut()) {
            row[0] *= inv_jm;
            fac.solve(&mut row[1..]);
        }
        let mut identity = [[0.0f64; D]; D];
        for (i, row) in identity.iter_mut().enumerate() {
            row[i] = 1.0;
        }
        let h = self.substep(0);
        let (flat, inv) = (&mut self.scratch[..S * S], &mut self.inv[..S * S]);
        velocity_iteration_matrix(
            D,
            h,
            identity.as_flattened(),
            phi_gv.as_flattened(),
            g_q.as_flattened(),
            flat,
        );
        if invert_fixed::<S>(flat, inv).is_ok() && inv.iter().all(|x| x.is_finite()) {
            for r in 0..S {
                for c in 0..S {
                    self.live[c * S + r] = inv[r * S + c];
                }
            }
            self.live_valid = true;
        }
    }
}

/// Scale of each block of `y` (see [`blocks`]), at least the smallest positive number.
#[inline(always)]
fn block_scales<const D: usize, const S: usize>(y: &[f64; S]) -> [f64; BLOCKS] {
    let mut y_scale = [f64::MIN_POSITIVE; BLOCKS];
    for (b, &(lo, hi)) in blocks(D).iter().enumerate() {
        for r in lo..hi {
            y_scale[b] = max_finite(y_scale[b], y[r].abs());
        }
    }
    y_scale
}

/// The simplified-Newton iteration on the stage velocities `stages.v` from the start state
/// `(q0, p0)` with the inverse iteration matrix `newton` (by columns), until the stopping
/// rule holds; returns the iteration count, `None` if the iteration fails.
#[inline(always)]
fn solve_stages_fixed<const D: usize, const S: usize, const N: usize, const N1: usize>(
    model: &ReducedModel,
    forces: &DampingForces,
    step: &Substep,
    (q0, p0): (&[f64; D], &[f64; D]),
    newton: &[[f64; S]],
    stages: &mut Stages<S, N1>,
) -> Option<usize> {
    let mut last_err = f64::INFINITY;
    let mut iterations = 0;
    while iterations < MAX_ITERATIONS {
        iterations += 1;
        let zq = stage_increments::<D, S>(step, &stages.v);
        let mom = evaluate_stages::<D, S, N, N1>(model, forces, step, q0, &zq, stages, iterations)?;
        let (res, zp) = stage_residual::<D, S>(step, p0, &mom, &stages.g)?;
        let (dv, work) = stage_correction::<D, S, N1>(step, newton, &res, stages);
        let err = stage_error::<D, S>(step, &dv, &zq, &zp, &res)?;
        let mut kinetic = 0.0;
        for r in 0..S {
            kinetic += stages.v[r] * mom[r];
            stages.v[r] += dv[r];
        }
        let energy = relative_energy(work, kinetic);
        if stage_solve_converged(err, last_err, energy, step.energy_floor, iterations) {
            return Some(iterations);
        }
        last_err = err;
    }
    None
}

/// Stage increments of q: Zᵢ = h Σⱼ aᵢⱼ Vⱼ.
#[inline(always)]
fn stage_increments<const D: usize, const S: usize>(step: &Substep, v: &[f64; S]) -> [f64; S] {
    let mut zq = [0.0f64; S];
    for j in 0..D {
        let (v0, v1) = (v[j], v[D + j]);
        zq[j] = step.a00 * v0 + step.a01 * v1;
        zq[D + j] = step.a10 * v0 + step.a11 * v1;
    }
    zq
}

/// The stage momenta `M(Qᵢ)Vᵢ` at `Qᵢ = q0 + Zᵢ`; the forces and the dissipated power into
/// `stages`, and at the first iteration each stage's mass factor. `None` if a mass matrix
/// cannot be factored.
#[inline(always)]
fn evaluate_stages<const D: usize, const S: usize, const N: usize, const N1: usize>(
    model: &ReducedModel,
    forces: &DampingForces,
    step: &Substep,
    q0: &[f64; D],
    zq: &[f64; S],
    stages: &mut Stages<S, N1>,
    iterations: usize,
) -> Option<[f64; S]> {
    let mut mom = [0.0f64; S];
    for i in 0..2 {
        let mut qi = [0.0f64; D];
        for j in 0..D {
            qi[j] = q0[j] + zq[i * D + j];
        }
        let (d, m) = model.momenta_forces_fixed::<N, N1>(
            &qi,
            &stages.v[i * D..(i + 1) * D],
            step.torque,
            forces,
            &mut mom[i * D..(i + 1) * D],
            &mut stages.g[i * D..(i + 1) * D],
        );
        stages.diss[i] = d;
        if iterations == 1 {
            stages.facs[i] = LdltFixed::<N1>::new(m).ok()?;
        }
    }
    Some(mom)
}

/// Rᵢ = M(Qᵢ)Vᵢ − p₀ − h Σⱼ aᵢⱼ g(Qⱼ, Vⱼ), and the momentum increments h Σⱼ aᵢⱼ gⱼ; `None`
/// if the residual is not finite.
#[inline(always)]
fn stage_residual<const D: usize, const S: usize>(
    step: &Substep,
    p0: &[f64; D],
    mom: &[f64; S],
    g: &[f64; S],
) -> Option<([f64; S], [f64; S])> {
    let mut res = [0.0f64; S];
    let mut zp = [0.0f64; S];
    let mut total = 0.0;
    for j in 0..D {
        let (g0, g1) = (g[j], g[D + j]);
        zp[j] = step.a00 * g0 + step.a01 * g1;
        zp[D + j] = step.a10 * g0 + step.a11 * g1;
        res[j] = mom[j] - p0[j] - zp[j];
        res[D + j] = mom[D + j] - p0[j] - zp[D + j];
        total += res[j] + res[D + j];
    }
    total.is_finite().then_some((res, zp))
}

/// ΔV = −(I ⊗ M⁻¹) N R: N R as a sum of the columns of N scaled by R (vectorises), then
/// each stage's block through the mass factor; the momentum gap R + ΔW into `stages` (for
/// p₁). Also returns `Σᵢ ΔWᵢ·ΔVᵢ = Σᵢ ΔVᵢᵀ M ΔVᵢ`, twice the kinetic energy of the
/// correction.
#[inline(always)]
fn stage_correction<const D: usize, const S: usize, const N1: usize>(
    step: &Substep,
    newton: &[[f64; S]],
    res: &[f64; S],
    stages: &mut Stages<S, N1>,
) -> ([f64; S], f64) {
    let mut dv = [0.0f64; S];
    for (col, &rc) in newton.iter().zip(res) {
        for r in 0..S {
            dv[r] -= rc * col[r];
        }
    }
    let dw = dv;
    for r in 0..S {
        stages.gap[r] = res[r] + dv[r];
    }
    for (stage, fac) in stages.facs.iter().enumerate() {
        let b = &mut dv[stage * D..(stage + 1) * D];
        b[0] *= step.inv_jm;
        fac.solve(&mut b[1..]);
    }
    let mut work = 0.0;
    for r in 0..S {
        work += dw[r] * dv[r];
    }
    (dv, work)
}

/// Block-wise relative size of the stage error: for q the correction of Zᵢ that `dv` makes,
/// h Σⱼ aᵢⱼ ΔVⱼ; for p the residual (the stage momenta's disagreement). Row r of y first
/// takes the larger of its two stages' (error, increment). `None` if the error or the
/// correction is not finite.
#[inline(always)]
fn stage_error<const D: usize, const S: usize>(
    step: &Substep,
    dv: &[f64; S],
    zq: &[f64; S],
    zp: &[f64; S],
    res: &[f64; S],
) -> Option<f64> {
    let mut row_err = [0.0f64; S];
    let mut row_inc = [0.0f64; S];
    let mut dv_sum = 0.0;
    for j in 0..D {
        let (d0, d1) = (dv[j], dv[D + j]);
        dv_sum += d0 + d1;
        let (e0, e1) = (step.a00 * d0 + step.a01 * d1, step.a10 * d0 + step.a11 * d1);
        row_err[j] = max_finite(e0.abs(), e1.abs());
        row_inc[j] = max_finite(zq[j].abs(), zq[D + j].abs());
        row_err[D + j] = max_finite(res[j].abs(), res[D + j].abs());
        row_inc[D + j] = max_finite(zp[j].abs(), zp[D + j].abs());
    }
    let mut err: f64 = 0.0;
    for (b, &(lo, hi)) in blocks(D).iter().enumerate() {
        let (mut num, mut den) = (0.0f64, step.y_scale[b]);
        for r in lo..hi {
            num = max_finite(num, row_err[r]);
            den = max_finite(den, row_inc[r]);
        }
        err = max_finite(err, num / den);
    }
    (err.is_finite() && dv_sum.is_finite()).then_some(err)
}
