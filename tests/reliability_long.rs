//! Long runs.
//!
//! - `fast` mode at 20× real time, damping on (motor friction bm = 0.1 N·m·s/rad, joint
//!   damping 0.01 N·m·s/rad, modal damping ratio 0.02), a random torque sequence (uniform in
//!   ±0.5 N·m, a new value every 0.05 s of wall time, so every 1 s of simulation): 20 min of
//!   simulated time by default, 10 h with `SFF_TWIN_LONG=1`. Checked per 5 s window: every
//!   published value finite; the rates bounded by 2·A/bm = 10 rad/s (the drive's only
//!   dissipation to ground is bm θ̇m, so the rigid-body speed cannot stay above A/bm; the 2×
//!   leaves room for the spring's oscillation about it) and the envelope not growing (the
//!   last third's peak rate at most the first third's plus the same bound's 10 %); the pace
//!   held (simulation time over wall time within 2 % of 20) and the loop's resyncs (a stall
//!   of over 100 ms) not accumulating (the last third of the run adds at most one more than
//!   the first; at most one per minute). Node memory flat (`VmRSS`: the peak of the last
//!   third of the run at most 1 MiB above the middle third's, see `assert_memory_flat`) is a
//!   test of its own on the same run.
//! - `SFF_TWIN_LONG=1` only: 30 min of real time at 1 kHz publish rate: rate held, no resync,
//!   memory flat.

mod common;
mod node_support;

use common::{Bench, ensure_rclpy, secs};
use node_support::*;

fn long() -> bool {
    std::env::var("SFF_TWIN_LONG").is_ok_and(|v| v == "1")
}

/// One `window` event of envelope_watch.py, with the node's RSS when it arrived.
#[derive(Debug)]
struct Window {
    count: u64,
    motor_rate: f64,
    hub_rate: f64,
    tip: f64,
    non_finite: bool,
    stamp: Option<f64>,
    t: f64,
    resyncs: Option<u64>,
    rss_kib: u64,
}

/// Runs envelope_watch.py for `wall_s` seconds next to the twin `pid`; collects every window.
fn watch(bench: &Bench, pid: u32, wall_s: f64) -> Vec<Window> {
    let duration = wall_s.to_string();
    let max = (wall_s + 120.0).to_string();
    let mut w = bench.peer(
        "envelope_watch.py",
        &[
            "--duration",
            &duration,
            "--window",
            "5",
            "--max-seconds",
            &max,
        ],
    );
    w.expect_event("ready", secs(30.0));
    let mut out = Vec::new();
    loop {
        let v = w.next_json(secs(60.0));
        if v["event"] == "done" {
            break;
        }
        if v["event"] != "window" {
            continue;
        }
        let f = |k: &str| v[k].as_f64().unwrap_or_else(|| panic!("{k}: {v}"));
        out.push(Window {
            count: v["count"].as_u64().expect("count"),
            motor_rate: f("motor_rate"),
            hub_rate: f("hub_rate"),
            tip: f("tip"),
            non_finite: v["non_finite"] == true,
            stamp: v["stamp"].as_f64(),
            t: f("t"),
            resyncs: v["diagnostics"]["loop_resyncs"]
                .as_str()
                .and_then(|s| s.parse().ok()),
            rss_kib: rss_kib(pid),
        });
    }
    w.expect_success(secs(30.0));
    out
}

/// What one fast-mode long run measured.
#[derive(Debug)]
struct LongRun {
    sim_s: f64,
    windows: Vec<Window>,
}

/// Amplitude A of the random torque [N·m].
const AMPLITUDE: f64 = 0.5;
/// Motor viscous friction bm of the long run [N·m·s/rad].
const FRICTION: f64 = 0.1;
/// Real-time factor of the long run.
const FACTOR: f64 = 20.0;

