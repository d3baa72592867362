//! Exact natural frequencies and mode shapes of the non-rotating arm (MODEL.md §4.1).
//!
//! With `θ̇ = 0`, `τ = 0` and harmonic motion `e^{iωt}`, the absolute deflection amplitude of
//! the link, `u(s) = W(s) + (R+s)Θ`, solves `EI u'''' = ρω² u`, so with `β⁴ = ρω²/EI` it is a
//! combination of `cos βs, sin βs, cosh βs, sinh βs`. The root kinematics, the hub and motor
//! balances and the tip moment and shear give a small homogeneous linear system `H(λ) x = 0`
//! in the non-dimensional frequency `λ = βL`; its roots are the natural frequencies
//! `ω = λ² √(EI/(ρL⁴))`.
//!
//! # Formulation (lengths scaled by `L`, `x = s/L`)
//!
//! Unknowns `x = [a₁, a₂, a₃, a₄, ϑ, ϑm]` with `u = Σ aₖ φₖ(x)`, `ϑ = LΘ`, `ϑm = LΘm`, and the
//! non-dimensional groups `r = R/L`, `jh = Jh/(ρL³)`, `jm = Jm/(ρL³)`, `κ = kL/EI`,
//! `μ = mp/(ρL)`, `jp = Jp/(ρL³)`. Subscript `x` is `d/dx`. The rows are
//!
//! ```text
//! (1) root deflection   u(0) − r ϑ = 0
//! (2) root slope        u_x(0) − ϑ = 0
//! (3) hub balance       u_xx(0) − r u_xxx(0) + jh λ⁴ ϑ + κ (ϑm − ϑ) = 0
//! (3m) motor balance    (κ − jm λ⁴) ϑm − κ ϑ = 0
//! (4) tip moment        u_xx(1) − jp λ⁴ u_x(1) = 0
//! (5) tip shear         u_xxx(1) + μ λ⁴ u(1) = 0
//! ```
//!
//! Keeping the motor angle as an unknown (row 3m) is the same as multiplying MODEL.md's row (3)
//! by `(k − Jm ω²)`: eliminating `ϑm` gives `det H₆ = (κ − jm λ⁴)·det H₅`, with `H₅` holding
//! MODEL.md's row (3) as written (`J*` with its pole), so `det H₆` has no pole at
//! `ω² = k/Jm`. The boundaries: motor locked (`Jm → ∞`) drops `ϑm` and row (3m), leaving
//! `jh λ⁴ − κ` on `ϑ` in row (3); rigid joint (`k → ∞`) sets `ϑm = ϑ` and takes
//! (3) − (3m), which drops the spring torque and leaves `(jh + jm) λ⁴`; hub locked (`Θ = 0`)
//! keeps rows (1), (2), (4), (5).
//!
//! Two bases keep every entry bounded and well conditioned:
//! - `λ < 2`: the scaled Krylov–Duncan functions `φ₁ = S(λx)`, `φ₂ = T(λx)/λ`, `φ₃ = U(λx)/λ²`,
//!   `φ₄ = V(λx)/λ³` (`S, T, U, V = (cosh ± cos)/2, (sinh ± sin)/2`), evaluated by their
//!   (all-positive) power series, which tend to `1, x, x²/2, x³/6` as `λ → 0`;
//! - `λ ≥ 2`: `cos λx, sin λx, e^{−λx}, e^{−λ(1−x)}`: the growing hyperbolic part is factored
//!   out, so nothing overflows and the determinant suffers no `e^{λ}` cancellation.
//!
//! Each row is divided by its largest entry (a positive, continuous factor: roots and signs
//! are unchanged).
//!
//! # Root isolation: the Wittrick–Williams count instead of a blind grid
//!
//! A sign-change scan on a fixed grid cannot guarantee that two close roots (e.g. the joint
//! mode veering past a link mode when `k/Jm` sits near a link frequency) are not missed. The
//! arm is an exact dynamic-stiffness problem, so the Wittrick–Williams algorithm counts the
//! natural frequencies below any trial `λ` exactly:
//! `J(λ) = J₀(λ) + s{D(λ)}`, where `D` is the assembled dynamic stiffness on the discrete
//! degrees of freedom `[ϑm, ϑ, u(a), u_x(a), u(1), u_x(1)]` (the link as two exact beam
//! members split at `x = a`, the first one's root tied to the hub by `u(0) = rϑ`,
//! `u_x(0) = ϑ`, plus `κ`, `−jh λ⁴`, `−jm λ⁴`, `−μ λ⁴`, `−jp λ⁴`), `s{D}` its number of
//! negative eigenvalues and `J₀` the number of clamped–clamped member frequencies below
//! `λ`, each `i − (1 − (−1)ⁱ sgn(1 − cos z cosh z))/2`, `i = ⌊z/π⌋`, at the member's
//! `z = aλ` or `(1 − a)λ` (Wittrick & Williams, Q. J. Mech. Appl. Math. 24, 1971;
//! Williams & Wittrick, Int. J. Mech. Sci. 12, 1970). Bisection on `J` isolates every root in
//! a bracket holding exactly one; Brent's method on `det H` (continuous, no poles, one sign
//! change in that bracket) then refines it to ~1e-13 relative. Equal roots (a count jump of
//! two that does not split down to 1e-13) are reported as repeated. The `ω = 0` rigid-body
//! mode of the free-motor and rigid-joint arms is counted by `J` but reported apart, never
//! searched for.
//!
//! Mode shapes are the null vector of `H` (SVD) at each root, normalised to unit generalised
//! mass `Jm Θm² + Jh Θ² + ∫ρu² ds + mp u(L)² + Jp u'(L)²` (MODEL.md §2 at `Ω = 0`).

mod brent;

use nalgebra::DMatrix;

