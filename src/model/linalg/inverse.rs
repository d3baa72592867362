//! Explicit inverses by Gauss–Jordan elimination with partial pivoting, for the integrator's
//! stage iteration matrix (kept as an inverse: applying it is one matrix–vector product per
//! Newton iteration).
//!
//! The compiled iteration-matrix sizes take a fixed-size path (whole rows of compile-time
//! length), built a second time for AVX2 when the CPU has it; both builds run the same source
//! without fused multiply-adds, so their results are bit-identical to the generic path's.

/// [`invert_in_place`], on the fixed-size path for the compiled sizes (AVX2 build when the
/// CPU has it: same source, bit-identical results).
pub(crate) fn invert_sized(a: &mut [f64], out: &mut [f64], n: usize) -> Result<(), usize> {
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
fn invert_avx2(a: &mut [f64], out: &mut [f64], n: usize) -> Result<(), usize> {
    invert_match(a, out, n)
}

/// Dispatch of [`invert_fixed`] on the iteration-matrix sizes `4·dofs` of the compiled sizes.
#[inline(always)]
fn invert_match(a: &mut [f64], out: &mut [f64], n: usize) -> Result<(), usize> {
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
pub(crate) fn invert_fixed<const M: usize>(a: &mut [f64], out: &mut [f64]) -> Result<(), usize> {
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
            return Err(c);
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
    Ok(())
}

/// Inverts the row-major `n × n` matrix `a` into `out` by Gauss–Jordan elimination with
/// partial pivoting (`a` is destroyed). Fails with the column whose pivot is zero or not
/// finite (`a` singular or not finite).
pub(crate) fn invert_in_place(a: &mut [f64], out: &mut [f64], n: usize) -> Result<(), usize> {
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
            return Err(c);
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
    Ok(())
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
