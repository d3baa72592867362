//! Peer faults and floods against a real rclpy peer (Fast DDS), each in its own loopback
//! namespace.
//!
//! - A publishing peer SIGKILLed mid-stream, then a new one started: the twin keeps its
//!   publish rate through it (measured by a separate subscriber), the deadman returns the
//!   torque to 0 after the dead peer's last command, and the new peer's commands are applied.
//! - The twin SIGKILLed and restarted on the same domain: a subscriber that was never
//!   restarted (and never re-created its subscription) receives again, at the full rate.
//! - Ten subscribers at once: each receives every message (judged on the header stamps: a
//!   Python subscriber sharing two cores with ten others may read late), and the twin's own
//!   `/diagnostics` show the full publish rate and real time held.
//! - A torque flood at 20 kHz from `sff_twin drive` (a real-time Rust publisher; an rclpy one
//!   tops out near 10 kHz here), 5 s by default, 30 s with `SFF_TWIN_LONG=1`: the flood holds
//!   its rate within 2 % with no command refused, the publish rate and the simulation-time
//!   rate (seen by an rclpy subscriber) are held, the node's resident memory (`VmRSS` of
//!   `/proc/PID/status`) stays flat, and the last command wins (seen by an rclpy watcher).
//! - 100 concurrent `get_natural_frequencies` calls (100 different speeds, sent before the
//!   first answer is read): every one answered, equal to `sff_twin frequencies --json` for the
//!   same speed, and not one physics overrun caused by them.
//!
//! Rates: within 2 % of the set 200 Hz over the window, as `ros_rate.rs` holds them (its
//! bound and the subscriber's priority are explained there).

mod common;
mod node_support;

use std::path::Path;
use std::time::{Duration, Instant};

use common::{Bench, Proc, ensure_rclpy, run_cli, secs};
use node_support::*;
use serde_json::{Value, json};
use sff_twin::ros::tools::hz::StallWatch;

/// The default publish rate (config/default.yaml) [Hz].
const RATE_HZ: f64 = 200.0;
/// Allowed relative deviation of a received rate (as tests/ros_rate.rs).
const RATE_TOLERANCE: f64 = 0.02;
/// Rate of the torque flood [Hz].
const FLOOD_HZ: f64 = 20_000.0;
const BIN: &str = env!("CARGO_BIN_EXE_sff_twin");

fn long() -> bool {
    std::env::var("SFF_TWIN_LONG").is_ok_and(|v| v == "1")
}

/// Kills the process group `p` leads (its `timeout` wrapper and what runs under it) with
/// SIGKILL: no shutdown, no goodbye on the wire.
fn sigkill(p: &mut Proc) {
    let pid = libc::pid_t::try_from(p.pid()).expect("pid");
    // SAFETY: kill(2) only sends a signal, to the process group our own child leads.
    unsafe {
        libc::kill(-pid, libc::SIGKILL);
    }
    p.wait_exit(secs(10.0));
}

/// Starts a rate subscriber on joint_states (SCHED_FIFO where allowed, deep queue).
fn rate_peer(bench: &Bench, window_s: f64) -> Proc {
    let window = window_s.to_string();
    let nominal = RATE_HZ.to_string();
    let max = (window_s + 60.0).to_string();
    bench.peer_realtime(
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
            "--max-seconds",
            &max,
        ],
    )
}

/// Checks a `rate.py` result: received rate and simulation-time rate within tolerance,
/// stamps increasing.
fn assert_rate_held(stats: &Value, what: &str) {
    let rate = stats["rate_hz"].as_f64().expect("rate_hz");
    assert!(
        (rate - RATE_HZ).abs() <= RATE_TOLERANCE * RATE_HZ,
        "{what}: received {rate:.1} Hz, set {RATE_HZ} Hz: {stats}"
    );
    // Simulation time per wall second: the physics kept real time.
    let sim_per_wall = stats["stamp_span_s"].as_f64().expect("stamp span")
        / stats["span_s"].as_f64().expect("span");
    assert!(
        (sim_per_wall - 1.0).abs() <= RATE_TOLERANCE,
        "{what}: {sim_per_wall:.4} s of simulation per wall second: {stats}"
    );
    assert_eq!(stats["stamps_increasing"], true, "{what}: {stats}");
}

fn stream(bench: &Bench, args: &[&str]) -> Proc {
    let mut all = vec!["--max-seconds", "300"];
    all.extend_from_slice(args);
    bench.peer("stream_pub.py", &all)
}

