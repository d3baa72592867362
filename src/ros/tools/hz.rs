//! `sff_twin hz`: the receive rate and the gaps of a `sensor_msgs/JointState` stream, seen
//! from a real-time Rust subscriber (what `ros2 topic hz` reports, with the gaps and the
//! stamps), and how much of each gap the machine itself explains.
//!
//! The subscriber (its receive task and its middleware threads) runs under `SCHED_FIFO`
//! [`PROBE_PRIORITY`], below the twin's threads, with a deep queue, so its own scheduling adds
//! little to what it measures (an rclpy subscriber adds several hundred µs at p99 here).
//!
//! # Telling the twin's gaps from the machine's
//! On a virtual machine every thread now and then wakes milliseconds late, whatever it is
//! (the hypervisor runs something else; MEASURING.md). To tell such a stall from one of the
//! twin, one sleeper thread per CPU, pinned to it, under `SCHED_FIFO` 99 (above every thread
//! of the twin, so nothing the twin does can delay it, only the kernel or the hypervisor),
//! sleeps to absolute deadlines 1 ms apart and records each wake-up more than
//! [`STALL_THRESHOLD_S`] late as a stall `[deadline, wake-up]`: the method of `cyclictest`.
//! A received gap longer than the allowed `long_gap_periods` is *explained by the machine*
//! when the stalls cover all of it but the allowed length; otherwise it is the twin's (or
//! the transport's) and counted in `unexplained_long_gaps`.

use std::pin::pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use futures::StreamExt;
use ros2_client::{
    MessageTypeName, Name, QosProfile,
    qos::{Durability, History, Reliability, WhenFull},
};
use serde::Serialize;

use crate::ros::msgs::JointState;
use crate::ros::rt::os::{pin_thread, request_fifo};
use crate::ros::tools::tool_node;
use crate::{Error, Result};

/// `SCHED_FIFO` priority of the subscriber: below the twin's threads (48–50), above the
/// rclpy peers the tests and `scripts/wire_gaps` run beside it under `SCHED_FIFO` 40 and above
/// ordinary work. At the peers' own priority, a peer's thread that keeps a CPU for a few ms
/// (`SCHED_FIFO` does not preempt at equal priority) would delay the subscriber while the
/// sleepers, at 99, see no stall.
pub const PROBE_PRIORITY: i32 = 45;
/// `SCHED_FIFO` priority of the per-CPU sleepers that detect machine stalls.
pub const SLEEPER_PRIORITY: i32 = 99;
/// A sleeper wake-up later than this is a stall of the machine (s).
pub const STALL_THRESHOLD_S: f64 = 0.5e-3;
/// Period of the sleepers (s).
const SLEEPER_PERIOD: Duration = Duration::from_millis(1);

/// What to measure.
#[derive(Debug, Clone)]
pub struct HzOptions {
    /// Fully qualified topic name, e.g. `/joint_states` or `/arm1/joint_states`.
    pub topic: String,
    /// DDS domain id.
    pub domain_id: u16,
    /// Recording window (s).
    pub duration_s: f64,
    /// Time between the first message and the start of the window (s).
    pub warmup_s: f64,
    /// Longest wait for the first message (s).
    pub match_timeout_s: f64,
    /// The set rate (Hz), for the period jitter and the long gaps.
    pub nominal_hz: Option<f64>,
    /// A gap over this many nominal periods is a long gap.
    pub long_gap_periods: f64,
    /// Reader history depth.
    pub depth: usize,
    /// Report the machine's stalls as wall-clock windows
    /// ([`HzReport::wall_clock`]), to judge a packet capture's gaps by.
    pub stall_windows: bool,
}

/// p50 / p99 / max of a sample (s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Spread {
    /// Median.
    pub p50_s: f64,
    /// 99th percentile.
    pub p99_s: f64,
    /// Largest.
    pub max_s: f64,
}

impl Spread {
    fn of(values: &mut [f64]) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        values.sort_by(f64::total_cmp);
        let at = |q: f64| values[((values.len() - 1) as f64 * q).round() as usize];
        Some(Self {
            p50_s: at(0.5),
            p99_s: at(0.99),
            max_s: values[values.len() - 1],
        })
    }
}

