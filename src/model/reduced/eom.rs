//! The equations of motion for any number of modes: the arm mass matrix, energies, momenta,
//! generalised forces and velocities, the Hamiltonian right-hand side and the linearisation
//! about steady rotation (module docs of [`super`]).

use nalgebra::{DMatrix, DVector};

use super::*;

impl ReducedModel {
    /// Fills `R_ijk = Σ_l Q4_ijkl z_l` and `Sz_kj = Σ_m S_kjm z_m`, then the arm mass matrix
    /// `M(z)` (row-major `(n+1)²`, index 0 = θ) into `w.m`.
    #[inline]
    pub(super) fn fill_mass(&self, z: &[f64], w: &mut EvalWorkspace) {
        match self.n {
            2 => self.fill_mass_n::<2>(z, w),
            4 => self.fill_mass_n::<4>(z, w),
            6 => self.fill_mass_n::<6>(z, w),
            8 => self.fill_mass_n::<8>(z, w),
            _ => self.fill_mass_n::<0>(z, w),
        }
    }

    /// [`ReducedModel::fill_mass`] with the size `N` known at compile time (`0`: runtime `n`),
    /// so that the small inner loops unroll.
    #[inline(always)]
    pub(super) fn fill_mass_n<const N: usize>(&self, z: &[f64], w: &mut EvalWorkspace) {
        let n = if N == 0 { self.n } else { N };
        let n1 = n + 1;
        let z = &z[..n];
        for (r, row) in w.r.iter_mut().zip(self.q4.chunks_exact(n)) {
            *r = dot(row, z);
        }
        for (s, row) in w.sz.iter_mut().zip(self.s3.chunks_exact(n)) {
            *s = dot(row, z);
        }
        // M_θθ = J0 + zᵀ(Mw − G)z + ¼ zᵀHz, H_aj = Σ_k R_ajk z_k.
        let mut quad = 0.0;
        let mut quart = 0.0;
        for (a, ((ra, mwg), hz_out)) in
            w.r.chunks_exact(n * n)
                .zip(self.mwg.chunks_exact(n))
                .zip(w.hz.iter_mut())
                .enumerate()
        {
            let mut hz = 0.0;
            for (raj, zj) in ra.chunks_exact(n).zip(z) {
                hz += dot(raj, z) * zj;
            }
            *hz_out = hz;
            quad += dot(mwg, z) * z[a];
            quart += hz * z[a];
        }
        w.m[0] = self.j0 + quad + 0.25 * quart;
        for (k, szk) in w.sz.chunks_exact(n).enumerate() {
            let s = self.c[k] + dot(szk, z);
            w.m[1 + k] = s;
            w.m[(1 + k) * n1] = s;
        }
        // M_zz = Mj + Y, Y_ij = Σ_k z_k R_ikj.
        for (i, ri) in w.r.chunks_exact(n * n).enumerate() {
            let row = &mut w.m[(1 + i) * n1 + 1..(1 + i) * n1 + 1 + n];
            row.copy_from_slice(&self.mj[i * n..(i + 1) * n]);
            for (rik, zk) in ri.chunks_exact(n).zip(z) {
                for (m, r) in row.iter_mut().zip(rik) {
                    *m += zk * r;
                }
            }
        }
    }

    /// The full mass matrix `M(q)` (`dofs × dofs`, index order `[θm, θ, z]`).
    pub fn mass_matrix(&self, q: &[f64]) -> DMatrix<f64> {
        let n = self.n;
        let mut w = self.workspace();
        self.fill_mass(&q[2..], &mut w);
        let d = n + 2;
        let mut m = DMatrix::zeros(d, d);
        m[(0, 0)] = self.arm.motor_inertia;
        for i in 0..=n {
            for j in 0..=n {
                m[(1 + i, 1 + j)] = w.m[i * (n + 1) + j];
            }
        }
        m
    }

