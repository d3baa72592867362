//! Assembly of the link's FEM matrices for an arm (MODEL.md §4.2).
//!
//! The link `s ∈ [0, L]` is cut into `N` equal Hermite-cubic elements ([`HermiteElement`]);
//! the root node `s = 0` is clamped in the hub frame, so the beam coordinates are
//! `η = [w₁, w'₁, w₂, w'₂, …, w_N, w'_N] ∈ R^{2N}` (deflection in m and slope in rad at the
//! nodes `s_j = j L / N`, `j = 1..N`). [`FemModel`] holds the matrices of MODEL.md §4.2:
//!
//! - `Mb = ∫ρ φφᵀ ds + mp e_w e_wᵀ + Jp e_θ e_θᵀ` (consistent mass with the payload),
//! - `Mw = ∫ρ φφᵀ ds + mp e_w e_wᵀ` (the same without `Jp`: the softening mass),
//! - `Kb = ∫EI φ''φ''ᵀ ds` (bending stiffness),
//! - `G = ∫P̂(s) φ'φ'ᵀ ds` (geometric stiffness per unit Ω², `P̂` of MODEL.md §2),
//! - `b = ∫ρ(R+s) φ ds + mp(R+L) e_w + Jp e_θ` (rigid–flexible coupling),
//! - `J0 = Jh + ∫ρ(R+s)² ds + mp(R+L)² + Jp` (hub-side rigid inertia),
//!
//! `e_w`, `e_θ` being the tip deflection and tip slope DOFs. It also exposes the element
//! quadrature points ([`FemModel::quadrature_points`]) so that other integrals of FEM fields
//! (mode shapes) can be computed with the same exact rule.

use std::sync::OnceLock;

use faer::{Mat, MatRef};

use crate::model::fem::beam::{ElementVector, HermiteElement, ShapeValues, gauss_legendre_unit};
use crate::model::params::check_elements;
use crate::model::{ArmParams, Centrifugal, ModelError};

/// The assembled FEM description of the link of one arm, root clamped.
///
/// All matrices are `2N × 2N` over `η`, symmetric; see the module docs for their
/// definitions and units (kg, kg·m, kg·m² for the mass-like entries depending on the DOF
/// pair; N/m, N, N·m for the stiffness-like ones; `G` in N·s² likewise).
#[derive(Debug, Clone)]
pub struct FemModel {
    arm: ArmParams,
    elements: usize,
    element: HermiteElement,
    mb: Band,
    mw: Band,
    kb: Band,
    g: Band,
    /// Dense copies of `mb, mw, kb, g`, built on first request only (the frequency path
    /// reads the bands).
    dense: [OnceLock<Mat<f64>>; 4],
    b: Vec<f64>,
    j0: f64,
}

/// One Gauss point of one element, with everything needed to integrate FEM fields there.
///
/// For a field with nodal vector `η`, its value at the point is
/// `Σ_a shape.n[a] · η[dofs[a]]` over the DOFs that are `Some` (the clamped root DOFs of
/// the first element are `None` and contribute zero); [`QuadraturePoint::gather`] does this.
/// `Σ weight · f(s)` over all points of all elements is the 4-point Gauss–Legendre integral
/// of `f` over `[0, L]`, exact for piecewise polynomials of degree ≤ 7 in `s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QuadraturePoint {
    /// Element index, `0..N`, from the root.
    pub element: usize,
    /// Arc length of the point along the link, in m.
    pub s: f64,
    /// Quadrature weight in m (Jacobian included).
    pub weight: f64,
    /// Global `η` index of each of the element's DOFs `[w₁, w'₁, w₂, w'₂]`; `None` for the
    /// clamped root node.
    pub dofs: [Option<usize>; 4],
    /// Shape functions and their arc-length derivatives at the point.
    pub shape: ShapeValues,
}

impl QuadraturePoint {
    /// The element DOF values `[w₁, w'₁, w₂, w'₂]` taken from a global `η` (zero for the
    /// clamped root DOFs).
    ///
    /// # Panics
    /// If `eta` is shorter than a DOF index of this point (a `η` of another model).
    #[track_caller]
    pub fn gather(&self, eta: &[f64]) -> ElementVector {
        self.dofs.map(|d| d.map_or(0.0, |i| eta[i]))
    }
}

