//! Dense routines on the exact solver's 4 × 4 and 6 × 6 stack matrices: an LU solve, an LU
//! determinant and the inertia (negative eigenvalue count) of a symmetric block.

/// Solves `A X = B` for 4×4 `A`, `B` by LU with partial pivoting; `None` if singular.
pub(crate) fn lu_solve4(mut a: [[f64; 4]; 4], mut b: [[f64; 4]; 4]) -> Option<[[f64; 4]; 4]> {
    for c in 0..4 {
        let p = (c..4).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[p][c] == 0.0 || !a[p][c].is_finite() {
            return None;
        }
        a.swap(c, p);
        b.swap(c, p);
        for r in c + 1..4 {
            let f = a[r][c] / a[c][c];
            for k in c..4 {
                a[r][k] -= f * a[c][k];
            }
            for k in 0..4 {
                b[r][k] -= f * b[c][k];
            }
        }
    }
    let mut x = [[0.0; 4]; 4];
    for col in 0..4 {
        for r in (0..4).rev() {
            let mut s = b[r][col];
            for k in r + 1..4 {
                s -= a[r][k] * x[k][col];
            }
            x[r][col] = s / a[r][r];
        }
    }
    Some(x)
}

/// Determinant of the top-left `n×n` block by LU with partial pivoting (destroys `h`).
pub(crate) fn lu_determinant(h: &mut [[f64; 6]; 6], n: usize) -> f64 {
    let mut det = 1.0;
    for c in 0..n {
        let mut p = c;
        for r in c + 1..n {
            if h[r][c].abs() > h[p][c].abs() {
                p = r;
            }
        }
        if h[p][c] == 0.0 {
            return 0.0;
        }
        if p != c {
            h.swap(c, p);
            det = -det;
        }
        det *= h[c][c];
        for r in c + 1..n {
            let f = h[r][c] / h[c][c];
            for k in c + 1..n {
                h[r][k] -= f * h[c][k];
            }
        }
    }
    det
}

/// Number of negative eigenvalues of the symmetric top-left `n×n` block of `d` (destroyed):
/// symmetric scaling (a congruence, so the inertia is kept) then cyclic Jacobi rotations
/// until the Gershgorin discs separate from 0.
pub(crate) fn negative_eigenvalues(d: &mut [[f64; 6]; 6], n: usize) -> usize {
    let mut s = [1.0; 6];
    for i in 0..n {
        let m = d[i][..n].iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        if m > 0.0 {
            s[i] = 1.0 / m.sqrt();
        }
    }
    for i in 0..n {
        for j in 0..n {
            d[i][j] *= s[i] * s[j];
        }
    }
    for _sweep in 0..50 {
        // Stop as soon as no Gershgorin disc contains 0: the discs left of 0 then hold
        // exactly the negative eigenvalues, so the diagonal signs give the inertia.
        let mut separated = true;
        let mut off = 0.0;
        let mut total = 0.0;
        for i in 0..n {
            let mut radius = 0.0;
            for j in 0..n {
                let v = d[i][j] * d[i][j];
                total += v;
                if i != j {
                    off += v;
                    radius += d[i][j].abs();
                }
            }
            separated &= d[i][i].abs() > radius;
        }
        if separated || off <= 1e-30 * total {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                if d[p][q] == 0.0 {
                    continue;
                }
                let theta = (d[q][q] - d[p][p]) / (2.0 * d[p][q]);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let sn = t * c;
                for k in 0..n {
                    let (dkp, dkq) = (d[k][p], d[k][q]);
                    d[k][p] = c * dkp - sn * dkq;
                    d[k][q] = sn * dkp + c * dkq;
                }
                for k in 0..n {
                    let (dpk, dqk) = (d[p][k], d[q][k]);
                    d[p][k] = c * dpk - sn * dqk;
                    d[q][k] = sn * dpk + c * dqk;
                }
            }
        }
    }
    (0..n).filter(|&i| d[i][i] < 0.0).count()
}
