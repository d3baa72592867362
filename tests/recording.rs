//! `sff_twin run --record FILE.mcap`: the node, driven by a real rclpy client with a 0.3 N·m
//! `set_torque` held for 1 s, writes every topic it publishes into an MCAP file that the
//! `mcap` + `mcap-ros2-support` Python readers (what `ros2 bag` and Foxglove's tools build on)
//! read back: ROS 2 profile, `ros2msg` schemas with their dependencies, `cdr` messages; one
//! channel per published topic; counts equal to the publish rate times the recorded span of
//! simulation time; stamps increasing and equal to the log and publish times; the effort
//! showing the torque for the 1 s it was held. The file is complete (summary and footer)
//! after SIGINT, and again after SIGTERM with the top-level `sff_twin --record` form.

mod common;
mod node_support;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use common::{Bench, Rclpy, ensure_rclpy, run_cli, secs};
use node_support::*;
use serde_json::{Value, json};

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("recording");
    std::fs::create_dir_all(&dir).expect("scratch dir");
    let p = dir.join(format!("{}_{name}", std::process::id()));
    let _ = std::fs::remove_file(&p);
    p
}

/// The reader's report of `file` (a plain subprocess: reading a file needs no DDS).
fn read_back(rclpy: &Rclpy, file: &Path) -> Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/peers/read_mcap.py");
    let out = Command::new(&rclpy.python)
        .arg(&script)
        .arg(file)
        .envs(rclpy.env.iter().map(|(k, v)| (k.as_str(), v.as_str())))
        .output()
        .expect("run the MCAP reader");
    assert!(
        out.status.success(),
        "read_mcap.py failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("one JSON line")
}

/// Published at `sim.publish_rate_hz` (default 200 Hz) of simulation time.
const RATE_HZ: f64 = 200.0;
const TORQUE: f64 = 0.3;

