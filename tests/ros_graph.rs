//! A real rclpy (Fast DDS) peer sees the twin in the ROS graph as ROS_INTERFACE.md defines
//! it: node `sff_twin`, every subscription, publication and service under its name with the
//! right ROS type, each of its topics with exactly one type in the whole graph (`/clock`
//! included), and `--namespace /arm1` moving all the relative names while `/diagnostics` and
//! `/clock` stay absolute.
//!
//! The graph is what `ros2 topic list -t`, `ros2 service list -t` and every controller rely on
//! to connect: a misspelt topic, a type registered under the wrong DDS name (rclpy would show
//! a different or mangled type), a namespace that is ignored or applied twice, or a missing
//! parameter service shows up here as a named difference.

mod common;

use std::collections::BTreeMap;

use common::{Bench, ensure_rclpy, secs};
use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_sff_twin");

/// Kind of graph entry: which list of the node it must appear in.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    Subscription,
    Publisher,
    Service,
}

/// The contract of ROS_INTERFACE.md: (kind, name, type, absolute?). Relative names follow the
/// node's namespace, absolute ones do not.
const CONTRACT: &[(Kind, &str, &str, bool)] = &[
    (
        Kind::Subscription,
        "torque_cmd",
        "std_msgs/msg/Float64",
        false,
    ),
    (
        Kind::Subscription,
        "effort_controller/commands",
        "std_msgs/msg/Float64MultiArray",
        false,
    ),
    (
        Kind::Subscription,
        "hub_speed_cmd",
        "std_msgs/msg/Float64",
        false,
    ),
    (
        Kind::Publisher,
        "joint_states",
        "sensor_msgs/msg/JointState",
        false,
    ),
    (
        Kind::Publisher,
        "tip_deflection",
        "sff_twin_msgs/msg/TipDeflection",
        false,
    ),
    (
        Kind::Publisher,
        "tip_position",
        "geometry_msgs/msg/PointStamped",
        false,
    ),
    (
        Kind::Publisher,
        "sensors",
        "sff_twin_msgs/msg/Sensors",
        false,
    ),
    (
        Kind::Publisher,
        "natural_frequencies",
        "sff_twin_msgs/msg/NaturalFrequencies",
        false,
    ),
    (
        Kind::Publisher,
        "/diagnostics",
        "diagnostic_msgs/msg/DiagnosticArray",
        true,
    ),
    (
        Kind::Service,
        "get_natural_frequencies",
        "sff_twin_msgs/srv/GetNaturalFrequencies",
        false,
    ),
    (
        Kind::Service,
        "set_torque",
        "sff_twin_msgs/srv/SetTorque",
        false,
    ),
    (Kind::Service, "reset", "std_srvs/srv/Trigger", false),
    (Kind::Service, "pause", "std_srvs/srv/SetBool", false),
    (Kind::Service, "step", "sff_twin_msgs/srv/Step", false),
];

/// The standard parameter services, under the node's own name.
const PARAMETER_SERVICES: &[(&str, &str)] = &[
    (
        "describe_parameters",
        "rcl_interfaces/srv/DescribeParameters",
    ),
    (
        "get_parameter_types",
        "rcl_interfaces/srv/GetParameterTypes",
    ),
    ("get_parameters", "rcl_interfaces/srv/GetParameters"),
    ("list_parameters", "rcl_interfaces/srv/ListParameters"),
    ("set_parameters", "rcl_interfaces/srv/SetParameters"),
    (
        "set_parameters_atomically",
        "rcl_interfaces/srv/SetParametersAtomically",
    ),
];

fn join(ns: &str, name: &str) -> String {
    if name.starts_with('/') {
        name.to_owned()
    } else if ns == "/" {
        format!("/{name}")
    } else {
        format!("{ns}/{name}")
    }
}

/// Every (kind, absolute name, type) the node must show when started as `ns`/`node`.
fn expected(ns: &str, node: &str) -> Vec<(Kind, String, String)> {
    let mut all: Vec<(Kind, String, String)> = CONTRACT
        .iter()
        .map(|(k, n, t, _)| (*k, join(ns, n), (*t).to_owned()))
        .collect();
    let node_fqn = join(ns, node);
    for (n, t) in PARAMETER_SERVICES {
        all.push((Kind::Service, format!("{node_fqn}/{n}"), (*t).to_owned()));
    }
    all
}

