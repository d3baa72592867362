//! Natural frequencies and mode shapes of the rotating arm from the FEM model (MODEL.md §4.2).
//!
//! At steady hub speed `Ω` the linearised arm obeys `M q̈ + K(Ω) q = 0` over
//! `q = [θm, θ, η]`, with (MODEL.md §4.2)
//!
//! ```text
//! M = | Jm  0   0  |      K(Ω) = |  k  −k   0                  |
//!     | 0   J0  bᵀ |             | −k   k   0                  |
//!     | 0   b   Mb |             |  0   0   Kb + Ω²(G − ε Mw)  |
//! ```
//!
//! and each [`Boundary`] keeps a subset of the coordinates: free motor all of `q`; locked
//! motor `[θ, η]`; rigid joint `[θ, η]` with `θm ≡ θ` (inertia `J0 + Jm`, no spring); locked
//! hub `η` only. The natural frequencies are the roots of the generalised symmetric-definite
//! eigenproblem $K x = \omega^2 M x$, solved by [`solve_symmetric_definite`]:
//!
//! 1. where the boundary leaves the arm free to turn (free motor, rigid joint), the rigid-body
//!    mode `r` (`θm = θ = 1`, `η = 0`; `K r = 0` exactly at every `Ω`, since the beam block
//!    acts on `η` only and the spring on `θm − θ`) is deflated analytically: the flexible modes
//!    are `M`-orthogonal to `r`, so one coordinate is eliminated through the constraint
//!    `rᵀ M x = 0` and the problem is solved on that complement; no zero eigenvalue is ever
//!    searched for with a tolerance;
//! 2. Cholesky `M̃ = L Lᵀ`, symmetric eigen-decomposition of `L⁻¹ K̃ L⁻ᵀ`, back-substitution
//!    `x = L⁻ᵀ u`, explicit sort by eigenvalue (ascending) and `M`-normalisation;
//! 3. each eigenvalue is then replaced by the Rayleigh quotient `xᵀK x / xᵀM x` of its
//!    vector: the eigen-solver's absolute error is `≈ ε_mach ‖L⁻¹KL⁻ᵀ‖ = ε_mach ω²_max`, which
//!    for fine meshes is a large relative error on the fundamental, while the Rayleigh
//!    quotient's error is quadratic in the vector's error.
//!
//! `K(Ω)` restricted to the flexible subspace is positive definite exactly when every `ω²` is
//! positive (Sylvester's law of inertia); otherwise the answer is flagged `stable: false` and
//! only the positive `ω²` give frequencies. For a valid arm (`R ≥ 0`) this does not happen:
//! `G − Mw` is positive semi-definite on clamped fields, since
//! `∫P̂ w'² ds ≥ ∫ρ w² ds + mp w(L)²` whenever `w(0) = 0` (the rotating-string bound, equality
//! only for the rigid rotation `w ∝ s`, which the clamp excludes), so `K(Ω)` stays positive
//! definite at every speed, with or without softening. The flag guards the general solver.
//!
//! Accuracy of this dense path, used by [`FemModel::modes`] (measured on the uniform
//! cantilever against its exact roots, and on the default arm): rounding adds ≲ 1e-9
//! (relative) to the fundamental's `ω²` for `N ≤ 80`; beyond, the rounding floor of a dense
//! solve of this pencil, `∝ ε_mach ω²_max/ω²_1 ∝ N⁴`, takes over (≈ 6e-9 at `N = 160`,
//! ≈ 2e-7 at `N = 400`). The residual `‖Kx − ω²Mx‖` is at the backward-stable level
//! `ε_mach (‖K‖ + ω²‖M‖)‖x‖` for every mode.
//!
//! [`FemModel::spectrum`] needs eigenvalues only and takes a banded path instead, `O(N)` per
//! step, with the coordinates ordered `[η, angles]`: `K − σM` is then banded (half-bandwidth
//! 3) plus one dense row/column per angle, and its `LDLᵀ` (band first, then the `≤ 2 × 2`
//! Schur complement of the angles) gives by Sylvester's law of inertia the number of
//! eigenvalues below `σ` (the rigid-body mode, exactly 0, is subtracted; no deflation
//! needed). Each of the lowest `m` flexible eigenvalues is isolated by these counts
//! (bisection in `log σ`), then refined by Rayleigh-quotient iteration whose every
//! factorisation also tightens the bracket, so no eigenvalue is missed or counted twice. The
//! quotient's numerator is the strain energy summed over the Gauss points with curvatures
//! from nodal differences, which rounds at `≈ ε N` instead of `ε N⁴` relative: the
//! cantilever's fundamental follows the `h⁴` law down to 7e-13 at `N = 400`. A case the
//! banded path cannot certify (beam block of `K(Ω)` not positive definite, non-monotone
//! counts, no convergence) is answered by the dense path.

use faer::diag::Diag;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor as llt_factor;
use faer::linalg::evd::{self, ComputeEigenvectors, SelfAdjointEvdParams};
use faer::linalg::solvers::LltError;
use faer::linalg::{matmul, triangular_solve};
use faer::{Accum, Mat, MatRef, Par};

use crate::model::assembly::BAND;
use crate::model::params::check_hub_speed;
use crate::model::{Boundary, Centrifugal, FemModel, Method, ModelError, Spectrum};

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

/// The system matrices of one boundary variant, over its own coordinates.
///
/// Coordinates (subsets of `q = [θm, θ, η]`): free motor `[θm, θ, η]`; locked motor
/// `[θ, η]`; rigid joint `[θ, η]` (with `θm ≡ θ`); locked hub `η`.
#[derive(Debug, Clone)]
pub struct SystemMatrices {
    /// Boundary the matrices are for.
    pub boundary: Boundary,
    /// Mass matrix `M` over the boundary's coordinates (kg·m² / kg·m / kg entries).
    pub mass: Mat<f64>,
    /// Stiffness matrix `K(Ω)` over the boundary's coordinates.
    pub stiffness: Mat<f64>,
}

impl SystemMatrices {
    /// Number of angle coordinates ahead of `η` in this boundary's layout.
    fn angles(&self) -> usize {
        angle_count(self.boundary)
    }