/// A received gap over the allowed length.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LongGap {
    /// When it started, from the start of the window (s).
    pub at_s: f64,
    /// Its length (s).
    pub gap_s: f64,
    /// How much of it the machine's stalls cover (s).
    pub machine_stalled_s: f64,
    /// Whether the stalls cover all of it but the allowed length.
    pub explained_by_machine: bool,
}

/// The result of one window.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct HzReport {
    /// Topic measured.
    pub topic: String,
    /// Messages received in the window.
    pub count: usize,
    /// Time from the first to the last message of the window (s).
    pub span_s: f64,
    /// Received rate (Hz).
    pub rate_hz: f64,
    /// Gaps between consecutive messages.
    pub gap: Option<Spread>,
    /// Period jitter `|gap − 1/nominal|` (with a nominal rate).
    pub jitter: Option<Spread>,
    /// Simulation time covered by the stamps (s).
    pub stamp_span_s: f64,
    /// Header-stamp gaps.
    pub stamp_gap: Option<Spread>,
    /// Whether every stamp is later than the one before.
    pub stamps_increasing: bool,
    /// The allowed gap (s) (`long_gap_periods` nominal periods), if a nominal rate is set.
    pub long_gap_limit_s: Option<f64>,
    /// Every gap over the allowed length.
    pub long_gaps: Vec<LongGap>,
    /// Long gaps the machine's stalls do not explain.
    pub unexplained_long_gaps: usize,
    /// Machine stalls during the window (a sleeper woke over 0.5 ms late).
    pub machine_stalls: usize,
    /// Longest machine stall (s).
    pub machine_max_stall_s: f64,
    /// Whether the subscriber and the sleepers ran under `SCHED_FIFO`.
    pub realtime: bool,
    /// With [`HzOptions::stall_windows`]: the window and the machine's stalls on the wall
    /// clock.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wall_clock: Option<WallClock>,
}

/// The recording window and the machine's stalls in s since the Unix epoch
/// (`CLOCK_REALTIME`, the clock of a packet capture's timestamps).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WallClock {
    /// `[start, end]` of the recording window.
    pub window_unix_s: [f64; 2],
    /// The union of the stalls in the window as `[start, end]`, sorted and disjoint.
    pub machine_stalls_unix_s: Vec<[f64; 2]>,
}

/// The machine's stalls, as seen by one `SCHED_FIFO` [`SLEEPER_PRIORITY`] sleeper pinned to each
/// CPU (see the module docs), from [`StallWatch::start`] to [`StallWatch::stop`].
#[derive(Debug)]
pub struct StallWatch {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<Vec<(Instant, Instant)>>>,
}

impl StallWatch {
    /// Starts one sleeper per CPU (at normal priority where `SCHED_FIFO` is refused).
    pub fn start() -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        let threads = (0..cpus)
            .filter_map(|cpu| {
                let stop = stop.clone();
                std::thread::Builder::new()
                    .name(format!("sff_twin-stall{cpu}"))
                    .spawn(move || sleeper(cpu, &stop))
                    .ok()
            })
            .collect();
        Self { stop, threads }
    }

    /// Stops the sleepers; returns every wake-up later than [`STALL_THRESHOLD_S`] as
    /// `(deadline, wake-up)`, sorted by deadline. A sleeper catches up on missed deadlines one
    /// by one (as the twin's loop does), so a stall of `n` periods gives `n` entries.
    pub fn stop(self) -> Vec<(Instant, Instant)> {
        self.stop.store(true, Ordering::Relaxed);
        let mut stalls: Vec<(Instant, Instant)> = self
            .threads
            .into_iter()
            .filter_map(|h| h.join().ok())
            .flatten()
            .collect();
        stalls.sort_by_key(|&(s, _)| s);
        stalls
    }
}

fn sleeper(cpu: usize, stop: &AtomicBool) -> Vec<(Instant, Instant)> {
    let _ = pin_thread(0, cpu);
    let _ = request_fifo(SLEEPER_PRIORITY);
    let mut stalls = Vec::with_capacity(4096);
    let mut next = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        next += SLEEPER_PERIOD;
        sleep_until(next);
        let now = Instant::now();
        if now.duration_since(next).as_secs_f64() > STALL_THRESHOLD_S {
            stalls.push((next, now));
        }
        if now > next + 100 * SLEEPER_PERIOD {
            next = now;
        }
    }
    stalls
}

fn sleep_until(t: Instant) {
    let left = t.saturating_duration_since(Instant::now());
    if !left.is_zero() {
        std::thread::sleep(left);
    }
}

