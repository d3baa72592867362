//! The first call from a new service client of an already-running rclpy process is answered
//! at once.
//!
//! The client's request writer is new: Fast DDS matches the twin's request reader and sends
//! the request before RustDDS has matched that writer. Unpatched, RustDDS dropped it and the
//! request was repaired only at Fast DDS's periodic heartbeat, ≈ 3 s later; the patched
//! RustDDS keeps it until the match (`vendor/patches/rustdds/0004`) and its pre-emptive
//! ACKNACK brings the writer's HEARTBEAT at once (`0003`; docs/UPSTREAM_RUSTDDS.md).
//!
//! `first_calls.py` keeps one node for the whole run, makes one warm-up call (the answer may
//! need computing; later ones come from the cache), then per trial creates a new client,
//! calls `get_natural_frequencies` once, times that call and destroys the client. Even
//! trials call once `service_is_ready()` holds (polled every millisecond, as an executor
//! would); odd trials call right after creating the client, which gives RustDDS the least
//! time to learn of the new writer. A call counts if its answer is a success and came within
//! [`ANSWER_WITHIN_S`]. The ignored `first_call_on_a_loaded_machine_is_answered_within_100_ms`
//! measures the same with both cores kept busy by a load the test starts (200 trials; run it
//! with `cargo test --test ros_first_call -- --ignored`).

mod common;
mod node_support;

use common::{Bench, ensure_rclpy, secs};
use node_support::BusyLoad;
use serde_json::{Value, json};

const BIN: &str = env!("CARGO_BIN_EXE_sff_twin");

/// Longest accepted time from a first request to its answer [s].
const ANSWER_WITHIN_S: f64 = 0.1;
/// Share of trials that must be answered in time [%].
const REQUIRED_PERCENT: f64 = 99.0;

/// Trials: the CI count, or the full one under `SFF_TWIN_LONG=1`.
fn trials() -> usize {
    if std::env::var("SFF_TWIN_LONG").is_ok_and(|v| v == "1") {
        300
    } else {
        100
    }
}

/// Trials on a loaded machine.
const LOADED_TRIALS: usize = 200;

#[test]
fn first_call_from_a_new_client_is_answered_within_100_ms() {
    first_calls(trials(), "");
}

/// A measurement of the margin, not run in CI: it takes minutes and judges the machine as
/// much as the twin.
#[test]
#[ignore = "a measurement on a loaded machine: 200 trials"]
fn first_call_on_a_loaded_machine_is_answered_within_100_ms() {
    let _load = BusyLoad::start();
    first_calls(LOADED_TRIALS, ", both cores busy");
}

/// `trials` first calls of new clients; `what` labels the report.
fn first_calls(trials: usize, what: &str) {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let mut twin = bench.node(BIN, &["run"]);
    let request = json!({"hub_speed": 0.0, "boundary": 0}).to_string();
    let count = trials.to_string();
    let mut peer = bench.peer(
        "first_calls.py",
        &[
            "--service",
            "get_natural_frequencies",
            "--type",
            "sff_twin_msgs/srv/GetNaturalFrequencies",
            "--request",
            &request,
            "--count",
            &count,
            "--max-seconds",
            "500",
        ],
    );
    let warm = peer.expect_event("warm", secs(60.0));
    assert_eq!(warm["response"]["success"], true, "warm-up call: {warm}");
    let frequencies = warm["response"]["frequencies_hz"].clone();
    assert!(
        frequencies.as_array().is_some_and(|f| !f.is_empty()),
        "warm-up call returned no frequencies: {warm}"
    );

    let events = peer.collect_until("done", secs(480.0));
    peer.expect_success(secs(10.0));
    let calls: Vec<&Value> = events.iter().filter(|e| e["event"] == "call").collect();
    assert_eq!(calls.len(), trials, "one call per trial");
    let mut elapsed: Vec<f64> = Vec::with_capacity(trials);
    for c in &calls {
        // Every answer is the same question's: the cached one of the warm-up call.
        assert_eq!(c["response"]["success"], true, "call {c}");
        assert_eq!(
            c["response"]["frequencies_hz"], frequencies,
            "call {} answered differently from the warm-up call",
            c["index"]
        );
        elapsed.push(
            c["elapsed_s"]
                .as_f64()
                .unwrap_or_else(|| panic!("elapsed_s is not a number in {c}")),
        );
    }
    let in_time = elapsed.iter().filter(|&&e| e <= ANSWER_WITHIN_S).count();
    elapsed.sort_by(f64::total_cmp);
    let at = |q: f64| elapsed[((elapsed.len() - 1) as f64 * q).round() as usize] * 1e3;
    let percent = 100.0 * in_time as f64 / trials as f64;
    eprintln!(
        "first get_natural_frequencies call of a new client in a running process{what}: \
         {in_time}/{trials} answered within {:.0} ms ({percent:.1} %); median {:.1} ms, \
         p99 {:.1} ms, max {:.1} ms",
        ANSWER_WITHIN_S * 1e3,
        at(0.5),
        at(0.99),
        at(1.0)
    );
    assert!(
        percent >= REQUIRED_PERCENT,
        "{in_time}/{trials} first calls answered within {ANSWER_WITHIN_S} s ({percent:.1} %), \
         at least {REQUIRED_PERCENT} % required; slowest {:.3} s",
        at(1.0) / 1e3
    );
    assert!(twin.is_running(), "the twin must still run");
}
