//! The bags users record, from writers that are not the twin's, read by `identify` and
//! `estimate`: one noisy arm record (a twin of other parameter values, 4 s at 200 Hz, stamps
//! from 100 s) written as a CSV here and as bags by `tests/peers/write_bags.py` with the
//! `rosbags` library (rosbag2 directories: MCAP storage plain, with zstd chunks, split in two
//! files, compressed as a file; sqlite3 storage plain, compressed as a file and with each
//! message compressed) and the `mcap` + `mcap-ros2-support` writer (its defaults: zstd
//! chunks; and lz4 chunks).
//!
//! Every bag gives the CSV's fit to 1e-9 relative (parameters, standard errors, residuals and
//! noise) and the CSV's estimate, row for row; the torque read from `torque_cmd`
//! (`--torque-topic`) gives the fit of the torque in `effort[0]`. Bad bags (cut short, a wrong
//! type, the topic missing, an unknown codec, a split file missing, a joint not there) are
//! refused with one line naming the file and what is wrong, exit status 2, nothing written.
//!
//! The writers run with the Python of the provisioned venv (`scripts/provision_rclpy.sh`); no
//! DDS is involved. Without the venv the test is skipped loudly, and fails under `CI=true`.

mod common;
mod identify_common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output as ProcOutput, Stdio};

use identify_common::{pulses, sample};
use serde_json::Value;
use sff_twin::identify::{Output, Record};
use sff_twin::model::Twin;
use sff_twin::ros::msgs::Time;

const TWIN: &str = env!("CARGO_BIN_EXE_sff_twin");
const FIT: &str = "joint.stiffness,link.flexural_rigidity,payload.mass";
/// The first stamp, as a driver's clock would not start at 0 [ns].
const START_NS: i64 = 100_000_000_000;

/// The bags of the same record, by the name `write_bags.py` gives them.
const GOOD: [&str; 9] = [
    "mcap_default.mcap",
    "mcap_lz4.mcap",
    "rosbags_mcap",
    "rosbags_mcap_zstd",
    "rosbags_sqlite3",
    "rosbags_file_zstd",
    "rosbags_file_zstd_sqlite3",
    "rosbags_message_zstd",
    "rosbags_split",
];

fn scratch_dir() -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join("recording_formats")
        .join(std::process::id().to_string());
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A twin of other parameter values than the defaults, under the identification pulses,
/// with encoder-like noise on the angles and the speeds.
fn record() -> Record {
    sample(
        Twin::new(&identify_common::fitted_arm()).unwrap(),
        4.0,
        200.0,
        pulses,
        &[
            (Output::MotorAngle, 2e-4),
            (Output::HubAngle, 2e-4),
            (Output::MotorSpeed, 2e-3),
            (Output::HubSpeed, 2e-3),
        ],
        11,
    )
}

/// Asserts that `estimate`'s output from a bag is the CSV's: every estimate to the bit (both
/// run on the stamps' nanoseconds less the first's), and the `t_s` column, the record's time
/// as each source gives it in `f64` seconds, to its last bit or two (the CSV's decimal
/// parsed, the bag's `sec + nanosec·1e-9`).
fn same_estimate(name: &str, rows: &str, csv_rows: &str) {
    assert_eq!(rows.lines().count(), csv_rows.lines().count(), "{name}");
    for (k, (a, b)) in rows.lines().zip(csv_rows.lines()).enumerate() {
        let (ta, rest_a) = a.split_once(',').unwrap_or((a, ""));
        let (tb, rest_b) = b.split_once(',').unwrap_or((b, ""));
        assert_eq!(
            rest_a, rest_b,
            "{name}: row {k}: the estimate differs from the CSV's"
        );
        if k > 0 {
            let (ta, tb): (f64, f64) = (ta.parse().unwrap(), tb.parse().unwrap());
            assert!(
                (ta - tb).abs() <= 4.0 * f64::EPSILON * tb.abs(),
                "{name}: row {k}: t_s {ta} against the CSV's {tb}"
            );
        } else {
            assert_eq!(ta, tb, "{name}: header");
        }
    }
}

/// The record's stamps in ns, and as a bag's header stamps read back in s.
fn stamps(rec: &Record) -> Vec<(i64, f64)> {
    rec.torque
        .time
        .iter()
        .map(|t| {
            let ns = START_NS + (t * 1e9).round() as i64;
            (ns, Time::from_nanos(ns).as_secs_f64())
        })
        .collect()
}

