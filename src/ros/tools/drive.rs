//! `sff_twin drive`: plays a torque profile (the profiles of `sff_twin simulate`) into a
//! running twin's `torque_cmd`, one `std_msgs/Float64` per period, from a real-time thread.
//!
//! What a controls engineer uses to run on the live twin exactly what was simulated offline,
//! and a command source fast enough to flood it: an rclpy publisher tops out near 10 kHz on
//! this kind of machine, this one holds tens of kHz.
//!
//! # Timing
//! Command `k` is due at `start + k / rate` and carries `τ(k / rate)` of the profile. The
//! publishing thread runs under `SCHED_FIFO` [`DRIVE_PRIORITY`] (below every thread of the
//! twin, so a flood never takes the CPU from the physics) and sleeps to each absolute
//! deadline; a command found late is sent at once, so the average rate is the set one. When
//! the thread falls more than [`MAX_LAG_S`] behind (the machine stalled), it skips ahead to the
//! command due now rather than bursting the backlog, and counts a resync.
//!
//! # Delivery
//! Reliable, volatile, keep-last [`DEPTH`]: what `ros2 topic pub` offers, so the twin's
//! default command subscription matches it. The tool waits for the twin's subscription to
//! match and `settle` seconds more (the twin has to match this writer too before it
//! acknowledges), and stays `linger` seconds after the last command so that a lost sample can
//! still be repaired.

use std::time::{Duration, Instant};

use ros2_client::{
    MessageTypeName, Name, Publisher, QosProfile,
    qos::{Durability, History, Reliability, WhenFull},
};
use serde::Serialize;

use crate::profile::TorqueProfile;
use crate::ros::msgs::Float64;
use crate::ros::rt::os::{monotonic_ns, request_fifo, sleep_until};
use crate::ros::tools::tool_node;
use crate::{Error, Result};

/// `SCHED_FIFO` priority of the publishing thread and of this process's middleware threads:
/// below the twin's (48–50), above ordinary work.
pub const DRIVE_PRIORITY: i32 = 40;
/// Largest lag behind the schedule that is caught up by sending at once (s).
pub const MAX_LAG_S: f64 = 0.1;
/// Writer history depth.
pub const DEPTH: usize = 10;
/// Highest rate accepted (Hz).
pub const MAX_RATE_HZ: f64 = 100_000.0;

/// What to send, where, and how fast.
#[derive(Debug, Clone)]
pub struct DriveOptions {
    /// Fully qualified topic name, e.g. `/torque_cmd` or `/arm1/torque_cmd`.
    pub topic: String,
    /// DDS domain id.
    pub domain_id: u16,
    /// The torque against time.
    pub profile: TorqueProfile,
    /// How long to play it (s).
    pub duration_s: f64,
    /// Commands per second (Hz).
    pub rate_hz: f64,
    /// One more command after the profile (N·m): what stays applied.
    pub final_torque: Option<f64>,
    /// Longest wait for the twin's subscription (s).
    pub match_timeout_s: f64,
    /// Wait after the match before the first command (s).
    pub settle_s: f64,
    /// Wait after the last command before leaving (s).
    pub linger_s: f64,
}

/// What was sent.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DriveReport {
    /// Topic written.
    pub topic: String,
    /// Commands published (the final one included).
    pub sent: u64,
    /// From the first command to the last (s).
    pub seconds: f64,
    /// Achieved rate, `(sent − 1) / seconds` (Hz).
    pub rate_hz: f64,
    /// Commands the writer refused (its send window stayed full for 100 ms).
    pub refused: u64,
    /// Times the thread fell over [`MAX_LAG_S`] behind and skipped ahead.
    pub resyncs: u64,
    /// Largest lag of a command behind its deadline (s).
    pub max_lag_s: f64,
    /// The last torque sent (N·m).
    pub last_torque: f64,
    /// Whether the publishing thread ran under `SCHED_FIFO`.
    pub realtime: bool,
}

fn check(what: &str, v: f64, ok: bool, range: &str) -> Result<()> {
    if ok {
        Ok(())
    } else {
        Err(Error::Usage(format!(
            "drive: invalid {what} {v}: allowed {range}"
        )))
    }
}