use crate::model::linalg::{lu_determinant, lu_solve4, negative_eigenvalues};
use crate::model::{ArmParams, Boundary, Centrifugal, Method, ModelError, Spectrum};
use brent::brent;

/// Largest number of flexible modes [`exact_modes`] and [`exact_spectrum`] return.
pub const MAX_EXACT_MODES: usize = 50;

/// Below this `λ` the Krylov–Duncan basis is used, above it the exponential one.
const LAMBDA_SWITCH: f64 = 2.0;

/// The link is counted as two exact members, `[0, a]` and `[a, 1]`, with `a = (√5 − 1)/2`.
/// The counting function's poles sit at the members' clamped–clamped frequencies
/// `λ ≈ (m + ½)π/a`, `(m + ½)π/(1 − a)`; with one member they would be `≈ (n + ½)π`, which
/// the roots of a cantilever-like arm approach like `e^{−λ}`, so a root and a pole would
/// become indistinguishable beyond `λ ≈ 30`. The golden split keeps every pole away from
/// all the asymptotic root families `(n + c)π`, `c ∈ {0, ¼, ½, ¾}`.
const MEMBER_SPLIT: f64 = 0.618_033_988_749_894_8;

/// Relative width of a bracket at which root isolation and refinement stop.
const ROOT_REL_TOL: f64 = 1e-13;

/// Largest ratio of smallest to largest singular value of the row-scaled `H` accepted at a
/// root; a larger one means the bracket did not hold a genuine root.
const NULL_SPACE_TOL: f64 = 1e-7;

/// Gauss–Legendre 8-point nodes on `[−1, 1]` (positive half; Abramowitz & Stegun 25.4.30).
const GL_NODES: [f64; 4] = [
    0.183_434_642_495_649_8,
    0.525_532_409_916_329,
    0.796_666_477_413_626_7,
    0.960_289_856_497_536_3,
];
/// Gauss–Legendre 8-point weights matching [`GL_NODES`].
const GL_WEIGHTS: [f64; 4] = [
    0.362_683_783_378_362,
    0.313_706_645_877_887_3,
    0.222_381_034_453_374_5,
    0.101_228_536_290_376_3,
];

/// Which set of four link functions `φₖ(x)` spans the solutions of `u_xxxx = λ⁴ u`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Basis {
    /// Scaled Krylov–Duncan functions, for `λ < 2`.
    Krylov,
    /// `cos λx, sin λx, e^{−λx}, e^{−λ(1−x)}`, for `λ ≥ 2`.
    Exponential,
}

impl Basis {
    fn for_lambda(lambda: f64) -> Self {
        if lambda < LAMBDA_SWITCH {
            Basis::Krylov
        } else {
            Basis::Exponential
        }
    }

    /// `d[n][k] = dⁿφₖ/dxⁿ` at `x ∈ [0, 1]`, for `n = 0..=3`.
    fn values(self, lambda: f64, x: f64) -> [[f64; 4]; 4] {
        let mut d = [[0.0; 4]; 4];
        match self {
            Basis::Krylov => {
                let g = krylov_series(lambda * x);
                d[0] = [g[0], x * g[1], x * x * g[2], x * x * x * g[3]];
                let l4 = lambda.powi(4);
                // d/dx [φ₁, φ₂, φ₃, φ₄] = [λ⁴ φ₄, φ₁, φ₂, φ₃].
                for n in 1..4 {
                    let p = d[n - 1];
                    d[n] = [l4 * p[3], p[0], p[1], p[2]];
                }
            }
            Basis::Exponential => {
                let (s, c) = (lambda * x).sin_cos();
                let e3 = (-lambda * x).exp();
                let e4 = (-lambda * (1.0 - x)).exp();
                let mut lp = 1.0;
                let pattern_cos = [c, -s, -c, s];
                let pattern_sin = [s, c, -s, -c];
                for n in 0..4 {
                    let sign3 = if n % 2 == 0 { 1.0 } else { -1.0 };
                    d[n] = [
                        lp * pattern_cos[n],
                        lp * pattern_sin[n],
                        lp * sign3 * e3,
                        lp * e4,
                    ];
                    lp *= lambda;
                }
            }
        }
        d
    }
}

/// `[S(z), T(z)/z, U(z)/z², V(z)/z³]` by their power series in `z⁴` (all terms positive, so
/// no cancellation); accurate to rounding for `|z| ≤ 2`.
fn krylov_series(z: f64) -> [f64; 4] {
    let w = z.powi(4);
    let mut out = [0.0; 4];
    // Leading terms 1/0!, 1/1!, 1/2!, 1/3!.
    let first = [1.0, 1.0, 0.5, 1.0 / 6.0];
    for k in 0..4 {
        let mut term = first[k];
        let mut sum = term;
        for n in 0..10 {
            let m = (4 * n + k) as f64;
            term *= w / ((m + 1.0) * (m + 2.0) * (m + 3.0) * (m + 4.0));
            sum += term;
            if term <= 1e-18 * sum {
                break;
            }
        }
        out[k] = sum;
    }
    out
}

/// The arm in non-dimensional form, for one boundary.
#[derive(Debug, Clone, Copy)]
struct Problem {
    boundary: Boundary,
    /// `R/L`.
    r: f64,
    /// `Jh/(ρL³)`.
    jh: f64,
    /// `Jm/(ρL³)`.
    jm: f64,
    /// `kL/EI`.
    kappa: f64,
    /// `mp/(ρL)`.
    mu: f64,
    /// `Jp/(ρL³)`.
    jp: f64,
}

