//! A second DDS vendor: a raw Eclipse Cyclone DDS peer (the `cyclonedds` Python package,
//! the DDS under `rmw_cyclonedds_cpp`) talks to the twin with the names, types, QoS and
//! service header of rmw_cyclonedds (`tests/peers/cyclonelib.py` spells them out).
//!
//! - the peer sees every topic and service topic of the twin with the DDS type names
//!   rmw_cyclonedds expects (`rt/joint_states`, `sensor_msgs::msg::dds_::JointState_`, …);
//! - it receives `joint_states`, commands a torque that the twin applies (a held command and a
//!   one-shot from a fresh participant), and calls `get_natural_frequencies` with
//!   rmw_cyclonedds's 16-byte request header (the twin's Enhanced server answers in that
//!   mapping: ros2-client patch 0002);
//! - discovery in either start order is quick: a Cyclone peer that is already running gets
//!   its first `joint_states` within 1 s of the twin's start in every one of 20 trials
//!   (before rustdds patch 0005 it took 6–8 s: the twin sent no SPDP multicast on a
//!   loopback-only host, docs/UPSTREAM_RUSTDDS.md), and a peer started beside a running
//!   twin within 1 s of its own start. A peer's start is the creation of its participant:
//!   the Python interpreter's start before it (up to 2 s on a loaded machine) is no part of
//!   discovery.
//!
//! Every process runs in the bench's loopback-only namespace; Cyclone is held to `lo` by
//! [`CYCLONE_LOOPBACK`] (also in the localhost fallback, where it must not reach a network).

mod common;

use std::time::Duration;

use common::{Bench, Proc, ensure_rclpy, floats, run_cli, secs};
use serde_json::{Value, json};

const BIN: &str = env!("CARGO_BIN_EXE_sff_twin");

/// `CYCLONEDDS_URI` of every Cyclone peer: the loopback interface only, with multicast (which
/// works on `lo` inside the namespace; Cyclone presumes so for `lo` and announces its SPDP
/// there), everything else Cyclone's defaults, as a ROS user of rmw_cyclonedds has them.
const CYCLONE_LOOPBACK: &str = "<CycloneDDS><Domain><General><Interfaces>\
     <NetworkInterface name=\"lo\" multicast=\"true\"/>\
     </Interfaces></General></Domain></CycloneDDS>";

/// Longest accepted time from a start to the first `joint_states` sample [s].
const FIRST_SAMPLE_WITHIN_S: f64 = 1.0;
/// Delay between the Cyclone peer's start and the twin's in the peer-first trials [s].
const NODE_AFTER_PEER_S: f64 = 0.5;
/// Trials per start order.
const PEER_FIRST_TRIALS: usize = 20;
const NODE_FIRST_TRIALS: usize = 10;
/// How long the twin runs before the peer starts in the node-first trials [s].
const NODE_RUNS_BEFORE_PEER_S: f64 = 2.0;

/// Relative agreement of the service's frequencies with the CLI's (same code, same inputs).
const AGREEMENT: f64 = 1e-9;

/// CLOCK_MONOTONIC now [s]: the clock of the peers' `mono` field (Python's
/// `time.monotonic()`), shared by every process of the machine.
fn mono_now() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime only writes the timespec it is given, which lives on this stack.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_MONOTONIC) failed");
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

fn mono(event: &Value) -> f64 {
    event["mono"]
        .as_f64()
        .unwrap_or_else(|| panic!("no mono time in {event}"))
}

/// Starts `tests/peers/cyclone_peer.py <args>` on the loopback interface.
fn cyclone(bench: &Bench, args: &[&str]) -> Proc {
    bench.peer_env(
        "cyclone_peer.py",
        args,
        &[("CYCLONEDDS_URI", CYCLONE_LOOPBACK)],
    )
}

