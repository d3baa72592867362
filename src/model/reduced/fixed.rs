//! The fixed-size fast path of the equations of motion for the compiled sizes (`n` = 2, 4, 6,
//! 8): stack arrays, the quartic tensor on index pairs, the `L D Lᵀ` mass solve (module docs
//! of [`super`], "Evaluation cost").

use super::*;

/// What [`ReducedModel::contract_fixed`] returns.
struct Contractions<const N: usize, const N1: usize> {
    /// The arm mass matrix `M(z)` (index 0 = θ).
    m: [[f64; N1]; N1],
    /// `Sz[k][j] = Σ_m S_kjm z_m`.
    sz: [[f64; N]; N],
    /// `(Mw − G) z`.
    mz: [f64; N],
    /// `H z = Y z`.
    hz: [f64; N],
}

/// Number of index pairs `j ≤ l` of `n` coordinates.
pub(super) const fn pairs(n: usize) -> usize {
    n * (n + 1) / 2
}

/// `Σ_q w(j, l) table[q]` over the index pairs `q = (j, l)`, `j ≤ l` (row `q` of the
/// `P × P` `table`, `P = N(N+1)/2`, a sum of scaled rows), unpacked from its pair entries
/// into the symmetric `N × N` matrix it stands for.
#[inline(always)]
fn pair_contract<const N: usize>(table: &[f64], w: impl Fn(usize, usize) -> f64) -> [[f64; N]; N] {
    let np = pairs(N);
    let table = &table[..np * np];
    // The N² buffer holds the P ≤ N² pair values first.
    let mut packed = [[0.0f64; N]; N];
    {
        let out = &mut packed.as_flattened_mut()[..np];
        let mut q = 0;
        for j in 0..N {
            for l in j..N {
                let wq = w(j, l);
                for (x, b) in out.iter_mut().zip(&table[q * np..(q + 1) * np]) {
                    *x += wq * b;
                }
                q += 1;
            }
        }
    }
    let flat = packed.as_flattened();
    let mut m = [[0.0f64; N]; N];
    let mut p = 0;
    for a in 0..N {
        for k in a..N {
            m[a][k] = flat[p];
            m[k][a] = flat[p];
            p += 1;
        }
    }
    m
}

/// `Q4` on index pairs for a compiled size: the `y_pairs` and `b_pairs` tables of
/// [`ReducedModel`] (`P × P` each, `P = n(n+1)/2`).
pub(super) fn quartic_pair_tables(q4: &[f64], n: usize) -> (Vec<f64>, Vec<f64>) {
    let np = pairs(n);
    let list: Vec<(usize, usize)> = (0..n).flat_map(|j| (j..n).map(move |l| (j, l))).collect();
    let q4_at = |i: usize, j: usize, k: usize, l: usize| q4[((i * n + j) * n + k) * n + l];
    let mut y_pairs = vec![0.0; np * np];
    let mut b_pairs = vec![0.0; np * np];
    for (q, &(j, l)) in list.iter().enumerate() {
        for (p, &(a, k)) in list.iter().enumerate() {
            y_pairs[q * np + p] = if j == l {
                q4_at(a, j, k, l)
            } else {
                q4_at(a, j, k, l) + q4_at(a, l, k, j)
            };
            b_pairs[q * np + p] = q4_at(a, k, j, l);
        }
    }
    (y_pairs, b_pairs)
}

