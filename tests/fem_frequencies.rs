//! Natural frequencies of the Hermite-cubic FEM model (MODEL.md §4.2) against known physics.
//!
//! - the locked-hub uniform cantilever reproduces the textbook clamped-free roots, and the
//!   error falls like `h⁴` (a wrong element matrix or a lost payload term would show up as a
//!   wrong limit or a lower order);
//! - the 40-element default arm is converged to better than 1e-8 in its fundamental;
//! - rotation: the first-mode Southwell coefficient of a uniform cantilever, the exact
//!   softening shift `ω² − Ω²`, and frequencies that never fall with speed under stiffening
//!   (a sign error in `G`, or the softening leaking into the stiffening-only model, fails these);
//! - every eigen-pair solves its pencil to rounding level and the modes are `M`-orthonormal,
//!   for every boundary (a wrong deflation or back-substitution fails these);
//! - at the highest accepted speed nothing turns NaN, and a valid arm stays stable because
//!   `G − Mw` is positive semi-definite.

use faer::Mat;
use sff_twin::model::test_models::{
    CLAMPED_FREE_BETA_L, MESHES, SOUTHWELL_FIRST_MODE, SOUTHWELL_TOLERANCE, beta_l, default_arm,
    point_payload_arm, richardson_h4, soft_link_arm, uniform_cantilever,
};
use sff_twin::model::{
    ArmParams, Boundary, Centrifugal, FemModel, ModalSolution, solve_symmetric_definite,
};

const CENTRIFUGAL: [Centrifugal; 2] = [Centrifugal::Stiffening, Centrifugal::StiffeningSoftening];

fn modes(arm: &ArmParams, n: usize, omega: f64, b: Boundary, c: Centrifugal) -> ModalSolution {
    FemModel::new(arm, n).unwrap().modes(omega, b, c).unwrap()
}

fn fundamental(arm: &ArmParams, n: usize, b: Boundary) -> f64 {
    modes(arm, n, 0.0, b, Centrifugal::Stiffening).omega_sq[0]
}

#[test]
fn locked_hub_uniform_cantilever_gives_the_clamped_free_roots() {
    // βL of cos λ cosh λ = −1 (Blevins 1979, Table 8-1) to 1e-6 absolute; with 120 elements
    // the 4th mode's discretisation error is ≈ 3e-7.
    const BETA_L_TOL: f64 = 1e-6;
    let arm = uniform_cantilever();
    let sol = modes(&arm, 120, 0.0, Boundary::LockedHub, Centrifugal::Stiffening);
    assert!(sol.stable && sol.rigid_body.is_none());
    for (k, want) in CLAMPED_FREE_BETA_L.iter().enumerate() {
        let got = beta_l(&arm, sol.omega_sq[k]);
        assert!(
            (got - want).abs() < BETA_L_TOL,
            "mode {}: βL = {got}, want {want}",
            k + 1
        );
    }
}

/// Observed order `log2(e_n / e_2n)` of the errors `e` at `n, 2n, 4n` elements.
fn orders(errors: &[f64]) -> Vec<f64> {
    errors.windows(2).map(|w| (w[0] / w[1]).log2()).collect()
}

