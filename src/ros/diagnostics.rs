//! `/diagnostics`: one `diagnostic_msgs/DiagnosticArray` a second with the twin's status and
//! its figures (the loop's counters, the command path's refusals, the guard's memory,
//! middleware and real-time findings, the recording's health).
//!
//! The level is ERROR after a model error, WARN while the deadman holds the torque at zero or
//! while the middleware refuses samples, else OK; in shadow mode ERROR while the arm no longer
//! behaves like the model and WARN while that is suspected or measurements are missing (a
//! change of the arm's agreement with the model is reported at once, not at the next second); a finding of the guard at least as severe
//! replaces the twin's own (it concerns the process, not the model).

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use ros2_client::Publisher;

use crate::config::Config;
use crate::ros::guard;
use crate::ros::msgs::{DiagnosticArray, DiagnosticStatus, Header, KeyValue};
use crate::ros::params::LiveConfig;
use crate::ros::record::{RecordingHealth, Stream, Tap};
use crate::ros::rt::os::{monotonic_ns, release_free_heap};
use crate::ros::rt::protocol::Stats;
use crate::ros::rt::shadow::ShadowStats;
use crate::ros::state::stamp_of;

/// How often the allocator's free pages are handed back to the system [s]
/// ([`release_free_heap`]).
const HEAP_TRIM_PERIOD_S: u64 = 10;

/// The counters of the previous `/diagnostics` message, for rates over the last interval.
#[derive(Debug, Clone, Copy)]
struct Previous {
    wall_ns: i64,
    publishes: u64,
    sim_time: f64,
    publish_failures: u64,
}

impl Previous {
    fn at(wall_ns: i64) -> Self {
        Self {
            wall_ns,
            publishes: 0,
            sim_time: 0.0,
            publish_failures: 0,
        }
    }
}

/// One `/diagnostics` message; `prev` holds the counters of the previous one.
fn diagnostics(
    st: &Stats,
    guard: &guard::Status,
    shadow: Option<&ShadowStats>,
    cfg: &Config,
    prev: &mut Previous,
    name: &str,
    hardware_id: &str,
) -> DiagnosticArray {
    let now = monotonic_ns();
    let publishes = st.publishes.load(Ordering::Relaxed);
    let sim = st.sim_time();
    let failures = st.publish_failures.load(Ordering::Relaxed);
    let wall = ((now - prev.wall_ns) as f64 * 1e-9).max(1e-9);
    let rate = (publishes - prev.publishes) as f64 / wall;
    let rtf = (sim - prev.sim_time) / wall;
    let refused_now = failures - prev.publish_failures;
    *prev = Previous {
        wall_ns: now,
        publishes,
        sim_time: sim,
        publish_failures: failures,
    };

    let last_error = st.last_error.lock().map(|e| e.clone()).unwrap_or_default();
    let last_error_time = st.last_error_time();
    let (level, message) = status(
        st,
        guard,
        shadow.map(|s| (s, now)),
        cfg,
        refused_now,
        last_error.is_some(),
        last_error_time,
    );
    let mut values = values(
        st,
        guard,
        cfg,
        Rates { sim, rate, rtf },
        last_error,
        last_error_time,
    );
    if let Some(s) = shadow {
        values.extend(shadow_values(s, cfg, now));
    }
    DiagnosticArray {
        header: Header {
            stamp: stamp_of(sim),
            frame_id: String::new(),
        },
        status: vec![DiagnosticStatus {
            level,
            name: name.to_string(),
            message,
            hardware_id: hardware_id.to_string(),
            values,
        }],
    }
}