#[test]
fn a_killed_publisher_is_replaced_and_the_rate_holds() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let mut twin = start_twin(&bench, &[]);
    let mut watch = bench.peer("joint_watch.py", &["--max-seconds", "200"]);
    watch.expect_event("first", secs(30.0));
    let mut rate = rate_peer(&bench, 12.0);

    let mut a = stream(&bench, &["--rate", "100", "--value", "0.1"]);
    a.expect_event("streaming", secs(30.0));
    assert!(
        wait_for_torque(&mut watch, 0.1, secs(10.0)).is_some(),
        "the first peer's 0.1 N·m never applied"
    );
    sigkill(&mut a);
    // Its last command times out (command.timeout_s = 0.5 s of simulation time).
    assert!(
        wait_for_torque(&mut watch, 0.0, secs(5.0)).is_some(),
        "the dead peer's torque was not returned to 0 by the deadman"
    );
    let mut b = stream(&bench, &["--rate", "100", "--value", "0.2"]);
    b.expect_event("streaming", secs(30.0));
    assert!(
        wait_for_torque(&mut watch, 0.2, secs(10.0)).is_some(),
        "the new peer's 0.2 N·m never applied"
    );

    let stats = rate.expect_event("stats", secs(60.0));
    rate.expect_success(secs(10.0));
    eprintln!("joint_states across a publisher kill and restart: {stats}");
    assert_rate_held(&stats, "publisher killed and replaced");
    b.stop();
    assert!(twin.is_running(), "the twin must still run");
}

#[test]
fn a_killed_node_is_found_again_by_a_subscriber_that_never_restarted() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let mut first = start_twin(&bench, &[]);
    let mut counts = bench.peer(
        "count_watch.py",
        &["--window", "0.5", "--max-seconds", "200"],
    );
    counts.expect_event("ready", secs(30.0));
    let window = |c: &mut Proc| c.expect_event("window", secs(10.0));
    // Receiving at the full rate (100 per 0.5 s window).
    let deadline = Instant::now() + secs(30.0);
    while window(&mut counts)["count"].as_u64().expect("count") < 90 {
        assert!(Instant::now() < deadline, "never received at the full rate");
    }
    sigkill(&mut first);
    let killed = Instant::now();
    let deadline = killed + secs(5.0);
    while window(&mut counts)["count"].as_u64().expect("count") != 0 {
        assert!(
            Instant::now() < deadline,
            "messages still arriving after the kill"
        );
    }
    let _second = start_twin(&bench, &[]);
    let restarted = Instant::now();
    let deadline = restarted + secs(30.0);
    let mut resumed = None;
    let mut full = 0;
    while full < 4 {
        let w = window(&mut counts);
        let n = w["count"].as_u64().expect("count");
        if n > 0 && resumed.is_none() {
            resumed = Some(restarted.elapsed());
        }
        // 0.5 s windows at 200 Hz: 100 each; the first after the restart is partial.
        if (95..=105).contains(&n) {
            full += 1;
        }
        assert!(
            Instant::now() < deadline,
            "the subscriber did not get the restarted twin's full rate back"
        );
    }
    eprintln!(
        "twin SIGKILLed and restarted: subscriber receiving again {:.2} s after the restart",
        resumed.expect("resumed").as_secs_f64()
    );
}

