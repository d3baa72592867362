//! A one-shot torque command reaches the twin, from a new publisher, every time.
//!
//! `ros2 topic pub --once torque_cmd std_msgs/msg/Float64 …` creates a participant and a
//! writer, waits for one matched subscription, publishes once and exits 0.1 s later. Its
//! Fast DDS writer matches the twin's reader first and sends HEARTBEAT and DATA before
//! RustDDS has matched the writer (Fast DDS answers RustDDS's request for the new writer's
//! announcement after 100 ms). The patched RustDDS keeps that DATA and takes it when it
//! matches the writer (`vendor/patches/rustdds/0004`), and its pre-emptive ACKNACK makes the
//! writer send a HEARTBEAT at once (`0003`) for what it did not keep. Unpatched, 5 of 100 such
//! trials reached a running twin and 3 of 30 a freshly started one (docs/UPSTREAM_RUSTDDS.md).
//!
//! - warm: one running twin; `one_shots.py` repeats the one-shot publish, each trial from a
//!   new DDS participant (a new rclpy context, which is what a new process brings on the
//!   wire);
//! - cold: per trial a new twin and a new one-shot participant, started together (the
//!   participants from one long-lived `one_shots.py`, as for warm);
//! - with the shipped profile: as warm, with `one_shots.py` run with
//!   `FASTDDS_DEFAULT_PROFILES_FILE=config/fastdds_publisher_profile.xml` (20 ms writer
//!   heartbeat), as a user who cannot change a publisher would (Fast DDS applies the default
//!   profile to every participant the process creates);
//! - the `set_torque` service from a fresh process applies its torque every time, and its
//!   `duration` ends it one `duration` of simulation time later.
//!
//! Delivery is seen where it matters, in the twin's output: `joint_states.effort[0]` is the
//! applied motor torque, watched by one long-lived rclpy subscriber. A trial counts only if
//! its value shows there within [`ARRIVAL_WINDOW_S`] of the publish; each kind must deliver
//! [`REQUIRED_PERCENT`] of 100 trials (`SFF_TWIN_LONG=1`: 200 warm). The three kinds run one
//! after the other: side by side they would measure each other's load. The same share on a
//! machine whose two cores a test load keeps busy is measured by the ignored
//! `one_shots_reach_the_twin_on_a_loaded_machine` (200 trials of each kind; run it with
//! `cargo test --test ros_one_shot -- --ignored`).

mod common;
mod node_support;

use std::sync::Mutex;
use std::time::Instant;

use common::{Bench, Proc, Rclpy, ensure_rclpy, secs};
use node_support::{BusyLoad, wait_for_torque};
use serde_json::{Value, json};

const BIN: &str = env!("CARGO_BIN_EXE_sff_twin");
/// The publisher-side Fast DDS profile the repository ships.
const PROFILE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/config/fastdds_publisher_profile.xml"
);

/// How long after the publish the torque must show in joint_states [s]. The publisher is gone
/// 0.1 s after its publish, so a dropped sample never arrives at all; the window only bounds
/// the wait, with room for a loaded machine (a delivered sample shows within tens of ms).
const ARRIVAL_WINDOW_S: f64 = 2.0;
/// Share of trials that must be delivered [%].
const REQUIRED_PERCENT: f64 = 99.0;
/// Trials of each kind on a loaded machine.
const LOADED_TRIALS: usize = 200;
/// Most trials in one bench.
const BENCH_TRIALS: usize = 50;
/// How long after a `set_torque` answer its torque must show in joint_states [s].
const APPLIED_WITHIN_S: f64 = 1.0;
/// Fresh-process `set_torque` calls.
const SERVICE_TRIALS: usize = 5;

/// The one-shot acceptance tests run one at a time (module docs).
static SERIAL: Mutex<()> = Mutex::new(());

/// Trial counts of the acceptance tests, warm and the others (a fresh twin, the shipped
/// profile): 100 each, or 200 warm under `SFF_TWIN_LONG=1`. With fewer trials a 99 %
/// bound means no miss at all, which a delivery rate just above 99 % fails by chance (20
/// trials: 1 run in 5 at 99 %); 100 trials test the bound itself.
fn trial_counts() -> (usize, usize) {
    if std::env::var("SFF_TWIN_LONG").is_ok_and(|v| v == "1") {
        (200, 100)
    } else {
        (100, 100)
    }
}

