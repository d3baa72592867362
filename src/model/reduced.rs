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

/// 6-point Gauss–Legendre nodes on [−1, 1].
const GAUSS6_X: [f64; 6] = [
    -0.932_469_514_203_152,
    -0.661_209_386_466_264_5,
    -0.238_619_186_083_196_9,
    0.238_619_186_083_196_9,
    0.661_209_386_466_264_5,
    0.932_469_514_203_152,
];
/// 6-point Gauss–Legendre weights.
const GAUSS6_W: [f64; 6] = [
    0.171_324_492_379_170_3,
    0.360_761_573_048_138_6,
    0.467_913_934_572_691,
    0.467_913_934_572_691,
    0.360_761_573_048_138_6,
    0.171_324_492_379_170_3,
];
/// 3-point Gauss–Legendre nodes on [−1, 1].
const GAUSS3_X: [f64; 3] = [-0.774_596_669_241_483_4, 0.0, 0.774_596_669_241_483_4];
/// 3-point Gauss–Legendre weights.
const GAUSS3_W: [f64; 3] = [5.0 / 9.0, 8.0 / 9.0, 5.0 / 9.0];

/// `Σ aᵢbᵢ` over the common length.
#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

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
const fn pairs(n: usize) -> usize {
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

    /// The model on the `n` columns of `basis` (row-major `2·elements × n`) over the
    /// assembled `link`, whose elements and hub-side inertia it shares.
    fn build(
        link: &FemModel,
        n: usize,
        basis: Vec<f64>,
        retained_hz: Vec<f64>,
    ) -> Result<Self, ModelError> {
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
        let mut s3 = vec![0.0; n2 * n];
        for k in 0..n {
            for j in 0..n {
                for m in 0..n {
                    s3[(k * n + j) * n + m] = 0.5
                        * (c3[(k * n + j) * n + m] + c3[(k * n + m) * n + j])
                        - 0.5 * c3[(j * n + m) * n + k];
                }
            }
        }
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
        let (mut y_pairs, mut b_pairs) = (Vec::new(), Vec::new());
        if matches!(n, 2 | 4 | 6 | 8) {
            let np = pairs(n);
            let list: Vec<(usize, usize)> =
                (0..n).flat_map(|j| (j..n).map(move |l| (j, l))).collect();
            let q4_at = |i: usize, j: usize, k: usize, l: usize| q4[((i * n + j) * n + k) * n + l];
            y_pairs = vec![0.0; np * np];
            b_pairs = vec![0.0; np * np];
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
        }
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

    /// Fills `R_ijk = Σ_l Q4_ijkl z_l` and `Sz_kj = Σ_m S_kjm z_m`, then the arm mass matrix
    /// `M(z)` (row-major `(n+1)²`, index 0 = θ) into `w.m`.
    #[inline]
    fn fill_mass(&self, z: &[f64], w: &mut EvalWorkspace) {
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
    fn fill_mass_n<const N: usize>(&self, z: &[f64], w: &mut EvalWorkspace) {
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
    fn derivatives_avx2(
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
    fn derivatives_fixed<const N: usize, const N1: usize>(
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
        let n1 = n + 1;
        let z = &q[2..2 + n];
        self.fill_mass_n::<0>(z, w);
        let arm_v = &qdot[1..2 + n];
        p[0] = self.arm.motor_inertia * qdot[0];
        for (pi, row) in p[1..2 + n].iter_mut().zip(w.m.chunks_exact(n1)) {
            *pi = dot(row, arm_v);
        }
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

    /// [`ReducedModel::derivatives`] with the size known at compile time (`0`: runtime).
    #[inline(always)]
    fn derivatives_n<const N: usize>(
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
    fn velocities_avx2(&self, q: &[f64], p: &[f64], qdot: &mut [f64]) -> Result<(), usize> {
        self.velocities_sized(q, p, qdot)
    }

    /// Dispatch of [`ReducedModel::velocities_fixed`] on the compiled sizes.
    #[inline(always)]
    fn velocities_sized(&self, q: &[f64], p: &[f64], qdot: &mut [f64]) -> Result<(), usize> {
        match self.n {
            2 => self.velocities_fixed::<2, 3>(q, p, qdot),
            4 => self.velocities_fixed::<4, 5>(q, p, qdot),
            6 => self.velocities_fixed::<6, 7>(q, p, qdot),
            8 => self.velocities_fixed::<8, 9>(q, p, qdot),
            _ => unreachable!("velocities_sized is called for the compiled sizes only"),
        }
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

    /// [`ReducedModel::velocities_with`] for any size, on the workspace.
    fn velocities_general(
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

    /// Beam shape `w(s)` and slope `w'(s)` at arc length `s ∈ [0, L]` for coordinates `z`.
    pub fn shape_at(&self, z: &[f64], s: f64) -> (f64, f64) {
        let n = self.n;
        let le = self.arm.link_length / self.elements as f64;
        let e = ((s / le).floor() as usize).min(self.elements - 1);
        let xi = ((s - e as f64 * le) / le).clamp(0.0, 1.0);
        let sv = HermiteElement::new(le).shape(xi);
        let (mut w, mut ws) = (0.0, 0.0);
        for (a, dof) in element_dofs(e).into_iter().enumerate() {
            if let Some(gd) = dof {
                let mut eta = 0.0;
                for i in 0..n {
                    eta += self.basis[gd * n + i] * z[i];
                }
                w += sv.n[a] * eta;
                ws += sv.d1[a] * eta;
            }
        }
        (w, ws)
    }

    /// Tip kinematics for state `q` and rates `q̇`.
    pub fn tip(&self, q: &[f64], qdot: &[f64]) -> TipState {
        let n = self.n;
        let z = &q[2..];
        let zd = &qdot[2..];
        let (mut w, mut wd, mut ws, mut u) = (0.0, 0.0, 0.0, 0.0);
        for i in 0..n {
            w += self.tip_w[i] * z[i];
            wd += self.tip_w[i] * zd[i];
            ws += self.tip_slope[i] * z[i];
            let mut az = 0.0;
            for j in 0..n {
                az += self.tip_a[i * n + j] * z[j];
            }
            u += 0.5 * az * z[i];
        }
        let x_hub = self.arm.hub_radius + self.arm.link_length - u;
        let (sn, cs) = q[1].sin_cos();
        TipState {
            deflection: w,
            deflection_rate: wd,
            slope: ws,
            foreshortening: u,
            position: [cs * x_hub - sn * w, sn * x_hub + cs * w],
        }
    }

    /// Projects the beam field `f(s)` (sampled through `field`) onto this basis in the
    /// link-mass-weighted least-squares sense: `z = (∫ρψψᵀ)⁻¹ ∫ρ ψ f ds`.
    pub(crate) fn project_field(&self, field: impl Fn(f64) -> f64, out: &mut [f64]) {
        let n = self.n;
        let le = self.arm.link_length / self.elements as f64;
        let element = HermiteElement::new(le);
        let rho = self.arm.mass_per_length;
        out.iter_mut().for_each(|o| *o = 0.0);
        for e in 0..self.elements {
            for gp in 0..6 {
                let xi = 0.5 * (1.0 + GAUSS6_X[gp]);
                let wt = 0.5 * le * GAUSS6_W[gp] * rho;
                let s = (e as f64 + xi) * le;
                let f = field(s);
                let nf = element.shape(xi).n;
                for (a, dof) in element_dofs(e).into_iter().enumerate() {
                    if let Some(gd) = dof {
                        for i in 0..n {
                            out[i] += wt * f * nf[a] * self.basis[gd * n + i];
                        }
                    }
                }
            }
        }
        cholesky_solve(&self.link_mass_chol, n, out);
    }

    /// Beam-field value `w(s)` at `s` for coordinates `z` (deflection only).
    pub(crate) fn field_at(&self, z: &[f64], s: f64) -> f64 {
        self.shape_at(z, s).0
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
