//! The nonlinear reduced modal model of the arm moving in its plane (MODEL.md §5).
//!
//! # Kinematics
//! A link point at arc length `s` sits at `(R + s − u, w)` in the hub frame, with the
//! foreshortening `u(s) = ½∫₀ˢ w'² dξ` kept exactly (not truncated). Its inertial velocity in
//! hub-frame components is `v = (−u̇ − θ̇ w, ẇ + θ̇ (R + s − u))`, and
//! ```text
//! T = ½Jm θ̇m² + ½Jh θ̇² + ½∫₀ᴸ ρ |v|² ds + ½ mp |v(L)|² + ½ Jp (θ̇ + ẇ'(L))²
//! V = ½∫₀ᴸ EI w''² ds + ½ k (θm − θ)²
//! ```
//! `T` is a sum of squares, so the mass matrix `M(q)` is positive definite in every state.
//!
//! # Generalised coordinates
//! `q = [θm, θ, z]` with `w(s) = ψ(s)ᵀ z`, where the `n` basis functions `ψᵢ` are the **beam
//! parts** of the `n` lowest flexible modes of the speed-0 free-motor FEM (MODEL.md §4.2,
//! Hermite-cubic elements). Why this choice:
//! - the motor and hub angles stay true coordinates, so the torque acts on `θm` alone, the joint
//!   spring is exactly `½k(θm − θ)²`, and both angles are cyclic in `T`: the total angular
//!   momentum `p_θm + p_θ` is a *linear* invariant of the Hamiltonian form, kept to round-off by
//!   any Runge–Kutta scheme;
//! - the trial space `span{e_θm, e_θ, ψ₁…ψₙ}` contains the rigid-body mode and every retained
//!   FEM mode exactly, so the Rayleigh–Ritz linearisation at rest reproduces the retained FEM
//!   frequencies exactly (a Ritz space that contains an eigenvector returns its eigenvalue);
//!   the one extra Ritz mode the space holds lies above the retained ones;
//! - with the basis taken as every FEM beam DOF ([`ReducedModel::with_full_fem_basis`]) the same
//!   code integrates the full FEM discretisation of the same kinematics: the reference the
//!   reduced model is checked against.
//!
//! With `u = ½ zᵀA(s)z`, `A(s) = ∫₀ˢ ψ'ψ'ᵀ`, the arm's kinetic energy is
//! `T_arm = ½ [θ̇ żᵀ] M(z) [θ̇ żᵀ]ᵀ` with
//! ```text
//! M_θθ = J0 + zᵀ(Mw − G)z + ¼ Q4(z,z,z,z)
//! M_θz = c + S(·,z,z)            c = ∫ρ(R+s)ψ + mp(R+L)ψ(L) + Jp ψ'(L)
//! M_zz = Mw + Jp ψ'(L)ψ'(L)ᵀ + Y(z),   Y_ij = Σ Q4_ikjl z_k z_l
//! ```
//! and the tensors (all including the payload terms at `s = L`)
//! `Mw = ∫ρψψᵀ`, `G = ∫ρ(R+s)A` (`= ∫P̂ψ'ψ'ᵀ` by parts), `C3_ijk = ∫ρA_ijψ_k`,
//! `S_kjm = ½(C3_kjm + C3_kmj) − ½C3_jmk`, `Q4_ijkl = ∫ρA_ijA_kl`, computed once by 6-point
//! Gauss quadrature per element (exact: the integrands are polynomials of degree ≤ 10 per
//! element; `A` inside an element by 3-point Gauss, exact for its degree-4 integrand).
//!
//! # Equations of motion
//! Hamiltonian form, `p = M(q) q̇`:
//! `q̇ = M⁻¹p`, `ṗ = ∂T/∂q|_q̇ − ∂V/∂q + Q`, with the generalised forces `Q`: the torque `τ` on
//! `θm`, motor friction `−bm θ̇m`, joint damping `∓c(θ̇m − θ̇)` and link damping `−D ż`
//! (see [`DampingForces`]). About steady rotation `θ̇ = Ω, z = 0` this linearises to
//! `M0 q̈ + K(Ω) q = 0` with `K_zz(Ω) = Kz + Ω²(G − Mw)`: MODEL.md §4.2 with softening,
//! projected on the basis.
//!
//! # Evaluation cost
//! For the compiled sizes (`n` = 2, 4, 6, 8) the equations of motion are evaluated on stack
//! arrays of fixed size, and the quartic tensor enters through its two contractions with two
//! vectors, each on index pairs `j ≤ l` (`P = n(n+1)/2` of them, 10 at 4 modes), both
//! symmetric in their free pair: the quartic part of `M_zz`,
//! `Y_ak = Σ_jl Q4_ajkl z_j z_l = ∫ρ (Az)_a (Az)_k`, and the `B_ia = Σ_jl Q4_iajl ż_j z_l`
//! of the quartic force `½ żᵀ ∂Y/∂z_a ż = Σ_i ż_i B_ia`, each a sum of `P` rows of `P`
//! scaled by a pair product (2 × 100 multiply-adds at 4 modes, against 256 + 64 + 64 for the
//! contraction with one vector and its two follow-ups). The `Hz` of `M_θθ` is `Y z`; every
//! further contraction is a sum of scaled rows, and the `(n+1)²` mass matrix is factored as
//! `L D Lᵀ` on fixed-size arrays ([`LdltFixed`](crate::model::linalg::LdltFixed)). With AVX2 present the same source is compiled for 4-wide vectors,
//! bit-identical (no fused multiply-add).
//!
//! # Layout
//! - this file: the model's types, its construction on a FEM basis and its accessors;
//! - `tensors`: the basis integrals and the constant tensors formed from them;
//! - `eom`: the equations of motion for any `n` (mass matrix, energies, momenta, forces,
//!   velocities, the linearisation);
//! - `fixed`: the same equations on fixed-size arrays for the compiled sizes, the real-time
//!   fast path;
//! - `outputs`: the link shape, the tip kinematics and field projections;
//! - `accelerations`: the generalised accelerations of a state, on a caller-held workspace.