#[test]
fn ten_subscribers_at_once_each_get_the_full_rate() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let _twin = start_twin(&bench, &[]);
    let nominal = RATE_HZ.to_string();
    let mut subs: Vec<Proc> = (0..10)
        .map(|_| {
            bench.peer(
                "rate.py",
                &[
                    "--duration",
                    "10",
                    "--warmup",
                    "2.0",
                    "--depth",
                    "1000",
                    "--nominal-hz",
                    &nominal,
                    "--max-seconds",
                    "120",
                ],
            )
        })
        .collect();
    let mut diag_session = session_in_background(&bench, 8.0);
    let mut rates = Vec::new();
    for (i, s) in subs.iter_mut().enumerate() {
        let stats = s.expect_event("stats", secs(120.0));
        s.expect_success(secs(10.0));
        // Eleven Python processes share two cores with the twin: a subscriber may read late
        // (its receive-time rate shows its own scheduling, 193 Hz was seen), so what the
        // twin delivered is judged on the header stamps: every 5 ms of simulation time
        // present, in order, none missing.
        let what = format!("subscriber {i} of 10");
        let stamp_rate = stats["stamp_rate_hz"].as_f64().expect("stamp rate");
        assert!(
            (stamp_rate - RATE_HZ).abs() <= RATE_TOLERANCE * RATE_HZ,
            "{what}: {stamp_rate:.1} messages per simulated second: {stats}"
        );
        assert_eq!(
            stats["stamp_long_gaps"], 0,
            "{what}: messages missing: {stats}"
        );
        assert_eq!(stats["stamps_increasing"], true, "{what}: {stats}");
        rates.push(stats["rate_hz"].as_f64().expect("rate"));
    }
    let ev = diag_session.collect_until("done", secs(90.0));
    diag_session.expect_success(secs(10.0));
    let d = messages(&ev, "/diagnostics")[0];
    eprintln!("10 subscribers: received rates {rates:.1?} Hz; diagnostics {d}");
    // The twin's own figures over the last diagnostics second, with all ten subscribed.
    let achieved: f64 = diag(d, "achieved_publish_rate_hz").parse().expect("rate");
    let rtf: f64 = diag(d, "real_time_factor").parse().expect("rtf");
    assert!(
        (achieved - RATE_HZ).abs() <= RATE_TOLERANCE * RATE_HZ,
        "the twin published at {achieved} Hz: {d}"
    );
    assert!(
        (rtf - 1.0).abs() <= RATE_TOLERANCE,
        "real-time factor {rtf}: {d}"
    );
    assert_eq!(diag(d, "publish_failures"), "0", "{d}");
}

/// A session that records `/diagnostics` for `seconds` and reports the last one.
fn session_in_background(bench: &Bench, seconds: f64) -> Proc {
    let mut steps = opening();
    steps.extend([spin(seconds), last("/diagnostics")]);
    let script = Value::Array(steps).to_string();
    bench.peer(
        "node_session.py",
        &["--script", &script, "--max-seconds", "120"],
    )
}