impl FemModel {
    /// Assembles the link of `arm` with `elements` equal elements.
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] from [`ArmParams::validate`], or named
    /// `model.elements` when `elements` is not in `1..=`[`MAX_ELEMENTS`](crate::model::MAX_ELEMENTS).
    pub fn new(arm: &ArmParams, elements: usize) -> Result<Self, ModelError> {
        arm.validate()?;
        check_elements(elements)?;
        let n = 2 * elements;
        let h = arm.link_length / elements as f64;
        let element = HermiteElement::new(h);
        let (rho, ei, r) = (arm.mass_per_length, arm.flexural_rigidity, arm.hub_radius);
        let me = element.mass(rho);
        let ke = element.bending_stiffness(ei);
        let mut mb = Band::zeros(n);
        let mut kb = Band::zeros(n);
        let mut g = Band::zeros(n);
        let mut b = vec![0.0; n];
        for e in 0..elements {
            let s0 = e as f64 * h;
            let ge = element.geometric_stiffness(|x| arm.tension_per_speed_sq(s0 + x));
            let be = element.coupling(rho, r + s0);
            let dofs = element_dofs(e);
            for (a, da) in dofs.iter().enumerate() {
                let Some(i) = *da else { continue };
                b[i] += be[a];
                for (c, dc) in dofs.iter().enumerate() {
                    let Some(j) = *dc else { continue };
                    if j > i {
                        continue;
                    }
                    mb.lower[i][i - j] += me[a][c];
                    kb.lower[i][i - j] += ke[a][c];
                    g.lower[i][i - j] += ge[a][c];
                }
            }
        }
        let (tip_w, tip_slope) = (n - 2, n - 1);
        let (mp, jp, l) = (arm.payload_mass, arm.payload_inertia, arm.link_length);
        mb.lower[tip_w][0] += mp;
        let mw = mb.clone();
        mb.lower[tip_slope][0] += jp;
        b[tip_w] += mp * (r + l);
        b[tip_slope] += jp;
        let j0 = arm.hub_inertia
            + rho * ((r + l).powi(3) - r.powi(3)) / 3.0
            + mp * (r + l) * (r + l)
            + jp;
        Ok(Self {
            arm: *arm,
            elements,
            element,
            mb,
            mw,
            kb,
            g,
            dense: Default::default(),
            b,
            j0,
        })
    }

    /// The arm this model was assembled for.
    pub fn arm(&self) -> &ArmParams {
        &self.arm
    }

    /// Number of link elements `N`.
    pub fn elements(&self) -> usize {
        self.elements
    }

    /// Element length `h = L/N` in m.
    pub fn element_length(&self) -> f64 {
        self.element.length()
    }

    /// The (shared) element description.
    pub fn element(&self) -> &HermiteElement {
        &self.element
    }

    /// Number of beam coordinates, `2N`.
    pub fn dof_count(&self) -> usize {
        2 * self.elements
    }

    /// `η` index of the tip deflection `w(L)`, `2N − 2`.
    pub fn tip_deflection_index(&self) -> usize {
        2 * self.elements - 2
    }

    /// `η` index of the tip slope `w'(L)`, `2N − 1`.
    pub fn tip_slope_index(&self) -> usize {
        2 * self.elements - 1
    }

    /// `Mb`: consistent beam mass plus `mp` on the tip `w` DOF and `Jp` on the tip `w'` DOF.
    pub fn mass_beam(&self) -> MatRef<'_, f64> {
        self.dense[0].get_or_init(|| self.mb.to_dense()).as_ref()
    }

    /// `Mw`: consistent beam mass plus `mp` on the tip `w` DOF (no `Jp`); the softening mass.
    pub fn mass_softening(&self) -> MatRef<'_, f64> {
        self.dense[1].get_or_init(|| self.mw.to_dense()).as_ref()
    }

    /// `Kb = ∫EI φ''φ''ᵀ ds`, the bending stiffness.
    pub fn stiffness_bending(&self) -> MatRef<'_, f64> {
        self.dense[2].get_or_init(|| self.kb.to_dense()).as_ref()
    }

    /// `G = ∫P̂ φ'φ'ᵀ ds`, the geometric stiffness per unit Ω² (N·s² scale).
    pub fn stiffness_geometric(&self) -> MatRef<'_, f64> {
        self.dense[3].get_or_init(|| self.g.to_dense()).as_ref()
    }

    /// `b = ∫ρ(R+s)φ ds + mp(R+L)e_w + Jp e_θ`, the rigid–flexible coupling.
    pub fn coupling(&self) -> &[f64] {
        &self.b
    }

    /// `J0 = Jh + ∫ρ(R+s)² ds + mp(R+L)² + Jp`, the hub-side rigid inertia in kg·m².
    pub fn hub_side_inertia(&self) -> f64 {
        self.j0
    }

    /// The rotating beam stiffness `Kb + Ω²(G − ε Mw)` at hub speed `hub_speed_rad_s`,
    /// `ε = 1` for [`Centrifugal::StiffeningSoftening`], `0` otherwise (MODEL.md §4.2).
    pub fn beam_stiffness(&self, hub_speed_rad_s: f64, centrifugal: Centrifugal) -> Mat<f64> {
        let w2 = hub_speed_rad_s * hub_speed_rad_s;
        let eps = if centrifugal.softening() { 1.0 } else { 0.0 };
        let n = self.dof_count();
        Mat::from_fn(n, n, |i, j| {
            self.kb.get(i, j) + w2 * (self.g.get(i, j) - eps * self.mw.get(i, j))
        })
    }

    /// Lower bands `[i][d] = A(i, i − d)`, `d = 0..=3`, of `(Kb, G, Mw, Mb)`: all entries of
    /// these matrices outside `|i − j| ≤ 3` are zero.
    pub(crate) fn bands(&self) -> [&[[f64; BAND + 1]]; 4] {
        [
            &self.kb.lower,
            &self.g.lower,
            &self.mw.lower,
            &self.mb.lower,
        ]
    }

    /// Global `η` indices of element `e`'s DOFs `[w₁, w'₁, w₂, w'₂]` (`None` at the clamped
    /// root).
    ///
    /// # Panics
    /// If `e >= N`.
    #[track_caller]
    pub fn element_dofs(&self, e: usize) -> [Option<usize>; 4] {
        assert!(e < self.elements, "element {e} of {}", self.elements);
        element_dofs(e)
    }

    /// Every Gauss point of every element, root first ([`QuadraturePoint`]); `4N` points.
    pub fn quadrature_points(&self) -> impl Iterator<Item = QuadraturePoint> + '_ {
        let h = self.element.length();
        (0..self.elements).flat_map(move |e| {
            let s0 = e as f64 * h;
            gauss_legendre_unit()
                .into_iter()
                .map(move |(xi, w)| QuadraturePoint {
                    element: e,
                    s: s0 + xi * h,
                    weight: w * h,
                    dofs: element_dofs(e),
                    shape: self.element.shape(xi),
                })
        })
    }

    /// Element index and local `ξ ∈ [0, 1]` of arc length `s`, checked to lie in `[0, L]`.
    fn locate(&self, s: f64) -> Result<(usize, f64), ModelError> {
        let l = self.arm.link_length;
        if !(s.is_finite() && (0.0..=l).contains(&s)) {
            return Err(ModelError::InvalidParameter {
                name: "arc_length",
                range: "finite, within [0, link.length]",
                value: s,
            });
        }
        let h = self.element.length();
        let e = ((s / h).floor() as usize).min(self.elements - 1);
        let xi = ((s - e as f64 * h) / h).clamp(0.0, 1.0);
        Ok((e, xi))
    }

    #[track_caller]
    fn check_eta(&self, eta: &[f64]) {
        assert_eq!(
            eta.len(),
            self.dof_count(),
            "η has {} entries, the model has 2N = {}",
            eta.len(),
            self.dof_count()
        );
    }

    /// Deflection `w(s)` in m of the field with nodal vector `eta` (length `2N`).
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] named `arc_length` if `s` is not in `[0, L]`.
    ///
    /// # Panics
    /// If `eta.len() != 2N`.
    #[track_caller]
    pub fn deflection(&self, eta: &[f64], s: f64) -> Result<f64, ModelError> {
        self.check_eta(eta);
        let (e, xi) = self.locate(s)?;
        let d = element_dofs(e).map(|d| d.map_or(0.0, |i| eta[i]));
        Ok(self.element.shape(xi).deflection(&d))
    }

    /// Slope `w'(s)` in rad of the field with nodal vector `eta` (length `2N`).
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] named `arc_length` if `s` is not in `[0, L]`.
    ///
    /// # Panics
    /// If `eta.len() != 2N`.
    #[track_caller]
    pub fn slope(&self, eta: &[f64], s: f64) -> Result<f64, ModelError> {
        self.check_eta(eta);
        let (e, xi) = self.locate(s)?;
        let d = element_dofs(e).map(|d| d.map_or(0.0, |i| eta[i]));
        Ok(self.element.shape(xi).slope(&d))
    }
}

