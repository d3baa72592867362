//! `pause`, `step` and `reset` do what ROS_INTERFACE.md says, seen from a real rclpy client:
//! `step` is refused while running; while paused simulation time stands still and `step n`
//! advances it by exactly `n` physics steps (1 ms each by default), the answer and the
//! published stamps agreeing; `reset` brings every angle and rate back to 0 and clears the
//! command while time keeps increasing; `/clock` never goes backwards.
//!
//! A loop that kept stepping while paused, lost or doubled a step, restarted time on reset, or
//! stamped with the wall clock would fail one of these equalities.

mod common;
mod node_support;

use common::{Bench, ensure_rclpy};
use node_support::*;
use serde_json::json;

/// One physics step at the default `sim.physics_rate_hz` of 1000 Hz [s].
const H: f64 = 1e-3;
/// Stamps are integer nanoseconds; sums of 1 ms steps agree to well below a microsecond.
const TIME_TOL: f64 = 1e-6;

#[test]
fn pause_step_and_reset_follow_the_contract() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let _twin = start_twin(&bench, &["-p", "sim.publish_clock:=true"]);
    let mut steps = opening();
    steps.extend([
        subscribe("/clock", "rosgraph_msgs/msg/Clock"),
        step(10),
        pause(true),
        spin(0.3),
        last("/clock"),
        spin(0.3),
        last("/clock"),
        step(250),
        spin(0.3),
        last("/joint_states"),
        call(
            "/set_torque",
            "sff_twin_msgs/srv/SetTorque",
            json!({"torque": 1.0, "duration": 0.0}),
        ),
        step(100),
        spin(0.3),
        last("/joint_states"),
        call("/reset", "std_srvs/srv/Trigger", json!({})),
        step(1),
        spin(0.3),
        last("/joint_states"),
        pause(false),
        spin(1.0),
        json!({"op": "dump", "topic": "/clock"}),
    ]);
    let ev = session(&bench, &steps, 60.0);

    let step_replies = replies(&ev, "/step");
    assert_eq!(step_replies[0]["success"], false, "step while running");
    assert!(
        step_replies[0]["message"]
            .as_str()
            .unwrap()
            .contains("paused"),
        "{}",
        step_replies[0]
    );

    // Paused: the clock stands still.
    let clocks = messages(&ev, "/clock");
    let c = |m: &serde_json::Value| num(&m["clock"]["sec"]) + num(&m["clock"]["nanosec"]) * 1e-9;
    let t_pause = c(clocks[0]);
    assert_eq!(c(clocks[1]), t_pause, "time moved while paused");

    // step 250: exactly 0.25 s, and the published state carries that stamp.
    let after = num(&step_replies[1]["sim_time"]);
    assert!(step_replies[1]["success"].as_bool().unwrap());
    assert!(
        (after - t_pause - 250.0 * H).abs() < TIME_TOL,
        "{t_pause} -> {after}"
    );
    let js = messages(&ev, "/joint_states");
    assert!((stamp(js[0]) - after).abs() < TIME_TOL);

    // A held torque moves the arm over 100 steps.
    let moved = num(&js[1]["velocity"][0]);
    assert!(moved > 0.0, "motor rate after 1 N·m for 0.1 s: {moved}");
    assert_eq!(num(&js[1]["effort"][0]), 1.0);

    // Reset: at rest, command cleared, time still increasing.
    let reset = replies(&ev, "/reset");
    assert_eq!(reset[0]["success"], true);
    let r = js[2];
    for key in ["position", "velocity"] {
        for v in r[key].as_array().unwrap() {
            assert_eq!(num(v), 0.0, "{key} after reset: {r}");
        }
    }
    assert_eq!(num(&r["effort"][0]), 0.0, "command not cleared");
    let t_reset = num(&step_replies[3]["sim_time"]);
    assert!(t_reset > num(&step_replies[2]["sim_time"]));
    assert!((t_reset - num(&step_replies[2]["sim_time"]) - H).abs() < TIME_TOL);

    // /clock monotonic over the whole run, and running again after resume.
    let all = dump(&ev, "/clock", 0);
    let times: Vec<f64> = all.iter().map(|m| c(m)).collect();
    assert!(times.len() > 50, "{} clock messages", times.len());
    assert!(times.windows(2).all(|w| w[1] >= w[0]), "clock went back");
    assert!(
        times.last().unwrap() - t_reset > 0.5,
        "not running after resume"
    );
}