#[test]
fn fem_error_falls_like_h4() {
    // Hermite cubics converge like h^{2(p+1−m)} = h⁴ in the eigenvalues (p = 3, m = 2; Strang
    // & Fix, An Analysis of the Finite Element Method, 1973, §6.3). Against the exact roots the
    // uniform cantilever's observed orders over 10/20/40 elements are 3.99–4.00 for modes 1–4;
    // the band [3.9, 4.1] leaves room only for the O(h²) pre-asymptotic correction.
    const ORDER_BAND: (f64, f64) = (3.9, 4.1);
    let arm = uniform_cantilever();
    let meshes = [MESHES[0], MESHES[1], MESHES[2]];
    let sols: Vec<_> = meshes
        .iter()
        .map(|&n| modes(&arm, n, 0.0, Boundary::LockedHub, Centrifugal::Stiffening))
        .collect();
    for (k, lambda) in CLAMPED_FREE_BETA_L.iter().enumerate() {
        let exact = lambda.powi(4) * arm.flexural_rigidity / arm.mass_per_length;
        let errors: Vec<f64> = sols.iter().map(|s| s.omega_sq[k] / exact - 1.0).collect();
        assert!(
            errors.iter().all(|&e| e > 0.0),
            "Rayleigh–Ritz bounds from above"
        );
        for p in orders(&errors) {
            assert!(
                (ORDER_BAND.0..=ORDER_BAND.1).contains(&p),
                "mode {}: order {p}, errors {errors:?}",
                k + 1
            );
        }
    }
    // The default arm (payload, hub, motor) converges at the same rate. Its 40-element error
    // (≈ 1.6e-9) sits on the rounding floor of the reference, so this uses 5/10/20 elements
    // against the Richardson extrapolation of 40 and 80; observed orders 3.95–4.05.
    let arm = default_arm();
    for b in [Boundary::FreeMotor, Boundary::RigidJoint] {
        let reference = richardson_h4(40, fundamental(&arm, 40, b), 80, fundamental(&arm, 80, b));
        let errors: Vec<f64> = [5, 10, 20]
            .iter()
            .map(|&n| fundamental(&arm, n, b) / reference - 1.0)
            .collect();
        for p in orders(&errors) {
            assert!(
                (ORDER_BAND.0..=ORDER_BAND.1).contains(&p),
                "{b}: order {p}, errors {errors:?}"
            );
        }
    }
}

#[test]
fn forty_elements_converge_the_default_arm_fundamental() {
    // Reference: Richardson extrapolation (h⁴) of 60 and 120 elements, whose own rounding
    // floor is ≈ 2e-9 in frequency; measured 40-element errors 0.4e-9 – 3.3e-9.
    const FUNDAMENTAL_TOL: f64 = 1e-8;
    let arm = default_arm();
    for b in Boundary::ALL {
        let reference = richardson_h4(60, fundamental(&arm, 60, b), 120, fundamental(&arm, 120, b));
        let rel = (fundamental(&arm, 40, b) / reference).sqrt() - 1.0;
        assert!(rel.abs() < FUNDAMENTAL_TOL, "{b}: relative error {rel}");
    }
}

#[test]
fn uniform_cantilever_southwell_coefficient() {
    // (ω² − ω0²)/Ω² → 1.1935 ± 0.001 (Wright et al. 1982: 1.1933) as Ω → 0, stiffening only.
    // Ω = 0.25 rad/s is 1.6 % of ω0 = 15.4 rad/s: the O(Ω²) change of the coefficient is
    // below 1e-5 there (measured 1.193332 at 0.1 and 0.25 rad/s).
    let arm = uniform_cantilever();
    let model = FemModel::new(&arm, 40).unwrap();
    let w0 = model
        .modes(0.0, Boundary::LockedHub, Centrifugal::Stiffening)
        .unwrap()
        .omega_sq[0];
    let omega = 0.25;
    let w = model
        .modes(omega, Boundary::LockedHub, Centrifugal::Stiffening)
        .unwrap()
        .omega_sq[0];
    let southwell = (w - w0) / (omega * omega);
    assert!(
        (southwell - SOUTHWELL_FIRST_MODE).abs() < SOUTHWELL_TOLERANCE,
        "Southwell coefficient {southwell}"
    );
}

#[test]
fn softening_shifts_every_locked_hub_eigenvalue_by_omega_squared() {
    // With Jp = 0, Mw = Mb, so K_soft = K_stiff − Ω² M and ω²_soft = ω²_stiff − Ω² exactly
    // (MODEL.md §4.2); the payload mass is kept.
    const SHIFT_TOL: f64 = 1e-9;
    let arm = point_payload_arm();
    let model = FemModel::new(&arm, 20).unwrap();
    for omega in [5.0, 20.0, 50.0, 200.0] {
        let stiff = model
            .modes(omega, Boundary::LockedHub, Centrifugal::Stiffening)
            .unwrap();
        let soft = model
            .modes(omega, Boundary::LockedHub, Centrifugal::StiffeningSoftening)
            .unwrap();
        for k in 0..10 {
            let want = stiff.omega_sq[k] - omega * omega;
            let rel = (soft.omega_sq[k] - want) / stiff.omega_sq[k];
            assert!(rel.abs() < SHIFT_TOL, "Ω = {omega}, mode {k}: {rel}");
        }
    }
}