impl Problem {
    fn new(arm: &ArmParams, boundary: Boundary) -> Self {
        let (l, rho, ei) = (arm.link_length, arm.mass_per_length, arm.flexural_rigidity);
        let rl3 = rho * l * l * l;
        Self {
            boundary,
            r: arm.hub_radius / l,
            jh: arm.hub_inertia / rl3,
            jm: arm.motor_inertia / rl3,
            kappa: arm.joint_stiffness * l / ei,
            mu: arm.payload_mass / (rho * l),
            jp: arm.payload_inertia / rl3,
        }
    }

    /// Number of unknowns of `H`.
    fn size(&self) -> usize {
        match self.boundary {
            Boundary::FreeMotor => 6,
            Boundary::LockedMotor | Boundary::RigidJoint => 5,
            Boundary::LockedHub => 4,
        }
    }

    /// Number of `ω = 0` rigid-body modes.
    fn rigid_modes(&self) -> usize {
        usize::from(self.boundary.has_rigid_body_mode())
    }

    /// The row-scaled characteristic matrix `H(λ)` in `basis` (top-left `size()` block).
    fn matrix(&self, lambda: f64, basis: Basis) -> [[f64; 6]; 6] {
        let v0 = basis.values(lambda, 0.0);
        let v1 = basis.values(lambda, 1.0);
        let l4 = lambda.powi(4);
        let mut h = [[0.0; 6]; 6];
        let mut row = 0;
        // (1), (2): root kinematics.
        for n in 0..2 {
            h[row][..4].copy_from_slice(&v0[n]);
            if self.boundary != Boundary::LockedHub {
                h[row][4] = if n == 0 { -self.r } else { -1.0 };
            }
            row += 1;
        }
        // (3) hub balance and (3m) motor balance.
        if self.boundary != Boundary::LockedHub {
            for k in 0..4 {
                h[row][k] = v0[2][k] - self.r * v0[3][k];
            }
            match self.boundary {
                Boundary::FreeMotor => {
                    h[row][4] = self.jh * l4 - self.kappa;
                    h[row][5] = self.kappa;
                    h[row + 1][4] = -self.kappa;
                    h[row + 1][5] = self.kappa - self.jm * l4;
                    row += 2;
                }
                Boundary::LockedMotor => {
                    h[row][4] = self.jh * l4 - self.kappa;
                    row += 1;
                }
                Boundary::RigidJoint => {
                    h[row][4] = (self.jh + self.jm) * l4;
                    row += 1;
                }
                Boundary::LockedHub => {}
            }
        }
        // (4) tip moment, (5) tip shear.
        for k in 0..4 {
            h[row][k] = v1[2][k] - self.jp * l4 * v1[1][k];
            h[row + 1][k] = v1[3][k] + self.mu * l4 * v1[0][k];
        }
        let n = self.size();
        for r in h.iter_mut().take(n) {
            let scale = r[..n].iter().fold(0.0_f64, |m, v| m.max(v.abs()));
            if scale > 0.0 && scale.is_finite() {
                for v in r[..n].iter_mut() {
                    *v /= scale;
                }
            }
        }
        h
    }

    /// `det H(λ)` in `basis`: continuous in `λ`, zero exactly at the natural frequencies.
    fn determinant(&self, lambda: f64, basis: Basis) -> f64 {
        let mut h = self.matrix(lambda, basis);
        lu_determinant(&mut h, self.size())
    }

    /// The Wittrick–Williams count `J(λ)`: natural frequencies (rigid-body modes included)
    /// strictly below `λ`.
    ///
    /// # Errors
    /// [`ModelError::NoConvergence`] if the dynamic stiffness stays non-finite (it is only
    /// singular exactly on a clamped–clamped beam frequency, which a nudge of 1e-12 leaves).
    fn count_below(&self, lambda: f64) -> Result<usize, ModelError> {
        let mut lam = lambda;
        for _ in 0..4 {
            if let Some(j) = self.try_count_below(lam) {
                return Ok(j);
            }
            // Exactly on a clamped–clamped pole of the beam stiffness: step off it.
            lam *= 1.0 + 1e-12;
        }
        Err(ModelError::NoConvergence {
            what: "Wittrick-Williams count (non-finite dynamic stiffness)",
        })
    }

    /// A trial point near `lambda` inside `(lo, hi)` that keeps clear of the clamped–clamped
    /// poles, with its count `J`. Right at such a pole `J₀` and `s{D}` jump by ±1 at points
    /// that rounding can set apart, so `J` may be off by one in a sliver ~1e-15 wide there;
    /// bisection of a bracket like `[0, 25π]` lands exactly on `12.5π ≈` a pole. Stepping a
    /// relative 1e-9 aside (the count is then read where it was taken) removes the sliver.
    fn probe(&self, lambda: f64, lo: f64, hi: f64) -> Result<(f64, usize), ModelError> {
        let candidates = [lambda, lambda * (1.0 + 1e-9), lambda * (1.0 - 1e-9)];
        let chosen = candidates
            .into_iter()
            .find(|&l| l > lo && l < hi && !near_clamped_clamped_pole(l))
            .unwrap_or(lambda);
        Ok((chosen, self.count_below(chosen)?))
    }
    fn try_count_below(&self, lambda: f64) -> Option<usize> {
        let (a, b) = (MEMBER_SPLIT, 1.0 - MEMBER_SPLIT);
        let d1 = member_dynamic_stiffness(lambda, a)?;
        let d2 = member_dynamic_stiffness(lambda, b)?;
        let l4 = lambda.powi(4);
        // Global unknowns: [ϑm, ϑ] as the boundary keeps them, then u(a), u_x(a), u(1), u_x(1).
        let off = match self.boundary {
            Boundary::FreeMotor => 2,
            Boundary::LockedMotor | Boundary::RigidJoint => 1,
            Boundary::LockedHub => 0,
        };
        let n = off + 4;
        let mut d = [[0.0; 6]; 6];
        for i in 0..4 {
            for j in 0..4 {
                d[off + i][off + j] += d2[i][j];
            }
        }
        for i in 0..2 {
            for j in 0..2 {
                d[off + i][off + j] += d1[2 + i][2 + j];
            }
        }
        if off > 0 {
            // Root of member 1 tied to the hub: [u(0), u_x(0)] = [r, 1] ϑ.
            let t = [self.r, 1.0];
            let th = off - 1;
            for i in 0..2 {
                for j in 0..2 {
                    d[th][th] += t[i] * d1[i][j] * t[j];
                }
            }
            for c in 0..2 {
                let v = t[0] * d1[0][2 + c] + t[1] * d1[1][2 + c];
                d[th][off + c] += v;
                d[off + c][th] += v;
            }
        }
        match self.boundary {
            Boundary::FreeMotor => {
                d[0][0] = self.kappa - self.jm * l4;
                d[0][1] = -self.kappa;
                d[1][0] = -self.kappa;
                d[1][1] += self.kappa - self.jh * l4;
            }
            Boundary::LockedMotor => d[0][0] += self.kappa - self.jh * l4,
            Boundary::RigidJoint => d[0][0] -= (self.jh + self.jm) * l4,
            Boundary::LockedHub => {}
        }
        d[off + 2][off + 2] -= self.mu * l4;
        d[off + 3][off + 3] -= self.jp * l4;
        if d.iter().flatten().any(|v| !v.is_finite()) {
            return None;
        }
        let j0 = clamped_clamped_count(a * lambda) + clamped_clamped_count(b * lambda);
        Some(j0 + negative_eigenvalues(&mut d, n))
    }