/// The DDS topics and type names rmw_cyclonedds uses for the twin's interface:
/// (publication?, topic, type).
fn dds_contract() -> Vec<(bool, String, String)> {
    let dds_type = |ros: &str| {
        let parts: Vec<&str> = ros.split('/').collect();
        format!("{}::{}::dds_::{}_", parts[0], parts[1], parts[2])
    };
    let mut all = Vec::new();
    for (name, ty) in [
        ("torque_cmd", "std_msgs/msg/Float64"),
        (
            "effort_controller/commands",
            "std_msgs/msg/Float64MultiArray",
        ),
        ("hub_speed_cmd", "std_msgs/msg/Float64"),
    ] {
        all.push((false, format!("rt/{name}"), dds_type(ty)));
    }
    for (name, ty) in [
        ("joint_states", "sensor_msgs/msg/JointState"),
        ("tip_deflection", "sff_twin_msgs/msg/TipDeflection"),
        ("tip_position", "geometry_msgs/msg/PointStamped"),
        ("sensors", "sff_twin_msgs/msg/Sensors"),
        (
            "natural_frequencies",
            "sff_twin_msgs/msg/NaturalFrequencies",
        ),
        ("diagnostics", "diagnostic_msgs/msg/DiagnosticArray"),
    ] {
        all.push((true, format!("rt/{name}"), dds_type(ty)));
    }
    for (name, ty) in [
        (
            "get_natural_frequencies",
            "sff_twin_msgs::srv::dds_::GetNaturalFrequencies",
        ),
        ("set_torque", "sff_twin_msgs::srv::dds_::SetTorque"),
        ("reset", "std_srvs::srv::dds_::Trigger"),
        ("pause", "std_srvs::srv::dds_::SetBool"),
        ("step", "sff_twin_msgs::srv::dds_::Step"),
        (
            "sff_twin/get_parameters",
            "rcl_interfaces::srv::dds_::GetParameters",
        ),
        (
            "sff_twin/set_parameters",
            "rcl_interfaces::srv::dds_::SetParameters",
        ),
    ] {
        all.push((false, format!("rq/{name}Request"), format!("{ty}_Request_")));
        all.push((true, format!("rr/{name}Reply"), format!("{ty}_Response_")));
    }
    all
}

#[test]
fn cyclone_peer_sees_every_topic_with_rmw_cyclonedds_names_and_types() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let mut twin = bench.node(BIN, &["run"]);
    let contract = dds_contract();
    let topics: Vec<&str> = contract.iter().map(|(_, t, _)| t.as_str()).collect();
    let expect = serde_json::to_string(&topics).expect("names serialise");
    let mut peer = cyclone(
        &bench,
        &[
            "--max-seconds",
            "60",
            "graph",
            "--expect",
            &expect,
            "--timeout",
            "30",
        ],
    );
    let graph = peer.expect_event("graph", secs(60.0));
    let mut problems = Vec::new();
    for (publication, topic, ty) in &contract {
        let (kind, other) = if *publication {
            ("publications", "subscriptions")
        } else {
            ("subscriptions", "publications")
        };
        match graph[kind][topic].as_array() {
            None => problems.push(format!(
                "{topic}: no {kind} (in {other}: {})",
                graph[other][topic]
            )),
            Some(types) if types != &[json!(ty)] => {
                problems.push(format!("{topic}: types {types:?}, want [{ty}]"));
            }
            Some(_) => {}
        }
    }
    assert!(
        problems.is_empty(),
        "the Cyclone peer's view of the twin differs from rmw_cyclonedds's names:\n  {}\n\
         full view: {graph}",
        problems.join("\n  ")
    );
    assert!(twin.is_running(), "the twin must still run");
}

/// Reads the watcher's events until effort[0] (the applied torque) becomes `value`; returns
/// that event. Panics after `timeout`.
fn wait_for_torque(watch: &mut Proc, value: f64, timeout: Duration, what: &str) -> Value {
    let deadline = std::time::Instant::now() + timeout;
    loop {
        let left = deadline.saturating_duration_since(std::time::Instant::now());
        if left.is_zero() {
            watch.fail(&format!(
                "{what}: the applied torque never became {value} within {timeout:?}"
            ));
        }
        let e = watch.next_json(left);
        if e["event"] == "change" && e["value"].as_f64() == Some(value) {
            return e;
        }
    }
}

