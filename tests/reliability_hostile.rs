//! Hostile input and numerical faults, end to end against a real rclpy peer.
//!
//! - Writers of another type on the command topic names (`std_msgs/String` and
//!   `std_msgs/Int64` on `torque_cmd` — the latter carrying the bit pattern of the double 1.0,
//!   so a reader that decoded it as `Float64` would apply 1 N·m — `Float64MultiArray` on
//!   `hub_speed_cmd`, `Float64` on `effort_controller/commands`), NaN / ±inf commands,
//!   wrong-length arrays, parameter sets of the wrong type or out of range, and service
//!   requests with NaN or absurd values: the node keeps running, nothing reaches the model
//!   (with the deadman off, any accepted command would stay visible in
//!   `joint_states.effort[0]`, and the twin, at rest without torque, would leave rest), every
//!   refusal is answered with a reason and counted in `/diagnostics` (`rejected_*`).
//! - A state that truly diverges (the torque limit raised to 1e300 N·m by a parameter, then a
//!   1e300 N·m command: the rates overflow within a step): the twin returns to rest, reports
//!   ERROR in `/diagnostics` with the simulation time of the fault, and not one published
//!   `joint_states` or `tip_deflection` carries a NaN or an infinity.

mod common;
mod node_support;

use common::{Bench, ensure_rclpy, secs};
use node_support::*;
use serde_json::{Value, json};

/// The bits of the double 1.0 as a signed 64-bit integer (IEEE 754: 0x3FF0_0000_0000_0000).
const ONE_AS_I64: i64 = 0x3FF0_0000_0000_0000;

fn all_finite(v: &Value) -> bool {
    match v {
        Value::Number(n) => n.as_f64().is_some_and(f64::is_finite),
        // peerlib writes non-finite floats as these strings.
        Value::String(s) => !matches!(s.as_str(), "NaN" | "inf" | "-inf"),
        Value::Array(a) => a.iter().all(all_finite),
        Value::Object(o) => o.values().all(all_finite),
        _ => true,
    }
}

fn freq(request: Value) -> Value {
    call(
        "/get_natural_frequencies",
        "sff_twin_msgs/srv/GetNaturalFrequencies",
        request,
    )
}

fn publish(topic: &str, ty: &str, messages: Value) -> Value {
    json!({"op": "publish", "topic": topic, "type": ty, "messages": messages, "period": 0.05})
}