    /// All wanted roots `λ` (flexible modes `0..count`, ascending).
    fn roots(&self, count: usize) -> Result<Vec<f64>, ModelError> {
        let nr = self.rigid_modes();
        let want_lo = nr + 1;
        let want_hi = nr + count;
        let mut hi = (want_hi as f64 + 1.0) * std::f64::consts::PI;
        let mut jhi = self.count_below(hi)?;
        let mut doublings = 0;
        while jhi < want_hi {
            hi *= 2.0;
            jhi = self.count_below(hi)?;
            doublings += 1;
            if doublings > 60 {
                return Err(ModelError::NoConvergence {
                    what: "exact root search (no upper frequency bound)",
                });
            }
        }
        let mut roots = vec![f64::NAN; count];
        let mut stack: Vec<(f64, usize, f64, usize)> = Vec::with_capacity(64);
        stack.push((0.0, nr, hi, jhi));
        while let Some((lo, jlo, hi, jhi)) = stack.pop() {
            let first = want_lo.max(jlo + 1);
            let last = want_hi.min(jhi);
            if first > last {
                continue;
            }
            if jhi == jlo + 1 && lo > 0.0 {
                roots[jhi - want_lo] = self.refine(lo, jlo, hi)?;
                continue;
            }
            if hi - lo <= ROOT_REL_TOL * hi {
                // A repeated root (count jump of two or more that does not split).
                for m in first..=last {
                    roots[m - want_lo] = 0.5 * (lo + hi);
                }
                continue;
            }
            let (mid, jmid) = self.probe(0.5 * (lo + hi), lo, hi)?;
            let jmid = jmid.clamp(jlo, jhi);
            stack.push((mid, jmid, hi, jhi));
            stack.push((lo, jlo, mid, jmid));
        }
        if roots.iter().any(|r| !r.is_finite() || *r <= 0.0) {
            return Err(ModelError::NoConvergence {
                what: "exact root isolation",
            });
        }
        Ok(roots)
    }

    /// The single root in `(lo, hi)`, where `J(lo) = jlo` and `J(hi) = jlo + 1`.
    fn refine(&self, mut lo: f64, jlo: usize, mut hi: f64) -> Result<f64, ModelError> {
        if lo < LAMBDA_SWITCH && hi > LAMBDA_SWITCH {
            if self.count_below(LAMBDA_SWITCH)? > jlo {
                hi = LAMBDA_SWITCH;
            } else {
                lo = LAMBDA_SWITCH;
            }
        }
        let basis = Basis::for_lambda(0.5 * (lo + hi));
        let f = |l: f64| self.determinant(l, basis);
        let (flo, fhi) = (f(lo), f(hi));
        if flo == 0.0 {
            return Ok(lo);
        }
        if fhi == 0.0 {
            return Ok(hi);
        }
        if flo.is_finite() && fhi.is_finite() && (flo < 0.0) != (fhi < 0.0) {
            Ok(brent(f, lo, hi, flo, fhi, ROOT_REL_TOL))
        } else {
            // No usable sign change (e.g. rounding right at the root): bisect on the count,
            // then accept the point only if the determinant really (nearly) vanishes there,
            // so a count error next to a pole can never pass for a root.
            let ends = flo.abs().max(fhi.abs());
            while hi - lo > ROOT_REL_TOL * hi {
                let (mid, jmid) = self.probe(0.5 * (lo + hi), lo, hi)?;
                if jmid > jlo {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            let root = 0.5 * (lo + hi);
            if f(root).abs() <= 1e-6 * ends {
                Ok(root)
            } else {
                Err(ModelError::NoConvergence {
                    what: "exact root: the count and the determinant disagree",
                })
            }
        }
    }
}

/// Exact dynamic stiffness of a unit-length beam at `λ`, on `[u(0), u_x(0), u(1), u_x(1)]`,
/// in units of `EI/L³`: `½ dᵀ D d = ½ ∫₀¹ (u_xx² − λ⁴ u²) dx` for the exact solution through
/// the end values `d`. `None` exactly on a clamped–clamped natural frequency (its pole).
fn beam_dynamic_stiffness(lambda: f64) -> Option<[[f64; 4]; 4]> {
    let basis = Basis::for_lambda(lambda);
    let v0 = basis.values(lambda, 0.0);
    let v1 = basis.values(lambda, 1.0);
    // A a = d (end values), B a = f (conjugate end forces): D = B A⁻¹, i.e. Aᵀ D = Bᵀ.
    let mut at = [[0.0; 4]; 4];
    let mut bt = [[0.0; 4]; 4];
    for k in 0..4 {
        at[k] = [v0[0][k], v0[1][k], v1[0][k], v1[1][k]];
        bt[k] = [v0[3][k], -v0[2][k], -v1[3][k], v1[2][k]];
    }
    let d = lu_solve4(at, bt)?;
    let mut sym = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            sym[i][j] = 0.5 * (d[i][j] + d[j][i]);
        }
    }
    Some(sym)
}