/// Runs the twin in `fast` mode at [`FACTOR`]× with damping and a random torque sequence
/// (see the module docs) for 20 min of simulated time, 10 h with `SFF_TWIN_LONG=1`.
fn long_run() -> Option<LongRun> {
    let rclpy = ensure_rclpy()?;
    let bench = Bench::new(rclpy);
    let sim_s = if long() { 36_000.0 } else { 1_200.0 };
    let wall_s = sim_s / FACTOR;
    let friction = format!("motor.friction:={FRICTION:?}");
    let factor = format!("sim.real_time_factor:={FACTOR:?}");
    let twin = start_twin(
        &bench,
        &[
            "-p",
            "sim.clock_mode:=fast",
            "-p",
            &factor,
            "-p",
            "sim.publish_rate_hz:=10.0",
            "-p",
            "command.timeout_s:=0.0",
            "-p",
            &friction,
            "-p",
            "joint.damping:=0.01",
            "-p",
            "link.damping_ratio:=0.02",
        ],
    );
    let pid = twin_pid(&twin);
    let amp = AMPLITUDE.to_string();
    let stream_s = (wall_s + 30.0).to_string();
    let max = (wall_s + 120.0).to_string();
    let mut torque = bench.peer(
        "stream_pub.py",
        &[
            "--rate",
            "20",
            "--random-amplitude",
            &amp,
            "--seed",
            "7",
            "--duration",
            &stream_s,
            "--max-seconds",
            &max,
        ],
    );
    torque.expect_event("streaming", secs(30.0));
    let windows = watch(&bench, pid, wall_s);
    torque.stop();
    let rss: Vec<f64> = windows.iter().map(|w| w.rss_kib as f64 / 1024.0).collect();
    eprintln!("long run: node RSS per 5 s window [MiB]: {rss:.2?}");
    Some(LongRun { sim_s, windows })
}

#[test]
fn fast_mode_with_damping_and_random_torque_stays_bounded_and_paced() {
    let Some(run) = long_run() else { return };
    let windows = &run.windows;
    assert!(windows.len() >= 4, "{windows:?}");
    let bound = 2.0 * AMPLITUDE / FRICTION;
    for w in windows {
        assert!(!w.non_finite, "non-finite value published: {w:?}");
        assert!(w.count > 0, "a window without joint_states: {w:?}");
        assert!(
            w.motor_rate <= bound && w.hub_rate <= bound,
            "rates beyond 2·A/bm = {bound} rad/s: {w:?}"
        );
        assert!(w.tip.is_finite());
    }
    let third = windows.len() / 3;
    let peak = |ws: &[Window]| {
        ws.iter()
            .map(|w| w.motor_rate.max(w.hub_rate))
            .fold(0.0, f64::max)
    };
    let (early, late) = (
        peak(&windows[..third]),
        peak(&windows[windows.len() - third..]),
    );
    assert!(
        late <= early + 0.1 * bound,
        "the rate envelope grew: first third {early} rad/s, last third {late} rad/s"
    );
    // Pace and resyncs between the first and the last window (start-up excluded).
    let (a, b) = (&windows[0], windows.last().expect("windows"));
    let pace = (b.stamp.expect("stamp") - a.stamp.expect("stamp")) / (b.t - a.t);
    let resyncs = b.resyncs.unwrap_or(0) - a.resyncs.unwrap_or(0);
    let growth_mib = (b.rss_kib as f64 - a.rss_kib as f64) / 1024.0;
    let tip_max = windows.iter().map(|w| w.tip).fold(0.0, f64::max);
    eprintln!(
        "fast mode, {} s simulated in {:.0} s: pace {pace:.3}× (set {FACTOR}), resyncs \
         {resyncs} after the first window ({} in all), peak rates early {early:.3} / late \
         {late:.3} rad/s (bound {bound}), max |w(L)| {tip_max:.4} m, RSS {:.1} → {:.1} MiB \
         ({growth_mib:+.2} MiB)",
        run.sim_s,
        b.t,
        b.resyncs.unwrap_or(0),
        a.rss_kib as f64 / 1024.0,
        b.rss_kib as f64 / 1024.0
    );
    assert!(
        (pace / FACTOR - 1.0).abs() <= 0.02,
        "pace {pace:.3}× instead of {FACTOR}×"
    );
    // Overruns must not accumulate: a stall of the whole machine may make the loop
    // re-anchor once (1 in 60 s was seen at load 12-14 on the two cores), but the count must
    // not grow over the run: the last third adds at most one more than the first third.
    let count = |w: &Window| w.resyncs.unwrap_or(0);
    let n = windows.len();
    let first = count(&windows[third]) - count(&windows[0]);
    let last_third = count(&windows[n - 1]) - count(&windows[n - 1 - third]);
    assert!(
        last_third <= first + 1,
        "resyncs accumulate: {first} in the first third, {last_third} in the last"
    );
    assert!(
        resyncs as f64 <= 1.0 + (b.t - a.t) / 60.0,
        "{resyncs} resyncs in {:.0} s",
        b.t - a.t
    );
}

