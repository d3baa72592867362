//! The lowest eigenvalues of the FEM pencil `(K(Ω), M)` of one boundary by Sturm counts on
//! its banded structure, for [`FemModel::spectrum`]: `O(N)` per step against the dense
//! solve's `O(N³)`, and more accurate on fine meshes.
//!
//! With the coordinates ordered `[η, angles]`, `K − σM` is banded (half-bandwidth 3) plus
//! one dense row/column per angle, and its `LDLᵀ` (band first, then the `≤ 2 × 2` Schur
//! complement of the angles) gives by Sylvester's law of inertia the number of eigenvalues
//! below `σ` (the rigid-body mode, exactly 0, is subtracted; no deflation needed). Each of the
//! lowest `m` flexible eigenvalues is isolated by these counts (bisection in `log σ`), then
//! refined by Rayleigh-quotient iteration whose every factorisation also tightens the
//! bracket, so no eigenvalue is missed or counted twice. The quotient's numerator is the
//! strain energy summed over the Gauss points with curvatures from nodal differences, which
//! rounds at `≈ ε N` instead of `ε N⁴` relative: the cantilever's fundamental follows the
//! `h⁴` law down to 7e-13 at `N = 400`. A case this path cannot certify (beam block of `K(Ω)`
//! not positive definite, non-monotone counts, no convergence) returns `None`, and the dense
//! path answers.

use crate::model::fem::assembly::BAND;
use crate::model::{Boundary, Centrifugal, FemModel};

/// A pivot below this fraction of its row's scale `|K_ii| + |σ M_ii|` makes the count of
/// that factorisation untrusted.
const SMALL_PIVOT: f64 = 1e-10;

/// Rayleigh-quotient iterations allowed per eigenvalue (3–6 are used).
const MAX_REFINEMENTS: usize = 30;

/// The pencil `(K(Ω), M)` of one boundary stored as the banded beam block plus a dense
/// "arrow" of the `a ≤ 2` angle coordinates, ordered `[η, angles]` (the angles last, so that
/// eliminating the banded block first causes no fill-in).
#[derive(Debug)]
pub(super) struct ArrowPencil {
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
    gauss: [(f64, f64); crate::model::fem::beam::GAUSS_POINTS],
    /// `P̂(s)` at every Gauss point, element by element.
    tension: Vec<[f64; crate::model::fem::beam::GAUSS_POINTS]>,
}

impl StrainEnergy {
    fn new(model: &FemModel, w2: f64, eps: f64) -> Self {
        let arm = model.arm();
        let h = model.element_length();
        let gauss = crate::model::fem::beam::gauss_legendre_unit().map(|(xi, w)| (xi, w * h));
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
    pub(super) fn new(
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
    pub(super) fn lowest(&self, m: usize) -> Option<Vec<f64>> {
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
}
