//! The Euler–Bernoulli Hermite-cubic beam element (MODEL.md §4.2).
//!
//! One element of length `h` spans the local coordinate `x = ξ h`, `ξ ∈ [0, 1]`, with the
//! nodal degrees of freedom `[w₁, w'₁, w₂, w'₂]` (deflection in m and slope in rad at the
//! element's start and end). The transverse deflection inside the element is
//! $w(x) = N(\xi)^\top d$ with the cubic Hermite shape functions
//!
//! $N_1 = 1 - 3\xi^2 + 2\xi^3,\; N_2 = h(\xi - 2\xi^2 + \xi^3),\;
//!  N_3 = 3\xi^2 - 2\xi^3,\; N_4 = h(\xi^3 - \xi^2)$.
//!
//! Every element matrix is an integral over the element, evaluated with 4-point
//! Gauss–Legendre quadrature ([`GAUSS_POINTS`]), exact for polynomials up to degree 7: the
//! consistent mass (degree 6), the bending stiffness (degree 2), the geometric stiffness with
//! a quadratic tension (degree 6) and the rigid–flexible coupling with a linear weight
//! (degree 4) are therefore integrated exactly.

/// Number of Gauss–Legendre points per element used by every element integral.
pub const GAUSS_POINTS: usize = 4;

/// 4-point Gauss–Legendre rule mapped to `ξ ∈ [0, 1]`: `(ξ, weight)` pairs, weights summing
/// to 1. Exact for polynomials in `ξ` of degree ≤ 7 (Abramowitz & Stegun, Table 25.4).
pub fn gauss_legendre_unit() -> [(f64, f64); GAUSS_POINTS] {
    // Nodes ±sqrt(3/7 ∓ 2/7 sqrt(6/5)) and weights (18 ± sqrt 30)/36 on [-1, 1].
    let s65 = (6.0_f64 / 5.0).sqrt();
    let inner = (3.0 / 7.0 - 2.0 / 7.0 * s65).sqrt();
    let outer = (3.0 / 7.0 + 2.0 / 7.0 * s65).sqrt();
    let w_inner = (18.0 + 30.0_f64.sqrt()) / 36.0;
    let w_outer = (18.0 - 30.0_f64.sqrt()) / 36.0;
    [
        (0.5 * (1.0 - outer), 0.5 * w_outer),
        (0.5 * (1.0 - inner), 0.5 * w_inner),
        (0.5 * (1.0 + inner), 0.5 * w_inner),
        (0.5 * (1.0 + outer), 0.5 * w_outer),
    ]
}

/// A 4×4 element matrix, ordered `[w₁, w'₁, w₂, w'₂]`.
pub type ElementMatrix = [[f64; 4]; 4];

/// A 4-vector over the element DOFs `[w₁, w'₁, w₂, w'₂]`.
pub type ElementVector = [f64; 4];

/// Values of the four shape functions and of their first two derivatives with respect to
/// the arc length at one point of an element.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapeValues {
    /// `N(ξ)`, dimensionless for the deflection DOFs and in m for the slope DOFs.
    pub n: ElementVector,
    /// `dN/ds = N'(ξ)/h`, in 1/m (deflection DOFs) and dimensionless (slope DOFs).
    pub d1: ElementVector,
    /// `d²N/ds² = N''(ξ)/h²`, in 1/m² (deflection DOFs) and 1/m (slope DOFs).
    pub d2: ElementVector,
}

impl ShapeValues {
    /// `w = N·d` at this point, for element DOFs `d`.
    pub fn deflection(&self, d: &ElementVector) -> f64 {
        dot4(&self.n, d)
    }

    /// `w' = N'·d` at this point, for element DOFs `d`.
    pub fn slope(&self, d: &ElementVector) -> f64 {
        dot4(&self.d1, d)
    }

    /// `w'' = N''·d` at this point, for element DOFs `d`.
    pub fn curvature(&self, d: &ElementVector) -> f64 {
        dot4(&self.d2, d)
    }
}

fn dot4(a: &ElementVector, b: &ElementVector) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]
}

/// A uniform Euler–Bernoulli Hermite-cubic element of length `h` (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HermiteElement {
    length: f64,
}

impl HermiteElement {
    /// An element of length `length` m.
    ///
    /// # Panics
    /// If `length` is not finite and `> 0` (a programming error: callers derive it from a
    /// validated link length and element count).
    #[track_caller]
    pub fn new(length: f64) -> Self {
        assert!(
            length.is_finite() && length > 0.0,
            "element length must be finite and > 0, got {length}"
        );
        Self { length }
    }