#[test]
fn stiffening_never_lowers_a_frequency() {
    // K(Ω) = Kb + Ω² G with G ⪰ 0 and M fixed, so by Courant–Fischer every eigenvalue is
    // non-decreasing in Ω. Consecutive speeds 1 rad/s apart raise the fundamental by ≥ 1e-3
    // relative; the slack 1e-12 relative covers only the eigenvalues' rounding.
    const ROUNDING_SLACK: f64 = 1e-12;
    let arm = default_arm();
    let model = FemModel::new(&arm, 20).unwrap();
    for b in Boundary::ALL {
        let mut previous: Option<Vec<f64>> = None;
        for step in 0..=50 {
            let omega = f64::from(step);
            let sol = model.modes(omega, b, Centrifugal::Stiffening).unwrap();
            assert!(sol.stable);
            if let Some(prev) = &previous {
                for (k, (new, old)) in sol.omega_sq.iter().zip(prev).enumerate() {
                    assert!(
                        *new >= old * (1.0 - ROUNDING_SLACK),
                        "{b}, mode {k}: ω² fell from {old} to {new} at Ω = {omega}"
                    );
                }
            }
            previous = Some(sol.omega_sq);
        }
    }
}

/// Column `c` of `sol.vectors` in the coordinates of `boundary`'s own system.
fn reduced_columns(model: &FemModel, sol: &ModalSolution) -> (Mat<f64>, Mat<f64>, Mat<f64>) {
    let sys = model
        .system(sol.hub_speed_rad_s, sol.boundary, sol.centrifugal)
        .unwrap();
    let n = sys.mass.nrows();
    let mut x = Mat::<f64>::zeros(n, sol.len());
    for c in 0..sol.len() {
        let q: Vec<f64> = sol.vectors.col(c).iter().copied().collect();
        for (i, v) in sys.from_full(&q).into_iter().enumerate() {
            x[(i, c)] = v;
        }
    }
    (x, sys.mass, sys.stiffness)
}

fn column_norm(m: &Mat<f64>, c: usize) -> f64 {
    m.col(c).iter().map(|v| v * v).sum::<f64>().sqrt()
}

#[test]
fn eigen_pairs_solve_the_pencil_and_are_mass_orthonormal() {
    // (1) ‖Kx − ω²Mx‖ / ‖Kx‖ < 1e-10 for every mode at 10 elements (measured ≤ 5e-11).
    //     This ratio cannot stay there for fine meshes: forming Kx alone rounds at
    //     ε‖K‖‖x‖ ≈ ε (ω²_max/ω²) ‖Kx‖ ∝ N⁴ for the fundamental (measured 3e-9 at N = 40);
    // (2) so for 40 elements the backward error ‖Kx − ω²Mx‖ / ((‖K‖ + |ω²|‖M‖)‖x‖) is checked
    //     at 1e-14 (a few ε), every mode;
    // (3) xᵢᵀ M xⱼ = δᵢⱼ to 1e-10 (measured ≤ 1e-13), also with the free-motor M on the
    //     full-layout vectors, and the rigid-body mode is M-orthogonal to all of them.
    const RELATIVE_RESIDUAL_TOL: f64 = 1e-10;
    const BACKWARD_ERROR_TOL: f64 = 1e-14;
    const ORTHONORMALITY_TOL: f64 = 1e-10;
    let arm = default_arm();
    for (n, relative_check) in [(10, true), (40, false)] {
        let model = FemModel::new(&arm, n).unwrap();
        for b in Boundary::ALL {
            for c in CENTRIFUGAL {
                for omega in [0.0, 30.0] {
                    let sol = model.modes(omega, b, c).unwrap();
                    assert_eq!(sol.len(), model.flexible_mode_count(b));
                    assert_eq!(sol.rigid_body.is_some(), b.has_rigid_body_mode());
                    let (x, m, k) = reduced_columns(&model, &sol);
                    let (kx, mx) = (&k * &x, &m * &x);
                    let scale = k.norm_l2() + m.norm_l2() * sol.omega_sq.last().unwrap().abs();
                    for col in 0..sol.len() {
                        let r = kx.col(col) - mx.col(col) * sol.omega_sq[col];
                        let res = r.norm_l2();
                        if relative_check {
                            let rel = res / column_norm(&kx, col);
                            assert!(
                                rel < RELATIVE_RESIDUAL_TOL,
                                "{n} {b} {c:?} Ω={omega} mode {col}: {rel}"
                            );
                        }
                        let backward = res / (scale * column_norm(&x, col));
                        assert!(
                            backward < BACKWARD_ERROR_TOL,
                            "{n} {b} mode {col}: {backward}"
                        );
                    }
                    let full = model.system(omega, Boundary::FreeMotor, c).unwrap();
                    let gram_own = x.transpose() * &mx;
                    let mv = &full.mass * &sol.vectors;
                    let gram_full = sol.vectors.transpose() * &mv;
                    for i in 0..sol.len() {
                        for j in 0..sol.len() {
                            let want = f64::from(u8::from(i == j));
                            for g in [&gram_own, &gram_full] {
                                assert!(
                                    (g[(i, j)] - want).abs() < ORTHONORMALITY_TOL,
                                    "{n} {b} ({i},{j}): {}",
                                    g[(i, j)]
                                );
                            }
                        }
                    }
                    if let Some(r) = &sol.rigid_body {
                        let r = Mat::from_fn(r.len(), 1, |i, _| r[i]);
                        let rmr = r.transpose() * &full.mass * &r;
                        assert!((rmr[(0, 0)] - 1.0).abs() < ORTHONORMALITY_TOL);
                        let rmx = r.transpose() * &mv;
                        assert!(rmx.col_iter().all(|v| v[0].abs() < ORTHONORMALITY_TOL));
                        // K r = 0 on the full free-motor system (the rigid joint's r is the
                        // same vector), up to the rounding of k r₀ − k r₁ (fused or not).
                        let kr = &full.stiffness * &r;
                        let bound = 1e-15 * arm.joint_stiffness * r[(0, 0)];
                        assert!(kr.col(0).iter().all(|v| v.abs() <= bound));
                    }
                }
            }
        }
    }
}

