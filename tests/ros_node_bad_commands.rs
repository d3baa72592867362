//! Bad commands never reach the model, and a silent controller is caught by the deadman.
//!
//! NaN and ±inf torques (topic and `set_torque`), a NaN speed set-point and `effort` arrays of
//! the wrong length are ignored: the previous valid command keeps acting, the state stays
//! finite, and every rejection is counted in `/diagnostics`. Then, running in real time, a
//! single torque command is followed by silence: after `command.timeout_s` (0.5 s of
//! simulation time by default) the applied torque is back to 0 and `/diagnostics` says so.
//! A command path that let NaN through would poison the state (NaN in joint_states); one that
//! forgot to count would show zero rejections; a missing deadman would keep the torque.

mod common;
mod node_support;

use common::{Bench, ensure_rclpy};
use node_support::*;
use serde_json::json;

/// `command.timeout_s` default (config/default.yaml) [s].
const TIMEOUT_S: f64 = 0.5;

fn torque_msgs(values: &[&str]) -> serde_json::Value {
    json!(
        values
            .iter()
            .map(|v| json!({"data": v}))
            .collect::<Vec<_>>()
    )
}

#[test]
fn non_finite_and_wrong_length_commands_are_refused_and_counted() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let _twin = start_twin(&bench, &[]);
    let mut steps = opening();
    steps.extend([
        pause(true),
        json!({"op": "publish", "topic": "/torque_cmd", "type": "std_msgs/msg/Float64",
               "messages": [{"data": 0.1}, {"data": 0.1}, {"data": 0.1}], "period": 0.05}),
        spin(0.3),
        step(20),
        spin(0.3),
        last("/joint_states"),
        json!({"op": "publish", "topic": "/torque_cmd", "type": "std_msgs/msg/Float64",
               "messages": torque_msgs(&["NaN", "inf", "-inf"]), "period": 0.05}),
        json!({"op": "publish", "topic": "/hub_speed_cmd", "type": "std_msgs/msg/Float64",
               "messages": torque_msgs(&["NaN"]), "period": 0.05}),
        json!({"op": "publish", "topic": "/effort_controller/commands",
               "type": "std_msgs/msg/Float64MultiArray",
               "messages": [{"data": [0.3, 0.4]}, {"data": []}], "period": 0.05}),
        call(
            "/set_torque",
            "sff_twin_msgs/srv/SetTorque",
            json!({"torque": "NaN", "duration": 1.0}),
        ),
        spin(0.5),
        step(20),
        spin(1.5),
        last("/joint_states"),
        last("/diagnostics"),
    ]);
    let ev = session(&bench, &steps, 60.0);
    let js = messages(&ev, "/joint_states");
    let (before, after) = (js[0], js[1]);
    assert_eq!(num(&before["effort"][0]), 0.1);
    // The valid 0.1 N·m still acts: no bad command replaced it, and the state is finite.
    assert_eq!(num(&after["effort"][0]), 0.1, "{after}");
    for key in ["position", "velocity", "effort"] {
        for v in after[key].as_array().unwrap() {
            assert!(v.as_f64().is_some_and(f64::is_finite), "{key}: {after}");
        }
    }
    assert!(num(&after["velocity"][0]) > num(&before["velocity"][0]));
    let st = replies(&ev, "/set_torque");
    assert_eq!(st[0]["success"], false);
    assert!(
        st[0]["message"].as_str().unwrap().contains("finite"),
        "{}",
        st[0]
    );

    let d = messages(&ev, "/diagnostics")[0];
    // 3 on torque_cmd + 1 on hub_speed_cmd + 1 through set_torque.
    assert_eq!(diag(d, "rejected_non_finite"), "5", "{d}");
    assert_eq!(diag(d, "rejected_wrong_length"), "2", "{d}");
    assert_eq!(diag(d, "rejected_commands"), "7", "{d}");
}

#[test]
fn deadman_returns_the_torque_to_zero_after_the_timeout() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let _twin = start_twin(&bench, &[]);
    let mut steps = opening();
    steps.extend([
        json!({"op": "publish", "topic": "/torque_cmd", "type": "std_msgs/msg/Float64",
               "messages": [{"data": 0.05}], "settle": 1.0}),
        json!({"op": "until", "topic": "/joint_states", "field": "effort", "index": 0,
               "equals": 0.05, "tol": 0.0, "timeout": 10.0}),
        json!({"op": "until", "topic": "/joint_states", "field": "effort", "index": 0,
               "equals": 0.0, "tol": 0.0, "timeout": 10.0}),
        spin(1.5),
        last("/diagnostics"),
        json!({"op": "dump", "topic": "/joint_states"}),
    ]);
    let ev = session(&bench, &steps, 60.0);
    let js = dump(&ev, "/joint_states", 0);
    let effort = |m: &serde_json::Value| num(&m["effort"][0]);
    let first_on = js
        .iter()
        .position(|m| effort(m) == 0.05)
        .expect("a sample with the torque");
    let first_off = first_on
        + js[first_on..]
            .iter()
            .position(|m| effort(m) == 0.0)
            .expect("a sample after the timeout");
    assert!(
        js[first_on..first_off].iter().all(|m| effort(m) == 0.05),
        "torque changed before the timeout"
    );
    // Samples come every 5 ms of simulation time: the first with the torque is within one
    // period after it took effect, the first without it within one after the timeout.
    let held = stamp(js[first_off]) - stamp(js[first_on]);
    assert!(
        (held - TIMEOUT_S).abs() <= 0.0051,
        "torque held {held} s of simulation time, timeout {TIMEOUT_S} s"
    );
    let d = messages(&ev, "/diagnostics")[0];
    assert_eq!(diag(d, "deadman"), "active", "{d}");
    assert_eq!(diag(d, "deadman_trips"), "1", "{d}");
    // `level` is a ROS byte: rclpy hands it over as one-element bytes.
    assert_eq!(d["status"][0]["level"], json!([1]), "WARN level: {d}");
}