    /// Element length `h` in m.
    pub fn length(&self) -> f64 {
        self.length
    }

    /// Shape functions and their arc-length derivatives at `ξ ∈ [0, 1]`.
    pub fn shape(&self, xi: f64) -> ShapeValues {
        let h = self.length;
        let (x2, x3) = (xi * xi, xi * xi * xi);
        let n = [
            1.0 - 3.0 * x2 + 2.0 * x3,
            h * (xi - 2.0 * x2 + x3),
            3.0 * x2 - 2.0 * x3,
            h * (x3 - x2),
        ];
        let d1 = [
            (-6.0 * xi + 6.0 * x2) / h,
            1.0 - 4.0 * xi + 3.0 * x2,
            (6.0 * xi - 6.0 * x2) / h,
            3.0 * x2 - 2.0 * xi,
        ];
        let d2 = [
            (-6.0 + 12.0 * xi) / (h * h),
            (-4.0 + 6.0 * xi) / h,
            (6.0 - 12.0 * xi) / (h * h),
            (-2.0 + 6.0 * xi) / h,
        ];
        ShapeValues { n, d1, d2 }
    }

    /// Sum over the Gauss points of `weight · f(x, shape)`, `x = ξ h` the local coordinate
    /// in m, the weight including the Jacobian `h`.
    fn integrate_matrix(&self, f: impl Fn(f64, &ShapeValues) -> ElementMatrix) -> ElementMatrix {
        let mut out = [[0.0; 4]; 4];
        for (xi, w) in gauss_legendre_unit() {
            let sv = self.shape(xi);
            let m = f(xi * self.length, &sv);
            let wh = w * self.length;
            for i in 0..4 {
                for j in 0..4 {
                    out[i][j] += wh * m[i][j];
                }
            }
        }
        out
    }

    /// Consistent mass matrix $\int_0^h \rho N N^\top dx$ for mass per length `rho` (kg/m).
    ///
    /// Equals $\frac{\rho h}{420}$ times the classical matrix (Przemieniecki, *Theory of
    /// Matrix Structural Analysis*, 1968, eq. 11.41).
    pub fn mass(&self, rho: f64) -> ElementMatrix {
        self.integrate_matrix(|_, sv| outer_sym(&sv.n, rho))
    }

    /// Bending stiffness matrix $\int_0^h EI N'' N''^\top dx$ for rigidity `ei` (N·m²).
    ///
    /// Equals $\frac{EI}{h^3}$ times the classical matrix (Przemieniecki 1968, eq. 5.115).
    pub fn bending_stiffness(&self, ei: f64) -> ElementMatrix {
        self.integrate_matrix(|_, sv| outer_sym(&sv.d2, ei))
    }

    /// Geometric (tension) stiffness $\int_0^h P(x) N' N'^\top dx$ for an axial tension
    /// `tension(x)` in N (or N·s² per unit Ω²) given at the local coordinate `x ∈ [0, h]` m.
    ///
    /// Exact when `tension` is a polynomial of degree ≤ 3 in `x`.
    pub fn geometric_stiffness(&self, tension: impl Fn(f64) -> f64) -> ElementMatrix {
        self.integrate_matrix(|x, sv| outer_sym(&sv.d1, tension(x)))
    }

    /// Rigid–flexible coupling vector $\int_0^h \rho\,(r_0 + x) N dx$ (kg·m per DOF unit):
    /// `rho` in kg/m, `r0` the distance of the element's start from the rotation axis in m.
    pub fn coupling(&self, rho: f64, r0: f64) -> ElementVector {
        let mut out = [0.0; 4];
        for (xi, w) in gauss_legendre_unit() {
            let sv = self.shape(xi);
            let wh = w * self.length * rho * (r0 + xi * self.length);
            for i in 0..4 {
                out[i] += wh * sv.n[i];
            }
        }
        out
    }
}

