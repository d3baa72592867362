//! The generalized symmetric-definite eigenproblem $K x = \omega^2 M x$ ([`solve_symmetric_definite`]):
//! the one dense eigen-solve of the model, used for the FEM modes of every boundary and for
//! the hub-clamped modes of the reduced model's basis.
//!
//! 1. where a rigid-body mode `r` (`K r = 0`) is known analytically it is deflated exactly:
//!    the other modes are `M`-orthogonal to `r`, so one coordinate is eliminated through the
//!    constraint `rᵀ M x = 0` and the problem is solved on that complement; no zero
//!    eigenvalue is ever searched for with a tolerance;
//! 2. Cholesky `M̃ = L Lᵀ`, symmetric eigen-decomposition of `L⁻¹ K̃ L⁻ᵀ` (faer, QR
//!    algorithm), back-substitution `x = L⁻ᵀ u`, explicit sort by eigenvalue (ascending) and
//!    `M`-normalisation;
//! 3. each eigenvalue is then replaced by the Rayleigh quotient `xᵀK x / xᵀM x` of its
//!    vector: the eigen-solver's absolute error is `≈ ε_mach ‖L⁻¹KL⁻ᵀ‖ = ε_mach ω²_max`, which
//!    for fine meshes is a large relative error on the fundamental, while the Rayleigh
//!    quotient's error is quadratic in the vector's error.
//!
//! The sign of each eigenvector is the one the eigen-solver returns: callers that need a sign
//! fix it themselves (the reduced basis takes a positive tip deflection), and quantities
//! built from `x xᵀ` do not depend on it.
//!
//! Accuracy on the FEM pencils (measured on the uniform cantilever against its exact roots,
//! and on the default arm): rounding adds ≲ 1e-9 (relative) to the fundamental's `ω²` for
//! `N ≤ 80`; beyond, the rounding floor of a dense solve of this pencil,
//! `∝ ε_mach ω²_max/ω²_1 ∝ N⁴`, takes over (≈ 6e-9 at `N = 160`, ≈ 2e-7 at `N = 400`). The
//! residual `‖Kx − ω²Mx‖` is at the backward-stable level `ε_mach (‖K‖ + ω²‖M‖)‖x‖` for
//! every mode.

use faer::diag::Diag;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor as llt_factor;
use faer::linalg::evd::{self, ComputeEigenvectors, SelfAdjointEvdParams};
use faer::linalg::solvers::LltError;
use faer::linalg::{matmul, triangular_solve};
use faer::{Accum, Mat, MatRef, Par};

use crate::model::ModelError;

/// The eigen-pairs of a symmetric-definite pencil `(K, M)`, from [`solve_symmetric_definite`].
#[derive(Debug, Clone)]
pub struct PencilSolution {
    /// Eigenvalues `ω²` (rad²/s² for the arm), ascending; the deflated rigid-body mode, if
    /// any, is not among them.
    pub omega_sq: Vec<f64>,
    /// Eigenvectors, one column per entry of `omega_sq`, `M`-normalised (`xᵢᵀ M xⱼ = δᵢⱼ`).
    pub vectors: Mat<f64>,
}

