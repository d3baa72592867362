//! The rclpy examples of `examples/`, each run against the real node in the test's namespace,
//! with assertions on what they print (`--json`) and write.
//!
//! - `query_frequencies.py` answers exactly what `sff_twin frequencies --json` prints (1e-9);
//! - `step_response.py` writes a non-blank PNG, and its steady figures (hub acceleration,
//!   mean tip deflection, mean spring torque over the second half of a 2 s, 0.2 N·m step,
//!   recorded while the node runs in real time) are, to 1e-9, the figures computed from
//!   `sff_twin simulate` of that profile for one of the five ways the 200 Hz publish
//!   instants can fall on the step;
//! - `input_shaper.py`: the ZV and ZVD shapers built from the service's first mode leave a
//!   residual tip vibration far below the unshaped move's, with the same net rotation;
//! - `pd_control.py`: the hub settles at the set point within bounds set from the measured
//!   default-gain response, and the tip-rate feedback settles it faster than the PD alone.

mod common;
mod node_support;

use std::path::{Path, PathBuf};

use common::{Bench, Proc, ensure_rclpy, run_cli, secs};
use node_support::*;
use serde_json::Value;

fn example_path(script: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples")
        .join(script)
        .to_string_lossy()
        .into_owned()
}

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("examples");
    std::fs::create_dir_all(&dir).expect("scratch dir");
    dir.join(format!("{}_{name}", std::process::id()))
}

/// Runs `examples/<script> --json <args>` in the bench and returns its JSON line.
fn run_example(bench: &Bench, python: &Path, script: &str, args: &[&str], max_s: f64) -> Value {
    let path = example_path(script);
    let mut all = vec!["-u", path.as_str(), "--json"];
    all.extend_from_slice(args);
    let mut p: Proc = bench.spawn(script, python, &all, &[]);
    let v = p.next_json(secs(max_s));
    p.expect_success(secs(20.0));
    v
}

fn close(what: &str, got: f64, want: f64, rel: f64) {
    assert!(
        (got - want).abs() <= rel * want.abs(),
        "{what}: example {got}, reference {want} (tolerance {rel} relative)"
    );
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap_or_else(|| panic!("expected an array, got {v}"))
        .iter()
        .map(num)
        .collect()
}

#[test]
fn query_frequencies_equals_the_offline_command() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let python = rclpy.python.clone();
    let bench = Bench::new(rclpy);
    let _twin = start_twin(&bench, &[]);
    for (ex_args, cli_args) in [
        (vec![], vec!["frequencies", "--json"]),
        (
            vec!["--hub-speed", "8", "--model", "softening"],
            vec!["frequencies", "--json", "--hub-speed", "8", "--softening"],
        ),
        (
            vec![
                "--hub-speed",
                "5",
                "--boundary",
                "locked-hub",
                "--model",
                "stiffening",
            ],
            vec![
                "frequencies",
                "--json",
                "--hub-speed",
                "5",
                "--boundary",
                "locked-hub",
            ],
        ),
    ] {
        let got = run_example(&bench, &python, "query_frequencies.py", &ex_args, 60.0);
        let want: Value = serde_json::from_str(&run_cli(TWIN, &cli_args)).expect("CLI JSON");
        let (g, w) = (
            floats(&got["frequencies_hz"]),
            floats(&want["frequencies_hz"]),
        );
        assert_eq!(g.len(), w.len(), "{ex_args:?}: {got} vs {want}");
        for (i, (a, b)) in g.iter().zip(&w).enumerate() {
            assert!(
                (a - b).abs() <= 1e-9 * b.abs(),
                "{ex_args:?} mode {}: service {a} Hz, CLI {b} Hz",
                i + 1
            );
        }
        assert_eq!(got["stable"], want["stable"], "{ex_args:?}");
    }
}