fn number(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} is not a number in {v}"))
}

/// Starts the joint_states watcher and checks the twin's first message.
fn watcher(bench: &Bench) -> Proc {
    let mut watch = bench.peer("joint_watch.py", &["--max-seconds", "580"]);
    let first = watch.expect_event("first", secs(30.0));
    assert_eq!(
        first["names"],
        json!(["motor_joint", "hub_joint"]),
        "joint names"
    );
    assert_eq!(first["value"], 0.0, "no torque applied at start");
    watch
}

/// Latencies [s] → "median / p99 / max" in ms.
fn summary(latencies: &mut [f64]) -> String {
    if latencies.is_empty() {
        return "none".into();
    }
    latencies.sort_by(f64::total_cmp);
    let at = |q: f64| latencies[((latencies.len() - 1) as f64 * q).round() as usize] * 1e3;
    format!(
        "median {:.0} ms, p99 {:.0} ms, max {:.0} ms",
        at(0.5),
        at(0.99),
        at(1.0)
    )
}

/// Prints the share of `trials` that `latencies` (one per delivered trial) make, with the
/// latencies' spread, and returns it [%].
fn report_share(what: &str, trials: usize, latencies: &mut [f64]) -> f64 {
    let delivered = latencies.len();
    let percent = 100.0 * delivered as f64 / trials as f64;
    eprintln!(
        "{what}: {delivered}/{trials} delivered within {ARRIVAL_WINDOW_S} s ({percent:.1} %); \
         publish to joint_states {}",
        summary(latencies)
    );
    percent
}

/// Asserts that `percent` of `trials` (from [`report_share`]) is at least `required_percent`.
fn assert_share(what: &str, trials: usize, percent: f64, required_percent: f64) {
    assert!(
        percent >= required_percent,
        "{what}: {percent:.1} % of {trials} delivered, at least {required_percent} % required"
    );
}

/// `trials` one-shot publishes to one running twin, each from a new DDS participant of one
/// `one_shots.py` process run with `env`, publishing `first`, `first + 0.001`, …; the
/// publish-to-joint_states latency [s] of each delivered one.
fn warm_trials(bench: &Bench, trials: usize, first: f64, env: &[(&str, &str)]) -> Vec<f64> {
    let mut twin = bench.node(BIN, &["run"]);
    let mut watch = watcher(bench);

    let count = trials.to_string();
    let first = first.to_string();
    let mut shots = bench.peer_env(
        "one_shots.py",
        &[
            "--count",
            &count,
            "--first",
            &first,
            "--step",
            "0.001",
            "--max-seconds",
            "500",
        ],
        env,
    );
    let events = shots.collect_until("done", secs(480.0));
    shots.expect_success(secs(10.0));
    let published: Vec<(f64, f64)> = events
        .iter()
        .filter(|e| e["event"] == "published")
        .map(|e| (number(e, "value"), number(e, "t")))
        .collect();
    assert_eq!(published.len(), trials, "one publish per trial");

    // Every change the watcher saw, drained until a window after the last publish.
    let mut seen: Vec<(f64, f64)> = Vec::new();
    let end = Instant::now() + secs(ARRIVAL_WINDOW_S);
    while let Some(line) = watch.next_line(end.saturating_duration_since(Instant::now())) {
        let v: Value =
            serde_json::from_str(&line).unwrap_or_else(|e| watch.fail(&format!("{e}: {line}")));
        if v["event"] == "change" {
            seen.push((number(&v, "value"), number(&v, "t")));
        }
    }
    let mut latencies = Vec::new();
    for (value, t) in &published {
        let arrival = seen
            .iter()
            .find(|(x, at)| (x - value).abs() < 1e-12 && *at >= *t - 1e-3)
            .map(|(_, at)| at - t);
        if let Some(latency) = arrival.filter(|&l| l <= ARRIVAL_WINDOW_S) {
            latencies.push(latency);
        }
    }
    assert!(twin.is_running(), "the twin must still run");
    latencies
}