/// Length of `[a, b]` covered by the union of `stalls` (sorted by start).
fn covered(stalls: &[(Instant, Instant)], a: Instant, b: Instant) -> f64 {
    let mut total = 0.0;
    let mut reach = a;
    for &(s, e) in stalls {
        if e <= reach || s >= b {
            continue;
        }
        let from = s.max(reach);
        let to = e.min(b);
        if to > from {
            total += to.duration_since(from).as_secs_f64();
            reach = to;
        }
    }
    total
}

fn stamp_s(m: &JointState) -> f64 {
    f64::from(m.header.stamp.sec) + 1e-9 * f64::from(m.header.stamp.nanosec)
}

/// Subscribes to `opts.topic` (reliable, volatile, keep-last `depth`), waits for the first
/// message, lets the warm-up pass, records one window and reports it.
///
/// # Errors
/// [`Error::Usage`] for an invalid option or topic name; [`Error::Ros`] when the middleware
/// fails or no message arrives within the match timeout.
pub fn measure(opts: &HzOptions) -> Result<HzReport> {
    let positive = |name: &str, v: f64| {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(Error::Usage(format!(
                "hz: {name} must be finite and > 0, got {v}"
            )))
        }
    };
    positive("--duration", opts.duration_s)?;
    positive("--match-timeout", opts.match_timeout_s)?;
    positive("--long-gap-periods", opts.long_gap_periods)?;
    if !(opts.warmup_s.is_finite() && opts.warmup_s >= 0.0) {
        return Err(Error::Usage(format!(
            "hz: --warmup must be finite and >= 0, got {}",
            opts.warmup_s
        )));
    }
    if let Some(hz) = opts.nominal_hz {
        positive("--nominal-hz", hz)?;
    }
    let name = Name::parse(&opts.topic)
        .map_err(|e| Error::Usage(format!("hz: topic `{}`: {e}", opts.topic)))?;
    let realtime = request_fifo(PROBE_PRIORITY).is_ok();
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| Error::Ros(format!("tokio runtime: {e}")))?;
    runtime.block_on(record(opts, name, realtime))
}

async fn record(opts: &HzOptions, name: Name, realtime: bool) -> Result<HzReport> {
    let ros = |e: &dyn std::fmt::Display| Error::Ros(e.to_string());
    let (_context, mut node) = tool_node(opts.domain_id, "hz", realtime.then_some(PROBE_PRIORITY))?;
    let qos = QosProfile::subscription_default()
        .reliability(Reliability::Reliable {
            when_full: WhenFull::DEFAULT,
        })
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: opts.depth });
    let topic = node
        .create_topic(
            &name,
            MessageTypeName::new("sensor_msgs", "JointState"),
            &qos,
        )
        .map_err(|e| ros(&e))?;
    let sub = node
        .create_subscription::<JointState>(&topic, Some(qos))
        .map_err(|e| ros(&e))?;
    let mut stream = pin!(sub.async_stream());
    let mut next = async |until: Instant| -> Result<Option<(Instant, f64)>> {
        match tokio::time::timeout_at(until.into(), stream.next()).await {
            Err(_) | Ok(None) => Ok(None),
            Ok(Some(Ok((m, _)))) => Ok(Some((Instant::now(), stamp_s(&m)))),
            Ok(Some(Err(e))) => Err(Error::Ros(format!("{}: {e:?}", opts.topic))),
        }
    };
    let first_by = Instant::now() + Duration::from_secs_f64(opts.match_timeout_s);
    let Some((first, _)) = next(first_by).await? else {
        return Err(Error::Ros(format!(
            "hz: no message on {} within {} s (is the twin running, on domain {}?)",
            opts.topic, opts.match_timeout_s, opts.domain_id
        )));
    };
    let warm_end = first + Duration::from_secs_f64(opts.warmup_s);
    while next(warm_end).await?.is_some() {}

    let watch = StallWatch::start();
    let epoch = (Instant::now(), SystemTime::now());
    let expected = opts.nominal_hz.unwrap_or(1000.0) * opts.duration_s;
    let mut rx: Vec<(Instant, f64)> = Vec::with_capacity((2.0 * expected) as usize + 16);
    let start = Instant::now();
    let end = start + Duration::from_secs_f64(opts.duration_s);
    while let Some(sample) = next(end).await? {
        rx.push(sample);
    }
    let stalls: Vec<(Instant, Instant)> = watch
        .stop()
        .into_iter()
        .filter(|&(s, e)| e > start && s < end)
        .collect();
    let mut report = report(opts, start, &rx, &stalls, realtime);
    if opts.stall_windows {
        report.wall_clock = Some(WallClock::of(start, end, &stalls, epoch));
    }
    Ok(report)
}