/// Exact dynamic stiffness of a link member of length `a·L` at the link's `λ`, on
/// `[u(x₀), u_x(x₀), u(x₀+a), u_x(x₀+a)]` in the link's units (`EI/L³`, rotations times `L`):
/// the unit-length stiffness at `aλ` (units `EI/(aL)³`, rotations times `aL`) rescaled.
fn member_dynamic_stiffness(lambda: f64, a: f64) -> Option<[[f64; 4]; 4]> {
    let mut d = beam_dynamic_stiffness(a * lambda)?;
    let t = [1.0, a, 1.0, a];
    let a3 = a * a * a;
    for i in 0..4 {
        for j in 0..4 {
            d[i][j] *= t[i] * t[j] / a3;
        }
    }
    Some(d)
}

/// Number of clamped–clamped beam natural frequencies strictly below `λ` (Wittrick &
/// Williams 1971): `i − (1 − (−1)ⁱ sgn(1 − cos λ cosh λ))/2`, `i = ⌊λ/π⌋`; the sign is taken
/// from `1/cosh λ − cos λ`, which does not overflow. The first such frequency is
/// `λ = 4.730`, so below 4 the count is 0.
fn clamped_clamped_count(lambda: f64) -> usize {
    if lambda < 4.0 {
        return 0;
    }
    let i = (lambda / std::f64::consts::PI).floor() as usize;
    let delta = 1.0 / lambda.cosh() - lambda.cos();
    let parity = if i.is_multiple_of(2) { 1.0 } else { -1.0 };
    let sign = if delta >= 0.0 { 1.0 } else { -1.0 };
    if parity * sign > 0.0 { i } else { i - 1 }
}

/// Whether `λ` is within ~1e-10 (in `1/cosh − cos` of either member's `aλ`, whose slope
/// there is ≈ ±1) of a clamped–clamped member frequency, where the count's two parts jump.
fn near_clamped_clamped_pole(lambda: f64) -> bool {
    [MEMBER_SPLIT * lambda, (1.0 - MEMBER_SPLIT) * lambda]
        .into_iter()
        .any(|z| z >= 4.0 && (1.0 / z.cosh() - z.cos()).abs() < 1e-10)
}

/// One exact natural mode of the non-rotating arm (MODEL.md §4.1), mass-normalised.
///
/// The link's absolute deflection is `u(s) = Σ aₖ φₖ(s/L)` in m, the hub and motor rotate
/// by `Θ` and `Θm` in rad, scaled so that the generalised mass
/// `Jm Θm² + Jh Θ² + ∫₀ᴸ ρu² ds + mp u(L)² + Jp u'(L)²` is 1 kg·m² (a physical motion is this
/// shape times a dimensionless modal coordinate). The sign makes the tip deflection
/// `u(L) ≥ 0` (or the tip slope, if the tip does not move).
#[derive(Debug, Clone, PartialEq)]
pub struct ExactMode {
    /// Natural angular frequency `ω` in rad/s.
    pub omega_rad_s: f64,
    /// Non-dimensional root `λ = βL`, with `β⁴ = ρω²/EI`.
    pub lambda: f64,
    /// The boundary the mode belongs to.
    pub boundary: Boundary,
    arm: ArmParams,
    basis: Basis,
    coefficients: [f64; 4],
    hub: f64,
    motor: f64,
}

impl ExactMode {
    /// Natural frequency `f = ω/2π` in Hz.
    pub fn frequency_hz(&self) -> f64 {
        self.omega_rad_s / (2.0 * std::f64::consts::PI)
    }

    /// Hub rotation amplitude `Θ` in rad (0 for the locked hub).
    pub fn hub_amplitude(&self) -> f64 {
        self.hub
    }

    /// Motor rotation amplitude `Θm = kΘ/(k − Jm ω²)` in rad (`Θ` for the rigid joint, 0 for
    /// the locked motor and the locked hub).
    pub fn motor_amplitude(&self) -> f64 {
        self.motor
    }

    /// `n`-th derivative (`n ≤ 3`) of the absolute deflection `u` at arc length `s` (m), in
    /// m^(1−n).
    fn absolute_derivative(&self, s: f64, n: usize) -> f64 {
        let l = self.arm.link_length;
        let d = self.basis.values(self.lambda, s / l);
        let sum: f64 = (0..4).map(|k| self.coefficients[k] * d[n][k]).sum();
        sum / l.powi(n as i32)
    }

    /// Absolute (inertial, small-angle) deflection amplitude `u(s) = w(s) + (R+s)Θ` in m at
    /// arc length `s ∈ [0, L]` in m.
    pub fn absolute_deflection(&self, s: f64) -> f64 {
        self.absolute_derivative(s, 0)
    }

    /// Deflection `w(s) = u(s) − (R+s)Θ` in the tangential (hub) frame, in m.
    pub fn deflection(&self, s: f64) -> f64 {
        self.absolute_derivative(s, 0) - (self.arm.hub_radius + s) * self.hub
    }

