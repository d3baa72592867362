//! The twin as the hardware of ros2_control's topic hardware interface
//! (`joint_state_topic_hardware_interface/JointStateTopicSystem`), with an rclpy stand-in for
//! the interface (`tests/peers/topic_hardware.py`: its topics, its QoS on both sides, its
//! command message, its read-the-latest-state cycle; the interface's own tests drive it from
//! Python the same way).
//!
//! - Every state message names the motor, hub and tip joints with a finite position,
//!   velocity and effort for each: the interface's `read()` indexes the three arrays by the
//!   name's place without checking their lengths.
//! - At a 100 Hz and a 1 kHz cycle each state's motor effort is, to the bit, a torque command
//!   the stand-in sent, never an older one than the state before, and the last state is the
//!   last command: the twin applies exactly the latest command it took.
//! - A velocity command (beside the NaN of the unclaimed effort interface) is the speed
//!   servo's set-point.
//! - A command naming a joint the twin does not have, a NaN effort and a position command are
//!   refused with the reason, counted in `/diagnostics`, and nothing moves.
//! - A PD loop closed through the contract at 500 Hz takes the motor 0.5 rad and holds it
//!   within 2 %.
//!
//! Durations: each cycle runs 1 s (100 and 1000 commands; the bit-for-bit rule is checked
//! on every state, so more samples add nothing), and the PD loop 3 s (it settles in about
//! 1.9 s; the last 0.5 s shows it stays).

mod common;
mod node_support;

use common::{Bench, ensure_rclpy, secs};
use node_support::*;
use serde_json::{Value, json};

const JOINTS: [&str; 3] = ["motor_joint", "hub_joint", "tip_joint"];

/// The stand-in's phases, run against a twin started with `args`; the `phase` events in order.
fn run(args: &[&str], phases: Value, seconds: f64) -> (Vec<Value>, String) {
    let Some(rclpy) = ensure_rclpy() else {
        return (Vec::new(), String::new());
    };
    let bench = Bench::new(rclpy);
    let mut all = vec!["-p", "topic_hardware.enabled:=true"];
    all.extend_from_slice(args);
    let mut twin = start_twin(&bench, &all);
    let max = format!("{}", seconds + 60.0);
    let phases = phases.to_string();
    let mut peer = bench.peer_realtime(
        "topic_hardware.py",
        &[
            "--phases",
            &phases,
            "--interfaces",
            "effort,velocity",
            "--max-seconds",
            &max,
        ],
    );
    let events = peer.collect_until("done", secs(seconds + 60.0));
    peer.expect_success(secs(15.0));
    twin.stop();
    let log = twin.stderr_text();
    (
        events
            .into_iter()
            .filter(|e| e["event"] == "phase")
            .collect(),
        log,
    )
}

/// One state row of a phase: (stamp, θm, θ̇m, motor effort, matching command index).
struct Row {
    stamp: f64,
    position: f64,
    velocity: f64,
    effort: f64,
    matched: i64,
}

fn rows(phase: &Value) -> Vec<Row> {
    phase["states"]
        .as_array()
        .expect("states")
        .iter()
        .map(|r| Row {
            stamp: num(&r[1]),
            position: num(&r[2]),
            velocity: num(&r[3]),
            effort: num(&r[4]),
            matched: r[5].as_i64().expect("index"),
        })
        .collect()
}

/// Every state complete and named as the contract says.
fn check_complete(label: &str, phase: &Value) {
    assert_eq!(phase["incomplete"], 0, "{label}: incomplete state messages");
    assert_eq!(phase["names"], json!([JOINTS]), "{label}: names");
}

/// Each state's motor effort is a command sent, bit for bit, never older than the one
/// before; the last state carries the last command. Returns the median lag in commands.
fn check_efforts(label: &str, phase: &Value) -> i64 {
    let r = rows(phase);
    let sent = phase["commands"].as_array().expect("commands").len() as i64;
    let first = r
        .iter()
        .position(|x| x.matched >= 0)
        .unwrap_or_else(|| panic!("{label}: no state carries a command sent"));
    for w in r[first..].windows(2) {
        assert!(
            w[1].matched >= w[0].matched,
            "{label}: effort {} at {} is command #{}, older than #{} of the state before",
            w[1].effort,
            w[1].stamp,
            w[1].matched,
            w[0].matched
        );
    }
    let unmatched: Vec<_> = r[first..].iter().filter(|x| x.matched < 0).collect();
    assert!(
        unmatched.is_empty(),
        "{label}: {} states carry an effort no command had, e.g. {} at {}",
        unmatched.len(),
        unmatched[0].effort,
        unmatched[0].stamp
    );
    let last = r.last().expect("states");
    assert_eq!(
        last.matched,
        sent - 1,
        "{label}: the last state is not the last command"
    );
    let mut lags: Vec<i64> = phase["states"]
        .as_array()
        .expect("states")
        .iter()
        .filter(|x| x[5].as_i64() >= Some(0))
        .map(|x| x[6].as_i64().expect("sent") - 1 - x[5].as_i64().expect("index"))
        .collect();
    lags.sort_unstable();
    lags[lags.len() / 2]
}

