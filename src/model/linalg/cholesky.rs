//! Symmetric positive definite factorisations of the small dense matrices of the equations of
//! motion: `L Lᵀ` on row-major slices of run-time size, `L D Lᵀ` on stack arrays of
//! compile-time size, and the pivot diagnosis for nalgebra's Cholesky.
//!
//! They are written out rather than taken from a library because they sit on the integrator's
//! per-step path: no allocation, no dispatch, a fixed operation order (so the results are
//! bit-reproducible), and they report the failing pivot.

use nalgebra::DMatrix;

/// In-place Cholesky `a = LLᵀ` of a row-major `n × n` SPD matrix (lower triangle written).
/// Fails with the index of the first non-positive or non-finite pivot.
#[inline]
pub(crate) fn cholesky_in_place(a: &mut [f64], n: usize) -> Result<(), usize> {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if !(d > 0.0 && d.is_finite()) {
            return Err(j);
        }
        let djj = d.sqrt();
        a[j * n + j] = djj;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / djj;
        }
    }
    Ok(())
}

/// Solves `LLᵀ x = b` in place with the factor from [`cholesky_in_place`].
#[inline]
pub(crate) fn cholesky_solve(l: &[f64], n: usize, b: &mut [f64]) {
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i * n + k] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= l[k * n + i] * b[k];
        }
        b[i] = s / l[i * n + i];
    }
}

/// Factor `A = L D Lᵀ` (`L` unit lower triangular, `D` diagonal) of a symmetric positive
/// definite matrix of compile-time size `M`, with the reciprocals of `D`. Against Cholesky's
/// `L Lᵀ` it has no square root, one reciprocal per column, and no multiplication on the
/// dependent chain of either triangular solve: the factorisation and the solves are chains of
/// dependent operations at these sizes, so their latency is their cost.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LdltFixed<const M: usize> {
    /// `L` below the diagonal (the diagonal and upper triangle hold whatever `A` had there).
    pub(crate) l: [[f64; M]; M],
    /// `1 / Dᵢ`.
    pub(crate) inv_d: [f64; M],
}

impl<const M: usize> LdltFixed<M> {
    /// Factors `a`; fails with the index `j` of the first non-positive or non-finite pivot
    /// `Dⱼ` (`a` is then not positive definite, or not finite).
    #[inline(always)]
    pub(crate) fn new(mut a: [[f64; M]; M]) -> Result<Self, usize> {
        let mut d = [0.0f64; M];
        let mut inv_d = [0.0f64; M];
        for j in 0..M {
            // w = row j of L scaled by D, the common factor of this column's updates.
            let mut w = [0.0f64; M];
            let mut dj = a[j][j];
            for k in 0..j {
                w[k] = a[j][k] * d[k];
                dj -= a[j][k] * w[k];
            }
            if !(dj > 0.0 && dj.is_finite()) {
                return Err(j);
            }
            let r = 1.0 / dj;
            d[j] = dj;
            inv_d[j] = r;
            for i in j + 1..M {
                let mut s = a[i][j];
                for k in 0..j {
                    s -= a[i][k] * w[k];
                }
                a[i][j] = s * r;
            }
        }
        Ok(Self { l: a, inv_d })
    }

    /// Overwrites `b` with `A⁻¹ b`.
    #[inline(always)]
    pub(crate) fn solve(&self, b: &mut [f64]) {
        let (l, inv_d) = (&self.l, &self.inv_d);
        let b = &mut b[..M];
        for i in 1..M {
            let mut s = b[i];
            for k in 0..i {
                s -= l[i][k] * b[k];
            }
            b[i] = s;
        }
        for i in 0..M {
            b[i] *= inv_d[i];
        }
        for i in (0..M - 1).rev() {
            let mut s = b[i];
            for k in i + 1..M {
                s -= l[k][i] * b[k];
            }
            b[i] = s;
        }
    }
}

/// Solves `A x = b` in place for a symmetric positive definite `A` of compile-time size `M`
/// by its `L D Lᵀ` factorisation. Fails with the index of the first non-positive or
/// non-finite pivot.
#[inline(always)]
pub(crate) fn ldlt_solve_fixed<const M: usize>(
    a: &[[f64; M]; M],
    b: &mut [f64; M],
) -> Result<(), usize> {
    LdltFixed::new(*a)?.solve(b);
    Ok(())
}

/// Index of the first non-positive pivot of a plain Cholesky of `m` (for the errors of
/// nalgebra's Cholesky, which does not report it).
pub(crate) fn first_bad_pivot(m: &DMatrix<f64>) -> usize {
    let n = m.nrows();
    let mut l = DMatrix::<f64>::zeros(n, n);
    for j in 0..n {
        let mut d = m[(j, j)];
        for k in 0..j {
            d -= l[(j, k)] * l[(j, k)];
        }
        if d.is_nan() || d <= 0.0 {
            return j;
        }
        l[(j, j)] = d.sqrt();
        for i in j + 1..n {
            let mut s = m[(i, j)];
            for k in 0..j {
                s -= l[(i, k)] * l[(j, k)];
            }
            l[(i, j)] = s / l[(j, j)];
        }
    }
    n
}

#[cfg(test)]
mod tests {
    use nalgebra::{DMatrix, DVector};

    use super::*;

    #[test]
    fn ldlt_solves_and_rejects_what_is_not_positive_definite() {
        // A = B Bᵀ + I, well away from singular; the solve against nalgebra's Cholesky.
        let b = [
            [1.0, 0.3, -0.2, 0.5, 0.1],
            [0.2, 2.0, 0.4, -0.3, 0.6],
            [-0.5, 0.1, 1.5, 0.2, -0.4],
            [0.3, -0.6, 0.2, 0.8, 0.3],
            [0.1, 0.4, -0.3, 0.2, 1.2],
        ];
        let mut a = [[0.0f64; 5]; 5];
        for i in 0..5 {
            for j in 0..5 {
                a[i][j] =
                    (0..5).map(|k| b[i][k] * b[j][k]).sum::<f64>() + f64::from(u8::from(i == j));
            }
        }
        let rhs = [1.0, -2.0, 0.5, 3.0, -1.5];
        let mut x = rhs;
        LdltFixed::new(a).unwrap().solve(&mut x);
        let am = DMatrix::from_fn(5, 5, |i, j| a[i][j]);
        let want = am
            .cholesky()
            .unwrap()
            .solve(&DVector::from_column_slice(&rhs));
        for i in 0..5 {
            assert!(
                (x[i] - want[i]).abs() < 1e-13 * want.amax(),
                "{i}: {} vs {}",
                x[i],
                want[i]
            );
        }
        // Indefinite (a negative eigenvalue), singular, and non-finite matrices are refused.
        let mut indefinite = a;
        indefinite[2][2] = -1.0;
        // Each refusal names the pivot that failed.
        assert_eq!(LdltFixed::new(indefinite).err(), Some(2));
        let singular = [[1.0f64; 5]; 5];
        assert_eq!(LdltFixed::new(singular).err(), Some(1));
        let mut nan = a;
        nan[4][4] = f64::NAN;
        assert_eq!(LdltFixed::new(nan).err(), Some(4));
    }
}