    /// The rigid-body mode (unnormalised) where the boundary has one.
    pub fn rigid_body_mode(&self) -> Option<Vec<f64>> {
        let n = self.mass.nrows();
        let mut r = vec![0.0; n];
        match self.boundary {
            Boundary::FreeMotor => {
                r[0] = 1.0;
                r[1] = 1.0;
            }
            Boundary::RigidJoint => r[0] = 1.0,
            Boundary::LockedMotor | Boundary::LockedHub => return None,
        }
        Some(r)
    }

    /// Maps a vector over this boundary's coordinates to the full `q = [θm, θ, η]` layout:
    /// locked angles are 0, the rigid joint sets `θm = θ`.
    ///
    /// # Panics
    /// If `x` does not have this boundary's coordinate count.
    #[track_caller]
    pub fn to_full(&self, x: &[f64]) -> Vec<f64> {
        assert_eq!(x.len(), self.mass.nrows(), "coordinate count");
        let a = self.angles();
        let eta = &x[a..];
        let (theta_m, theta) = match self.boundary {
            Boundary::FreeMotor => (x[0], x[1]),
            Boundary::LockedMotor => (0.0, x[0]),
            Boundary::RigidJoint => (x[0], x[0]),
            Boundary::LockedHub => (0.0, 0.0),
        };
        let mut q = Vec::with_capacity(eta.len() + 2);
        q.push(theta_m);
        q.push(theta);
        q.extend_from_slice(eta);
        q
    }

    /// Restricts a full-layout `q = [θm, θ, η]` to this boundary's coordinates (drops the
    /// locked angles; the rigid joint keeps `θ`).
    ///
    /// # Panics
    /// If `q` is shorter than 2.
    #[track_caller]
    pub fn from_full(&self, q: &[f64]) -> Vec<f64> {
        assert!(q.len() >= 2, "q must hold θm and θ");
        match self.boundary {
            Boundary::FreeMotor => q.to_vec(),
            Boundary::LockedMotor | Boundary::RigidJoint => q[1..].to_vec(),
            Boundary::LockedHub => q[2..].to_vec(),
        }
    }
}

fn angle_count(boundary: Boundary) -> usize {
    match boundary {
        Boundary::FreeMotor => 2,
        Boundary::LockedMotor | Boundary::RigidJoint => 1,
        Boundary::LockedHub => 0,
    }
}

/// Natural modes of the arm at one hub speed, for one boundary and centrifugal model.
#[derive(Debug, Clone)]
pub struct ModalSolution {
    /// Hub speed Ω in rad/s.
    pub hub_speed_rad_s: f64,
    /// Drive-side boundary condition.
    pub boundary: Boundary,
    /// Centrifugal model.
    pub centrifugal: Centrifugal,
    /// Number of link elements of the FEM model.
    pub elements: usize,
    /// `false` when `K(Ω)` restricted to the flexible subspace is not positive definite
    /// (some `ω² ≤ 0`: buckling / divergence at this speed).
    pub stable: bool,
    /// Flexible-mode eigenvalues `ω²` in rad²/s², ascending; all `> 0` iff `stable`.
    pub omega_sq: Vec<f64>,
    /// Flexible mode shapes, one column per entry of `omega_sq`, in the full layout
    /// `q = [θm, θ, η]` (`2N + 2` rows; locked angles 0, rigid joint `θm = θ`). They are
    /// normalised by the free-motor mass matrix of MODEL.md §4.2, which for every boundary
    /// equals the boundary's own mass on these vectors: `xᵢᵀ M xⱼ = δᵢⱼ`.
    pub vectors: Mat<f64>,
    /// The rigid-body mode `[1, 1, 0, …]/√(J0 + Jm)` in the same layout and normalisation
    /// (free motor, rigid joint); `None` for the locked boundaries.
    pub rigid_body: Option<Vec<f64>>,
}

impl ModalSolution {
    /// Natural frequencies `√ω² / 2π` in Hz of the modes with `ω² > 0`, ascending.
    pub fn frequencies_hz(&self) -> Vec<f64> {
        self.omega_sq
            .iter()
            .filter(|&&w2| w2 > 0.0)
            .map(|&w2| w2.sqrt() / std::f64::consts::TAU)
            .collect()
    }

    /// Number of flexible modes.
    pub fn len(&self) -> usize {
        self.omega_sq.len()
    }

    /// Whether there is no flexible mode (never the case for a valid model).
    pub fn is_empty(&self) -> bool {
        self.omega_sq.is_empty()
    }
}

impl FemModel {
    /// Number of flexible modes the model has for `boundary`: `2N + 1` with the motor (free
    /// or locked) and hub both present, `2N` for the rigid joint and the locked hub.
    pub fn flexible_mode_count(&self, boundary: Boundary) -> usize {
        let n = self.dof_count();
        match boundary {
            Boundary::FreeMotor | Boundary::LockedMotor => n + 1,
            Boundary::RigidJoint | Boundary::LockedHub => n,
        }
    }