use faer::Mat;
use nalgebra::{DMatrix, DVector};

use crate::model::fem::assembly::element_dofs;
use crate::model::linalg::{
    cholesky_in_place, cholesky_solve, ldlt_solve_fixed, solve_symmetric_definite,
};
use crate::model::params::check_elements;
use crate::model::{
    ArmParams, Boundary, Centrifugal, Damping, FemModel, HermiteElement, ModelError,
};

pub use accelerations::AccelerationWorkspace;

mod accelerations;
mod eom;
mod fixed;
mod outputs;
mod tensors;

/// 6-point Gauss–Legendre nodes on [−1, 1].
pub(super) const GAUSS6_X: [f64; 6] = [
    -0.932_469_514_203_152,
    -0.661_209_386_466_264_5,
    -0.238_619_186_083_196_9,
    0.238_619_186_083_196_9,
    0.661_209_386_466_264_5,
    0.932_469_514_203_152,
];
/// 6-point Gauss–Legendre weights.
pub(super) const GAUSS6_W: [f64; 6] = [
    0.171_324_492_379_170_3,
    0.360_761_573_048_138_6,
    0.467_913_934_572_691,
    0.467_913_934_572_691,
    0.360_761_573_048_138_6,
    0.171_324_492_379_170_3,
];
/// 3-point Gauss–Legendre nodes on [−1, 1].
pub(super) const GAUSS3_X: [f64; 3] = [-0.774_596_669_241_483_4, 0.0, 0.774_596_669_241_483_4];
/// 3-point Gauss–Legendre weights.
pub(super) const GAUSS3_W: [f64; 3] = [5.0 / 9.0, 8.0 / 9.0, 5.0 / 9.0];

/// `Σ aᵢbᵢ` over the common length.
#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Tip kinematics in one state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TipState {
    /// Transverse deflection `w(L)` in the hub frame, in m.
    pub deflection: f64,
    /// Its rate `ẇ(L)`, in m/s.
    pub deflection_rate: f64,
    /// Tip slope `w'(L)`, in rad.
    pub slope: f64,
    /// Foreshortening `u(L) = ½∫₀ᴸ w'² ds`, in m.
    pub foreshortening: f64,
    /// Tip position `[x, y]` in the base (inertial) frame, in m.
    pub position: [f64; 2],
}