#[test]
fn cyclone_peer_receives_joint_states_and_commands_the_torque() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let mut twin = bench.node(BIN, &["run"]);
    let mut watch = cyclone(&bench, &["--max-seconds", "120", "watch"]);
    let first = watch.expect_event("first", secs(30.0));
    assert_eq!(
        first["names"],
        json!(["motor_joint", "hub_joint"]),
        "joint_states names: {first}"
    );
    assert_eq!(first["effort"][0], json!(0.0), "no torque yet: {first}");

    // A held command: 50 Hz for 1 s from one participant.
    let mut held = cyclone(
        &bench,
        &[
            "--max-seconds",
            "60",
            "pub",
            "--value",
            "0.2",
            "--count",
            "50",
            "--rate",
            "50",
        ],
    );
    held.expect_event("matched", secs(30.0));
    wait_for_torque(&mut watch, 0.2, secs(10.0), "held 0.2 N·m");
    held.expect_event("done", secs(10.0));
    held.expect_success(secs(10.0));
    // The deadman (0.5 s without a command) takes it back to 0.
    wait_for_torque(
        &mut watch,
        0.0,
        secs(10.0),
        "deadman after the held command",
    );

    // One-shots: each from a fresh participant that publishes once and is gone 0.1 s later.
    for (i, value) in [-0.3, 0.25, -0.15].into_iter().enumerate() {
        let v = value.to_string();
        let mut once = cyclone(
            &bench,
            &[
                "--max-seconds",
                "60",
                "pub",
                "--value",
                &v,
                "--count",
                "1",
                "--linger",
                "0.1",
            ],
        );
        let published = once.expect_event("published", secs(30.0));
        once.expect_success(secs(10.0));
        let applied = wait_for_torque(
            &mut watch,
            value,
            secs(10.0),
            &format!("one-shot {i} ({value} N·m)"),
        );
        let latency = mono(&applied) - mono(&published);
        eprintln!(
            "one-shot {i} from a fresh Cyclone participant: applied {latency:.3} s after the publish"
        );
        wait_for_torque(&mut watch, 0.0, secs(10.0), "deadman after a one-shot");
    }
    assert!(twin.is_running(), "the twin must still run");
}

#[test]
fn cyclone_client_calls_get_natural_frequencies() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let mut twin = bench.node(BIN, &["run"]);
    let request = json!({"hub_speed": 5.0, "boundary": 0, "centrifugal_model": 2}).to_string();
    let mut peer = cyclone(
        &bench,
        &[
            "--max-seconds",
            "90",
            "call",
            "--request",
            &request,
            "--calls",
            "3",
            "--reply-timeout",
            "20",
        ],
    );
    peer.expect_event("matched", secs(40.0));
    let out = run_cli(
        BIN,
        &[
            "frequencies",
            "--json",
            "--hub-speed",
            "5.0",
            "--boundary",
            "free-motor",
            "--softening",
        ],
    );
    let cli: Value = serde_json::from_str(&out).unwrap_or_else(|e| panic!("CLI JSON ({e}): {out}"));
    let want = floats(&cli["frequencies_hz"], "CLI");
    for n in 1..=3 {
        let r = peer.expect_event("response", secs(30.0));
        assert_eq!(r["index"], json!(n), "replies in order: {r}");
        let resp = &r["response"];
        assert_eq!(resp["success"], true, "call {n}: {r}");
        assert_eq!(resp["hub_speed"], json!(5.0), "call {n}: {r}");
        assert_eq!(resp["model"], "stiffening+softening", "call {n}: {r}");
        let got = floats(&resp["frequencies_hz"], "service");
        assert_eq!(got.len(), want.len(), "call {n}: {got:?} vs CLI {want:?}");
        for (i, (g, w)) in got.iter().zip(&want).enumerate() {
            assert!(
                (g - w).abs() <= AGREEMENT * w.abs().max(1.0),
                "call {n}, mode {i}: service {g} vs CLI {w}"
            );
        }
        // Only its own replies reach the client: the header's guid and seq matched.
        assert_eq!(r["other_replies"], json!(0), "call {n}: {r}");
    }
    peer.expect_event("done", secs(10.0));
    peer.expect_success(secs(10.0));
    assert!(twin.is_running(), "the twin must still run");
}

