//! `natural_frequencies` follows the arm: a late subscriber gets the current message at once
//! (transient-local), and while the speed servo spins the hub up the message is re-published
//! whenever the hub speed has moved by more than `frequencies.republish_step` (0.1 rad/s by
//! default) since the last one, for exactly the speed the twin is at, with centrifugal
//! stiffening raising every frequency above its speed-0 value.
//!
//! The twin is paused and stepped in 0.1 s chunks with wall time in between, so what is
//! checked is the re-publication rule, not how soon a normal-priority task gets the CPU on a
//! loaded machine. A topic published once at start (or volatile), one that missed a speed
//! change or reported another speed, or one computed without the rotation fails here.

mod common;
mod node_support;

use common::{Bench, ensure_rclpy};
use node_support::*;
use serde_json::json;

/// `frequencies.republish_step` default (config/default.yaml) [rad/s].
const STEP: f64 = 0.1;
/// Chunks of 100 physics steps the hub is spun up in.
const CHUNKS: usize = 12;

#[test]
fn frequencies_are_latched_and_follow_the_hub_speed() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    // The speed command is held while the twin is stepped (no deadman for this test).
    let _twin = start_twin(&bench, &["-p", "command.timeout_s:=0.0"]);
    let mut steps = opening();
    steps.extend([
        spin(1.0),
        json!({"op": "subscribe", "topic": "/natural_frequencies",
               "type": "sff_twin_msgs/msg/NaturalFrequencies", "durability": "transient_local",
               "depth": 1}),
        json!({"op": "wait_topic", "topic": "/natural_frequencies", "count": 1, "timeout": 5.0}),
        json!({"op": "dump", "topic": "/natural_frequencies"}),
        pause(true),
        json!({"op": "publish", "topic": "/hub_speed_cmd", "type": "std_msgs/msg/Float64",
               "messages": [{"data": 5.0}, {"data": 5.0}, {"data": 5.0}], "period": 0.05}),
        spin(0.3),
    ]);
    // Spin up in chunks of 100 steps (0.1 s, the hub gaining at most ~0.4 rad/s each), with
    // wall time in between for the publisher, which looks at the hub speed every 50 ms.
    for _ in 0..CHUNKS {
        steps.push(step(100));
        steps.push(spin(0.4));
        steps.push(last("/joint_states"));
    }
    steps.push(json!({"op": "dump", "topic": "/natural_frequencies"}));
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
    assert!(top > 1.0, "hub never spun up: {speeds:?}");
    // Re-published after every chunk that moved the hub by more than the step since the last
    // message, with exactly the hub speed the twin stopped at (joint_states velocity[1]).
    let ends: Vec<f64> = messages(&ev, "/joint_states")
        .iter()
        .map(|m| num(&m["velocity"][1]))
        .collect();
    assert_eq!(ends.len(), CHUNKS);
    let mut published = 0.0;
    let mut due = 0;
    for h in &ends {
        if (h - published).abs() > STEP {
            due += 1;
            assert!(
                speeds.contains(h),
                "hub at {h} rad/s ({} from the last message) not re-published: {speeds:?}",
                h - published
            );
            published = *h;
        }
    }
    assert!(due >= 5, "the hub hardly moved: {ends:?}");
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
