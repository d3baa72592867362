//! `sff_twin identify` end to end: a CSV and an MCAP recording of a twin with other parameter
//! values (written here from the library, with encoder-like noise), fitted by the binary; the
//! JSON report, the parameter file it writes (loaded back as a configuration) and the plot;
//! every bad-data case refused with exit status 2, naming the column or topic and the row or
//! time, nothing written; a fit that cannot converge exits 1 and writes nothing; a record that
//! starts with the arm moving is fitted, and its initial state recovered, with
//! `--fit-initial-state` and not without it.

mod identify_common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output as ProcOutput, Stdio};

use identify_common::{Gauss, pulses, sample};
use serde_json::Value;
use sff_twin::config::Config;
use sff_twin::identify::{InitialState, Output, Prediction, Record, Simulator};
use sff_twin::model::{Twin, TwinSettings};
use sff_twin::ros::msgs::{Header, JointState, Time, TipDeflection};
use sff_twin::ros::record::{RecordSettings, Recorder, Stream};

const TWIN: &str = env!("CARGO_BIN_EXE_sff_twin");
const NOISE: f64 = 2e-4;
const FIT: &str = "joint.stiffness,link.flexural_rigidity,payload.mass";

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("identify_cli");
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(format!("{}_{name}", std::process::id()));
    let _ = std::fs::remove_file(&p);
    p
}

fn truth() -> TwinSettings {
    identify_common::fitted_arm()
}

fn record(outputs: &[(Output, f64)]) -> Record {
    sample(Twin::new(&truth()).unwrap(), 4.0, 200.0, pulses, outputs, 7)
}

fn write_csv(path: &Path, rec: &Record) {
    let mut text = String::from("t_s,torque_Nm");
    for (o, _) in &rec.outputs {
        text.push(',');
        text.push_str(o.column());
    }
    text.push('\n');
    for k in 0..rec.torque.len() {
        text.push_str(&format!("{},{}", rec.torque.time[k], rec.torque.value[k]));
        for (_, s) in &rec.outputs {
            text.push_str(&format!(",{}", s.value[k]));
        }
        text.push('\n');
    }
    std::fs::write(path, text).unwrap();
}

fn identify(args: &[&str]) -> ProcOutput {
    Command::new(TWIN)
        .arg("identify")
        .args(args)
        .stdin(Stdio::null())
        .output()
        .unwrap()
}