/// Resident memory flat at steady state: the peak of the last third of the windows at most
/// [`FLAT_MIB`] above the peak of the middle third, and every window under [`RSS_LIMIT_MIB`].
///
/// The first third is the warm-up: over its first minutes the allocator's per-thread arenas
/// grow to their working set (17 → 20.5 MiB in a 10 h fast-mode run, all of it anonymous
/// memory in the arenas, then 19.1–21.5 MiB for the remaining 25 minutes). A leak shows as
/// growth between the middle and the last third; a single window is too noisy to compare
/// (the 10 s heap release moves it by up to 0.8 MiB).
fn assert_memory_flat(windows: &[Window], what: &str) {
    let mib = |w: &Window| w.rss_kib as f64 / 1024.0;
    let third = windows.len() / 3;
    assert!(third >= 1, "{what}: too few windows: {}", windows.len());
    let peak = |ws: &[Window]| ws.iter().map(mib).fold(0.0, f64::max);
    let (middle, last) = (
        peak(&windows[third..2 * third]),
        peak(&windows[2 * third..]),
    );
    eprintln!(
        "{what}: RSS peak {:.2} MiB in the first third, {middle:.2} in the middle, {last:.2} \
         in the last",
        peak(&windows[..third])
    );
    assert!(
        last - middle <= FLAT_MIB,
        "{what}: node RSS peak grew {:.2} MiB from the middle third of the run to the last",
        last - middle
    );
    let max = peak(windows);
    assert!(max < RSS_LIMIT_MIB, "{what}: node RSS reached {max:.2} MiB");
}

/// Allowed growth of the resident memory at steady state \[MiB\].
const FLAT_MIB: f64 = 1.0;
/// The resident-memory target of the node \[MiB\].
const RSS_LIMIT_MIB: f64 = 50.0;

#[test]
fn fast_mode_long_run_node_memory_stays_flat() {
    let Some(run) = long_run() else { return };
    assert_memory_flat(
        &run.windows,
        &format!("fast mode, {} s simulated", run.sim_s),
    );
}

#[test]
fn half_an_hour_at_1khz_real_time_holds_rate_and_memory() {
    if !long() {
        eprintln!("30 min at 1 kHz: runs with SFF_TWIN_LONG=1 only");
        return;
    }
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let twin = start_twin(&bench, &["-p", "sim.publish_rate_hz:=1000.0"]);
    let pid = twin_pid(&twin);
    let wall_s = 1800.0;
    let windows = watch(&bench, pid, wall_s);
    let (a, b) = (&windows[1], windows.last().expect("windows"));
    let received: u64 = windows[1..].iter().map(|w| w.count).sum();
    let rate = received as f64 / (b.t - a.t + 5.0);
    eprintln!(
        "30 min at 1 kHz: {rate:.1} Hz received, resyncs {:?}, RSS {:.1} → {:.1} MiB",
        b.resyncs,
        a.rss_kib as f64 / 1024.0,
        b.rss_kib as f64 / 1024.0
    );
    assert!((rate - 1000.0).abs() <= 20.0, "{rate} Hz");
    assert_eq!(b.resyncs, Some(0));
    assert!(windows.iter().all(|w| !w.non_finite));
    assert_memory_flat(&windows, "30 min at 1 kHz");
}