impl DriveOptions {
    /// Checks every field (the error names it, its range and the value); returns the topic
    /// name, parsed.
    ///
    /// # Errors
    /// [`Error::Usage`].
    pub fn validate(&self) -> Result<Name> {
        let finite_pos = |v: f64| v.is_finite() && v > 0.0;
        let finite_non_neg = |v: f64| v.is_finite() && v >= 0.0;
        check(
            "--rate",
            self.rate_hz,
            finite_pos(self.rate_hz) && self.rate_hz <= MAX_RATE_HZ,
            "> 0 and <= 100000 Hz",
        )?;
        check(
            "--duration",
            self.duration_s,
            finite_pos(self.duration_s) && self.duration_s <= 1e6,
            "> 0 and <= 1e6 s",
        )?;
        check(
            "--match-timeout",
            self.match_timeout_s,
            finite_pos(self.match_timeout_s),
            "finite and > 0 s",
        )?;
        check(
            "--settle",
            self.settle_s,
            finite_non_neg(self.settle_s),
            "finite and >= 0 s",
        )?;
        check(
            "--linger",
            self.linger_s,
            finite_non_neg(self.linger_s),
            "finite and >= 0 s",
        )?;
        if let Some(f) = self.final_torque {
            check("--final", f, f.is_finite(), "a finite torque (N·m)")?;
        }
        if self.domain_id > 232 {
            return Err(Error::Usage(format!(
                "drive: invalid --domain-id {}: allowed 0 to 232",
                self.domain_id
            )));
        }
        Name::parse(&self.topic)
            .map_err(|e| Error::Usage(format!("drive: topic `{}`: {e}", self.topic)))
    }

    /// Commands the profile makes: one per period over `[0, duration)`.
    pub fn commands(&self) -> u64 {
        (self.duration_s * self.rate_hz).ceil() as u64
    }
}

/// Connects to the twin, plays the profile and reports. `on_start` is called once, just
/// before the first command.
///
/// # Errors
/// [`Error::Usage`] for invalid options; [`Error::Ros`] when the middleware fails or no
/// subscriber matches within the match timeout.
pub fn drive(opts: &DriveOptions, on_start: impl FnOnce() + Send) -> Result<DriveReport> {
    let name = opts.validate()?;
    let ros = |e: &dyn std::fmt::Display| Error::Ros(e.to_string());
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .map_err(|e| ros(&e))?;
    let (context, mut node) = tool_node(opts.domain_id, "drive", Some(DRIVE_PRIORITY))?;
    let qos = QosProfile::publisher_default()
        .reliability(Reliability::Reliable {
            when_full: WhenFull::DEFAULT,
        })
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: DEPTH });
    let topic = node
        .create_topic(&name, MessageTypeName::new("std_msgs", "Float64"), &qos)
        .map_err(|e| ros(&e))?;
    let publisher: Publisher<Float64> = node
        .create_publisher(&topic, Some(qos))
        .map_err(|e| ros(&e))?;
    let spinner = node.spinner().map_err(|e| ros(&e))?;
    runtime.spawn(async move {
        if let Err(e) = spinner.spin().await {
            log::error!("drive: ROS spinner stopped: {e}");
        }
    });
    let matched = runtime.block_on(async {
        tokio::time::timeout(
            Duration::from_secs_f64(opts.match_timeout_s),
            publisher.wait_for_subscription(&node),
        )
        .await
    });
    if matched.is_err() {
        return Err(Error::Ros(format!(
            "drive: no subscriber on {} within {} s (is the twin running, on domain {}?)",
            opts.topic, opts.match_timeout_s, opts.domain_id
        )));
    }
    std::thread::sleep(Duration::from_secs_f64(opts.settle_s));
    let report = std::thread::scope(|s| {
        std::thread::Builder::new()
            .name("sff_twin-drive".into())
            .spawn_scoped(s, || play(opts, &publisher, on_start))
            .map_err(|e| ros(&e))?
            .join()
            .map_err(|_| Error::Ros("drive: the publishing thread panicked".into()))
    })?;
    std::thread::sleep(Duration::from_secs_f64(opts.linger_s));
    // Entities before the node, the node (and its spinner) before the participant.
    drop(publisher);
    drop(node);
    drop(runtime);
    drop(context);
    Ok(report)
}