    /// Slope `w'(s) = u'(s) − Θ` in the tangential frame, dimensionless (rad).
    pub fn slope(&self, s: f64) -> f64 {
        self.absolute_derivative(s, 1) - self.hub
    }

    /// Curvature `w''(s) = u''(s)` in 1/m (per unit modal coordinate).
    pub fn curvature(&self, s: f64) -> f64 {
        self.absolute_derivative(s, 2)
    }

    /// Third derivative `w'''(s) = u'''(s)` in 1/m² (shear force over `EI`).
    pub fn curvature_gradient(&self, s: f64) -> f64 {
        self.absolute_derivative(s, 3)
    }

    /// Generalised-mass inner product with `other` (MODEL.md §2 at `Ω = 0`):
    /// `Jm Θm Θm' + Jh Θ Θ' + ∫₀ᴸ ρ u u' ds + mp u(L) u'(L) + Jp u_s(L) u_s'(L)`, the link
    /// integral by composite 8-point Gauss–Legendre quadrature (one panel per radian of the
    /// faster mode, exact to rounding). It is 1 for `other == self` and 0 between two
    /// different modes of the same arm and boundary.
    pub fn mass_product(&self, other: &ExactMode) -> f64 {
        let arm = &self.arm;
        let l = arm.link_length;
        let panels = (self.lambda.max(other.lambda).ceil() as usize) + 2;
        let h = 1.0 / panels as f64;
        let mut integral = 0.0;
        for p in 0..panels {
            let centre = (p as f64 + 0.5) * h;
            for (x, w) in GL_NODES.iter().zip(GL_WEIGHTS) {
                for sign in [-1.0, 1.0] {
                    let s = (centre + sign * 0.5 * h * x) * l;
                    integral +=
                        w * 0.5 * h * self.absolute_deflection(s) * other.absolute_deflection(s);
                }
            }
        }
        arm.motor_inertia * self.motor * other.motor
            + arm.hub_inertia * self.hub * other.hub
            + arm.mass_per_length * l * integral
            + arm.payload_mass * self.absolute_deflection(l) * other.absolute_deflection(l)
            + arm.payload_inertia * self.absolute_derivative(l, 1) * other.absolute_derivative(l, 1)
    }

    /// `Jm Θm² + Jh Θ² + ∫₀ᴸ ρu² ds + mp u(L)² + Jp u'(L)²` in kg·m², with the link integral
    /// in closed form for `λ ≥ 2`: for any solution of `u'''' = λ⁴u` on `[0, 1]`,
    /// `4λ⁴ ∫u² dx = [3u u''' − u'u'' + x(λ⁴u² − 2u'u''' + u''²)]₀¹` (by parts, using
    /// `u'''' = λ⁴u` twice; checked against the quadrature to 1e-15 in the tests).
    /// Below `λ = 2` the bracket cancels like `λ⁴`, so the quadrature of
    /// [`ExactMode::mass_product`] is used there.
    fn generalised_mass(&self) -> f64 {
        let lam = self.lambda;
        if lam < LAMBDA_SWITCH {
            return self.mass_product(self);
        }
        let bracket = |x: f64| {
            let d = self.basis.values(lam, x);
            let u: [f64; 4] =
                std::array::from_fn(|n| (0..4).map(|k| self.coefficients[k] * d[n][k]).sum());
            3.0 * u[0] * u[3] - u[1] * u[2]
                + x * (lam.powi(4) * u[0] * u[0] - 2.0 * u[1] * u[3] + u[2] * u[2])
        };
        let link = (bracket(1.0) - bracket(0.0)) / (4.0 * lam.powi(4));
        let arm = &self.arm;
        let l = arm.link_length;
        arm.motor_inertia * self.motor * self.motor
            + arm.hub_inertia * self.hub * self.hub
            + arm.mass_per_length * l * link
            + arm.payload_mass * self.absolute_deflection(l).powi(2)
            + arm.payload_inertia * self.absolute_derivative(l, 1).powi(2)
    }

    /// Builds the mass-normalised mode at the root `lambda` from the null vector of `H`.
    fn at_root(
        arm: &ArmParams,
        problem: &Problem,
        lambda: f64,
        omega_scale: f64,
    ) -> Result<Self, ModelError> {
        let basis = Basis::for_lambda(lambda);
        let n = problem.size();
        let h = problem.matrix(lambda, basis);
        let m = DMatrix::from_fn(n, n, |i, j| h[i][j]);
        let svd =
            m.try_svd(false, true, f64::EPSILON, 10_000)
                .ok_or(ModelError::NoConvergence {
                    what: "SVD of the characteristic matrix",
                })?;
        let v_t = svd.v_t.as_ref().ok_or(ModelError::NoConvergence {
            what: "SVD of the characteristic matrix",
        })?;
        let (imin, smin) = svd
            .singular_values
            .iter()
            .copied()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .ok_or(ModelError::NoConvergence {
                what: "SVD of the characteristic matrix",
            })?;
        let smax = svd.singular_values.max();
        if smin.is_nan() || smin > NULL_SPACE_TOL * smax {
            return Err(ModelError::NoConvergence {
                what: "exact root: the characteristic matrix is not singular there",
            });
        }
        let x: Vec<f64> = (0..n).map(|j| v_t[(imin, j)]).collect();
        let l = arm.link_length;
        let (hub, motor) = match problem.boundary {
            Boundary::LockedHub => (0.0, 0.0),
            Boundary::LockedMotor => (x[4] / l, 0.0),
            Boundary::RigidJoint => (x[4] / l, x[4] / l),
            Boundary::FreeMotor => (x[4] / l, x[5] / l),
        };
        let mut mode = ExactMode {
            omega_rad_s: lambda * lambda * omega_scale,
            lambda,
            boundary: problem.boundary,
            arm: *arm,
            basis,
            coefficients: [x[0], x[1], x[2], x[3]],
            hub,
            motor,
        };
        let mass = mode.generalised_mass();
        if !(mass.is_finite() && mass > 0.0) {
            return Err(ModelError::NoConvergence {
                what: "exact mode normalisation",
            });
        }
        let tip = mode.absolute_deflection(l);
        let tip_slope = mode.absolute_derivative(l, 1) * l;
        let reference = if tip.abs() > 1e-6 * tip_slope.abs() {
            tip
        } else {
            tip_slope
        };
        let scale = reference.signum() / mass.sqrt();
        for c in mode.coefficients.iter_mut() {
            *c *= scale;
        }
        mode.hub *= scale;
        mode.motor *= scale;
        Ok(mode)
    }
}