/// The example's steady figures (hub acceleration, mean tip deflection, mean spring torque),
/// recomputed from `sff_twin simulate` of the same step for every way the node's 200 Hz
/// publish instants can fall on the step: the first sample with the torque comes δ = 1…5 ms
/// (physics steps) after the onset, the example takes the onset 2.5 ms before it, and fits
/// over [D/2, D) from there. Returns the figures for each δ.
fn simulated_steady(torque: f64, duration: f64) -> Vec<[f64; 3]> {
    let out = scratch("step_ref.csv");
    let path = out.to_string_lossy().into_owned();
    run_cli(
        TWIN,
        &[
            "simulate",
            "--torque",
            &format!("step:{torque}"),
            "--duration",
            &format!("{}", duration + 0.5),
            "--sample-rate",
            "1000",
            "--out",
            &path,
        ],
    );
    let text = std::fs::read_to_string(&out).expect("simulate wrote its CSV");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).expect(name);
    let (it, iw, itip, ispring) = (
        col("t_s"),
        col("hub_speed_rad_s"),
        col("tip_deflection_m"),
        col("spring_torque_Nm"),
    );
    let rows: Vec<Vec<f64>> = lines
        .filter(|l| !l.trim().is_empty())
        .map(|l| l.split(',').map(|v| v.parse().expect("number")).collect())
        .collect();
    let mut out = Vec::new();
    for delta_ms in 1..=5_i64 {
        // Samples at δ + 5j ms after the onset; the example's onset estimate is δ − 2.5 ms.
        let t0 = (delta_ms as f64 - 2.5) * 1e-3;
        let sel: Vec<&Vec<f64>> = rows
            .iter()
            .filter(|r| {
                let ms = (r[it] * 1e3).round() as i64;
                ms >= delta_ms
                    && (ms - delta_ms) % 5 == 0
                    && r[it] - t0 >= duration / 2.0
                    && r[it] - t0 < duration
            })
            .collect();
        let n = sel.len() as f64;
        let mt = sel.iter().map(|r| r[it]).sum::<f64>() / n;
        let mw = sel.iter().map(|r| r[iw]).sum::<f64>() / n;
        let slope = sel.iter().map(|r| (r[it] - mt) * (r[iw] - mw)).sum::<f64>()
            / sel.iter().map(|r| (r[it] - mt).powi(2)).sum::<f64>();
        let tip = sel.iter().map(|r| r[itip]).sum::<f64>() / n;
        let spring = sel.iter().map(|r| r[ispring]).sum::<f64>() / n;
        out.push([slope, tip, spring]);
    }
    out
}

#[test]
fn step_response_plots_and_matches_the_offline_simulation() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let python = rclpy.python.clone();
    let (torque, duration) = (0.2, 2.0);
    let reference = simulated_steady(torque, duration);
    let bench = Bench::new(rclpy);
    let _twin = start_twin(&bench, &[]);
    let png = scratch("step.png");
    let _ = std::fs::remove_file(&png);
    let png_s = png.to_string_lossy().into_owned();
    let v = run_example(
        &bench,
        &python,
        "step_response.py",
        &["--torque", "0.2", "--duration", "2", "--out", &png_s],
        90.0,
    );
    eprintln!("step_response: {v}\nsimulate, per publish phase: {reference:?}");
    // 200 Hz for 2.5 s of record.
    assert!(num(&v["samples"]) >= 450.0, "{v}");
    // The node advances the simulator's model with the simulator's integrator: for the
    // publish phase the node ran with, all three figures are the simulator's, to rounding
    // (measured: 15 digits).
    let got = [
        num(&v["hub_acceleration_rad_s2"]),
        num(&v["mean_tip_deflection_m"]),
        num(&v["mean_spring_torque_nm"]),
    ];
    assert!(
        reference.iter().any(|r| r
            .iter()
            .zip(&got)
            .all(|(want, g)| (g - want).abs() <= 1e-9 * want.abs())),
        "example {got:?} is none of the simulated phases {reference:?}"
    );
    // Sane: the rigid arm's τ/J (J = 0.6948 kg·m², the default arm about the axis) to the
    // 8 % the undamped 4.2 Hz swing of the hub speed can move a 1 s fit; the tip lags.
    close(
        "hub acceleration vs τ/J",
        num(&v["hub_acceleration_rad_s2"]),
        torque / 0.6948,
        0.08,
    );
    assert!(num(&v["mean_tip_deflection_m"]) < 0.0, "the tip lags: {v}");
    // The PNG: a real image with more than one colour in it.
    let bytes = std::fs::read(&png).expect("the PNG was written");
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    let mut reader = decoder.read_info().expect("a valid PNG");
    let mut buf = vec![0; reader.output_buffer_size().expect("buffer size")];
    let info = reader.next_frame(&mut buf).expect("a frame");
    assert!(info.width >= 400 && info.height >= 300, "{info:?}");
    let px = &buf[..info.buffer_size()];
    let first = &px[..4];
    let differing = px.chunks(4).filter(|p| p != &first).count();
    assert!(
        differing > px.len() / 4 / 100,
        "the plot is blank: {differing} pixels differ from the first"
    );
}

