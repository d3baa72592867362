//! Shadow mode (`twin.mode:=shadow`) as its users meet it over rclpy.
//!
//! - `examples/shadow.py` against two nodes: `/arm`, a twin in simulate mode played as the
//!   real arm with a payload of 0.55 kg the shadow is not told and its default (noisy,
//!   quantized) encoders; `/shadow`, the default arm in shadow mode, fed by the example's
//!   relay of the arm's encoder readings, stamped as a driver does, by the wall clock
//!   (seconds since 1970) at the arm's sample instants. Over 60 s the shadow's published tip deflection has
//!   an RMS error under 10 % of the true RMS after the first second, the truth lies within
//!   3 standard deviations in at least 95 % of the samples, no mismatch is reported and the
//!   1 kHz loop does not overrun with the filter in it (an overrun counts against the filter
//!   unless the loop was woken a period late in that report's interval, a stall of the
//!   machine, which makes the arm's plain loop beside it overrun too); then the
//!   arm's payload is set to 1.0 kg live and the shadow reports the mismatch, on `estimate`
//!   and on `/diagnostics`, within 1 s.
//! - Bad measurements from a scripted peer stamping as a driver does, from the wall clock
//!   (seconds since 1970): a NaN reading, a repeated stamp, a stamp far in the past; each is
//!   refused and counted on `/diagnostics`, a late one inside the history is used, the
//!   estimate goes on, is published at the arm's 200 Hz instants to the nanosecond, and
//!   nothing published is non-finite. Before the first measurement `/diagnostics` says it
//!   waits for one; pause and step refuse with the reason.

mod common;
mod node_support;

use std::path::Path;

use common::{Bench, Proc, ensure_rclpy, secs};
use node_support::*;
use serde_json::{Value, json};

#[test]
fn the_shadow_follows_the_arm_and_reports_a_payload_change_within_a_second() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let python = rclpy.python.clone();
    let bench = Bench::new(rclpy);
    let _arm = start_twin(&bench, &["--namespace", "/arm", "-p", "payload.mass:=0.55"]);
    let _shadow = start_twin(
        &bench,
        &["--namespace", "/shadow", "-p", "twin.mode:=shadow"],
    );
    let png =
        Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("shadow_{}.png", std::process::id()));
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/shadow.py");
    let (script, png_arg) = (script.to_string_lossy(), png.to_string_lossy());
    let args = [
        "-u",
        script.as_ref(),
        "--json",
        "--follow",
        "60",
        "--out",
        png_arg.as_ref(),
    ];
    let mut p: Proc = bench.spawn("shadow.py", &python, &args, &[]);
    let v = p.next_json(secs(150.0));
    p.expect_success(secs(20.0));
    eprintln!("{v}");
    let share = num(&v["rms_error_share"]);
    assert!(share < 0.10, "RMS error {} of the true RMS: {v}", share);
    assert!(num(&v["true_rms_m"]) > 0.01, "the arm hardly moved: {v}");
    assert!(num(&v["within_3_std_share"]) >= 0.95, "{v}");
    assert_eq!(v["tip_deflection_is_the_estimate"], true, "{v}");
    assert!(
        num(&v["samples"]) > 0.9 * 59.0 * 200.0,
        "estimates missing: {v}"
    );
    assert_eq!(v["false_mismatch_estimates"], 0, "{v}");
    assert_eq!(v["false_mismatch_diagnostics"], 0, "{v}");
    // A stall of the machine wakes the loop late and makes it overrun, the arm's plain loop
    // beside it too (the two counts are printed); the filter's own work must make it overrun
    // never: no overrun in a report interval whose worst wake-up was under a period.
    assert_eq!(
        v["shadow_overruns_without_stall"], 0,
        "physics overruns with the filter: {v}"
    );
    let by_estimate = num(&v["mismatch_after_s_estimate"]);
    let by_diagnostics = num(&v["mismatch_after_s_diagnostics"]);
    assert!(by_estimate < 1.0 && by_diagnostics < 1.0, "{v}");
    assert!(
        v["mismatch_message"]
            .as_str()
            .is_some_and(|m| m.starts_with("mismatch:")),
        "{v}"
    );
    let size = std::fs::metadata(&png).map(|m| m.len()).unwrap_or(0);
    assert!(size > 10_000, "plot {} has {size} bytes", png.display());
}

/// A header stamp in ns, exact (an `f64` of seconds resolves 0.24 µs at the present epoch).
fn stamp_ns(msg: &Value) -> i64 {
    let s = &msg["header"]["stamp"];
    s["sec"].as_i64().expect("sec") * 1_000_000_000 + s["nanosec"].as_i64().expect("nanosec")
}

/// A `measured/joint_states` message stamped `ns` ns after the first (the peer adds the wall
/// clock) with these positions.
fn measured(ns: i64, positions: [Value; 2]) -> Value {
    json!({
        "header": {"stamp": {
            "sec": ns.div_euclid(1_000_000_000),
            "nanosec": ns.rem_euclid(1_000_000_000),
        }},
        "name": ["motor_joint", "hub_joint"],
        "position": positions,
    })
}