/// Generalised dissipative forces of a [`Damping`] on a given [`ReducedModel`].
///
/// Link damping acts on the deformation rates only, `Q_z = −D ż` with
/// `D = Mzz0 Φ diag(2ζωᵢ) Φᵀ Mzz0`, `(ωᵢ, Φ)` the modes of the hub-clamped link in the
/// basis (`Kz φ = ω² Mzz0 φ`): the link's own material damping, ratio `ζ` on each of those
/// modes. Being internal to the link it exerts no net torque, so the angular-momentum balance
/// is `ṗ = τ − bm θ̇m` exactly. Joint damping `c` acts on `θ̇m − θ̇`, motor friction on `θ̇m`.
#[derive(Debug, Clone, PartialEq)]
pub struct DampingForces {
    pub(crate) joint: f64,
    pub(crate) motor: f64,
    /// Row-major `n × n` link damping matrix `D` (empty when `ζ = 0`).
    pub(crate) link: Vec<f64>,
    pub(crate) settings: Damping,
}

impl DampingForces {
    /// The damping settings these forces were built from.
    pub fn settings(&self) -> Damping {
        self.settings
    }
}

/// Read-only view of the precomputed tensors of a [`ReducedModel`] (MODEL.md §5.2), for
/// re-implementing or exporting the same equations of motion elsewhere.
///
/// Every array is row-major with `n` = [`ReducedModel::flexible_coordinates`]; the mass matrix
/// of the arm part `[θ, z]` is `M_θθ = J0 + zᵀ(Mw − G)z + ¼ Σ Q4_ijkl z_i z_j z_k z_l`,
/// `M_θz_k = c_k + Σ S_kjm z_j z_m`, `M_zz_ij = Mj_ij + Σ Q4_ikjl z_k z_l`, and
/// `V = ½ zᵀKz z + ½ k (θm − θ)²`.
#[derive(Debug, Clone, Copy)]
pub struct ModalTensors<'a> {
    /// `J0`, the hub-side inertia of the undeformed arm, in kg·m².
    pub j0: f64,
    /// `c` (n): rigid–flexible coupling.
    pub c: &'a [f64],
    /// `Mw − G` (n²).
    pub mw_minus_g: &'a [f64],
    /// `Mw + Jp ψ'(L)ψ'(L)ᵀ` (n²).
    pub mj: &'a [f64],
    /// `Kz = ∫EI ψ''ψ''ᵀ` (n²), in N·m.
    pub kz: &'a [f64],
    /// `S_kjm` (n³), index `(k·n + j)·n + m`.
    pub s3: &'a [f64],
    /// `Q4_ijkl` (n⁴), index `((i·n + j)·n + k)·n + l`.
    pub q4: &'a [f64],
    /// `ψ(L)` (n): tip deflection per coordinate.
    pub tip_w: &'a [f64],
    /// `ψ'(L)` (n): tip slope per coordinate.
    pub tip_slope: &'a [f64],
}

/// Reusable buffers for one evaluation of the equations of motion (no allocation per call).
#[derive(Debug, Clone)]
pub struct EvalWorkspace {
    /// `R_ijk = Σ_l Q4_ijkl z_l` (n³).
    r: Vec<f64>,
    /// `Sz_kj = Σ_m S_kjm z_m` (n²).
    sz: Vec<f64>,
    /// Arm mass matrix / its Cholesky factor, `(n+1)²`.
    m: Vec<f64>,
    /// `[θ̇, ż]` (n+1).
    v: Vec<f64>,
    /// `Hz` (n).
    hz: Vec<f64>,
}

/// Terms of the power balance in one state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct Powers {
    /// Dissipated power, ≥ 0, in W.
    pub(crate) dissipated: f64,
}