    /// Kinetic energy `T(q, q̇)` in J.
    pub fn kinetic_energy(&self, q: &[f64], qdot: &[f64]) -> f64 {
        let m = self.mass_matrix(q);
        let v = DVector::from_column_slice(qdot);
        0.5 * v.dot(&(&m * &v))
    }

    /// Potential energy `V(q) = ½ zᵀKz z + ½k(θm − θ)²` in J.
    pub fn potential_energy(&self, q: &[f64]) -> f64 {
        let n = self.n;
        let z = &q[2..];
        let mut v = 0.0;
        for i in 0..n {
            let mut s = 0.0;
            for j in 0..n {
                s += self.kz[i * n + j] * z[j];
            }
            v += s * z[i];
        }
        let dth = q[0] - q[1];
        0.5 * v + 0.5 * self.arm.joint_stiffness * dth * dth
    }

    /// Lagrangian `L = T − V` in J.
    pub fn lagrangian(&self, q: &[f64], qdot: &[f64]) -> f64 {
        self.kinetic_energy(q, qdot) - self.potential_energy(q)
    }

    /// Momenta `p = M(q) q̇`.
    pub fn momenta(&self, q: &[f64], qdot: &[f64], p: &mut [f64]) {
        let m = self.mass_matrix(q);
        let v = &m * DVector::from_column_slice(qdot);
        p.copy_from_slice(v.as_slice());
    }