impl ReducedModel {
    /// The contractions of the quartic and cubic tensors with `z` and the arm mass matrix
    /// `M(z)` (index 0 = θ), for a size `N` (`N1 = N + 1`) known at compile time: every array
    /// on the stack, every loop of fixed length, and each contraction written as a sum of
    /// contiguous rows scaled by one coordinate (or one product of two), so that it
    /// vectorises.
    ///
    /// Returns `M`, `Sz[k][j] = Σ_m S_kjm z_m` and the products `(Mw − G)z` and `Yz` that
    /// `M_θθ` and the forces share, with `Y[k][a] = Σ_jl Q4_ajkl z_j z_l`
    /// (`= ∫ρ (Az)_a (Az)_k`, the quartic part of `M_zz`, symmetric, from the pair form of
    /// `Q4`).
    #[inline(always)]
    fn contract_fixed<const N: usize, const N1: usize>(&self, z: &[f64; N]) -> Contractions<N, N1> {
        debug_assert_eq!(N1, N + 1);
        debug_assert_eq!(self.n, N);
        let s3 = &self.s3[..N * N * N];
        let mwg = &self.mwg[..N * N];
        let mj = &self.mj[..N * N];
        let c = &self.c[..N];
        // Y = Σ_q (z_j z_l) y_pairs[q] over the pairs q = (j, l), j ≤ l.
        let y = pair_contract::<N>(&self.y_pairs, |j, l| z[j] * z[l]);
        // Sz[k][j] = Σ_m S_kjm z_m = Σ_m z_m S_kmj (S symmetric in its last two indices).
        let mut sz = [[0.0f64; N]; N];
        for (szk, sk) in sz.iter_mut().zip(s3.chunks_exact(N * N)) {
            for (skm, zm) in sk.chunks_exact(N).zip(z) {
                for (x, b) in szk.iter_mut().zip(skm) {
                    *x += zm * b;
                }
            }
        }
        // M_θθ = J0 + zᵀ(Mw − G)z + ¼ zᵀHz, Hz = Y z.
        let mut quad = 0.0;
        let mut quart = 0.0;
        let mut mz = [0.0f64; N];
        let mut hz = [0.0f64; N];
        for a in 0..N {
            let (mut mza, mut hza) = (0.0, 0.0);
            for j in 0..N {
                mza += mwg[a * N + j] * z[j];
                hza += y[j][a] * z[j];
            }
            quad += mza * z[a];
            quart += hza * z[a];
            mz[a] = mza;
            hz[a] = hza;
        }
        let mut m = [[0.0f64; N1]; N1];
        m[0][0] = self.j0 + quad + 0.25 * quart;
        for k in 0..N {
            let mut s = c[k];
            for j in 0..N {
                s += sz[k][j] * z[j];
            }
            m[0][1 + k] = s;
            m[1 + k][0] = s;
        }
        for i in 0..N {
            for j in 0..N {
                m[1 + i][1 + j] = mj[i * N + j] + y[j][i];
            }
        }
        Contractions { m, sz, mz, hz }
    }

    /// [`ReducedModel::derivatives`] for a size `N` (`N1 = N + 1`) known at compile time, on
    /// [`ReducedModel::contract_fixed`] and a fixed-size `L D Lᵀ` factorisation.
    #[inline(always)]
    pub(super) fn derivatives_fixed<const N: usize, const N1: usize>(
        &self,
        q: &[f64],
        p: &[f64],
        torque: f64,
        forces: &DampingForces,
        qdot: &mut [f64],
        pdot: &mut [f64],
    ) -> Option<Powers> {
        let q = &q[..N + 2];
        let p = &p[..N + 2];
        let qdot = &mut qdot[..N + 2];
        let pdot = &mut pdot[..N + 2];
        let mut z = [0.0f64; N];
        z.copy_from_slice(&q[2..]);
        let c = self.contract_fixed::<N, N1>(&z);
        let mut v = [0.0f64; N1];
        v.copy_from_slice(&p[1..]);
        ldlt_solve_fixed(&c.m, &mut v).ok()?;
        let thm_dot = p[0] / self.arm.motor_inertia;
        qdot[0] = thm_dot;
        qdot[1..].copy_from_slice(&v);
        let dissipated = self.forces_fixed::<N, N1>(q, &z, thm_dot, &v, &c, torque, forces, pdot);
        Some(Powers { dissipated })
    }

    /// Momenta and generalised forces from velocities, for a size `N` (`N1 = N + 1`) known at
    /// compile time: `p = M(q) q̇` and `ṗ = ∂T/∂q|_q̇ − ∂V/∂q + Q` (the right-hand side of
    /// [`ReducedModel::derivatives`] at the same state, with no linear solve). Writes `p` and
    /// `ṗ` (length `N + 2`) and returns the dissipated power (W) and the arm mass matrix
    /// `M(z)` (index 0 = θ). A non-finite state gives non-finite results.
    #[inline(always)]
    pub(crate) fn momenta_forces_fixed<const N: usize, const N1: usize>(
        &self,
        q: &[f64],
        qdot: &[f64],
        torque: f64,
        forces: &DampingForces,
        p: &mut [f64],
        pdot: &mut [f64],
    ) -> (f64, [[f64; N1]; N1]) {
        let q = &q[..N + 2];
        let qdot = &qdot[..N + 2];
        let p = &mut p[..N + 2];
        let mut z = [0.0f64; N];
        z.copy_from_slice(&q[2..]);
        let c = self.contract_fixed::<N, N1>(&z);
        let mut v = [0.0f64; N1];
        v.copy_from_slice(&qdot[1..]);
        p[0] = self.arm.motor_inertia * qdot[0];
        for (pi, mi) in p[1..].iter_mut().zip(&c.m) {
            let mut s = 0.0;
            for (a, b) in mi.iter().zip(&v) {
                s += a * b;
            }
            *pi = s;
        }
        let dissipated = self.forces_fixed::<N, N1>(q, &z, qdot[0], &v, &c, torque, forces, pdot);
        (dissipated, c.m)
    }

