//! The interop bench itself works: the provisioned rclpy talks Fast DDS to another rclpy
//! process inside one test's loopback-only network namespace, and the `sff_twin_msgs` types
//! built from `msg_defs/` import, carry their constants and survive CDR serialisation.
//!
//! Every other ROS test trusts this bench. A broken provisioning (wrong include paths, a
//! missing type support library, a stale `AMENT_PREFIX_PATH`), a namespace in which DDS
//! discovery cannot work, or a `.msg` file out of step with ROS_INTERFACE.md would show up
//! here first: no match, a lost or altered message, or a field list that differs from the
//! contract.

mod common;

use common::{Bench, ensure_rclpy, secs};
use serde_json::{Value, json};

/// The fields of each interface in the order ROS_INTERFACE.md gives (CDR is positional), with
/// the rosidl type names rclpy reports.
fn contract_fields() -> Vec<(&'static str, Vec<(&'static str, &'static str)>)> {
    vec![
        (
            "sff_twin_msgs/msg/TipDeflection",
            vec![
                ("header", "std_msgs/Header"),
                ("deflection", "double"),
                ("deflection_rate", "double"),
                ("slope", "double"),
                ("position", "geometry_msgs/Point"),
                ("modal_coordinates", "sequence<double>"),
            ],
        ),
        (
            "sff_twin_msgs/msg/NaturalFrequencies",
            vec![
                ("header", "std_msgs/Header"),
                ("hub_speed", "double"),
                ("boundary", "uint8"),
                ("softening", "boolean"),
                ("stable", "boolean"),
                ("frequencies_hz", "sequence<double>"),
            ],
        ),
        (
            "sff_twin_msgs/srv/GetNaturalFrequencies_Request",
            vec![
                ("hub_speed", "double"),
                ("use_current_speed", "boolean"),
                ("boundary", "uint8"),
                ("centrifugal_model", "uint8"),
                ("num_modes", "uint32"),
            ],
        ),
        (
            "sff_twin_msgs/srv/GetNaturalFrequencies_Response",
            vec![
                ("success", "boolean"),
                ("message", "string"),
                ("hub_speed", "double"),
                ("stable", "boolean"),
                ("frequencies_hz", "sequence<double>"),
                ("nonrotating_frequencies_hz", "sequence<double>"),
                ("model", "string"),
            ],
        ),
        (
            "sff_twin_msgs/srv/SetTorque_Request",
            vec![("torque", "double"), ("duration", "double")],
        ),
        (
            "sff_twin_msgs/srv/SetTorque_Response",
            vec![("success", "boolean"), ("message", "string")],
        ),
        ("sff_twin_msgs/srv/Step_Request", vec![("steps", "uint32")]),
        (
            "sff_twin_msgs/srv/Step_Response",
            vec![
                ("success", "boolean"),
                ("message", "string"),
                ("sim_time", "double"),
            ],
        ),
    ]
}

#[test]
fn custom_types_import_and_round_trip() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let mut peer = bench.peer("types_roundtrip.py", &["--max-seconds", "60"]);
    let events = peer.collect_until("done", secs(60.0));
    peer.expect_success(secs(10.0));

    let contract = contract_fields();
    let roundtrips: Vec<&Value> = events
        .iter()
        .filter(|e| e["event"] == "roundtrip")
        .collect();
    assert_eq!(
        roundtrips.len(),
        contract.len(),
        "one round trip per type: {events:?}"
    );
    for (ty, fields) in &contract {
        let rt = roundtrips
            .iter()
            .find(|e| e["type"] == *ty)
            .unwrap_or_else(|| panic!("no round trip of {ty}"));
        let got: Vec<(String, String)> = rt["fields"]
            .as_array()
            .expect("fields is a list")
            .iter()
            .map(|p| {
                (
                    p[0].as_str().expect("name").to_owned(),
                    p[1].as_str().expect("type").to_owned(),
                )
            })
            .collect();
        let want: Vec<(String, String)> = fields
            .iter()
            .map(|(n, t)| ((*n).to_owned(), (*t).to_owned()))
            .collect();
        assert_eq!(got, want, "{ty}: field names, types and order");
        assert_eq!(
            rt["sent"], rt["received"],
            "{ty}: CDR round trip changed it"
        );
        assert!(
            rt["cdr_bytes"].as_u64().expect("size") > 4,
            "{ty}: empty CDR"
        );
    }
    let constants = events
        .iter()
        .find(|e| e["event"] == "constants")
        .expect("constants event");
    assert_eq!(
        constants["values"],
        json!({
            "BOUNDARY_FREE_MOTOR": 0, "BOUNDARY_LOCKED_MOTOR": 1, "BOUNDARY_LOCKED_HUB": 2,
            "MODEL_CONFIGURED": 0, "MODEL_STIFFENING": 1, "MODEL_STIFFENING_SOFTENING": 2
        }),
        "constants as ROS_INTERFACE.md defines them"
    );
}

/// Publishes `messages` of `ty` from one rclpy process to another in the same namespace and
/// returns what the listener received.
fn talk(bench: &Bench, topic: &str, ty: &str, messages: &Value) -> Vec<Value> {
    let count = messages.as_array().expect("a list").len().to_string();
    let mut listener = bench.peer(
        "echo.py",
        &[
            "--topic",
            topic,
            "--type",
            ty,
            "--count",
            &count,
            "--max-seconds",
            "60",
        ],
    );
    listener.expect_event("subscribed", secs(30.0));
    let msgs = messages.to_string();
    let mut talker = bench.peer(
        "pub.py",
        &[
            "--topic",
            topic,
            "--type",
            ty,
            "--messages",
            &msgs,
            "--max-seconds",
            "60",
        ],
    );
    talker.expect_event("matched", secs(30.0));
    let got: Vec<Value> = listener
        .collect_until("done", secs(30.0))
        .into_iter()
        .filter(|e| e["event"] == "msg")
        .map(|e| e["data"].clone())
        .collect();
    talker.expect_event("done", secs(30.0));
    talker.expect_success(secs(10.0));
    listener.expect_success(secs(10.0));
    got
}

#[test]
fn talker_reaches_listener_inside_the_namespace() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    if common::namespace_required() {
        assert!(
            bench.in_namespace(),
            "as root, unshare -n must work: the bench must not fall back"
        );
    }
    let messages = json!([{"data": "zero"}, {"data": "one"}, {"data": "two"}]);
    let got = talk(&bench, "bench_chatter", "std_msgs/msg/String", &messages);
    assert_eq!(
        Value::Array(got),
        messages,
        "every message, in order, unaltered"
    );

    // The custom type over the wire: the C type support built from msg_defs works end to end.
    let tip = json!([{
        "header": {"stamp": {"sec": 3, "nanosec": 500}, "frame_id": "link"},
        "deflection": 0.0125, "deflection_rate": -0.5, "slope": 0.02,
        "position": {"x": 0.5, "y": 0.75, "z": 0.0}, "modal_coordinates": [0.1, -0.2, 0.3]
    }]);
    let got = talk(&bench, "bench_tip", "sff_twin_msgs/msg/TipDeflection", &tip);
    assert_eq!(Value::Array(got), tip, "TipDeflection over Fast DDS");
}
