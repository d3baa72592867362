//! Exact non-rotating natural frequencies and mode shapes (MODEL.md §4.1) against textbook
//! roots, the limits that must come out of the same code, and the properties every mode must
//! have (boundary conditions satisfied, unit generalised mass, mass-orthogonality).
//!
//! A wrong sign in any row of the characteristic matrix, a lost root, a spurious one or a
//! mis-normalised shape moves one of these numbers far outside its tolerance.

use proptest::prelude::*;
use sff_twin::model::{
    ArmParams, Boundary, Centrifugal, ExactMode, MAX_EXACT_MODES, Method, exact_modes,
    exact_spectrum,
};

/// Relative tolerance against 7-digit textbook roots (half a unit in the last digit is
/// ~3e-7 relative for λ ≈ 1.9).
const TEXTBOOK_REL: f64 = 1e-6;

/// A bare link: no payload, default link, hub and drive.
fn bare_link() -> ArmParams {
    ArmParams {
        payload_mass: 0.0,
        payload_inertia: 0.0,
        ..ArmParams::default()
    }
}

fn lambdas(arm: &ArmParams, boundary: Boundary, count: usize) -> Vec<f64> {
    exact_modes(arm, boundary, count)
        .unwrap()
        .iter()
        .map(|m| m.lambda)
        .collect()
}

fn assert_rel(got: f64, want: f64, tol: f64, what: &str) {
    let rel = ((got - want) / want).abs();
    assert!(
        rel <= tol,
        "{what}: got {got}, want {want}, rel {rel:e} > {tol:e}"
    );
}

#[test]
fn locked_hub_bare_link_is_the_clamped_free_cantilever() {
    // Clamped–free beam, 1 + cos λ cosh λ = 0: Blevins, Formulas for Natural Frequency and
    // Mode Shape (1979), table 8-1, case 3.
    let want = [1.875104, 4.694091, 7.854757, 10.995541];
    let got = lambdas(&bare_link(), Boundary::LockedHub, 4);
    for (g, w) in got.iter().zip(want) {
        assert_rel(*g, w, TEXTBOOK_REL, "cantilever λ");
    }
}

#[test]
fn cantilever_high_modes_solve_the_frequency_equation_without_overflow() {
    // Clamped–free: 1 + cos λ cosh λ = 0, i.e. cos λ + 1/cosh λ = 0 (Blevins table 8-1),
    // whose n-th root is (n − ½)π + O(2e^{−λ}). The residual of the overflow-free form is
    // |δλ| to first order, so it measures the root error directly, up to n = 50 (λ ≈ 155,
    // where cosh λ ≈ 1e67 would wreck a plain cosh/sinh determinant).
    let got = lambdas(&bare_link(), Boundary::LockedHub, MAX_EXACT_MODES);
    for (i, g) in got.iter().enumerate() {
        let n = (i + 1) as f64;
        let residual = g.cos() + 1.0 / g.cosh();
        assert!(
            residual.abs() < 1e-13 * g,
            "mode {n}: λ {g}, residual {residual:e}"
        );
        if i >= 3 {
            let asymptote = (n - 0.5) * std::f64::consts::PI;
            assert!(
                (g - asymptote).abs() < 2.1 * (-asymptote).exp() + 1e-13 * g,
                "mode {n}: {g}"
            );
        }
    }
}

#[test]
fn weightless_pinned_hub_is_the_pinned_free_beam() {
    // R = 0, Jh = 0, rigid joint with a negligible motor: the hub is a frictionless pin.
    // Pinned–free beam, tan λ = tanh λ: λ = 3.926602, 7.068583, 10.210176 (Blevins table
    // 8-1, case 6), plus the ω = 0 rigid rotation, which is reported apart.
    let arm = ArmParams {
        hub_radius: 0.0,
        hub_inertia: 0.0,
        motor_inertia: 1e-15,
        ..bare_link()
    };
    let want = [3.926602, 7.068583, 10.210176];
    let got = lambdas(&arm, Boundary::RigidJoint, 3);
    for (g, w) in got.iter().zip(want) {
        assert_rel(*g, w, TEXTBOOK_REL, "pinned-free λ");
    }
    assert!(Boundary::RigidJoint.has_rigid_body_mode());
    // The first flexible mode is the pinned-free one, not a near-zero rigid rotation.
    assert!(got[0] > 3.0);
}