/// The kinds of one-shot trial.
#[derive(Clone, Copy, PartialEq)]
enum Trials {
    /// One running twin; `one_shots.py` repeats the one-shot publish, each time from a new
    /// DDS participant.
    Warm,
    /// Per trial a new twin and a new one-shot participant, started together.
    FreshTwin,
    /// As [`Trials::Warm`], from a `one_shots.py` with `FASTDDS_DEFAULT_PROFILES_FILE` set
    /// to `config/fastdds_publisher_profile.xml`.
    ShippedProfile,
}

impl Trials {
    fn label(self) -> &'static str {
        match self {
            Trials::Warm => "one-shot torque_cmd, running twin (new participant per trial)",
            Trials::FreshTwin => "one-shot torque_cmd, twin and publisher started together",
            Trials::ShippedProfile => {
                "one-shot torque_cmd with config/fastdds_publisher_profile.xml, running twin"
            }
        }
    }

    /// Runs `trials` of them, each [`BENCH_TRIALS`] in a bench of their own (every process of
    /// a bench lives at most 10 min); the publish-to-joint_states latency [s] of each
    /// delivered one.
    fn run(self, rclpy: &Rclpy, trials: usize) -> Vec<f64> {
        let mut latencies = Vec::new();
        let mut done = 0;
        while done < trials {
            let n = BENCH_TRIALS.min(trials - done);
            let bench = Bench::new(rclpy.clone());
            latencies.extend(self.run_in(&bench, n, done));
            done += n;
        }
        latencies
    }

    /// Runs `trials` of them in `bench`, the first being trial `offset` of the run.
    fn run_in(self, bench: &Bench, trials: usize, offset: usize) -> Vec<f64> {
        let first = 0.001 * offset as f64;
        match self {
            // Distinct values per kind and trial, within the torque limit.
            Trials::Warm => warm_trials(bench, trials, 0.001 + first, &[]),
            Trials::ShippedProfile => warm_trials(
                bench,
                trials,
                -0.3 + first,
                &[("FASTDDS_DEFAULT_PROFILES_FILE", PROFILE)],
            ),
            Trials::FreshTwin => fresh_twin_trials(bench, trials, 0.3 + first),
        }
    }

    /// Runs `trials` of them, reports the share delivered and asserts [`REQUIRED_PERCENT`].
    fn accept(self, trials: usize) {
        let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
        let Some(rclpy) = ensure_rclpy() else { return };
        let mut latencies = self.run(&rclpy, trials);
        let percent = report_share(self.label(), trials, &mut latencies);
        assert_share(self.label(), trials, percent, REQUIRED_PERCENT);
    }
}

/// `trials` times a new twin and a new one-shot participant started together, one after the
/// other; the publish-to-joint_states latency [s] of each delivered one.
///
/// The participants come from one `one_shots.py --from-stdin` process, each a new rclpy
/// context (a new DDS participant on the wire, as a new process brings), so that a trial does
/// not pay Python's start-up of a few seconds. A trial starts only after the previous
/// participant is shut down and its twin stopped.
fn fresh_twin_trials(bench: &Bench, trials: usize, first: f64) -> Vec<f64> {
    // The watcher outlives fresh twins: it sees each new one's joint_states.
    let mut twin = bench.node(BIN, &["run"]);
    let mut watch = watcher(bench);
    twin.stop();
    let mut shots =
        bench.peer_with_input("one_shots.py", &["--from-stdin", "--max-seconds", "580"]);
    shots.expect_event("ready", secs(60.0));

    let mut latencies = Vec::new();
    for k in 0..trials {
        let value = format!("{:.3}", first + 0.001 * k as f64);
        twin = bench.node(BIN, &["run"]);
        shots.send_line(&format!("{k} {value}"));
        let published = shots.expect_event("published", secs(60.0));
        let (value, t) = (number(&published, "value"), number(&published, "t"));
        if let Some(change) = wait_for_torque(&mut watch, value, secs(ARRIVAL_WINDOW_S + 0.5)) {
            let latency = number(&change, "t") - t;
            if latency <= ARRIVAL_WINDOW_S {
                latencies.push(latency);
            }
        }
        shots.expect_event("closed", secs(10.0));
        assert!(twin.is_running(), "trial {k}: the twin must still run");
        twin.stop();
    }
    shots.close_input();
    shots.expect_event("done", secs(10.0));
    shots.expect_success(secs(10.0));
    latencies
}