#[test]
fn free_boundaries_report_the_rigid_body_mode_apart() {
    // MODEL.md §4.2: the free motor and the rigid joint have exactly one ω = 0 mode, which is
    // not among the flexible frequencies; the lowest flexible one is far from 0.
    let arm = default_arm();
    let model = FemModel::new(&arm, 20).unwrap();
    let norm = (model.hub_side_inertia() + arm.motor_inertia).sqrt();
    for b in [Boundary::FreeMotor, Boundary::RigidJoint] {
        let sol = model
            .modes(10.0, b, Centrifugal::StiffeningSoftening)
            .unwrap();
        let r = sol.rigid_body.as_ref().unwrap();
        assert!((r[0] - 1.0 / norm).abs() < 1e-15 && (r[1] - 1.0 / norm).abs() < 1e-15);
        assert!(r[2..].iter().all(|v| *v == 0.0));
        // Free motor: 4.18 Hz at Ω = 0 (the first elastic mode), nowhere near 0.
        assert!(
            sol.frequencies_hz()[0] > 1.0,
            "{b}: {:?}",
            sol.frequencies_hz()
        );
    }
}

#[test]
fn high_speed_soft_link_stays_finite_and_stable() {
    // G − Mw ⪰ 0 for R ≥ 0: ∫P̂ w'² = ∫ρ(R+σ)∫₀^σ w'² dσ + mp(R+L)∫w'² and, by
    // Cauchy–Schwarz, ∫₀^σ w'² ≥ w(σ)²/σ, so ∫P̂ w'² ≥ ∫ρ w² + mp w(L)². Hence
    // K(Ω) = Kb + Ω²(G − Mw) stays positive definite at every speed even with softening: a
    // soft link at the largest accepted speed must come out stable, finite, and with the
    // locked-motor fundamental tending to the rigid-link value k/J0.
    let arm = soft_link_arm();
    let model = FemModel::new(&arm, 20).unwrap();
    let mut g_minus_mw = model.stiffness_geometric().to_owned();
    g_minus_mw -= model.mass_softening();
    let pencil = solve_symmetric_definite(model.mass_beam(), g_minus_mw.as_ref(), None).unwrap();
    assert!(pencil.omega_sq[0] > 0.0, "G − Mw: {}", pencil.omega_sq[0]);
    for b in Boundary::ALL {
        for omega in [1.0e3, -1.0e4, 1.0e4] {
            let sol = model
                .modes(omega, b, Centrifugal::StiffeningSoftening)
                .unwrap();
            assert!(sol.stable, "{b} at {omega}");
            assert!(sol.omega_sq.iter().all(|w| w.is_finite() && *w > 0.0));
            assert!(
                sol.vectors
                    .col_iter()
                    .all(|c| c.iter().all(|v| v.is_finite()))
            );
            let spectrum = model
                .spectrum(omega, b, Centrifugal::StiffeningSoftening, 5)
                .unwrap();
            assert_eq!(spectrum.frequencies_hz.len(), 5);
        }
    }
    let sol = model
        .modes(
            1.0e4,
            Boundary::LockedMotor,
            Centrifugal::StiffeningSoftening,
        )
        .unwrap();
    let rigid = arm.joint_stiffness / model.hub_side_inertia();
    assert!(
        (sol.omega_sq[0] / rigid - 1.0).abs() < 1e-3,
        "{}",
        sol.omega_sq[0]
    );
}

