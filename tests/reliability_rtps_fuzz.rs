//! Hostile RTPS on the twin's own DDS ports, end to end: the node keeps serving.
//!
//! - The reproducer `tests/corpus/rtps/heartbeat-wedge.bin` (61 forged datagrams: a fake
//!   RustDDS participant whose SEDP writer then claims 9.2e11 sequence numbers; it wedged the
//!   event loop and made the node allocate GBs before rustdds patch 0001), replayed as its
//!   README prescribes to a running twin, changes nothing: the rate at an existing rclpy
//!   subscriber is held, resident memory stays within 5 MB of its level before, and a torque
//!   is still taken.
//! - A seeded fuzz of the wire (`tests/peers/rtps_spray.py`: mutations of captured real
//!   traffic between the twin and rclpy peers, `tests/corpus/rtps/twin-rclpy.bin`, and of the
//!   reproducer, plus datagrams made from nothing), in batches; after each batch the twin is
//!   alive, serves its existing subscriber and a new one at its rate, takes a torque and stays
//!   under a memory bound; at the end it stops on SIGTERM within 2 s. CI: 5 batches of 10 000
//!   datagrams; `SFF_TWIN_LONG=1`: 40 batches of 25 000.
//!
//! Every datagram goes to 127.0.0.1 (and, inside the loopback-only namespace, to the SPDP
//! multicast group on lo), to the ports the twin's own process has open.

mod common;
mod node_support;

use std::time::{Duration, Instant};

use common::{Bench, Proc, ensure_rclpy, secs};
use node_support::*;
use serde_json::Value;

const REPRODUCER: &str = "tests/corpus/rtps/heartbeat-wedge.bin";
const TRAFFIC: &str = "tests/corpus/rtps/twin-rclpy.bin";
/// Messages per 0.5 s window at the default 200 Hz.
const FULL_WINDOW: u64 = 100;
/// A window counts as "at the rate" with at least this many (10 % for window edges and the
/// Python subscriber's own scheduling on two loaded cores).
const HELD_WINDOW: u64 = 90;
/// Growth of resident memory the replay may cause [KiB] (the acceptance bound, 5 MB).
const REPLAY_RSS_GROWTH_KIB: u64 = 5 * 1000;
/// Resident memory the twin may reach during the fuzz [KiB]: its working set at rest is
/// ~20–30 MiB; every remote participant and endpoint a forged announcement makes it learn is
/// kept until its lease ends, so the bound is generous but far from the GBs of a defect.
const FUZZ_RSS_BOUND_KIB: u64 = 128 * 1024;

fn repo_file(rel: &str) -> String {
    format!("{}/{rel}", env!("CARGO_MANIFEST_DIR"))
}

fn long() -> bool {
    std::env::var("SFF_TWIN_LONG").is_ok_and(|v| v == "1")
}

/// Sprays the twin (`pid`) with `args` and returns the sprayer's `sent` event.
fn spray(bench: &Bench, pid: u32, args: &[&str]) -> Value {
    let pid = pid.to_string();
    let domain = bench.domain_id().to_string();
    let mut all = vec!["--pid", pid.as_str(), "--domain", domain.as_str()];
    if bench.in_namespace() {
        all.push("--multicast");
    }
    all.extend_from_slice(args);
    let mut p = bench.peer("rtps_spray.py", &all);
    p.expect_event("targets", secs(20.0));
    let sent = p.expect_event("sent", secs(300.0));
    p.expect_success(secs(10.0));
    sent
}

/// A subscriber counting joint_states per 0.5 s window (not yet waited for).
fn start_counter(bench: &Bench) -> Proc {
    bench.peer(
        "count_watch.py",
        &["--window", "0.5", "--max-seconds", "590"],
    )
}

/// A subscriber counting joint_states per 0.5 s window, subscribed.
fn counter(bench: &Bench) -> Proc {
    let mut c = start_counter(bench);
    c.expect_event("ready", secs(30.0));
    c
}

/// The next window's count.
fn window(c: &mut Proc) -> u64 {
    c.expect_event("window", secs(10.0))["count"]
        .as_u64()
        .expect("count")
}

/// Waits until `c` receives at the full rate (panics after `within`).
fn until_full_rate(c: &mut Proc, within: Duration, what: &str) {
    let deadline = Instant::now() + within;
    let mut seen = Vec::new();
    loop {
        let n = window(c);
        if n >= HELD_WINDOW {
            return;
        }
        seen.push(n);
        assert!(
            Instant::now() < deadline,
            "{what}: never at the full rate (windows of 0.5 s: {seen:?})"
        );
    }
}

/// Publishes `value` on torque_cmd from a fresh process (see [`torque_is_taken`]).
fn publish_torque(bench: &Bench, value: f64) -> Proc {
    let messages = format!("[{{\"data\": {value}}}]");
    bench.peer(
        "pub.py",
        &[
            "--topic",
            "/torque_cmd",
            "--type",
            "std_msgs/msg/Float64",
            "--messages",
            &messages,
        ],
    )
}

/// Waits until the twin applies the torque `value` that `publisher` sends.
fn torque_taken(watch: &mut Proc, mut publisher: Proc, value: f64, what: &str) {
    assert!(
        wait_for_torque(watch, value, secs(20.0)).is_some(),
        "{what}: the torque {value} N·m was not applied"
    );
    publisher.expect_success(secs(30.0));
}

/// Publishes `value` on torque_cmd from a fresh process and waits until the twin applies it.
fn torque_is_taken(bench: &Bench, watch: &mut Proc, value: f64, what: &str) {
    let publisher = publish_torque(bench, value);
    torque_taken(watch, publisher, value, what);
}