/// The level and message of the report: the first of a model error, the deadman, refused
/// publications since the last report, and the guard's finding when it is at least as severe.
fn status(
    st: &Stats,
    guard: &guard::Status,
    shadow: Option<(&ShadowStats, i64)>,
    cfg: &Config,
    refused_now: u64,
    model_error: bool,
    last_error_time: Option<f64>,
) -> (u8, String) {
    let paused = st.paused.load(Ordering::Relaxed);
    let deadman = st.deadman_active.load(Ordering::Relaxed);
    let shadow_finding = shadow.and_then(|(s, now)| shadow_status(s, cfg, now));
    let (level, message) = if model_error {
        (
            DiagnosticStatus::ERROR,
            format!(
                "model error at t = {} s (see last_error)",
                last_error_time.unwrap_or(f64::NAN)
            ),
        )
    } else if let Some(finding) = shadow_finding {
        finding
    } else if deadman {
        (
            DiagnosticStatus::WARN,
            format!(
                "no command for {} s: deadman holds the torque at 0",
                cfg.command.timeout_s
            ),
        )
    } else if refused_now > 0 {
        // The middleware's reliable send window is full: a matched subscriber stopped
        // acknowledging (killed, or stalled), and until it is dropped (its participant's
        // lease, 20 s for Fast DDS) no subscriber of that topic gets new samples.
        (
            DiagnosticStatus::WARN,
            format!(
                "{refused_now} samples refused by the middleware since the last report: a \
                 subscriber stopped acknowledging; its topic is stalled until the subscriber \
                 is dropped"
            ),
        )
    } else if paused {
        (DiagnosticStatus::OK, "paused".to_string())
    } else if shadow.is_some() {
        (
            DiagnosticStatus::OK,
            "shadowing: the arm behaves like the model".to_string(),
        )
    } else {
        (DiagnosticStatus::OK, "running".to_string())
    };
    // The guard's findings (memory, middleware, real-time budget) outrank the twin's own
    // of the same level: they concern the process, not the model.
    match guard.finding() {
        Some((l, m)) if l >= level => (l, m),
        _ => (level, message),
    }
}

/// Shadow mode's finding, if any: the arm no longer behaving like the model (ERROR), half the
/// evidence of that gathered (WARN), no measurement yet or none for longer than
/// `shadow.measurement_timeout_s` (WARN).
fn shadow_status(s: &ShadowStats, cfg: &Config, now_ns: i64) -> Option<(u8, String)> {
    let (code, since) = s.agreement();
    let (nis, bound, _) = s.window();
    let window = cfg.shadow.nis_window_s;
    let over = || {
        format!(
            "the innovations' evidence against the model is {:.0} nats (shadow.mismatch_evidence \
             = {} nats), gathered since t = {since:.3} s; the NIS summed over the last {window} s \
             is {:.1} times its 99.9 % bound",
            s.evidence(),
            cfg.shadow.mismatch_evidence,
            nis / bound
        )
    };
    match (code, s.silence_s(now_ns)) {
        (_, None) => Some((
            DiagnosticStatus::WARN,
            "shadow: waiting for the first measurement on measured/joint_states".to_string(),
        )),
        (2, _) => Some((
            DiagnosticStatus::ERROR,
            format!(
                "mismatch: the arm no longer behaves like the model: {}; a payload changed \
                 without telling the twin, a loosened joint or a slipped sensor?",
                over()
            ),
        )),
        (_, Some(silent)) if silent > cfg.shadow.measurement_timeout_s => Some((
            DiagnosticStatus::WARN,
            format!(
                "measurements missing: none for {silent:.3} s (shadow.measurement_timeout_s \
                 = {} s); the estimate is a prediction",
                cfg.shadow.measurement_timeout_s
            ),
        )),
        (1, _) => Some((DiagnosticStatus::WARN, format!("suspect: {}", over()))),
        _ => None,
    }
}