#[test]
fn locked_hub_with_unit_tip_mass_ratio() {
    // Cantilever with tip mass mp/(ρL) = 1, Jp = 0: (βL)² = 1.557298, 16.25009, 50.89584
    // (Mathematical Problems in Engineering 2017, article 1568019, Table 1, J = 0 column).
    let base = bare_link();
    let arm = ArmParams {
        payload_mass: base.mass_per_length * base.link_length,
        ..base
    };
    let want = [1.557298, 16.25009, 50.89584];
    let got = lambdas(&arm, Boundary::LockedHub, 3);
    for (g, w) in got.iter().zip(want) {
        // Half a unit in the last quoted digit.
        let digits = if w < 10.0 { 5e-7 } else { 5e-6 };
        assert!((g * g - w).abs() <= digits, "(βL)² = {} vs {w}", g * g);
    }
}

#[test]
fn stiff_joint_free_motor_tends_to_the_rigid_joint() {
    // k → ∞ makes J* = Jh + Jm (MODEL.md §4.1); the extra joint mode runs off to infinity.
    let arm = ArmParams::default();
    let stiff = ArmParams {
        joint_stiffness: 1e9,
        ..arm
    };
    let free = lambdas(&stiff, Boundary::FreeMotor, 5);
    let rigid = lambdas(&arm, Boundary::RigidJoint, 5);
    for (f, r) in free.iter().zip(&rigid) {
        assert_rel(*f, *r, 1e-5, "k → ∞");
    }
    // And it is a limit, not an identity: at the default k they differ.
    let soft = lambdas(&arm, Boundary::FreeMotor, 5);
    assert!(((soft[0] - rigid[0]) / rigid[0]).abs() > 1e-2);
}

#[test]
fn heavy_motor_free_motor_tends_to_the_locked_motor() {
    // Jm → ∞: ω² J* → Jh ω² − k (MODEL.md §4.1).
    let arm = ArmParams::default();
    let heavy = ArmParams {
        motor_inertia: 1e7,
        ..arm
    };
    let free = lambdas(&heavy, Boundary::FreeMotor, 5);
    let locked = lambdas(&arm, Boundary::LockedMotor, 5);
    for (f, l) in free.iter().zip(&locked) {
        assert_rel(*f, *l, 1e-5, "Jm → ∞");
    }
}

