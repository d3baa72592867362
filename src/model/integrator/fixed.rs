//! The fast path: the velocity-form sub-step for a number of degrees of freedom known at
//! compile time, on stack arrays with loops of fixed length.

use super::{
    A, C, CUBIC, ENDPOINT_CUBIC, Integrator, MAX_ITERATIONS, REFRESH_ITERATIONS, SQRT3, max_finite,
    stage_solve_converged, velocity_iteration_matrix,
};
use crate::model::linalg::{LdltFixed, invert_fixed};
use crate::model::reduced::{DampingForces, ReducedModel};

impl Integrator {
    /// One Gauss–Legendre sub-step for `D` degrees of freedom known at compile time
    /// (`S = 2D` stage unknowns, `N = D − 2` flexible coordinates, `N1 = N + 1`), solved for
    /// the stage velocities (see the module docs), on stack arrays with loops of fixed length.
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
        let h = self.substep(level);
        let (a00, a01, a10, a11) = (h * A[0][0], h * A[0][1], h * A[1][0], h * A[1][1]);
        let inv_jm = 1.0 / model.arm().motor_inertia;
        let mut q0 = [0.0f64; D];
        let mut p0 = [0.0f64; D];
        q0.copy_from_slice(&y[..D]);
        p0.copy_from_slice(&y[D..]);
        let warm = self.predictor_valid && level == 0;
        // q̇(y₀) is known at the start of a step (the previous step formed it).
        let start_v = warm && self.end_v_valid;
        self.end_v_valid = false;
        // Stage velocities V = [V₁, V₂]: extrapolated by a cubic in t (error O(h⁴)) through
        // q̇(y₀) and three of the previous two sub-steps' stages when q̇(y₀) is known, else
        // through their four stages; from the previous one's stages (the derivative of its
        // collocation polynomial, linear in t) if it is the only one, else both at q̇(y₀).
        let mut v = [0.0f64; S];
        if warm && self.prev2_valid {
            let (older, prev) = (&self.prev2_v[..S], &self.prev_v[..S]);
            let (weights, third, fourth) = if start_v {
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
        } else if warm {
            let prev = &self.prev_v[..S];
            for i in 0..2 {
                let w2 = (1.0 + C[i] - C[0]) / (C[1] - C[0]);
                let w1 = 1.0 - w2;
                for j in 0..D {
                    v[i * D + j] = w1 * prev[j] + w2 * prev[D + j];
                }
            }
        } else {
            let fac = LdltFixed::<N1>::new(model.arm_mass_fixed::<N, N1>(&q0)).ok()?;
            let mut v0 = p0;
            v0[0] *= inv_jm;
            fac.solve(&mut v0[1..]);
            v[..D].copy_from_slice(&v0);
            v[D..].copy_from_slice(&v0);
        }
        // Scale of each block of y₀ (angles, z, their momenta): the floor of the relative size
        // of a stage error.
        const BLOCKS: usize = 4;
        let bounds = [(0, 2), (2, D), (D, D + 2), (D + 2, S)];
        let mut y_scale = [f64::MIN_POSITIVE; BLOCKS];
        for (b, &(lo, hi)) in bounds.iter().enumerate() {
            for r in lo..hi {
                y_scale[b] = max_finite(y_scale[b], y[r].abs());
            }
        }
        let newton = if level == 0 && self.live_valid {
            &self.live[..S * S]
        } else {
            &self.newton[level][..S * S]
        };
        let (cols, _) = newton.as_chunks::<S>();
        // Forces at the last evaluated stages; each stage's mass matrix at the first
        // (predicted) stage values, factored: what its corrections are scaled by.
        let mut g = [0.0f64; S];
        let mut facs = [LdltFixed::<N1> {
            l: [[0.0; N1]; N1],
            inv_d: [0.0; N1],
        }; 2];
        let mut diss = [0.0; 2];
        let mut momentum_gap = [0.0f64; S];
        let mut last_err = f64::INFINITY;
        let mut converged = false;
        let mut iterations = 0;
        while iterations < MAX_ITERATIONS {
            iterations += 1;
            // Stage increments of q: Zᵢ = h Σⱼ aᵢⱼ Vⱼ.
            let mut zq = [0.0f64; S];
            for j in 0..D {
                let (v0, v1) = (v[j], v[D + j]);
                zq[j] = a00 * v0 + a01 * v1;
                zq[D + j] = a10 * v0 + a11 * v1;
            }
            let mut mom = [0.0f64; S];
            for i in 0..2 {
                let mut qi = [0.0f64; D];
                for j in 0..D {
                    qi[j] = q0[j] + zq[i * D + j];
                }
                let (d, m) = model.momenta_forces_fixed::<N, N1>(
                    &qi,
                    &v[i * D..(i + 1) * D],
                    torque,
                    forces,
                    &mut mom[i * D..(i + 1) * D],
                    &mut g[i * D..(i + 1) * D],
                );
                diss[i] = d;
                if iterations == 1 {
                    facs[i] = LdltFixed::<N1>::new(m).ok()?;
                }
            }
            // Rᵢ = M(Qᵢ)Vᵢ − p₀ − h Σⱼ aᵢⱼ g(Qⱼ, Vⱼ), and the momentum increments h Σⱼ aᵢⱼ gⱼ.
            let mut res = [0.0f64; S];
            let mut zp = [0.0f64; S];
            let mut total = 0.0;
            for j in 0..D {
                let (g0, g1) = (g[j], g[D + j]);
                zp[j] = a00 * g0 + a01 * g1;
                zp[D + j] = a10 * g0 + a11 * g1;
                res[j] = mom[j] - p0[j] - zp[j];
                res[D + j] = mom[D + j] - p0[j] - zp[D + j];
                total += res[j] + res[D + j];
            }
            if !total.is_finite() {
                return None;
            }
            // ΔV = −(I ⊗ M⁻¹) N R: N R as a sum of the columns of N scaled by R (vectorises),
            // then each stage's block through the mass factor.
            let mut dv = [0.0f64; S];
            for (col, &rc) in cols.iter().zip(&res) {
                for r in 0..S {
                    dv[r] -= rc * col[r];
                }
            }
            // R + ΔW, ΔW = −N R the correction of the stage momenta: what they miss once
            // corrected, to first order (for p₁ below).
            for r in 0..S {
                momentum_gap[r] = res[r] + dv[r];
            }
            for (stage, fac) in facs.iter().enumerate() {
                let b = &mut dv[stage * D..(stage + 1) * D];
                b[0] *= inv_jm;
                fac.solve(&mut b[1..]);
            }
            // Block-wise relative size of the stage error: for q the correction of Zᵢ it
            // makes, h Σⱼ aᵢⱼ ΔVⱼ; for p the residual (the stage momenta's disagreement).
            // Row r of y first takes the larger of its two stages' (error, increment).
            let mut row_err = [0.0f64; S];
            let mut row_inc = [0.0f64; S];
            let mut dv_sum = 0.0;
            for j in 0..D {
                let (d0, d1) = (dv[j], dv[D + j]);
                dv_sum += d0 + d1;
                let (e0, e1) = (a00 * d0 + a01 * d1, a10 * d0 + a11 * d1);
                row_err[j] = max_finite(e0.abs(), e1.abs());
                row_inc[j] = max_finite(zq[j].abs(), zq[D + j].abs());
                row_err[D + j] = max_finite(res[j].abs(), res[D + j].abs());
                row_inc[D + j] = max_finite(zp[j].abs(), zp[D + j].abs());
            }
            let mut err: f64 = 0.0;
            for (b, &(lo, hi)) in bounds.iter().enumerate() {
                let (mut num, mut den) = (0.0f64, y_scale[b]);
                for r in lo..hi {
                    num = max_finite(num, row_err[r]);
                    den = max_finite(den, row_inc[r]);
                }
                err = max_finite(err, num / den);
            }
            if !(err.is_finite() && dv_sum.is_finite()) {
                return None;
            }
            for r in 0..S {
                v[r] += dv[r];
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
        // q₁ = q₀ + h Σ bᵢ Vᵢ with the last correction applied, so that q₁ carries only the
        // error that correction leaves. p₁ = p₀ + Σ dᵢ (Pᵢ − p₀), d = bᵀA⁻¹ = (−√3, √3), from
        // the corrected stage momenta Pᵢ ≈ M(Qᵢ)Vᵢ + ΔWᵢ = p₀ + h Σⱼ aᵢⱼ gⱼ + Rᵢ + ΔWᵢ:
        // h Σ bᵢ gᵢ at the last evaluated stages plus Σ dᵢ (Rᵢ + ΔWᵢ), so that p₁, too, misses
        // only what the last correction leaves (the forces alone, evaluated before it, miss
        // that correction times hJ). p_θm + p_θ changes by hτ − bm Δθm to round-off: the
        // rest iteration matrix is exact on that linear row.
        let half_h = 0.5 * h;
        for j in 0..D {
            y[j] += half_h * (v[j] + v[D + j]);
            y[D + j] +=
                half_h * (g[j] + g[D + j]) + SQRT3 * (momentum_gap[D + j] - momentum_gap[j]);
        }
        self.prev2_v[..S].copy_from_slice(&self.prev_v[..S]);
        self.prev_v[..S].copy_from_slice(&v);
        self.prev2_valid = warm;
        self.predictor_valid = true;
        if level == 0 && iterations > REFRESH_ITERATIONS {
            self.refresh_fixed::<D, S, N, N1>(model, forces, y, torque, &facs[1]);
            self.refreshed += 1;
        }
        Some((half_h * (diss[0] + diss[1]), iterations))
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
