//! A one-shot torque command from a fresh process reaches the twin.
//!
//! The topic path is measured and reported: a process that publishes one `torque_cmd` and
//! exits 0.1 s later, exactly what `ros2 topic pub --once` does, loses the sample whenever
//! RustDDS has not yet created its proxy for the new Fast DDS writer (ROS_INTERFACE.md, "Known
//! behaviour"). The assertion is on the dependable path: the `set_torque` service from a
//! fresh process must deliver every time, and its `duration` must end the torque one
//! `duration` of simulation time later.
//!
//! Delivery is seen where it matters, in the twin's output: `joint_states.effort[0]` is the
//! applied motor torque. A service that answers without applying the command, applies it to
//! the wrong joint, ignores `duration`, or needs the topic's discovery luck fails here.

mod common;

use std::time::{Duration, Instant};

use common::{Bench, Proc, ensure_rclpy, secs};
use serde_json::json;

const BIN: &str = env!("CARGO_BIN_EXE_sff_twin");

/// Fresh-process attempts on each path.
const TOPIC_TRIALS: usize = 20;
const SERVICE_TRIALS: usize = 5;
/// How long after the sender is done the torque must show in joint_states [s].
const ARRIVAL_WINDOW_S: f64 = 1.0;

/// Waits until the watcher reports `effort[0] == value`; returns that event.
fn wait_for_torque(watch: &mut Proc, value: f64, window: Duration) -> Option<serde_json::Value> {
    let deadline = Instant::now() + window;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return None;
        }
        let line = watch.next_line(left)?;
        let v: serde_json::Value =
            serde_json::from_str(&line).unwrap_or_else(|e| watch.fail(&format!("{e}: {line}")));
        if v["event"] == "error" {
            watch.fail(&format!("watcher failed: {}", v["reason"]));
        }
        if v["event"] == "change"
            && v["value"]
                .as_f64()
                .is_some_and(|x| (x - value).abs() < 1e-12)
        {
            return Some(v);
        }
    }
}

#[test]
fn one_shot_torque_reaches_the_twin() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let mut twin = bench.node(BIN, &["run"]);
    let mut watch = bench.peer("joint_watch.py", &["--max-seconds", "240"]);
    let first = watch.expect_event("first", secs(30.0));
    assert_eq!(
        first["names"],
        json!(["motor_joint", "hub_joint"]),
        "joint names"
    );
    assert_eq!(first["value"], 0.0, "no torque applied at start");

    // The topic path, as `ros2 topic pub --once torque_cmd std_msgs/msg/Float64 ...`.
    let mut delivered = 0;
    for k in 0..TOPIC_TRIALS {
        let value = 0.01 * (k + 1) as f64;
        let v = value.to_string();
        let mut shot = bench.peer("one_shot.py", &["--value", &v, "--max-seconds", "30"]);
        shot.expect_event("published", secs(30.0));
        shot.expect_success(secs(10.0));
        if wait_for_torque(&mut watch, value, secs(ARRIVAL_WINDOW_S)).is_some() {
            delivered += 1;
        }
    }
    let percent = 100.0 * delivered as f64 / TOPIC_TRIALS as f64;
    eprintln!(
        "one-shot torque_cmd from a fresh process (publish, 0.1 s, exit): \
         {delivered}/{TOPIC_TRIALS} delivered ({percent:.0} %)"
    );

    // The dependable path: set_torque from a fresh process, every time.
    for k in 0..SERVICE_TRIALS {
        let value = -0.1 * (k + 1) as f64;
        let req = json!([{"torque": value, "duration": 0.0}]).to_string();
        let mut call = bench.peer(
            "call.py",
            &[
                "--service",
                "set_torque",
                "--type",
                "sff_twin_msgs/srv/SetTorque",
                "--requests",
                &req,
                "--max-seconds",
                "40",
            ],
        );
        let resp = call.expect_event("response", secs(40.0));
        call.expect_success(secs(10.0));
        assert_eq!(
            resp["response"]["success"], true,
            "set_torque {value}: {resp}"
        );
        assert!(
            wait_for_torque(&mut watch, value, secs(ARRIVAL_WINDOW_S)).is_some(),
            "set_torque {value} (trial {k}) answered but never applied"
        );
    }

    // `duration`: held for 0.3 s of simulation time, then 0.
    let req = json!([{"torque": 0.25, "duration": 0.3}]).to_string();
    let mut call = bench.peer(
        "call.py",
        &[
            "--service",
            "set_torque",
            "--type",
            "sff_twin_msgs/srv/SetTorque",
            "--requests",
            &req,
        ],
    );
    let resp = call.expect_event("response", secs(40.0));
    call.expect_success(secs(10.0));
    assert_eq!(resp["response"]["success"], true, "{resp}");
    let on = wait_for_torque(&mut watch, 0.25, secs(ARRIVAL_WINDOW_S))
        .unwrap_or_else(|| watch.fail("set_torque 0.25 for 0.3 s never applied"));
    let off = wait_for_torque(&mut watch, 0.0, secs(2.0))
        .unwrap_or_else(|| watch.fail("the torque did not return to 0 after its duration"));
    let held = off["stamp"].as_f64().expect("stamp") - on["stamp"].as_f64().expect("stamp");
    // The stamps are 5 ms apart at 200 Hz: the end shows within one publish period.
    assert!(
        (held - 0.3).abs() <= 0.0051,
        "torque held {held} s of simulation time, asked 0.3 s"
    );
    assert!(twin.is_running(), "the twin must still run");
}