/// Residuals of the five (six) equations of MODEL.md §4.1, each relative to the largest term
/// in it.
fn boundary_residuals(arm: &ArmParams, m: &ExactMode) -> Vec<f64> {
    let (l, ei) = (arm.link_length, arm.flexural_rigidity);
    let w2 = m.omega_rad_s * m.omega_rad_s;
    let rel = |terms: &[f64]| {
        let sum: f64 = terms.iter().sum();
        let big = terms.iter().fold(0.0_f64, |a, t| a.max(t.abs()));
        sum.abs() / big.max(f64::MIN_POSITIVE)
    };
    let th = m.hub_amplitude();
    let thm = m.motor_amplitude();
    let u_l = m.absolute_deflection(l);
    let slope_l = m.slope(l) + th; // u'(L)
    let mut r = vec![
        // Clamped in the hub frame: w(0) = 0, w'(0) = 0 (scaled by the tip values).
        m.deflection(0.0).abs() / u_l.abs().max(1e-300),
        m.slope(0.0).abs() / slope_l.abs().max(m.curvature(0.0).abs() * l),
        rel(&[ei * m.curvature(l), -arm.payload_inertia * w2 * slope_l]),
        rel(&[ei * m.curvature_gradient(l), arm.payload_mass * w2 * u_l]),
    ];
    match m.boundary {
        Boundary::LockedHub => {
            assert_eq!(th, 0.0);
        }
        Boundary::FreeMotor => {
            r.push(rel(&[
                ei * m.curvature(0.0),
                -arm.hub_radius * ei * m.curvature_gradient(0.0),
                arm.hub_inertia * w2 * th,
                arm.joint_stiffness * (thm - th),
            ]));
            r.push(rel(&[
                -arm.motor_inertia * w2 * thm,
                arm.joint_stiffness * (thm - th),
            ]));
        }
        Boundary::LockedMotor => {
            assert_eq!(thm, 0.0);
            r.push(rel(&[
                ei * m.curvature(0.0),
                -arm.hub_radius * ei * m.curvature_gradient(0.0),
                arm.hub_inertia * w2 * th,
                -arm.joint_stiffness * th,
            ]));
        }
        Boundary::RigidJoint => {
            assert_eq!(thm, th);
            r.push(rel(&[
                ei * m.curvature(0.0),
                -arm.hub_radius * ei * m.curvature_gradient(0.0),
                (arm.hub_inertia + arm.motor_inertia) * w2 * th,
            ]));
        }
    }
    r
}

#[test]
fn mode_shapes_satisfy_the_equations_and_are_mass_orthonormal() {
    let arm = ArmParams::default();
    for boundary in Boundary::ALL {
        let modes = exact_modes(&arm, boundary, 8).unwrap();
        for (i, m) in modes.iter().enumerate() {
            for (k, r) in boundary_residuals(&arm, m).iter().enumerate() {
                assert!(
                    *r < 1e-9,
                    "{boundary} mode {i} equation {k}: residual {r:e}"
                );
            }
            for (j, n) in modes.iter().enumerate() {
                let p = m.mass_product(n);
                let want = if i == j { 1.0 } else { 0.0 };
                assert!(
                    (p - want).abs() < 1e-8,
                    "{boundary} modes {i},{j}: mass product {p:e}"
                );
            }
            assert!(m.absolute_deflection(arm.link_length) >= 0.0);
        }
    }
}

#[test]
fn mode_shapes_of_the_cantilever_match_the_closed_form() {
    // Clamped–free: w(s) ∝ cosh βs − cos βs − σ(sinh βs − sin βs),
    // σ = (cosh λ + cos λ)/(sinh λ + sin λ) (Blevins table 8-1); for ρL = 1 kg and unit
    // generalised mass the closed form is normalised to ∫ρw² = 1, where ∫₀ᴸ w² = L for
    // that shape (tip value 2).
    let arm = ArmParams {
        mass_per_length: 1.0,
        ..bare_link()
    };
    let modes = exact_modes(&arm, Boundary::LockedHub, 3).unwrap();
    for m in &modes {
        let (lam, l) = (m.lambda, arm.link_length);
        let sigma = (lam.cosh() + lam.cos()) / (lam.sinh() + lam.sin());
        for s in [0.1, 0.35, 0.6, 0.9, 1.0] {
            let b = lam * s / l;
            let w = b.cosh() - b.cos() - sigma * (b.sinh() - b.sin());
            let want = w * (-1.0_f64).powi(modes.iter().position(|x| x == m).unwrap() as i32);
            // Tip of the closed form is 2·(−1)^(n+1); ours is made positive.
            assert!(
                (m.deflection(s) - want).abs() < 1e-9,
                "λ {lam} s {s}: {} vs {want}",
                m.deflection(s)
            );
        }
    }
}