#[test]
fn input_shaper_cuts_the_residual_vibration() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let python = rclpy.python.clone();
    let bench = Bench::new(rclpy);
    let _twin = start_twin(&bench, &["-p", "command.timeout_s:=0.0"]);
    let v = run_example(&bench, &python, "input_shaper.py", &[], 300.0);
    eprintln!("input_shaper: {v}");
    // The service's first free-motor mode at rest (README: f1 = 4.181498 Hz).
    close("f1", num(&v["frequency_hz"]), 4.181498, 1e-5);
    let r = &v["results"];
    let (u, zv, zvd) = (&r["unshaped"], &r["zv"], &r["zvd"]);
    let ratio = |x: &Value, key: &str| num(&x[key]) / num(&u[key]);
    assert!(num(&u["rms_m"]) > 1e-3, "the unshaped move rings: {u}");
    assert!(ratio(zv, "rms_m") < 0.2, "ZV: {zv} vs {u}");
    assert!(ratio(zvd, "rms_m") < 0.2, "ZVD: {zvd} vs {u}");
    assert!(ratio(zv, "peak_m") < 0.3, "ZV peak: {zv} vs {u}");
    // Same net rotation (the shaper's amplitudes sum to 1): the rigid-body angle of the
    // bang-bang move, τT²/J with J = 0.6948 kg·m² the default arm's inertia about the axis
    // (Jm + Jh + ρ((R+L)³ − R³)/3 + mp(R+L)² + Jp), seen as the mean hub angle after it.
    let rigid = 1.0 * 0.3 * 0.3 / 0.6948;
    for s in [u, zv, zvd] {
        close(
            "mean hub angle after the move",
            num(&s["mean_hub_angle_rad"]),
            rigid,
            0.05,
        );
    }
}

#[test]
fn pd_control_settles_and_tip_rate_feedback_helps() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let python = rclpy.python.clone();
    let bench = Bench::new(rclpy);
    let _twin = start_twin(&bench, &["-p", "command.timeout_s:=0.0"]);
    let with = run_example(&bench, &python, "pd_control.py", &[], 300.0);
    let without = run_example(&bench, &python, "pd_control.py", &["--kw", "0"], 300.0);
    eprintln!("pd_control: {with}\nwithout tip feedback: {without}");
    assert_eq!(with["settled"], true, "{with}");
    let ts = num(&with["settling_time_s"]);
    let os = num(&with["overshoot_percent"]);
    close(
        "final hub angle",
        num(&with["final_hub_angle_rad"]),
        0.3,
        0.02,
    );
    assert!(ts < SETTLING_BOUND_S, "settling {ts} s: {with}");
    assert!(os < OVERSHOOT_BOUND_PERCENT, "overshoot {os} %: {with}");
    let ts_without = without["settling_time_s"].as_f64().unwrap_or(f64::INFINITY);
    assert!(
        ts < ts_without,
        "tip-rate feedback settles faster: {ts} s vs {ts_without} s"
    );
}

/// Bound on the 2 % settling time of the default gains [s]: measured 1.105 s (lock-step, so
/// the same on every run); without the tip-rate term 2.860 s.
const SETTLING_BOUND_S: f64 = 1.5;
/// Bound on the overshoot of the default gains [%]: measured 0.95 % (6.2 % without the
/// tip-rate term).
const OVERSHOOT_BOUND_PERCENT: f64 = 3.0;
