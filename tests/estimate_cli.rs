//! `sff_twin estimate` end to end: a CSV of a twin's torque and what the default sensors
//! (`sensors.*`: encoders and root strain gauge) report (written here from the library, as
//! `simulate --sensors` writes them) goes through the binary; the estimate
//! file has `simulate`'s columns, a `_std` column for each, the NIS and the innovations, one
//! row per record time, and its tip deflection follows the twin's; the JSON summary has the
//! filter's health. Bad input (a non-finite reading, a missing sensor column, an unknown
//! sensor) is refused with one line naming it and exit status 2, as `identify` does, and
//! nothing is written. A sensor slower than the rows is read once per sample, and an MCAP
//! recording of the same encoder readings gives, row for row, the CSV's estimate. The same
//! readings stamped by a driver's clock (from 1e6 s, the present, 2100-01-01, or the present
//! and an odd fraction of a second) give the estimates they give stamped from 0.

mod identify_common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output as ProcOutput, Stdio};

use identify_common::pulses;
use serde_json::Value;
use sff_twin::config::Config;
use sff_twin::model::{Command as TwinCommand, SensorSuite, Twin, TwinSettings};
use sff_twin::ros::msgs::{Header, JointState, Time};
use sff_twin::ros::record::{RecordSettings, Recorder, Stream};

const TWIN: &str = env!("CARGO_BIN_EXE_sff_twin");
const RATE: f64 = 200.0;

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("estimate_cli");
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(format!("{}_{name}", std::process::id()));
    let _ = std::fs::remove_file(&p);
    p
}

/// A 3 s record of the default twin under the identification pulses, read by the default
/// `sensors.*` (their noise and quantization, `SensorSuite`): the CSV text, with the true tip
/// deflection as `identify`'s column, and the true tip deflection at each row.
fn record() -> (String, Vec<f64>) {
    let mut twin = Twin::new(&TwinSettings::default()).unwrap();
    let per_sample = (1.0 / (RATE * twin.step_size())).round() as usize;
    let specs = Config::load(None, &[]).unwrap().sensor_specs();
    let mut sensors = SensorSuite::new(specs, 3).unwrap();
    let mut text = String::from(
        "t_s,torque_Nm,tip_deflection_m,motor_angle_meas_rad,hub_angle_meas_rad,root_moment_meas_Nm\n",
    );
    let mut tip = Vec::new();
    for k in 0..=(3.0 * RATE) as usize {
        let t = k as f64 / RATE;
        let tau = pulses(t);
        let exact = twin.readings().unwrap();
        let r = sensors.observe(t, &exact);
        let w = twin.outputs().tip_deflection;
        text.push_str(&format!(
            "{t},{tau},{w},{},{},{}\n",
            r.motor_angle, r.hub_angle, r.root_moment
        ));
        tip.push(w);
        for _ in 0..per_sample {
            twin.step(TwinCommand::Torque(tau)).unwrap();
        }
    }
    (text, tip)
}

/// Fails with the command's stderr unless it exited with status 0.
fn succeeded(out: &ProcOutput) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `sff_twin estimate` on the test's arm (the record's 10-element mesh).
fn estimate(args: &[&str]) -> ProcOutput {
    Command::new(TWIN)
        .arg("estimate")
        .args(["-p", "model.elements:=10"])
        .args(args)
        .stdin(Stdio::null())
        .output()
        .unwrap()
}