#[test]
fn default_arm_first_five_roots_exist_ascend_and_differ() {
    let arm = ArmParams::default();
    for boundary in Boundary::ALL {
        let s = exact_spectrum(&arm, boundary, Centrifugal::Stiffening, 5).unwrap();
        assert_eq!(s.method, Method::Exact);
        assert_eq!(s.hub_speed_rad_s, 0.0);
        assert_eq!(s.frequencies_hz.len(), 5);
        println!("{boundary}: {:?}", s.frequencies_hz);
        for w in s.frequencies_hz.windows(2) {
            assert!(
                w[1] > w[0] * (1.0 + 1e-6),
                "{boundary}: {:?}",
                s.frequencies_hz
            );
        }
        assert!(s.frequencies_hz[0] > 0.0);
    }
    // One added constraint interlaces the spectra (Rayleigh's theorem of constraint, e.g.
    // Meirovitch, Principles and Techniques of Vibrations, §5.5): locking the hub of the
    // locked-motor arm, locking the motor of the free arm, and tying motor to hub.
    let f = |b| {
        exact_spectrum(&arm, b, Centrifugal::Stiffening, 6)
            .unwrap()
            .frequencies_hz
    };
    let (free, lm, lh, rj) = (
        f(Boundary::FreeMotor),
        f(Boundary::LockedMotor),
        f(Boundary::LockedHub),
        f(Boundary::RigidJoint),
    );
    for i in 0..5 {
        assert!(
            lm[i] <= lh[i] && lh[i] <= lm[i + 1],
            "locked hub vs locked motor, {i}"
        );
        assert!(
            lm[i] <= free[i] && free[i] <= lm[i + 1],
            "free vs locked motor, {i}"
        );
        assert!(
            free[i] <= rj[i] && rj[i] <= free[i + 1],
            "rigid joint vs free, {i}"
        );
    }
}

#[test]
fn spectrum_echoes_the_centrifugal_model_and_agrees_with_the_modes() {
    let arm = ArmParams::default();
    let a = exact_spectrum(&arm, Boundary::FreeMotor, Centrifugal::Stiffening, 4).unwrap();
    let b = exact_spectrum(
        &arm,
        Boundary::FreeMotor,
        Centrifugal::StiffeningSoftening,
        4,
    )
    .unwrap();
    assert_eq!(a.centrifugal, Centrifugal::Stiffening);
    assert_eq!(b.centrifugal, Centrifugal::StiffeningSoftening);
    assert_eq!(a.frequencies_hz, b.frequencies_hz);
    let modes = exact_modes(&arm, Boundary::FreeMotor, 4).unwrap();
    for (m, f) in modes.iter().zip(&a.frequencies_hz) {
        assert_rel(m.frequency_hz(), *f, 1e-15, "spectrum vs modes");
    }
}

#[test]
fn invalid_input_is_named() {
    let arm = ArmParams {
        link_length: -1.0,
        ..ArmParams::default()
    };
    let e = exact_modes(&arm, Boundary::FreeMotor, 3)
        .unwrap_err()
        .to_string();
    assert!(e.contains("link.length"), "{e}");
    let e = exact_spectrum(
        &ArmParams::default(),
        Boundary::LockedHub,
        Centrifugal::Stiffening,
        MAX_EXACT_MODES + 1,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("model.modes") && e.contains("51"), "{e}");
}

/// Log-uniform strategy on `[lo, hi]`.
fn log_range(lo: f64, hi: f64) -> impl Strategy<Value = f64> {
    (lo.ln()..hi.ln()).prop_map(f64::exp)
}

/// Zero or log-uniform on `[lo, hi]`.
fn zero_or(lo: f64, hi: f64) -> impl Strategy<Value = f64> {
    prop_oneof![1 => Just(0.0), 4 => log_range(lo, hi)]
}