    /// The mass and stiffness matrices of MODEL.md §4.2 at hub speed `hub_speed_rad_s`,
    /// reduced to `boundary`'s coordinates (see [`SystemMatrices`]).
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] named `hub_speed` if the speed is not finite or
    /// `|Ω| > 1e4` rad/s.
    pub fn system(
        &self,
        hub_speed_rad_s: f64,
        boundary: Boundary,
        centrifugal: Centrifugal,
    ) -> Result<SystemMatrices, ModelError> {
        check_hub_speed(hub_speed_rad_s)?;
        let arm = self.arm();
        let (jm, k) = (arm.motor_inertia, arm.joint_stiffness);
        let nb = self.dof_count();
        let a = angle_count(boundary);
        let n = a + nb;
        let kb = self.beam_stiffness(hub_speed_rad_s, centrifugal);
        let mb = self.mass_beam();
        let b = self.coupling();
        let mut mass = Mat::<f64>::zeros(n, n);
        let mut stiffness = Mat::<f64>::zeros(n, n);
        for i in 0..nb {
            for j in 0..nb {
                mass[(a + i, a + j)] = mb[(i, j)];
                stiffness[(a + i, a + j)] = kb[(i, j)];
            }
        }
        // Index of θ, whose row couples to η through b.
        let hub = match boundary {
            Boundary::FreeMotor => Some(1),
            Boundary::LockedMotor | Boundary::RigidJoint => Some(0),
            Boundary::LockedHub => None,
        };
        if let Some(t) = hub {
            for i in 0..nb {
                mass[(t, a + i)] = b[i];
                mass[(a + i, t)] = b[i];
            }
        }
        let j0 = self.hub_side_inertia();
        match boundary {
            Boundary::FreeMotor => {
                mass[(0, 0)] = jm;
                mass[(1, 1)] = j0;
                stiffness[(0, 0)] = k;
                stiffness[(0, 1)] = -k;
                stiffness[(1, 0)] = -k;
                stiffness[(1, 1)] = k;
            }
            Boundary::LockedMotor => {
                mass[(0, 0)] = j0;
                stiffness[(0, 0)] = k;
            }
            Boundary::RigidJoint => mass[(0, 0)] = j0 + jm,
            Boundary::LockedHub => {}
        }
        Ok(SystemMatrices {
            boundary,
            mass,
            stiffness,
        })
    }

    /// All flexible modes at hub speed `hub_speed_rad_s` for `boundary` and `centrifugal`
    /// (MODEL.md §4.2), the rigid-body mode deflated analytically where there is one.
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] named `hub_speed` for a non-finite speed or
    /// `|Ω| > 1e4` rad/s ([`MAX_HUB_SPEED_RAD_S`](crate::model::MAX_HUB_SPEED_RAD_S)); the errors of
    /// [`solve_symmetric_definite`] (not expected for a validated arm).
    pub fn modes(
        &self,
        hub_speed_rad_s: f64,
        boundary: Boundary,
        centrifugal: Centrifugal,
    ) -> Result<ModalSolution, ModelError> {
        let sys = self.system(hub_speed_rad_s, boundary, centrifugal)?;
        let rigid = sys.rigid_body_mode();
        let sol =
            solve_symmetric_definite(sys.mass.as_ref(), sys.stiffness.as_ref(), rigid.as_deref())?;
        let full_rows = self.dof_count() + 2;
        let count = sol.omega_sq.len();
        let mut vectors = Mat::<f64>::zeros(full_rows, count);
        let mut x = vec![0.0; sol.vectors.nrows()];
        for c in 0..count {
            for (i, xi) in x.iter_mut().enumerate() {
                *xi = sol.vectors[(i, c)];
            }
            for (i, v) in sys.to_full(&x).into_iter().enumerate() {
                vectors[(i, c)] = v;
            }
        }
        let rigid_body = rigid.map(|_| {
            let norm = (self.hub_side_inertia() + self.arm().motor_inertia).sqrt();
            let mut r = vec![0.0; full_rows];
            r[0] = 1.0 / norm;
            r[1] = 1.0 / norm;
            r
        });
        let stable = sol.omega_sq.iter().all(|&w2| w2 > 0.0);
        Ok(ModalSolution {
            hub_speed_rad_s,
            boundary,
            centrifugal,
            elements: self.elements(),
            stable,
            omega_sq: sol.omega_sq,
            vectors,
            rigid_body,
        })
    }

    /// The lowest `modes` flexible natural frequencies at hub speed `hub_speed_rad_s`.
    ///
    /// When the arm is unstable at that speed (`stable: false`), `frequencies_hz` keeps only
    /// those of the `modes` lowest eigenvalues that are still positive.
    ///
    /// # Errors
    /// As [`FemModel::modes`], and [`ModelError::InvalidParameter`] named `modes` when
    /// `modes` is 0 or exceeds [`FemModel::flexible_mode_count`].
    pub fn spectrum(
        &self,
        hub_speed_rad_s: f64,
        boundary: Boundary,
        centrifugal: Centrifugal,
        modes: usize,
    ) -> Result<Spectrum, ModelError> {
        check_hub_speed(hub_speed_rad_s)?;
        let available = self.flexible_mode_count(boundary);
        if modes == 0 || modes > available {
            return Err(ModelError::InvalidParameter {
                name: "modes",
                range: "1..=2N+1 (free or locked motor), 1..=2N (rigid joint, locked hub), N = model.elements",
                value: modes as f64,
            });
        }
        if let Some(omega_sq) =
            ArrowPencil::new(self, hub_speed_rad_s, boundary, centrifugal).lowest(modes)
        {
            return Ok(Spectrum {
                hub_speed_rad_s,
                boundary,
                centrifugal,
                method: Method::Fem {
                    elements: self.elements(),
                },
                stable: true,
                frequencies_hz: omega_sq
                    .iter()
                    .map(|&w2| w2.sqrt() / std::f64::consts::TAU)
                    .collect(),
            });
        }
        let sol = self.modes(hub_speed_rad_s, boundary, centrifugal)?;
        let frequencies_hz = sol.omega_sq[..modes]
            .iter()
            .filter(|&&w2| w2 > 0.0)
            .map(|&w2| w2.sqrt() / std::f64::consts::TAU)
            .collect();
        Ok(Spectrum {
            hub_speed_rad_s,
            boundary,
            centrifugal,
            method: Method::Fem {
                elements: self.elements(),
            },
            stable: sol.stable,
            frequencies_hz,
        })
    }
}

/// A pivot below this fraction of its row's scale `|K_ii| + |σ M_ii|` makes the count of
/// that factorisation untrusted.
const SMALL_PIVOT: f64 = 1e-10;

/// Rayleigh-quotient iterations allowed per eigenvalue (3–6 are used).
const MAX_REFINEMENTS: usize = 30;