#[test]
fn the_same_question_gives_the_same_answer_bit_for_bit() {
    let arm = default_arm();
    let a = FemModel::new(&arm, 30).unwrap();
    let b = FemModel::new(&arm, 30).unwrap();
    for bd in Boundary::ALL {
        let x = a
            .spectrum(12.5, bd, Centrifugal::StiffeningSoftening, 6)
            .unwrap();
        let y = b
            .spectrum(12.5, bd, Centrifugal::StiffeningSoftening, 6)
            .unwrap();
        assert_eq!(x, y);
    }
}

/// Relative frequency agreement required between `spectrum` (banded Sturm-count path) and
/// `modes` (dense path) at `n` elements: the dense form `L⁻¹KL⁻ᵀ` rounds at
/// `≈ ε ω²_max/ω²`, growing like `N⁴` (measured worst cases over the cases below: 2e-13 at
/// 10, 3e-12 at 20, 4e-11 at 40, 6e-10 at 80, 5e-9 at 160 elements), while the banded path
/// stays on the `h⁴` discretisation law (next test), so the dense path sets the tolerance.
fn dense_agreement_tolerance(n: usize) -> f64 {
    1e-12 * (n as f64 / 10.0).powi(4).max(1.0)
}

#[test]
fn fast_spectrum_agrees_with_the_dense_modes() {
    let arm = default_arm();
    let cases: &[(usize, &[f64])] = &[
        (4, &[0.0, 30.0]),
        (10, &[0.0, 7.5, 40.0, 300.0]),
        (20, &[0.0, 20.0, 150.0]),
        (40, &[0.0, 20.0, 150.0]),
        (80, &[20.0]),
        (160, &[20.0]),
    ];
    for &(n, speeds) in cases {
        let model = FemModel::new(&arm, n).unwrap();
        let tol = dense_agreement_tolerance(n);
        for b in Boundary::ALL {
            for c in CENTRIFUGAL {
                for &omega in speeds {
                    let m = 8.min(model.flexible_mode_count(b));
                    let fast = model.spectrum(omega, b, c, m).unwrap();
                    let dense = model.modes(omega, b, c).unwrap();
                    assert!(fast.stable && dense.stable);
                    assert_eq!(fast.frequencies_hz.len(), m, "{n} {b} {c:?} Ω={omega}");
                    for (k, (f, d)) in fast
                        .frequencies_hz
                        .iter()
                        .zip(dense.frequencies_hz())
                        .enumerate()
                    {
                        let rel = (f / d - 1.0).abs();
                        assert!(
                            rel < tol,
                            "{n} {b} {c:?} Ω={omega} mode {k}: {f} vs {d} ({rel:e})"
                        );
                    }
                }
            }
        }
    }
    // 400 elements (the largest mesh): two cases, the dense solve being slow there.
    let model = FemModel::new(&arm, 400).unwrap();
    for (b, c) in [
        (Boundary::FreeMotor, Centrifugal::StiffeningSoftening),
        (Boundary::LockedHub, Centrifugal::Stiffening),
    ] {
        let fast = model.spectrum(20.0, b, c, 6).unwrap();
        let dense = model.modes(20.0, b, c).unwrap();
        for (k, (f, d)) in fast
            .frequencies_hz
            .iter()
            .zip(dense.frequencies_hz())
            .enumerate()
        {
            let rel = (f / d - 1.0).abs();
            assert!(
                rel < dense_agreement_tolerance(400),
                "400 {b} mode {k}: {rel:e}"
            );
        }
    }
}

