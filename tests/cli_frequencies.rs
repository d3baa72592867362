//! `sff_twin frequencies` as a user runs it: the JSON contract, the sweep, the method rules and
//! the refusal of bad input (exit status 2, one line naming the parameter, the allowed range
//! and the value). A regression in argument handling or in the error path shows up here, not
//! in the library tests.

use std::process::{Command, Output};

use serde_json::Value;

fn sff_twin(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sff_twin"))
        .args(args)
        .output()
        .expect("the sff_twin binary runs")
}

/// Runs the node's command line inside a loopback-only network namespace: a bad parameter is
/// refused before any DDS participant starts, but were it not, the node must reach no network.
fn node(args: &[&str]) -> Output {
    Command::new("unshare")
        .args(["-n", "sh", "-c", "ip link set lo up && exec \"$0\" \"$@\""])
        .arg(env!("CARGO_BIN_EXE_sff_twin"))
        .args(args)
        .env("ROS_DOMAIN_ID", "211")
        .output()
        .expect("unshare runs the node")
}

fn json(args: &[&str]) -> Value {
    let out = sff_twin(args);
    assert!(
        out.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("valid JSON")
}

fn frequencies(v: &Value) -> Vec<f64> {
    v["frequencies_hz"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_f64().unwrap())
        .collect()
}

#[test]
fn json_answer_has_the_documented_keys() {
    let v = json(&["frequencies", "--json"]);
    for key in [
        "hub_speed_rad_s",
        "boundary",
        "softening",
        "method",
        "elements",
        "stable",
        "frequencies_hz",
    ] {
        assert!(v.get(key).is_some(), "missing key {key} in {v}");
    }
    assert_eq!(v["boundary"], "free-motor");
    assert_eq!(v["method"], "exact");
    assert!(v["elements"].is_null());
    assert_eq!(v["stable"], true);
    let f = frequencies(&v);
    assert_eq!(f.len(), 4, "model.modes defaults to 4");
    assert!(f.windows(2).all(|w| w[0] < w[1]) && f[0] > 0.0, "{f:?}");
}

#[test]
fn rotating_answers_use_the_fem_and_exact_refuses_them() {
    let v = json(&["frequencies", "--hub-speed", "5", "--json", "--modes", "3"]);
    assert_eq!(v["method"], "fem");
    assert_eq!(v["elements"], 40);
    assert_eq!(frequencies(&v).len(), 3);
    let out = sff_twin(&["frequencies", "--hub-speed", "5", "--method", "exact"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("exact") && err.contains("hub speed"), "{err}");
}

#[test]
fn exact_and_fem_agree_at_rest_through_the_cli() {
    let exact = frequencies(&json(&[
        "frequencies",
        "--json",
        "--boundary",
        "locked-hub",
    ]));
    let fem = frequencies(&json(&[
        "frequencies",
        "--json",
        "--boundary",
        "locked-hub",
        "--method",
        "fem",
    ]));
    for (e, f) in exact.iter().zip(&fem) {
        assert!(((f - e) / e).abs() < 1e-5, "exact {e} vs fem {f}");
    }
}

#[test]
fn sweep_gives_a_list_rising_with_speed() {
    let v = json(&[
        "frequencies",
        "--sweep",
        "0:10:2.5",
        "--json",
        "--boundary",
        "locked-hub",
    ]);
    let list = v.as_array().expect("a list for --sweep");
    assert_eq!(list.len(), 5);
    let speeds: Vec<f64> = list
        .iter()
        .map(|r| r["hub_speed_rad_s"].as_f64().unwrap())
        .collect();
    assert_eq!(speeds, vec![0.0, 2.5, 5.0, 7.5, 10.0]);
    for pair in list.windows(2) {
        for (a, b) in frequencies(&pair[0]).iter().zip(frequencies(&pair[1])) {
            assert!(
                b >= *a,
                "stiffening only: frequencies must not fall with speed ({a} -> {b})"
            );
        }
    }
}

#[test]
fn softening_flag_is_reported() {
    let v = json(&["frequencies", "--hub-speed", "3", "--softening", "--json"]);
    assert_eq!(v["softening"], true);
    let v = json(&[
        "frequencies",
        "-p",
        "model.softening:=true",
        "--hub-speed",
        "3",
        "--json",
    ]);
    assert_eq!(v["softening"], true);
}

#[test]
fn paper_preset_loads() {
    let preset = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/config/presets/paper_section4.yaml"
    );
    let heavy = frequencies(&json(&[
        "frequencies",
        "--config",
        preset,
        "--json",
        "--boundary",
        "locked-hub",
    ]));
    let light = frequencies(&json(&[
        "frequencies",
        "--json",
        "--boundary",
        "locked-hub",
    ]));
    assert!(
        heavy[0] < light[0],
        "a heavier payload lowers the fundamental"
    );
}

/// Runs a bad command line and returns its single stderr line, checking exit status 2.
fn refused(args: &[&str]) -> String {
    let out = if args.first() == Some(&"run") {
        node(args)
    } else {
        sff_twin(args)
    };
    assert_eq!(out.status.code(), Some(2), "{args:?} must exit 2");
    assert!(out.stdout.is_empty(), "{args:?} printed a result");
    let err = String::from_utf8_lossy(&out.stderr).trim_end().to_string();
    assert_eq!(
        err.lines().count(),
        1,
        "{args:?}: one line expected, got {err:?}"
    );
    err
}

#[test]
fn bad_input_is_one_line_naming_parameter_range_and_value() {
    let e = refused(&["frequencies", "-p", "link.length:=-1"]);
    assert!(
        e.contains("link.length") && e.contains("> 0") && e.contains("-1"),
        "{e}"
    );
    let e = refused(&["frequencies", "-p", "joint.stiffness:=0"]);
    assert!(
        e.contains("joint.stiffness") && e.contains("> 0") && e.contains("0.0"),
        "{e}"
    );
    let e = refused(&["frequencies", "-p", "hub.inertia:=.nan"]);
    assert!(e.contains("hub.inertia") && e.contains("NaN"), "{e}");
    let e = refused(&["frequencies", "-p", "link.colour:=red"]);
    assert!(e.contains("link.colour"), "{e}");
    let e = refused(&["frequencies", "-p", "payload.mass"]);
    assert!(e.contains("payload.mass") && e.contains(":="), "{e}");
    let e = refused(&["frequencies", "--sweep", "0:5"]);
    assert!(e.contains("--sweep") && e.contains("0:5"), "{e}");
    let e = refused(&["frequencies", "--boundary", "clamped"]);
    assert!(e.contains("clamped") && e.contains("free-motor"), "{e}");
    let e = refused(&["frequencies", "--hub-speed", "1e9"]);
    assert!(e.contains("hub_speed") && e.contains("1000000000"), "{e}");
    let e = refused(&["frequencies", "--elements", "0", "--method", "fem"]);
    assert!(e.contains("model.elements"), "{e}");
}

#[test]
fn unknown_keys_in_a_file_are_errors() {
    let dir = std::env::temp_dir().join(format!("sff_twin_cli_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("bad.yaml");
    std::fs::write(
        &file,
        "sff_twin:\n  ros__parameters:\n    link:\n      lenght: 1.0\n",
    )
    .unwrap();
    let e = refused(&["frequencies", "--config", file.to_str().unwrap()]);
    assert!(e.contains("link.lenght"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

/// The model's limits are one set: `frequencies`, `simulate`, `identify` and the node (`run`)
/// give the same verdict on the same `model.elements` and `model.modes`, at and past both ends
/// (the limits are `MAX_ELEMENTS` and `MAX_MODES` of `sff_twin::model`).
#[test]
fn every_command_gives_the_same_verdict_on_the_model_limits() {
    use sff_twin::model::{MAX_ELEMENTS, MAX_MODES};
    let commands: [&[&str]; 4] = [
        &["frequencies", "--method", "fem"],
        &["simulate", "--duration", "0.01"],
        &["run"],
        &[
            "identify",
            "--data",
            "/nonexistent.csv",
            "--fit",
            "joint.stiffness",
        ],
    ];
    for (param, bad) in [
        ("model.elements", 0),
        ("model.elements", MAX_ELEMENTS + 1),
        ("model.modes", 0),
        ("model.modes", MAX_MODES + 1),
    ] {
        let set = format!("{param}:={bad}");
        let verdicts: Vec<String> = commands
            .iter()
            .map(|c| refused(&[c, &["-p", set.as_str()][..]].concat()))
            .collect();
        for v in &verdicts {
            assert!(v.contains(param) && v.contains(&bad.to_string()), "{v}");
            assert_eq!(v, &verdicts[0], "{set}: {verdicts:?}");
        }
    }
    // Past the reduced model's old, lower bound of 200 elements: accepted by every command
    // that builds a model.
    for c in &commands[..2] {
        let out = sff_twin(&[c, &["-p", "model.elements:=201"][..]].concat());
        assert!(
            out.status.success(),
            "{c:?} with 201 elements: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}
