//! The node's physics is the offline simulator's: a 0.2 N·m torque held for 1 s, sent by a
//! real rclpy publisher on `torque_cmd` and again on `effort_controller/commands`, gives at
//! t = 1 s the `joint_states`, `tip_deflection` and `tip_position` that
//! `sff_twin simulate --torque step:0.2 --duration 1` computes for the same configuration
//! (within 1 %; they share the model and the integrator, so they agree far closer). A
//! wrong-length effort array is then rejected and counted while the valid command keeps acting.
//!
//! The node is paused while the command arrives and then stepped exactly 1000 physics steps
//! (1 ms each), so the comparison is free of discovery and scheduling timing; the deadman is
//! off (`command.timeout_s:=0`) for the held torque. A wrong joint order, sign, unit, stamp,
//! a command applied late or twice, or a message field out of place fails here.

mod common;
mod node_support;

use common::{Bench, ensure_rclpy, run_cli};
use node_support::*;
use serde_json::{Value, json};

/// The acceptance tolerance: 1 % of the reference value.
const REL_TOL: f64 = 0.01;
/// Physics steps in 1 s at the default 1000 Hz.
const STEPS: u32 = 1000;

/// The reference row at t = 1 s from `sff_twin simulate`, by column name.
fn reference() -> std::collections::HashMap<String, f64> {
    let out = std::env::temp_dir().join(format!("sff_twin_ref_{}.csv", std::process::id()));
    let path = out.to_string_lossy().into_owned();
    run_cli(
        TWIN,
        &[
            "simulate",
            "--torque",
            "step:0.2",
            "--duration",
            "1",
            "--sample-rate",
            "1000",
            "--out",
            &path,
        ],
    );
    let text = std::fs::read_to_string(&out).expect("simulate wrote its CSV");
    let _ = std::fs::remove_file(&out);
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let last: Vec<f64> = lines
        .rfind(|l| !l.trim().is_empty())
        .expect("rows")
        .split(',')
        .map(|v| v.parse().expect("number"))
        .collect();
    let row: std::collections::HashMap<String, f64> =
        header.iter().map(|h| h.to_string()).zip(last).collect();
    assert!(
        (row["t_s"] - 1.0).abs() < 1e-9,
        "last row at {}",
        row["t_s"]
    );
    row
}

fn close(what: &str, got: f64, want: f64) {
    assert!(
        (got - want).abs() <= REL_TOL * want.abs() + 1e-12,
        "{what}: node {got}, simulate {want}"
    );
}

fn check(
    label: &str,
    js: &Value,
    tip: &Value,
    pos: &Value,
    r: &std::collections::HashMap<String, f64>,
) {
    assert_eq!(js["name"], json!(["motor_joint", "hub_joint"]), "{label}");
    close(
        &format!("{label} θm"),
        num(&js["position"][0]),
        r["motor_angle_rad"],
    );
    close(
        &format!("{label} θ"),
        num(&js["position"][1]),
        r["hub_angle_rad"],
    );
    close(
        &format!("{label} θ̇m"),
        num(&js["velocity"][0]),
        r["motor_speed_rad_s"],
    );
    close(
        &format!("{label} θ̇"),
        num(&js["velocity"][1]),
        r["hub_speed_rad_s"],
    );
    close(&format!("{label} τ"), num(&js["effort"][0]), r["torque_Nm"]);
    close(
        &format!("{label} k(θm−θ)"),
        num(&js["effort"][1]),
        r["spring_torque_Nm"],
    );
    close(
        &format!("{label} w(L)"),
        num(&tip["deflection"]),
        r["tip_deflection_m"],
    );
    close(
        &format!("{label} ẇ(L)"),
        num(&tip["deflection_rate"]),
        r["tip_deflection_rate_m_s"],
    );
    close(
        &format!("{label} w'(L)"),
        num(&tip["slope"]),
        r["tip_slope_rad"],
    );
    close(
        &format!("{label} tip x"),
        num(&pos["point"]["x"]),
        r["tip_x_m"],
    );
    close(
        &format!("{label} tip y"),
        num(&pos["point"]["y"]),
        r["tip_y_m"],
    );
    assert_eq!(
        tip["position"], pos["point"],
        "{label}: the two tip positions differ"
    );
    assert_eq!(pos["header"]["frame_id"], "base_link", "{label}");
    assert_eq!(tip["header"]["frame_id"], "link", "{label}");
    let z = tip["modal_coordinates"].as_array().unwrap();
    assert_eq!(z.len(), 4, "{label}: model.modes = 4 coordinates");
    for (i, zi) in z.iter().enumerate() {
        close(
            &format!("{label} z{}", i + 1),
            num(zi),
            r[&format!("z{}_sqrtkg", i + 1)],
        );
    }
    // Stamped with simulation time: all three at the same instant.
    assert_eq!(stamp(js), stamp(tip), "{label}");
    assert_eq!(stamp(js), stamp(pos), "{label}");
}

fn hold_for_one_second(topic: &str, ty: &str, msg: Value) -> Vec<Value> {
    vec![
        json!({"op": "publish", "topic": topic, "type": ty,
               "messages": [msg.clone(), msg.clone(), msg.clone(), msg], "period": 0.05}),
        spin(0.3),
        step(STEPS),
        spin(0.5),
        last("/joint_states"),
        last("/tip_deflection"),
        last("/tip_position"),
    ]
}

#[test]
fn torque_held_one_second_matches_the_offline_simulation() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let r = reference();
    let bench = Bench::new(rclpy);
    let _twin = start_twin(&bench, &["-p", "command.timeout_s:=0.0"]);
    let mut steps = opening();
    steps.extend([
        subscribe("/tip_deflection", "sff_twin_msgs/msg/TipDeflection"),
        subscribe("/tip_position", "geometry_msgs/msg/PointStamped"),
        pause(true),
        spin(0.2),
    ]);
    steps.extend(hold_for_one_second(
        "/torque_cmd",
        "std_msgs/msg/Float64",
        json!({"data": 0.2}),
    ));
    steps.push(call("/reset", "std_srvs/srv/Trigger", json!({})));
    steps.extend(hold_for_one_second(
        "/effort_controller/commands",
        "std_msgs/msg/Float64MultiArray",
        json!({"data": [0.2]}),
    ));
    steps.extend([
        json!({"op": "publish", "topic": "/effort_controller/commands",
               "type": "std_msgs/msg/Float64MultiArray",
               "messages": [{"data": [0.2, 0.2]}, {"data": []}], "period": 0.05}),
        spin(0.3),
        step(10),
        spin(1.5),
        last("/joint_states"),
        last("/diagnostics"),
    ]);
    let ev = session(&bench, &steps, 90.0);

    let t = replies(&ev, "/step");
    let js = messages(&ev, "/joint_states");
    let tip = messages(&ev, "/tip_deflection");
    let pos = messages(&ev, "/tip_position");
    check("torque_cmd", js[0], tip[0], pos[0], &r);
    check("effort_controller/commands", js[1], tip[1], pos[1], &r);
    // The stamps are the step service's simulation times.
    assert!((stamp(js[0]) - num(&t[0]["sim_time"])).abs() < 1e-6);
    assert!((stamp(js[1]) - num(&t[1]["sim_time"])).abs() < 1e-6);

    // Wrong length: refused, counted, and the 0.2 N·m command still acts.
    assert_eq!(num(&js[2]["effort"][0]), 0.2);
    let d = messages(&ev, "/diagnostics")[0];
    assert_eq!(diag(d, "rejected_wrong_length"), "2", "{d}");
}