/// The pencil `(K(Ω), M)` of one boundary stored as the banded beam block plus a dense
/// "arrow" of the `a ≤ 2` angle coordinates, ordered `[η, angles]` (the angles last, so that
/// eliminating the banded block first causes no fill-in).
#[derive(Debug)]
struct ArrowPencil {
    /// Beam block size `2N`.
    n: usize,
    /// Number of angle coordinates `a`.
    a: usize,
    /// `k_band[i][d] = K(i, i − d)`, `d = 0..=3` (zero where `i < d`).
    k_band: Vec<[f64; BAND + 1]>,
    /// `m_band[i][d] = M(i, i − d)`.
    m_band: Vec<[f64; BAND + 1]>,
    /// Mass coupling column `M(η, θ)` (`b`), and the position of `θ` among the angles;
    /// `K` has no beam–angle coupling (MODEL.md §4.2).
    coupling: Option<(usize, Vec<f64>)>,
    /// Angle blocks `K_aa`, `M_aa` (row-major `a × a`, only `a × a` of the 2 × 2 used).
    k_aa: [[f64; 2]; 2],
    m_aa: [[f64; 2]; 2],
    /// Number of zero eigenvalues of the full pencil that are the rigid-body mode.
    rigid: usize,
    /// Element-wise evaluation of `xᵀK(Ω)x` for the Rayleigh quotients (`None`: through
    /// the stored band, for pencils that are not a beam).
    energy: Option<StrainEnergy>,
}

/// `xᵀK(Ω)x` summed over the Gauss points as `∫EI w''² + Ω²(∫P̂ w'² − ε ∫ρ w² − ε mp w(L)²)`
/// plus the joint spring's energy, instead of through the assembled `K`.
///
/// Forming `Kx` rounds at `ε |K||x|`, `≈ ε ω²_max/ω²` relative to `xᵀKx` for a smooth mode
/// (the `N⁴` floor of the assembled form); the curvature of an element computed from nodal
/// differences `w₁ − w₂` (exact for close values) rounds only at `≈ ε N` relative, and the
/// quadrature sums non-negative terms. Both forms are the same quadratic form (the rule is
/// exact for these integrands).
#[derive(Debug)]
struct StrainEnergy {
    h: f64,
    ei: f64,
    rho: f64,
    payload_mass: f64,
    /// `Ω²`.
    w2: f64,
    /// 1 with softening, 0 without.
    eps: f64,
    /// `(ξ, weight·h)` of the Gauss rule.
    gauss: [(f64, f64); crate::model::beam::GAUSS_POINTS],
    /// `P̂(s)` at every Gauss point, element by element.
    tension: Vec<[f64; crate::model::beam::GAUSS_POINTS]>,
}

impl StrainEnergy {
    fn new(model: &FemModel, w2: f64, eps: f64) -> Self {
        let arm = model.arm();
        let h = model.element_length();
        let gauss = crate::model::beam::gauss_legendre_unit().map(|(xi, w)| (xi, w * h));
        let tension = (0..model.elements())
            .map(|e| gauss.map(|(xi, _)| arm.tension_per_speed_sq((e as f64 + xi) * h)))
            .collect();
        Self {
            h,
            ei: arm.flexural_rigidity,
            rho: arm.mass_per_length,
            payload_mass: arm.payload_mass,
            w2,
            eps,
            gauss,
            tension,
        }
    }

    /// `ηᵀ(Kb + Ω²(G − ε Mw))η` for the beam coordinates `eta` (length `2N`).
    fn beam_form(&self, eta: &[f64]) -> f64 {
        let h = self.h;
        let (mut bend, mut geo, mut mass) = (0.0, 0.0, 0.0);
        for (e, tension) in self.tension.iter().enumerate() {
            let (w1, t1) = if e == 0 {
                (0.0, 0.0)
            } else {
                (eta[2 * e - 2], eta[2 * e - 1])
            };
            let (w2, t2) = (eta[2 * e], eta[2 * e + 1]);
            let dw = w2 - w1;
            for (&(xi, wh), &p) in self.gauss.iter().zip(tension) {
                let x2 = xi * xi;
                // Hermite derivatives grouped on w₂ − w₁ (MODEL.md §4.2 shape functions).
                let curvature =
                    ((6.0 - 12.0 * xi) * dw / h + (6.0 * xi - 4.0) * t1 + (6.0 * xi - 2.0) * t2)
                        / h;
                let slope = (6.0 * xi - 6.0 * x2) * dw / h
                    + (1.0 - 4.0 * xi + 3.0 * x2) * t1
                    + (3.0 * x2 - 2.0 * xi) * t2;
                bend += wh * curvature * curvature;
                geo += wh * p * slope * slope;
                if self.eps != 0.0 {
                    let w = w1
                        + (3.0 * x2 - 2.0 * x2 * xi) * dw
                        + h * ((xi - 2.0 * x2 + x2 * xi) * t1 + (x2 * xi - x2) * t2);
                    mass += wh * w * w;
                }
            }
        }
        let mut form = self.ei * bend + self.w2 * geo;
        if self.eps != 0.0 {
            let tip = eta[eta.len() - 2];
            form -= self.w2 * self.eps * (self.rho * mass + self.payload_mass * tip * tip);
        }
        form
    }
}

/// Scratch of one factorisation `K − σM = L D Lᵀ` of an [`ArrowPencil`]: banded `L`, `D`,
/// and the arrow's `Y = B⁻¹C` and Schur complement `S = D_aa − Cᵀ Y` (factored in place).
#[derive(Debug)]
struct ArrowFactor {
    l: Vec<[f64; BAND]>,
    d: Vec<f64>,
    /// `C = −σ M(η, θ)` (the only nonzero arrow column), and `Y = B⁻¹ C`.
    c: Vec<f64>,
    y: Vec<f64>,
    /// `LDLᵀ` of the `a × a` Schur complement: `s[0][0]`, `s[1][0]` (multiplier), `s[1][1]`.
    s: [[f64; 2]; 2],
    /// Whether a pivot fell below `1e-10` of its row's scale: the unpivoted elimination may
    /// then have grown enough to spoil the count.
    small_pivot: bool,
}