/// `scale · a aᵀ`, symmetric to the bit (the upper triangle is mirrored).
fn outer_sym(a: &ElementVector, scale: f64) -> ElementMatrix {
    let mut m = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in i..4 {
            m[i][j] = scale * a[i] * a[j];
            m[j][i] = m[i][j];
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Relative tolerance for quadrature vs closed form: a few ulps of the matrix scale.
    const TOL: f64 = 1e-13;

    fn assert_matrix_close(a: &ElementMatrix, b: &ElementMatrix, scale: f64) {
        for i in 0..4 {
            for j in 0..4 {
                assert!(
                    (a[i][j] - b[i][j]).abs() <= TOL * scale,
                    "entry ({i},{j}): {} vs {}",
                    a[i][j],
                    b[i][j]
                );
            }
        }
    }

    fn quad_form(m: &ElementMatrix, d: &ElementVector) -> f64 {
        let mut s = 0.0;
        for i in 0..4 {
            for j in 0..4 {
                s += d[i] * m[i][j] * d[j];
            }
        }
        s
    }

    #[test]
    fn gauss_rule_integrates_degree_seven_exactly() {
        // ∫₀¹ ξ^p dξ = 1/(p+1) for p ≤ 7; the rule must miss at p = 8.
        for p in 0..=7 {
            let q: f64 = gauss_legendre_unit()
                .iter()
                .map(|(x, w)| w * x.powi(p))
                .sum();
            assert!((q - 1.0 / f64::from(p + 1)).abs() < 1e-15, "p = {p}: {q}");
        }
        let q8: f64 = gauss_legendre_unit()
            .iter()
            .map(|(x, w)| w * x.powi(8))
            .sum();
        assert!((q8 - 1.0 / 9.0).abs() > 1e-6);
    }

    #[test]
    fn shape_functions_interpolate_nodal_values() {
        let e = HermiteElement::new(0.3);
        let a = e.shape(0.0);
        let b = e.shape(1.0);
        assert_eq!(a.n, [1.0, 0.0, 0.0, 0.0]);
        assert_eq!(b.n, [0.0, 0.0, 1.0, 0.0]);
        for (got, want) in a.d1.iter().zip([0.0, 1.0, 0.0, 0.0]) {
            assert!((got - want).abs() < 1e-15);
        }
        for (got, want) in b.d1.iter().zip([0.0, 0.0, 0.0, 1.0]) {
            assert!((got - want).abs() < 1e-15);
        }
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let e = HermiteElement::new(0.7);
        let h = e.length();
        let dxi = 1e-6;
        for xi in [0.1, 0.37, 0.8] {
            let (lo, mid, hi) = (e.shape(xi - dxi), e.shape(xi), e.shape(xi + dxi));
            for i in 0..4 {
                let fd1 = (hi.n[i] - lo.n[i]) / (2.0 * dxi * h);
                let fd2 = (hi.d1[i] - lo.d1[i]) / (2.0 * dxi * h);
                assert!((fd1 - mid.d1[i]).abs() < 1e-8, "N'_{i} at {xi}");
                assert!((fd2 - mid.d2[i]).abs() < 1e-7, "N''_{i} at {xi}");
            }
        }
    }

    #[test]
    fn mass_matches_closed_form() {
        // Przemieniecki (1968) eq. 11.41: ρh/420 [156 22h 54 −13h; …].
        let (h, rho) = (0.4, 2.5);
        let c = rho * h / 420.0;
        let want = [
            [156.0, 22.0 * h, 54.0, -13.0 * h],
            [22.0 * h, 4.0 * h * h, 13.0 * h, -3.0 * h * h],
            [54.0, 13.0 * h, 156.0, -22.0 * h],
            [-13.0 * h, -3.0 * h * h, -22.0 * h, 4.0 * h * h],
        ]
        .map(|r| r.map(|v| c * v));
        assert_matrix_close(&HermiteElement::new(h).mass(rho), &want, 156.0 * c);
    }

    #[test]
    fn bending_stiffness_matches_closed_form() {
        // Przemieniecki (1968) eq. 5.115: EI/h³ [12 6h −12 6h; …].
        let (h, ei) = (0.4, 6.21);
        let c = ei / (h * h * h);
        let want = [
            [12.0, 6.0 * h, -12.0, 6.0 * h],
            [6.0 * h, 4.0 * h * h, -6.0 * h, 2.0 * h * h],
            [-12.0, -6.0 * h, 12.0, -6.0 * h],
            [6.0 * h, 2.0 * h * h, -6.0 * h, 4.0 * h * h],
        ]
        .map(|r| r.map(|v| c * v));
        assert_matrix_close(
            &HermiteElement::new(h).bending_stiffness(ei),
            &want,
            12.0 * c,
        );
    }

    #[test]
    fn constant_tension_geometric_stiffness_matches_closed_form() {
        // Przemieniecki (1968) eq. 15.19 (P/30h)[36 3h −36 3h; 3h 4h² −3h −h²; …].
        let (h, p) = (0.25, 3.0);
        let c = p / (30.0 * h);
        let want = [
            [36.0, 3.0 * h, -36.0, 3.0 * h],
            [3.0 * h, 4.0 * h * h, -3.0 * h, -h * h],
            [-36.0, -3.0 * h, 36.0, -3.0 * h],
            [3.0 * h, -h * h, -3.0 * h, 4.0 * h * h],
        ]
        .map(|r| r.map(|v| c * v));
        assert_matrix_close(
            &HermiteElement::new(h).geometric_stiffness(|_| p),
            &want,
            36.0 * c,
        );
    }

    #[test]
    fn quadratic_tension_is_integrated_exactly() {
        // ∫₀ʰ P(x) w'(x)² dx for w = x³ (d = [0, 0, h³, 3h²]) and P = a + b x + c x²:
        // w'² = 9x⁴, so the integral is 9(a h⁵/5 + b h⁶/6 + c h⁷/7).
        let (h, a, b, c) = (0.6, 2.0, -1.5, 0.7);
        let e = HermiteElement::new(h);
        let g = e.geometric_stiffness(|x| a + b * x + c * x * x);
        let d = [0.0, 0.0, h.powi(3), 3.0 * h * h];
        let want = 9.0 * (a * h.powi(5) / 5.0 + b * h.powi(6) / 6.0 + c * h.powi(7) / 7.0);
        assert!((quad_form(&g, &d) - want).abs() < 1e-14 * want.abs());
    }

    #[test]
    fn element_matrices_are_symmetric() {
        let e = HermiteElement::new(0.13);
        for m in [
            e.mass(0.324),
            e.bending_stiffness(6.21),
            e.geometric_stiffness(|x| 1.0 + x * x),
        ] {
            for i in 0..4 {
                for j in 0..4 {
                    assert_eq!(m[i][j], m[j][i], "({i},{j})");
                }
            }
        }
    }

    #[test]
    fn rigid_body_motions_have_zero_strain_energy() {
        // A translation w = a and a rotation w = b x of the element store no bending energy;
        // with the bending matrix of scale EI/h³ ~ 1e3 the residual must be at rounding level.
        let h = 0.2;
        let e = HermiteElement::new(h);
        let k = e.bending_stiffness(6.21);
        let translation = [1.0, 0.0, 1.0, 0.0];
        let rotation = [0.0, 1.0, h, 1.0];
        for d in [translation, rotation] {
            let mut kd = [0.0; 4];
            for i in 0..4 {
                kd[i] = (0..4).map(|j| k[i][j] * d[j]).sum();
            }
            for v in kd {
                assert!(v.abs() < 1e-11 * 6.21 / h.powi(3), "{kd:?}");
            }
        }
        // A constant curvature w = x²/2 has energy ∫EI dx = EI h.
        let bend = [0.0, 0.0, 0.5 * h * h, h];
        assert!((quad_form(&k, &bend) - 6.21 * h).abs() < 1e-13);
        // The geometric stiffness sees slope only: a translation stores no tension energy.
        let g = e.geometric_stiffness(|x| 2.0 + x);
        assert!(quad_form(&g, &translation).abs() < 1e-14);
    }

    #[test]
    fn mass_of_rigid_motions_is_exact() {
        // Translation: ∫ρ dx = ρh; rotation about the start: ∫ρ x² dx = ρh³/3.
        let (h, rho) = (0.3, 0.8);
        let m = HermiteElement::new(h).mass(rho);
        assert!((quad_form(&m, &[1.0, 0.0, 1.0, 0.0]) - rho * h).abs() < 1e-15);
        let rot = quad_form(&m, &[0.0, 1.0, h, 1.0]);
        assert!((rot - rho * h.powi(3) / 3.0).abs() < 1e-15);
    }

    #[test]
    fn coupling_matches_moment_integrals() {
        // For a translation, Σ b_i d_i = ∫ρ(r0 + x)dx = ρ(r0 h + h²/2).
        let (h, rho, r0) = (0.25, 0.324, 0.55);
        let b = HermiteElement::new(h).coupling(rho, r0);
        let tr = b[0] + b[2];
        assert!((tr - rho * (r0 * h + 0.5 * h * h)).abs() < 1e-15);
        // For a rotation about the start, ∫ρ(r0 + x) x dx = ρ(r0 h²/2 + h³/3).
        let rot = b[1] + b[2] * h + b[3];
        assert!((rot - rho * (r0 * h * h / 2.0 + h.powi(3) / 3.0)).abs() < 1e-15);
    }
}
