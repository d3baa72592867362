//! What the `ros_node_*` tests share: starting the twin as `sff_twin run` inside the test's
//! namespace, running a scripted rclpy session against it (`tests/peers/node_session.py`),
//! and reading the answers.

#![allow(
    dead_code,
    reason = "each test binary uses a different part of the shared helpers"
)]

use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::common::{Bench, Proc, secs};

/// The twin binary under test.
pub(crate) const TWIN: &str = env!("CARGO_BIN_EXE_sff_twin");

/// Starts `sff_twin run` with `args` (and the bench's domain id).
pub(crate) fn start_twin(bench: &Bench, args: &[&str]) -> Proc {
    let mut all = vec!["run"];
    all.extend_from_slice(args);
    bench.node(TWIN, &all)
}

/// Runs `steps` in one rclpy session and returns every event it wrote, in order.
pub(crate) fn session(bench: &Bench, steps: &[Value], max_seconds: f64) -> Vec<Value> {
    let script = Value::Array(steps.to_vec()).to_string();
    let max = format!("{max_seconds}");
    let mut peer = bench.peer(
        "node_session.py",
        &["--script", &script, "--max-seconds", &max],
    );
    let events = peer.collect_until("done", secs(max_seconds + 10.0));
    peer.expect_success(secs(15.0));
    events
}

/// The `reply` events of service `name`, in order.
pub(crate) fn replies<'a>(events: &'a [Value], name: &str) -> Vec<&'a Value> {
    events
        .iter()
        .filter(|e| e["event"] == "reply" && e["name"] == name)
        .map(|e| &e["response"])
        .collect()
}

/// The `message` events (from `last` / `until`) of `topic`, in order.
pub(crate) fn messages<'a>(events: &'a [Value], topic: &str) -> Vec<&'a Value> {
    events
        .iter()
        .filter(|e| e["event"] == "message" && e["topic"] == topic)
        .map(|e| &e["message"])
        .collect()
}

/// The messages of the `n`-th `dump` of `topic`.
pub(crate) fn dump<'a>(events: &'a [Value], topic: &str, n: usize) -> Vec<&'a Value> {
    events
        .iter()
        .filter(|e| e["event"] == "messages" && e["topic"] == topic)
        .nth(n)
        .unwrap_or_else(|| panic!("no dump #{n} of {topic}"))["messages"]
        .as_array()
        .expect("dump has messages")
        .iter()
        .map(|m| &m["m"])
        .collect()
}

/// A header stamp in s.
pub(crate) fn stamp(msg: &Value) -> f64 {
    let s = &msg["header"]["stamp"];
    s["sec"].as_f64().expect("sec") + s["nanosec"].as_f64().expect("nanosec") * 1e-9
}

/// A number from a JSON value.
pub(crate) fn num(v: &Value) -> f64 {
    v.as_f64()
        .unwrap_or_else(|| panic!("expected a number, got {v}"))
}

/// The value of key `key` in the first status of a `/diagnostics` message.
pub(crate) fn diag<'a>(msg: &'a Value, key: &str) -> &'a str {
    msg["status"][0]["values"]
        .as_array()
        .expect("status values")
        .iter()
        .find(|kv| kv["key"] == key)
        .unwrap_or_else(|| panic!("no diagnostic key {key} in {msg}"))["value"]
        .as_str()
        .expect("value text")
}

/// Script step: subscribe to `topic` of `ty`.
pub(crate) fn subscribe(topic: &str, ty: &str) -> Value {
    json!({"op": "subscribe", "topic": topic, "type": ty})
}

/// Script step: call `name` of `ty` with `request`.
pub(crate) fn call(name: &str, ty: &str, request: Value) -> Value {
    json!({"op": "call", "name": name, "type": ty, "request": request})
}

/// Script step: pause (`true`) or resume.
pub(crate) fn pause(on: bool) -> Value {
    call("/pause", "std_srvs/srv/SetBool", json!({"data": on}))
}

/// Script step: advance `n` physics steps (the twin must be paused).
pub(crate) fn step(n: u32) -> Value {
    call("/step", "sff_twin_msgs/srv/Step", json!({"steps": n}))
}

/// Script step: process callbacks for `s` seconds.
pub(crate) fn spin(s: f64) -> Value {
    json!({"op": "spin", "seconds": s})
}

/// Script step: report the latest message of `topic`.
pub(crate) fn last(topic: &str) -> Value {
    json!({"op": "last", "topic": topic})
}

/// The standard opening: record joint_states and /diagnostics and wait for the twin.
pub(crate) fn opening() -> Vec<Value> {
    vec![
        subscribe("/joint_states", "sensor_msgs/msg/JointState"),
        subscribe("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray"),
        json!({"op": "wait_service", "name": "/step", "type": "sff_twin_msgs/srv/Step", "timeout": 30.0}),
        json!({"op": "wait_topic", "topic": "/joint_states", "count": 5, "timeout": 30.0}),
    ]
}

/// The twin's own pid: the child of the `timeout` wrapper [`Proc::pid`] names.
pub(crate) fn twin_pid(p: &Proc) -> u32 {
    let path = format!("/proc/{0}/task/{0}/children", p.pid());
    let deadline = Instant::now() + secs(10.0);
    loop {
        if let Some(pid) = std::fs::read_to_string(&path)
            .ok()
            .and_then(|s| s.split_whitespace().next().and_then(|x| x.parse().ok()))
        {
            return pid;
        }
        if Instant::now() > deadline {
            p.fail("no child process under the timeout wrapper");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Resident memory of `pid` [KiB].
pub(crate) fn rss_kib(pid: u32) -> u64 {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).expect("status");
    s.lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .expect("VmRSS")
}

/// Reads `joint_watch.py` events until a `change` to `effort[0] == value` (to 1e-12) or until
/// `window` passes (`None`); a watcher `error` event fails the test.
pub(crate) fn wait_for_torque(watch: &mut Proc, value: f64, window: Duration) -> Option<Value> {
    let deadline = Instant::now() + window;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return None;
        }
        let line = watch.next_line(left)?;
        let v: Value =
            serde_json::from_str(&line).unwrap_or_else(|e| watch.fail(&format!("{e}: {line}")));
        if v["event"] == "error" {
            watch.fail(&format!("watcher failed: {}", v["reason"]));
        }
        if v["event"] == "change"
            && v["value"]
                .as_f64()
                .is_some_and(|x| (x - value).abs() < 1e-12)
        {
            return Some(v);
        }
    }
}

/// One busy process per CPU, at normal priority, for as long as the value lives: a machine
/// whose cores are all taken, as when other builds run beside the twin.
pub(crate) struct BusyLoad {
    children: Vec<std::process::Child>,
}

impl BusyLoad {
    pub(crate) fn start() -> Self {
        let cpus = std::thread::available_parallelism().map_or(2, usize::from);
        let children = (0..cpus)
            .map(|_| {
                std::process::Command::new("sh")
                    .args(["-c", "while :; do :; done"])
                    .spawn()
                    .expect("start a busy loop")
            })
            .collect();
        eprintln!("busy load: {cpus} busy processes");
        BusyLoad { children }
    }
}

impl Drop for BusyLoad {
    fn drop(&mut self) {
        for child in &mut self.children {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}