impl ArrowPencil {
    fn new(
        model: &FemModel,
        hub_speed_rad_s: f64,
        boundary: Boundary,
        centrifugal: Centrifugal,
    ) -> Self {
        let n = model.dof_count();
        let w2 = hub_speed_rad_s * hub_speed_rad_s;
        let eps = if centrifugal.softening() { 1.0 } else { 0.0 };
        let [kb, g, mw, mb] = model.bands();
        let k_band = (0..n)
            .map(|i| std::array::from_fn(|d| kb[i][d] + w2 * (g[i][d] - eps * mw[i][d])))
            .collect();
        let m_band = mb.to_vec();
        let arm = model.arm();
        let (jm, k, j0) = (
            arm.motor_inertia,
            arm.joint_stiffness,
            model.hub_side_inertia(),
        );
        let b = model.coupling().to_vec();
        let (a, coupling, k_aa, m_aa, rigid) = match boundary {
            Boundary::FreeMotor => (
                2,
                Some((1, b)),
                [[k, -k], [-k, k]],
                [[jm, 0.0], [0.0, j0]],
                1,
            ),
            Boundary::LockedMotor => (
                1,
                Some((0, b)),
                [[k, 0.0], [0.0, 0.0]],
                [[j0, 0.0], [0.0, 0.0]],
                0,
            ),
            Boundary::RigidJoint => (
                1,
                Some((0, b)),
                [[0.0; 2]; 2],
                [[j0 + jm, 0.0], [0.0, 0.0]],
                1,
            ),
            Boundary::LockedHub => (0, None, [[0.0; 2]; 2], [[0.0; 2]; 2], 0),
        };
        Self {
            n,
            a,
            k_band,
            m_band,
            coupling,
            k_aa,
            m_aa,
            rigid,
            energy: Some(StrainEnergy::new(model, w2, eps)),
        }
    }

    fn factor_scratch(&self) -> ArrowFactor {
        ArrowFactor {
            l: vec![[0.0; BAND]; self.n],
            d: vec![0.0; self.n],
            c: vec![0.0; self.n],
            y: vec![0.0; self.n],
            s: [[0.0; 2]; 2],
            small_pivot: false,
        }
    }

    /// Factors the beam block `B = K_ηη − σ M_ηη = L D Lᵀ` (no pivoting, band kept) into `f`
    /// and returns its number of negative pivots. A zero pivot is replaced by a tiny positive
    /// one (σ then counts as just below that eigenvalue).
    fn factor_band(&self, sigma: f64, f: &mut ArrowFactor) -> usize {
        // Band of width 3 written out: row i needs L and D of rows i−1..i−3 only, kept in a
        // rolling window (rows before the first act as d = 1, L = 0; their band entries are
        // 0).
        let mut negatives = 0;
        let mut small = false;
        let (mut d1, mut d2, mut d3) = (1.0, 1.0, 1.0);
        // L(i−1, i−2), L(i−1, i−3), L(i−2, i−3).
        let (mut p10, mut p11, mut p20) = (0.0, 0.0, 0.0);
        for (((kr, mr), lrow), dout) in self
            .k_band
            .iter()
            .zip(&self.m_band)
            .zip(f.l.iter_mut())
            .zip(f.d.iter_mut())
        {
            let a = |d: usize| kr[d] - sigma * mr[d];
            let l3 = a(3) / d3;
            let l2 = (a(2) - l3 * p20 * d3) / d2;
            let l1 = (a(1) - l3 * p11 * d3 - l2 * p10 * d2) / d1;
            let mut di = a(0) - l3 * l3 * d3 - l2 * l2 * d2 - l1 * l1 * d1;
            if di == 0.0 {
                di = f64::EPSILON * (kr[0].abs() + (sigma * mr[0]).abs()) + f64::MIN_POSITIVE;
            }
            negatives += usize::from(di < 0.0);
            small |= di.abs() < SMALL_PIVOT * (kr[0].abs() + (sigma * mr[0]).abs());
            *lrow = [l1, l2, l3];
            *dout = di;
            (d3, d2, d1) = (d2, d1, di);
            (p20, p11, p10) = (p10, l2, l1);
        }
        f.small_pivot = small;
        negatives
    }

    /// `z ← B⁻¹ z` with the banded factor in `f`.
    fn solve_band(&self, f: &ArrowFactor, z: &mut [f64]) {
        let (mut z1, mut z2, mut z3) = (0.0, 0.0, 0.0);
        for (zi, l) in z.iter_mut().zip(&f.l) {
            let v = *zi - l[0] * z1 - l[1] * z2 - l[2] * z3;
            *zi = v;
            (z3, z2, z1) = (z2, z1, v);
        }
        for (zi, di) in z.iter_mut().zip(&f.d) {
            *zi /= di;
        }
        // Back substitution: z_i −= L(i+1, i) z_{i+1} + L(i+2, i) z_{i+2} + L(i+3, i) z_{i+3}.
        let (mut z1, mut z2, mut z3) = (0.0, 0.0, 0.0);
        let (mut r1, mut r2, mut r3) = ([0.0; BAND], [0.0; BAND], [0.0; BAND]);
        for (zi, l) in z.iter_mut().zip(&f.l).rev() {
            let v = *zi - r1[0] * z1 - r2[1] * z2 - r3[2] * z3;
            *zi = v;
            (z3, z2, z1) = (z2, z1, v);
            (r3, r2, r1) = (r2, r1, *l);
        }
    }

    /// Factors `K − σM` (beam block, then the Schur complement of the angles) into `f` and
    /// returns the number of its negative eigenvalues (Sylvester's law of inertia).
    fn factor(&self, sigma: f64, f: &mut ArrowFactor) -> usize {
        let mut negatives = self.factor_band(sigma, f);
        let mut s = [[0.0; 2]; 2];
        for i in 0..self.a {
            for j in 0..self.a {
                s[i][j] = self.k_aa[i][j] - sigma * self.m_aa[i][j];
            }
        }
        if let Some((t, b)) = &self.coupling {
            for (ci, bi) in f.c.iter_mut().zip(b) {
                *ci = -sigma * bi;
            }
            f.y.copy_from_slice(&f.c);
            let mut y = std::mem::take(&mut f.y);
            self.solve_band(f, &mut y);
            let cy: f64 = f.c.iter().zip(&y).map(|(c, y)| c * y).sum();
            f.y = y;
            s[*t][*t] -= cy;
        }
        // LDLᵀ of the a × a Schur complement.
        let tiny = |v: f64, scale: f64| {
            if v == 0.0 {
                f64::EPSILON * scale + f64::MIN_POSITIVE
            } else {
                v
            }
        };
        if self.a >= 1 {
            s[0][0] = tiny(
                s[0][0],
                self.k_aa[0][0].abs() + (sigma * self.m_aa[0][0]).abs(),
            );
            negatives += usize::from(s[0][0] < 0.0);
            f.small_pivot |= s[0][0].abs()
                < SMALL_PIVOT * (self.k_aa[0][0].abs() + (sigma * self.m_aa[0][0]).abs());
        }
        if self.a == 2 {
            let l10 = s[1][0] / s[0][0];
            s[1][1] = tiny(
                s[1][1] - l10 * s[1][0],
                self.k_aa[1][1].abs() + (sigma * self.m_aa[1][1]).abs(),
            );
            s[1][0] = l10;
            negatives += usize::from(s[1][1] < 0.0);
            f.small_pivot |= s[1][1].abs()
                < SMALL_PIVOT * (self.k_aa[1][1].abs() + (sigma * self.m_aa[1][1]).abs());
        }
        f.s = s;
        negatives
    }