/// Shadow mode's figures.
fn shadow_values(s: &ShadowStats, cfg: &Config, now_ns: i64) -> Vec<KeyValue> {
    let load = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::Relaxed).to_string();
    let (nis, bound, dof) = s.window();
    let (code, since) = s.agreement();
    let kv = |k: &str, v: String| KeyValue {
        key: k.to_string(),
        value: v,
    };
    vec![
        kv("twin_mode", "shadow".into()),
        kv(
            "agreement",
            match code {
                0 => "consistent",
                1 => "suspect",
                _ => "mismatch",
            }
            .into(),
        ),
        kv(
            "agreement_since_s",
            if since.is_finite() {
                format!("{since:.6}")
            } else {
                String::new()
            },
        ),
        kv("mismatches", load(&s.mismatches)),
        kv("mismatch_evidence", format!("{:.3}", s.evidence())),
        kv("window_nis", format!("{nis:.3}")),
        kv("window_nis_bound", format!("{bound:.3}")),
        kv("window_nis_degrees_of_freedom", dof.to_string()),
        kv("nis_window_s", format!("{}", cfg.shadow.nis_window_s)),
        kv("last_nis", format!("{:.3}", s.last_nis())),
        kv(
            "tip_deflection_std_m",
            format!(
                "{:e}",
                f64::from_bits(s.tip_deflection_std_bits.load(Ordering::Relaxed))
            ),
        ),
        kv(
            "measurement_silence_s",
            s.silence_s(now_ns)
                .map(|v| format!("{v:.3}"))
                .unwrap_or_default(),
        ),
        kv("measurements_received", load(&s.received)),
        kv("measurements_used", load(&s.used)),
        kv("measurements_late", load(&s.late)),
        kv("measurements_refused", s.refused().to_string()),
        kv("refused_non_finite", load(&s.refused_non_finite)),
        kv("refused_stale_or_out_of_order", load(&s.refused_stale)),
        kv("refused_numerical", load(&s.refused_numerical)),
        kv("refused_clock_jump", load(&s.refused_jump)),
        kv("measurements_unusable", load(&s.unusable)),
        kv("measurements_dropped", load(&s.dropped)),
        kv("filter_restarts", load(&s.restarts)),
    ]
}

/// The figures of one report over the last interval.
#[derive(Debug, Clone, Copy)]
struct Rates {
    /// Simulation time \[s\].
    sim: f64,
    /// Publish instants per wall second.
    rate: f64,
    /// Simulated seconds per wall second.
    rtf: f64,
}

/// The key-value pairs of the report.
fn values(
    st: &Stats,
    guard: &guard::Status,
    cfg: &Config,
    Rates { sim, rate, rtf }: Rates,
    last_error: Option<String>,
    last_error_time: Option<f64>,
) -> Vec<KeyValue> {
    let load = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::Relaxed);
    let paused = st.paused.load(Ordering::Relaxed);
    let deadman = st.deadman_active.load(Ordering::Relaxed);
    let rejected =
        load(&st.rejected_non_finite) + load(&st.rejected_length) + load(&st.rejected_joint);
    let mode = match st.speed_setpoint() {
        Some(_) => "speed",
        None => "torque",
    };
    let kv = |k: &str, v: String| KeyValue {
        key: k.to_string(),
        value: v,
    };
    vec![
        kv("sim_time_s", format!("{sim:.6}")),
        kv("state", if paused { "paused" } else { "running" }.into()),
        kv("mode", mode.into()),
        kv("applied_torque_nm", format!("{}", st.applied_torque())),
        kv("hub_speed_rad_s", format!("{}", st.hub_rate())),
        kv(
            "speed_setpoint_rad_s",
            format!("{}", st.speed_setpoint().unwrap_or(f64::NAN)),
        ),
        kv("commands_received", load(&st.commands_received).to_string()),
        kv("rejected_commands", rejected.to_string()),
        kv(
            "rejected_non_finite",
            load(&st.rejected_non_finite).to_string(),
        ),
        kv(
            "rejected_wrong_length",
            load(&st.rejected_length).to_string(),
        ),
        kv(
            "rejected_joint_command",
            load(&st.rejected_joint).to_string(),
        ),
        kv("saturated_commands", load(&st.saturated).to_string()),
        kv(
            "deadman",
            if deadman { "active" } else { "inactive" }.into(),
        ),
        kv("deadman_trips", load(&st.deadman_trips).to_string()),
        kv("command_timeout_s", format!("{}", cfg.command.timeout_s)),
        kv("loop_overruns", load(&st.overruns).to_string()),
        kv("loop_resyncs", load(&st.resyncs).to_string()),
        kv(
            "max_wake_latency_us",
            format!(
                "{:.1}",
                st.max_late_ns.swap(0, Ordering::Relaxed) as f64 * 1e-3
            ),
        ),
        kv(
            "realtime_scheduling",
            if st.realtime_scheduling.load(Ordering::Relaxed) {
                "SCHED_FIFO"
            } else {
                "normal"
            }
            .into(),
        ),
        kv("achieved_publish_rate_hz", format!("{rate:.1}")),
        kv("publish_rate_hz", format!("{}", cfg.sim.publish_rate_hz)),
        kv("physics_rate_hz", format!("{}", cfg.sim.physics_rate_hz)),
        kv("real_time_factor", format!("{rtf:.3}")),
        kv("publish_failures", load(&st.publish_failures).to_string()),
        kv("model_errors", load(&st.model_errors).to_string()),
        kv("model_swaps", load(&st.model_swaps).to_string()),
        kv("last_error", last_error.unwrap_or_default()),
        kv(
            "last_error_sim_time_s",
            last_error_time
                .map(|t| format!("{t:.6}"))
                .unwrap_or_default(),
        ),
        kv("divergences", load(&st.divergences).to_string()),
        kv("withheld_samples", load(&st.withheld_samples).to_string()),
        kv(
            "rejected_parameters",
            load(&st.rejected_parameters).to_string(),
        ),
        kv("rejected_requests", load(&st.rejected_requests).to_string()),
        kv(
            "resident_memory_mb",
            format!("{:.1}", load(&guard.rss_kib) as f64 / 1024.0),
        ),
        kv("max_rss_mb", format!("{}", cfg.sim.max_rss_mb)),
        kv(
            "middleware_silence_s",
            format!("{:.1}", load(&guard.probe_silence_ms) as f64 * 1e-3),
        ),
        kv(
            "middleware_stall_s",
            format!("{}", cfg.sim.middleware_stall_s),
        ),
        kv("rt_threads_demoted", load(&guard.rt_demotions).to_string()),
    ]
}