#[test]
fn a_record_round_trips_through_estimate() {
    let (text, tip) = record();
    let csv = scratch("rec.csv");
    std::fs::write(&csv, &text).unwrap();
    let est = scratch("est.csv");
    let plot = scratch("est.svg");
    let out = estimate(&[
        "--data",
        csv.to_str().unwrap(),
        "--out",
        est.to_str().unwrap(),
        "--plot",
        plot.to_str().unwrap(),
        "--json",
    ]);
    succeeded(&out);
    let json: Value = serde_json::from_slice(&out.stdout).unwrap();
    eprintln!("{json:#}");
    for field in [
        "nis_mean",
        "nis_band_95",
        "inside_95_share",
        "samples_used",
        "samples_refused",
        "wall_time_s",
    ] {
        assert!(json.get(field).is_some(), "no `{field}` in {json}");
    }
    assert_eq!(
        json["sensors"],
        serde_json::json!(["motor_angle", "hub_angle", "root_moment"])
    );
    assert_eq!(json["samples_used"], tip.len());
    assert_eq!(json["samples_refused"], 0);
    let share = json["inside_95_share"].as_f64().unwrap();
    assert!((0.9..=1.0).contains(&share), "inside 95 %: {share}");
    assert!(plot.exists());

    let written = std::fs::read_to_string(&est).unwrap();
    let mut lines = written.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    for column in [
        "t_s",
        "torque_Nm",
        "motor_angle_rad",
        "motor_angle_std_rad",
        "hub_speed_rad_s",
        "hub_speed_std_rad_s",
        "tip_deflection_m",
        "tip_deflection_std_m",
        "tip_x_std_m",
        "energy_std_J",
        "z4_std_sqrtkg",
        "z4_rate_std_sqrtkg_s",
        "nis",
        "root_moment_innovation",
    ] {
        assert!(header.contains(&column), "no `{column}` in {header:?}");
    }
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|c| c.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), tip.len());
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (t_col, tip_col, std_col) = (
        col("t_s"),
        col("tip_deflection_m"),
        col("tip_deflection_std_m"),
    );
    let mut err2 = 0.0;
    let mut ref2 = 0.0;
    for (row, truth) in rows.iter().zip(&tip) {
        assert!(row.iter().all(|v| v.is_finite()), "{row:?}");
        assert!(row[std_col] > 0.0);
        if row[t_col] >= 1.0 {
            err2 += (row[tip_col] - truth).powi(2);
            ref2 += truth * truth;
        }
    }
    let ratio = (err2 / ref2).sqrt();
    eprintln!(
        "estimated tip deflection: RMS error {:.2} % of the true RMS after 1 s",
        100.0 * ratio
    );
    assert!(ratio < 0.1, "{ratio}");

    // A subset of the sensors: no strain-gauge innovation column.
    let out = estimate(&[
        "--data",
        csv.to_str().unwrap(),
        "--sensors",
        "motor_angle,hub_angle",
        "--out",
        est.to_str().unwrap(),
    ]);
    succeeded(&out);
    let written = std::fs::read_to_string(&est).unwrap();
    let header = written.lines().next().unwrap();
    assert!(header.contains("hub_angle_innovation") && !header.contains("root_moment_innovation"));
}