    /// `x ← (K − σM)⁻¹ x` over `[η, angles]` with the factor `f` of [`ArrowPencil::factor`].
    fn solve(&self, f: &ArrowFactor, x: &mut [f64]) {
        let (eta, ang) = x.split_at_mut(self.n);
        self.solve_band(f, eta);
        if self.a == 0 {
            return;
        }
        // t = r_a − Cᵀ z, S x_a = t, x_η = z − Y x_θ.
        let mut t = [0.0; 2];
        t[..self.a].copy_from_slice(&ang[..self.a]);
        if let Some((th, _)) = &self.coupling {
            t[*th] -= f.c.iter().zip(eta.iter()).map(|(c, z)| c * z).sum::<f64>();
        }
        let s = &f.s;
        if self.a == 2 {
            t[1] -= s[1][0] * t[0];
        }
        for i in 0..self.a {
            t[i] /= s[i][i];
        }
        if self.a == 2 {
            t[0] -= s[1][0] * t[1];
        }
        ang[..self.a].copy_from_slice(&t[..self.a]);
        if let Some((th, _)) = &self.coupling {
            let xt = t[*th];
            for (e, y) in eta.iter_mut().zip(&f.y) {
                *e -= y * xt;
            }
        }
    }

    /// `out = A x` for the symmetric banded-arrow `A` given by `band`, `aa` and the coupling
    /// column scaled by `coupling_scale` (1 for `M`, 0 for `K`).
    fn apply(
        &self,
        band: &[[f64; BAND + 1]],
        aa: &[[f64; 2]; 2],
        coupling_scale: f64,
        x: &[f64],
        out: &mut [f64],
    ) {
        let n = self.n;
        for i in 0..n {
            let mut v = band[i][0] * x[i];
            for d in 1..=BAND.min(i) {
                v += band[i][d] * x[i - d];
            }
            for d in 1..=BAND.min(n - 1 - i) {
                v += band[i + d][d] * x[i + d];
            }
            out[i] = v;
        }
        for i in 0..self.a {
            out[n + i] = (0..self.a).map(|j| aa[i][j] * x[n + j]).sum();
        }
        if coupling_scale != 0.0
            && let Some((th, b)) = &self.coupling
        {
            let xt = x[n + th];
            let mut bx = 0.0;
            for i in 0..n {
                out[i] += b[i] * xt;
                bx += b[i] * x[i];
            }
            out[n + th] += bx;
        }
    }

    /// `xᵀK(Ω)x` over `[η, angles]`: the beam by [`StrainEnergy`], the joint spring as
    /// `k (θm − θ)²` (free motor) or `k θ²` (locked motor); the rigid joint has none.
    fn stiffness_form(&self, x: &[f64], scratch: &mut [f64]) -> f64 {
        let Some(energy) = &self.energy else {
            self.apply(&self.k_band, &self.k_aa, 0.0, x, scratch);
            return x.iter().zip(scratch.iter()).map(|(a, b)| a * b).sum();
        };
        let (eta, ang) = x.split_at(self.n);
        let joint = match self.a {
            2 => {
                let d = ang[0] - ang[1];
                self.k_aa[0][0] * d * d
            }
            1 => self.k_aa[0][0] * ang[0] * ang[0],
            _ => 0.0,
        };
        energy.beam_form(eta) + joint
    }

    /// Flexible eigenvalues below `σ > 0`: negatives of `K − σM` less the rigid-body mode.
    fn flexible_count(&self, sigma: f64, f: &mut ArrowFactor) -> usize {
        self.factor(sigma, f).saturating_sub(self.rigid)
    }

    /// A count probe near `σ`: `(σ', flexible count below σ')`, `σ'` moved up by a few
    /// `1e-8` relative (staying below `limit`) while the factorisation meets a small pivot
    /// (a count there is not trusted).
    fn probe(&self, sigma: f64, limit: f64, f: &mut ArrowFactor) -> (f64, usize) {
        let mut s = sigma;
        let mut c = self.flexible_count(s, f);
        for t in 1..=3 {
            let next = s * (1.0 + f64::from(t) * 2.0_f64.powi(-26));
            if !f.small_pivot || next >= limit {
                break;
            }
            s = next;
            c = self.flexible_count(s, f);
        }
        (s, c)
    }