#[test]
fn hostile_commands_parameters_and_requests_are_refused_counted_and_never_reach_the_model() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let mut twin = start_twin(&bench, &["-p", "command.timeout_s:=0.0"]);

    // 1. Writers of the wrong type, each from a process of its own.
    let pairs = [
        (
            "/torque_cmd",
            "std_msgs/msg/String",
            json!({"data": "abcdefgh"}),
        ),
        (
            "/torque_cmd",
            "std_msgs/msg/Int64",
            json!({"data": ONE_AS_I64}),
        ),
        (
            "/hub_speed_cmd",
            "std_msgs/msg/Float64MultiArray",
            json!({"data": [1.0, 2.0]}),
        ),
        (
            "/effort_controller/commands",
            "std_msgs/msg/Float64",
            json!({"data": 1.0}),
        ),
    ];
    let mut writers: Vec<_> = pairs
        .iter()
        .map(|(topic, ty, fields)| {
            let fields = fields.to_string();
            bench.peer(
                "wrong_type_pub.py",
                &[
                    "--topic",
                    topic,
                    "--type",
                    ty,
                    "--fields",
                    &fields,
                    "--settle",
                    "3.0",
                    "--max-seconds",
                    "60",
                ],
            )
        })
        .collect();
    let mut matched = Vec::new();
    for w in &mut writers {
        let p = w.expect_event("published", secs(60.0));
        w.expect_event("done", secs(30.0));
        w.expect_success(secs(10.0));
        matched.push((p["topic"].clone(), p["type"].clone(), p["matched"].clone()));
    }
    eprintln!("wrong-type writers and the subscriptions they matched: {matched:?}");

    // 2. Everything else, in one session.
    let mut steps = opening();
    steps.extend([
        spin(1.2),
        last("/joint_states"),
        last("/diagnostics"),
        // Parameters: wrong type, NaN, out of range, read-only, integer for a double-only
        // integer parameter.
        json!({"op": "params_set", "values": {"payload.mass": "heavy"}}),
        json!({"op": "params_set", "values": {"payload.mass": "NaN"}}),
        json!({"op": "params_set", "values": {"payload.inertia": -1.0}}),
        json!({"op": "params_set", "values": {"link.length": 2.0}}),
        json!({"op": "params_set", "values": {"model.modes": 2.5}}),
        // Services with NaN or absurd values.
        freq(json!({"hub_speed": "NaN", "boundary": 0, "centrifugal_model": 0, "num_modes": 0})),
        freq(json!({"hub_speed": "inf", "boundary": 0, "centrifugal_model": 0, "num_modes": 0})),
        freq(json!({"hub_speed": 1.0, "boundary": 9, "centrifugal_model": 0, "num_modes": 0})),
        freq(json!({"hub_speed": 1.0, "boundary": 0, "centrifugal_model": 7, "num_modes": 0})),
        freq(
            json!({"hub_speed": 1.0, "boundary": 0, "centrifugal_model": 0,
                    "num_modes": 4_000_000_000_u32}),
        ),
        call(
            "/step",
            "sff_twin_msgs/srv/Step",
            json!({"steps": 4_000_000_000_u32}),
        ),
        call(
            "/set_torque",
            "sff_twin_msgs/srv/SetTorque",
            json!({"torque": 1.0, "duration": "NaN"}),
        ),
        call(
            "/set_torque",
            "sff_twin_msgs/srv/SetTorque",
            json!({"torque": "inf", "duration": 0.0}),
        ),
        call(
            "/set_torque",
            "sff_twin_msgs/srv/SetTorque",
            json!({"torque": 1.0, "duration": -1.0}),
        ),
        // Topics: non-finite values and wrong lengths.
        publish(
            "/torque_cmd",
            "std_msgs/msg/Float64",
            json!([{"data": "NaN"}, {"data": "-inf"}]),
        ),
        publish(
            "/hub_speed_cmd",
            "std_msgs/msg/Float64",
            json!([{"data": "inf"}]),
        ),
        publish(
            "/effort_controller/commands",
            "std_msgs/msg/Float64MultiArray",
            json!([{"data": []}, {"data": [1.0, 2.0, 3.0]}]),
        ),
        spin(1.5),
        last("/joint_states"),
        last("/diagnostics"),
        json!({"op": "params_get", "names": ["payload.mass", "payload.inertia", "link.length",
                                             "model.modes"]}),
        // Last: a huge but finite torque is saturated to the limit, not refused.
        publish(
            "/torque_cmd",
            "std_msgs/msg/Float64",
            json!([{"data": 1e300}]),
        ),
        json!({"op": "until", "topic": "/joint_states", "field": "effort", "index": 0,
               "equals": 5.0, "tol": 0.0, "timeout": 10.0}),
        spin(1.2),
        last("/diagnostics"),
    ]);
    let ev = session(&bench, &steps, 120.0);
    assert!(twin.is_running(), "the twin must survive all of it");

    let js = messages(&ev, "/joint_states");
    let d = messages(&ev, "/diagnostics");
    // After the wrong-type writers: still at rest, no command received, nothing counted.
    let at_rest = |m: &Value, what: &str| {
        assert_eq!(num(&m["effort"][0]), 0.0, "{what}: torque applied: {m}");
        for key in ["position", "velocity"] {
            for v in m[key].as_array().expect("array") {
                assert_eq!(num(v), 0.0, "{what}: the twin left rest: {m}");
            }
        }
    };
    at_rest(js[0], "after the wrong-type writers");
    assert_eq!(diag(d[0], "commands_received"), "0", "{}", d[0]);
    assert_eq!(diag(d[0], "rejected_commands"), "0", "{}", d[0]);

    // Every parameter set refused, with a reason naming the parameter.
    let sets: Vec<&Value> = ev.iter().filter(|e| e["event"] == "set").collect();
    assert_eq!(sets.len(), 5);
    for s in &sets {
        for (name, r) in s["results"].as_object().expect("results") {
            assert_eq!(r["successful"], false, "{name}: {r}");
            let reason = r["reason"].as_str().expect("reason");
            assert!(reason.contains(name.as_str()), "{name}: {reason}");
        }
    }
    let values = &ev.iter().find(|e| e["event"] == "values").expect("values")["values"];
    // config/default.yaml: payload 0.5 kg, 0.0 kg·m², link 1.0 m, 4 modes... as the twin
    // started; read back to see that nothing changed.
    let defaults = sff_twin::config::Config::default();
    assert_eq!(num(&values["payload.mass"]), defaults.arm.payload_mass);
    assert_eq!(
        num(&values["payload.inertia"]),
        defaults.arm.payload_inertia
    );
    assert_eq!(num(&values["link.length"]), defaults.arm.link_length);
    assert_eq!(values["model.modes"], json!(defaults.model.modes));

    // Every service request refused with a reason.
    for r in replies(&ev, "/get_natural_frequencies") {
        assert_eq!(r["success"], false, "{r}");
        assert!(!r["message"].as_str().unwrap_or("").is_empty(), "{r}");
        assert!(all_finite(&r["frequencies_hz"]), "{r}");
    }
    for name in ["/step", "/set_torque"] {
        for r in replies(&ev, name) {
            assert_eq!(r["success"], false, "{name}: {r}");
        }
    }

    // Nothing reached the model: still exactly at rest, no command received.
    at_rest(js[1], "after the hostile values");
    let d1 = d[1];
    assert_eq!(diag(d1, "commands_received"), "0", "{d1}");
    assert_eq!(diag(d1, "rejected_parameters"), "5", "{d1}");
    // 5 frequency requests + 1 step request.
    assert_eq!(diag(d1, "rejected_requests"), "6", "{d1}");
    // set_torque: NaN duration, inf torque, negative duration; topics: NaN, -inf, inf.
    assert_eq!(diag(d1, "rejected_non_finite"), "6", "{d1}");
    assert_eq!(diag(d1, "rejected_wrong_length"), "2", "{d1}");
    assert_eq!(diag(d1, "rejected_commands"), "8", "{d1}");
    assert_eq!(diag(d1, "model_errors"), "0", "{d1}");

    // The huge finite torque: saturated to command.torque_limit (5 N·m), counted, finite.
    let d2 = d[2];
    assert_eq!(diag(d2, "saturated_commands"), "1", "{d2}");
    assert_eq!(diag(d2, "commands_received"), "1", "{d2}");
    assert_eq!(diag(d2, "model_errors"), "0", "{d2}");
    let sat = messages(&ev, "/joint_states")
        .last()
        .copied()
        .expect("joint_states");
    assert!(all_finite(sat), "{sat}");
}