/// Summary of first-sample times [s]: (median, max).
fn summary(times: &mut [f64]) -> (f64, f64) {
    times.sort_by(f64::total_cmp);
    (times[times.len() / 2], times[times.len() - 1])
}

#[test]
fn running_cyclone_peer_gets_joint_states_within_1_s_of_the_node_start() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let mut times = Vec::with_capacity(PEER_FIRST_TRIALS);
    for trial in 0..PEER_FIRST_TRIALS {
        let bench = Bench::new(rclpy.clone());
        let mut watch = cyclone(&bench, &["--max-seconds", "60", "watch"]);
        // The peer is up once its participant exists (the interpreter's start before it is
        // no part of discovery); it is subscribed at `ready`, right after.
        let peer_start = mono(&watch.expect_event("participant", secs(20.0)));
        watch.expect_event("ready", secs(20.0));
        let wait = NODE_AFTER_PEER_S - (mono_now() - peer_start);
        if wait > 0.0 {
            std::thread::sleep(secs(wait));
        }
        let node_start = mono_now();
        let mut twin = bench.node(BIN, &["run"]);
        let first = watch.expect_event("first", secs(30.0));
        let t = mono(&first) - node_start;
        eprintln!(
            "trial {trial}: node started {:.2} s after the Cyclone peer, first joint_states \
             {t:.3} s after the node's start",
            node_start - peer_start
        );
        times.push(t);
        twin.stop();
        watch.stop();
    }
    let late: Vec<String> = times
        .iter()
        .enumerate()
        .filter(|(_, t)| **t > FIRST_SAMPLE_WITHIN_S)
        .map(|(i, t)| format!("trial {i}: {t:.3} s"))
        .collect();
    let (median, max) = summary(&mut times);
    eprintln!(
        "Cyclone peer first, node {NODE_AFTER_PEER_S} s later: first joint_states after the \
         node's start: median {median:.3} s, max {max:.3} s over {PEER_FIRST_TRIALS} trials"
    );
    assert!(
        late.is_empty(),
        "{} of {PEER_FIRST_TRIALS} trials got the first joint_states later than \
         {FIRST_SAMPLE_WITHIN_S} s after the node's start: {}",
        late.len(),
        late.join(", ")
    );
}

#[test]
fn cyclone_peer_started_beside_a_running_node_gets_joint_states_within_1_s() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let mut times = Vec::with_capacity(NODE_FIRST_TRIALS);
    for trial in 0..NODE_FIRST_TRIALS {
        let bench = Bench::new(rclpy.clone());
        let mut twin = bench.node(BIN, &["run"]);
        std::thread::sleep(secs(NODE_RUNS_BEFORE_PEER_S));
        assert!(twin.is_running(), "trial {trial}: the twin must run");
        let spawned = mono_now();
        let mut watch = cyclone(&bench, &["--max-seconds", "60", "watch"]);
        let peer_start = mono(&watch.expect_event("participant", secs(20.0)));
        let first = watch.expect_event("first", secs(30.0));
        let t = mono(&first) - peer_start;
        eprintln!(
            "trial {trial}: first joint_states {t:.3} s after the Cyclone peer's participant \
             was created ({:.2} s after its process started; node running for \
             {NODE_RUNS_BEFORE_PEER_S} s)",
            peer_start - spawned
        );
        times.push(t);
        watch.stop();
        twin.stop();
    }
    let late: Vec<String> = times
        .iter()
        .enumerate()
        .filter(|(_, t)| **t > FIRST_SAMPLE_WITHIN_S)
        .map(|(i, t)| format!("trial {i}: {t:.3} s"))
        .collect();
    let (median, max) = summary(&mut times);
    eprintln!(
        "node first, Cyclone peer {NODE_RUNS_BEFORE_PEER_S} s later: first joint_states after \
         the creation of the peer's participant: median {median:.3} s, max {max:.3} s over {NODE_FIRST_TRIALS} trials"
    );
    assert!(
        late.is_empty(),
        "{} of {NODE_FIRST_TRIALS} trials got the first joint_states later than \
         {FIRST_SAMPLE_WITHIN_S} s after the peer's participant was created: {}",
        late.len(),
        late.join(", ")
    );
}