fn list(graph: &Value, kind: Kind) -> BTreeMap<String, Vec<String>> {
    let key = match kind {
        Kind::Subscription => "subscriptions",
        Kind::Publisher => "publishers",
        Kind::Service => "services",
    };
    serde_json::from_value(graph[key].clone()).unwrap_or_else(|e| panic!("{key}: {e}: {graph}"))
}

/// Starts the twin with `extra` arguments and returns the graph an rclpy peer sees of it.
fn graph_of(bench: &Bench, ns: &str, node: &str, extra: &[&str]) -> Value {
    let mut args = vec!["run"];
    args.extend_from_slice(extra);
    let mut twin = bench.node(BIN, &args);
    let names: Vec<String> = expected(ns, node).into_iter().map(|(_, n, _)| n).collect();
    let expect = serde_json::to_string(&names).expect("names serialise");
    let mut peer = bench.peer(
        "graph.py",
        &[
            "--node",
            node,
            "--namespace",
            ns,
            "--expect",
            &expect,
            "--timeout",
            "30",
            "--max-seconds",
            "60",
        ],
    );
    let graph = peer.expect_event("graph", secs(60.0));
    assert!(
        twin.is_running(),
        "the twin must still run after being inspected"
    );
    twin.stop();
    graph
}

fn check(graph: &Value, ns: &str, node: &str) {
    assert!(
        graph["nodes"]
            .as_array()
            .expect("nodes")
            .iter()
            .any(|n| n[0] == node && n[1] == ns),
        "node {node} in namespace {ns} not in the graph: {}",
        graph["nodes"]
    );
    let mut problems = Vec::new();
    for (kind, name, ty) in expected(ns, node) {
        let entries = list(graph, kind);
        match entries.get(&name) {
            None => problems.push(format!("{kind:?} {name} missing")),
            Some(types) if types != &vec![ty.clone()] => {
                problems.push(format!("{kind:?} {name}: types {types:?}, want [{ty}]"));
            }
            Some(_) => {}
        }
    }
    // `/clock` is only required while the twin does not run at 1x; when offered, its type and
    // absolute name must be right.
    let pubs = list(graph, Kind::Publisher);
    for (name, types) in &pubs {
        if name.ends_with("/clock") && (name != "/clock" || types != &["rosgraph_msgs/msg/Clock"]) {
            problems.push(format!("clock published as {name} {types:?}"));
        }
    }
    // Each topic the node uses has exactly one type in the whole graph: a second one, even
    // from the middleware's own subscriptions (the node's `/clock` reader, which the graph
    // shows whether or not the twin publishes the clock), leaves tools and peers to guess.
    let topics: BTreeMap<String, Vec<String>> = serde_json::from_value(graph["topics"].clone())
        .unwrap_or_else(|e| panic!("topics: {e}: {graph}"));
    for kind in [Kind::Subscription, Kind::Publisher] {
        for name in list(graph, kind).keys() {
            match topics.get(name) {
                Some(types) if types.len() == 1 => {}
                types => problems.push(format!("topic {name}: types {types:?}, want one")),
            }
        }
    }
    match topics.get("/clock") {
        None => problems.push("no /clock topic: the node subscribes to it".into()),
        Some(types) if types != &["rosgraph_msgs/msg/Clock"] => {
            problems.push(format!(
                "/clock: types {types:?}, want [rosgraph_msgs/msg/Clock]"
            ));
        }
        Some(_) => {}
    }
    assert!(
        problems.is_empty(),
        "graph of {ns} {node} differs from ROS_INTERFACE.md:\n  {}\nfull graph: {graph}",
        problems.join("\n  ")
    );
}

#[test]
fn default_node_shows_every_topic_and_service() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let graph = graph_of(&bench, "/", "sff_twin", &[]);
    check(&graph, "/", "sff_twin");
}

#[test]
fn namespace_moves_every_relative_name() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    // With the clock published, so that `/clock` has both the twin's writer and the node's
    // own reader.
    let graph = graph_of(
        &bench,
        "/arm1",
        "sff_twin",
        &["--namespace", "/arm1", "-p", "sim.publish_clock:=true"],
    );
    check(&graph, "/arm1", "sff_twin");
    // Nothing relative may be left behind at the root.
    for kind in [Kind::Subscription, Kind::Publisher, Kind::Service] {
        for name in list(&graph, kind).keys() {
            assert!(
                name.starts_with("/arm1/")
                    || name == "/diagnostics"
                    || name == "/clock"
                    || name == "/rosout"
                    || name == "/parameter_events",
                "{kind:?} {name} is outside /arm1"
            );
        }
    }
}