/// The reduced modal model: basis, precomputed tensors, energies and equations of motion.
///
/// State layout everywhere: `q = [θm, θ, z₁…zₙ]` (rad, rad, m-equivalent modal amplitudes),
/// velocities `q̇` in the same order, momenta `p = M(q) q̇` (N·m·s for the angles).
#[derive(Debug, Clone)]
pub struct ReducedModel {
    arm: ArmParams,
    elements: usize,
    n: usize,
    /// Row-major `2N × n` basis: beam DOF → coordinate.
    basis: Vec<f64>,
    /// Speed-0 free-motor FEM frequencies (Hz) of the retained modes (empty for a custom basis).
    retained_hz: Vec<f64>,
    j0: f64,
    c: Vec<f64>,
    /// `Mw − G` (n²).
    mwg: Vec<f64>,
    /// `Mw + Jp ψ'ψ'ᵀ` (n²).
    mj: Vec<f64>,
    mw: Vec<f64>,
    g: Vec<f64>,
    kz: Vec<f64>,
    s3: Vec<f64>,
    q4: Vec<f64>,
    /// `Q4` on index pairs for the compiled sizes (empty otherwise), `P = n(n+1)/2` pairs
    /// `j ≤ l` in the order `(0,0), (0,1), …, (1,1), …`, row `q` (a pair `(j,l)`) then column
    /// `p` (a pair `(a,k)`): `Y_ak = Σ_jl Q4_ajkl z_j z_l = Σ_q y_pairs[q][p] (z_j z_l)`.
    y_pairs: Vec<f64>,
    /// The same for `B_ia = Σ_jl Q4_iajl ż_j z_l = Σ_q b_pairs[q][p] w_q`, with
    /// `w_q = ż_j z_l + ż_l z_j` (`j < l`), `ż_j z_j` (`j = l`).
    b_pairs: Vec<f64>,
    tip_w: Vec<f64>,
    tip_slope: Vec<f64>,
    tip_a: Vec<f64>,
    /// Row-major Cholesky factor of `∫ρψψᵀ` (link only), for shape projections.
    link_mass_chol: Vec<f64>,
    /// Linear modes of the hub-clamped link in the basis: `ω²` and `Mzz0`-normalised vectors.
    clamped_omega: Vec<f64>,
    clamped_vectors: DMatrix<f64>,
}

