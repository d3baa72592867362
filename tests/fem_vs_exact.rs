//! At rest the two independent frequency solvers must meet: the exact characteristic
//! equation (MODEL.md §4.1) and the Hermite FEM (§4.2). They share no code beyond the
//! parameters, so an error in a boundary row of the determinant, a coupling term of the FEM
//! (b, J0, the payload DOFs) or a dropped coordinate of a boundary variant breaks agreement.

use sff_twin::model::{ArmParams, Boundary, Centrifugal, FemModel, exact_spectrum};

/// Relative agreement required for modes 1–3 of the 40-element model (Hermite cubics converge
/// like h⁴; the fundamental of the default arm is good to ~1e-9).
const LOW_MODES_TOLERANCE: f64 = 1e-6;
/// Relative agreement required for modes 4–5.
const HIGH_MODES_TOLERANCE: f64 = 1e-5;

#[test]
fn fem_40_matches_exact_for_all_boundaries_of_the_default_arm() {
    let arm = ArmParams::default();
    let fem = FemModel::new(&arm, 40).unwrap();
    for boundary in Boundary::ALL {
        let exact = exact_spectrum(&arm, boundary, Centrifugal::Stiffening, 5).unwrap();
        let approx = fem
            .spectrum(0.0, boundary, Centrifugal::Stiffening, 5)
            .unwrap();
        assert_eq!(exact.frequencies_hz.len(), 5);
        assert_eq!(approx.frequencies_hz.len(), 5);
        for (i, (e, f)) in exact
            .frequencies_hz
            .iter()
            .zip(&approx.frequencies_hz)
            .enumerate()
        {
            let rel = (f - e).abs() / e;
            let tol = if i < 3 {
                LOW_MODES_TOLERANCE
            } else {
                HIGH_MODES_TOLERANCE
            };
            assert!(
                rel < tol,
                "{boundary}: mode {} exact {e} Hz, fem {f} Hz, rel {rel:e}",
                i + 1
            );
            assert!(
                *f >= e * (1.0 - 1e-12),
                "{boundary}: the FEM (Rayleigh–Ritz) bounds from above"
            );
        }
    }
}

#[test]
fn fem_error_against_exact_falls_like_h4() {
    let arm = ArmParams::default();
    let exact = exact_spectrum(&arm, Boundary::FreeMotor, Centrifugal::Stiffening, 2).unwrap();
    // The second flexible mode: its error stays far above round-off at these meshes.
    let error = |n: usize| {
        let f = FemModel::new(&arm, n)
            .unwrap()
            .spectrum(0.0, Boundary::FreeMotor, Centrifugal::Stiffening, 2)
            .unwrap();
        (f.frequencies_hz[1] - exact.frequencies_hz[1]) / exact.frequencies_hz[1]
    };
    let (e4, e8, e16) = (error(4), error(8), error(16));
    for (coarse, fine) in [(e4, e8), (e8, e16)] {
        let order = (coarse / fine).log2();
        assert!(
            (3.7..4.3).contains(&order),
            "observed order {order} (errors {coarse:e}, {fine:e})"
        );
    }
    let fundamental = FemModel::new(&arm, 40)
        .unwrap()
        .spectrum(0.0, Boundary::FreeMotor, Centrifugal::Stiffening, 1)
        .unwrap();
    let rel =
        (fundamental.frequencies_hz[0] - exact.frequencies_hz[0]).abs() / exact.frequencies_hz[0];
    assert!(rel < 1e-8, "40-element fundamental error {rel:e}");
}
