//! The node's guard over its own process (`src/ros/guard.rs`), each limit tripped on purpose
//! with the test-only knobs the README documents, against a real rclpy subscriber of
//! `/diagnostics`:
//!
//! - memory: `SFF_TWIN_TEST_BALLAST_MB=600` makes the twin hold 600 MiB two seconds after
//!   start, over the default `sim.max_rss_mb` of 512: `/diagnostics` reports ERROR naming the
//!   limit, then the twin exits with status 3 and says why on stderr;
//! - middleware stall: `SFF_TWIN_TEST_DROP_PROBES=1` makes the guard discard its liveliness
//!   probes, as if the middleware delivered none: with `sim.middleware_stall_s:=1.0` the ERROR
//!   comes after about a second; with `sim.middleware_stall_exit:=true` the twin then exits with
//!   status 3, without it the twin keeps running and reporting;
//! - and without a knob, the guard reports the twin's resident memory and a middleware silence
//!   far under the limit, and stays OK.

mod common;
mod node_support;

use std::time::{Duration, Instant};

use common::{Bench, Proc, ensure_rclpy, secs};
use node_support::*;
use serde_json::{Value, json};

const GUARD_EXIT_STATUS: i32 = 3;

fn start_twin_env(bench: &Bench, args: &[&str], env: &[(&str, &str)]) -> Proc {
    let domain = bench.domain_id().to_string();
    let mut all = vec!["run"];
    all.extend_from_slice(args);
    all.extend_from_slice(&["--domain-id", &domain]);
    bench.spawn("sff_twin", std::path::Path::new(TWIN), &all, env)
}

fn diagnostics_watch(bench: &Bench) -> Proc {
    bench.peer(
        "echo.py",
        &[
            "--topic",
            "/diagnostics",
            "--type",
            "diagnostic_msgs/msg/DiagnosticArray",
            "--max-seconds",
            "120",
        ],
    )
}

/// The first `/diagnostics` message at ERROR within `within`.
fn first_error(watch: &mut Proc, within: Duration) -> Value {
    let deadline = Instant::now() + within;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        assert!(
            !left.is_zero(),
            "no ERROR on /diagnostics within {within:?}"
        );
        let m = watch.expect_event("msg", left);
        if m["data"]["status"][0]["level"] == json!([2]) {
            return m["data"].clone();
        }
    }
}

/// The message of the first status of a `/diagnostics` message.
fn message(msg: &Value) -> &str {
    msg["status"][0]["message"].as_str().expect("message")
}

fn exit_code(twin: &mut Proc, within: Duration) -> Option<i32> {
    twin.wait_exit(within).code()
}

#[test]
fn resident_memory_over_the_limit_reports_error_and_exits_with_status_3() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let mut watch = diagnostics_watch(&bench);
    watch.expect_event("subscribed", secs(30.0));
    let mut twin = start_twin_env(&bench, &[], &[("SFF_TWIN_TEST_BALLAST_MB", "600")]);
    let msg = first_error(&mut watch, secs(30.0));
    let text = message(&msg);
    eprintln!("memory guard: {text}");
    assert!(
        text.contains("sim.max_rss_mb = 512") && text.contains("status 3"),
        "{text}"
    );
    let mb: f64 = diag(&msg, "resident_memory_mb").parse().expect("MiB");
    assert!(mb > 512.0, "reported {mb} MiB");
    assert_eq!(exit_code(&mut twin, secs(10.0)), Some(GUARD_EXIT_STATUS));
    let stderr = twin.stderr_text();
    assert!(
        stderr.contains("is over sim.max_rss_mb"),
        "stderr says why: {stderr}"
    );
}

#[test]
fn a_stalled_middleware_reports_error_and_exits_where_configured() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let mut watch = diagnostics_watch(&bench);
    watch.expect_event("subscribed", secs(30.0));

    // Report only (the default): ERROR, and the twin keeps running.
    let mut twin = start_twin_env(
        &bench,
        &["-p", "sim.middleware_stall_s:=1.0"],
        &[("SFF_TWIN_TEST_DROP_PROBES", "1")],
    );
    let msg = first_error(&mut watch, secs(30.0));
    let text = message(&msg);
    eprintln!("stall guard, report only: {text}");
    assert!(
        text.contains("event loop is stalled") && !text.contains("exits"),
        "{text}"
    );
    let silent: f64 = diag(&msg, "middleware_silence_s").parse().expect("s");
    assert!(silent >= 1.0, "silence {silent} s");
    std::thread::sleep(Duration::from_secs(2));
    assert!(twin.is_running(), "report only: the twin must keep running");
    twin.stop();

    // With the exit: status 3.
    let mut twin = start_twin_env(
        &bench,
        &[
            "-p",
            "sim.middleware_stall_s:=1.0",
            "-p",
            "sim.middleware_stall_exit:=true",
        ],
        &[("SFF_TWIN_TEST_DROP_PROBES", "1")],
    );
    assert_eq!(exit_code(&mut twin, secs(30.0)), Some(GUARD_EXIT_STATUS));
    let stderr = twin.stderr_text();
    assert!(
        stderr.contains("liveliness probes") && stderr.contains("status 3"),
        "stderr says why: {stderr}"
    );
}

#[test]
fn an_untroubled_twin_reports_its_memory_and_a_live_middleware() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let _twin = start_twin(&bench, &[]);
    let mut watch = diagnostics_watch(&bench);
    // Skip the first reports (the probe's first round trip and the subscriber's match).
    let mut last = Value::Null;
    for _ in 0..4 {
        last = watch.expect_event("msg", secs(30.0));
    }
    let msg = &last["data"];
    assert_eq!(msg["status"][0]["level"], json!([0]), "{msg}");
    let mb: f64 = diag(msg, "resident_memory_mb").parse().expect("MiB");
    let silent: f64 = diag(msg, "middleware_silence_s").parse().expect("s");
    eprintln!("untroubled: {mb} MiB resident, middleware silent for {silent} s");
    assert!((5.0..512.0).contains(&mb), "{mb} MiB");
    assert!(silent < 1.0, "the probe must come back: silent {silent} s");
    assert_eq!(diag(msg, "rt_threads_demoted"), "0");
}
