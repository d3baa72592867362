//! `launch/sff_twin.launch.py`: it parses as Python, declares its arguments and builds its
//! process from `launch`'s standard actions; the command line it produces (for a namespace,
//! a node name, a parameter file, extra overrides and a recording) is accepted by the binary,
//! which runs with it: the node comes up under the launched name and namespace with the
//! parameter file applied, and the recording it was asked for holds that namespace's topics.

mod common;

use std::path::Path;
use std::process::Command;

use common::{Bench, ensure_rclpy, secs};
use serde_json::Value;

const TWIN: &str = env!("CARGO_BIN_EXE_sff_twin");

fn repo(p: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(p)
        .to_string_lossy()
        .into_owned()
}

#[test]
fn the_launch_command_line_runs_the_node() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("launch");
    std::fs::create_dir_all(&dir).expect("scratch dir");
    let record = dir.join(format!("{}_launch.mcap", std::process::id()));
    let _ = std::fs::remove_file(&record);
    let args = [
        format!("binary:={TWIN}"),
        "namespace:=/arm2".to_string(),
        "node_name:=twin2".to_string(),
        format!(
            "params_file:={}",
            repo("config/presets/paper_section4.yaml")
        ),
        format!("record:={}", record.display()),
        "params:=command.timeout_s:=0.0 sim.publish_rate_hz:=100.0".to_string(),
    ];
    let out = Command::new(&rclpy.python)
        .arg(repo("tests/peers/launch_command.py"))
        .arg(repo("launch/sff_twin.launch.py"))
        .args(&args)
        .output()
        .expect("run launch_command.py");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).expect("JSON");
    for f in ["generate_launch_description", "twin_command"] {
        assert!(
            v["functions"].as_array().unwrap().iter().any(|x| x == f),
            "{v}"
        );
    }
    for i in [
        "DeclareLaunchArgument",
        "ExecuteProcess",
        "LaunchConfiguration",
    ] {
        assert!(
            v["imports"].as_array().unwrap().iter().any(|x| x == i),
            "{v}"
        );
    }
    for a in [
        "binary",
        "namespace",
        "node_name",
        "params_file",
        "record",
        "params",
    ] {
        assert!(
            v["arguments"].as_array().unwrap().iter().any(|x| x == a),
            "{v}"
        );
    }
    let cmd: Vec<String> = v["command"]
        .as_array()
        .expect("command")
        .iter()
        .map(|s| s.as_str().expect("string").to_string())
        .collect();
    assert_eq!(cmd[0], TWIN);
    assert!(cmd.iter().any(|a| a == "--ros-args"), "{cmd:?}");

    // The binary accepts it: run it (in the test's namespace, with its domain) for 2 s.
    let bench = Bench::new(rclpy.clone());
    let argv: Vec<&str> = cmd[1..].iter().map(String::as_str).collect();
    let mut node = bench.spawn("sff_twin (launched)", Path::new(TWIN), &argv, &[]);
    std::thread::sleep(secs(2.5));
    assert!(
        node.is_running(),
        "the launched command line was refused:\n{}",
        node.stderr_text()
    );
    let status = node.stop().expect("status");
    let log = node.stderr_text();
    assert!(status.success(), "{status}\n{log}");
    assert!(log.contains("/arm2/twin2 running on domain"), "{log}");
    assert!(
        log.contains("publish 100 Hz"),
        "the override applied: {log}"
    );

    // The recording holds the launched namespace's topics; the preset's payload is in the
    // frequencies it published (section 4 of the paper: not the default arm's 4.18 Hz).
    let read = Command::new(&rclpy.python)
        .arg(repo("tests/peers/read_mcap.py"))
        .arg(&record)
        .output()
        .expect("read the recording");
    assert!(
        read.status.success(),
        "{}",
        String::from_utf8_lossy(&read.stderr)
    );
    let r: Value = serde_json::from_slice(&read.stdout).expect("JSON");
    let js = &r["channels"]["/arm2/joint_states"];
    assert!(js["count"].as_f64().unwrap_or(0.0) > 50.0, "{r}");
    let f = r["channels"]["/arm2/natural_frequencies"]["frequencies_hz"][0]
        .as_f64()
        .expect("a natural_frequencies message");
    assert!((f - 4.1815).abs() > 0.05, "preset applied: f1 = {f} Hz");
}
