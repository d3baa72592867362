//! The model's constant tensors on a basis, integrated once over the assembled link by
//! Gauss quadrature (module docs of [`super`]), and the hub-clamped link modes for damping.

use nalgebra::DMatrix;

use super::fixed::quartic_pair_tables;
use super::*;

/// The integrals of the basis over the link and its payload, from which the model's tensors
/// are formed (module docs of [`super`]).
struct BasisIntegrals {
    /// `Mw = ∫ρψψᵀ + mp ψ(L)ψ(L)ᵀ` (n²).
    mw: Vec<f64>,
    /// `∫ρψψᵀ`, the link alone (n²).
    mrho: Vec<f64>,
    /// `G = ∫ρ(R+s)A + mp(R+L)A(L)` (n²).
    g: Vec<f64>,
    /// `Kz = ∫EI ψ''ψ''ᵀ` (n²).
    kz: Vec<f64>,
    /// `c = ∫ρ(R+s)ψ + mp(R+L)ψ(L) + Jp ψ'(L)` (n).
    c: Vec<f64>,
    /// `C3_ijk = ∫ρA_ijψ_k + mp A_ij(L)ψ_k(L)` (n³).
    c3: Vec<f64>,
    /// `Q4_ijkl = ∫ρA_ijA_kl + mp A_ij(L)A_kl(L)` (n⁴).
    q4: Vec<f64>,
    /// `ψ(L)`, `ψ'(L)` (n each) and `A(L)` (n²).
    tip_w: Vec<f64>,
    tip_slope: Vec<f64>,
    tip_a: Vec<f64>,
}

/// Integrates the basis (row-major `2·elements × n`) over the assembled `link`: 6-point
/// Gauss per element for the tensors, 3-point Gauss for `A(s)` inside an element, and the
/// payload terms at `s = L`.
fn integrate(link: &FemModel, n: usize, basis: &[f64]) -> BasisIntegrals {
    let (arm, elements, element) = (link.arm(), link.elements(), *link.element());
    let (l, r, rho, ei) = (
        arm.link_length,
        arm.hub_radius,
        arm.mass_per_length,
        arm.flexural_rigidity,
    );
    let (mp, jp) = (arm.payload_mass, arm.payload_inertia);
    let le = element.length();
    let n2 = n * n;
    let mut mw = vec![0.0; n2];
    let mut mrho = vec![0.0; n2];
    let mut g = vec![0.0; n2];
    let mut kz = vec![0.0; n2];
    let mut c = vec![0.0; n];
    let mut c3 = vec![0.0; n2 * n];
    let mut q4 = vec![0.0; n2 * n2];
    let mut a_node = vec![0.0; n2];
    let mut a = vec![0.0; n2];
    let mut phi = vec![0.0; n];
    let mut dphi = vec![0.0; n];
    let mut ddphi = vec![0.0; n];
    let mut inner_d = vec![0.0; n];
    // Element-local basis rows (4 × n).
    let mut eb = vec![0.0; 4 * n];
    let eval = |eb: &[f64], f: &[f64; 4], out: &mut [f64]| {
        for i in 0..n {
            out[i] = (0..4).map(|a| f[a] * eb[a * n + i]).sum();
        }
    };
    // A(s_end) − A(s_start) within one element by 3-point Gauss, added into `acc`.
    let add_inner = |eb: &[f64], x0: f64, x1: f64, acc: &mut [f64], tmp: &mut [f64]| {
        let half = 0.5 * (x1 - x0);
        for k in 0..3 {
            let xi = x0 + half * (1.0 + GAUSS3_X[k]);
            eval(eb, &element.shape(xi).d1, tmp);
            let wt = half * le * GAUSS3_W[k];
            for i in 0..n {
                for j in 0..n {
                    acc[i * n + j] += wt * tmp[i] * tmp[j];
                }
            }
        }
    };
    for e in 0..elements {
        for a_loc in 0..4 {
            for i in 0..n {
                eb[a_loc * n + i] = match element_dofs(e)[a_loc] {
                    Some(gd) => basis[gd * n + i],
                    None => 0.0,
                };
            }
        }
        let s0 = e as f64 * le;
        for gp in 0..6 {
            let xi = 0.5 * (1.0 + GAUSS6_X[gp]);
            let wt = 0.5 * le * GAUSS6_W[gp];
            let s = s0 + xi * le;
            let sv = element.shape(xi);
            eval(&eb, &sv.n, &mut phi);
            eval(&eb, &sv.d1, &mut dphi);
            eval(&eb, &sv.d2, &mut ddphi);
            a.copy_from_slice(&a_node);
            add_inner(&eb, 0.0, xi, &mut a, &mut inner_d);
            let wr = wt * rho;
            for i in 0..n {
                c[i] += wr * (r + s) * phi[i];
                for j in 0..n {
                    mrho[i * n + j] += wr * phi[i] * phi[j];
                    kz[i * n + j] += wt * ei * ddphi[i] * ddphi[j];
                    g[i * n + j] += wr * (r + s) * a[i * n + j];
                    let aij = wr * a[i * n + j];
                    for k in 0..n {
                        c3[(i * n + j) * n + k] += aij * phi[k];
                    }
                    let row = &mut q4[(i * n + j) * n2..(i * n + j + 1) * n2];
                    for (kl, q) in row.iter_mut().enumerate() {
                        *q += aij * a[kl];
                    }
                }
            }
        }
        add_inner(&eb, 0.0, 1.0, &mut a_node, &mut inner_d);
    }
    // Tip values (end of the last element).
    let end = element.shape(1.0);
    let mut tip_w = vec![0.0; n];
    let mut tip_slope = vec![0.0; n];
    eval(&eb, &end.n, &mut tip_w);
    eval(&eb, &end.d1, &mut tip_slope);
    let tip_a = a_node.clone();
    for i in 0..n {
        c[i] += mp * (r + l) * tip_w[i] + jp * tip_slope[i];
        for j in 0..n {
            mw[i * n + j] = mrho[i * n + j] + mp * tip_w[i] * tip_w[j];
            g[i * n + j] += mp * (r + l) * tip_a[i * n + j];
            let aij = mp * tip_a[i * n + j];
            for k in 0..n {
                c3[(i * n + j) * n + k] += aij * tip_w[k];
            }
            for kl in 0..n2 {
                q4[(i * n + j) * n2 + kl] += aij * tip_a[kl];
            }
        }
    }
    BasisIntegrals {
        mw,
        mrho,
        g,
        kz,
        c,
        c3,
        q4,
        tip_w,
        tip_slope,
        tip_a,
    }
}