#[test]
fn bad_input_is_refused_with_one_line_and_exit_status_2() {
    let (text, _) = record();
    let good = scratch("good.csv");
    std::fs::write(&good, &text).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let cells: Vec<&str> = lines[5].split(',').collect();
    lines[5] = format!("{},NaN", cells[..5].join(","));
    let nan = lines.join("\n") + "\n";
    let no_gauge: String = text
        .lines()
        .map(|l| l.rsplit_once(',').unwrap().0.to_string() + "\n")
        .collect();
    let cases: [(&str, String, Vec<&str>, Vec<&str>); 3] = [
        (
            "a NaN reading",
            nan,
            vec![],
            vec!["root_moment_meas_Nm", "row 6", "finite"],
        ),
        (
            "a missing sensor column",
            no_gauge,
            vec!["--sensors", "hub_angle,root_moment"],
            vec!["root_moment_meas_Nm", "missing column"],
        ),
        (
            "an unknown sensor",
            text.clone(),
            vec!["--sensors", "hub_angle,strain"],
            vec!["--sensors", "`strain`", "root_moment"],
        ),
    ];
    for (what, data, extra, needles) in cases {
        let csv = scratch("bad.csv");
        std::fs::write(&csv, data).unwrap();
        let est = scratch("bad_est.csv");
        let mut args = vec![
            "--data",
            csv.to_str().unwrap(),
            "--out",
            est.to_str().unwrap(),
        ];
        args.extend(extra);
        let out = estimate(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{what}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{what}: {err}");
        for n in needles {
            assert!(err.contains(n), "{what}: `{n}` not in {err}");
        }
        assert!(out.stdout.is_empty(), "{what}: printed");
        assert!(!est.exists(), "{what}: wrote {}", est.display());
    }
}

/// The `col` column of a CSV text.
fn column(text: &str, col: &str) -> Vec<f64> {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let k = header.iter().position(|h| *h == col).unwrap();
    lines
        .map(|l| l.split(',').nth(k).unwrap().parse().unwrap())
        .collect()
}

#[test]
fn what_simulate_sensors_writes_estimate_reads_with_every_sensor() {
    // The twin's own record with every simulated sensor (`sensors.*` defaults: quantized
    // encoders, strain gauge and accelerometer): the filter runs the same model with the same
    // sensor specifications, so its NIS must lie in its χ² band over the 5 readings. (The
    // twin's rows carry the torque of the step that ended at each stamp, one sample late for
    // the filter, which holds a row's torque from it on: at this record's two torque changes
    // that costs less than the band's width.)
    let sim = scratch("sim.csv");
    let out = Command::new(TWIN)
        .args([
            "simulate",
            "--duration",
            "3",
            "--torque",
            "pulse:0.5:0.2",
            "--sensors",
        ])
        .arg("--out")
        .arg(&sim)
        .output()
        .unwrap();
    succeeded(&out);
    let est = scratch("sim_est.csv");
    let out = Command::new(TWIN)
        .args(["estimate", "--data"])
        .arg(&sim)
        .arg("--out")
        .arg(&est)
        .arg("--json")
        .output()
        .unwrap();
    succeeded(&out);
    let json: Value = serde_json::from_slice(&out.stdout).unwrap();
    eprintln!("{json:#}");
    assert_eq!(
        json["sensors"],
        serde_json::json!([
            "motor_angle",
            "hub_angle",
            "root_moment",
            "tip_acceleration"
        ])
    );
    assert_eq!(json["samples_refused"], 0);
    assert_eq!(json["nis_degrees_of_freedom"], 5.0);
    let nis = json["nis_mean"].as_f64().unwrap();
    let band = [
        json["nis_band_95"][0].as_f64().unwrap(),
        json["nis_band_95"][1].as_f64().unwrap(),
    ];
    assert!(
        (band[0]..=band[1]).contains(&nis),
        "mean NIS {nis} outside {band:?}"
    );
    let truth = column(&std::fs::read_to_string(&sim).unwrap(), "tip_deflection_m");
    let estimate = column(&std::fs::read_to_string(&est).unwrap(), "tip_deflection_m");
    let t = column(&std::fs::read_to_string(&est).unwrap(), "t_s");
    let (mut err2, mut ref2) = (0.0, 0.0);
    for k in (0..t.len()).filter(|&k| t[k] >= 1.0) {
        err2 += (estimate[k] - truth[k]).powi(2);
        ref2 += truth[k] * truth[k];
    }
    let ratio = (err2 / ref2).sqrt();
    eprintln!(
        "tip deflection from every sensor: RMS error {:.3} % after 1 s",
        100.0 * ratio
    );
    assert!(ratio < 0.1, "{ratio}");
}

/// `simulate --sensors` then `estimate` of it, both with `params`, and `estimate`'s summary.
fn simulate_then_estimate(name: &str, simulate: &[&str], estimate: &[&str]) -> Value {
    let sim = scratch(&format!("{name}.csv"));
    let out = Command::new(TWIN)
        .args(simulate)
        .args([
            "simulate",
            "--duration",
            "3",
            "--torque",
            "pulse:0.5:0.2",
            "--sensors",
        ])
        .arg("--out")
        .arg(&sim)
        .output()
        .unwrap();
    succeeded(&out);
    let out = Command::new(TWIN)
        .args(estimate)
        .args(["estimate", "--json", "--data"])
        .arg(&sim)
        .arg("--out")
        .arg(scratch(&format!("{name}_est.csv")))
        .output()
        .unwrap();
    succeeded(&out);
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn a_delayed_sensor_is_used_at_its_stamp_and_an_unknown_delay_shows_in_the_nis() {
    // The hub encoder reads 20 ms late (`sensors.hub_angle.delay_s`). Told so, the filter uses
    // each hub reading at its stamp, 20 ms before its row (late, over its history): the NIS
    // stays in its band, and only the first four rows' hub readings, stamped before the
    // record starts, are refused. Not told, the filter sees the arm 20 ms late: the NIS is
    // far above its band, the mismatch signal.
    let delay = ["-p", "sensors.hub_angle.delay_s:=0.02"];
    let known = simulate_then_estimate("delay_known", &delay, &delay);
    let unknown = simulate_then_estimate("delay_unknown", &delay, &[]);
    eprintln!("told: {known:#}\nnot told: {unknown:#}");
    let nis = |j: &Value| j["nis_mean"].as_f64().unwrap();
    let band = |j: &Value| {
        [
            j["nis_band_95"][0].as_f64().unwrap(),
            j["nis_band_95"][1].as_f64().unwrap(),
        ]
    };
    let [lo, hi] = band(&known);
    assert!((lo..=hi).contains(&nis(&known)), "{known}");
    assert_eq!(known["samples_refused"], 4);
    assert!(nis(&unknown) > 10.0 * band(&unknown)[1], "{unknown}");
}

#[test]
fn a_sensor_slower_than_the_rows_is_read_once_per_sample() {
    // Rows at 1 kHz, the accelerometer at its default 500 Hz: every other row repeats the
    // last sample (`simulate --sensors` holds it). Read as new data, each sample counts
    // twice and the NIS leaves its band (2.18 above 1.93..2.07 for this record); read once
    // per sample, the 1500 held repeats of each axis are left out, 1501 updates remain and
    // the NIS is in its band.
    let sim = scratch("held.csv");
    let out = Command::new(TWIN)
        .args(["simulate", "--duration", "3", "--torque", "pulse:0.5:0.2"])
        .args(["--sensors", "--sample-rate", "1000", "--out"])
        .arg(&sim)
        .output()
        .unwrap();
    succeeded(&out);
    let out = Command::new(TWIN)
        .args(["estimate", "--json", "--sensors", "tip_acceleration"])
        .arg("--data")
        .arg(&sim)
        .arg("--out")
        .arg(scratch("held_est.csv"))
        .output()
        .unwrap();
    succeeded(&out);
    let json: Value = serde_json::from_slice(&out.stdout).unwrap();
    eprintln!("{json:#}");
    assert_eq!(json["readings_held"], 3000, "{json}");
    assert_eq!(json["samples_used"], 1501, "{json}");
    assert_eq!(json["samples_refused"], 0, "{json}");
    let nis = json["nis_mean"].as_f64().unwrap();
    let lo = json["nis_band_95"][0].as_f64().unwrap();
    let hi = json["nis_band_95"][1].as_f64().unwrap();
    assert!((lo..=hi).contains(&nis), "{json}");
}

#[test]
fn an_mcap_recording_gives_the_estimate_of_the_same_csv() {
    // The record's encoder readings and torque as a `--record` file of an arm in `/arm1`
    // (joint_states: the readings as positions, the torque as effort[0]); estimate reads them
    // there and writes, row for row, what it writes for the CSV with the encoders alone.
    let (text, _) = record();
    // The CSV's times as the recording's nanosecond stamps, written to the nanosecond as a
    // tool that exports a bag writes them: estimate takes both on the stamps' integer
    // nanoseconds.
    let mut lines = text.lines();
    let mut text = format!("{}\n", lines.next().unwrap());
    for line in lines {
        let (t, rest) = line.split_once(',').unwrap();
        let ns = (t.parse::<f64>().unwrap() * 1e9).round() as i64;
        text.push_str(&format!(
            "{}.{:09},{rest}\n",
            ns / 1_000_000_000,
            ns % 1_000_000_000
        ));
    }
    let csv = scratch("enc.csv");
    std::fs::write(&csv, &text).unwrap();
    let path = scratch("arm.mcap");
    let recorder = Recorder::start(&RecordSettings {
        namespace: "/arm1".into(),
        overwrite: true,
        ..RecordSettings::new(&path)
    })
    .unwrap();
    let tap = recorder.tap();
    for line in text.lines().skip(1) {
        let v: Vec<f64> = line.split(',').map(|c| c.parse().unwrap()).collect();
        let stamp = Time::from_nanos((v[0] * 1e9).round() as i64);
        tap.record(
            Stream::JointStates,
            stamp,
            &JointState {
                header: Header {
                    stamp,
                    frame_id: String::new(),
                },
                name: vec!["motor_joint".into(), "hub_joint".into()],
                position: vec![v[3], v[4]],
                velocity: vec![0.0, 0.0],
                effort: vec![v[1], 0.0],
            },
        );
    }
    recorder.finish().unwrap();
    let run = |data: &Path, extra: &[&str], name: &str| {
        let out_csv = scratch(name);
        let mut args = vec!["--data", data.to_str().unwrap(), "--json", "--out"];
        args.push(out_csv.to_str().unwrap());
        args.extend_from_slice(extra);
        let out = estimate(&args);
        succeeded(&out);
        let json: Value = serde_json::from_slice(&out.stdout).unwrap();
        (json, std::fs::read_to_string(&out_csv).unwrap())
    };
    let (from_mcap, mcap_rows) = run(&path, &["--namespace", "/arm1"], "mcap_est.csv");
    let (from_csv, csv_rows) = run(&csv, &["--sensors", "motor_angle,hub_angle"], "csv_est.csv");
    eprintln!("mcap: {from_mcap}\ncsv: {from_csv}");
    assert_eq!(
        from_mcap["sensors"],
        serde_json::json!(["motor_angle", "hub_angle"])
    );
    assert_eq!(from_mcap["samples_used"], from_csv["samples_used"]);
    // The same readings at the same times: the same numbers, to the bit; the `t_s` column
    // (each source's f64 of the stamp: the CSV's decimal parsed, the recording's
    // `sec + nanosec·1e-9`) to its last bits.
    assert_eq!(from_mcap["nis_mean"], from_csv["nis_mean"]);
    assert_eq!(mcap_rows.lines().count(), csv_rows.lines().count());
    for (k, (a, b)) in mcap_rows.lines().zip(csv_rows.lines()).enumerate() {
        let (ta, rest_a) = a.split_once(',').unwrap();
        let (tb, rest_b) = b.split_once(',').unwrap();
        assert_eq!(rest_a, rest_b, "row {k}");
        if k == 0 {
            assert_eq!(ta, tb);
        } else {
            let (ta, tb): (f64, f64) = (ta.parse().unwrap(), tb.parse().unwrap());
            assert!(
                (ta - tb).abs() <= 4.0 * f64::EPSILON * tb.abs().max(1e-3),
                "row {k}: {ta} {tb}"
            );
        }
    }
}

/// `text` with each `t_s` cell (the first column) rewritten by `f` from its row's index and
/// text.
fn restamped(text: &str, f: impl Fn(usize, &str) -> String) -> String {
    let mut lines = text.lines();
    let mut out = format!("{}\n", lines.next().unwrap());
    for (k, line) in lines.enumerate() {
        let (t, rest) = line.split_once(',').unwrap();
        out.push_str(&format!("{},{rest}\n", f(k, t)));
    }
    out
}

#[test]
fn the_same_readings_stamped_from_any_epoch_give_the_same_estimates() {
    // A driver stamps with the ROS clock, seconds since 1970: the record's times from 0, 1e6 s,
    // the present (2026-12-24) and 2100-01-01 (where an f64 of seconds resolves 0.95 µs), and
    // from the present and an odd fraction of a second, written to the nanosecond as a bag
    // exported with its stamps has them.
    let (text, _) = record();
    let from = |epoch_s: i64| {
        restamped(&text, move |_, t| {
            let (whole, fraction) = t.split_once('.').unwrap_or((t, "0"));
            format!("{}.{fraction}", whole.parse::<i64>().unwrap() + epoch_s)
        })
    };
    let present = 1_798_070_400_i64;
    let odd = restamped(&text, |k, _| {
        let ns = present * 1_000_000_000 + 123_456_789 + k as i64 * 5_000_000;
        format!("{}.{:09}", ns / 1_000_000_000, ns % 1_000_000_000)
    });
    let records = [
        ("0", text.clone()),
        ("1e6", from(1_000_000)),
        ("present", from(present)),
        ("2100", from(4_102_444_800)),
        ("present+0.123456789", odd),
    ];
    let mut outputs = Vec::new();
    for (name, data) in &records {
        let csv = scratch(&format!("epoch_{name}.csv"));
        std::fs::write(&csv, data).unwrap();
        let est = scratch(&format!("epoch_{name}_est.csv"));
        let out = estimate(&[
            "--data",
            csv.to_str().unwrap(),
            "--out",
            est.to_str().unwrap(),
            "--json",
        ]);
        succeeded(&out);
        let json: Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(json["samples_refused"], 0, "{name}: {json}");
        let written = std::fs::read_to_string(&est).unwrap();
        // The times written are the record's.
        let times: Vec<&str> = data
            .lines()
            .skip(1)
            .map(|l| l.split(',').next().unwrap())
            .collect();
        let echoed: Vec<f64> = column(&written, "t_s");
        assert_eq!(echoed.len(), times.len(), "{name}");
        for (t, e) in times.iter().zip(&echoed) {
            assert_eq!(t.parse::<f64>().unwrap(), *e, "{name}");
        }
        outputs.push((name, written));
    }
    let (_, reference) = &outputs[0];
    let header: Vec<&str> = reference.lines().next().unwrap().split(',').collect();
    // A value near zero (a quantity crossing it) is judged against a millionth of its
    // column's largest.
    let largest: Vec<f64> = header
        .iter()
        .map(|c| {
            reference
                .lines()
                .skip(1)
                .filter_map(|l| {
                    l.split(',')
                        .nth(header.iter().position(|h| h == c).unwrap())
                })
                .filter_map(|v| v.parse::<f64>().ok())
                .fold(0.0f64, |m, v| m.max(v.abs()))
        })
        .collect();
    let mut worst = 0.0f64;
    for (name, written) in &outputs[1..] {
        assert_eq!(written.lines().count(), reference.lines().count(), "{name}");
        for (row, (a, b)) in written.lines().zip(reference.lines()).enumerate().skip(1) {
            let cells = a.split(',').zip(b.split(',')).zip(&header).zip(&largest);
            for (((x, y), column), scale) in cells.skip(1) {
                if x.is_empty() || y.is_empty() {
                    assert_eq!(x, y, "{name}, row {row}, {column}");
                    continue;
                }
                let (x, y): (f64, f64) = (x.parse().unwrap(), y.parse().unwrap());
                let off = (x - y).abs() / y.abs().max(1e-6 * scale).max(f64::MIN_POSITIVE);
                worst = worst.max(off);
                assert!(off <= 1e-9, "{name}, row {row}, {column}: {x} against {y}");
            }
        }
    }
    eprintln!("estimates from five clocks: largest relative difference {worst:.1e}");
}