/// `identify` that must succeed, and its JSON report.
fn identify_json(args: &[&str]) -> Value {
    let out = identify(args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn check_fit(report: &Value) {
    assert_eq!(report["converged"], true, "{report}");
    let t = truth().arm;
    for (name, want) in [
        ("joint.stiffness", t.joint_stiffness),
        ("link.flexural_rigidity", t.flexural_rigidity),
        ("payload.mass", t.payload_mass),
    ] {
        let p = &report["parameters"][name];
        let (v, se) = (
            p["value"].as_f64().unwrap(),
            p["std_error"].as_f64().unwrap(),
        );
        assert!(se > 0.0 && se < 0.01 * want, "{name}: standard error {se}");
        assert!(
            (v - want).abs() <= 3.0 * se,
            "{name}: {v} ± {se}, truth {want}"
        );
        assert!(p["initial"].as_f64().unwrap() > 0.0);
    }
    let corr = report["correlation"].as_array().unwrap();
    assert_eq!(corr.len(), 3);
    assert_eq!(corr[0][0].as_f64(), Some(1.0));
    assert!(report["iterations"].as_u64().unwrap() > 0);
    assert!(report["wall_time_s"].as_f64().unwrap() > 0.0);
}

#[test]
fn csv_fit_reports_json_writes_a_loadable_parameter_file_and_a_plot() {
    let csv = scratch("arm.csv");
    write_csv(
        &csv,
        &record(&[
            (Output::MotorAngle, NOISE),
            (Output::HubAngle, NOISE),
            (Output::TipDeflection, 1e-4),
        ]),
    );
    let (yaml, svg) = (scratch("fitted.yaml"), scratch("fit.svg"));
    let report = identify_json(&[
        "--data",
        csv.to_str().unwrap(),
        "--fit",
        FIT,
        "-p",
        "model.elements:=6",
        "--json",
        "--out",
        yaml.to_str().unwrap(),
        "--plot",
        svg.to_str().unwrap(),
    ]);
    check_fit(&report);
    let rms = &report["residual_rms"];
    for col in ["motor_angle_rad", "hub_angle_rad", "tip_deflection_m"] {
        assert!(rms[col].as_f64().is_some(), "{col} in {rms}");
    }
    assert!((rms["hub_angle_rad"].as_f64().unwrap() / NOISE - 1.0).abs() < 0.15);
    // The parameter file loads as a configuration and carries the fitted values.
    let cfg = Config::load(Some(&yaml), &[]).unwrap();
    assert_eq!(cfg.model.elements, 6);
    let k = report["parameters"]["joint.stiffness"]["value"]
        .as_f64()
        .unwrap();
    assert!(
        (cfg.arm.joint_stiffness - k).abs() <= 1e-9 * k,
        "{}",
        cfg.arm.joint_stiffness
    );
    let text = std::fs::read_to_string(&svg).unwrap();
    let doc = roxmltree::Document::parse(&text).unwrap();
    assert!(
        doc.descendants()
            .filter(|n| n.has_tag_name("polyline"))
            .count()
            >= 9
    );
    // The human table names each parameter, its interval and the change from the start.
    let table = identify(&[
        "--data",
        csv.to_str().unwrap(),
        "--fit",
        FIT,
        "-p",
        "model.elements:=6",
    ]);
    assert!(table.status.success());
    let text = String::from_utf8(table.stdout).unwrap();
    for needle in [
        "joint.stiffness",
        "95 % interval",
        "payload.mass",
        "initial.angle",
        "converged",
    ] {
        assert!(text.contains(needle), "{needle} in\n{text}");
    }
    assert!(text.contains(" %"), "{text}");
}

#[test]
fn mcap_recording_of_joint_states_and_tip_deflection_fits_alike() {
    let rec = record(&[
        (Output::MotorAngle, NOISE),
        (Output::HubAngle, NOISE),
        (Output::MotorSpeed, 2e-3),
        (Output::HubSpeed, 2e-3),
        (Output::TipDeflection, 1e-4),
    ]);
    let path = scratch("arm.mcap");
    let recorder = Recorder::start(&RecordSettings {
        namespace: "/arm1".into(),
        overwrite: true,
        ..RecordSettings::new(&path)
    })
    .unwrap();
    let tap = recorder.tap();
    for k in 0..rec.torque.len() {
        let t = rec.torque.time[k];
        let stamp = Time::from_nanos((t * 1e9).round() as i64);
        let header = Header {
            stamp,
            frame_id: "base_link".into(),
        };
        let v = |i: usize| rec.outputs[i].1.value[k];
        tap.record(
            Stream::JointStates,
            stamp,
            &JointState {
                header: header.clone(),
                name: vec!["motor_joint".into(), "hub_joint".into()],
                position: vec![v(0), v(1)],
                velocity: vec![v(2), v(3)],
                effort: vec![rec.torque.value[k], 0.0],
            },
        );
        tap.record(
            Stream::TipDeflection,
            stamp,
            &TipDeflection {
                header,
                deflection: v(4),
                ..TipDeflection::default()
            },
        );
    }
    recorder.finish().unwrap();
    let args = [
        "--data",
        path.to_str().unwrap(),
        "--fit",
        FIT,
        "-p",
        "model.elements:=6",
        "--json",
    ];
    let mut with_ns = args.to_vec();
    with_ns.extend(["--namespace", "/arm1"]);
    let report = identify_json(&with_ns);
    check_fit(&report);
    for col in ["motor_speed_rad_s", "hub_speed_rad_s", "tip_deflection_m"] {
        assert!(report["residual_rms"][col].as_f64().is_some(), "{col}");
    }
    // Without the namespace the arm's topics are not found: the error names the topic.
    let out = identify(&args);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("/joint_states") && err.contains("/arm1/joint_states"),
        "{err}"
    );
}

#[test]
fn bad_data_is_refused_with_its_column_and_row_and_nothing_written() {
    let rec = record(&[(Output::MotorAngle, NOISE), (Output::HubAngle, NOISE)]);
    let good = scratch("good.csv");
    write_csv(&good, &rec);
    let lines: Vec<String> = std::fs::read_to_string(&good)
        .unwrap()
        .lines()
        .map(String::from)
        .collect();
    let edit = |row: usize, col: usize, value: &str| {
        let mut l = lines.clone();
        let mut cells: Vec<String> = l[row - 1].split(',').map(String::from).collect();
        cells[col] = value.into();
        l[row - 1] = cells.join(",");
        l.join("\n")
    };
    let zero_torque: String = lines
        .iter()
        .enumerate()
        .map(|(i, l)| {
            if i == 0 {
                l.clone()
            } else {
                let mut c: Vec<&str> = l.split(',').collect();
                c[1] = "0";
                c.join(",")
            }
        })
        .collect::<Vec<_>>()
        .join("\n");
    let cases: Vec<(&str, String, &[&str])> = vec![
        (
            "missing column",
            lines
                .iter()
                .map(|l| {
                    l.split(',')
                        .enumerate()
                        .filter(|(i, _)| *i != 1)
                        .map(|(_, c)| c)
                        .collect::<Vec<_>>()
                        .join(",")
                })
                .collect::<Vec<_>>()
                .join("\n"),
            &["torque_Nm", "missing column", "row 1"],
        ),
        (
            "NaN",
            edit(40, 3, "NaN"),
            &["hub_angle_rad", "row 40", "NaN"],
        ),
        ("inf", edit(41, 1, "inf"), &["torque_Nm", "row 41", "inf"]),
        (
            "time not increasing",
            edit(50, 0, "0.1"),
            &["t_s", "row 50", "increase"],
        ),
        (
            "too few samples",
            std::iter::once(lines[0].clone())
                .chain(lines[20..32].iter().cloned())
                .collect::<Vec<_>>()
                .join("\n"),
            &["too few samples", "40 needed"],
        ),
        (
            "torque never moves the arm",
            zero_torque,
            &["torque_Nm", "never moves the arm"],
        ),
    ];
    for (what, text, needles) in cases {
        let csv = scratch("bad.csv");
        std::fs::write(&csv, text).unwrap();
        let yaml = scratch("bad.yaml");
        let out = identify(&[
            "--data",
            csv.to_str().unwrap(),
            "--fit",
            FIT,
            "--out",
            yaml.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{what}: {err}");
        for n in needles {
            assert!(err.contains(n), "{what}: `{n}` not in {err}");
        }
        assert!(
            out.stdout.is_empty(),
            "{what}: printed {}",
            String::from_utf8_lossy(&out.stdout)
        );
        assert!(!yaml.exists(), "{what}: wrote {}", yaml.display());
    }
    // Bad arguments are usage errors too, naming the flag.
    for (args, needle) in [
        (vec!["--fit", "joint.stifness"], "joint.stiffness"),
        (
            vec!["--fit", "joint.stiffness", "--noise", "hub_angle_rad=-1"],
            "--noise",
        ),
        (
            vec!["--fit", "link.damping_ratio,link.damping_ratio"],
            "twice",
        ),
    ] {
        let mut all = vec!["--data", good.to_str().unwrap()];
        all.extend(args);
        let out = identify(&all);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{all:?}: {err}");
        assert!(err.contains(needle), "{all:?}: {err}");
    }
}

#[test]
fn a_fit_that_does_not_converge_says_why_exits_1_and_writes_nothing() {
    let csv = scratch("nc.csv");
    write_csv(
        &csv,
        &record(&[(Output::MotorAngle, NOISE), (Output::HubAngle, NOISE)]),
    );
    let yaml = scratch("nc.yaml");
    let out = identify(&[
        "--data",
        csv.to_str().unwrap(),
        "--fit",
        FIT,
        "-p",
        "model.elements:=6",
        "--max-iterations",
        "1",
        "--out",
        yaml.to_str().unwrap(),
        "--json",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("did not converge") && err.contains("iteration limit"),
        "{err}"
    );
    let report: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["converged"], false);
    assert!(!yaml.exists());
}

/// A record of the fitted model itself (the identification's own simulator, with the truth's
/// parameters) started from a moving, twisted state, with encoder-like noise on both angles.
fn moving_start_record(init: &InitialState) -> Record {
    let template = record(&[(Output::MotorAngle, 0.0), (Output::HubAngle, 0.0)]);
    let mut sim = Simulator::new(&template);
    let mut pred = Prediction::default();
    let horizon = template.end_time() - template.start_time();
    sim.run(&truth(), init, horizon, &mut pred).unwrap();
    let mut gauss = Gauss::new(11);
    let mut rec = template.clone();
    for (i, (_, series)) in rec.outputs.iter_mut().enumerate() {
        assert_eq!(pred.values[i].len(), series.len());
        for (v, p) in series.value.iter_mut().zip(&pred.values[i]) {
            *v = p + NOISE * gauss.normal();
        }
    }
    rec
}

#[test]
fn fit_initial_state_recovers_a_moving_start_that_the_rest_start_cannot_fit() {
    let init = InitialState {
        angle: 0.3,
        twist: 2e-3,
        motor_speed: 0.1,
        hub_speed: 0.08,
    };
    let csv = scratch("moving.csv");
    write_csv(&csv, &moving_start_record(&init));
    let args = [
        "--data",
        csv.to_str().unwrap(),
        "--fit",
        FIT,
        "-p",
        "model.elements:=6",
        "--json",
    ];
    let mut with = args.to_vec();
    with.push("--fit-initial-state");
    let report = identify_json(&with);
    check_fit(&report);
    // Each initial-state estimate lies within 3 standard errors of the state the record
    // started from, and the residuals are the noise.
    let state = &report["initial_state"];
    for (name, want) in [
        ("angle", init.angle),
        ("twist", init.twist),
        ("motor_speed", init.motor_speed),
        ("hub_speed", init.hub_speed),
    ] {
        let (v, se) = (
            state[name]["value"].as_f64().unwrap(),
            state[name]["std_error"].as_f64().unwrap(),
        );
        assert!(se > 0.0 && se.is_finite(), "{name}: standard error {se}");
        assert!(
            (v - want).abs() <= 3.0 * se,
            "{name}: {v} ± {se}, truth {want}"
        );
    }
    let rms = report["residual_rms"]["hub_angle_rad"].as_f64().unwrap();
    assert!(
        (rms / NOISE - 1.0).abs() < 0.15,
        "hub angle residual RMS {rms}"
    );

    // Without the option the fit starts the arm at rest (only the angle estimated): no
    // parameter values make it follow the record, so it either gives up (exit 1) or ends far
    // above the noise (measured: 0.09 rad, with the payload mass 8 times the truth).
    let out = identify(&args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    match out.status.code() {
        Some(0) => {
            let report: Value = serde_json::from_slice(&out.stdout).unwrap();
            let rms = report["residual_rms"]["hub_angle_rad"].as_f64().unwrap();
            assert!(
                rms > 10.0 * NOISE,
                "a rest start fitted a moving record: hub angle residual RMS {rms}\n{report}"
            );
        }
        Some(1) => assert!(!stderr.trim().is_empty(), "exit 1 without a reason"),
        other => panic!("exit {other:?}: {stderr}"),
    }
}

#[test]
fn the_fitted_file_carries_the_noise_the_encoders_were_weighed_with() {
    // Readings with 2e-4 rad of noise and no quantization: the fitted file's encoders take
    // the σ the fit weighed them with as their reading variance, `noise_std² + resolution²/12`
    // (the configured quantization taken out), so a shadow started on it weighs them alike.
    let csv = scratch("noise.csv");
    write_csv(
        &csv,
        &record(&[(Output::MotorAngle, NOISE), (Output::HubAngle, NOISE)]),
    );
    let yaml = scratch("noise.yaml");
    let base = [
        "--data",
        csv.to_str().unwrap(),
        "--fit",
        FIT,
        "-p",
        "model.elements:=6",
        "--out",
        yaml.to_str().unwrap(),
    ];
    let report = identify_json(&[&base[..], &["--json"]].concat());
    let cfg = Config::load(Some(&yaml), &[]).unwrap();
    let defaults = Config::load(None, &[]).unwrap();
    for (column, spec, default) in [
        (
            "motor_angle_rad",
            cfg.sensors.motor_angle,
            defaults.sensors.motor_angle,
        ),
        (
            "hub_angle_rad",
            cfg.sensors.hub_angle,
            defaults.sensors.hub_angle,
        ),
    ] {
        let sigma = report["noise"][column]["sigma"].as_f64().unwrap();
        assert_eq!(report["noise"][column]["estimated"], true);
        assert!((sigma / NOISE - 1.0).abs() < 0.1, "{column}: σ {sigma}");
        assert_eq!(spec.resolution, default.resolution);
        let variance = spec.noise_std.powi(2) + spec.resolution.powi(2) / 12.0;
        eprintln!(
            "{column}: σ {sigma:.4e}, written noise_std {:.4e} (default {:.4e}), resolution \
             {:.4e}",
            spec.noise_std, default.noise_std, spec.resolution
        );
        assert!(
            (variance / (sigma * sigma) - 1.0).abs() < 1e-12,
            "{column}: noise_std {} for σ {sigma}",
            spec.noise_std
        );
        // The defaults' reading variance is that of 1.57e-4 rad, well below these readings'.
        let default_variance = default.noise_std.powi(2) + default.resolution.powi(2) / 12.0;
        assert!(variance > 1.3 * default_variance, "{column}");
    }
    // A σ given with --noise is written as given where the encoder is configured without
    // quantization; a resolution coarser than the readings' scatter leaves noise_std at 0,
    // and the table says so.
    let out = identify(
        &[
            &base[..],
            &[
                "--noise",
                "hub_angle_rad=2e-4",
                "-p",
                "sensors.hub_angle.resolution:=0.0",
                "-p",
                "sensors.motor_angle.resolution:=0.01",
            ],
        ]
        .concat(),
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let cfg = Config::load(Some(&yaml), &[]).unwrap();
    assert_eq!(cfg.sensors.hub_angle.noise_std, 2e-4);
    assert_eq!(cfg.sensors.motor_angle.noise_std, 0.0);
    assert_eq!(cfg.sensors.motor_angle.resolution, 0.01);
    for needle in [
        "written: sensors.hub_angle.noise_std = 2.0000e-4",
        "written: sensors.motor_angle.noise_std = 0.0000e0",
        "warning: σ of motor_angle is below the quantization",
    ] {
        assert!(text.contains(needle), "`{needle}` not in\n{text}");
    }
}