fn check_count(count: usize) -> Result<(), ModelError> {
    if (1..=MAX_EXACT_MODES).contains(&count) {
        Ok(())
    } else {
        Err(ModelError::InvalidParameter {
            name: "model.modes",
            range: "integer in 1..=50",
            value: count as f64,
        })
    }
}

/// `√(EI/(ρL⁴))` in rad/s: `ω = λ²·` this.
fn omega_scale(arm: &ArmParams) -> f64 {
    (arm.flexural_rigidity / (arm.mass_per_length * arm.link_length.powi(4))).sqrt()
}

/// The non-dimensional roots `λ = βL` of the `count` lowest flexible modes, ascending.
fn exact_lambdas(
    arm: &ArmParams,
    boundary: Boundary,
    count: usize,
) -> Result<(Problem, Vec<f64>), ModelError> {
    arm.validate()?;
    check_count(count)?;
    let problem = Problem::new(arm, boundary);
    let roots = problem.roots(count)?;
    Ok((problem, roots))
}

/// The `count` lowest flexible natural modes of the non-rotating arm, ascending in frequency,
/// from the exact characteristic equation `det H(ω) = 0` (MODEL.md §4.1), each with its
/// mass-normalised mode shape. The `ω = 0` rigid-body mode of [`Boundary::FreeMotor`] and
/// [`Boundary::RigidJoint`] is not included (see [`Boundary::has_rigid_body_mode`]).
///
/// # Errors
/// [`ModelError::InvalidParameter`] for invalid `arm` fields or `count` outside
/// `1..=`[`MAX_EXACT_MODES`] (named `model.modes`); [`ModelError::NoConvergence`] if a root
/// or its null vector cannot be resolved (not seen for any valid input in testing).
pub fn exact_modes(
    arm: &ArmParams,
    boundary: Boundary,
    count: usize,
) -> Result<Vec<ExactMode>, ModelError> {
    let (problem, roots) = exact_lambdas(arm, boundary, count)?;
    let scale = omega_scale(arm);
    roots
        .into_iter()
        .map(|lambda| ExactMode::at_root(arm, &problem, lambda, scale))
        .collect()
}