/// Solves $K x = \omega^2 M x$ for symmetric `stiffness` `K` and symmetric positive definite
/// `mass` `M` (both `n × n`; only their lower triangles are read by the factorisations, the
/// full matrices by the deflation and the Rayleigh quotients).
///
/// If `rigid_body` is `Some(r)`, `r` must satisfy `K r = 0` (a mode of zero frequency known
/// analytically); it is deflated exactly and the `n − 1` other eigen-pairs, all `M`-orthogonal
/// to `r`, are returned. Otherwise all `n` are returned. `K` may be indefinite: negative
/// eigenvalues are returned as they are (never NaN).
///
/// # Errors
/// [`ModelError::NotPositiveDefinite`] if `M` (restricted to the complement of `r`) is not
/// positive definite; [`ModelError::NoConvergence`] if the symmetric eigen-solver fails.
///
/// # Panics
/// If the shapes disagree, or `r` is zero or of the wrong length.
#[track_caller]
pub fn solve_symmetric_definite(
    mass: MatRef<'_, f64>,
    stiffness: MatRef<'_, f64>,
    rigid_body: Option<&[f64]>,
) -> Result<PencilSolution, ModelError> {
    let n = mass.nrows();
    assert!(
        mass.ncols() == n && stiffness.nrows() == n && stiffness.ncols() == n,
        "mass {}×{} and stiffness {}×{} must be square and alike",
        mass.nrows(),
        mass.ncols(),
        stiffness.nrows(),
        stiffness.ncols()
    );
    // Coordinates of the solved problem: x = T y, T = I (no deflation) or the n × (n−1)
    // elimination of coordinate p through cᵀx = 0, c = M r.
    let deflation = rigid_body.map(|r| Deflation::new(mass, r));
    let (m_red, k_red) = match &deflation {
        Some(d) => (d.project(mass), d.project(stiffness)),
        None => (mass.to_owned(), stiffness.to_owned()),
    };
    let nr = m_red.nrows();
    // Cholesky M̃ = L Lᵀ, single-threaded (deterministic, and these sizes gain nothing from
    // threads on a shared machine).
    let mut l = m_red;
    let mut buffer = MemBuffer::new(llt_factor::cholesky_in_place_scratch::<f64>(
        nr,
        Par::Seq,
        Default::default(),
    ));
    llt_factor::cholesky_in_place(
        l.as_mut(),
        Default::default(),
        Par::Seq,
        MemStack::new(&mut buffer),
        Default::default(),
    )
    .map_err(|e| match e {
        LltError::NonPositivePivot { index } => ModelError::NotPositiveDefinite {
            what: "mass matrix",
            pivot: index,
        },
    })?;
    for j in 0..nr {
        for i in 0..j {
            l[(i, j)] = 0.0;
        }
    }
    // A = L⁻¹ K̃ L⁻ᵀ: solve L Z = K̃, then L A = Zᵀ (Zᵀ = K̃ L⁻ᵀ as K̃ is symmetric).
    let mut z = k_red;
    triangular_solve::solve_lower_triangular_in_place(l.as_ref(), z.as_mut(), Par::Seq);
    let mut a = z.transpose().to_owned();
    triangular_solve::solve_lower_triangular_in_place(l.as_ref(), a.as_mut(), Par::Seq);
    let a = Mat::from_fn(nr, nr, |i, j| 0.5 * (a[(i, j)] + a[(j, i)]));
    let (mut u, s) = symmetric_eigen(a.as_ref())?;
    // Back-substitution Y = L⁻ᵀ U.
    triangular_solve::solve_upper_triangular_in_place(l.transpose(), u.as_mut(), Par::Seq);
    // Explicit ascending order (not relying on the solver's), then X = T Y.
    let mut order: Vec<usize> = (0..nr).collect();
    order.sort_by(|&i, &j| s[i].total_cmp(&s[j]));
    let mut x = Mat::<f64>::zeros(n, nr);
    let mut y = vec![0.0; nr];
    let mut col = vec![0.0; n];
    for (c, &j) in order.iter().enumerate() {
        for (i, yi) in y.iter_mut().enumerate() {
            *yi = u[(i, j)];
        }
        match &deflation {
            Some(d) => d.expand(&y, &mut col),
            None => col.copy_from_slice(&y),
        }
        for (i, v) in col.iter().enumerate() {
            x[(i, c)] = *v;
        }
    }
    // Rayleigh quotients ω² = xᵀKx / xᵀMx and M-normalisation.
    let mut kx = Mat::<f64>::zeros(n, nr);
    let mut mx = Mat::<f64>::zeros(n, nr);
    matmul::matmul(
        kx.as_mut(),
        Accum::Replace,
        stiffness,
        x.as_ref(),
        1.0,
        Par::Seq,
    );
    matmul::matmul(mx.as_mut(), Accum::Replace, mass, x.as_ref(), 1.0, Par::Seq);
    let mut omega_sq = Vec::with_capacity(nr);
    for c in 0..nr {
        let (xc, kc, mc) = (x.col(c), kx.col(c), mx.col(c));
        let xk: f64 = (0..n).map(|i| xc[i] * kc[i]).sum();
        let xm: f64 = (0..n).map(|i| xc[i] * mc[i]).sum();
        omega_sq.push(xk / xm);
        let scale = 1.0 / xm.sqrt();
        for i in 0..n {
            x[(i, c)] *= scale;
        }
    }
    // The Rayleigh quotients may reorder nearly equal eigenvalues: keep the output sorted.
    let mut idx: Vec<usize> = (0..nr).collect();
    idx.sort_by(|&i, &j| omega_sq[i].total_cmp(&omega_sq[j]));
    let (omega_sq, vectors) = if idx.iter().enumerate().all(|(a, &b)| a == b) {
        (omega_sq, x)
    } else {
        (
            idx.iter().map(|&i| omega_sq[i]).collect(),
            Mat::from_fn(n, nr, |r, c| x[(r, idx[c])]),
        )
    };
    Ok(PencilSolution { omega_sq, vectors })
}

