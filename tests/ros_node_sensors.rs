//! The `sensors` topic as a ROS user meets it: a real rclpy subscriber receives
//! `sff_twin_msgs/msg/Sensors` at the publish rate, stamped with the simulation time of the
//! publish instants, in the link frame. With the encoders' noise and quantization at 0 their
//! readings are exactly the `joint_states` positions of the same stamp; a live
//! `sensors.motor_angle.noise_std` then shows as the spread of the motor encoder about them
//! (within a χ² bound) while the hub encoder stays exact.
//!
//! A topic published at another rate or off the publish instants, a reading paired with
//! another instant's state, a live noise parameter the loop ignores, or noise leaking into a
//! sensor it was not set for fails here. (That the topic has one type in the graph is
//! `tests/ros_graph.rs`'s contract.)

mod common;
mod node_support;

use common::{Bench, ensure_rclpy};
use node_support::*;
use serde_json::{Value, json};

/// The default publish period [s].
const PERIOD: f64 = 0.005;
/// The live noise set on the motor encoder [rad].
const SIGMA: f64 = 0.01;

/// The `joint_states` of each stamp, by stamp in ns.
fn by_stamp<'a>(msgs: &[&'a Value]) -> std::collections::BTreeMap<i64, &'a Value> {
    msgs.iter()
        .map(|m| ((stamp(m) * 1e9).round() as i64, *m))
        .collect()
}

/// The (sensors, joint_states) pairs of equal stamps.
fn pairs<'a>(sensors: &[&'a Value], states: &[&'a Value]) -> Vec<(&'a Value, &'a Value)> {
    let states = by_stamp(states);
    sensors
        .iter()
        .filter_map(|s| {
            states
                .get(&((stamp(s) * 1e9).round() as i64))
                .map(|j| (*s, *j))
        })
        .collect()
}

#[test]
fn sensors_arrive_at_the_publish_rate_and_read_the_joint_states_of_their_stamp() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let mut args = vec![];
    for encoder in ["motor_angle", "hub_angle"] {
        for field in ["noise_std", "resolution"] {
            args.push("-p".to_string());
            args.push(format!("sensors.{encoder}.{field}:=0.0"));
        }
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let _twin = start_twin(&bench, &args);
    let mut steps = opening();
    steps.extend([
        subscribe("/sensors", "sff_twin_msgs/msg/Sensors"),
        json!({"op": "wait_topic", "topic": "/sensors", "count": 5, "timeout": 30.0}),
        call(
            "/set_torque",
            "sff_twin_msgs/srv/SetTorque",
            json!({"torque": 0.2, "duration": 0.0}),
        ),
        spin(0.3),
        json!({"op": "dump", "topic": "/sensors"}),
        json!({"op": "dump", "topic": "/joint_states"}),
        spin(2.0),
        json!({"op": "dump", "topic": "/sensors"}),
        json!({"op": "dump", "topic": "/joint_states"}),
        json!({"op": "params_set", "values": {"sensors.motor_angle.noise_std": SIGMA}}),
        spin(0.3),
        json!({"op": "dump", "topic": "/sensors"}),
        json!({"op": "dump", "topic": "/joint_states"}),
        spin(1.5),
        json!({"op": "dump", "topic": "/sensors"}),
        json!({"op": "dump", "topic": "/joint_states"}),
    ]);
    let ev = session(&bench, &steps, 90.0);

    // The rate: over the 2 s window, one message per publish instant of simulation time, on
    // the instants' grid (reception gaps of a loaded machine allowed, but few).
    let sensors = dump(&ev, "/sensors", 1);
    let states = dump(&ev, "/joint_states", 1);
    let stamps: Vec<f64> = sensors.iter().map(|&m| stamp(m)).collect();
    let span = stamps.last().unwrap() - stamps[0];
    let expected = span / PERIOD + 1.0;
    eprintln!(
        "sensors: {} messages over {span:.3} s of simulation time ({:.1} Hz), {expected:.0} \
         publish instants",
        sensors.len(),
        (sensors.len() as f64 - 1.0) / span
    );
    assert!(span > 1.5, "{span} s");
    assert!(
        sensors.len() as f64 >= 0.9 * expected,
        "{} of {expected}",
        sensors.len()
    );
    for w in stamps.windows(2) {
        let gap = (w[1] - w[0]) / PERIOD;
        assert!(
            gap > 0.5 && (gap - gap.round()).abs() < 1e-3,
            "stamps {} and {} are not publish instants apart",
            w[0],
            w[1]
        );
    }
    assert!(sensors.iter().all(|m| m["header"]["frame_id"] == "link"));

    // Exact encoders: the joint_states positions of the same stamp, bit for bit.
    let matched = pairs(&sensors, &states);
    assert!(
        matched.len() as f64 >= 0.8 * expected,
        "{} pairs",
        matched.len()
    );
    for (s, j) in &matched {
        assert_eq!(num(&s["motor_angle"]), num(&j["position"][0]), "{s} {j}");
        assert_eq!(num(&s["hub_angle"]), num(&j["position"][1]), "{s} {j}");
    }
    let (first, last) = (matched[0].1, matched[matched.len() - 1].1);
    assert!(
        num(&last["position"][1]) > num(&first["position"][1]) + 0.05,
        "the held torque turns the arm"
    );
    for m in &sensors {
        for f in [
            "root_moment",
            "tip_acceleration_tangential",
            "tip_acceleration_normal",
        ] {
            assert!(num(&m[f]).is_finite(), "{f}: {m}");
        }
    }

    // Live noise on the motor encoder: its spread about the state, the hub encoder exact.
    let set = ev.iter().find(|e| e["event"] == "set").expect("set event");
    assert_eq!(
        set["results"]["sensors.motor_angle.noise_std"]["successful"], true,
        "{set}"
    );
    let noisy = pairs(&dump(&ev, "/sensors", 3), &dump(&ev, "/joint_states", 3));
    let n = noisy.len() as f64;
    assert!(n > 100.0, "{n} pairs");
    let e: Vec<f64> = noisy
        .iter()
        .map(|(s, j)| num(&s["motor_angle"]) - num(&j["position"][0]))
        .collect();
    let mean = e.iter().sum::<f64>() / n;
    let var = e.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    // (n − 1) s²/σ² is χ² with n − 1 degrees of freedom: within six of its spreads.
    let bound = 6.0 * (2.0 / (n - 1.0)).sqrt();
    eprintln!(
        "live noise: std {:.5} rad over {n} samples (σ {SIGMA})",
        var.sqrt()
    );
    assert!(
        (var / (SIGMA * SIGMA) - 1.0).abs() < bound,
        "std {}",
        var.sqrt()
    );
    assert!(mean.abs() < 6.0 * SIGMA / n.sqrt(), "mean {mean}");
    for (s, j) in &noisy {
        assert_eq!(num(&s["hub_angle"]), num(&j["position"][1]), "{s} {j}");
    }
}