/// Spectrum of the arm at hub speed 0 by the exact method: the `count` lowest flexible
/// frequencies in Hz, ascending (rigid-body mode excluded). `centrifugal` is only echoed in
/// the answer: at `Ω = 0` both centrifugal models agree.
///
/// # Errors
/// As [`exact_modes`].
pub fn exact_spectrum(
    arm: &ArmParams,
    boundary: Boundary,
    centrifugal: Centrifugal,
    count: usize,
) -> Result<Spectrum, ModelError> {
    let (_, roots) = exact_lambdas(arm, boundary, count)?;
    let scale = omega_scale(arm) / (2.0 * std::f64::consts::PI);
    Ok(Spectrum {
        hub_speed_rad_s: 0.0,
        boundary,
        centrifugal,
        method: Method::Exact,
        stable: true,
        frequencies_hz: roots.into_iter().map(|l| l * l * scale).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bases_agree_on_the_solution_space() {
        // Both bases solve u'''' = λ⁴u: check by the derivative cycle at λ = 2.
        for basis in [Basis::Krylov, Basis::Exponential] {
            let lam = 2.0;
            let d = basis.values(lam, 0.37);
            // Fourth derivative from a finite difference of the third.
            let h = 1e-5;
            let dp = basis.values(lam, 0.37 + h);
            let dm = basis.values(lam, 0.37 - h);
            for k in 0..4 {
                let d4 = (dp[3][k] - dm[3][k]) / (2.0 * h);
                assert!((d4 - lam.powi(4) * d[0][k]).abs() < 1e-6, "{basis:?} {k}");
                let d1 = (dp[0][k] - dm[0][k]) / (2.0 * h);
                assert!((d1 - d[1][k]).abs() < 1e-7, "{basis:?} {k}");
            }
        }
    }

    #[test]
    fn krylov_series_matches_closed_form() {
        let z: f64 = 1.7;
        let g = krylov_series(z);
        let s = 0.5 * (z.cosh() + z.cos());
        let v = 0.5 * (z.sinh() - z.sin());
        assert!((g[0] - s).abs() < 1e-15);
        assert!((g[3] - v / z.powi(3)).abs() < 1e-14);
    }

    #[test]
    fn beam_stiffness_tends_to_the_static_one() {
        // Static Euler–Bernoulli element stiffness (EI/L³) [12 6 −12 6; 6 4 −6 2; ...].
        let d = beam_dynamic_stiffness(1e-3).unwrap();
        let k = [
            [12.0, 6.0, -12.0, 6.0],
            [6.0, 4.0, -6.0, 2.0],
            [-12.0, -6.0, 12.0, -6.0],
            [6.0, 2.0, -6.0, 4.0],
        ];
        for i in 0..4 {
            for j in 0..4 {
                assert!((d[i][j] - k[i][j]).abs() < 1e-6, "{i}{j}: {}", d[i][j]);
            }
        }
    }

    #[test]
    fn clamped_clamped_count_steps_at_the_textbook_roots() {
        // cos λ cosh λ = 1: 4.730041, 7.853205, 10.995608 (Blevins table 8-1).
        assert_eq!(clamped_clamped_count(4.72), 0);
        assert_eq!(clamped_clamped_count(4.74), 1);
        assert_eq!(clamped_clamped_count(7.85), 1);
        assert_eq!(clamped_clamped_count(7.86), 2);
        assert_eq!(clamped_clamped_count(10.99), 2);
        assert_eq!(clamped_clamped_count(11.0), 3);
    }

    #[test]
    fn count_brackets_the_cantilever_roots() {
        let arm = ArmParams {
            payload_mass: 0.0,
            payload_inertia: 0.0,
            ..ArmParams::default()
        };
        let p = Problem::new(&arm, Boundary::LockedHub);
        assert_eq!(p.count_below(1.87).unwrap(), 0);
        assert_eq!(p.count_below(1.88).unwrap(), 1);
        assert_eq!(p.count_below(4.69).unwrap(), 1);
        assert_eq!(p.count_below(4.70).unwrap(), 2);
    }

    /// A heavy hub nearly decouples the motor-on-spring mode (`ω² ≈ k/Jm`) from the link;
    /// tuned onto the second locked-hub mode, the two free-motor roots veer within a tiny
    /// gap that a sign-change scan on a grid of step 1e-3 in λ steps over.
    #[test]
    fn count_resolves_a_veering_pair_a_grid_misses() {
        let base = ArmParams {
            hub_inertia: 1e6,
            ..ArmParams::default()
        };
        let locked = exact_modes(&base, Boundary::LockedHub, 2).unwrap();
        let w = locked[1].omega_rad_s;
        let arm = ArmParams {
            joint_stiffness: base.motor_inertia * w * w,
            ..base
        };
        let modes = exact_modes(&arm, Boundary::FreeMotor, 4).unwrap();
        let (a, b) = (modes[1].lambda, modes[2].lambda);
        // Measured gap: 2.3e-8 in λ (6e-9 relative).
        assert!(b > a && (b - a) < 1e-7 * a, "pair {a} {b}");
        assert!(((a - locked[1].lambda) / a).abs() < 1e-3);
        // Both are genuine: the motor moves in one sense against the link, then the other.
        let p = Problem::new(&arm, Boundary::FreeMotor);
        assert_eq!(p.count_below(0.5 * (a + b)).unwrap(), 2 + p.rigid_modes());
        // A plain grid around the pair sees no sign change at all.
        let basis = Basis::Exponential;
        let lo = (a * 1e3).floor() / 1e3;
        let (f0, f1) = (p.determinant(lo, basis), p.determinant(lo + 1e-3, basis));
        assert_eq!(f0 < 0.0, f1 < 0.0, "{f0} {f1}");
    }

    /// Bisecting `[0, 25π]` probes `12.5π`, within e^{−39} of a clamped–clamped pole; the
    /// count there once came out one low and a spurious root 12.5π replaced the true
    /// 13th root ≈ 38.92 of this lightly tip-loaded cantilever.
    #[test]
    fn bisection_does_not_stop_on_a_clamped_clamped_pole() {
        let arm = ArmParams {
            link_length: 1.0,
            flexural_rigidity: 1.0,
            mass_per_length: 1.0,
            payload_mass: 0.014_465_899_535_860_726,
            payload_inertia: 0.0,
            ..ArmParams::default()
        };
        let modes = exact_modes(&arm, Boundary::LockedHub, 24).unwrap();
        let l = modes[12].lambda;
        assert!((l - 12.5 * std::f64::consts::PI).abs() > 0.1, "λ₁₃ = {l}");
        assert!(l > modes[11].lambda + 3.0 && l < modes[13].lambda - 3.0);
    }

    /// A cantilever's roots approach the clamped–clamped frequencies of the whole link like
    /// `4e^{−λ}`; counted as a single member, the 8th root (λ ≈ 23.56, 1e-10 from a pole) was
    /// lost to a spurious one on the pole. Here a 2e-10 tip inertia ratio moves that root
    /// by ~2e-6 relative, which must be found, with a genuine null vector.
    #[test]
    fn roots_next_to_whole_link_poles_are_found() {
        let arm = ArmParams {
            link_length: 17.833_161_129_639_01,
            flexural_rigidity: 1.0,
            mass_per_length: 0.082_958_710_035_029_79,
            hub_radius: 0.0,
            hub_inertia: 0.0,
            payload_mass: 0.0,
            payload_inertia: 8.051_621_764_797_554e-8,
            ..ArmParams::default()
        };
        let modes = exact_modes(&arm, Boundary::LockedHub, 9).unwrap();
        let l = modes[7].lambda;
        let pole = 7.5 * std::f64::consts::PI;
        assert!(
            ((l - pole) / pole).abs() < 1e-5 && (l - pole).abs() > 1e-8,
            "λ₈ = {l}"
        );
    }

    #[test]
    fn closed_form_link_norm_matches_the_quadrature() {
        let arm = ArmParams::default();
        for b in Boundary::ALL {
            for m in exact_modes(&arm, b, 20).unwrap() {
                let (closed, quad) = (m.generalised_mass(), m.mass_product(&m));
                assert!(
                    (closed - quad).abs() < 1e-13,
                    "{b} λ {}: {closed} {quad}",
                    m.lambda
                );
            }
        }
    }

    #[test]
    fn rejects_bad_count() {
        let arm = ArmParams::default();
        let err = exact_modes(&arm, Boundary::FreeMotor, 0).unwrap_err();
        assert!(err.to_string().contains("model.modes"), "{err}");
        assert!(exact_modes(&arm, Boundary::FreeMotor, MAX_EXACT_MODES + 1).is_err());
    }
}
