//! The twin publishes `joint_states` at the configured rate, without holes: over 10 s at the
//! default 200 Hz and over 60 s at 1 kHz (`-p sim.publish_rate_hz:=1000`) the received rate is
//! within 2 % of the set rate, no two consecutive messages are more than 3 periods apart, and
//! the header stamps advance by one period of simulation time per message. The 1 kHz window
//! spans many of the middleware's writer cache cleanings, which held samples back for 3-6 ms
//! every 6 s before `vendor/patches/rustdds/0002` (docs/UPSTREAM_RUSTDDS.md).
//!
//! Two subscribers receive the same window: a real rclpy one (`tests/peers/rate.py`, the
//! users' view: rate and stamps) and the twin's own real-time Rust subscriber (`sff_twin hz`),
//! which judges the gaps. An rclpy subscriber's own scheduling adds gaps of several ms at
//! 1 kHz on this machine (MEASURING.md), so at 1 kHz only the Rust subscriber's gaps are held
//! to the 3-period bound (the rclpy gaps are printed); at 200 Hz both are. `sff_twin hz` also
//! runs a `SCHED_FIFO` 99 sleeper per CPU and counts a long gap as the machine's when the
//! sleepers were stalled over all of it but the allowed 3 periods (a virtual machine's
//! vCPU now and then stops for milliseconds, whatever runs on it); every other long gap fails
//! the test.
//!
//! A loop that drifts (relative sleeps instead of absolute deadlines), stalls (blocking work
//! on the tick, e.g. a modal re-solve), drops samples (keep-last too short, a publish that
//! fails silently) or publishes at the physics rate instead of the publish rate moves one of
//! these numbers well past its bound.

mod common;

use std::path::Path;
use std::sync::Mutex;

use common::{Bench, ensure_rclpy, secs};
use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_sff_twin");

/// Recording window at 200 Hz [s].
const WINDOW_S: f64 = 10.0;
/// Recording window at 1 kHz [s].
const WINDOW_1_KHZ_S: f64 = 60.0;
/// Allowed relative deviation of the received rate from the set rate.
const RATE_TOLERANCE: f64 = 0.02;
/// Largest allowed gap between two received messages, in publish periods.
const MAX_GAP_PERIODS: f64 = 3.0;

/// The two rate tests run one after the other: two real-time loops and two subscribers at
/// once on two cores would measure each other.
static SERIAL: Mutex<()> = Mutex::new(());

/// The rclpy subscriber's stats and the Rust subscriber's report over the same window.
fn measure(rate_hz: f64, window_s: f64, extra: &[&str]) -> Option<(Value, Value)> {
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let rclpy = ensure_rclpy()?;
    let bench = Bench::new(rclpy);
    let mut args = vec!["run"];
    args.extend_from_slice(extra);
    let mut twin = bench.node(BIN, &args);
    let window = window_s.to_string();
    let nominal = rate_hz.to_string();
    let long_gap = MAX_GAP_PERIODS.to_string();
    let max_seconds = (window_s + 50.0).to_string();
    // Deep reader queues: a subscriber that falls behind for a moment must not overwrite
    // samples and report the twin's loop as the culprit.
    let mut peer = bench.peer_realtime(
        "rate.py",
        &[
            "--duration",
            &window,
            "--warmup",
            "1.0",
            "--depth",
            "1000",
            "--nominal-hz",
            &nominal,
            "--long-gap-periods",
            &long_gap,
            "--max-seconds",
            &max_seconds,
        ],
    );
    let mut hz = bench.twin_command(
        BIN,
        "hz",
        &[
            "--json",
            "--duration",
            &window,
            "--warmup",
            "1.0",
            "--nominal-hz",
            &nominal,
            "--long-gap-periods",
            &long_gap,
            "--match-timeout",
            "30",
        ],
    );
    let stats = peer.expect_event("stats", secs(window_s + 50.0));
    peer.expect_success(secs(10.0));
    let line = hz
        .next_line(secs(window_s + 50.0))
        .unwrap_or_else(|| hz.fail("no report from sff_twin hz"));
    let report: Value =
        serde_json::from_str(&line).unwrap_or_else(|e| hz.fail(&format!("{e}: {line}")));
    hz.expect_success(secs(10.0));
    assert!(twin.is_running(), "the twin stopped while measured");
    twin.stop();
    eprintln!("joint_states at {rate_hz} Hz, rclpy: {stats}");
    eprintln!("joint_states at {rate_hz} Hz, sff_twin hz: {report}");
    Some((stats, report))
}

fn number(v: &Value, path: &[&str]) -> f64 {
    path.iter()
        .fold(v, |v, k| &v[*k])
        .as_f64()
        .unwrap_or_else(|| panic!("{} missing: {v}", path.join(".")))
}

