//! `sff_twin hz`: the receive rate, gaps and period jitter of the twin's `joint_states` from a
//! real-time Rust subscriber, with the machine's own stalls measured beside them
//! ([`crate::ros::tools::hz`]).

use crate::ros::tools::hz::{HzOptions, HzReport, measure};

/// Arguments of `sff_twin hz`.
#[derive(Debug, Clone, clap::Args)]
pub struct HzArgs {
    /// Topic (`sensor_msgs/msg/JointState`), fully qualified.
    #[arg(long, default_value = "/joint_states")]
    pub topic: String,
    /// DDS domain id, 0..=232 (default: `ROS_DOMAIN_ID`, else 0).
    #[arg(long, env = "ROS_DOMAIN_ID", value_name = "ID", default_value_t = 0)]
    pub domain_id: u16,
    /// Recording window (s).
    #[arg(long, value_name = "S", default_value_t = 10.0)]
    pub duration: f64,
    /// Time after the first message before the window starts (s).
    #[arg(long, value_name = "S", default_value_t = 1.0)]
    pub warmup: f64,
    /// Longest wait for the first message (s).
    #[arg(long, value_name = "S", default_value_t = 20.0)]
    pub match_timeout: f64,
    /// The set publish rate (Hz): enables the period jitter and the long-gap count.
    #[arg(long, value_name = "HZ")]
    pub nominal_hz: Option<f64>,
    /// A gap over this many nominal periods is a long gap.
    #[arg(long, value_name = "N", default_value_t = 3.0)]
    pub long_gap_periods: f64,
    /// Reader history depth (keep-last).
    #[arg(long, value_name = "N", default_value_t = 1000)]
    pub depth: usize,
    /// Print the report as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Add the window and the machine's stalls on the wall clock to the JSON report
    /// (`wall_clock`), to judge a packet capture's gaps by (`scripts/wire_gaps`).
    #[arg(long, requires = "json")]
    pub stall_windows: bool,
}

/// Runs `sff_twin hz`.
///
/// # Errors
/// [`crate::Error::Usage`] for an invalid option (named, with its range and value);
/// [`crate::Error::Ros`] if the middleware fails or no message arrives in time.
pub fn run(args: &HzArgs) -> crate::Result<()> {
    if args.domain_id > 232 {
        return Err(crate::Error::Usage(format!(
            "invalid --domain-id {}: allowed 0 to 232",
            args.domain_id
        )));
    }
    if !(1..=1_000_000).contains(&args.depth) {
        return Err(crate::Error::Usage(format!(
            "invalid --depth {}: allowed 1 to 1000000",
            args.depth
        )));
    }
    let report = measure(&HzOptions {
        topic: args.topic.clone(),
        domain_id: args.domain_id,
        duration_s: args.duration,
        warmup_s: args.warmup,
        match_timeout_s: args.match_timeout,
        nominal_hz: args.nominal_hz,
        long_gap_periods: args.long_gap_periods,
        depth: args.depth,
        stall_windows: args.stall_windows,
    })?;
    if args.json {
        let text = serde_json::to_string(&report)
            .map_err(|e| crate::Error::Usage(format!("report: {e}")))?;
        println!("{text}");
    } else {
        print!("{}", human(&report));
    }
    Ok(())
}

fn us(s: f64) -> String {
    format!("{:.0} µs", s * 1e6)
}

fn human(r: &HzReport) -> String {
    let mut out = format!(
        "{}: {} messages in {:.3} s, {:.2} Hz{}\n",
        r.topic,
        r.count,
        r.span_s,
        r.rate_hz,
        super::realtime_note(r.realtime)
    );
    for (what, spread) in [("gaps", r.gap), ("period jitter", r.jitter)] {
        if let Some(v) = spread {
            out += &format!(
                "{what} p50 / p99 / max: {} / {} / {}\n",
                us(v.p50_s),
                us(v.p99_s),
                us(v.max_s)
            );
        }
    }
    if let Some(limit) = r.long_gap_limit_s {
        out += &format!(
            "gaps over {}: {} ({} not explained by a machine stall)\n",
            us(limit),
            r.long_gaps.len(),
            r.unexplained_long_gaps
        );
    }
    out += &format!(
        "machine stalls (a SCHED_FIFO 99 sleeper over 0.5 ms late): {}, longest {}\n",
        r.machine_stalls,
        us(r.machine_max_stall_s)
    );
    out += &format!(
        "stamps: {:.3} s of simulation time, {}\n",
        r.stamp_span_s,
        if r.stamps_increasing {
            "increasing"
        } else {
            "NOT increasing"
        }
    );
    out
}