/// The record as a CSV at the bag's times, and as the writers' input.
fn write_inputs(rec: &Record, csv: &Path, json: &Path) {
    let times = stamps(rec);
    let col = |o: Output| &rec.output(o).unwrap().value;
    let (m, h) = (col(Output::MotorAngle), col(Output::HubAngle));
    let (mv, hv) = (col(Output::MotorSpeed), col(Output::HubSpeed));
    let mut text = String::from(
        "t_s,torque_Nm,motor_angle_rad,hub_angle_rad,motor_speed_rad_s,hub_speed_rad_s\n",
    );
    // The stamps as a tool that exports a bag writes them: seconds to the nanosecond.
    for (k, (ns, _)) in times.iter().enumerate() {
        text.push_str(&format!(
            "{}.{:09},{},{},{},{},{}\n",
            ns / 1_000_000_000,
            ns % 1_000_000_000,
            rec.torque.value[k],
            m[k],
            h[k],
            mv[k],
            hv[k]
        ));
    }
    std::fs::write(csv, text).unwrap();
    let doc = serde_json::json!({
        "t_ns": times.iter().map(|(ns, _)| *ns).collect::<Vec<_>>(),
        "motor": m, "hub": h, "motor_v": mv, "hub_v": hv,
        "torque": rec.torque.value,
    });
    std::fs::write(json, serde_json::to_vec(&doc).unwrap()).unwrap();
}

fn twin(command: &str, args: &[&str]) -> ProcOutput {
    Command::new(TWIN)
        .arg(command)
        .args(["-p", "model.elements:=6"])
        .args(args)
        .stdin(Stdio::null())
        .output()
        .unwrap()
}