    /// The `m` lowest flexible eigenvalues `ω²`, ascending, or `None` when this path cannot
    /// certify them (`K(Ω)` not positive definite on the beam, or an inconsistent count), in
    /// which case the dense solver answers instead.
    ///
    /// Each eigenvalue is isolated by Sturm counts (bisection in `log σ` until the bracket
    /// holds exactly that one), then refined by Rayleigh-quotient iteration safeguarded by
    /// the bracket: every factorisation's inertia tightens the bracket, a quotient outside it
    /// is replaced by the bracket's midpoint. The answer is the final Rayleigh quotient
    /// `xᵀKx / xᵀMx`, as in the dense path. Eigenvalues equal to a relative `1e-14` are
    /// returned as the midpoint of their common bracket.
    fn lowest(&self, m: usize) -> Option<Vec<f64>> {
        let mut f = self.factor_scratch();
        // Stability: all flexible ω² > 0 ⇔ the beam block of K(Ω) is positive definite (the
        // angle block of K has exactly the rigid-body null space and no beam coupling).
        if self.factor_band(0.0, &mut f) != 0 || f.d.iter().any(|&d| !(d > 0.0 && d.is_finite())) {
            return None;
        }
        let dim = self.n + self.a;
        // Scale of ω²: the largest diagonal ratio bounds the spectrum's top from below (and
        // sets the rounding scale of the counts).
        let top = (0..self.n)
            .map(|i| self.k_band[i][0] / self.m_band[i][0])
            .chain((0..self.a).map(|i| self.k_aa[i][i] / self.m_aa[i][i]))
            .fold(0.0_f64, f64::max);
        if !(top.is_finite() && top > 0.0) {
            return None;
        }
        // Probes (σ, flexible count), sorted by σ.
        let mut probes: Vec<(f64, usize)> = Vec::with_capacity(64);
        // Never probe at a diagonal ratio itself: there a leading pivot vanishes and the
        // unpivoted LDLᵀ grows without bound, which spoils the count.
        let start = top * (1.0 + 1.0 / 32.0);
        let mut lo = start;
        let mut guard = 0;
        loop {
            let (s, c) = self.probe(lo, f64::INFINITY, &mut f);
            insert_probe(&mut probes, s, c);
            if c == 0 {
                break;
            }
            lo /= 16.0;
            guard += 1;
            if guard > 200 || lo == 0.0 {
                return None;
            }
        }
        let mut hi = start;
        guard = 0;
        while probe_count_at_or_above(&probes, m).is_none() {
            hi *= 16.0;
            let (s, c) = self.probe(hi, f64::INFINITY, &mut f);
            insert_probe(&mut probes, s, c);
            guard += 1;
            if guard > 200 || !hi.is_finite() {
                return None;
            }
        }
        let mut out = Vec::with_capacity(m);
        let mut x = vec![0.0; dim];
        let mut mx = vec![0.0; dim];
        let mut kx = vec![0.0; dim];
        let mut seed = 0x9e37_79b9_7f4a_7c15_u64;
        while out.len() < m {
            let k = out.len();
            // Isolate: lo with count ≤ k, hi with count ≥ k + 1, both tightest.
            let (mut lo, mut c_lo, mut hi, mut c_hi) = bracket(&probes, k)?;
            let mut steps = 0;
            while c_lo < k || c_hi > k + 1 {
                if hi / lo - 1.0 < 1e-14 {
                    break;
                }
                let mid = (lo * hi).sqrt();
                let (s, c) = self.probe(mid, (mid * hi).sqrt(), &mut f);
                insert_probe(&mut probes, s, c);
                (lo, c_lo, hi, c_hi) = bracket(&probes, k)?;
                steps += 1;
                if steps > 400 {
                    return None;
                }
            }
            if c_lo < k || c_hi > k + 1 {
                // A cluster narrower than the rounding of the counts: equal eigenvalues.
                let mid = (lo * hi).sqrt();
                let extra = (c_hi - k).min(m - k);
                out.extend(std::iter::repeat_n(mid, extra));
                continue;
            }
            // Refine the single eigenvalue in (lo, hi] by safeguarded Rayleigh-quotient
            // iteration, from a deterministic pseudo-random start.
            for xi in x.iter_mut() {
                *xi = lcg_unit(&mut seed);
            }
            self.apply(&self.m_band, &self.m_aa, 1.0, &x, &mut mx);
            let mut rho = f64::NAN;
            let mut converged = false;
            let mut previous_change = f64::INFINITY;
            for _ in 0..MAX_REFINEMENTS {
                let shift = if rho > lo && rho < hi {
                    rho
                } else {
                    (lo * hi).sqrt()
                };
                let c = self.flexible_count(shift, &mut f);
                // Near convergence the shift's own pivot is small by design; its count is
                // then left out of the bracket, the solve is still used.
                if !f.small_pivot {
                    if c <= k {
                        lo = lo.max(shift);
                    } else {
                        hi = hi.min(shift);
                    }
                }
                x.copy_from_slice(&mx);
                self.solve(&f, &mut x);
                let norm = x.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
                if !(norm.is_finite() && norm > 0.0) {
                    return None;
                }
                for xi in x.iter_mut() {
                    *xi /= norm;
                }
                self.apply(&self.m_band, &self.m_aa, 1.0, &x, &mut mx);
                let xkx = self.stiffness_form(&x, &mut kx);
                let xmx: f64 = x.iter().zip(&mx).map(|(a, b)| a * b).sum();
                let next = xkx / xmx;
                let change = (next - rho).abs();
                rho = next;
                // Converged when the quotient stops moving (cubic convergence ends at its
                // rounding level, a few ε N relative). A looser test is not safe: next to a
                // close eigenvalue the vector keeps a component of its neighbour long after
                // the quotient has slowed down.
                let settled = change <= 8.0 * f64::EPSILON * rho.abs()
                    || (change <= 1e-8 * rho.abs() && change >= 0.25 * previous_change);
                previous_change = change;
                // Counts round at `≈ ε ω²_max` in σ: the quotient may sit that far outside.
                let slack = 64.0 * f64::EPSILON * top.max(rho.abs());
                let inside = rho >= lo - slack && rho <= hi + slack;
                if inside && settled {
                    converged = true;
                    break;
                }
            }
            if !converged {
                return None;
            }
            out.push(rho);
            insert_probe(&mut probes, lo, k);
            insert_probe(&mut probes, hi, k + 1);
        }
        // Rayleigh quotients of nearly equal eigenvalues may swap by rounding.
        out.sort_by(f64::total_cmp);
        Some(out)
    }
}

/// Inserts `(σ, count)` keeping `probes` sorted by `σ`.
fn insert_probe(probes: &mut Vec<(f64, usize)>, sigma: f64, count: usize) {
    let at = probes.partition_point(|p| p.0 < sigma);
    probes.insert(at, (sigma, count));
}

