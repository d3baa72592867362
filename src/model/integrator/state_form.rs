//! The `(q, p)` form of the stage solve, kept for the tests: the same Gauss–Legendre
//! collocation equations solved for the stage increments `Zᵢ` of `y = (q, p)`, with the
//! simplified-Newton matrix `I − h (A ⊗ J₀)` of the linearisation at rest and the stages
//! predicted by extrapolating the previous sub-step's collocation polynomial. It converges
//! to the solution the velocity form converges to; the tests check that it does.

use nalgebra::DMatrix;

use super::{A, C, MAX_ITERATIONS, stage_solve_converged, velocity_damping};
use crate::model::reduced::{DampingForces, EvalWorkspace, ReducedModel};

/// The `(q, p)`-form solver at one sub-step size.
pub(super) struct StateForm {
    d: usize,
    h: f64,
    /// Inverted iteration matrix at rest, column-major `(4d)²`.
    newton: Vec<f64>,
    work: EvalWorkspace,
    z: Vec<f64>,
    f: Vec<f64>,
    ys: Vec<f64>,
    res: Vec<f64>,
    dz: Vec<f64>,
    prev_z: Vec<f64>,
    prev_inc: Vec<f64>,
    warm: bool,
}

impl StateForm {
    /// The solver for `model` with `forces` at the sub-step `h` (s).
    pub(super) fn new(model: &ReducedModel, forces: &DampingForces, h: f64) -> Self {
        let d = model.dofs();
        let s = 2 * d;
        let (m0, k0) = model.linearised(0.0);
        let dv = velocity_damping(forces, d);
        let minv = m0.cholesky().expect("mass matrix at rest").inverse();
        let mut jac = DMatrix::<f64>::zeros(s, s);
        jac.view_mut((0, d), (d, d)).copy_from(&minv);
        jac.view_mut((d, 0), (d, d)).copy_from(&(-&k0));
        jac.view_mut((d, d), (d, d)).copy_from(&(-(&dv * &minv)));
        let mut it = DMatrix::<f64>::identity(2 * s, 2 * s);
        for i in 0..2 {
            for j in 0..2 {
                let block = -h * A[i][j] * &jac;
                let mut v = it.view_mut((i * s, j * s), (s, s));
                v += block;
            }
        }
        let inv = it.lu().try_inverse().expect("iteration matrix");
        Self {
            d,
            h,
            newton: inv.as_slice().to_vec(),
            work: model.workspace(),
            z: vec![0.0; 2 * s],
            f: vec![0.0; 2 * s],
            ys: vec![0.0; s],
            res: vec![0.0; 2 * s],
            dz: vec![0.0; 2 * s],
            prev_z: vec![0.0; 2 * s],
            prev_inc: vec![0.0; s],
            warm: false,
        }
    }

    /// One sub-step of `y` under `torque`; the iteration count, `None` if it fails.
    pub(super) fn substep(
        &mut self,
        model: &ReducedModel,
        forces: &DampingForces,
        y: &mut [f64],
        torque: f64,
    ) -> Option<usize> {
        let (d, h) = (self.d, self.h);
        let s = 2 * d;
        if self.warm {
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
        let mut last_err = f64::INFINITY;
        for iterations in 1..=MAX_ITERATIONS {
            for i in 0..2 {
                for j in 0..s {
                    self.ys[j] = y[j] + self.z[i * s + j];
                }
                let (q, p) = self.ys.split_at(d);
                let (fq, fp) = self.f[i * s..(i + 1) * s].split_at_mut(d);
                model.derivatives(q, p, torque, forces, fq, fp, &mut self.work)?;
            }
            for i in 0..2 {
                for j in 0..s {
                    self.res[i * s + j] =
                        -self.z[i * s + j] + h * (A[i][0] * self.f[j] + A[i][1] * self.f[s + j]);
                }
            }
            self.dz.iter_mut().for_each(|v| *v = 0.0);
            for (col, &rc) in self.newton.chunks_exact(2 * s).zip(&self.res) {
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
            if stage_solve_converged(err, last_err, f64::INFINITY, 0.0, iterations) {
                // y₁ = y₀ + h Σ bᵢ F(Yᵢ), F at the last evaluated stages.
                for j in 0..s {
                    let inc = 0.5 * h * (self.f[j] + self.f[s + j]);
                    self.prev_inc[j] = inc;
                    y[j] += inc;
                }
                self.prev_z.copy_from_slice(&self.z);
                self.warm = true;
                return Some(iterations);
            }
            last_err = err;
        }
        None
    }
}
