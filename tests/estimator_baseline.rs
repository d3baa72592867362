//! The estimator against an independent implementation of the same filter:
//! `benches/baseline/ekf.py` (filterpy's `ExtendedKalmanFilter`, or the same equations on
//! plain numpy where filterpy is not installed) runs the measurement sequence of
//! `examples/export_estimate.rs` on the numpy model built from our exported tensors, and its
//! state estimates and standard deviations must land on ours after every step (its
//! `STATE_TOL`, 2e-5 of each coordinate's standard deviation; the file says why not tighter).
//!
//! It runs with the Python of the provisioned venv (`<target>/rclpy/venv`, which has numpy),
//! provisioned on first use as for the ROS tests ([`common::ensure_rclpy`]), and takes about
//! 15 s. No DDS process is started, so it needs no network namespace.

#[path = "../examples/export_estimate.rs"]
#[allow(
    dead_code,
    reason = "the example's `main` is not used here, only its document"
)]
mod export_estimate;

mod common;

use std::path::Path;
use std::process::{Command, Stdio};

use serde_json::Value;

#[test]
fn the_python_ekf_lands_on_our_estimates() {
    let Some(rclpy) = common::ensure_rclpy() else {
        return;
    };
    let python = rclpy.python;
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