#[test]
fn fast_spectrum_follows_h4_to_the_finest_mesh() {
    // The uniform cantilever against its exact roots (Blevins 1979): with the strain energy
    // summed element by element, rounding stays far below the h⁴ discretisation error up to
    // 400 elements (measured fundamental errors 6.7e-9, 4.2e-10, 2.6e-11, 6.9e-13 at
    // 40/80/160/400; orders 4.00, 4.00, 3.97). The dense path's rounding floor (≈ 6e-9 at
    // 160 elements) would break both the order and the Rayleigh–Ritz upper bound here.
    const ORDER_BAND: (f64, f64) = (3.9, 4.1);
    let arm = uniform_cantilever();
    let meshes = [40, 80, 160, 400];
    let errors: Vec<[f64; 2]> = meshes
        .iter()
        .map(|&n| {
            let s = FemModel::new(&arm, n)
                .unwrap()
                .spectrum(0.0, Boundary::LockedHub, Centrifugal::Stiffening, 2)
                .unwrap();
            [0, 1].map(|k| {
                let w2 = (s.frequencies_hz[k] * std::f64::consts::TAU).powi(2);
                let exact =
                    CLAMPED_FREE_BETA_L[k].powi(4) * arm.flexural_rigidity / arm.mass_per_length;
                w2 / exact - 1.0
            })
        })
        .collect();
    for k in 0..2 {
        assert!(errors.iter().all(|e| e[k] > 0.0), "mode {k}: {errors:?}");
        for i in 0..meshes.len() - 1 {
            let ratio = meshes[i + 1] as f64 / meshes[i] as f64;
            let order = (errors[i][k] / errors[i + 1][k]).ln() / ratio.ln();
            assert!(
                (ORDER_BAND.0..=ORDER_BAND.1).contains(&order),
                "mode {k}, {} → {}: order {order}, errors {errors:?}",
                meshes[i],
                meshes[i + 1]
            );
        }
    }
}

#[test]
fn close_eigenvalues_are_all_found() {
    // Free motor with a tiny motor inertia Jm: the motor-on-spring mode (≈ √(k/Jm)) hardly
    // moves the hub (Jm ≪ J0), so where it crosses a beam mode as the joint stiffness k
    // varies the avoided crossing is narrow. The closest pair of the lowest six modes is
    // located with the dense path by successively refined grids in log k; there the fast
    // path must return every mode (same count) with the same values.
    let base = ArmParams {
        motor_inertia: 1e-9,
        ..default_arm()
    };
    let n = 10;
    let gap_at = |log_k: f64| {
        let arm = ArmParams {
            joint_stiffness: 10f64.powf(log_k),
            ..base
        };
        let dense = modes(&arm, n, 0.0, Boundary::FreeMotor, Centrifugal::Stiffening);
        dense.omega_sq[..6]
            .windows(2)
            .map(|w| w[1] / w[0] - 1.0)
            .fold(f64::INFINITY, f64::min)
    };
    let (mut centre, mut half_width) = (0.0, 4.0);
    for _ in 0..4 {
        let grid = (0..=40).map(|i| centre - half_width + half_width * f64::from(i) / 20.0);
        centre = grid
            .map(|lk| (gap_at(lk), lk))
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .unwrap()
            .1;
        half_width /= 20.0;
    }
    let gap = gap_at(centre);
    assert!(gap < 1e-3, "closest relative gap {gap}");
    let arm = ArmParams {
        joint_stiffness: 10f64.powf(centre),
        ..base
    };
    let model = FemModel::new(&arm, n).unwrap();
    let dense = model
        .modes(0.0, Boundary::FreeMotor, Centrifugal::Stiffening)
        .unwrap();
    for m in [1, 2, 3, 6, model.flexible_mode_count(Boundary::FreeMotor)] {
        let fast = model
            .spectrum(0.0, Boundary::FreeMotor, Centrifugal::Stiffening, m)
            .unwrap();
        assert_eq!(fast.frequencies_hz.len(), m);
        for (k, (f, d)) in fast
            .frequencies_hz
            .iter()
            .zip(dense.frequencies_hz())
            .enumerate()
        {
            let rel = (f / d - 1.0).abs();
            assert!(
                rel < dense_agreement_tolerance(n),
                "gap {gap:e}, m = {m}, mode {k}: {f} vs {d}"
            );
        }
    }
}