/// Half-bandwidth of the beam matrices: an element couples the two DOFs of each of its two
/// nodes, so `|i − j| ≤ 3` for every nonzero entry.
pub(crate) const BAND: usize = 3;

/// A symmetric `n × n` matrix of half-bandwidth [`BAND`], stored as its lower band.
#[derive(Debug, Clone)]
struct Band {
    /// `lower[i][d] = A(i, i − d)` (zero where `d > i`).
    lower: Vec<[f64; BAND + 1]>,
}

impl Band {
    fn zeros(n: usize) -> Self {
        Self {
            lower: vec![[0.0; BAND + 1]; n],
        }
    }

    /// `A(i, j)`, zero outside the band.
    fn get(&self, i: usize, j: usize) -> f64 {
        let (hi, lo) = if i >= j { (i, j) } else { (j, i) };
        if hi - lo <= BAND {
            self.lower[hi][hi - lo]
        } else {
            0.0
        }
    }

    fn to_dense(&self) -> Mat<f64> {
        let n = self.lower.len();
        Mat::from_fn(n, n, |i, j| self.get(i, j))
    }
}

/// `η` indices of element `e`'s DOFs; the root node (node 0) is clamped.
pub(crate) fn element_dofs(e: usize) -> [Option<usize>; 4] {
    let node = |j: usize, k: usize| if j == 0 { None } else { Some(2 * (j - 1) + k) };
    [node(e, 0), node(e, 1), node(e + 1, 0), node(e + 1, 1)]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arm() -> ArmParams {
        ArmParams::default()
    }

    fn quad(m: MatRef<'_, f64>, x: &[f64]) -> f64 {
        let mut s = 0.0;
        for i in 0..x.len() {
            for j in 0..x.len() {
                s += x[i] * m[(i, j)] * x[j];
            }
        }
        s
    }

    #[test]
    fn element_count_is_validated() {
        for bad in [0, crate::model::MAX_ELEMENTS + 1] {
            let err = FemModel::new(&arm(), bad).unwrap_err().to_string();
            assert!(
                err.contains("model.elements") && err.contains("1..=400"),
                "{err}"
            );
        }
        let bad_arm = ArmParams {
            link_length: -1.0,
            ..arm()
        };
        assert!(
            FemModel::new(&bad_arm, 4)
                .unwrap_err()
                .to_string()
                .contains("link.length")
        );
    }

    #[test]
    fn matrices_are_symmetric_and_sized() {
        let m = FemModel::new(&arm(), 7).unwrap();
        assert_eq!(m.dof_count(), 14);
        assert_eq!(m.tip_deflection_index(), 12);
        assert_eq!(m.tip_slope_index(), 13);
        for a in [
            m.mass_beam(),
            m.mass_softening(),
            m.stiffness_bending(),
            m.stiffness_geometric(),
        ] {
            assert_eq!((a.nrows(), a.ncols()), (14, 14));
            for i in 0..14 {
                for j in 0..14 {
                    assert_eq!(a[(i, j)], a[(j, i)]);
                }
            }
        }
        let (mb, mw) = (m.mass_beam(), m.mass_softening());
        assert_eq!(mb[(13, 13)] - mw[(13, 13)], arm().payload_inertia);
        assert_eq!(mb[(12, 12)], mw[(12, 12)]);
    }

    #[test]
    fn a_parabola_reproduces_the_defining_integrals() {
        // The admissible field w(s) = s² (w(0) = w'(0) = 0; η: w_j = s_j², w'_j = 2 s_j) is
        // represented exactly by the cubics, so each matrix must return its integral:
        // ηᵀMbη = ∫ρ s⁴ + mp L⁴ + Jp (2L)², bᵀη = ∫ρ(R+s)s² + mp(R+L)L² + Jp 2L,
        // ηᵀGη = ∫P̂ 4s² = 4ρ(R L⁴/12 + L⁵/15) + 4 mp(R+L)L³/3, ηᵀKbη = ∫EI·4 = 4 EI L.
        let a = ArmParams {
            link_length: 0.9,
            ..arm()
        };
        let m = FemModel::new(&a, 5).unwrap();
        let (l, rho, r, mp, jp, ei) = (
            a.link_length,
            a.mass_per_length,
            a.hub_radius,
            a.payload_mass,
            a.payload_inertia,
            a.flexural_rigidity,
        );
        let h = m.element_length();
        let eta: Vec<f64> = (1..=5)
            .flat_map(|j| {
                let s = j as f64 * h;
                [s * s, 2.0 * s]
            })
            .collect();
        let close = |got: f64, want: f64| {
            assert!((got - want).abs() < 1e-14 * want.abs(), "{got} vs {want}")
        };
        close(
            quad(m.mass_beam(), &eta),
            rho * l.powi(5) / 5.0 + mp * l.powi(4) + jp * 4.0 * l * l,
        );
        close(
            quad(m.mass_softening(), &eta),
            rho * l.powi(5) / 5.0 + mp * l.powi(4),
        );
        let coupling: f64 = m.coupling().iter().zip(&eta).map(|(b, e)| b * e).sum();
        close(
            coupling,
            rho * (r * l.powi(3) / 3.0 + l.powi(4) / 4.0) + mp * (r + l) * l * l + jp * 2.0 * l,
        );
        close(
            quad(m.stiffness_geometric(), &eta),
            4.0 * rho * (r * l.powi(4) / 12.0 + l.powi(5) / 15.0)
                + 4.0 * mp * (r + l) * l.powi(3) / 3.0,
        );
        // The bending form cancels entries of size 12 EI/h³ ≈ 3·10³ × the result: allow
        // rounding at that scale.
        let kb = quad(m.stiffness_bending(), &eta);
        assert!((kb - 4.0 * ei * l).abs() < 1e-11 * 4.0 * ei * l, "{kb}");
        let j0 =
            a.hub_inertia + rho * ((r + l).powi(3) - r.powi(3)) / 3.0 + mp * (r + l).powi(2) + jp;
        close(m.hub_side_inertia(), j0);
    }

    #[test]
    fn quadrature_points_integrate_the_link() {
        let a = arm();
        let m = FemModel::new(&a, 6).unwrap();
        let pts: Vec<_> = m.quadrature_points().collect();
        assert_eq!(pts.len(), 24);
        let length: f64 = pts.iter().map(|p| p.weight).sum();
        assert!((length - a.link_length).abs() < 1e-15);
        // ∫ s³ ds = L⁴/4, exact for the rule.
        let m3: f64 = pts.iter().map(|p| p.weight * p.s.powi(3)).sum();
        assert!((m3 - a.link_length.powi(4) / 4.0).abs() < 1e-15);
        // Integrating ρφφᵀ with the points gives Mw minus the payload: check ∫ρ w² for the
        // cubic w = s³ (exact in the basis).
        let h = m.element_length();
        let eta: Vec<f64> = (1..=6)
            .flat_map(|j| {
                let s = j as f64 * h;
                [s.powi(3), 3.0 * s * s]
            })
            .collect();
        let by_points: f64 = pts
            .iter()
            .map(|p| {
                let w = p.shape.deflection(&p.gather(&eta));
                p.weight * a.mass_per_length * w * w
            })
            .sum();
        let l = a.link_length;
        assert!((by_points - a.mass_per_length * l.powi(7) / 7.0).abs() < 1e-14);
        let tip = eta[m.tip_deflection_index()];
        let mw_form = quad(m.mass_softening(), &eta) - a.payload_mass * tip * tip;
        assert!((mw_form - by_points).abs() < 1e-14);
        assert_eq!(pts[0].dofs, [None, None, Some(0), Some(1)]);
        assert_eq!(pts[23].dofs, [Some(8), Some(9), Some(10), Some(11)]);
    }

    #[test]
    fn field_evaluation_reproduces_a_cubic() {
        let a = arm();
        let m = FemModel::new(&a, 3).unwrap();
        let f = |s: f64| 0.2 * s * s - 0.7 * s.powi(3);
        let df = |s: f64| 0.4 * s - 2.1 * s * s;
        let h = m.element_length();
        let eta: Vec<f64> = (1..=3)
            .flat_map(|j| [f(j as f64 * h), df(j as f64 * h)])
            .collect();
        for s in [0.0, 0.1, 1.0 / 3.0, 0.5, 0.99, 1.0] {
            assert!((m.deflection(&eta, s).unwrap() - f(s)).abs() < 1e-15);
            assert!((m.slope(&eta, s).unwrap() - df(s)).abs() < 1e-14);
        }
        for bad in [-0.1, 1.01, f64::NAN] {
            let err = m.deflection(&eta, bad).unwrap_err().to_string();
            assert!(err.contains("arc_length"), "{err}");
        }
    }

    #[test]
    fn rotating_beam_stiffness_combines_the_parts() {
        let m = FemModel::new(&arm(), 4).unwrap();
        let omega = 3.0;
        let k0 = m.beam_stiffness(omega, Centrifugal::Stiffening);
        let k1 = m.beam_stiffness(omega, Centrifugal::StiffeningSoftening);
        for i in 0..8 {
            for j in 0..8 {
                let want0 = m.stiffness_bending()[(i, j)] + 9.0 * m.stiffness_geometric()[(i, j)];
                assert!((k0[(i, j)] - want0).abs() <= 1e-14 * want0.abs().max(1.0));
                let want1 = want0 - 9.0 * m.mass_softening()[(i, j)];
                assert!((k1[(i, j)] - want1).abs() <= 1e-14 * want0.abs().max(1.0));
            }
        }
    }
}
