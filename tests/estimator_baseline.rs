//! The estimator against an independent implementation of the same filter:
//! `benches/baseline/ekf.py` (filterpy's `ExtendedKalmanFilter`, or the same equations on
//! plain numpy where filterpy is not installed) runs the measurement sequence of
//! `examples/export_estimate.rs` on the numpy model built from our exported tensors, and its
//! state estimates and standard deviations must land on ours after every step (its
//! `STATE_TOL`, 2e-5 of each coordinate's standard deviation; the file says why not tighter).
//!
//! It runs with the Python of the provisioned venv (`<target>/rclpy/venv`, which has numpy:
//! `scripts/provision_rclpy.sh`) and takes about 15 s; with no such venv it is skipped loudly,
//! and fails under `CI=true`, where the venv always exists.

#[path = "../examples/export_estimate.rs"]
#[allow(
    dead_code,
    reason = "the example's `main` is not used here, only its document"
)]
mod export_estimate;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use serde_json::Value;

fn venv_python() -> PathBuf {
    let tmp = Path::new(env!("CARGO_TARGET_TMPDIR"));
    tmp.parent()
        .unwrap_or(tmp)
        .join("rclpy")
        .join("venv")
        .join("bin")
        .join("python")
}

fn under_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true" || v == "1")
}

/// Whether `python` runs and imports numpy.
fn has_numpy(python: &Path) -> bool {
    Command::new(python)
        .args(["-c", "import numpy"])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

#[test]
fn the_python_ekf_lands_on_our_estimates() {
    let python = venv_python();
    if !has_numpy(&python) {
        let why = format!(
            "no Python with numpy at {} (scripts/provision_rclpy.sh makes it)",
            python.display()
        );
        assert!(!under_ci(), "{why} (CI=true)");
        eprintln!(
            "\n########## SKIPPED: estimator baseline ##########\n{why}\n\
             (set CI=true to make this a failure)\n#################################################\n"
        );
        return;
    }
    let doc = export_estimate::document().expect("the export");
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("estimator_baseline");
    std::fs::create_dir_all(&dir).expect("scratch dir");
    let input = dir.join(format!("{}_estimate.json", std::process::id()));
    let output = dir.join(format!("{}_ekf.json", std::process::id()));
    std::fs::write(&input, serde_json::to_vec(&doc).expect("json")).expect("write the export");
    let baseline = Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/baseline");
    let run = Command::new(&python)
        .arg("ekf.py")
        .arg(&input)
        .arg(&output)
        .current_dir(&baseline)
        .env("OPENBLAS_NUM_THREADS", "1")
        .stdin(Stdio::null())
        .output()
        .expect("run ekf.py");
    let stdout = String::from_utf8_lossy(&run.stdout);
    let stderr = String::from_utf8_lossy(&run.stderr);
    let result: Value = serde_json::from_str(
        &std::fs::read_to_string(&output)
            .unwrap_or_else(|e| panic!("ekf.py wrote no result ({e}):\n{stdout}\n{stderr}")),
    )
    .expect("ekf.py's result is JSON");
    eprintln!("{result}");
    let get = |key: &str| {
        result[key]
            .as_f64()
            .unwrap_or_else(|| panic!("{key} in {result}"))
    };
    let tolerance = get("tolerance");
    assert!(
        tolerance <= 2e-5,
        "the agreement required was loosened: {tolerance}"
    );
    assert_eq!(result["steps"].as_u64(), Some(400), "{result}");
    assert!(
        get("state_diff_over_std") < tolerance && get("std_rel_diff") < tolerance,
        "the python filter disagrees with ours: {result}"
    );
    assert!(run.status.success(), "ekf.py failed:\n{stdout}\n{stderr}");
    let _ = std::fs::remove_file(&input);
    let _ = std::fs::remove_file(&output);
}