#[test]
fn bad_measurements_are_refused_and_counted_and_the_estimate_goes_on() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let _shadow = start_twin(&bench, &["-p", "twin.mode:=shadow"]);
    // 1 s of an arm at rest at 200 Hz stamped from the wall clock, with a NaN reading at
    // 0.25 s, a repeat of the 0.295 s stamp, a stamp 5 s before the first (a clock jump,
    // refused) and a reading 15 ms late (inside the 0.1 s history: used).
    let mut msgs = Vec::new();
    for k in 0..200 {
        let t = 5_000_000 * k;
        msgs.push(measured(
            t,
            if k == 50 {
                [json!("NaN"), json!(0.0)]
            } else {
                [json!(0.0), json!(0.0)]
            },
        ));
        match k {
            59 => msgs.push(measured(t, [json!(0.0), json!(0.0)])),
            70 => msgs.push(measured(-5_000_000_000, [json!(0.0), json!(0.0)])),
            80 => msgs.push(measured(t - 14_000_000, [json!(0.0), json!(0.0)])),
            _ => {}
        }
    }
    let steps = vec![
        subscribe("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray"),
        subscribe("/estimate", "sff_twin_msgs/msg/Estimate"),
        subscribe("/joint_states", "sensor_msgs/msg/JointState"),
        json!({"op": "wait_service", "name": "/pause", "type": "std_srvs/srv/SetBool", "timeout": 30.0}),
        json!({"op": "wait_topic", "topic": "/diagnostics", "count": 1, "timeout": 30.0}),
        json!({"op": "dump", "topic": "/diagnostics"}),
        pause(true),
        step(10),
        json!({"op": "publish", "topic": "/measured/joint_states",
               "type": "sensor_msgs/msg/JointState", "messages": msgs, "period": 0.005,
               "reliability": "best_effort", "stamps_from_wall_clock": true}),
        spin(1.5),
        json!({"op": "dump", "topic": "/estimate"}),
        json!({"op": "dump", "topic": "/joint_states"}),
        json!({"op": "dump", "topic": "/diagnostics"}),
    ];
    let events = session(&bench, &steps, 90.0);
    let waiting = dump(&events, "/diagnostics", 0);
    let first = waiting.last().expect("a /diagnostics report");
    assert_eq!(first["status"][0]["level"], json!([1]), "{first}");
    assert!(
        first["status"][0]["message"]
            .as_str()
            .is_some_and(|m| m.contains("waiting for the first measurement")),
        "{first}"
    );
    for (name, reply) in [
        ("/pause", replies(&events, "/pause")[0]),
        ("/step", replies(&events, "/step")[0]),
    ] {
        assert_eq!(reply["success"], false, "{name}: {reply}");
        assert!(
            reply["message"]
                .as_str()
                .is_some_and(|m| m.contains("shadow")),
            "{name}: {reply}"
        );
    }
    let first = events
        .iter()
        .find(|e| e["event"] == "published")
        .and_then(|e| e["wall_clock_ns"].as_i64())
        .expect("the wall clock of the first stamp");
    let estimates = dump(&events, "/estimate", 0);
    assert!(estimates.len() > 100, "{} estimates", estimates.len());
    // Published on the arm's clock to the nanosecond: once a 5 ms period, on the 1 ms physics
    // grid from the first stamp, past every measurement; while the readings come in order,
    // at the instants of the arm's 200 Hz samples (after a refused or missing one, at the
    // first step of the filter past the instant).
    let stamps: Vec<i64> = estimates.iter().map(|m| stamp_ns(m) - first).collect();
    let periods: Vec<i64> = stamps.iter().map(|s| s.div_euclid(5_000_000)).collect();
    assert!(periods.windows(2).all(|w| w[1] > w[0]), "{stamps:?}");
    assert!(
        stamps.iter().all(|s| s % 1_000_000 == 0),
        "off the physics grid: {stamps:?}"
    );
    let in_order: Vec<i64> = (0..50).map(|k| k * 5_000_000).collect();
    assert_eq!(stamps[..50], in_order[..], "{stamps:?}");
    assert!(*stamps.last().unwrap() >= 995_000_000, "{stamps:?}");
    let states = dump(&events, "/joint_states", 0);
    let state_stamps: Vec<i64> = states.iter().map(|m| stamp_ns(m) - first).collect();
    assert_eq!(state_stamps[..50], in_order[..], "{state_stamps:?}");
    for m in &estimates {
        for key in [
            "motor_angle",
            "hub_angle",
            "tip_deflection",
            "tip_deflection_std",
            "hub_angle_std",
            "window_nis",
        ] {
            assert!(num(&m[key]).is_finite(), "{key} in {m}");
        }
        assert!(num(&m["hub_angle_std"]) > 0.0, "{m}");
    }
    assert!(states.iter().all(|m| {
        m["position"]
            .as_array()
            .is_some_and(|p| p.iter().all(|v| num(v).is_finite()))
    }));
    let last = dump(&events, "/diagnostics", 1);
    let d = last
        .last()
        .expect("a /diagnostics report after the measurements");
    let count = |k: &str| diag(d, k).parse::<u64>().unwrap();
    assert_eq!(count("refused_non_finite"), 1, "{d}");
    assert_eq!(count("refused_stale_or_out_of_order"), 1, "{d}");
    assert_eq!(count("refused_clock_jump"), 1, "{d}");
    assert!(count("measurements_late") >= 1, "{d}");
    assert!(count("measurements_used") >= 195, "{d}");
    assert_eq!(count("measurements_received"), 203, "{d}");
    assert_eq!(diag(d, "twin_mode"), "shadow");
    assert_eq!(diag(d, "agreement"), "consistent", "{d}");
}