impl WallClock {
    /// The window `[start, end]` and the union of `stalls` (sorted by start) on the wall
    /// clock, through one `(Instant, SystemTime)` pair taken together.
    fn of(
        start: Instant,
        end: Instant,
        stalls: &[(Instant, Instant)],
        epoch: (Instant, SystemTime),
    ) -> Self {
        let base = epoch
            .1
            .duration_since(UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64());
        let unix = |t: Instant| match t.checked_duration_since(epoch.0) {
            Some(d) => base + d.as_secs_f64(),
            None => base - epoch.0.duration_since(t).as_secs_f64(),
        };
        let mut windows: Vec<[f64; 2]> = Vec::new();
        for &(s, e) in stalls {
            let (s, e) = (unix(s), unix(e));
            match windows.last_mut() {
                Some(last) if s <= last[1] => last[1] = last[1].max(e),
                _ => windows.push([s, e]),
            }
        }
        Self {
            window_unix_s: [unix(start), unix(end)],
            machine_stalls_unix_s: windows,
        }
    }
}

fn report(
    opts: &HzOptions,
    start: Instant,
    rx: &[(Instant, f64)],
    stalls: &[(Instant, Instant)],
    realtime: bool,
) -> HzReport {
    let span_s = match (rx.first(), rx.last()) {
        (Some(a), Some(b)) => b.0.duration_since(a.0).as_secs_f64(),
        _ => 0.0,
    };
    let mut gaps: Vec<f64> = rx
        .windows(2)
        .map(|w| w[1].0.duration_since(w[0].0).as_secs_f64())
        .collect();
    let period = opts.nominal_hz.map(|hz| 1.0 / hz);
    let limit = period.map(|p| opts.long_gap_periods * p);
    let long_gaps: Vec<LongGap> = match limit {
        Some(limit) => rx
            .windows(2)
            .filter_map(|w| {
                let gap_s = w[1].0.duration_since(w[0].0).as_secs_f64();
                (gap_s > limit).then(|| {
                    let machine_stalled_s = covered(stalls, w[0].0, w[1].0);
                    LongGap {
                        at_s: w[0].0.duration_since(start).as_secs_f64(),
                        gap_s,
                        machine_stalled_s,
                        explained_by_machine: gap_s - machine_stalled_s <= limit,
                    }
                })
            })
            .collect(),
        None => Vec::new(),
    };
    let mut jitter: Vec<f64> =
        period.map_or_else(Vec::new, |p| gaps.iter().map(|g| (g - p).abs()).collect());
    let mut stamp_gaps: Vec<f64> = rx.windows(2).map(|w| w[1].1 - w[0].1).collect();
    let stamps_increasing = stamp_gaps.iter().all(|&g| g > 0.0);
    let stamp_span_s = match (rx.first(), rx.last()) {
        (Some(a), Some(b)) => b.1 - a.1,
        _ => 0.0,
    };
    HzReport {
        topic: opts.topic.clone(),
        count: rx.len(),
        span_s,
        rate_hz: if span_s > 0.0 {
            (rx.len() - 1) as f64 / span_s
        } else {
            0.0
        },
        gap: Spread::of(&mut gaps),
        jitter: Spread::of(&mut jitter),
        stamp_span_s,
        stamp_gap: Spread::of(&mut stamp_gaps),
        stamps_increasing,
        long_gap_limit_s: limit,
        unexplained_long_gaps: long_gaps.iter().filter(|g| !g.explained_by_machine).count(),
        long_gaps,
        machine_stalls: stalls.len(),
        machine_max_stall_s: stalls
            .iter()
            .map(|&(s, e)| e.duration_since(s).as_secs_f64())
            .fold(0.0, f64::max),
        realtime,
        wall_clock: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts(nominal: f64) -> HzOptions {
        HzOptions {
            topic: "/joint_states".into(),
            domain_id: 0,
            duration_s: 1.0,
            warmup_s: 0.0,
            match_timeout_s: 1.0,
            nominal_hz: Some(nominal),
            long_gap_periods: 3.0,
            depth: 1000,
            stall_windows: false,
        }
    }

    #[test]
    fn stall_windows_are_the_union_of_the_stalls_on_the_wall_clock() {
        let t0 = Instant::now();
        let ms = |x: u64| t0 + Duration::from_millis(x);
        let epoch = (ms(10), UNIX_EPOCH + Duration::from_secs(1_000));
        // Two sleepers' overlapping stalls merge; a stall before the epoch pair maps back.
        let stalls = [
            (t0, ms(2)),
            (ms(11), ms(14)),
            (ms(12), ms(15)),
            (ms(20), ms(21)),
        ];
        let clock = WallClock::of(t0, ms(30), &stalls, epoch);
        let [a, b] = clock.window_unix_s;
        assert!(
            (a - 999.990).abs() < 1e-9 && (b - 1000.020).abs() < 1e-9,
            "{a} {b}"
        );
        let w = clock.machine_stalls_unix_s;
        let expected = [
            [999.990, 999.992],
            [1000.001, 1000.005],
            [1000.010, 1000.011],
        ];
        assert_eq!(w.len(), expected.len(), "{w:?}");
        for (got, want) in w.iter().zip(expected) {
            assert!(
                (got[0] - want[0]).abs() < 1e-9 && (got[1] - want[1]).abs() < 1e-9,
                "{w:?}"
            );
        }
    }

    #[test]
    fn coverage_counts_overlapping_stalls_once() {
        let t0 = Instant::now();
        let ms = |x: u64| t0 + Duration::from_millis(x);
        let stalls = [
            (ms(1), ms(4)),
            (ms(2), ms(5)),
            (ms(8), ms(9)),
            (ms(20), ms(30)),
        ];
        // [0, 10]: 1..5 and 8..9 → 5 ms.
        assert!((covered(&stalls, ms(0), ms(10)) - 5e-3).abs() < 1e-9);
        // [3, 8.5]: 3..5 and 8..8.5 → 2.5 ms.
        let b = t0 + Duration::from_micros(8500);
        assert!((covered(&stalls, ms(3), b) - 2.5e-3).abs() < 1e-9);
        assert_eq!(covered(&stalls, ms(10), ms(19)), 0.0);
    }

    #[test]
    fn a_long_gap_is_the_machines_only_when_its_stalls_cover_it() {
        let t0 = Instant::now();
        let ms = |x: u64| t0 + Duration::from_millis(x);
        // Messages every 1 ms, with a 6 ms hole after 10 ms and another after 30 ms.
        let rx: Vec<(Instant, f64)> = (0..=10)
            .chain(16..=30)
            .chain(36..=40)
            .map(|i| (ms(i), i as f64 * 1e-3))
            .collect();
        // The machine stalled 10.5..14.5 ms (covers all but 2 ms of the first hole), and
        // only 31..32 ms in the second.
        let stalls = [
            (
                t0 + Duration::from_micros(10_500),
                t0 + Duration::from_micros(14_500),
            ),
            (ms(31), ms(32)),
        ];
        let r = report(&opts(1000.0), t0, &rx, &stalls, true);
        assert_eq!(r.long_gaps.len(), 2, "{r:?}");
        assert!(r.long_gaps[0].explained_by_machine, "{r:?}");
        assert!(!r.long_gaps[1].explained_by_machine, "{r:?}");
        assert_eq!(r.unexplained_long_gaps, 1);
        assert_eq!(r.machine_stalls, 2);
        assert!((r.machine_max_stall_s - 4e-3).abs() < 1e-9);
        assert!(r.stamps_increasing);
        assert_eq!(r.count, 11 + 15 + 5);
        let gap = r.gap.expect("gaps");
        assert!((gap.max_s - 6e-3).abs() < 1e-9 && (gap.p50_s - 1e-3).abs() < 1e-9);
    }

    #[test]
    fn stamps_that_go_back_are_reported() {
        let t0 = Instant::now();
        let rx = [
            (t0, 1.0),
            (t0 + Duration::from_millis(1), 1.001),
            (t0 + Duration::from_millis(2), 1.0005),
        ];
        let r = report(&opts(1000.0), t0, &rx, &[], false);
        assert!(!r.stamps_increasing);
        assert!(r.long_gaps.is_empty());
    }
}