/// What the `/diagnostics` task reports on and where it publishes.
pub(crate) struct Reporter {
    /// The loop's figures.
    pub stats: Arc<Stats>,
    /// The guard's findings and figures.
    pub guard: Arc<guard::Status>,
    /// The running configuration (the limits and rates reported beside the figures).
    pub live: Arc<LiveConfig>,
    /// The status name, `<node>: twin`.
    pub name: String,
    /// The node's fully qualified name.
    pub hardware_id: String,
    /// The recording's tap, when recording.
    pub tap: Option<Tap>,
    /// The recording's health, when recording (added to each report).
    pub health: Option<RecordingHealth>,
    /// The shadow's filter health (shadow mode): reported, and a change of the arm's
    /// agreement with the model reported at once.
    pub shadow: Option<Arc<ShadowStats>>,
    /// `/diagnostics`.
    pub publisher: Publisher<DiagnosticArray>,
}

/// Publishes `/diagnostics` at 1 Hz of wall time, and every [`HEAP_TRIM_PERIOD_S`] hands the
/// allocator's free pages back to the system ([`release_free_heap`]).
pub(crate) async fn publish_every_second(r: Reporter) {
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    let mut prev = Previous::at(monotonic_ns());
    let mut seconds = 0_u64;
    loop {
        let changed = async {
            match &r.shadow {
                Some(s) => s.changed.notified().await,
                None => std::future::pending().await,
            }
        };
        let ticked = tokio::select! {
            _ = tick.tick() => true,
            () = changed => false,
        };
        seconds += u64::from(ticked);
        if ticked && seconds.is_multiple_of(HEAP_TRIM_PERIOD_S) {
            let took = release_free_heap();
            log::debug!("free heap pages returned in {} µs", took / 1000);
        }
        let cfg = r.live.snapshot();
        let mut msg = diagnostics(
            &r.stats,
            &r.guard,
            r.shadow.as_deref(),
            &cfg,
            &mut prev,
            &r.name,
            &r.hardware_id,
        );
        if let Some(h) = &r.health {
            h.annotate(&mut msg);
        }
        if let Some(tap) = &r.tap {
            tap.record(Stream::Diagnostics, msg.header.stamp, &msg);
        }
        let level = msg.status[0].level;
        match r.publisher.publish(msg) {
            Ok(()) => r.guard.published(level),
            Err(e) => log::warn!("/diagnostics: not published: {e:?}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The value of `key` in `s`.
    fn value_of(s: &DiagnosticStatus, key: &str) -> String {
        s.values
            .iter()
            .find(|kv| kv.key == key)
            .unwrap_or_else(|| panic!("no key {key}"))
            .value
            .clone()
    }

    #[test]
    fn diagnostics_report_the_counters() {
        let st = Stats::default();
        st.rejected_non_finite.store(2, Ordering::Relaxed);
        st.rejected_length.store(1, Ordering::Relaxed);
        st.rejected_joint.store(4, Ordering::Relaxed);
        st.deadman_active.store(true, Ordering::Relaxed);
        let mut prev = Previous::at(monotonic_ns());
        let d = diagnostics(
            &st,
            &guard::Status::default(),
            None,
            &Config::default(),
            &mut prev,
            "sff_twin: twin",
            "/sff_twin",
        );
        let s = &d.status[0];
        assert_eq!(s.level, DiagnosticStatus::WARN);
        let get = |k: &str| value_of(s, k);
        assert_eq!(get("rejected_commands"), "7");
        assert_eq!(get("rejected_non_finite"), "2");
        assert_eq!(get("rejected_wrong_length"), "1");
        assert_eq!(get("rejected_joint_command"), "4");
        assert_eq!(get("deadman"), "active");
    }

    #[test]
    fn a_guard_error_outranks_the_twins_warnings_and_its_figures_are_reported() {
        let st = Stats::default();
        st.deadman_active.store(true, Ordering::Relaxed);
        let guard = guard::Status::default();
        guard.rss_kib.store(600 * 1024, Ordering::Relaxed);
        let cfg = Config::default();
        let mut prev = Previous::at(monotonic_ns());
        let report = |prev: &mut Previous| {
            diagnostics(&st, &guard, None, &cfg, prev, "sff_twin: twin", "/sff_twin").status[0]
                .clone()
        };
        assert_eq!(report(&mut prev).level, DiagnosticStatus::WARN);
        guard.set(Some((
            DiagnosticStatus::ERROR,
            "resident memory over".into(),
        )));
        let s = report(&mut prev);
        assert_eq!(s.level, DiagnosticStatus::ERROR);
        assert_eq!(s.message, "resident memory over");
        assert_eq!(value_of(&s, "resident_memory_mb"), "600.0");
        assert_eq!(value_of(&s, "max_rss_mb"), "512");
        // Cleared, the twin's own finding is back.
        guard.set(None);
        assert_eq!(report(&mut prev).level, DiagnosticStatus::WARN);
    }

    #[test]
    fn refused_publishes_warn_only_while_they_happen() {
        let st = Stats::default();
        let guard = guard::Status::default();
        let cfg = Config::default();
        let mut prev = Previous::at(monotonic_ns());
        let report = |prev: &mut Previous| {
            diagnostics(&st, &guard, None, &cfg, prev, "sff_twin: twin", "/sff_twin").status[0]
                .clone()
        };
        assert_eq!(report(&mut prev).level, DiagnosticStatus::OK);
        st.publish_failures.store(40, Ordering::Relaxed);
        let s = report(&mut prev);
        assert_eq!(s.level, DiagnosticStatus::WARN);
        assert!(s.message.starts_with("40 samples refused"), "{}", s.message);
        // No new refusal since: back to OK, the total still reported.
        let s = report(&mut prev);
        assert_eq!(s.level, DiagnosticStatus::OK);
        let total = s.values.iter().find(|kv| kv.key == "publish_failures");
        assert_eq!(total.map(|kv| kv.value.as_str()), Some("40"));
    }
}
