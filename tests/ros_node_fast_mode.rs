//! `sim.clock_mode: fast` runs the twin many times faster than real time and says where
//! simulation time is on `/clock`; with a real-time factor it keeps that ratio.
//!
//! The loop paces itself against the wall clock only in `realtime`; a loop that still slept
//! per step in `fast` mode, ignored the factor, or did not publish `/clock` (so that a
//! `use_sim_time` consumer could not follow) fails here. The numbers are wall-clock ratios on
//! a shared 2-core machine, so the bounds leave room for its noise.

mod common;
mod node_support;

use common::{Bench, ensure_rclpy};
use node_support::*;
use serde_json::json;

/// Simulation time and wall time between two reads of the latest `/clock`, 3 s apart, and
/// the number of `/clock` messages received.
///
/// The subscription keeps only the newest message (reliable, depth 1), so what is read is
/// current, not a backlog a loaded subscriber is still working through.
fn run(args: &[&str]) -> (f64, f64, usize) {
    let Some(rclpy) = ensure_rclpy() else {
        return (f64::NAN, f64::NAN, 0);
    };
    let bench = Bench::new(rclpy);
    let _twin = start_twin(&bench, args);
    let steps = vec![
        json!({"op": "subscribe", "topic": "/clock", "type": "rosgraph_msgs/msg/Clock",
               "reliability": "reliable", "depth": 1}),
        json!({"op": "wait_topic", "topic": "/clock", "count": 5, "timeout": 30.0}),
        spin(0.5),
        last("/clock"),
        spin(3.0),
        last("/clock"),
        json!({"op": "dump", "topic": "/clock"}),
    ];
    let ev = session(&bench, &steps, 60.0);
    let reads: Vec<&serde_json::Value> = ev
        .iter()
        .filter(|e| e["event"] == "message" && e["topic"] == "/clock")
        .collect();
    let c = |m: &serde_json::Value| num(&m["clock"]["sec"]) + num(&m["clock"]["nanosec"]) * 1e-9;
    let between = dump(&ev, "/clock", 0);
    let times: Vec<f64> = between.iter().map(|m| c(m)).collect();
    assert!(times.windows(2).all(|w| w[1] >= w[0]), "clock went back");
    (
        c(&reads[1]["message"]) - c(&reads[0]["message"]),
        num(&reads[1]["t"]) - num(&reads[0]["t"]),
        times.len(),
    )
}

#[test]
fn fast_mode_runs_many_times_faster_than_real_time() {
    let (sim, wall, n) = run(&[
        "-p",
        "sim.clock_mode:=fast",
        "-p",
        "sim.real_time_factor:=0.0",
    ]);
    if n == 0 {
        return;
    }
    assert!(
        sim > 5.0 * wall,
        "{sim} s of simulation in {wall} s of wall time ({n} /clock messages)"
    );
}

#[test]
fn fast_mode_keeps_a_real_time_factor() {
    let (sim, wall, n) = run(&[
        "-p",
        "sim.clock_mode:=fast",
        "-p",
        "sim.real_time_factor:=4.0",
    ]);
    if n == 0 {
        return;
    }
    let factor = sim / wall;
    assert!(
        (factor - 4.0).abs() < 0.4,
        "factor {factor}: {sim} s in {wall} s ({n} /clock messages)"
    );
}
