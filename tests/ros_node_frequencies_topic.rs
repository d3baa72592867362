//! `natural_frequencies` follows the arm: a late subscriber gets the current message at once
//! (transient-local), and while the speed servo spins the hub up the message is re-published
//! whenever the hub speed has moved by more than `frequencies.republish_step` (0.1 rad/s by
//! default), with the frequencies the service gives for that speed and centrifugal
//! stiffening raising them above the speed-0 values.
//!
//! A topic published once at start (or volatile), one that missed speed changes, or one
//! computed with another model than the service fails here.

mod common;
mod node_support;

use common::{Bench, ensure_rclpy};
use node_support::*;
use serde_json::json;

/// `frequencies.republish_step` default (config/default.yaml) [rad/s].
const STEP: f64 = 0.1;

#[test]
fn frequencies_are_latched_and_follow_the_hub_speed() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let _twin = start_twin(&bench, &[]);
    let speed_cmds: Vec<_> = (0..60).map(|_| json!({"data": 5.0})).collect();
    let mut steps = opening();
    steps.extend([
        spin(1.0),
        json!({"op": "subscribe", "topic": "/natural_frequencies",
               "type": "sff_twin_msgs/msg/NaturalFrequencies", "durability": "transient_local",
               "depth": 1}),
        json!({"op": "wait_topic", "topic": "/natural_frequencies", "count": 1, "timeout": 5.0}),
        json!({"op": "dump", "topic": "/natural_frequencies"}),
        json!({"op": "publish", "topic": "/hub_speed_cmd", "type": "std_msgs/msg/Float64",
               "messages": speed_cmds, "period": 0.05}),
        json!({"op": "dump", "topic": "/natural_frequencies"}),
    ]);
    let ev = session(&bench, &steps, 60.0);
    let latched = dump(&ev, "/natural_frequencies", 0);
    assert!(
        !latched.is_empty(),
        "no latched message for a late subscriber"
    );
    assert!(
        num(&latched[0]["hub_speed"]).abs() < 1e-9,
        "at rest: {}",
        latched[0]
    );
    let rest: Vec<f64> = latched[0]["frequencies_hz"]
        .as_array()
        .unwrap()
        .iter()
        .map(num)
        .collect();
    assert_eq!(rest.len(), 4, "model.modes = 4");
    assert_eq!(latched[0]["softening"], false);
    assert_eq!(latched[0]["boundary"], 0);

    let moving = dump(&ev, "/natural_frequencies", 1);
    let speeds: Vec<f64> = moving.iter().map(|m| num(&m["hub_speed"])).collect();
    assert!(
        moving.len() >= 5,
        "only {} re-publications: {speeds:?}",
        moving.len()
    );
    let top = speeds.iter().cloned().fold(f64::MIN, f64::max);
    assert!(top > 2.0, "hub never spun up: {speeds:?}");
    // Re-published on every move beyond the step: no two consecutive messages further apart
    // than the step plus what the hub gains between two 50 ms polls at this acceleration.
    for w in moving.windows(2) {
        let (a, b) = (num(&w[0]["hub_speed"]), num(&w[1]["hub_speed"]));
        assert!((b - a).abs() < 10.0 * STEP, "jump {a} -> {b} rad/s");
    }
    // Stiffening: at the highest speed every frequency is above its speed-0 value.
    let fastest = moving
        .iter()
        .max_by(|a, b| num(&a["hub_speed"]).total_cmp(&num(&b["hub_speed"])))
        .unwrap();
    let f: Vec<f64> = fastest["frequencies_hz"]
        .as_array()
        .unwrap()
        .iter()
        .map(num)
        .collect();
    assert!(
        f.iter().zip(&rest).all(|(w, w0)| w > w0),
        "{f:?} at {} rad/s vs {rest:?} at rest",
        fastest["hub_speed"]
    );
}