#[test]
fn a_torque_flood_holds_rates_and_memory_and_the_last_command_wins() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let flood_s = if long() { 30.0 } else { 5.0 };
    // No deadman: the last command must stay applied after the flood, for all to see.
    let twin = start_twin(&bench, &["-p", "command.timeout_s:=0.0"]);
    let pid = twin_pid(&twin);
    let mut watch = bench.peer("joint_watch.py", &["--max-seconds", "300"]);
    watch.expect_event("first", secs(30.0));
    let mut rate = rate_peer(&bench, flood_s + 1.0);
    // A chirp sweeping 1-100 Hz (every command differs from the one before), then 0.123 N·m.
    let duration = flood_s.to_string();
    let rate_arg = FLOOD_HZ.to_string();
    let mut flood = bench.twin_command(
        BIN,
        "drive",
        &[
            "--json",
            "--rate",
            &rate_arg,
            "--duration",
            &duration,
            "--torque",
            "chirp:1.0:1:100",
            "--final",
            "0.123",
            "--settle",
            "2.5",
            "--match-timeout",
            "30",
        ],
    );
    flood.expect_event("streaming", secs(40.0));
    let rss_before = rss_kib(pid);
    let t0 = Instant::now();
    let mut samples = vec![(0.0, rss_before)];
    let done = loop {
        if let Some(line) = flood.next_line(secs(0.5)) {
            let v: Value = serde_json::from_str(&line).expect("JSON");
            if v["event"] == "done" {
                break v;
            }
        }
        samples.push((t0.elapsed().as_secs_f64(), rss_kib(pid)));
        assert!(t0.elapsed() < secs(flood_s + 30.0), "the flood did not end");
    };
    // The last command wins: 0.123 N·m applied, and nothing after it (asserted below, after
    // the figures are reported).
    let last = wait_for_torque(&mut watch, 0.123, secs(5.0));
    // What the flood left: memory the middleware freed goes back to the system only at the
    // node's next heap trim (every 10 s, `HEAP_TRIM_PERIOD_S` in src/ros/diagnostics.rs), so the
    // figure is taken a full trim period after the flood; during it RSS rises and falls with
    // the command reader's buffers (up to +6 MiB at 20 kHz, measured 2026-12-21).
    let settled = Instant::now();
    while settled.elapsed() < secs(11.0) {
        std::thread::sleep(Duration::from_millis(500));
        samples.push((t0.elapsed().as_secs_f64(), rss_kib(pid)));
    }
    let rss_after = rss_kib(pid);
    samples.push((t0.elapsed().as_secs_f64(), rss_after));
    let mut later = Vec::new();
    while let Some(line) = watch.next_line(Duration::from_millis(10)) {
        let v: Value = serde_json::from_str(&line).expect("JSON");
        if v["event"] == "change" {
            later.push(v);
        }
    }
    let stats = rate.expect_event("stats", secs(60.0));
    rate.expect_success(secs(10.0));
    flood.expect_success(secs(10.0));
    // How many the twin took off its keep-last 10 command reader (reported: under a flood,
    // keep-last lets a stalled reader skip to the newest commands by design).
    let diagnostics = {
        let mut s = session_in_background(&bench, 1.2);
        let ev = s.collect_until("done", secs(60.0));
        s.expect_success(secs(10.0));
        messages(&ev, "/diagnostics")[0].clone()
    };
    let taken = diag(&diagnostics, "commands_received").to_string();

    let growth_mib = (rss_after as f64 - rss_before as f64) / 1024.0;
    let achieved = done["rate_hz"].as_f64().expect("rate_hz");
    eprintln!(
        "torque flood: {done}; commands taken by the twin: {taken}; joint_states {stats}; node RSS {:.1} MiB before, {:.1} MiB \
         after ({growth_mib:+.2} MiB); samples (s, KiB) {samples:?}",
        rss_before as f64 / 1024.0,
        rss_after as f64 / 1024.0,
    );
    assert!(
        last.is_some(),
        "the flood's last command (0.123 N·m) was not applied; changes seen after: {later:?}"
    );
    assert!(
        later.is_empty(),
        "a command overtook the last one: {later:?}"
    );
    // The publisher holds the set rate on average (it catches up after a short stall of the
    // machine), and its writer never refused a command: the twin took them as fast. After a
    // stall of more than `drive`'s 0.1 s it skips ahead instead of bursting the backlog (a
    // resync): the time skipped, at most the worst lag per resync, sent nothing.
    let seconds = done["seconds"].as_f64().expect("seconds");
    let resyncs = done["resyncs"].as_f64().expect("resyncs");
    let skipped = (resyncs * done["max_lag_s"].as_f64().expect("max_lag_s")).min(seconds);
    let sending = achieved * seconds / (seconds - skipped);
    assert!(
        achieved <= (1.0 + RATE_TOLERANCE) * FLOOD_HZ
            && sending >= (1.0 - RATE_TOLERANCE) * FLOOD_HZ,
        "the flood reached {achieved:.0} Hz ({sending:.0} Hz outside {skipped:.3} s skipped \
         after stalls), set {FLOOD_HZ} Hz: {done}"
    );
    assert_eq!(done["refused"], 0, "commands refused by the writer: {done}");
    assert_rate_held(&stats, "under the torque flood");
    // Flat: what one reader's history and the middleware's buffers may add once (well under
    // 1 MiB for keep-last 10 of 8-byte samples), not a growth with the command count.
    assert!(
        growth_mib <= 1.0,
        "node RSS grew {growth_mib:.2} MiB over a {flood_s} s flood of {} commands",
        done["sent"]
    );
}

#[test]
fn drive_refuses_bad_options_before_touching_the_network() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let cases: [(&[&str], &[&str]); 5] = [
        (&["--rate", "0"], &["--rate", "> 0 and <= 100000 Hz", "0"]),
        (&["--rate", "1e6"], &["--rate", "100000", "1000000"]),
        (&["--duration", "NaN"], &["--duration", "> 0", "NaN"]),
        (&["--final", "inf"], &["--final", "finite", "inf"]),
        (&["--domain-id", "300"], &["--domain-id", "232", "300"]),
    ];
    bench.assert_refusals(
        "sff_twin drive",
        Path::new(BIN),
        &["drive", "--torque", "step:0.1", "--match-timeout", "1"],
        &cases,
    );
    // Nobody listening: an error naming the topic and the domain, after the match timeout.
    let domain = bench.domain_id().to_string();
    let mut p = bench.twin_command(
        BIN,
        "drive",
        &["--torque", "step:0.1", "--match-timeout", "1"],
    );
    let status = p.wait_exit(secs(20.0));
    let err = p.stderr_text();
    assert_eq!(status.code(), Some(1), "{err}");
    assert!(
        err.contains("no subscriber on /torque_cmd within 1 s") && err.contains(&domain),
        "{err}"
    );
}