fn any_arm() -> impl Strategy<Value = ArmParams> {
    (
        (
            log_range(0.05, 20.0),
            log_range(1e-3, 1e5),
            log_range(1e-3, 1e3),
        ),
        (zero_or(1e-3, 2.0), zero_or(1e-8, 1e2), log_range(1e-8, 1e2)),
        (log_range(1e-3, 1e7), zero_or(1e-4, 1e2), zero_or(1e-8, 1e1)),
    )
        .prop_map(|((l, ei, rho), (r, jh, jm), (k, mp, jp))| ArmParams {
            link_length: l,
            flexural_rigidity: ei,
            mass_per_length: rho,
            hub_radius: r,
            hub_inertia: jh,
            motor_inertia: jm,
            joint_stiffness: k,
            payload_mass: mp,
            payload_inertia: jp,
        })
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 512,
        rng_seed: proptest::test_runner::RngSeed::Fixed(0x5ff_7a1e),
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn any_valid_arm_gives_finite_positive_ascending_roots(
        arm in any_arm(),
        b in 0usize..4,
        count in 1usize..=MAX_EXACT_MODES,
    ) {
        let boundary = Boundary::ALL[b];
        let modes = exact_modes(&arm, boundary, count).unwrap();
        prop_assert_eq!(modes.len(), count);
        for m in &modes {
            prop_assert!(m.omega_rad_s.is_finite() && m.omega_rad_s > 0.0);
            let mass = m.mass_product(m);
            prop_assert!((mass - 1.0).abs() < 1e-6, "mass {}", mass);
        }
        for w in modes.windows(2) {
            prop_assert!(w[1].omega_rad_s >= w[0].omega_rad_s, "{} {}", w[0].lambda, w[1].lambda);
        }
    }
}

/// Independent Hermite-cubic FEM of MODEL.md §4.2 at Ω = 0 with `n` link elements: the
/// flexible frequencies in Hz (rigid-body mode dropped), from `K x = ω² M x`.
fn fem_frequencies_hz(arm: &ArmParams, boundary: Boundary, n: usize) -> Vec<f64> {
    use nalgebra::DMatrix;
    let (l, ei, rho, r) = (
        arm.link_length,
        arm.flexural_rigidity,
        arm.mass_per_length,
        arm.hub_radius,
    );
    let h = l / n as f64;
    let ke = [
        [12.0, 6.0 * h, -12.0, 6.0 * h],
        [6.0 * h, 4.0 * h * h, -6.0 * h, 2.0 * h * h],
        [-12.0, -6.0 * h, 12.0, -6.0 * h],
        [6.0 * h, 2.0 * h * h, -6.0 * h, 4.0 * h * h],
    ];
    let me = [
        [156.0, 22.0 * h, 54.0, -13.0 * h],
        [22.0 * h, 4.0 * h * h, 13.0 * h, -3.0 * h * h],
        [54.0, 13.0 * h, 156.0, -22.0 * h],
        [-13.0 * h, -3.0 * h * h, -22.0 * h, 4.0 * h * h],
    ];
    // q = [θm, θ, η] with η the 2n nodal (w, w') of nodes 1..=n (root node clamped).
    let dim = 2 + 2 * n;
    let mut m = DMatrix::<f64>::zeros(dim, dim);
    let mut k = DMatrix::<f64>::zeros(dim, dim);
    for e in 0..n {
        let s0 = e as f64 * h;
        // The linear field R + s is exact in the Hermite basis: b_e = M_e [R+s0, 1, R+s1, 1].
        let lin = [r + s0, 1.0, r + s0 + h, 1.0];
        let dof = |a: usize| (2 * e + a).checked_sub(2).map(|d| d + 2);
        for a in 0..4 {
            let ba: f64 = (0..4).map(|c| rho * h / 420.0 * me[a][c] * lin[c]).sum();
            if let Some(i) = dof(a) {
                m[(1, i)] += ba;
                m[(i, 1)] += ba;
                for c in 0..4 {
                    if let Some(j) = dof(c) {
                        m[(i, j)] += rho * h / 420.0 * me[a][c];
                        k[(i, j)] += ei / h.powi(3) * ke[a][c];
                    }
                }
            }
        }
    }
    let (tw, ts) = (dim - 2, dim - 1);
    m[(tw, tw)] += arm.payload_mass;
    m[(ts, ts)] += arm.payload_inertia;
    m[(1, tw)] += arm.payload_mass * (r + l);
    m[(tw, 1)] += arm.payload_mass * (r + l);
    m[(1, ts)] += arm.payload_inertia;
    m[(ts, 1)] += arm.payload_inertia;
    m[(1, 1)] = arm.hub_inertia
        + rho * ((r + l).powi(3) - r.powi(3)) / 3.0
        + arm.payload_mass * (r + l).powi(2)
        + arm.payload_inertia;
    m[(0, 0)] = arm.motor_inertia;
    let kj = arm.joint_stiffness;
    k[(0, 0)] = kj;
    k[(1, 1)] = kj;
    k[(0, 1)] = -kj;
    k[(1, 0)] = -kj;
    // Boundary: which coordinates are kept; the rigid joint merges θm into θ.
    let (m, k) = match boundary {
        Boundary::FreeMotor => (m, k),
        Boundary::LockedMotor => (
            m.remove_row(0).remove_column(0),
            k.remove_row(0).remove_column(0),
        ),
        Boundary::LockedHub => (
            m.remove_rows(0, 2).remove_columns(0, 2),
            k.remove_rows(0, 2).remove_columns(0, 2),
        ),
        Boundary::RigidJoint => {
            let mut m = m.remove_row(0).remove_column(0);
            m[(0, 0)] += arm.motor_inertia;
            (
                m,
                k.remove_rows(0, 2)
                    .remove_columns(0, 2)
                    .insert_row(0, 0.0)
                    .insert_column(0, 0.0),
            )
        }
    };
    let chol = m.cholesky().unwrap();
    let linv = chol.l().try_inverse().unwrap();
    let a = &linv * k * linv.transpose();
    let a = (&a + a.transpose()) * 0.5;
    let mut w2: Vec<f64> = a.symmetric_eigenvalues().iter().copied().collect();
    w2.sort_by(f64::total_cmp);
    let skip = usize::from(boundary.has_rigid_body_mode());
    w2.iter()
        .skip(skip)
        .map(|v| v.sqrt() / (2.0 * std::f64::consts::PI))
        .collect()
}