#[test]
fn a_diverging_state_returns_to_rest_reports_error_with_its_time_and_never_publishes_nan() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let mut twin = start_twin(
        &bench,
        &[
            "-p",
            "command.torque_limit:=1e300",
            "-p",
            "command.timeout_s:=0.0",
        ],
    );
    let mut steps = opening();
    steps.extend([
        subscribe("/tip_deflection", "sff_twin_msgs/msg/TipDeflection"),
        pause(true),
        step(1),
        publish(
            "/torque_cmd",
            "std_msgs/msg/Float64",
            json!([{"data": 0.5}]),
        ),
        spin(0.3),
        step(100),
        publish(
            "/torque_cmd",
            "std_msgs/msg/Float64",
            json!([{"data": 1e300}]),
        ),
        spin(0.3),
        step(10),
        spin(0.5),
        last("/joint_states"),
        pause(false),
        spin(2.2),
        last("/diagnostics"),
        json!({"op": "dump", "topic": "/joint_states"}),
        json!({"op": "dump", "topic": "/tip_deflection"}),
    ]);
    let ev = session(&bench, &steps, 90.0);
    assert!(twin.is_running(), "the twin must survive the divergence");

    let steps_t: Vec<f64> = replies(&ev, "/step")
        .iter()
        .map(|r| num(&r["sim_time"]))
        .collect();
    // The 1e300 N·m command acts from the first of the 10 steps: the fault is at the
    // simulation time the 100 steps had reached.
    let fault_t = steps_t[1];

    let d = messages(&ev, "/diagnostics")[0];
    assert_eq!(d["status"][0]["level"], json!([2]), "ERROR level: {d}");
    let msg = d["status"][0]["message"].as_str().expect("message");
    assert!(msg.contains("model error at t ="), "{msg}");
    assert!(diag(d, "last_error").contains("non-finite"), "{d}");
    assert!(diag(d, "last_error").contains("rest"), "{d}");
    let t_err: f64 = diag(d, "last_error_sim_time_s").parse().expect("time");
    assert!(
        (t_err - fault_t).abs() < 1.5e-3,
        "error reported at t = {t_err} s, fault at {fault_t} s"
    );
    assert_eq!(diag(d, "divergences"), "1", "{d}");
    assert_eq!(diag(d, "saturated_commands"), "0", "{d}");

    // After the fault: at rest, zero torque.
    let after = messages(&ev, "/joint_states")[0];
    assert_eq!(num(&after["effort"][0]), 0.0, "{after}");
    for key in ["position", "velocity"] {
        for v in after[key].as_array().expect("array") {
            assert_eq!(num(v), 0.0, "{key} not at rest: {after}");
        }
    }
    // Not one non-finite number on the wire, before, during or after the fault.
    let js = dump(&ev, "/joint_states", 0);
    let tip = dump(&ev, "/tip_deflection", 0);
    assert!(
        js.len() > 100 && tip.len() > 100,
        "{} / {}",
        js.len(),
        tip.len()
    );
    for m in js.iter().chain(&tip) {
        assert!(all_finite(m), "non-finite value published: {m}");
    }
}