/// Consecutive stamps are whole publish periods apart (some may be lost: best effort).
fn check_stamps(label: &str, phase: &Value, period: f64) {
    let r = rows(phase);
    for w in r.windows(2) {
        let k = (w[1].stamp - w[0].stamp) / period;
        assert!(
            k >= 0.999 && (k - k.round()).abs() < 1e-3,
            "{label}: stamps {} and {} are not whole periods apart",
            w[0].stamp,
            w[1].stamp
        );
    }
}

#[test]
fn the_contract_at_100_hz_and_1_khz() {
    let all = json!(JOINTS);
    let phases = json!([
        {"law": "send", "period": 0.1, "then": 1.3, "messages": [
            {"name": ["motor_joint", "elbow"], "effort": [1.0]},
            {"name": all, "effort": ["NaN"], "velocity": ["NaN"]},
            {"name": ["motor_joint"], "position": [0.5]},
        ]},
        {"law": "sweep", "rate": 100, "seconds": 1.0, "amplitude": 0.05},
        {"law": "sweep", "rate": 1000, "seconds": 1.0, "amplitude": 0.05},
        {"law": "reset"},
        {"law": "velocity", "rate": 100, "seconds": 1.0, "velocity": 2.0, "then": 0.3},
    ]);
    let (phases, log) = run(&["-p", "sim.publish_rate_hz:=1000"], phases, 10.0);
    if phases.is_empty() {
        return;
    }
    let [bad, slow, fast, velocity] = &phases[..] else {
        panic!("four phases expected, got {}", phases.len());
    };

    check_complete("refused commands", bad);
    let r = rows(bad);
    assert!(!r.is_empty(), "no states while the bad commands were sent");
    for x in &r {
        assert!(
            x.position == 0.0 && x.velocity == 0.0 && x.effort == 0.0,
            "a refused command moved the motor: θm {} θ̇m {} τ {} at {}",
            x.position,
            x.velocity,
            x.effort,
            x.stamp
        );
    }
    let d = &bad["diagnostics"];
    assert_eq!(d["rejected_joint_command"], "2", "{d}");
    assert_eq!(d["rejected_non_finite"], "1", "{d}");
    assert_eq!(d["commands_received"], "0", "{d}");
    assert!(
        log.contains(
            "joint `elbow` is not one of the twin's joints (motor_joint, hub_joint, tip_joint)"
        ),
        "the refusal names the joint: {log}"
    );

    for (label, phase) in [("100 Hz", slow), ("1 kHz", fast)] {
        check_complete(label, phase);
        check_stamps(label, phase, 1e-3);
        let lag = check_efforts(label, phase);
        eprintln!(
            "{label}: {} states, {} commands, {} cycles late, median lag {lag} commands",
            phase["states"].as_array().map_or(0, Vec::len),
            phase["commands"].as_array().map_or(0, Vec::len),
            phase["cycles_late"]
        );
    }

    // The last /diagnostics of the phase came at least 0.3 s after its first command
    // (published each second, the phase lasts 1.3 s) and before the deadman (0.5 s).
    check_complete("velocity", velocity);
    let d = &velocity["diagnostics"];
    assert_eq!(d["mode"], "speed", "{d}");
    assert_eq!(d["speed_setpoint_rad_s"], "2", "{d}");
    let r = rows(velocity);
    let last = r.last().expect("velocity states");
    assert!(
        last.velocity > 0.2,
        "the speed servo does not drive the motor towards 2 rad/s: θ̇m {} after 1 s",
        last.velocity
    );
    eprintln!(
        "velocity: θ̇m {} rad/s after 1 s; commands refused in all: {} for their joints or \
         stamps, {} non-finite",
        last.velocity, d["rejected_joint_command"], d["rejected_non_finite"]
    );
}