/// Stops the twin with SIGTERM and asserts that it is gone within 2 s.
fn stops_on_sigterm(twin: &mut Proc, pid: u32) {
    let start = Instant::now();
    // SAFETY: kill(2) only sends a signal, to the twin process the test started.
    unsafe {
        libc::kill(pid as libc::pid_t, libc::SIGTERM);
    }
    while std::path::Path::new(&format!("/proc/{pid}/stat")).exists()
        && !std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|s| s.contains(") Z "))
    {
        assert!(
            start.elapsed() < secs(2.0),
            "the twin did not stop within 2 s of SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    eprintln!(
        "twin stopped {:.2} s after SIGTERM",
        start.elapsed().as_secs_f64()
    );
    twin.wait_exit(secs(10.0));
}

#[test]
fn the_heartbeat_wedge_reproducer_changes_nothing() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let mut twin = start_twin(&bench, &["-p", "command.timeout_s:=0.0"]);
    let pid = twin_pid(&twin);
    let mut counts = counter(&bench);
    let mut watch = bench.peer("joint_watch.py", &["--max-seconds", "590"]);
    watch.expect_event("first", secs(30.0));
    until_full_rate(&mut counts, secs(30.0), "before the replay");
    // The level before: the highest of four seconds at the full rate, and the counts then.
    let mut before = 0;
    let mut counts_before = Vec::new();
    for _ in 0..8 {
        counts_before.push(window(&mut counts));
        before = before.max(rss_kib(pid));
    }

    let sent = spray(&bench, pid, &["--replay", &repo_file(REPRODUCER)]);
    eprintln!("reproducer replayed: {sent}");
    let mut peak = 0;
    let mut counts_after = Vec::new();
    for _ in 0..8 {
        counts_after.push(window(&mut counts));
        peak = peak.max(rss_kib(pid));
    }
    eprintln!(
        "windows of 0.5 s (full {FULL_WINDOW}): {counts_before:?} before the replay, \
         {counts_after:?} after; RSS {before} KiB before, {peak} KiB peak after"
    );
    // Over the 4 s after the replay: at least 90 % of the messages at the full rate (a
    // window's count alone varies with the Python subscriber's scheduling).
    let received: u64 = counts_after.iter().sum();
    let full = FULL_WINDOW * counts_after.len() as u64;
    assert!(
        received * 10 >= full * 9,
        "the rate was not held after the replay: {received} of {full} messages in 4 s \
         ({counts_after:?} per 0.5 s; before: {counts_before:?})"
    );
    assert!(
        peak <= before + REPLAY_RSS_GROWTH_KIB,
        "resident memory grew from {before} KiB to {peak} KiB after the replay"
    );
    torque_is_taken(&bench, &mut watch, 0.25, "after the replay");
    assert!(twin.is_running(), "the twin must still run");
    stops_on_sigterm(&mut twin, pid);
}

#[test]
fn a_fuzzed_wire_leaves_the_twin_serving() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let (batches, per_batch) = if long() { (40, 25_000) } else { (5, 10_000) };
    let mut twin = start_twin(&bench, &["-p", "command.timeout_s:=0.0"]);
    let pid = twin_pid(&twin);
    let mut counts = counter(&bench);
    let mut watch = bench.peer("joint_watch.py", &["--max-seconds", "590"]);
    watch.expect_event("first", secs(30.0));
    until_full_rate(&mut counts, secs(30.0), "before the fuzz");
    let start_rss = rss_kib(pid);
    let per = per_batch.to_string();
    let (traffic, reproducer) = (repo_file(TRAFFIC), repo_file(REPRODUCER));
    let mut total = 0;
    let mut peak = start_rss;
    for seed in 1..=batches {
        let seed_arg = seed.to_string();
        let sent = spray(
            &bench,
            pid,
            &[
                "--corpus",
                &traffic,
                &reproducer,
                "--seed",
                &seed_arg,
                "--count",
                &per,
            ],
        );
        total += sent["datagrams"].as_u64().expect("datagrams");
        let what = format!("after batch {seed} (seed {seed}, {total} datagrams in all)");
        assert!(twin.is_running(), "{what}: the twin died");
        // A new subscriber and a new torque publisher, started together.
        let mut fresh = start_counter(&bench);
        let torque = 0.01 * seed as f64;
        let publisher = publish_torque(&bench, torque);
        // The existing subscriber: back at the rate within a few windows.
        until_full_rate(
            &mut counts,
            secs(10.0),
            &format!("{what}, existing subscriber"),
        );
        fresh.expect_event("ready", secs(30.0));
        until_full_rate(&mut fresh, secs(20.0), &format!("{what}, new subscriber"));
        drop(fresh);
        torque_taken(&mut watch, publisher, torque, &what);
        let rss = rss_kib(pid);
        peak = peak.max(rss);
        eprintln!("{what}: RSS {rss} KiB (start {start_rss} KiB)");
        assert!(
            rss <= FUZZ_RSS_BOUND_KIB,
            "{what}: resident memory {rss} KiB over the bound {FUZZ_RSS_BOUND_KIB} KiB"
        );
    }
    eprintln!(
        "fuzz: {total} datagrams in {batches} batches; RSS {start_rss} KiB at the start, peak \
         {peak} KiB"
    );
    assert!(
        total >= (batches * per_batch) as u64,
        "only {total} datagrams sent"
    );
    stops_on_sigterm(&mut twin, pid);
}