    /// Right-hand side of the Hamiltonian equations of motion: from `(q, p)`, the torque
    /// `torque` (N·m, on θm) and the dissipative `forces`, writes `q̇` and `ṗ`.
    ///
    /// Returns the dissipated power (≥ 0, W) on success, `None` when the state is not finite
    /// (the mass matrix then fails its factorisation).
    #[inline]
    pub(crate) fn derivatives(
        &self,
        q: &[f64],
        p: &[f64],
        torque: f64,
        forces: &DampingForces,
        qdot: &mut [f64],
        pdot: &mut [f64],
        w: &mut EvalWorkspace,
    ) -> Option<Powers> {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { self.derivatives_avx2(q, p, torque, forces, qdot, pdot, w) };
        }
        match self.n {
            2 => self.derivatives_fixed::<2, 3>(q, p, torque, forces, qdot, pdot),
            4 => self.derivatives_fixed::<4, 5>(q, p, torque, forces, qdot, pdot),
            6 => self.derivatives_fixed::<6, 7>(q, p, torque, forces, qdot, pdot),
            8 => self.derivatives_fixed::<8, 9>(q, p, torque, forces, qdot, pdot),
            _ => self.derivatives_n::<0>(q, p, torque, forces, qdot, pdot, w),
        }
    }

    /// [`ReducedModel::derivatives`] compiled for AVX2: the same source with 4-wide vectors.
    /// The results are bit-identical to the baseline build: no fused multiply-add is enabled,
    /// and the order of every sum is the one written.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    pub(super) fn derivatives_avx2(
        &self,
        q: &[f64],
        p: &[f64],
        torque: f64,
        forces: &DampingForces,
        qdot: &mut [f64],
        pdot: &mut [f64],
        w: &mut EvalWorkspace,
    ) -> Option<Powers> {
        match self.n {
            2 => self.derivatives_fixed::<2, 3>(q, p, torque, forces, qdot, pdot),
            4 => self.derivatives_fixed::<4, 5>(q, p, torque, forces, qdot, pdot),
            6 => self.derivatives_fixed::<6, 7>(q, p, torque, forces, qdot, pdot),
            8 => self.derivatives_fixed::<8, 9>(q, p, torque, forces, qdot, pdot),
            _ => self.derivatives_n::<0>(q, p, torque, forces, qdot, pdot, w),
        }
    }

    /// Momenta and generalised forces from velocities for any size: `p = M(q) q̇` and
    /// `ṗ = ∂T/∂q|_q̇ − ∂V/∂q + Q`, as [`ReducedModel::momenta_forces_fixed`] (on `w`, with
    /// the size known at run time). Writes `p` and `ṗ` and returns the dissipated power (W)
    /// and the arm mass matrix `M(z)` (row-major `(n+1)²`, index 0 = θ), held in `w`. A
    /// non-finite state gives non-finite results.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(crate) fn momenta_forces<'w>(
        &self,
        q: &[f64],
        qdot: &[f64],
        torque: f64,
        forces: &DampingForces,
        p: &mut [f64],
        pdot: &mut [f64],
        w: &'w mut EvalWorkspace,
    ) -> (f64, &'w [f64]) {
        let n = self.n;
        let z = &q[2..2 + n];
        self.momenta_with(q, qdot, p, w);
        let thm_dot = qdot[0];
        let th_dot = qdot[1];
        let zd = &qdot[2..2 + n];
        let k = self.arm.joint_stiffness;
        let spring = k * (q[0] - q[1]);
        let rel = thm_dot - th_dot;
        let joint = forces.joint * rel;
        let motor = forces.motor * thm_dot;
        pdot[0] = torque - spring - joint - motor;
        pdot[1] = spring + joint;
        let mut dissipated = joint * rel + motor * thm_dot;
        let half_w2 = 0.5 * th_dot * th_dot;
        let nn = n * n;
        for a in 0..n {
            // ½θ̇² ∂M_θθ/∂z_a = ½θ̇² (2 (Mw−G)z + Hz)_a
            let mz = dot(&self.mwg[a * n..(a + 1) * n], z);
            let kzz = dot(&self.kz[a * n..(a + 1) * n], z);
            let mut g = half_w2 * (2.0 * mz + w.hz[a]);
            // θ̇ ż·∂M_θz/∂z_a = 2θ̇ Σ_k ż_k Sz_ka
            let mut s = 0.0;
            for (szk, zdk) in w.sz.chunks_exact(n).zip(zd) {
                s += zdk * szk[a];
            }
            g += 2.0 * th_dot * s;
            // ½ żᵀ ∂Y/∂z_a ż = Σ_i ż_i Σ_j R_iaj ż_j
            let mut y = 0.0;
            for (i, zdi) in zd.iter().enumerate() {
                let base = i * nn + a * n;
                y += zdi * dot(&w.r[base..base + n], zd);
            }
            g += y;
            pdot[2 + a] = g - kzz;
        }
        if !forces.link.is_empty() {
            for a in 0..n {
                let mut f = 0.0;
                for j in 0..n {
                    f += forces.link[a * n + j] * zd[j];
                }
                pdot[2 + a] -= f;
                dissipated += f * zd[a];
            }
        }
        (dissipated, &w.m)
    }

    /// Momenta `p = M(q) q̇` on `w` (no allocation), leaving in `w` the arm mass matrix
    /// `M(z)` (row-major `(n+1)²`, index 0 = θ) and the contractions of `z` it is made of.
    #[inline(always)]
    pub(super) fn momenta_with(
        &self,
        q: &[f64],
        qdot: &[f64],
        p: &mut [f64],
        w: &mut EvalWorkspace,
    ) {
        let n = self.n;
        self.fill_mass_n::<0>(&q[2..2 + n], w);
        let arm_v = &qdot[1..2 + n];
        p[0] = self.arm.motor_inertia * qdot[0];
        for (pi, row) in p[1..2 + n].iter_mut().zip(w.m.chunks_exact(n + 1)) {
            *pi = dot(row, arm_v);
        }
    }

    /// [`ReducedModel::derivatives`] with the size known at compile time (`0`: runtime).
    #[inline(always)]
    pub(super) fn derivatives_n<const N: usize>(
        &self,
        q: &[f64],
        p: &[f64],
        torque: f64,
        forces: &DampingForces,
        qdot: &mut [f64],
        pdot: &mut [f64],
        w: &mut EvalWorkspace,
    ) -> Option<Powers> {
        let n = if N == 0 { self.n } else { N };
        let n1 = n + 1;
        let z = &q[2..2 + n];
        self.fill_mass_n::<N>(z, w);
        cholesky_in_place(&mut w.m, n1).ok()?;
        w.v.copy_from_slice(&p[1..]);
        cholesky_solve(&w.m, n1, &mut w.v);
        let thm_dot = p[0] / self.arm.motor_inertia;
        let th_dot = w.v[0];
        qdot[0] = thm_dot;
        qdot[1..].copy_from_slice(&w.v);
        let zd = &w.v[1..];
        let k = self.arm.joint_stiffness;
        let spring = k * (q[0] - q[1]);
        let rel = thm_dot - th_dot;
        let joint = forces.joint * rel;
        let motor = forces.motor * thm_dot;
        pdot[0] = torque - spring - joint - motor;
        pdot[1] = spring + joint;
        let mut dissipated = joint * rel + motor * thm_dot;
        let half_w2 = 0.5 * th_dot * th_dot;
        let nn = n * n;
        for a in 0..n {
            // ½θ̇² ∂M_θθ/∂z_a = ½θ̇² (2 (Mw−G)z + Hz)_a
            let mz = dot(&self.mwg[a * n..(a + 1) * n], z);
            let kzz = dot(&self.kz[a * n..(a + 1) * n], z);
            let mut g = half_w2 * (2.0 * mz + w.hz[a]);
            // θ̇ ż·∂M_θz/∂z_a = 2θ̇ Σ_k ż_k Sz_ka
            let mut s = 0.0;
            for (szk, zdk) in w.sz.chunks_exact(n).zip(zd) {
                s += zdk * szk[a];
            }
            g += 2.0 * th_dot * s;
            // ½ żᵀ ∂Y/∂z_a ż = Σ_i ż_i Σ_j R_iaj ż_j
            let mut y = 0.0;
            for (i, zdi) in zd.iter().enumerate() {
                let base = i * nn + a * n;
                y += zdi * dot(&w.r[base..base + n], zd);
            }
            g += y;
            pdot[2 + a] = g - kzz;
        }
        if !forces.link.is_empty() {
            for a in 0..n {
                let mut f = 0.0;
                for j in 0..n {
                    f += forces.link[a * n + j] * zd[j];
                }
                pdot[2 + a] -= f;
                dissipated += f * zd[a];
            }
        }
        Some(Powers { dissipated })
    }

    /// Velocities `q̇ = M(q)⁻¹ p`.
    ///
    /// # Errors
    /// [`ModelError::NotPositiveDefinite`] if the state is not finite.
    pub fn velocities(&self, q: &[f64], p: &[f64], qdot: &mut [f64]) -> Result<(), ModelError> {
        let mut w = self.workspace();
        self.velocities_with(q, p, qdot, &mut w)
    }

    /// [`ReducedModel::velocities`] with a caller-provided workspace (no allocation).
    ///
    /// # Errors
    /// [`ModelError::NotPositiveDefinite`] if the state is not finite.
    pub fn velocities_with(
        &self,
        q: &[f64],
        p: &[f64],
        qdot: &mut [f64],
        w: &mut EvalWorkspace,
    ) -> Result<(), ModelError> {
        if !matches!(self.n, 2 | 4 | 6 | 8) {
            return self.velocities_general(q, p, qdot, w);
        }
        #[cfg(target_arch = "x86_64")]
        let solved = if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            unsafe { self.velocities_avx2(q, p, qdot) }
        } else {
            self.velocities_sized(q, p, qdot)
        };
        #[cfg(not(target_arch = "x86_64"))]
        let solved = self.velocities_sized(q, p, qdot);
        solved.map_err(|pivot| ModelError::NotPositiveDefinite {
            what: "mass matrix M(q)",
            pivot,
        })
    }

    /// [`ReducedModel::velocities_sized`] compiled for AVX2 (the same source, bit-identical).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    pub(super) fn velocities_avx2(
        &self,
        q: &[f64],
        p: &[f64],
        qdot: &mut [f64],
    ) -> Result<(), usize> {
        self.velocities_sized(q, p, qdot)
    }

    /// Dispatch of [`ReducedModel::velocities_fixed`] on the compiled sizes.
    #[inline(always)]
    pub(super) fn velocities_sized(
        &self,
        q: &[f64],
        p: &[f64],
        qdot: &mut [f64],
    ) -> Result<(), usize> {
        match self.n {
            2 => self.velocities_fixed::<2, 3>(q, p, qdot),
            4 => self.velocities_fixed::<4, 5>(q, p, qdot),
            6 => self.velocities_fixed::<6, 7>(q, p, qdot),
            8 => self.velocities_fixed::<8, 9>(q, p, qdot),
            _ => unreachable!("velocities_sized is called for the compiled sizes only"),
        }
    }

    /// [`ReducedModel::velocities_with`] for any size, on the workspace.
    pub(super) fn velocities_general(
        &self,
        q: &[f64],
        p: &[f64],
        qdot: &mut [f64],
        w: &mut EvalWorkspace,
    ) -> Result<(), ModelError> {
        let n1 = self.n + 1;
        self.fill_mass(&q[2..], w);
        cholesky_in_place(&mut w.m, n1).map_err(|pivot| ModelError::NotPositiveDefinite {
            what: "mass matrix M(q)",
            pivot,
        })?;
        w.v.copy_from_slice(&p[1..]);
        cholesky_solve(&w.m, n1, &mut w.v);
        qdot[0] = p[0] / self.arm.motor_inertia;
        qdot[1..].copy_from_slice(&w.v);
        Ok(())
    }

    /// `∂T/∂q` at fixed velocities (zero in the angles, which are cyclic).
    pub fn kinetic_gradient(&self, q: &[f64], qdot: &[f64]) -> Vec<f64> {
        let mut p = vec![0.0; self.dofs()];
        self.momenta(q, qdot, &mut p);
        let mut qd = vec![0.0; self.dofs()];
        let mut pd = vec![0.0; self.dofs()];
        let mut w = self.workspace();
        let zero = DampingForces {
            joint: 0.0,
            motor: 0.0,
            link: Vec::new(),
            settings: Damping::default(),
        };
        if self
            .derivatives(q, &p, 0.0, &zero, &mut qd, &mut pd, &mut w)
            .is_none()
        {
            return vec![f64::NAN; self.dofs()];
        }
        // pdot = ∂T/∂q − ∂V/∂q; add ∂V/∂q back.
        let n = self.n;
        let k = self.arm.joint_stiffness * (q[0] - q[1]);
        pd[0] += k;
        pd[1] -= k;
        for a in 0..n {
            for j in 0..n {
                pd[2 + a] += self.kz[a * n + j] * q[2 + j];
            }
        }
        pd
    }

    /// Linearisation about steady rotation at `hub_speed` (rad/s), `z = 0`:
    /// `(M0, K(Ω))` with `K_zz(Ω) = Kz + Ω²(G − Mw)` (MODEL.md §4.2 with softening, projected
    /// on the basis), both `dofs × dofs`.
    pub fn linearised(&self, hub_speed: f64) -> (DMatrix<f64>, DMatrix<f64>) {
        let n = self.n;
        let d = n + 2;
        let m = self.mass_matrix(&vec![0.0; d]);
        let mut k = DMatrix::zeros(d, d);
        let kj = self.arm.joint_stiffness;
        k[(0, 0)] = kj;
        k[(1, 1)] = kj;
        k[(0, 1)] = -kj;
        k[(1, 0)] = -kj;
        let w2 = hub_speed * hub_speed;
        for i in 0..n {
            for j in 0..n {
                k[(2 + i, 2 + j)] =
                    self.kz[i * n + j] + w2 * (self.g[i * n + j] - self.mw[i * n + j]);
            }
        }
        (m, k)
    }
}
