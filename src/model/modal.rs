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
//! Accuracy (measured on the uniform cantilever against its exact roots, and on the default
//! arm): rounding adds ≲ 1e-9 (relative) to the fundamental's `ω²` for `N ≤ 80`; beyond, the
//! rounding floor of a dense solve of this pencil, `∝ ε_mach ω²_max/ω²_1 ∝ N⁴`, takes over
//! (≈ 6e-9 at `N = 160`, ≈ 2e-7 at `N = 400`), so more than ~100 elements buys nothing. The
//! residual `‖Kx − ω²Mx‖` is at the backward-stable level `ε_mach (‖K‖ + ω²‖M‖)‖x‖` for
//! every mode.

use faer::diag::Diag;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor as llt_factor;
use faer::linalg::evd::{self, ComputeEigenvectors, SelfAdjointEvdParams};
use faer::linalg::solvers::LltError;
use faer::linalg::{matmul, triangular_solve};
use faer::{Accum, Mat, MatRef, Par};

use crate::model::{Boundary, Centrifugal, FemModel, Method, ModelError, Spectrum};

/// Largest hub speed magnitude `|Ω|` in rad/s accepted by [`FemModel::spectrum`] and
/// [`FemModel::modes`] (about 95 000 rpm, far beyond any physical arm).
pub const MAX_HUB_SPEED_RAD_S: f64 = 1.0e4;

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

/// Checks `Ω` is finite and `|Ω| ≤` [`MAX_HUB_SPEED_RAD_S`].
fn check_hub_speed(hub_speed_rad_s: f64) -> Result<(), ModelError> {
    if hub_speed_rad_s.is_finite() && hub_speed_rad_s.abs() <= MAX_HUB_SPEED_RAD_S {
        Ok(())
    } else {
        Err(ModelError::InvalidParameter {
            name: "hub_speed",
            range: "finite, |value| <= 1e4 rad/s",
            value: hub_speed_rad_s,
        })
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
    /// `|Ω| > 1e4` rad/s ([`MAX_HUB_SPEED_RAD_S`]); the errors of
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
            assert!(err.contains("hub_speed") && err.contains("1e4"), "{err}");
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
