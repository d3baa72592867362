//! A compact bounded Levenberg–Marquardt least-squares solver (Moré's scaling, Nielsen's
//! damping update) over a residual function and its Jacobian.
//!
//! The `levenberg-marquardt` crate is built on nalgebra 0.34 while the project is on 0.35 (two
//! copies of nalgebra whose matrices do not interconvert) and has no bounds; this solver is
//! the ~150 lines the fit needs, tested on problems with known minima and covariances.
//!
//! Minimises `‖r(x)‖²` with `lower ≤ x ≤ upper`: each trial step solves
//! `(JᵀJ + λ D) δ = −Jᵀr`, `D = diag(JᵀJ)` (kept at its running maximum, so the damping is
//! invariant to the scale of each `x`), then is projected onto the box. A step is taken when
//! the actual reduction is a positive fraction of the predicted one.

use nalgebra::{DMatrix, DVector};

/// Stopping rules of [`minimise`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LmOptions {
    /// Most Jacobian evaluations (iterations).
    pub max_iterations: usize,
    /// Converged when an accepted step lowers the cost by less than this fraction.
    pub ftol: f64,
    /// Converged when a step is smaller than `xtol (‖x‖ + xtol)`.
    pub xtol: f64,
    /// Converged when the projected gradient's largest scaled component is below this.
    pub gtol: f64,
}

impl Default for LmOptions {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            ftol: 1e-10,
            xtol: 1e-9,
            gtol: 1e-10,
        }
    }
}

/// Why [`minimise`] stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LmStatus {
    /// The relative cost reduction fell below `ftol`.
    CostConverged,
    /// The step fell below `xtol`.
    StepConverged,
    /// The gradient vanished (below `gtol`).
    GradientConverged,
    /// `max_iterations` Jacobians were used without meeting a stopping rule.
    MaxIterations,
    /// No step lowered the cost even at the largest damping.
    Stalled,
}

impl LmStatus {
    /// Whether the status is a convergence.
    pub fn converged(self) -> bool {
        matches!(
            self,
            LmStatus::CostConverged | LmStatus::StepConverged | LmStatus::GradientConverged
        )
    }

    /// Why the solver stopped, in words.
    pub fn describe(self) -> &'static str {
        match self {
            LmStatus::CostConverged => "the cost stopped decreasing (relative change below ftol)",
            LmStatus::StepConverged => "the step became negligible (below xtol)",
            LmStatus::GradientConverged => "the gradient vanished",
            LmStatus::MaxIterations => "the iteration limit was reached before convergence",
            LmStatus::Stalled => "no step lowered the cost, even with the largest damping",
        }
    }
}

/// The least-squares problem [`minimise`] solves.
pub trait LeastSquares {
    /// The error a failed evaluation returns; a failed trial step counts as an increase of
    /// the cost, a failure at the start point is returned.
    type Error;
    /// Writes `r(x)` into `out` (resized by the implementation).
    ///
    /// # Errors
    /// When `x` cannot be evaluated (e.g. the simulation diverges).
    fn residuals(&mut self, x: &[f64], out: &mut DVector<f64>) -> Result<(), Self::Error>;
    /// Writes `∂r/∂x` at `x` (whose residuals are `r`) into `jac` (`len(r) × len(x)`).
    ///
    /// # Errors
    /// As [`LeastSquares::residuals`].
    fn jacobian(
        &mut self,
        x: &[f64],
        r: &DVector<f64>,
        jac: &mut DMatrix<f64>,
    ) -> Result<(), Self::Error>;
}

/// The result of [`minimise`].
#[derive(Debug, Clone, PartialEq)]
pub struct LmOutcome {
    /// The last accepted point.
    pub x: Vec<f64>,
    /// The residuals there.
    pub residuals: DVector<f64>,
    /// `‖r‖²` there.
    pub cost: f64,
    /// Jacobian evaluations used.
    pub iterations: usize,
    /// Residual evaluations used (trial steps and the start).
    pub evaluations: usize,
    /// Why it stopped.
    pub status: LmStatus,
}

/// Largest damping tried before the solver gives up on a point.
const MAX_LAMBDA: f64 = 1e16;

