//! `get_natural_frequencies`, called from a real rclpy client, answers exactly what the
//! offline command `sff_twin frequencies --json` prints for the same question: every
//! boundary (free motor, locked motor, locked hub), with and without in-plane softening,
//! at rest and rotating, and with `use_current_speed` (the hub speed at rest in torque mode,
//! the set-point in speed mode). Requests the model cannot answer (NaN or absurd speed,
//! unknown boundary or centrifugal model) get `success: false` with a reason, and the node
//! keeps serving.
//!
//! The CLI runs the model directly, without DDS, so it is the reference: a field order out
//! of step with the `.srv` (CDR is positional), a boundary or model code mapped to the wrong
//! case, the rotating and non-rotating lists swapped, a configured default ignored, or a
//! handler that dies on bad input all make a response differ from it or vanish.

mod common;

use common::{Bench, ensure_rclpy, floats, run_cli, secs};
use serde_json::{Value, json};

const BIN: &str = env!("CARGO_BIN_EXE_sff_twin");

/// Relative agreement asked of the service against the CLI: both run the same solver on the
/// same configuration, so only the text round trip of the numbers may differ (none at all
/// for shortest round-trip formatting).
const AGREEMENT: f64 = 1e-9;

/// Boundary codes of GetNaturalFrequencies.srv and the CLI's names for them.
const BOUNDARIES: &[(u8, &str)] = &[(0, "free-motor"), (1, "locked-motor"), (2, "locked-hub")];

/// The CLI's answer: `sff_twin frequencies --json` for one speed.
fn cli(hub_speed: f64, boundary: &str, softening: bool, modes: Option<u32>) -> Value {
    let speed = format!("{hub_speed:?}");
    let mut args = vec![
        "frequencies",
        "--json",
        "--hub-speed",
        &speed,
        "--boundary",
        boundary,
    ];
    if softening {
        args.push("--softening");
    }
    let n = modes.map(|m| m.to_string());
    if let Some(n) = &n {
        args.extend_from_slice(&["--modes", n]);
    }
    let out = run_cli(BIN, &args);
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("CLI JSON ({e}): {out}"))
}

fn assert_same(got: &[f64], want: &[f64], what: &str) {
    assert_eq!(
        got.len(),
        want.len(),
        "{what}: {got:?} vs CLI {want:?} (mode count)"
    );
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= AGREEMENT * w.abs().max(1.0),
            "{what}: mode {i}: service {g} vs CLI {w} (|Δ| = {:e})",
            (g - w).abs()
        );
    }
}

/// Checks one successful response against the CLI for `speed`, `boundary`, `softening`.
fn check_against_cli(
    resp: &Value,
    speed: f64,
    boundary: &str,
    softening: bool,
    modes: Option<u32>,
    what: &str,
) {
    assert_eq!(
        resp["success"], true,
        "{what}: refused: {}",
        resp["message"]
    );
    let rotating = cli(speed, boundary, softening, modes);
    let still = cli(0.0, boundary, softening, modes);
    assert_eq!(resp["hub_speed"].as_f64(), Some(speed), "{what}: hub_speed");
    assert_eq!(resp["stable"], rotating["stable"], "{what}: stable");
    assert_eq!(resp["model"], rotating["model"], "{what}: model");
    assert_same(
        &floats(&resp["frequencies_hz"], what),
        &floats(&rotating["frequencies_hz"], "CLI"),
        &format!("{what}: frequencies_hz"),
    );
    assert_same(
        &floats(&resp["nonrotating_frequencies_hz"], what),
        &floats(&still["frequencies_hz"], "CLI at rest"),
        &format!("{what}: nonrotating_frequencies_hz"),
    );
}

/// Calls `get_natural_frequencies` with `requests` from one fresh rclpy client; returns the
/// responses in order.
fn call(bench: &Bench, requests: &Value) -> Vec<Value> {
    let reqs = requests.to_string();
    let mut client = bench.peer(
        "call.py",
        &[
            "--service",
            "get_natural_frequencies",
            "--type",
            "sff_twin_msgs/srv/GetNaturalFrequencies",
            "--requests",
            &reqs,
            "--max-seconds",
            "150",
        ],
    );
    let responses: Vec<Value> = client
        .collect_until("done", secs(150.0))
        .into_iter()
        .filter(|e| e["event"] == "response")
        .map(|e| e["response"].clone())
        .collect();
    client.expect_success(secs(10.0));
    assert_eq!(
        responses.len(),
        requests.as_array().map_or(0, Vec::len),
        "one response per request"
    );
    responses
}