/// The first probe with count `≥ c`, if any.
fn probe_count_at_or_above(probes: &[(f64, usize)], c: usize) -> Option<(f64, usize)> {
    probes.iter().copied().find(|p| p.1 >= c)
}

/// Tightest bracket of eigenvalue `k` (0-based): the largest probe σ with count `≤ k` and
/// the smallest with count `≥ k + 1`, with their counts; `None` if the counts are not
/// monotone in σ (never for exact inertia; a sign of a failed factorisation).
fn bracket(probes: &[(f64, usize)], k: usize) -> Option<(f64, usize, f64, usize)> {
    if probes.windows(2).any(|w| w[1].1 < w[0].1) {
        return None;
    }
    let lo = probes.iter().rev().find(|p| p.1 <= k)?;
    let hi = probes.iter().find(|p| p.1 > k)?;
    Some((lo.0, lo.1, hi.0, hi.1))
}

/// Deterministic pseudo-random number in [-1, 1) (64-bit LCG, Knuth's MMIX constants).
fn lcg_unit(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ArmParams;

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

    #[test]
    fn hub_speed_and_mode_count_are_validated() {
        let model = FemModel::new(&ArmParams::default(), 4).unwrap();
        for bad in [f64::NAN, f64::INFINITY, 1.0e4 + 1.0, -2.0e4] {
            let err = model
                .modes(bad, Boundary::FreeMotor, Centrifugal::Stiffening)
                .unwrap_err()
                .to_string();
            assert!(err.contains("hub_speed") && err.contains("10000"), "{err}");
        }
        assert!(
            model
                .modes(-1.0e4, Boundary::LockedHub, Centrifugal::Stiffening)
                .is_ok()
        );
        for b in Boundary::ALL {
            let available = model.flexible_mode_count(b);
            let ok = model.spectrum(0.0, b, Centrifugal::Stiffening, available);
            assert_eq!(ok.unwrap().frequencies_hz.len(), available, "{b}");
            for bad in [0, available + 1] {
                let err = model
                    .spectrum(0.0, b, Centrifugal::Stiffening, bad)
                    .unwrap_err()
                    .to_string();
                assert!(err.contains("`modes`") && err.contains("2N"), "{err}");
            }
        }
        assert_eq!(model.flexible_mode_count(Boundary::FreeMotor), 9);
        assert_eq!(model.flexible_mode_count(Boundary::LockedHub), 8);
    }

    /// A banded pencil without angles: `K` tridiagonal or diagonal as given, `M = I`.
    fn band_pencil(diag: &[f64], off: &[f64]) -> ArrowPencil {
        let n = diag.len();
        ArrowPencil {
            n,
            a: 0,
            k_band: (0..n)
                .map(|i| [diag[i], if i > 0 { off[i - 1] } else { 0.0 }, 0.0, 0.0])
                .collect(),
            m_band: vec![[1.0, 0.0, 0.0, 0.0]; n],
            coupling: None,
            k_aa: [[0.0; 2]; 2],
            m_aa: [[0.0; 2]; 2],
            rigid: 0,
            energy: None,
        }
    }

    #[test]
    fn sturm_path_counts_multiple_and_close_eigenvalues() {
        // Exact multiplicities and eigenvalues 1e-10 apart: every one is returned, in order.
        let diag = [3.0, 2.0, 1.0, 2.0, 2.0, 5.0, 1.0 + 1e-10, 1.0 + 2e-10, 9.0];
        let got = band_pencil(&diag, &[0.0; 8]).lowest(9).unwrap();
        let mut want = diag.to_vec();
        want.sort_by(f64::total_cmp);
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-14 * w, "{got:?}");
        }
        // Fixed–free unit spring chain of n masses: ω²_j = 4 sin²((2j−1)π / (2(2n+1))).
        let n = 30;
        let mut diag = vec![2.0; n];
        diag[n - 1] = 1.0;
        let got = band_pencil(&diag, &vec![-1.0; n - 1]).lowest(n).unwrap();
        for (j, g) in got.iter().enumerate() {
            let x = (2 * j + 1) as f64 * std::f64::consts::PI / (2.0 * (2 * n + 1) as f64);
            let want = 4.0 * x.sin().powi(2);
            assert!((g - want).abs() < 1e-13 * 4.0, "mode {j}: {g} vs {want}");
        }
    }

    #[test]
    fn the_banded_path_answers_every_valid_case_without_the_dense_fallback() {
        // `spectrum` falls back to the dense solver only when the banded path cannot certify
        // its answer; for valid arms that must never happen, or the agreement tests between
        // the two paths would compare the dense path with itself.
        let arm = ArmParams::default();
        for n in [1, 4, 10, 40, 160, 400] {
            let model = FemModel::new(&arm, n).unwrap();
            for b in Boundary::ALL {
                for c in [Centrifugal::Stiffening, Centrifugal::StiffeningSoftening] {
                    for omega in [0.0, 20.0, -300.0, crate::model::MAX_HUB_SPEED_RAD_S] {
                        let m = 6.min(model.flexible_mode_count(b));
                        let got = ArrowPencil::new(&model, omega, b, c).lowest(m);
                        assert_eq!(got.map(|v| v.len()), Some(m), "{n} {b} {c:?} Ω={omega}");
                    }
                }
            }
        }
    }

    #[test]
    fn boundary_layouts_round_trip() {
        let model = FemModel::new(&ArmParams::default(), 2).unwrap();
        for b in Boundary::ALL {
            let sys = model.system(1.0, b, Centrifugal::Stiffening).unwrap();
            let n = sys.mass.nrows();
            let x: Vec<f64> = (0..n).map(|i| i as f64 + 1.0).collect();
            let q = sys.to_full(&x);
            assert_eq!(q.len(), 6);
            assert_eq!(sys.from_full(&q), x, "{b}");
            match b {
                Boundary::FreeMotor => assert_eq!(n, 6),
                Boundary::LockedMotor => assert_eq!(q[0], 0.0),
                Boundary::RigidJoint => assert_eq!(q[0], q[1]),
                Boundary::LockedHub => assert_eq!((q[0], q[1]), (0.0, 0.0)),
            }
        }
    }
}