#[test]
fn one_shot_torque_reaches_a_running_twin() {
    Trials::Warm.accept(trial_counts().0);
}

#[test]
fn one_shot_torque_reaches_a_fresh_twin() {
    Trials::FreshTwin.accept(trial_counts().1);
}

/// The shipped profile shortens the publisher's writer heartbeat; delivery must not depend on
/// it either way.
#[test]
fn one_shot_processes_with_the_shipped_profile_reach_the_twin() {
    Trials::ShippedProfile.accept(trial_counts().1);
}

/// The warm and cold one-shots while a load started here keeps both cores busy: a
/// measurement of the margin, not run in CI (it takes several minutes and judges the machine
/// as much as the twin).
#[test]
#[ignore = "a measurement on a loaded machine: 200 trials of each kind, several minutes"]
fn one_shots_reach_the_twin_on_a_loaded_machine() {
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let Some(rclpy) = ensure_rclpy() else { return };
    let _load = BusyLoad::start();
    let kinds = [Trials::Warm, Trials::FreshTwin];
    // Every share is reported before any is judged.
    let shares: Vec<f64> = kinds
        .iter()
        .map(|kind| {
            let mut latencies = kind.run(&rclpy, LOADED_TRIALS);
            report_share(
                &format!("{}, both cores busy", kind.label()),
                LOADED_TRIALS,
                &mut latencies,
            )
        })
        .collect();
    for (kind, percent) in kinds.iter().zip(shares) {
        assert_share(kind.label(), LOADED_TRIALS, percent, REQUIRED_PERCENT);
    }
}

#[test]
fn set_torque_from_fresh_processes_is_applied_and_ends_after_its_duration() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let mut twin = bench.node(BIN, &["run"]);
    let mut watch = watcher(&bench);

    for k in 0..SERVICE_TRIALS {
        let value = -0.1 * (k + 1) as f64;
        let req = json!([{"torque": value, "duration": 0.0}]).to_string();
        let mut call = bench.peer(
            "call.py",
            &[
                "--service",
                "set_torque",
                "--type",
                "sff_twin_msgs/srv/SetTorque",
                "--requests",
                &req,
                "--max-seconds",
                "40",
            ],
        );
        let resp = call.expect_event("response", secs(40.0));
        call.expect_success(secs(10.0));
        assert_eq!(
            resp["response"]["success"], true,
            "set_torque {value}: {resp}"
        );
        assert!(
            wait_for_torque(&mut watch, value, secs(APPLIED_WITHIN_S)).is_some(),
            "set_torque {value} (trial {k}) answered but never applied"
        );
    }

    // `duration`: held for 0.3 s of simulation time, then 0.
    let req = json!([{"torque": 0.25, "duration": 0.3}]).to_string();
    let mut call = bench.peer(
        "call.py",
        &[
            "--service",
            "set_torque",
            "--type",
            "sff_twin_msgs/srv/SetTorque",
            "--requests",
            &req,
        ],
    );
    let resp = call.expect_event("response", secs(40.0));
    call.expect_success(secs(10.0));
    assert_eq!(resp["response"]["success"], true, "{resp}");
    let on = wait_for_torque(&mut watch, 0.25, secs(APPLIED_WITHIN_S))
        .unwrap_or_else(|| watch.fail("set_torque 0.25 for 0.3 s never applied"));
    let off = wait_for_torque(&mut watch, 0.0, secs(2.0))
        .unwrap_or_else(|| watch.fail("the torque did not return to 0 after its duration"));
    let held = number(&off, "stamp") - number(&on, "stamp");
    // The stamps are 5 ms apart at 200 Hz: the end shows within one publish period.
    assert!(
        (held - 0.3).abs() <= 0.0051,
        "torque held {held} s of simulation time, asked 0.3 s"
    );
    assert!(twin.is_running(), "the twin must still run");
}