    /// The arm mass matrix `M(z)` (index 0 = θ) for a size `N` known at compile time.
    #[inline(always)]
    pub(crate) fn arm_mass_fixed<const N: usize, const N1: usize>(
        &self,
        q: &[f64],
    ) -> [[f64; N1]; N1] {
        let mut z = [0.0f64; N];
        z.copy_from_slice(&q[2..N + 2]);
        self.contract_fixed::<N, N1>(&z).m
    }

    /// `ṗ` (length `N + 2`) at the configuration `q` (deflection `z`), motor speed `thm_dot`
    /// and arm velocities `v = [θ̇, ż]`, from the contractions of
    /// [`ReducedModel::contract_fixed`] `c`; returns the dissipated power (W).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn forces_fixed<const N: usize, const N1: usize>(
        &self,
        q: &[f64],
        z: &[f64; N],
        thm_dot: f64,
        v: &[f64; N1],
        c: &Contractions<N, N1>,
        torque: f64,
        forces: &DampingForces,
        pdot: &mut [f64],
    ) -> f64 {
        let pdot = &mut pdot[..N + 2];
        let kz = &self.kz[..N * N];
        let th_dot = v[0];
        let mut zd = [0.0f64; N];
        zd.copy_from_slice(&v[1..]);
        let k = self.arm.joint_stiffness;
        let spring = k * (q[0] - q[1]);
        let rel = thm_dot - th_dot;
        let joint = forces.joint * rel;
        let motor = forces.motor * thm_dot;
        pdot[0] = torque - spring - joint - motor;
        pdot[1] = spring + joint;
        let mut dissipated = joint * rel + motor * thm_dot;
        // ½ żᵀ ∂Y/∂z_a ż = Σ_ijl Q4_iajl ż_i ż_j z_l = Σ_i ż_i B_ia, B = Σ_q w_q b_pairs[q]
        // over the pairs q = (j, l), j ≤ l (w_q = ż_j z_l + ż_l z_j, or ż_j z_j);
        // θ̇ ż·∂M_θz/∂z_a = 2θ̇ Σ_k ż_k Sz[k][a].
        let bm = pair_contract::<N>(&self.b_pairs, |j, l| {
            if j == l {
                zd[j] * z[j]
            } else {
                zd[j] * z[l] + zd[l] * z[j]
            }
        });
        let mut quartic = [0.0f64; N];
        let mut coriolis = [0.0f64; N];
        for j in 0..N {
            let zdj = zd[j];
            for a in 0..N {
                quartic[a] += zdj * bm[j][a];
                coriolis[a] += zdj * c.sz[j][a];
            }
        }
        let half_w2 = 0.5 * th_dot * th_dot;
        for a in 0..N {
            let mut kzz = 0.0;
            for j in 0..N {
                kzz += kz[a * N + j] * z[j];
            }
            // ½θ̇² ∂M_θθ/∂z_a = ½θ̇² (2 (Mw−G)z + Hz)_a
            pdot[2 + a] =
                half_w2 * (2.0 * c.mz[a] + c.hz[a]) + 2.0 * th_dot * coriolis[a] + quartic[a] - kzz;
        }
        if !forces.link.is_empty() {
            let link = &forces.link[..N * N];
            for a in 0..N {
                let mut f = 0.0;
                for j in 0..N {
                    f += link[a * N + j] * zd[j];
                }
                pdot[2 + a] -= f;
                dissipated += f * zd[a];
            }
        }
        dissipated
    }

    /// [`ReducedModel::velocities_with`] for a size `N` known at compile time; fails with the
    /// failing pivot's index if the mass matrix is not positive definite.
    #[inline(always)]
    pub(crate) fn velocities_fixed<const N: usize, const N1: usize>(
        &self,
        q: &[f64],
        p: &[f64],
        qdot: &mut [f64],
    ) -> Result<(), usize> {
        let mut z = [0.0f64; N];
        z.copy_from_slice(&q[2..N + 2]);
        let m = self.contract_fixed::<N, N1>(&z).m;
        let mut v = [0.0f64; N1];
        v.copy_from_slice(&p[1..N + 2]);
        ldlt_solve_fixed(&m, &mut v)?;
        qdot[0] = p[0] / self.arm.motor_inertia;
        qdot[1..N + 2].copy_from_slice(&v);
        Ok(())
    }
}