fn request(speed: f64, boundary: u8, model: u8, modes: u32) -> Value {
    json!({"hub_speed": speed, "use_current_speed": false, "boundary": boundary,
           "centrifugal_model": model, "num_modes": modes})
}

#[test]
fn service_matches_the_cli_for_every_boundary_and_model() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    // No deadman: the speed set-point below must hold while it is asked about.
    let mut twin = bench.node(BIN, &["run", "-p", "command.timeout_s:=0"]);

    // (speed, boundary, softening): every boundary, with and without softening, rotating.
    let mut cases = Vec::new();
    for &(code, name) in BOUNDARIES {
        for softening in [false, true] {
            for speed in [3.0, 12.5] {
                cases.push((speed, code, name, softening));
            }
        }
    }
    let mut requests: Vec<Value> = cases
        .iter()
        .map(|&(speed, code, _, softening)| request(speed, code, if softening { 2 } else { 1 }, 0))
        .collect();
    // MODEL_CONFIGURED follows model.softening (false by default), num_modes picks the count.
    requests.push(request(7.0, 0, 0, 0));
    requests.push(request(7.0, 2, 0, 6));
    // At rest in torque mode, the current hub speed.
    requests.push(
        json!({"hub_speed": 99.0, "use_current_speed": true, "boundary": 0,
                         "centrifugal_model": 1, "num_modes": 0}),
    );
    let responses = call(&bench, &Value::Array(requests));

    for (resp, &(speed, _, name, softening)) in responses.iter().zip(&cases) {
        let what = format!("{name} softening={softening} at {speed} rad/s");
        check_against_cli(resp, speed, name, softening, None, &what);
        let want = if softening {
            "stiffening+softening"
        } else {
            "stiffening"
        };
        assert_eq!(resp["model"], want, "{what}: model name");
    }
    let n = cases.len();
    check_against_cli(
        &responses[n],
        7.0,
        "free-motor",
        false,
        None,
        "MODEL_CONFIGURED",
    );
    check_against_cli(
        &responses[n + 1],
        7.0,
        "locked-hub",
        false,
        Some(6),
        "num_modes 6",
    );
    assert_eq!(
        floats(&responses[n + 1]["frequencies_hz"], "num_modes 6").len(),
        6,
        "num_modes 6 gives six modes"
    );
    let at_rest = &responses[n + 2];
    let rest_speed = at_rest["hub_speed"].as_f64().expect("hub_speed");
    assert!(
        rest_speed.abs() < 1e-6,
        "use_current_speed at rest in torque mode: the hub speed (about 0), not the 99 rad/s \
         in the request; got {rest_speed}"
    );
    check_against_cli(
        at_rest,
        rest_speed,
        "free-motor",
        false,
        None,
        "current speed at rest",
    );

    // Speed mode: the commanded speed is what use_current_speed means.
    let mut cmd = bench.peer(
        "pub.py",
        &[
            "--topic",
            "hub_speed_cmd",
            "--type",
            "std_msgs/msg/Float64",
            "--messages",
            r#"[{"data": 5.0}]"#,
            "--linger",
            "0.5",
        ],
    );
    cmd.expect_event("done", secs(40.0));
    cmd.expect_success(secs(10.0));
    let responses = call(
        &bench,
        &json!([
            {"hub_speed": -1.0, "use_current_speed": true, "boundary": 1,
             "centrifugal_model": 2, "num_modes": 0},
            // JSON has no NaN: the peer turns the string into the float.
            {"hub_speed": "NaN", "use_current_speed": false, "boundary": 0,
             "centrifugal_model": 1, "num_modes": 0},
            request(1e9, 0, 1, 0),
            request(1.0, 7, 1, 0),
            request(1.0, 0, 9, 0),
            request(4.0, 1, 1, 0),
        ]),
    );
    check_against_cli(
        &responses[0],
        5.0,
        "locked-motor",
        true,
        None,
        "current speed, speed mode",
    );
    for (resp, what, needle) in [
        (&responses[1], "NaN speed", "speed"),
        (&responses[2], "1e9 rad/s", "speed"),
        (&responses[3], "boundary 7", "boundary"),
        (&responses[4], "centrifugal_model 9", "centrifugal_model"),
    ] {
        assert_eq!(resp["success"], false, "{what} must be refused: {resp}");
        let message = resp["message"].as_str().unwrap_or_default();
        assert!(
            message.contains(needle),
            "{what}: the reason must name `{needle}`, got {message:?}"
        );
    }
    check_against_cli(
        &responses[5],
        4.0,
        "locked-motor",
        false,
        None,
        "after the refusals",
    );
    assert!(twin.is_running(), "the twin must survive bad requests");
}