fn succeeded(what: &str, out: &ProcOutput) {
    assert!(
        out.status.success(),
        "{what}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn identify(data: &Path, extra: &[&str]) -> Value {
    let mut args = vec!["--data", data.to_str().unwrap(), "--fit", FIT, "--json"];
    args.extend_from_slice(extra);
    let out = twin("identify", &args);
    succeeded(&format!("identify {}", data.display()), &out);
    serde_json::from_slice(&out.stdout).unwrap()
}

fn estimate(data: &Path, out_csv: &Path, extra: &[&str]) -> String {
    let mut args = vec![
        "--data",
        data.to_str().unwrap(),
        "--out",
        out_csv.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let out = twin("estimate", &args);
    succeeded(&format!("estimate {}", data.display()), &out);
    std::fs::read_to_string(out_csv).unwrap()
}

/// The numbers of a fit report that must agree: each parameter's value and standard error,
/// each residual RMS and noise σ, and the initial state.
fn fit_numbers(report: &Value) -> Vec<(String, f64)> {
    let mut out = Vec::new();
    for (name, p) in report["parameters"].as_object().unwrap() {
        out.push((format!("{name}.value"), p["value"].as_f64().unwrap()));
        out.push((
            format!("{name}.std_error"),
            p["std_error"].as_f64().unwrap(),
        ));
    }
    for (name, p) in report["initial_state"].as_object().unwrap() {
        out.push((format!("initial.{name}"), p["value"].as_f64().unwrap()));
    }
    for (name, v) in report["residual_rms"].as_object().unwrap() {
        out.push((format!("rms.{name}"), v.as_f64().unwrap()));
    }
    for (name, v) in report["noise"].as_object().unwrap() {
        out.push((format!("noise.{name}"), v["sigma"].as_f64().unwrap()));
    }
    out
}

/// The largest relative difference of two fits' numbers (they must list the same names).
fn worst_difference(a: &Value, b: &Value) -> f64 {
    let (a, b) = (fit_numbers(a), fit_numbers(b));
    assert_eq!(
        a.iter().map(|(n, _)| n).collect::<Vec<_>>(),
        b.iter().map(|(n, _)| n).collect::<Vec<_>>()
    );
    a.iter()
        .zip(&b)
        .map(|((_, x), (_, y))| (x - y).abs() / x.abs().max(y.abs()).max(f64::MIN_POSITIVE))
        .fold(0.0, f64::max)
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
    }
}

/// The first `share` of a file's bytes, written to `to`.
fn cut(from: &Path, to: &Path, share: f64) {
    let bytes = std::fs::read(from).unwrap();
    let keep = (bytes.len() as f64 * share) as usize;
    std::fs::write(to, &bytes[..keep]).unwrap();
}

/// Replaces every occurrence of `what` in the file by `with` (of the same length).
fn patch(path: &Path, what: &[u8], with: &[u8]) {
    assert_eq!(what.len(), with.len());
    let mut bytes = std::fs::read(path).unwrap();
    let mut found = 0;
    for i in 0..bytes.len().saturating_sub(what.len() - 1) {
        if &bytes[i..i + what.len()] == what {
            bytes[i..i + what.len()].copy_from_slice(with);
            found += 1;
        }
    }
    assert!(found > 0, "{} holds no {what:?}", path.display());
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn bags_from_independent_writers_give_the_csvs_fit_and_estimate_and_bad_ones_are_refused() {
    let Some(rclpy) = common::ensure_rclpy() else {
        return;
    };
    let dir = scratch_dir();
    let rec = record();
    let (csv, json) = (dir.join("arm.csv"), dir.join("samples.json"));
    write_inputs(&rec, &csv, &json);
    let bags = dir.join("bags");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/peers/write_bags.py");
    let run = Command::new(&rclpy.python)
        .arg(&script)
        .arg(&json)
        .arg(&bags)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "write_bags.py failed:\n{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let written: Value = serde_json::from_slice(&run.stdout).unwrap();
    eprintln!("written: {written}");
    // The writers wrote what the names say: zstd chunks by the mcap writer's defaults.
    assert_eq!(
        written["mcap_default.mcap"][0]["chunks"],
        serde_json::json!(["zstd"])
    );
    assert_eq!(
        written["rosbags_mcap_zstd"][0]["chunks"],
        serde_json::json!(["zstd"])
    );
    assert_eq!(written["rosbags_split"].as_array().unwrap().len(), 2);

    // The fit and the estimate of the CSV.
    let from_csv = identify(&csv, &[]);
    assert_eq!(from_csv["converged"], true, "{from_csv}");
    let csv_rows = estimate(
        &csv,
        &dir.join("csv_est.csv"),
        &["--sensors", "motor_angle,hub_angle"],
    );
    assert_eq!(csv_rows.lines().count(), rec.torque.len() + 1);
    for name in GOOD {
        let bag = bags.join(name);
        let report = identify(&bag, &[]);
        let worst = worst_difference(&from_csv, &report);
        eprintln!("{name}: fit agrees with the CSV's to {worst:.3e} relative");
        assert!(
            worst <= 1e-9,
            "{name}: {worst}\nbag: {report}\ncsv: {from_csv}"
        );
        let rows = estimate(&bag, &dir.join(format!("{name}_est.csv")), &[]);
        same_estimate(name, &rows, &csv_rows);
    }
    // The torque as the controller sent it, on its own topic, at the same instants.
    for name in ["rosbags_sqlite3", "mcap_default.mcap"] {
        let report = identify(&bags.join(name), &["--torque-topic", "torque_cmd"]);
        let worst = worst_difference(&from_csv, &report);
        eprintln!("{name} --torque-topic torque_cmd: {worst:.3e} relative");
        assert!(worst <= 1e-9, "{name}: {worst}");
    }

    // Bad bags: one line naming the file and what is wrong, exit 2, nothing written.
    let bad = dir.join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    let cut_mcap = bad.join("cut_default.mcap");
    cut(&bags.join("mcap_default.mcap"), &cut_mcap, 0.6);
    let cut_db3 = bad.join("cut.db3");
    cut(
        &bags.join("rosbags_sqlite3/rosbags_sqlite3.db3"),
        &cut_db3,
        0.6,
    );
    let codec = bad.join("codec.mcap");
    std::fs::copy(bags.join("mcap_default.mcap"), &codec).unwrap();
    patch(&codec, b"zstd", b"zpaq");
    let split_missing = bad.join("split_missing");
    copy_dir(&bags.join("rosbags_split"), &split_missing);
    std::fs::remove_file(split_missing.join("rosbags_split_1.mcap")).unwrap();
    let split_cut = bad.join("split_cut");
    copy_dir(&bags.join("rosbags_split"), &split_cut);
    cut(
        &bags.join("rosbags_split/rosbags_split_1.mcap"),
        &split_cut.join("rosbags_split_1.mcap"),
        0.6,
    );
    let bag_codec = bad.join("bag_codec");
    copy_dir(&bags.join("rosbags_file_zstd"), &bag_codec);
    patch(
        &bag_codec.join("metadata.yaml"),
        b"compression_format: zstd",
        b"compression_format: zpaq",
    );
    let short_count = bad.join("short_count");
    copy_dir(&bags.join("rosbags_sqlite3"), &short_count);
    patch(
        &short_count.join("metadata.yaml"),
        b"message_count: 801",
        b"message_count: 802",
    );
    let not_a_bag = bad.join("not_a_bag");
    std::fs::create_dir_all(&not_a_bag).unwrap();
    std::fs::write(not_a_bag.join("notes.txt"), "run 1\n").unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let cases: Vec<(&str, String, Vec<&str>, Vec<String>)> = vec![
        (
            "a zstd MCAP file cut short",
            s(&cut_mcap),
            vec![],
            vec![s(&cut_mcap), "cut short".into(), "sff_twin recover".into()],
        ),
        (
            "a sqlite3 file cut short",
            s(&cut_db3),
            vec![],
            vec![s(&cut_db3), "cut short".into(), "pages".into()],
        ),
        (
            "a split whose second file is cut short",
            s(&split_cut),
            vec![],
            vec![
                s(&split_cut.join("rosbags_split_1.mcap")),
                "cut short".into(),
            ],
        ),
        (
            "a split file missing",
            s(&split_missing),
            vec![],
            vec![
                s(&split_missing.join("metadata.yaml")),
                "relative_file_paths".into(),
                "rosbags_split_1.mcap".into(),
                "not in the directory".into(),
            ],
        ),
        (
            "fewer messages than the metadata declares",
            s(&short_count),
            vec![],
            vec![
                s(&short_count.join("metadata.yaml")),
                "declares 802 messages on /joint_states, the storage files hold 801".into(),
            ],
        ),
        (
            "joint_states of a wrong type",
            s(&bags.join("wrong_type.mcap")),
            vec![],
            vec![
                s(&bags.join("wrong_type.mcap")),
                "/joint_states".into(),
                "std_msgs/msg/Float64".into(),
                "sensor_msgs/msg/JointState".into(),
            ],
        ),
        (
            "a torque topic of a wrong type",
            s(&bags.join("rosbags_mcap")),
            vec!["--torque-topic", "joint_states"],
            vec![
                s(&bags.join("rosbags_mcap")),
                "topic /joint_states is declared as `sensor_msgs/msg/JointState`".into(),
                "allowed: std_msgs/msg/Float64".into(),
            ],
        ),
        (
            "joint_states missing",
            s(&bags.join("no_joint_states")),
            vec![],
            vec![
                s(&bags.join("no_joint_states")),
                "/joint_states".into(),
                "missing topic".into(),
                "/torque_cmd [std_msgs/msg/Float64".into(),
            ],
        ),
        (
            "a torque topic missing",
            s(&bags.join("rosbags_sqlite3")),
            vec!["--torque-topic", "effort_cmd"],
            vec![
                "/effort_cmd".into(),
                "missing topic".into(),
                "/torque_cmd".into(),
            ],
        ),
        (
            "a joint missing",
            s(&bags.join("rosbags_mcap_zstd")),
            vec!["-p", "names.hub_joint:=wrist"],
            vec![
                s(&bags.join("rosbags_mcap_zstd")),
                "no joint named `wrist`".into(),
                "motor_joint, hub_joint".into(),
            ],
        ),
        (
            "chunks of an unknown codec",
            s(&codec),
            vec![],
            vec![s(&codec), "`zpaq`".into(), "zstd, lz4 or none".into()],
        ),
        (
            "a bag compressed with an unknown codec",
            s(&bag_codec),
            vec![],
            vec![
                s(&bag_codec.join("metadata.yaml")),
                "`zpaq`".into(),
                "zstd or none".into(),
            ],
        ),
        (
            "a directory that is no bag",
            s(&not_a_bag),
            vec![],
            vec![
                s(&not_a_bag),
                "not a rosbag2 bag".into(),
                "notes.txt".into(),
            ],
        ),
    ];
    for (what, data, extra, needles) in &cases {
        for command in ["identify", "estimate"] {
            let out_file = bad.join(format!("{command}_out"));
            let mut args = vec!["--data", data.as_str(), "--out", out_file.to_str().unwrap()];
            if command == "identify" {
                args.extend(["--fit", FIT]);
            }
            args.extend(extra.iter().copied());
            let out = twin(command, &args);
            let err = String::from_utf8_lossy(&out.stderr);
            eprintln!("{what} ({command}): {}", err.trim());
            assert_eq!(out.status.code(), Some(2), "{what} ({command}): {err}");
            assert_eq!(err.trim().lines().count(), 1, "{what} ({command}): {err}");
            for n in needles {
                assert!(
                    err.contains(n.as_str()),
                    "{what} ({command}): `{n}` not in {err}"
                );
            }
            assert!(out.stdout.is_empty(), "{what} ({command}): printed");
            assert!(
                !out_file.exists(),
                "{what} ({command}): wrote {}",
                out_file.display()
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
