//! `sff_twin drive`: plays a torque profile into a running twin's `torque_cmd` at a fixed rate
//! ([`crate::ros::tools::drive`]).

use crate::profile::TorqueProfile;
use crate::ros::tools::drive::{DriveOptions, DriveReport, drive};

/// Arguments of `sff_twin drive`.
#[derive(Debug, Clone, clap::Args)]
pub struct DriveArgs {
    /// Torque profile, as for `simulate`: `step:AMP[@T0]`, `pulse:AMP:WIDTH[@T0]`,
    /// sine:AMP:FREQ_HZ, chirp:AMP:F0:F1 or file:PATH.csv (N·m, s, Hz).
    #[arg(long, value_name = "PROFILE")]
    pub torque: TorqueProfile,
    /// How long to play the profile (s).
    #[arg(long, value_name = "S", default_value_t = 10.0)]
    pub duration: f64,
    /// Commands per second, up to 100000 (Hz).
    #[arg(long, value_name = "HZ", default_value_t = 1000.0)]
    pub rate: f64,
    /// One more command after the profile, which stays applied (N·m; mind the twin's
    /// `command.timeout_s`).
    #[arg(long = "final", value_name = "TORQUE")]
    pub final_torque: Option<f64>,
    /// Topic (`std_msgs/msg/Float64`), fully qualified.
    #[arg(long, default_value = "/torque_cmd")]
    pub topic: String,
    /// DDS domain id, 0..=232 (default: `ROS_DOMAIN_ID`, else 0).
    #[arg(long, env = "ROS_DOMAIN_ID", value_name = "ID", default_value_t = 0)]
    pub domain_id: u16,
    /// Longest wait for the twin's subscription (s).
    #[arg(long, value_name = "S", default_value_t = 20.0)]
    pub match_timeout: f64,
    /// Wait after the match before the first command (s).
    #[arg(long, value_name = "S", default_value_t = 0.5)]
    pub settle: f64,
    /// Wait after the last command, for retransmissions, before leaving (s).
    #[arg(long, value_name = "S", default_value_t = 0.5)]
    pub linger: f64,
    /// JSON lines on stdout: `{"event":"streaming"}` at the first command, the report last.
    #[arg(long)]
    pub json: bool,
}

/// Runs `sff_twin drive`.
///
/// # Errors
/// [`crate::Error::Usage`] for an invalid option (named, with its range and value);
/// [`crate::Error::Ros`] if the middleware fails or no subscriber matches in time.
pub fn run(args: &DriveArgs) -> crate::Result<()> {
    let opts = DriveOptions {
        topic: args.topic.clone(),
        domain_id: args.domain_id,
        profile: args.torque.clone(),
        duration_s: args.duration,
        rate_hz: args.rate,
        final_torque: args.final_torque,
        match_timeout_s: args.match_timeout,
        settle_s: args.settle,
        linger_s: args.linger,
    };
    let json = args.json;
    let report = drive(&opts, move || {
        if json {
            println!("{{\"event\":\"streaming\"}}");
        } else {
            eprintln!("drive: streaming");
        }
    })?;
    if json {
        let mut v = serde_json::to_value(&report)
            .map_err(|e| crate::Error::Usage(format!("report: {e}")))?;
        v["event"] = "done".into();
        println!("{v}");
    } else {
        print!("{}", human(&report));
    }
    Ok(())
}

fn human(r: &DriveReport) -> String {
    format!(
        "{}: {} commands in {:.3} s, {:.1} Hz{}; last {} N·m\n\
         refused by the writer: {}, resyncs after a stall: {}, largest lag {:.0} µs\n",
        r.topic,
        r.sent,
        r.seconds,
        r.rate_hz,
        super::realtime_note(r.realtime),
        r.last_torque,
        r.refused,
        r.resyncs,
        r.max_lag_s * 1e6
    )
}