#[test]
fn run_record_writes_every_topic_readable_as_ros2_mcap() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let file = scratch("run.mcap");
    let file_s = file.to_string_lossy().into_owned();
    let bench = Bench::new(rclpy.clone());
    let mut twin = start_twin(
        &bench,
        &["--record", &file_s, "-p", "sim.publish_clock:=true"],
    );
    let started = Instant::now();
    let steps = vec![
        subscribe("/joint_states", "sensor_msgs/msg/JointState"),
        json!({"op": "wait_service", "name": "/set_torque", "type": "sff_twin_msgs/srv/SetTorque", "timeout": 30.0}),
        json!({"op": "wait_topic", "topic": "/joint_states", "count": 5, "timeout": 30.0}),
        call(
            "/set_torque",
            "sff_twin_msgs/srv/SetTorque",
            json!({"torque": TORQUE, "duration": 1.0}),
        ),
        spin(1.5),
    ];
    session(&bench, &steps, 60.0);
    let status = twin.stop().expect("the node exited");
    let wall = started.elapsed().as_secs_f64();
    assert!(status.success(), "SIGINT ends the node cleanly: {status}");

    let r = read_back(&rclpy, &file);
    assert_eq!(r["profile"], "ros2", "{r}");
    assert_eq!(r["has_summary"], true, "the file was finished: {r}");
    let ch = &r["channels"];
    let expected = [
        ("/joint_states", "sensor_msgs/msg/JointState"),
        ("/tip_deflection", "sff_twin_msgs/msg/TipDeflection"),
        ("/tip_position", "geometry_msgs/msg/PointStamped"),
        (
            "/natural_frequencies",
            "sff_twin_msgs/msg/NaturalFrequencies",
        ),
        ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray"),
        ("/clock", "rosgraph_msgs/msg/Clock"),
        ("/sensors", "sff_twin_msgs/msg/Sensors"),
    ];
    let summary_topics: Vec<&str> = r["summary_channels"]
        .as_array()
        .expect("summary channels")
        .iter()
        .map(|v| v.as_str().expect("topic"))
        .collect();
    for (topic, schema) in expected {
        assert!(summary_topics.contains(&topic), "{topic} in {r}");
        let c = &ch[topic];
        assert_eq!(c["schema"], schema, "{topic}: {c}");
        assert_eq!(c["schema_encoding"], "ros2msg", "{topic}");
        assert_eq!(c["message_encoding"], "cdr", "{topic}");
        assert_eq!(c["times_are_stamps"], true, "{topic}: log time = stamp");
        assert_eq!(c["monotonic"], true, "{topic}: stamps increase");
        assert!(num(&c["count"]) >= 1.0, "{topic}: {c}");
        assert_eq!(
            num(&r["summary_counts"][topic]),
            num(&c["count"]),
            "{topic}: summary statistics"
        );
    }
    for topic in [
        "/joint_states",
        "/tip_deflection",
        "/diagnostics",
        "/natural_frequencies",
        "/sensors",
    ] {
        assert_eq!(ch[topic]["definition_has_dependencies"], true, "{topic}");
    }

    // Counts: the publish rate times the recorded span of simulation time, for every state
    // topic (all four are published at each publish instant, and /clock with them).
    let js = &ch["/joint_states"];
    let span = (num(&js["last_ns"]) - num(&js["first_ns"])) * 1e-9;
    let n = num(&js["count"]);
    assert!(
        (n - (RATE_HZ * span + 1.0)).abs() <= 1.0,
        "{n} joint_states over {span} s at {RATE_HZ} Hz"
    );
    assert!(
        span > 1.5 && span < wall + 0.5,
        "recorded span {span} s, node ran {wall} s"
    );
    for topic in ["/tip_deflection", "/tip_position", "/sensors"] {
        assert_eq!(num(&ch[topic]["count"]), n, "{topic}");
    }
    assert!(num(&ch["/clock"]["count"]) >= n, "/clock: {}", ch["/clock"]);
    let diag = num(&ch["/diagnostics"]["count"]);
    assert!(
        diag >= (span - 1.0).floor() && diag <= wall.ceil() + 1.0,
        "{diag} diagnostics at 1 Hz over {span} s"
    );
    assert_eq!(num(&ch["/tip_deflection"]["modes"]), 4.0);
    // The last recorded natural_frequencies: the twin's answer at the hub speed it names (the
    // arm turns during the recording, and stiffening raises the frequencies with it), equal to
    // the CLI's exact solve at that speed within the cache's 1e-6 (relative).
    let nf = &ch["/natural_frequencies"];
    let f = nf["frequencies_hz"].as_array().expect("frequencies");
    assert_eq!(nf["boundary"], 0, "free motor: {nf}");
    let speed = format!("{:?}", num(&nf["hub_speed"]));
    let mut args = vec!["frequencies", "--json", "--hub-speed", &speed];
    if nf["softening"] == true {
        args.push("--softening");
    }
    let cli: Value = serde_json::from_str(&run_cli(TWIN, &args)).expect("CLI JSON");
    let want = cli["frequencies_hz"].as_array().expect("CLI frequencies");
    assert_eq!(f.len(), want.len(), "{nf} vs {cli}");
    for (g, w) in f.iter().zip(want) {
        assert!(
            (num(g) - num(w)).abs() <= 1e-6 * num(w),
            "recorded {g} Hz vs CLI {w} Hz at {speed} rad/s"
        );
    }
    // Near rest the first mode is the README's 4.1815 Hz, raised a little by the speed.
    assert!(
        num(&f[0]) >= 4.18 && num(&f[0]) < 4.5,
        "{f:?} at {speed} rad/s"
    );
    let keys = ch["/diagnostics"]["keys"].as_array().expect("keys");
    assert!(keys.iter().any(|k| k == "applied_torque_nm"), "{keys:?}");

    // The effort shows the torque for the 1 s it was held: 200 samples at 200 Hz (±1 for
    // where the hold starts between two publish instants), and only that torque or 0.
    let effort = js["effort"].as_array().expect("effort");
    let held: Vec<f64> = effort
        .iter()
        .filter(|e| num(&e[1]) != 0.0)
        .map(|e| num(&e[0]) * 1e-9)
        .collect();
    assert!(
        effort
            .iter()
            .all(|e| num(&e[1]) == 0.0 || num(&e[1]) == TORQUE),
        "only 0 or {TORQUE} N·m"
    );
    assert!(
        (held.len() as f64 - RATE_HZ).abs() <= 1.0,
        "{} samples with the torque",
        held.len()
    );
    let hold = held[held.len() - 1] - held[0];
    assert!((hold - 1.0).abs() <= 1.5 / RATE_HZ, "held for {hold} s");
    assert_eq!(effort[0][2], json!(["motor_joint", "hub_joint"]));
}

#[test]
fn top_level_record_finishes_the_file_on_sigterm() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let file = scratch("term.mcap");
    let file_s = file.to_string_lossy().into_owned();
    let bench = Bench::new(rclpy.clone());
    // `sff_twin --record F` (no subcommand) is the node too; the bench adds `run`, so spawn
    // the binary directly, with the domain from the environment.
    let mut twin = bench.spawn("sff_twin", Path::new(TWIN), &["--record", &file_s], &[]);
    std::thread::sleep(secs(2.0));
    assert!(twin.is_running(), "{}", twin.stderr_text());
    let pid = libc::pid_t::try_from(twin.pid()).expect("pid");
    // SAFETY: kill(2) only sends a signal to our own child, the `timeout` wrapper, which
    // passes SIGTERM on to the node.
    unsafe {
        libc::kill(pid, libc::SIGTERM);
    }
    let status = twin.wait_exit(secs(10.0));
    assert!(
        status.success() || status.code() == Some(124),
        "SIGTERM: {status}\n{}",
        twin.stderr_text()
    );
    let r = read_back(&rclpy, &file);
    assert_eq!(r["has_summary"], true, "{r}");
    let js = &r["channels"]["/joint_states"];
    assert!(num(&js["count"]) > 100.0, "{r}");
    assert!(
        r["channels"]["/tip_deflection"]["count"] == js["count"],
        "{r}"
    );
}
