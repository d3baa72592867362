//! Honest standard errors: 20 random arms (joint stiffness, flexural rigidity and payload mass
//! drawn ±30 % around the default) with their own noise seeds, sampled from the same reduced
//! model the fit uses (so the only error is the noise: 2e-4 rad on both angles, 3 s at
//! 200 Hz of pulse response), each fit started within ±5 % of its truth. Each estimate must lie within 3 standard errors of the truth,
//! and about 95 % of the 95 % intervals must contain it (at least 52 of the 60: 3 binomial
//! standard deviations under the expected 57), with the mean of z² near 1.

mod identify_common;

use identify_common::{Gauss, pulses, sample};
use sff_twin::identify::{FitOptions, Output, fit};
use sff_twin::model::{Twin, TwinSettings};

const CASES: u64 = 20;
const NOISE: f64 = 2e-4;
const NAMES: [&str; 3] = ["joint.stiffness", "link.flexural_rigidity", "payload.mass"];

#[test]
fn twenty_random_arms_are_recovered_with_honest_standard_errors() {
    let base = TwinSettings {
        elements: 6,
        ..TwinSettings::default()
    };
    let mut draw = Gauss::new(2026);
    let mut inside = 0;
    let mut worst: f64 = 0.0;
    let mut z2 = 0.0;
    for case in 0..CASES {
        let mut truth = base;
        let mut factor = |spread: f64| 1.0 - spread + 2.0 * spread * draw.uniform();
        truth.arm.joint_stiffness *= factor(0.3);
        truth.arm.flexural_rigidity *= factor(0.3);
        truth.arm.payload_mass *= factor(0.3);
        // Each fit starts within ±5 % of its truth: recovery from far starts is the recovery
        // tests' subject; this one checks the standard errors.
        let mut start = truth;
        start.arm.joint_stiffness *= factor(0.05);
        start.arm.flexural_rigidity *= factor(0.05);
        start.arm.payload_mass *= factor(0.05);
        let want = [
            truth.arm.joint_stiffness,
            truth.arm.flexural_rigidity,
            truth.arm.payload_mass,
        ];
        let record = sample(
            Twin::new(&truth).unwrap(),
            3.0,
            200.0,
            pulses,
            &[(Output::MotorAngle, NOISE), (Output::HubAngle, NOISE)],
            100 + case,
        );
        let f = fit(
            &record,
            &start,
            &FitOptions {
                parameters: NAMES.map(String::from).to_vec(),
                ..FitOptions::default()
            },
        )
        .unwrap();
        assert!(f.converged, "case {case}: {:?}", f.status);
        eprintln!(
            "case {case:2}: {} iterations, horizons {:?}",
            f.iterations, f.horizons
        );
        for (e, truth) in f.parameters.iter().zip(want) {
            let z = (e.value - truth) / e.std_error;
            eprintln!(
                "case {case:2} {:24} truth {truth:.6} fit {:.6} ± {:.2e}  z = {z:+.2}",
                e.name, e.value, e.std_error
            );
            assert!(
                z.abs() <= 3.0,
                "case {case} {}: {z:.2} standard errors off",
                e.name
            );
            let (lo, hi) = e.interval95();
            inside += usize::from(lo <= truth && truth <= hi);
            worst = worst.max(z.abs());
            z2 += z * z;
        }
    }
    let total = NAMES.len() * CASES as usize;
    let mean_z2 = z2 / total as f64;
    eprintln!(
        "{inside} of {total} 95 % intervals contain the truth; largest |z| {worst:.2}, mean z² {mean_z2:.2}"
    );
    assert!(
        inside >= 52,
        "only {inside} of {total} 95 % intervals contain the truth"
    );
    // Honest errors give mean z² ≈ 1 (standard deviation √(2/60) ≈ 0.18): too small a value
    // means inflated standard errors, too large a value understated ones.
    assert!(
        (0.45..=1.7).contains(&mean_z2),
        "mean z² {mean_z2:.2}, want about 1"
    );
}
