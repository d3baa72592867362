//! The command line of the `sff_twin` binary: the node (default) and the offline tools.
//!
//! Exit status: 0 on success, 2 for invalid input (a parameter, an argument, a request the
//! model refuses), 1 for anything else. Errors are one line naming what is wrong.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use crate::config::Config;
use crate::model::ModelError;

pub mod campbell;
pub mod drive;
pub mod estimate;
pub mod frequencies;
pub mod hz;
pub mod identify;
pub mod logging;
pub mod modes;
pub mod recover;
pub mod run;
pub mod simulate;

/// `--config FILE` and `-p name:=value`, shared by every subcommand.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ConfigArgs {
    /// ROS 2 parameter file overriding the embedded default (only what it names).
    #[arg(long, value_name = "FILE", global = true)]
    pub config: Option<PathBuf>,
    /// Override one parameter, e.g. `-p payload.mass:=1.0` (repeatable, applied in order).
    #[arg(short = 'p', long = "param", value_name = "NAME:=VALUE", global = true)]
    pub params: Vec<String>,
}

impl ConfigArgs {
    /// Loads the configuration these arguments describe.
    ///
    /// # Errors
    /// As [`Config::load`].
    pub fn load(&self) -> crate::Result<Config> {
        Config::load(self.config.as_deref(), &self.params)
    }
}

/// Real-time digital twin of a single flexible-link, flexible-joint arm.
#[derive(Debug, Parser)]
#[command(name = "sff_twin", version, about, long_about = None)]
pub struct Cli {
    #[command(flatten)]
    config: ConfigArgs,
    /// Record every published topic of the node into this MCAP file (as `run --record`).
    #[arg(long, value_name = "FILE.mcap")]
    record: Option<PathBuf>,
    /// Replace the `--record` file if it exists (as `run --record-overwrite`).
    #[arg(long = "record-overwrite", requires = "record")]
    record_overwrite: bool,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Natural frequencies (exact at rest, FEM with centrifugal stiffening when rotating).
    Frequencies(frequencies::FrequenciesArgs),
    /// Simulate a torque or speed profile offline (CSV samples, JSON summary).
    Simulate(simulate::SimulateArgs),
    /// The ROS 2 node (also what `sff_twin` with no command starts).
    Run(run::RunArgs),
    /// Campbell diagram: natural frequencies against hub speed, as SVG or PNG.
    Campbell(campbell::CampbellArgs),
    /// Mode shapes of the arm at rest (exact solution), as SVG or PNG.
    Modes(modes::ModesArgs),
    /// Receive rate, gaps and jitter of a running twin's joint_states, from a real-time Rust
    /// subscriber, with the machine's own stalls beside them.
    Hz(hz::HzArgs),
    /// Fit physical parameters to a recording of the arm (CSV or a ROS 2 bag), with standard
    /// errors.
    Identify(identify::IdentifyArgs),
    /// Estimate the arm's state and outputs, with standard deviations, from a recording of its
    /// torque and sensors (CSV or a ROS 2 bag), with an extended Kalman filter on the twin's
    /// model.
    Estimate(estimate::EstimateArgs),
    /// Play a torque profile into a running twin's torque_cmd at a fixed rate, from a
    /// real-time publisher (up to 100 kHz).
    Drive(drive::DriveArgs),
    /// Complete a recording that was not finished (killed, power cut, full disk): every
    /// message up to its last complete chunk, then summary, indexes and footer.
    Recover(recover::RecoverArgs),
}

/// What a human report adds when a real-time tool's thread ran at normal priority.
fn realtime_note(realtime: bool) -> &'static str {
    if realtime {
        ""
    } else {
        " (not real-time: SCHED_FIFO refused)"
    }
}

/// Whether an error is the user's input (exit status 2) rather than a failure (1).
fn is_usage_error(e: &crate::Error) -> bool {
    match e {
        crate::Error::Config(_) | crate::Error::Usage(_) => true,
        crate::Error::Model(m) => matches!(
            m,
            ModelError::InvalidParameter { .. }
                | ModelError::InvalidSensor { .. }
                | ModelError::UnknownBoundary { .. }
                | ModelError::Unsupported(_)
        ),
        _ => false,
    }
}

/// Parses `std::env::args`, runs the command and maps the outcome to an exit status.
pub fn main() -> ExitCode {
    // `RUST_LOG` overrides; by default the twin's own messages (command rejections, real-time
    // scheduling, model rebuilds) and only the middleware's errors.
    logging::init("sff_twin=info,ros2_client=warn,rustdds=error");
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            if is_usage_error(&e) {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

/// The node's options, with the top-level `--record` (and `--record-overwrite`) when `run`
/// names no file of its own.
fn with_record(
    mut args: run::RunArgs,
    record: Option<PathBuf>,
    overwrite: bool,
) -> crate::Result<crate::ros::RunOptions> {
    if args.record.is_none() {
        args.record = record;
        args.record_overwrite |= overwrite;
    }
    args.to_options()
}

fn run(cli: Cli) -> crate::Result<()> {
    if cli.record.is_some() && !matches!(cli.command, None | Some(Command::Run(_))) {
        return Err(crate::Error::Usage(
            "--record: allowed only for the node (`sff_twin` or `sff_twin run`), not for an \
             offline command"
                .into(),
        ));
    }
    let cfg = cli.config.load()?;
    match cli.command {
        Some(Command::Frequencies(args)) => frequencies::run(&cfg, &args),
        Some(Command::Simulate(args)) => simulate::run(&cfg, &args),
        Some(Command::Run(args)) => {
            crate::ros::run(cfg, with_record(args, cli.record, cli.record_overwrite)?)
        }
        None => crate::ros::run(
            cfg,
            with_record(run::RunArgs::from_env()?, cli.record, cli.record_overwrite)?,
        ),
        Some(Command::Campbell(args)) => campbell::run(&cfg, &args),
        Some(Command::Modes(args)) => modes::run(&cfg, &args),
        Some(Command::Hz(args)) => hz::run(&args),
        Some(Command::Drive(args)) => drive::run(&args),
        Some(Command::Recover(args)) => recover::run(&args),
        Some(Command::Identify(args)) => identify::run(&cfg, &args),
        Some(Command::Estimate(args)) => estimate::run(&cfg, &args),
    }
}