/// Minimises `‖r(x)‖²` from `x0` inside `[lower, upper]` (see the module docs).
///
/// No Jacobian is formed at the point it stops on a step or cost rule: a caller that needs one
/// there (for a covariance) forms it with the weights it settles on, and a caller that goes on
/// from that point (a longer horizon, new weights) needs a different one.
///
/// # Errors
/// The problem's error if the start point or the Jacobian at an accepted point cannot be
/// evaluated.
///
/// # Panics
/// If `x0`, `lower` and `upper` differ in length.
#[track_caller]
pub fn minimise<P: LeastSquares>(
    problem: &mut P,
    x0: &[f64],
    lower: &[f64],
    upper: &[f64],
    options: &LmOptions,
) -> Result<LmOutcome, P::Error> {
    let n = x0.len();
    assert!(
        lower.len() == n && upper.len() == n,
        "bounds must match x0 in length"
    );
    let clamp = |x: &mut [f64]| {
        for i in 0..n {
            x[i] = x[i].clamp(lower[i], upper[i]);
        }
    };
    let mut x = x0.to_vec();
    clamp(&mut x);
    let mut r = DVector::zeros(0);
    problem.residuals(&x, &mut r)?;
    let mut cost = r.norm_squared();
    let mut jac = DMatrix::zeros(r.len(), n);
    let mut evaluations = 1;
    let mut lambda = 1e-3;
    let mut nu = 2.0;
    let mut diag = DVector::<f64>::zeros(n);
    let mut trial = vec![0.0; n];
    let mut r_trial = DVector::zeros(0);
    let mut iterations = 0;
    let status = loop {
        if iterations == options.max_iterations {
            break LmStatus::MaxIterations;
        }
        problem.jacobian(&x, &r, &mut jac)?;
        iterations += 1;
        let jtj = jac.tr_mul(&jac);
        let g = jac.tr_mul(&r);
        for i in 0..n {
            diag[i] = diag[i].max(jtj[(i, i)]).max(f64::MIN_POSITIVE);
        }
        // Projected gradient: components pushing into an active bound do not count.
        let active: Vec<bool> = (0..n)
            .map(|i| (x[i] <= lower[i] && g[i] > 0.0) || (x[i] >= upper[i] && g[i] < 0.0))
            .collect();
        let gmax = (0..n)
            .filter(|&i| !active[i])
            .map(|i| g[i].abs() / (diag[i].sqrt() * cost.sqrt().max(f64::MIN_POSITIVE)))
            .fold(0.0, f64::max);
        if gmax <= options.gtol || cost == 0.0 {
            break LmStatus::GradientConverged;
        }
        let accepted = loop {
            if lambda > MAX_LAMBDA {
                break None;
            }
            // Components held at a bound the gradient pushes against stay there; the others
            // take the damped Gauss–Newton step of the reduced problem.
            let mut a = jtj.clone();
            let mut rhs = -&g;
            for i in 0..n {
                a[(i, i)] += lambda * diag[i];
                if active[i] {
                    a.row_mut(i).fill(0.0);
                    a.column_mut(i).fill(0.0);
                    a[(i, i)] = 1.0;
                    rhs[i] = 0.0;
                }
            }
            let Some(chol) = a.cholesky() else {
                lambda *= nu;
                nu *= 2.0;
                continue;
            };
            let step = chol.solve(&rhs);
            for i in 0..n {
                trial[i] = x[i] + step[i];
            }
            clamp(&mut trial);
            let delta = DVector::from_fn(n, |i, _| trial[i] - x[i]);
            // Predicted reduction of ‖r‖² for the projected step: −(2gᵀδ + δᵀJᵀJδ).
            let predicted = -(2.0 * g.dot(&delta) + delta.dot(&(&jtj * &delta)));
            evaluations += 1;
            let ok = problem.residuals(&trial, &mut r_trial).is_ok();
            let new_cost = if ok {
                r_trial.norm_squared()
            } else {
                f64::INFINITY
            };
            let rho = if predicted > 0.0 {
                (cost - new_cost) / predicted
            } else {
                -1.0
            };
            if new_cost.is_finite() && rho > 1e-4 {
                lambda *= (1.0_f64 / 3.0).max(1.0 - (2.0 * rho - 1.0).powi(3));
                nu = 2.0;
                break Some((delta, new_cost));
            }
            lambda *= nu;
            nu *= 2.0;
        };
        let Some((delta, new_cost)) = accepted else {
            break LmStatus::Stalled;
        };
        let reduction = (cost - new_cost) / cost.max(f64::MIN_POSITIVE);
        let x_norm = x.iter().map(|v| v * v).sum::<f64>().sqrt();
        x.copy_from_slice(&trial);
        std::mem::swap(&mut r, &mut r_trial);
        cost = new_cost;
        if delta.norm() <= options.xtol * (x_norm + options.xtol) {
            break LmStatus::StepConverged;
        }
        if reduction <= options.ftol {
            break LmStatus::CostConverged;
        }
    };
    Ok(LmOutcome {
        x,
        residuals: r,
        cost,
        iterations,
        evaluations,
        status,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `y = a exp(−b t)` sampled without noise, plus a known perturbation.
    struct Exponential {
        t: Vec<f64>,
        y: Vec<f64>,
    }

    impl LeastSquares for Exponential {
        type Error = ();
        fn residuals(&mut self, x: &[f64], out: &mut DVector<f64>) -> Result<(), ()> {
            *out = DVector::from_fn(self.t.len(), |k, _| {
                x[0] * (-x[1] * self.t[k]).exp() - self.y[k]
            });
            Ok(())
        }
        fn jacobian(
            &mut self,
            x: &[f64],
            _r: &DVector<f64>,
            jac: &mut DMatrix<f64>,
        ) -> Result<(), ()> {
            *jac = DMatrix::from_fn(self.t.len(), 2, |k, j| {
                let e = (-x[1] * self.t[k]).exp();
                if j == 0 { e } else { -x[0] * self.t[k] * e }
            });
            Ok(())
        }
    }

    #[test]
    fn recovers_an_exponential_from_a_far_start() {
        let t: Vec<f64> = (0..50).map(|k| k as f64 * 0.1).collect();
        let y = t.iter().map(|t| 2.5 * (-1.3 * t).exp()).collect();
        let mut p = Exponential { t, y };
        let inf = f64::INFINITY;
        let out = minimise(
            &mut p,
            &[1.0, 0.1],
            &[-inf; 2],
            &[inf; 2],
            &LmOptions::default(),
        )
        .unwrap();
        assert!(out.status.converged(), "{:?}", out.status);
        assert!((out.x[0] - 2.5).abs() < 1e-8, "{:?}", out.x);
        assert!((out.x[1] - 1.3).abs() < 1e-8, "{:?}", out.x);
        assert!(out.cost < 1e-20);
    }

    /// The Rosenbrock function as residuals `(10 (x₂ − x₁²), 1 − x₁)`: minimum at (1, 1).
    struct Rosenbrock;

    impl LeastSquares for Rosenbrock {
        type Error = ();
        fn residuals(&mut self, x: &[f64], out: &mut DVector<f64>) -> Result<(), ()> {
            *out = DVector::from_vec(vec![10.0 * (x[1] - x[0] * x[0]), 1.0 - x[0]]);
            Ok(())
        }
        fn jacobian(
            &mut self,
            x: &[f64],
            _: &DVector<f64>,
            j: &mut DMatrix<f64>,
        ) -> Result<(), ()> {
            *j = DMatrix::from_row_slice(2, 2, &[-20.0 * x[0], 10.0, -1.0, 0.0]);
            Ok(())
        }
    }

    #[test]
    fn solves_rosenbrock_and_respects_a_bound() {
        let inf = f64::INFINITY;
        let free = minimise(
            &mut Rosenbrock,
            &[-1.2, 1.0],
            &[-inf; 2],
            &[inf; 2],
            &LmOptions::default(),
        )
        .unwrap();
        assert!(free.status.converged());
        assert!(
            (free.x[0] - 1.0).abs() < 1e-7 && (free.x[1] - 1.0).abs() < 1e-7,
            "{:?}",
            free.x
        );
        // With x₁ ≤ 0.5 the constrained minimum lies on the bound at x₁ = 0.5, x₂ = 0.25.
        let bound = minimise(
            &mut Rosenbrock,
            &[-1.2, 1.0],
            &[-inf; 2],
            &[0.5, inf],
            &LmOptions::default(),
        )
        .unwrap();
        assert!(bound.status.converged(), "{:?}", bound.status);
        assert_eq!(bound.x[0], 0.5);
        assert!((bound.x[1] - 0.25).abs() < 1e-7, "{:?}", bound.x);
    }

    /// A failing evaluation away from the start is a rejected step, not an error.
    struct FailsBeyond;

    impl LeastSquares for FailsBeyond {
        type Error = &'static str;
        fn residuals(&mut self, x: &[f64], out: &mut DVector<f64>) -> Result<(), &'static str> {
            if x[0] > 3.0 {
                return Err("diverged");
            }
            *out = DVector::from_vec(vec![x[0] - 2.0, 0.1 * (x[0] - 2.0).powi(2)]);
            Ok(())
        }
        fn jacobian(
            &mut self,
            x: &[f64],
            _: &DVector<f64>,
            j: &mut DMatrix<f64>,
        ) -> Result<(), &'static str> {
            *j = DMatrix::from_column_slice(2, 1, &[1.0, 0.2 * (x[0] - 2.0)]);
            Ok(())
        }
    }

    #[test]
    fn failed_trials_shrink_the_step() {
        let out = minimise(
            &mut FailsBeyond,
            &[-50.0],
            &[-1e3],
            &[1e3],
            &LmOptions::default(),
        )
        .unwrap();
        assert!(out.status.converged());
        assert!((out.x[0] - 2.0).abs() < 1e-8, "{:?}", out.x);
    }
}