/// Rate and stamps as `rate.py` received them; its gaps too when `judge_gaps`: none over
/// [`MAX_GAP_PERIODS`] periods beyond `machine_stall_s`, the longest machine stall that
/// covered a long gap at the Rust subscriber over the same window (zero when it saw none; an
/// rclpy subscriber has no stall watch of its own, and a stall of the machine delays both).
fn check_rclpy(stats: &Value, rate_hz: f64, window_s: f64, judge_gaps: bool, machine_stall_s: f64) {
    let num = |k: &str| number(stats, &[k]);
    let period = 1.0 / rate_hz;
    let rate = num("rate_hz");
    assert!(
        num("span_s") > 0.95 * window_s,
        "rclpy: messages over only {} s of the {window_s} s window: {stats}",
        num("span_s")
    );
    assert!(
        (rate - rate_hz).abs() <= RATE_TOLERANCE * rate_hz,
        "rclpy: received {rate:.2} Hz, set {rate_hz} Hz (±{} %): {stats}",
        RATE_TOLERANCE * 100.0
    );
    if judge_gaps {
        assert!(
            num("max_gap_s") <= MAX_GAP_PERIODS * period + machine_stall_s,
            "rclpy: a gap of {:.3} ms between messages, more than {MAX_GAP_PERIODS} periods \
             of {:.3} ms and the {:.3} ms the machine stalled: {stats}",
            num("max_gap_s") * 1e3,
            period * 1e3,
            machine_stall_s * 1e3
        );
    }
    assert_eq!(
        stats["stamps_increasing"], true,
        "rclpy: stamps must increase: {stats}"
    );
    // Simulation time advances one period per message at 1x real time: every stamp gap is
    // one period (to the nanosecond rounding of the stamps), none is skipped.
    assert!(
        (num("stamp_max_gap_s") - period).abs() < 1e-6
            && (num("stamp_p50_gap_s") - period).abs() < 1e-6,
        "rclpy: stamp gaps must all be one period ({period} s): {stats}"
    );
}

/// The longest machine stall that covered a long gap at the Rust subscriber, in s.
fn explained_stall(report: &Value) -> f64 {
    report["long_gaps"]
        .as_array()
        .expect("long_gaps")
        .iter()
        .filter(|g| g["explained_by_machine"] == true)
        .map(|g| number(g, &["machine_stalled_s"]))
        .fold(0.0, f64::max)
}

/// Rate, stamps and gaps as the Rust subscriber received them.
fn check_rust(report: &Value, rate_hz: f64, window_s: f64) {
    let num = |path: &[&str]| number(report, path);
    let period = 1.0 / rate_hz;
    let rate = num(&["rate_hz"]);
    assert!(
        num(&["span_s"]) > 0.95 * window_s,
        "sff_twin hz: messages over only {} s of the window: {report}",
        num(&["span_s"])
    );
    assert!(
        (rate - rate_hz).abs() <= RATE_TOLERANCE * rate_hz,
        "sff_twin hz: received {rate:.2} Hz, set {rate_hz} Hz: {report}"
    );
    assert!(
        (num(&["stamp_gap", "max_s"]) - period).abs() < 1e-6
            && (num(&["stamp_gap", "p50_s"]) - period).abs() < 1e-6,
        "sff_twin hz: stamp gaps must all be one period ({period} s): {report}"
    );
    assert_eq!(report["stamps_increasing"], true, "{report}");
    let unexplained: Vec<&Value> = report["long_gaps"]
        .as_array()
        .expect("long_gaps")
        .iter()
        .filter(|g| g["explained_by_machine"] != true)
        .collect();
    assert!(
        unexplained.is_empty(),
        "gaps over {MAX_GAP_PERIODS} periods of {:.3} ms that no machine stall explains: \
         {unexplained:?} (machine stalls in the window: {}, the longest {:.2} ms)",
        period * 1e3,
        report["machine_stalls"],
        num(&["machine_max_stall_s"]) * 1e3
    );
}

#[test]
fn joint_states_at_200_hz() {
    let Some((stats, report)) = measure(200.0, WINDOW_S, &[]) else {
        return;
    };
    check_rclpy(&stats, 200.0, WINDOW_S, true, explained_stall(&report));
    check_rust(&report, 200.0, WINDOW_S);
}

#[test]
fn joint_states_at_1_khz() {
    let Some((stats, report)) =
        measure(1000.0, WINDOW_1_KHZ_S, &["-p", "sim.publish_rate_hz:=1000"])
    else {
        return;
    };
    check_rclpy(
        &stats,
        1000.0,
        WINDOW_1_KHZ_S,
        false,
        explained_stall(&report),
    );
    check_rust(&report, 1000.0, WINDOW_1_KHZ_S);
}

/// `sff_twin hz` refuses bad options with exit status 2 and one line naming the option, the
/// allowed range and the value, before it joins any domain (run in the test's namespace all
/// the same).
#[test]
fn hz_refuses_bad_options() {
    let Some(rclpy) = ensure_rclpy() else {
        return;
    };
    let bench = Bench::new(rclpy);
    let cases: [(&[&str], &[&str]); 5] = [
        (&["--duration=-1"], &["--duration", "> 0", "-1"]),
        (&["--warmup", "NaN"], &["--warmup", ">= 0", "NaN"]),
        (&["--nominal-hz", "0"], &["--nominal-hz", "> 0", "0"]),
        (&["--domain-id", "300"], &["--domain-id", "232", "300"]),
        (&["--depth", "0"], &["--depth", "1 to 1000000", "0"]),
    ];
    bench.assert_refusals("sff_twin hz", Path::new(BIN), &["hz"], &cases);
}