#[test]
fn a_pd_loop_at_500_hz_through_the_contract_settles_within_2_percent() {
    const SETPOINT: f64 = 0.5;
    let phases = json!([
        {"law": "pd", "rate": 500, "seconds": 3.0, "setpoint": SETPOINT, "kp": 3.0, "kd": 2.5},
    ]);
    let (phases, _) = run(&["-p", "sim.publish_rate_hz:=500"], phases, 3.0);
    let Some(pd) = phases.first() else { return };
    check_complete("pd", pd);
    check_stamps("pd", pd, 2e-3);
    let lag = check_efforts("pd", pd);
    let r = rows(pd);
    let end = r.last().expect("states").stamp;
    let band = 0.02 * SETPOINT;
    let tail: Vec<_> = r.iter().filter(|x| x.stamp >= end - 0.5).collect();
    assert!(
        tail.len() > 100,
        "only {} states in the last 0.5 s",
        tail.len()
    );
    for x in &tail {
        assert!(
            (x.position - SETPOINT).abs() <= band,
            "θm {} at {} is outside 2 % of {SETPOINT}",
            x.position,
            x.stamp
        );
    }
    let start = r[0].stamp;
    let settled = r
        .iter()
        .rposition(|x| (x.position - SETPOINT).abs() > band)
        .map_or(0.0, |i| r[i].stamp - start);
    let overshoot = r.iter().map(|x| x.position).fold(f64::MIN, f64::max) - SETPOINT;
    eprintln!(
        "pd: settled within 2 % after {settled:.3} s, overshoot {overshoot:.4} rad, {} cycles \
         late, median lag {lag} commands",
        pd["cycles_late"]
    );
}

/// The example's files parse: the URDF with Python's XML parser (its `<ros2_control>` block
/// names the interface, the twin's topics and the joints with the interfaces the contract
/// takes), the controllers with a YAML parser.
#[test]
fn the_example_setup_parses() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/ros2_control");
    let check = r#"
import sys, xml.etree.ElementTree as ET
root = ET.parse(sys.argv[1]).getroot()
rc = root.find("ros2_control")
hw = rc.find("hardware")
params = {p.get("name"): p.text for p in hw.findall("param")}
joints = {j.get("name"): ([c.get("name") for c in j.findall("command_interface")],
                          [s.get("name") for s in j.findall("state_interface")])
          for j in rc.findall("joint")}
print(hw.find("plugin").text)
print(params["joint_commands_topic"], params["joint_states_topic"], params["trigger_joint_command_threshold"])
for name in ("motor_joint", "hub_joint", "tip_joint"):
    print(name, ",".join(joints[name][0]) or "-", ",".join(joints[name][1]))
"#;
    let urdf = dir.join("sff_twin.urdf.xacro");
    let out = std::process::Command::new("python3")
        .arg("-c")
        .arg(check)
        .arg(&urdf)
        .output()
        .expect("python3 runs");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}: {}",
        urdf.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(
        lines,
        [
            "joint_state_topic_hardware_interface/JointStateTopicSystem",
            "$(arg twin_ns)/robot_joint_commands $(arg twin_ns)/robot_joint_states -1",
            "motor_joint $(arg motor_command) position,velocity,effort",
            "hub_joint - position,velocity,effort",
            "tip_joint - position,velocity",
        ]
    );

    let yaml = std::fs::read_to_string(dir.join("controllers.yaml")).expect("controllers.yaml");
    let v: serde_norway::Value = serde_norway::from_str(&yaml).expect("controllers.yaml parses");
    let cm = &v["controller_manager"]["ros__parameters"];
    assert_eq!(cm["update_rate"].as_u64(), Some(500));
    assert_eq!(
        cm["trajectory_controller"]["type"].as_str(),
        Some("joint_trajectory_controller/JointTrajectoryController")
    );
    assert_eq!(
        cm["effort_controller"]["type"].as_str(),
        Some("forward_command_controller/ForwardCommandController")
    );
    let effort = &v["effort_controller"]["ros__parameters"];
    assert_eq!(effort["interface_name"].as_str(), Some("effort"));
    let jtc = &v["trajectory_controller"]["ros__parameters"];
    assert_eq!(jtc["command_interfaces"][0].as_str(), Some("effort"));
    let gains = &jtc["gains"]["motor_joint"];
    // The PD gains the 500 Hz loop above settles with.
    assert_eq!(gains["p"].as_f64(), Some(3.0));
    assert_eq!(gains["d"].as_f64(), Some(2.5));
}