/// Eigen-decomposition `A = U diag(s) Uᵀ` of the symmetric `A` (lower triangle read) by
/// Householder tridiagonalisation and the implicit QR algorithm, single-threaded.
///
/// faer's default switches to divide and conquer from dimension 128; on the strongly graded
/// FEM problems here (`ω²_max / ω²_min ≈ 10¹⁰`) that path returned eigenvectors with
/// residuals `‖A u − λ u‖` up to `10⁻³ ‖A‖` (faer 0.24), while the QR algorithm keeps them at
/// `≈ 10⁻¹⁵ ‖A‖`. The QR path is therefore forced (recursion threshold `usize::MAX`).
fn symmetric_eigen(a: MatRef<'_, f64>) -> Result<(Mat<f64>, Vec<f64>), ModelError> {
    let n = a.nrows();
    let mut params: SelfAdjointEvdParams = <SelfAdjointEvdParams as faer::Auto<f64>>::auto();
    params.recursion_threshold = usize::MAX;
    let mut u = Mat::<f64>::zeros(n, n);
    let mut s = Diag::<f64>::zeros(n);
    let mut buffer = MemBuffer::new(evd::self_adjoint_evd_scratch::<f64>(
        n,
        ComputeEigenvectors::Yes,
        Par::Seq,
        params.into(),
    ));
    evd::self_adjoint_evd(
        a,
        s.as_mut(),
        Some(u.as_mut()),
        Par::Seq,
        MemStack::new(&mut buffer),
        params.into(),
    )
    .map_err(|_| ModelError::NoConvergence {
        what: "symmetric eigen-decomposition",
    })?;
    let s = s.column_vector();
    Ok((u, (0..n).map(|i| s[i]).collect()))
}

/// The elimination of one coordinate through `cᵀ x = 0`, `c = M r`: `x_p = gᵀ y`,
/// `g_i = −c_i / c_p`, `x_i = y_i` otherwise, `p = argmax |c_i|` so that `|g_i| ≤ 1`.
#[derive(Debug)]
struct Deflation {
    pivot: usize,
    g: Vec<f64>,
}

impl Deflation {
    #[track_caller]
    fn new(mass: MatRef<'_, f64>, r: &[f64]) -> Self {
        let n = mass.nrows();
        assert_eq!(r.len(), n, "rigid-body vector length");
        let c: Vec<f64> = (0..n)
            .map(|i| (0..n).map(|j| mass[(i, j)] * r[j]).sum())
            .collect();
        let pivot = (0..n)
            .max_by(|&i, &j| c[i].abs().total_cmp(&c[j].abs()))
            .unwrap_or(0);
        assert!(
            c[pivot] != 0.0 && c[pivot].is_finite(),
            "rigid-body vector must be nonzero and finite"
        );
        let g = (0..n)
            .filter(|&i| i != pivot)
            .map(|i| -c[i] / c[pivot])
            .collect();
        Self { pivot, g }
    }

