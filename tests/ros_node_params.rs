//! The configuration as ROS parameters, from a real rclpy client: every value of the table is
//! listed and readable with its type; read-only, mistyped, out-of-range and NaN sets are
//! refused with a reason naming the parameter; and a payload change while the arm moves takes
//! effect (the frequency service answers for the new payload) while the published state stays
//! continuous across the model swap.
//!
//! A node that declared the parameters with other types, accepted structural changes live,
//! applied a change without rebuilding the model, or reset the state on the swap fails here.

mod common;
mod node_support;

use common::{Bench, ensure_rclpy};
use node_support::*;
use serde_json::{Value, json};

fn freq_request(speed: f64) -> Value {
    call(
        "/get_natural_frequencies",
        "sff_twin_msgs/srv/GetNaturalFrequencies",
        json!({"hub_speed": speed, "use_current_speed": false, "boundary": 0,
               "centrifugal_model": 0, "num_modes": 0}),
    )
}

#[test]
fn parameters_are_declared_refused_with_reasons_and_live_where_allowed() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let _twin = start_twin(&bench, &[]);
    let mut steps = opening();
    steps.extend([
        json!({"op": "params_list"}),
        json!({"op": "params_get", "names": ["payload.mass", "model.elements", "sim.clock_mode",
                                             "sim.publish_clock"]}),
        json!({"op": "params_set", "values": {"model.elements": 10}}),
        json!({"op": "params_set", "values": {"payload.mass": "heavy"}}),
        json!({"op": "params_set", "values": {"payload.mass": -1.0}}),
        json!({"op": "params_set", "values": {"payload.mass": "NaN"}}),
        json!({"op": "params_set", "values": {"command.torque_limit": 0.0}}),
        freq_request(0.0),
        call(
            "/set_torque",
            "sff_twin_msgs/srv/SetTorque",
            json!({"torque": 0.3, "duration": 0.0}),
        ),
        spin(0.6),
        json!({"op": "dump", "topic": "/joint_states"}),
        json!({"op": "params_set", "values": {"payload.mass": 1.5}}),
        spin(1.0),
        json!({"op": "dump", "topic": "/joint_states"}),
        freq_request(0.0),
        json!({"op": "params_get", "names": ["payload.mass"]}),
        spin(1.2),
        last("/diagnostics"),
    ]);
    let ev = session(&bench, &steps, 90.0);

    // Listed: every parameter of config/default.yaml (every entry of the parameter table).
    let names: Vec<&str> = ev.iter().find(|e| e["event"] == "params").unwrap()["names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap())
        .collect();
    for p in sff_twin::config::PARAMS {
        assert!(names.contains(&p.name), "{} not listed: {names:?}", p.name);
    }
    let values = &ev.iter().find(|e| e["event"] == "values").unwrap()["values"];
    assert_eq!(values["payload.mass"], json!(0.5));
    assert_eq!(values["model.elements"], json!(40));
    assert_eq!(values["sim.clock_mode"], json!("realtime"));
    assert_eq!(values["sim.publish_clock"], json!(false));

    let sets: Vec<&Value> = ev.iter().filter(|e| e["event"] == "set").collect();
    let refused = |i: usize, name: &str, words: &[&str]| {
        let r = &sets[i]["results"][name];
        assert_eq!(r["successful"], false, "{r}");
        let reason = r["reason"].as_str().unwrap();
        for w in words {
            assert!(
                reason.contains(w),
                "reason for {name} lacks {w:?}: {reason}"
            );
        }
    };
    refused(0, "model.elements", &["model.elements", "read-only"]);
    refused(1, "payload.mass", &["payload.mass"]);
    refused(2, "payload.mass", &["payload.mass", ">= 0", "-1"]);
    refused(3, "payload.mass", &["payload.mass", "NaN"]);
    refused(
        4,
        "command.torque_limit",
        &["command.torque_limit", "> 0", "0.0"],
    );
    assert_eq!(
        sets[5]["results"]["payload.mass"]["successful"], true,
        "{}",
        sets[5]
    );

    // The service answers for the new payload: a heavier tip lowers every frequency.
    let f = replies(&ev, "/get_natural_frequencies");
    let before: Vec<f64> = f[0]["frequencies_hz"]
        .as_array()
        .unwrap()
        .iter()
        .map(num)
        .collect();
    let after: Vec<f64> = f[1]["frequencies_hz"]
        .as_array()
        .unwrap()
        .iter()
        .map(num)
        .collect();
    assert_eq!(before.len(), after.len());
    assert!(
        before.iter().zip(&after).all(|(b, a)| a < b),
        "0.5 kg {before:?} vs 1.5 kg {after:?}"
    );
    let read_back = &ev.iter().filter(|e| e["event"] == "values").nth(1).unwrap()["values"];
    assert_eq!(read_back["payload.mass"], json!(1.5));

    // States continuous across the swap: from one sample to the next, each angle moves by
    // what its rate implies over the 5 ms publish period (within a small fraction).
    let mut js = dump(&ev, "/joint_states", 0);
    js.extend(dump(&ev, "/joint_states", 1));
    assert!(js.len() > 100, "{} samples", js.len());
    let mut worst: f64 = 0.0;
    for w in js.windows(2) {
        let dt = stamp(w[1]) - stamp(w[0]);
        if dt <= 0.0 || dt > 0.0051 {
            continue; // a gap in reception, not in the state
        }
        for i in 0..2 {
            let p0 = num(&w[0]["position"][i]);
            let p1 = num(&w[1]["position"][i]);
            let v = 0.5 * (num(&w[0]["velocity"][i]) + num(&w[1]["velocity"][i]));
            worst = worst.max((p1 - p0 - v * dt).abs());
        }
    }
    // 0.3 N·m on ~0.4 kg·m² accelerates at < 1 rad/s², so the trapezoid error over 5 ms is
    // ~1e-5 rad; a state reset or jump at the swap would be orders of magnitude larger.
    assert!(worst < 1e-3, "largest inconsistency {worst} rad");
    let d = messages(&ev, "/diagnostics")[0];
    assert_eq!(diag(d, "model_swaps"), "1", "{d}");
    assert_eq!(diag(d, "model_errors"), "0", "{d}");
}
