//! Parameter recovery from independent data (MODEL.md §7): records of the full-FEM
//! exact-kinematics integration (`ReducedModel::with_full_fem_basis`, every FEM beam DOF a
//! coordinate — not the 4-mode model being fitted) at perturbed parameter values, 5 s of pulse
//! response at 200 Hz with encoder-like noise (2e-4 rad) on both angles. The fit starts from
//! the default arm and must land within 1 % of the truth and within 3 standard errors.

mod identify_common;

use identify_common::{pulses, sample};
use sff_twin::identify::{Fit, FitOptions, Output, Record, fit};
use sff_twin::model::{ArmParams, Damping, ReducedModel, ServoGains, Twin, TwinSettings};

/// FEM elements of both the reference and the fitted model (the modal truncation, not the
/// discretisation, is what differs).
const ELEMENTS: usize = 6;
const ANGLE_NOISE: f64 = 2e-4;
const TIP_NOISE: f64 = 1e-4;

fn truth() -> ArmParams {
    ArmParams {
        joint_stiffness: 50.0 * 1.15,
        flexural_rigidity: 6.21 * 0.88,
        payload_mass: 0.5 * 1.2,
        ..ArmParams::default()
    }
}

fn full_fem_record(damping: Damping, outputs: &[(Output, f64)], seed: u64) -> Record {
    let model = ReducedModel::with_full_fem_basis(&truth(), ELEMENTS).unwrap();
    let twin = Twin::from_model(model, damping, ServoGains::default(), 1000.0).unwrap();
    sample(twin, 5.0, 200.0, pulses, outputs, seed)
}

fn start() -> TwinSettings {
    TwinSettings {
        elements: ELEMENTS,
        ..TwinSettings::default()
    }
}

fn report(f: &Fit) {
    for p in &f.parameters {
        eprintln!(
            "{:24} {:.6} ± {:.2e} (start {:.6}) {:?}",
            p.name, p.value, p.std_error, p.initial, p.flags
        );
    }
    eprintln!(
        "iterations {}, converged {}, horizons {:?}, rms {:?}, chi2 {:.3}",
        f.iterations, f.converged, f.horizons, f.residual_rms, f.reduced_chi_square
    );
}

fn check(f: &Fit, name: &str, truth: f64, rel: f64) {
    let p = f.parameters.iter().find(|p| p.name == name).unwrap();
    let err = p.value - truth;
    assert!(
        err.abs() <= rel * truth,
        "{name}: {} vs truth {truth}: {:.3} % off",
        p.value,
        100.0 * err / truth
    );
    assert!(
        err.abs() <= 3.0 * p.std_error,
        "{name}: {} vs truth {truth}: {:.2} standard errors ({:.3e}) off",
        p.value,
        err / p.std_error,
        p.std_error
    );
}

fn three() -> Vec<String> {
    ["joint.stiffness", "link.flexural_rigidity", "payload.mass"]
        .map(String::from)
        .to_vec()
}

/// Fits k, EI and the payload mass to `rec` from the start values, and checks that the fit
/// converged with each within 1 % of the truth (and 3 standard errors).
fn fit_three_within_1_percent(rec: &Record) -> Fit {
    let f = fit(
        rec,
        &start(),
        &FitOptions {
            parameters: three(),
            ..FitOptions::default()
        },
    )
    .unwrap();
    report(&f);
    assert!(f.converged, "{:?}", f.status);
    let t = truth();
    check(&f, "joint.stiffness", t.joint_stiffness, 0.01);
    check(&f, "link.flexural_rigidity", t.flexural_rigidity, 0.01);
    check(&f, "payload.mass", t.payload_mass, 0.01);
    f
}

#[test]
fn recovers_k_ei_and_payload_from_angles_alone() {
    let rec = full_fem_record(
        Damping::default(),
        &[
            (Output::MotorAngle, ANGLE_NOISE),
            (Output::HubAngle, ANGLE_NOISE),
        ],
        1,
    );
    let f = fit_three_within_1_percent(&rec);
    // The residuals are the noise: the estimated σ of each angle is near 2e-4 rad.
    for (o, rms) in &f.residual_rms {
        assert!(
            (rms / ANGLE_NOISE - 1.0).abs() < 0.15,
            "{o:?}: residual RMS {rms}"
        );
    }
}

#[test]
fn recovers_k_ei_and_payload_from_angles_and_tip_deflection() {
    let rec = full_fem_record(
        Damping::default(),
        &[
            (Output::MotorAngle, ANGLE_NOISE),
            (Output::HubAngle, ANGLE_NOISE),
            (Output::TipDeflection, TIP_NOISE),
        ],
        2,
    );
    fit_three_within_1_percent(&rec);
}

#[test]
fn recovers_the_link_damping_ratio_on_damped_data() {
    let zeta = 0.02;
    let rec = full_fem_record(
        Damping {
            link_damping_ratio: zeta,
            ..Damping::default()
        },
        &[
            (Output::MotorAngle, ANGLE_NOISE),
            (Output::HubAngle, ANGLE_NOISE),
            (Output::TipDeflection, TIP_NOISE),
        ],
        3,
    );
    let mut names = three();
    names.push("link.damping_ratio".into());
    let f = fit(
        &rec,
        &start(),
        &FitOptions {
            parameters: names,
            ..FitOptions::default()
        },
    )
    .unwrap();
    report(&f);
    assert!(f.converged, "{:?}", f.status);
    let t = truth();
    check(&f, "link.damping_ratio", zeta, 0.10);
    check(&f, "joint.stiffness", t.joint_stiffness, 0.01);
    check(&f, "link.flexural_rigidity", t.flexural_rigidity, 0.01);
    check(&f, "payload.mass", t.payload_mass, 0.01);
}