/// `S_kjm = ½(C3_kjm + C3_kmj) − ½C3_jmk` (n³).
fn symmetrised_s3(c3: &[f64], n: usize) -> Vec<f64> {
    let n2 = n * n;
    let mut s3 = vec![0.0; n2 * n];
    for k in 0..n {
        for j in 0..n {
            for m in 0..n {
                s3[(k * n + j) * n + m] = 0.5 * (c3[(k * n + j) * n + m] + c3[(k * n + m) * n + j])
                    - 0.5 * c3[(j * n + m) * n + k];
            }
        }
    }
    s3
}

/// The hub-clamped link modes `Kz φ = ω² Mzz0 φ` in the basis, for the link damping: the
/// angular frequencies and the `Mzz0`-normalised vectors as columns.
fn clamped_link_modes(
    mj: &[f64],
    kz: &[f64],
    n: usize,
) -> Result<(Vec<f64>, DMatrix<f64>), ModelError> {
    // Hub-clamped link modes `Kz φ = ω² Mzz0 φ` for the link damping. Their signs are
    // the solver's: the damping matrix is built from `φ φᵀ` and does not depend on them.
    let clamped = solve_symmetric_definite(
        Mat::from_fn(n, n, |i, j| mj[i * n + j]).as_ref(),
        Mat::from_fn(n, n, |i, j| kz[i * n + j]).as_ref(),
        None,
    )
    .map_err(|e| match e {
        ModelError::NotPositiveDefinite { pivot, .. } => ModelError::NotPositiveDefinite {
            what: "link mass matrix of the modal basis",
            pivot,
        },
        other => other,
    })?;
    let clamped_omega = clamped
        .omega_sq
        .iter()
        .map(|w2| w2.max(0.0).sqrt())
        .collect();
    let clamped_vectors = DMatrix::from_fn(n, n, |i, j| clamped.vectors[(i, j)]);
    Ok((clamped_omega, clamped_vectors))
}

impl ReducedModel {
    /// The model on the `n` columns of `basis` (row-major `2·elements × n`) over the
    /// assembled `link`, whose elements and hub-side inertia it shares.
    pub(super) fn build(
        link: &FemModel,
        n: usize,
        basis: Vec<f64>,
        retained_hz: Vec<f64>,
    ) -> Result<Self, ModelError> {
        let (arm, elements) = (link.arm(), link.elements());
        let jp = arm.payload_inertia;
        let n2 = n * n;
        let BasisIntegrals {
            mw,
            mrho,
            g,
            kz,
            c,
            c3,
            q4,
            tip_w,
            tip_slope,
            tip_a,
        } = integrate(link, n, &basis);
        let s3 = symmetrised_s3(&c3, n);
        let mut mj = vec![0.0; n2];
        let mut mwg = vec![0.0; n2];
        for i in 0..n {
            for j in 0..n {
                mj[i * n + j] = mw[i * n + j] + jp * tip_slope[i] * tip_slope[j];
                mwg[i * n + j] = mw[i * n + j] - g[i * n + j];
            }
        }
        let mut link_mass_chol = mrho.clone();
        cholesky_in_place(&mut link_mass_chol, n).map_err(|pivot| {
            ModelError::NotPositiveDefinite {
                what: "link mass matrix of the modal basis",
                pivot,
            }
        })?;
        let (clamped_omega, clamped_vectors) = clamped_link_modes(&mj, &kz, n)?;
        let (y_pairs, b_pairs) = if matches!(n, 2 | 4 | 6 | 8) {
            quartic_pair_tables(&q4, n)
        } else {
            (Vec::new(), Vec::new())
        };
        Ok(Self {
            arm: *arm,
            elements,
            n,
            basis,
            retained_hz,
            j0: link.hub_side_inertia(),
            c,
            mwg,
            mj,
            mw,
            g,
            kz,
            s3,
            q4,
            y_pairs,
            b_pairs,
            tip_w,
            tip_slope,
            tip_a,
            link_mass_chol,
            clamped_omega,
            clamped_vectors,
        })
    }
}
