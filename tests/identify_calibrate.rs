//! `examples/calibrate.py` against the real node: the "arm" is a twin with other parameter
//! values (`/arm`), an uncalibrated twin with the defaults runs beside it (`/twin`). The
//! example records a bag of a pulse excitation played into the arm, identifies joint
//! stiffness, flexural rigidity and payload mass with `sff_twin identify`, starts a twin with
//! the fitted file and drives all three with a sweep not used in the fit. The fitted values
//! must be the arm's (1e-3 relative: the arm is the same model, recorded without noise), and
//! the fitted twin must follow the arm on the sweep far closer than the uncalibrated one.

mod common;
mod node_support;

use std::path::Path;

use common::{Bench, ensure_rclpy, secs};
use node_support::{TWIN, start_twin};

const ARM: [(&str, f64); 3] = [
    ("joint.stiffness", 57.5),
    ("link.flexural_rigidity", 5.46),
    ("payload.mass", 0.6),
];

#[test]
fn calibrate_example_fits_the_arm_and_the_fitted_twin_follows_it() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let python = rclpy.python.clone();
    let bench = Bench::new(rclpy);
    let overrides: Vec<String> = ARM.iter().map(|(n, v)| format!("{n}:={v}")).collect();
    let mut arm_args = vec!["--namespace", "/arm", "-p", "command.timeout_s:=0.0"];
    for o in &overrides {
        arm_args.extend(["-p", o.as_str()]);
    }
    let _arm = start_twin(&bench, &arm_args);
    let _twin = start_twin(
        &bench,
        &["--namespace", "/twin", "-p", "command.timeout_s:=0.0"],
    );
    let dir =
        Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("calibrate_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/calibrate.py");
    let (script, dir) = (
        script.to_string_lossy().into_owned(),
        dir.to_string_lossy().into_owned(),
    );
    let mut p = bench.spawn(
        "calibrate.py",
        &python,
        &[
            "-u",
            &script,
            "--json",
            "--namespace",
            "/arm",
            "--twin-namespace",
            "/twin",
            "--sff-twin",
            TWIN,
            "--workdir",
            &dir,
        ],
        &[],
    );
    let v = p.next_json(secs(240.0));
    p.expect_success(secs(30.0));
    eprintln!("{v}");
    assert_eq!(v["converged"], true, "{v}");
    for (name, want) in ARM {
        let got = v["parameters"][name].as_f64().unwrap();
        assert!(
            (got / want - 1.0).abs() < 1e-3,
            "{name}: fitted {got}, arm {want}"
        );
    }
    let num = |k: &str| v[k].as_f64().unwrap_or_else(|| panic!("{k} in {v}"));
    let (before, after) = (
        num("rms_hub_angle_before_rad"),
        num("rms_hub_angle_after_rad"),
    );
    let (tip_before, tip_after) = (
        num("rms_tip_deflection_before_m"),
        num("rms_tip_deflection_after_m"),
    );
    assert!(
        before > 1e-3,
        "the uncalibrated twin should differ from the arm: {before}"
    );
    assert!(
        after < 0.01 * before,
        "hub angle: {after} after, {before} before"
    );
    assert!(
        tip_after < 0.01 * tip_before,
        "tip: {tip_after} after, {tip_before} before"
    );
    assert!(Path::new(v["bag"].as_str().unwrap()).exists());
    assert!(v["validation_samples"].as_u64().unwrap() >= 400);
}