fn play(
    opts: &DriveOptions,
    publisher: &Publisher<Float64>,
    on_start: impl FnOnce(),
) -> DriveReport {
    let realtime = request_fifo(DRIVE_PRIORITY).is_ok();
    let n = opts.commands();
    let period = 1.0 / opts.rate_hz;
    let max_lag_ns = (MAX_LAG_S * 1e9) as i64;
    let (mut sent, mut refused, mut resyncs, mut max_lag_ns_seen) = (0_u64, 0_u64, 0_u64, 0_i64);
    let mut last_torque = 0.0;
    let mut send = |torque: f64| {
        match publisher.publish(Float64 { data: torque }) {
            Ok(()) => sent += 1,
            Err(_) => refused += 1,
        }
        last_torque = torque;
    };
    on_start();
    let first = Instant::now();
    let start_ns = monotonic_ns();
    let due = |k: u64| start_ns + (k as f64 * period * 1e9).round() as i64;
    let mut k = 0;
    while k < n {
        let deadline = due(k);
        let now = monotonic_ns();
        if now < deadline {
            sleep_until(deadline);
        } else if now - deadline > max_lag_ns {
            // Stalled: resume with the command due now.
            resyncs += 1;
            k = ((now - start_ns) as f64 / (period * 1e9)).floor() as u64;
            if k >= n {
                break;
            }
            continue;
        }
        max_lag_ns_seen = max_lag_ns_seen.max(monotonic_ns() - deadline);
        send(opts.profile.torque(k as f64 * period, opts.duration_s));
        k += 1;
    }
    if let Some(f) = opts.final_torque {
        send(f);
    }
    let seconds = first.elapsed().as_secs_f64();
    DriveReport {
        topic: opts.topic.clone(),
        sent,
        seconds,
        rate_hz: if seconds > 0.0 && sent > 1 {
            (sent - 1) as f64 / seconds
        } else {
            0.0
        },
        refused,
        resyncs,
        max_lag_s: max_lag_ns_seen as f64 * 1e-9,
        last_torque,
        realtime,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts() -> DriveOptions {
        DriveOptions {
            topic: "/torque_cmd".into(),
            domain_id: 0,
            profile: TorqueProfile::Step {
                amplitude: 0.1,
                start: 0.0,
            },
            duration_s: 1.0,
            rate_hz: 1000.0,
            final_torque: None,
            match_timeout_s: 1.0,
            settle_s: 0.0,
            linger_s: 0.0,
        }
    }

    #[test]
    fn every_bad_field_is_named_with_its_range_and_value() {
        type Spoil = fn(&mut DriveOptions);
        let cases: [(Spoil, &str); 7] = [
            (
                |o| o.rate_hz = 0.0,
                "--rate 0: allowed > 0 and <= 100000 Hz",
            ),
            (|o| o.rate_hz = 2e5, "--rate 200000"),
            (|o| o.duration_s = f64::NAN, "--duration NaN"),
            (|o| o.match_timeout_s = -1.0, "--match-timeout -1"),
            (|o| o.linger_s = f64::INFINITY, "--linger inf"),
            (|o| o.final_torque = Some(f64::NAN), "--final NaN"),
            (|o| o.domain_id = 233, "--domain-id 233: allowed 0 to 232"),
        ];
        for (spoil, expected) in cases {
            let mut o = opts();
            spoil(&mut o);
            let e = o.validate().expect_err(expected).to_string();
            assert!(e.contains(expected), "`{e}` should contain `{expected}`");
        }
        let mut o = opts();
        o.topic = "no spaces allowed".into();
        assert!(o.validate().is_err());
        assert!(opts().validate().is_ok());
    }

    #[test]
    fn one_command_per_period_over_the_duration() {
        let mut o = opts();
        assert_eq!(o.commands(), 1000);
        o.rate_hz = 20_000.0;
        o.duration_s = 30.0;
        assert_eq!(o.commands(), 600_000);
        o.rate_hz = 3.0;
        o.duration_s = 1.0;
        assert_eq!(o.commands(), 3);
        o.duration_s = 1.1;
        // Commands at 0, 1/3, 2/3 and 1 s, all before 1.1 s.
        assert_eq!(o.commands(), 4);
    }
}