    /// Full index of reduced coordinate `i`.
    fn full(&self, i: usize) -> usize {
        if i < self.pivot { i } else { i + 1 }
    }

    /// `Tᵀ A T`: `A_ij + g_i A_pj + A_ip g_j + g_i g_j A_pp` over the kept coordinates.
    fn project(&self, a: MatRef<'_, f64>) -> Mat<f64> {
        let p = self.pivot;
        let m = self.g.len();
        Mat::from_fn(m, m, |i, j| {
            let (fi, fj) = (self.full(i), self.full(j));
            let (gi, gj) = (self.g[i], self.g[j]);
            a[(fi, fj)] + gi * a[(p, fj)] + a[(fi, p)] * gj + gi * gj * a[(p, p)]
        })
    }

    /// `x = T y`.
    fn expand(&self, y: &[f64], x: &mut [f64]) {
        let mut xp = 0.0;
        for (i, (&yi, &gi)) in y.iter().zip(&self.g).enumerate() {
            x[self.full(i)] = yi;
            xp += gi * yi;
        }
        x[self.pivot] = xp;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Relative tolerance for closed-form eigenvalues of small, well-conditioned pencils.
    const SMALL_TOL: f64 = 1e-13;

    fn mat(rows: &[&[f64]]) -> Mat<f64> {
        Mat::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
    }

    #[test]
    fn two_inertias_on_a_spring_have_one_rigid_and_one_elastic_mode() {
        // Free–free two-inertia drive: ω² = k (1/J1 + 1/J2) (e.g. Den Hartog, Mechanical
        // Vibrations, 1956, §1.6); the rigid mode [1, 1] is deflated.
        let (j1, j2, k) = (1.6e-2, 0.68, 50.0);
        let m = mat(&[&[j1, 0.0], &[0.0, j2]]);
        let kk = mat(&[&[k, -k], &[-k, k]]);
        let sol = solve_symmetric_definite(m.as_ref(), kk.as_ref(), Some(&[1.0, 1.0])).unwrap();
        assert_eq!(sol.omega_sq.len(), 1);
        let want = k * (1.0 / j1 + 1.0 / j2);
        assert!((sol.omega_sq[0] / want - 1.0).abs() < SMALL_TOL);
        // The elastic mode keeps the centre of inertia still: J1 x1 + J2 x2 = 0, and is
        // M-normalised.
        let (x1, x2) = (sol.vectors[(0, 0)], sol.vectors[(1, 0)]);
        assert!((j1 * x1 + j2 * x2).abs() < 1e-15);
        assert!((j1 * x1 * x1 + j2 * x2 * x2 - 1.0).abs() < SMALL_TOL);
    }

    #[test]
    fn spring_chain_matches_closed_form() {
        // Fixed–free chain of two unit masses and unit springs: ω² = (3 ∓ √5)/2.
        let m = mat(&[&[1.0, 0.0], &[0.0, 1.0]]);
        let k = mat(&[&[2.0, -1.0], &[-1.0, 1.0]]);
        let sol = solve_symmetric_definite(m.as_ref(), k.as_ref(), None).unwrap();
        let s5 = 5.0_f64.sqrt();
        assert!((sol.omega_sq[0] - (3.0 - s5) / 2.0).abs() < SMALL_TOL);
        assert!((sol.omega_sq[1] - (3.0 + s5) / 2.0).abs() < SMALL_TOL);
    }

    #[test]
    fn indefinite_stiffness_gives_a_negative_eigenvalue_not_nan() {
        // K = diag(−2, 3) with M = diag(1, 2): ω² = −2 and 1.5, both finite.
        let m = mat(&[&[1.0, 0.0], &[0.0, 2.0]]);
        let k = mat(&[&[-2.0, 0.0], &[0.0, 3.0]]);
        let sol = solve_symmetric_definite(m.as_ref(), k.as_ref(), None).unwrap();
        assert!((sol.omega_sq[0] + 2.0).abs() < SMALL_TOL);
        assert!((sol.omega_sq[1] - 1.5).abs() < SMALL_TOL);
        assert!(sol.vectors.col(0).iter().all(|v| v.is_finite()));
    }

    #[test]
    fn a_mass_that_is_not_positive_definite_is_an_error() {
        let m = mat(&[&[1.0, 2.0], &[2.0, 1.0]]);
        let k = mat(&[&[1.0, 0.0], &[0.0, 1.0]]);
        let err = solve_symmetric_definite(m.as_ref(), k.as_ref(), None).unwrap_err();
        assert!(
            matches!(err, ModelError::NotPositiveDefinite { pivot: 1, .. }),
            "{err}"
        );
    }

    /// Deterministic pseudo-random numbers in [-1, 1) (64-bit LCG, Knuth's MMIX constants).
    fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    #[test]
    fn random_definite_pencils_are_solved_to_backward_stability() {
        // Seeded random pairs (M = AAᵀ + n I, K = BBᵀ with a rigid mode r built in by
        // K ← PᵀKP, P = I − r rᵀ/|r|²): residual and M-orthonormality at rounding level,
        // tolerance growing like √n.
        let mut seed = 0x5eed_u64;
        for n in [3, 8, 21] {
            let a = Mat::from_fn(n, n, |_, _| lcg(&mut seed));
            let b = Mat::from_fn(n, n, |_, _| lcg(&mut seed));
            let m = &a * a.transpose() + Mat::<f64>::identity(n, n) * (n as f64);
            let r: Vec<f64> = (0..n).map(|_| lcg(&mut seed)).collect();
            let rr: f64 = r.iter().map(|v| v * v).sum();
            let p = Mat::from_fn(n, n, |i, j| f64::from(u8::from(i == j)) - r[i] * r[j] / rr);
            let k0 = &b * b.transpose();
            let k = p.transpose() * &k0 * &p;
            let k = Mat::from_fn(n, n, |i, j| 0.5 * (k[(i, j)] + k[(j, i)]));
            for rigid in [None, Some(r.as_slice())] {
                let sol = solve_symmetric_definite(m.as_ref(), k.as_ref(), rigid).unwrap();
                let count = if rigid.is_some() { n - 1 } else { n };
                assert_eq!(sol.omega_sq.len(), count);
                assert!(sol.omega_sq.windows(2).all(|w| w[0] <= w[1]));
                let tol = 1e-14 * (n as f64).sqrt() * 10.0;
                let gram = sol.vectors.transpose() * &m * &sol.vectors;
                let kx = &k * &sol.vectors;
                let mx = &m * &sol.vectors;
                let scale = k.norm_l2() + m.norm_l2() * sol.omega_sq[count - 1].abs();
                for c in 0..count {
                    for i in 0..count {
                        let want = f64::from(u8::from(i == c));
                        assert!((gram[(i, c)] - want).abs() < tol, "gram ({i},{c})");
                    }
                    let res = (0..n)
                        .map(|i| (kx[(i, c)] - sol.omega_sq[c] * mx[(i, c)]).powi(2))
                        .sum::<f64>()
                        .sqrt();
                    assert!(res < tol * scale, "n = {n}, mode {c}: residual {res}");
                    if let Some(r) = rigid {
                        // Deflated modes are M-orthogonal to the rigid-body mode.
                        let rm: f64 = (0..n).map(|i| r[i] * mx[(i, c)]).sum();
                        assert!(rm.abs() < tol * scale.sqrt());
                    }
                }
            }
        }
    }
}