impl ReducedModel {
    /// Builds the reduced model on the rigid-body mode plus the `modes` lowest flexible modes of
    /// the speed-0 free-motor FEM with `elements` link elements (MODEL.md §5.2), as solved by
    /// [`FemModel::modes`].
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] for invalid arm parameters, `model.elements` outside
    /// `1..=`[`MAX_ELEMENTS`](crate::model::MAX_ELEMENTS) or `model.modes` outside
    /// `1..=2·elements`; [`ModelError::NotPositiveDefinite`]
    /// if the FEM mass matrix is singular.
    pub fn new(arm: &ArmParams, modes: usize, elements: usize) -> Result<Self, ModelError> {
        arm.validate()?;
        check_elements(elements)?;
        if modes == 0 || modes > 2 * elements {
            return Err(ModelError::InvalidParameter {
                name: "model.modes",
                range: "1 ..= 2 * model.elements",
                value: modes as f64,
            });
        }
        let link = FemModel::new(arm, elements)?;
        let modal = link.modes(0.0, Boundary::FreeMotor, Centrifugal::StiffeningSoftening)?;
        let nb = 2 * elements;
        if modal.omega_sq.len() < modes {
            return Err(ModelError::InvalidParameter {
                name: "model.modes",
                range: "at most the FEM's flexible free-motor modes",
                value: modes as f64,
            });
        }
        let mut basis = vec![0.0; nb * modes];
        let mut retained = Vec::with_capacity(modes);
        let mass_beam = DMatrix::from_fn(nb, nb, |i, j| link.mass_beam()[(i, j)]);
        for i in 0..modes {
            // Columns are the flexible modes (the rigid-body mode is deflated), [θm, θ, η];
            // their beam parts, scaled to unit link mass (the Ritz space does not depend on
            // the scaling; unit columns keep the tensors well conditioned), positive tip.
            let col = DVector::from_fn(nb, |dof, _| modal.vectors[(2 + dof, i)]);
            let mass = col.dot(&(&mass_beam * &col));
            if !(mass.is_finite() && mass > 1e-300) {
                return Err(ModelError::InvalidParameter {
                    name: "model.modes",
                    range: "modes that deflect the link",
                    value: (i + 1) as f64,
                });
            }
            let sign = if col[nb - 2] < 0.0 { -1.0 } else { 1.0 };
            let scale = sign / mass.sqrt();
            for dof in 0..nb {
                basis[dof * modes + i] = scale * col[dof];
            }
            retained.push(modal.omega_sq[i].max(0.0).sqrt() / (2.0 * std::f64::consts::PI));
        }
        Self::build(&link, modes, basis, retained)
    }

    /// Builds the model on every FEM beam DOF (`z = η`, `2·elements` coordinates): the full
    /// FEM discretisation of the same exact kinematics, the reference the reduced model is
    /// checked against. Costs `O((2N)⁴)` memory; meant for modest `elements`.
    ///
    /// # Errors
    /// As [`ReducedModel::new`].
    pub fn with_full_fem_basis(arm: &ArmParams, elements: usize) -> Result<Self, ModelError> {
        let link = FemModel::new(arm, elements)?;
        let nb = link.dof_count();
        let mut basis = vec![0.0; nb * nb];
        for i in 0..nb {
            basis[i * nb + i] = 1.0;
        }
        Self::build(&link, nb, basis, Vec::new())
    }

    /// The arm parameters the model was built for.
    pub fn arm(&self) -> &ArmParams {
        &self.arm
    }

    /// The precomputed tensors of the equations of motion.
    pub fn tensors(&self) -> ModalTensors<'_> {
        ModalTensors {
            j0: self.j0,
            c: &self.c,
            mw_minus_g: &self.mwg,
            mj: &self.mj,
            kz: &self.kz,
            s3: &self.s3,
            q4: &self.q4,
            tip_w: &self.tip_w,
            tip_slope: &self.tip_slope,
        }
    }

    /// Number of link elements of the underlying FEM mesh.
    pub fn elements(&self) -> usize {
        self.elements
    }

    /// Number of flexible coordinates `n` (length of `z`).
    pub fn flexible_coordinates(&self) -> usize {
        self.n
    }

    /// Number of generalised coordinates, `n + 2`.
    pub fn dofs(&self) -> usize {
        self.n + 2
    }

    /// Speed-0 free-motor FEM natural frequencies of the retained modes, in Hz (empty for the
    /// full-FEM basis).
    pub fn retained_frequencies_hz(&self) -> &[f64] {
        &self.retained_hz
    }

    /// A workspace for `ReducedModel::derivatives` sized for this model.
    pub fn workspace(&self) -> EvalWorkspace {
        let n = self.n;
        EvalWorkspace {
            r: vec![0.0; n * n * n],
            sz: vec![0.0; n * n],
            m: vec![0.0; (n + 1) * (n + 1)],
            v: vec![0.0; n + 1],
            hz: vec![0.0; n],
        }
    }

    /// Builds the generalised dissipative forces of `damping` on this model.
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] if `damping` is invalid.
    pub fn damping_forces(&self, damping: &Damping) -> Result<DampingForces, ModelError> {
        damping.validate()?;
        let n = self.n;
        let mut link = Vec::new();
        if damping.link_damping_ratio > 0.0 {
            let mj = DMatrix::from_row_slice(n, n, &self.mj);
            let phi = &self.clamped_vectors;
            let diag = DMatrix::from_diagonal(&DVector::from_iterator(
                n,
                self.clamped_omega
                    .iter()
                    .map(|w| 2.0 * damping.link_damping_ratio * w),
            ));
            let d = &mj * phi * diag * phi.transpose() * &mj;
            link = vec![0.0; n * n];
            for i in 0..n {
                for j in 0..n {
                    link[i * n + j] = 0.5 * (d[(i, j)] + d[(j, i)]);
                }
            }
        }
        Ok(DampingForces {
            joint: damping.joint_damping,
            motor: damping.motor_friction,
            link,
            settings: *damping,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Relative tolerance of a central finite difference with step 1e-6 on O(1) data.
    const FD_TOLERANCE: f64 = 1e-6;

    /// A faer matrix of the FEM assembly as a nalgebra one, for the products below.
    fn dense(m: faer::MatRef<'_, f64>) -> DMatrix<f64> {
        DMatrix::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)])
    }

    /// A nalgebra matrix as a faer one, for the eigen-solve.
    fn faer_of(m: &DMatrix<f64>) -> Mat<f64> {
        Mat::from_fn(m.nrows(), m.ncols(), |i, j| m[(i, j)])
    }

    fn state(model: &ReducedModel) -> (Vec<f64>, Vec<f64>) {
        let d = model.dofs();
        let mut q = vec![0.0; d];
        let mut v = vec![0.0; d];
        q[0] = 0.3;
        q[1] = 0.1;
        v[0] = 4.0;
        v[1] = 7.0;
        for i in 0..model.flexible_coordinates() {
            q[2 + i] = 0.05 / (1.0 + i as f64).powi(2) * if i % 2 == 0 { 1.0 } else { -1.0 };
            v[2 + i] = 0.4 / (1.0 + i as f64);
        }
        (q, v)
    }

    #[test]
    fn clamped_link_modes_match_the_textbook_cantilever() {
        // Hub-clamped link modes of the full basis, from this module's own quadrature of
        // Kz and Mw: with mp = Jp = 0 they are the cantilever's, βL = 1.87510, 4.69409,
        // 7.85476 (Meirovitch, Elements of Vibration Analysis, Table 8.1), to the accuracy of
        // 20 Hermite elements (error ∝ N⁻⁴: 1.6e-5 on the third mode).
        let arm = ArmParams {
            payload_mass: 0.0,
            payload_inertia: 0.0,
            ..ArmParams::default()
        };
        let m = ReducedModel::with_full_fem_basis(&arm, 20).unwrap();
        let scale = (arm.flexural_rigidity / arm.mass_per_length).sqrt();
        for (w, bl) in m
            .clamped_omega
            .iter()
            .zip([1.875_104_07, 4.694_091_13, 7.854_757_44])
        {
            let exact = bl * bl * scale;
            assert!((w / exact - 1.0).abs() < 3e-5, "{w} vs {exact}");
        }
    }

    #[test]
    fn momenta_and_gradient_match_finite_differences_of_the_lagrangian() {
        let arm = ArmParams::default();
        let model = ReducedModel::new(&arm, 4, 8).unwrap();
        let (q, v) = state(&model);
        let d = model.dofs();
        let mut p = vec![0.0; d];
        model.momenta(&q, &v, &mut p);
        let grad = model.kinetic_gradient(&q, &v);
        let h = 1e-6;
        for i in 0..d {
            let mut vp = v.clone();
            let mut vm = v.clone();
            vp[i] += h;
            vm[i] -= h;
            let fd = (model.lagrangian(&q, &vp) - model.lagrangian(&q, &vm)) / (2.0 * h);
            assert!(
                (fd - p[i]).abs() < FD_TOLERANCE * (1.0 + p[i].abs()),
                "p[{i}] {fd} vs {}",
                p[i]
            );
            let mut qp = q.clone();
            let mut qm = q.clone();
            qp[i] += h;
            qm[i] -= h;
            let fd = (model.kinetic_energy(&qp, &v) - model.kinetic_energy(&qm, &v)) / (2.0 * h);
            assert!(
                (fd - grad[i]).abs() < FD_TOLERANCE * (1.0 + grad[i].abs()),
                "dT/dq[{i}] {fd} vs {}",
                grad[i]
            );
            let fdv = (model.potential_energy(&qp) - model.potential_energy(&qm)) / (2.0 * h);
            let mut qd = vec![0.0; d];
            let mut pd = vec![0.0; d];
            let forces = model.damping_forces(&Damping::default()).unwrap();
            let mut w = model.workspace();
            model
                .derivatives(&q, &p, 0.0, &forces, &mut qd, &mut pd, &mut w)
                .unwrap();
            // Euler–Lagrange in Hamiltonian form: ṗ = ∂L/∂q.
            assert!((pd[i] - (fd - fdv)).abs() < FD_TOLERANCE * (1.0 + pd[i].abs()));
            assert!((qd[i] - v[i]).abs() < 1e-9 * (1.0 + v[i].abs()));
        }
    }

    #[test]
    fn fixed_size_kernel_matches_the_general_one() {
        // The compiled-size kernel (tensor re-laid by its last index, contractions as sums
        // of scaled rows) must give the general kernel's q̇, ṗ and dissipation to round-off,
        // and the AVX2 build of it the very same bits.
        let arm = ArmParams::default();
        let damping = Damping {
            link_damping_ratio: 0.02,
            joint_damping: 0.05,
            motor_friction: 0.01,
        };
        for modes in [2, 4, 6, 8] {
            let model = ReducedModel::new(&arm, modes, 8).unwrap();
            let forces = model.damping_forces(&damping).unwrap();
            let (q, v) = state(&model);
            let d = model.dofs();
            let mut p = vec![0.0; d];
            model.momenta(&q, &v, &mut p);
            let mut w = model.workspace();
            let (mut qd0, mut pd0) = (vec![0.0; d], vec![0.0; d]);
            let general = model
                .derivatives_n::<0>(&q, &p, 1.5, &forces, &mut qd0, &mut pd0, &mut w)
                .unwrap();
            let (mut qd1, mut pd1) = (vec![0.0; d], vec![0.0; d]);
            let fixed = match modes {
                2 => model.derivatives_fixed::<2, 3>(&q, &p, 1.5, &forces, &mut qd1, &mut pd1),
                4 => model.derivatives_fixed::<4, 5>(&q, &p, 1.5, &forces, &mut qd1, &mut pd1),
                6 => model.derivatives_fixed::<6, 7>(&q, &p, 1.5, &forces, &mut qd1, &mut pd1),
                _ => model.derivatives_fixed::<8, 9>(&q, &p, 1.5, &forces, &mut qd1, &mut pd1),
            }
            .unwrap();
            // Both kernels are backward stable, so they differ by about cond(M)·ε (the same
            // sums in another order): the tolerance is 100·cond(M)·ε, with cond(M) of this
            // state's mass matrix (≈ 1e3 at 2–4 modes, far larger at 8 modes on 8 elements,
            // where even the general kernel recovers q̇ = 0.4 only to ≈ 1e-8). A wrong or
            // missing term is O(|z|²) ≈ 1e-3 relative here.
            let ev = model.mass_matrix(&q).symmetric_eigen().eigenvalues;
            let cond = ev.max() / ev.min();
            let tol = 100.0 * cond * f64::EPSILON;
            let scale = pd0.iter().chain(&qd0).fold(0.0f64, |m, x| m.max(x.abs()));
            for i in 0..d {
                assert!(
                    (qd0[i] - qd1[i]).abs() < tol * scale,
                    "{modes}: q̇[{i}] {} vs {} (cond {cond:.2e})",
                    qd0[i],
                    qd1[i]
                );
                assert!(
                    (pd0[i] - pd1[i]).abs() < tol * scale,
                    "{modes}: ṗ[{i}] {} vs {} (cond {cond:.2e})",
                    pd0[i],
                    pd1[i]
                );
            }
            assert!((general.dissipated - fixed.dissipated).abs() < tol * general.dissipated);
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                let (mut qd2, mut pd2) = (vec![0.0; d], vec![0.0; d]);
                // SAFETY: AVX2 is available (checked above).
                let wide = unsafe {
                    model.derivatives_avx2(&q, &p, 1.5, &forces, &mut qd2, &mut pd2, &mut w)
                }
                .unwrap();
                assert_eq!(wide.dissipated.to_bits(), fixed.dissipated.to_bits());
                for i in 0..d {
                    assert_eq!(qd2[i].to_bits(), qd1[i].to_bits(), "{modes}: q̇[{i}]");
                    assert_eq!(pd2[i].to_bits(), pd1[i].to_bits(), "{modes}: ṗ[{i}]");
                }
            }
        }
    }

    #[test]
    fn geometric_tensor_equals_tension_weighted_slopes() {
        // G = ∫ρ(R+s)A + mp(R+L)A(L) must equal ∫P̂ψ'ψ'ᵀ (integration by parts, MODEL.md §4.2).
        let arm = ArmParams::default();
        let model = ReducedModel::new(&arm, 4, 8).unwrap();
        let fem = FemModel::new(&arm, 8).unwrap();
        let n = model.n;
        let e = DMatrix::from_row_slice(2 * 8, n, &model.basis);
        let gp = e.transpose() * dense(fem.stiffness_geometric()) * &e;
        let mwp = e.transpose() * dense(fem.mass_softening()) * &e;
        for i in 0..n {
            for j in 0..n {
                assert!((gp[(i, j)] - model.g[i * n + j]).abs() < 1e-12 * (1.0 + gp[(i, j)].abs()));
                assert!((mwp[(i, j)] - model.mw[i * n + j]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn rest_linearisation_reproduces_the_retained_fem_frequencies() {
        let arm = ArmParams::default();
        for modes in [2, 4, 8] {
            let model = ReducedModel::new(&arm, modes, 10).unwrap();
            let (m, k) = model.linearised(0.0);
            let w2 = solve_symmetric_definite(faer_of(&m).as_ref(), faer_of(&k).as_ref(), None)
                .unwrap()
                .omega_sq;
            for (i, f) in model.retained_frequencies_hz().iter().enumerate() {
                let fr = w2[i + 1].sqrt() / (2.0 * std::f64::consts::PI);
                assert!((fr / f - 1.0).abs() < 1e-9, "mode {i}: {fr} vs {f}");
            }
        }
    }

    #[test]
    fn linearisation_about_steady_rotation_is_the_fem_with_softening() {
        // Finite-difference Jacobian of the Hamiltonian equations at θ̇ = Ω, z = 0 must be
        // [[0, M0⁻¹], [−K(Ω), 0]] with K_zz(Ω) = Eᵀ(Kb + Ω²(G − Mw))E, the §4.2 FEM with
        // softening projected on the basis E (matrices from the link assembly).
        let arm = ArmParams::default();
        let elements = 8;
        let model = ReducedModel::new(&arm, 4, elements).unwrap();
        let fem = FemModel::new(&arm, elements).unwrap();
        let n = model.n;
        let d = model.dofs();
        let e = DMatrix::from_row_slice(2 * elements, n, &model.basis);
        let omega = 10.0;
        let sys = fem
            .system(omega, Boundary::FreeMotor, Centrifugal::StiffeningSoftening)
            .unwrap();
        let kb_omega = dense(sys.stiffness.as_ref())
            .view((2, 2), (2 * elements, 2 * elements))
            .into_owned();
        let kzz = e.transpose() * kb_omega * &e;
        let mut full = DMatrix::zeros(2 + 2 * elements, d);
        full[(0, 0)] = 1.0;
        full[(1, 1)] = 1.0;
        full.view_mut((2, 2), (2 * elements, n)).copy_from(&e);
        let m0 = full.transpose() * dense(sys.mass.as_ref()) * &full;
        let minv = m0.clone().try_inverse().unwrap();
        // Steady rotation state.
        let mut y = vec![0.0; 2 * d];
        let mut qdot = vec![0.0; d];
        qdot[0] = omega;
        qdot[1] = omega;
        let mut p = vec![0.0; d];
        model.momenta(&y[..d], &qdot, &mut p);
        y[d..].copy_from_slice(&p);
        let forces = model.damping_forces(&Damping::default()).unwrap();
        let mut w = model.workspace();
        let f = |y: &[f64], w: &mut EvalWorkspace| {
            let mut out = vec![0.0; 2 * d];
            let (fq, fp) = out.split_at_mut(d);
            model
                .derivatives(&y[..d], &y[d..], 0.0, &forces, fq, fp, w)
                .unwrap();
            out
        };
        let f0 = f(&y, &mut w);
        // Steady rotation is an equilibrium of the deformation.
        for a in 0..n {
            assert!(f0[d + 2 + a].abs() < 1e-12);
        }
        let h = 1e-6;
        for j in 0..2 * d {
            let mut yp = y.clone();
            let mut ym = y.clone();
            yp[j] += h;
            ym[j] -= h;
            let (fp, fm) = (f(&yp, &mut w), f(&ym, &mut w));
            for i in 0..2 * d {
                let num = (fp[i] - fm[i]) / (2.0 * h);
                let exact = match (i < d, j < d) {
                    (true, true) => 0.0,
                    (true, false) => minv[(i, j - d)],
                    (false, true) => {
                        let (r, c) = (i - d, j);
                        if r < 2 || c < 2 {
                            let k = arm.joint_stiffness;
                            let kk = [[k, -k], [-k, k]];
                            if r < 2 && c < 2 { -kk[r][c] } else { 0.0 }
                        } else {
                            -kzz[(r - 2, c - 2)]
                        }
                    }
                    (false, false) => 0.0,
                };
                let scale = 1.0 + exact.abs();
                assert!(
                    (num - exact).abs() < 1e-5 * scale,
                    "J[{i}][{j}] = {num}, §4.2 gives {exact}"
                );
            }
        }
    }
}
