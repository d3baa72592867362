//! The twin publishes `joint_states` at the configured rate, without holes, as a real rclpy
//! subscriber receives it: over 10 s at the default 200 Hz and at 1 kHz
//! (`-p sim.publish_rate_hz:=1000`) the received rate is within 2 % of the set rate, no two
//! consecutive messages are more than 3 periods apart, and the header stamps advance by one
//! period of simulation time per message.
//!
//! A loop that drifts (relative sleeps instead of absolute deadlines), stalls (blocking work
//! on the tick, e.g. a modal re-solve), drops samples (keep-last too short, a publish that
//! fails silently) or publishes at the physics rate instead of the publish rate moves one of
//! these numbers well past its bound. The subscriber runs under `SCHED_FIFO` where allowed and
//! with a deep queue, so its own scheduling noise (a few hundred µs at p99 on this machine,
//! MEASURING.md) stays far below the 3-period bound at 1 kHz.

mod common;

use std::sync::Mutex;

use common::{Bench, ensure_rclpy, secs};
use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_sff_twin");

/// Recording window [s].
const WINDOW_S: f64 = 10.0;
/// Allowed relative deviation of the received rate from the set rate.
const RATE_TOLERANCE: f64 = 0.02;
/// Largest allowed gap between two received messages, in publish periods.
const MAX_GAP_PERIODS: f64 = 3.0;

/// The two rate tests run one after the other: two real-time loops and two subscribers at
/// once on two cores would measure each other.
static SERIAL: Mutex<()> = Mutex::new(());

fn measure(rate_hz: f64, extra: &[&str]) -> Value {
    let _serial = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
    let Some(rclpy) = ensure_rclpy() else {
        return Value::Null;
    };
    let bench = Bench::new(rclpy);
    let mut args = vec!["run"];
    args.extend_from_slice(extra);
    let mut twin = bench.node(BIN, &args);
    let window = WINDOW_S.to_string();
    // A deep reader queue: a subscriber that falls behind for a moment must not overwrite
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
            "--max-seconds",
            "60",
        ],
    );
    let stats = peer.expect_event("stats", secs(60.0));
    peer.expect_success(secs(10.0));
    assert!(twin.is_running(), "the twin stopped while measured");
    twin.stop();
    eprintln!("joint_states at {rate_hz} Hz: {stats}");
    stats
}

fn check(stats: &Value, rate_hz: f64) {
    if stats.is_null() {
        return;
    }
    let num = |k: &str| {
        stats[k]
            .as_f64()
            .unwrap_or_else(|| panic!("{k} missing: {stats}"))
    };
    let period = 1.0 / rate_hz;
    let rate = num("rate_hz");
    assert!(
        num("span_s") > 0.95 * WINDOW_S,
        "messages over only {} s of the {WINDOW_S} s window: {stats}",
        num("span_s")
    );
    assert!(
        (rate - rate_hz).abs() <= RATE_TOLERANCE * rate_hz,
        "received {rate:.2} Hz, set {rate_hz} Hz (±{} %): {stats}",
        RATE_TOLERANCE * 100.0
    );
    assert!(
        num("max_gap_s") <= MAX_GAP_PERIODS * period,
        "a gap of {:.3} ms between messages, more than {MAX_GAP_PERIODS} periods of {:.3} ms: \
         {stats}",
        num("max_gap_s") * 1e3,
        period * 1e3
    );
    assert_eq!(
        stats["stamps_increasing"], true,
        "stamps must increase: {stats}"
    );
    // Simulation time advances one period per message at 1x real time: every stamp gap is
    // one period (to the nanosecond rounding of the stamps), none is skipped.
    assert!(
        (num("stamp_max_gap_s") - period).abs() < 1e-6
            && (num("stamp_p50_gap_s") - period).abs() < 1e-6,
        "stamp gaps must all be one period ({period} s): {stats}"
    );
}

#[test]
fn joint_states_at_200_hz() {
    let stats = measure(200.0, &[]);
    check(&stats, 200.0);
}

#[test]
fn joint_states_at_1_khz() {
    let stats = measure(1000.0, &["-p", "sim.publish_rate_hz:=1000"]);
    check(&stats, 1000.0);
}