#[test]
fn a_hundred_concurrent_frequency_calls_are_all_answered_like_the_cli() {
    let Some(rclpy) = ensure_rclpy() else { return };
    let bench = Bench::new(rclpy);
    let _twin = start_twin(&bench, &[]);
    let speeds: Vec<f64> = (0..100).map(|k| 0.25 * f64::from(k)).collect();
    let requests: Vec<Value> = speeds
        .iter()
        .map(|w| {
            json!({"hub_speed": w, "use_current_speed": false, "boundary": 0,
                   "centrifugal_model": 0, "num_modes": 0})
        })
        .collect();
    // The machine's own stalls over the same span: on a virtual machine the loop now and then
    // misses a deadline whatever runs beside it (sff_twin hz's sleepers, one per CPU).
    let machine = StallWatch::start();
    let before = {
        let mut s = session_in_background(&bench, 1.2);
        let ev = s.collect_until("done", secs(60.0));
        s.expect_success(secs(10.0));
        messages(&ev, "/diagnostics")[0].clone()
    };
    let reqs = Value::Array(requests).to_string();
    let mut burst = bench.peer(
        "burst_call.py",
        &["--requests", &reqs, "--max-seconds", "120"],
    );
    let answers = burst.expect_event("answers", secs(120.0));
    burst.expect_success(secs(10.0));
    let after = {
        let mut s = session_in_background(&bench, 1.2);
        let ev = s.collect_until("done", secs(60.0));
        s.expect_success(secs(10.0));
        messages(&ev, "/diagnostics")[0].clone()
    };
    let stalls = machine.stop();
    assert_eq!(answers["unanswered"], 0, "{answers}");
    let responses = answers["responses"].as_array().expect("responses");
    assert_eq!(responses.len(), 100);
    for (resp, &w) in responses.iter().zip(&speeds) {
        assert_eq!(resp["success"], true, "{w} rad/s: {resp}");
        let speed = format!("{w:?}");
        let out = run_cli(
            TWIN,
            &[
                "frequencies",
                "--json",
                "--hub-speed",
                &speed,
                "--boundary",
                "free-motor",
            ],
        );
        let cli: Value = serde_json::from_str(&out).expect("CLI JSON");
        let got = resp["frequencies_hz"].as_array().expect("frequencies");
        let want = cli["frequencies_hz"].as_array().expect("CLI frequencies");
        assert_eq!(got.len(), want.len(), "{w} rad/s");
        for (g, c) in got.iter().zip(want) {
            let (g, c) = (num(g), num(c));
            // The same front and arm: equal to round-off (tests/ros_frequencies_service.rs).
            assert!(
                (g - c).abs() <= 1e-9 * c.abs().max(1.0),
                "{w} rad/s: {g} vs CLI {c}"
            );
        }
    }
    // An overrun is a tick that ended over one physics period (1 ms) after its deadline; a
    // sleeper wake-up over one period late is the machine missing a deadline on its own.
    let machine_missed = stalls
        .iter()
        .filter(|&&(due, woke)| woke.duration_since(due) > Duration::from_millis(1))
        .count();
    let overruns = diag(&after, "loop_overruns")
        .parse::<u64>()
        .expect("overruns")
        - diag(&before, "loop_overruns")
            .parse::<u64>()
            .expect("overruns");
    eprintln!(
        "100 concurrent frequency calls: first answer {:.3} s, last {:.3} s after sending; \
         {overruns} loop overruns, {machine_missed} machine-missed deadlines ({} stalls over \
         0.5 ms) in the same span",
        answers["first_s"].as_f64().unwrap_or(f64::NAN),
        answers["last_s"].as_f64().unwrap_or(f64::NAN),
        stalls.len(),
    );
    // A solve on the loop thread would stall it for tens of ms: a re-anchoring (a lag over
    // 100 ms, far beyond any machine stall here) or more overruns than the machine explains.
    assert_eq!(
        diag(&before, "loop_resyncs"),
        diag(&after, "loop_resyncs"),
        "the calls stalled the loop"
    );
    assert!(
        overruns as usize <= machine_missed,
        "the calls caused physics overruns: {overruns}, while the machine itself missed \
         {machine_missed} deadlines"
    );
}