/// Accuracy floor of [`fem_frequencies_hz`] (measured: the N = 64/128 meshes stop improving
/// below it for the lowest modes).
const FEM_FLOOR: f64 = 1e-9;

#[test]
fn exact_roots_are_the_limit_of_an_independent_fem() {
    // MODEL.md §4.2: at Ω = 0 the FEM frequencies converge to the §4.1 roots like N⁻⁴.
    let arm = ArmParams::default();
    for boundary in Boundary::ALL {
        let exact = exact_spectrum(&arm, boundary, Centrifugal::Stiffening, 5)
            .unwrap()
            .frequencies_hz;
        let coarse = fem_frequencies_hz(&arm, boundary, 16);
        let fine = fem_frequencies_hz(&arm, boundary, 32);
        for i in 0..5 {
            let e16 = (coarse[i] - exact[i]) / exact[i];
            let e32 = (fine[i] - exact[i]) / exact[i];
            // FEM is an upper bound (Rayleigh–Ritz) and halving h divides the error by ~16.
            // This dense FEM solve (explicit Cholesky inverse) has an accuracy floor of
            // ~1e-9 relative for the lowest modes, so the order is checked above it only.
            assert!(
                e32 > -FEM_FLOOR && e16 > e32,
                "{boundary} mode {i}: {e16:e} {e32:e}"
            );
            assert!(e32 < 1e-5, "{boundary} mode {i}: {e32:e}");
            if e32 > 10.0 * FEM_FLOOR {
                let ratio = e16 / e32;
                assert!(
                    (12.0..20.0).contains(&ratio),
                    "{boundary} mode {i}: ratio {ratio}"
                );
            }
        }
    }
}
