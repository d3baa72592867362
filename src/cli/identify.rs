//! `sff_twin identify`: fits chosen physical parameters to a recording of the arm (CSV or a
//! ROS 2 bag) and prints the estimates with their standard errors; optionally writes the fitted
//! parameter file, a JSON report and a plot of measured against fitted outputs.
//!
//! Exit status: 0 for a converged fit, 2 for unusable data or arguments (nothing written), 1
//! for a fit that does not converge (it says why; nothing written).

use std::path::PathBuf;
use std::time::Instant;

use crate::config::{Config, ParamValue};
use crate::identify::{Fit, FitOptions, Output, Record, fit};
use crate::model::{ModelError, Sensor};
use crate::plot::{FitFigure, FitSeries};
use crate::recording::{ArmTopics, read_record as read_recording};
use crate::{Error, Result};

/// Arguments of `sff_twin identify`.
#[derive(clap::Args, Debug, Clone)]
pub struct IdentifyArgs {
    /// The recording: a CSV file (the columns `simulate --out` writes), or a ROS 2 bag
    /// (`joint_states`, `tip_deflection`): a rosbag2 directory, an `.mcap` or a `.db3` file.
    #[arg(long, value_name = "FILE")]
    pub data: PathBuf,
    /// The parameters to fit, by configuration name, comma-separated (e.g.
    /// `joint.stiffness,link.flexural_rigidity`); the others keep their configured values,
    /// and the fit starts from the configured values.
    #[arg(
        long,
        value_name = "NAME[,NAME…]",
        value_delimiter = ',',
        required = true
    )]
    pub fit: Vec<String>,
    /// Known noise of a measured output, `COLUMN=SIGMA` in its unit (repeatable); the others
    /// are estimated from the residuals.
    #[arg(long, value_name = "COLUMN=SIGMA")]
    pub noise: Vec<String>,
    /// Also fit the joint twist and the motor and hub speeds at the first sample (else the
    /// arm starts at rest; the initial angle is always fitted).
    #[arg(long)]
    pub fit_initial_state: bool,
    /// Bags: the torque topic (`std_msgs/msg/Float64`, relative to `--namespace`); default
    /// `effort[0]` of `joint_states`.
    #[arg(long, value_name = "TOPIC")]
    pub torque_topic: Option<String>,
    /// Bags: the namespace of the arm's topics (e.g. `/arm1`).
    #[arg(long, value_name = "NS", default_value = "/")]
    pub namespace: String,
    /// Iteration limit of the final Levenberg–Marquardt stage.
    #[arg(long, value_name = "N", default_value_t = 100)]
    pub max_iterations: usize,
    /// Write the configuration with the fitted values as a ROS 2 parameter file (for
    /// `--config` and `run --params-file`).
    #[arg(long, value_name = "FITTED.yaml")]
    pub out: Option<PathBuf>,
    /// Plot measured and fitted outputs with the residuals to this file: .svg or .png.
    #[arg(long, value_name = "FILE")]
    pub plot: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// One estimate in the JSON report.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct JsonEstimate {
    /// The estimate.
    pub value: f64,
    /// Its standard error.
    pub std_error: f64,
    /// The start value.
    pub initial: f64,
    /// Why the data cannot tell it apart (empty when they can).
    pub flags: Vec<String>,
}

/// The JSON report.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct JsonReport {
    /// Estimates by parameter name.
    pub parameters: serde_json::Map<String, serde_json::Value>,
    /// Correlations of the parameters, in the order of `--fit`.
    pub correlation: Vec<Vec<f64>>,
    /// RMS residual of each measured output.
    pub residual_rms: serde_json::Map<String, serde_json::Value>,
    /// The noise each output was weighted with.
    pub noise: serde_json::Map<String, serde_json::Value>,
    /// Initial-state estimates.
    pub initial_state: serde_json::Map<String, serde_json::Value>,
    /// Levenberg–Marquardt iterations over all stages.
    pub iterations: usize,
    /// Whether the fit converged.
    pub converged: bool,
    /// Why the final stage stopped.
    pub status: String,
    /// The horizons of the stages (s after the first sample).
    pub horizons_s: Vec<f64>,
    /// `J / (N − n)` at the optimum.
    pub reduced_chi_square: f64,
    /// Wall-clock time of the fit, in s.
    pub wall_time_s: f64,
}

fn estimate_json(e: &crate::identify::Estimate) -> serde_json::Value {
    serde_json::to_value(JsonEstimate {
        value: e.value,
        std_error: e.std_error,
        initial: e.initial,
        flags: e.flags.clone(),
    })
    .expect("plain numbers serialise")
}

/// The JSON report of a fit.
pub fn json_report(f: &Fit, wall_time_s: f64) -> JsonReport {
    let map = |items: Vec<(String, serde_json::Value)>| items.into_iter().collect();
    JsonReport {
        parameters: map(f
            .parameters
            .iter()
            .map(|e| (e.name.clone(), estimate_json(e)))
            .collect()),
        correlation: f.correlation.clone(),
        residual_rms: map(f
            .residual_rms
            .iter()
            .map(|(o, v)| (o.column().to_string(), (*v).into()))
            .collect()),
        noise: map(f
            .noise
            .iter()
            .map(|(o, s, est)| {
                (
                    o.column().to_string(),
                    serde_json::json!({"sigma": s, "estimated": est}),
                )
            })
            .collect()),
        initial_state: map(f
            .initial_state
            .iter()
            .map(|e| {
                (
                    e.name.trim_start_matches("initial.").to_string(),
                    estimate_json(e),
                )
            })
            .collect()),
        iterations: f.iterations,
        converged: f.converged,
        status: f.status.describe().to_string(),
        horizons_s: f.horizons.clone(),
        reduced_chi_square: f.reduced_chi_square,
        wall_time_s,
    }
}

/// Parses the `--noise COLUMN=SIGMA` list.
fn parse_noise(items: &[String]) -> Result<Vec<(Output, f64)>> {
    items
        .iter()
        .map(|item| {
            let (col, sigma) = item.split_once('=').ok_or_else(|| {
                Error::Usage(format!("--noise: expected COLUMN=SIGMA, got `{item}`"))
            })?;
            let output = Output::from_column(col.trim()).ok_or_else(|| {
                Error::Usage(format!(
                    "--noise: unknown column `{col}`; allowed: {}",
                    Output::ALL.map(Output::column).join(", ")
                ))
            })?;
            let sigma: f64 = sigma
                .trim()
                .parse()
                .map_err(|_| Error::Usage(format!("--noise {col}: not a number: `{sigma}`")))?;
            if !(sigma.is_finite() && sigma > 0.0) {
                return Err(Error::Usage(format!(
                    "--noise {col}: allowed finite, > 0, got {sigma}"
                )));
            }
            Ok((output, sigma))
        })
        .collect()
}

/// The arm's topics and joints in a bag, from the arguments and the configuration.
pub fn arm_topics(cfg: &Config, namespace: &str, torque_topic: Option<&str>) -> ArmTopics {
    ArmTopics {
        namespace: namespace.to_string(),
        torque_topic: torque_topic.map(str::to_string),
        motor_joint: cfg.names.motor_joint.clone(),
        hub_joint: cfg.names.hub_joint.clone(),
    }
}

/// Reads the record `args.data` names (a CSV file, an MCAP or sqlite3 bag file, or a rosbag2
/// directory: [`crate::recording::reader`]).
///
/// # Errors
/// As [`crate::recording::read_record`].
pub fn read_record(cfg: &Config, args: &IdentifyArgs) -> Result<Record> {
    let topics = arm_topics(cfg, &args.namespace, args.torque_topic.as_deref());
    Ok(read_recording(&args.data, &topics)?.record)
}

/// The `sensors.*` noise a fit implies for each encoder it weighed: the sensor, the
/// `noise_std` to write and the σ it weighed the angle with (estimated or given with
/// `--noise`).
///
/// The σ is the whole scatter of the readings about the model, quantization included; the
/// estimator takes a reading's variance as `noise_std² + resolution²/12`, so the configured
/// quantization is taken out (`noise_std = √(σ² − resolution²/12)`, 0 where σ is below it) and
/// a twin started on the fitted file weighs the readings as the fit found them.
pub fn fitted_noise(cfg: &Config, f: &Fit) -> Vec<(Sensor, f64, f64)> {
    f.noise
        .iter()
        .filter_map(|&(output, sigma, _)| {
            let sensor = match output {
                Output::MotorAngle => Sensor::MotorAngle,
                Output::HubAngle => Sensor::HubAngle,
                _ => return None,
            };
            let resolution = cfg.sensors.spec(sensor).resolution;
            let noise_std = (sigma * sigma - resolution * resolution / 12.0)
                .max(0.0)
                .sqrt();
            Some((sensor, noise_std, sigma))
        })
        .collect()
}

/// The configuration with the fitted values in, and the encoders' noise the fit weighed them
/// with ([`fitted_noise`]).
///
/// # Errors
/// [`Error::Config`] if a fitted value falls outside its range (the fit keeps them inside).
pub fn fitted_config(cfg: &Config, f: &Fit) -> Result<Config> {
    let mut out = cfg.clone();
    for e in &f.parameters {
        out.set_value(&e.name, ParamValue::Double(e.value))?;
    }
    for (sensor, noise_std, _) in fitted_noise(cfg, f) {
        out.set_value(
            &format!("sensors.{}.noise_std", sensor.name()),
            ParamValue::Double(noise_std),
        )?;
    }
    out.validate()?;
    Ok(out)
}

/// The lines `identify --out` adds to the table: the noise it wrote for each encoder.
pub fn noise_lines(cfg: &Config, f: &Fit) -> String {
    let mut s = String::new();
    for (sensor, noise_std, sigma) in fitted_noise(cfg, f) {
        let name = sensor.name();
        let resolution = cfg.sensors.spec(sensor).resolution;
        s.push_str(&format!(
            "written: sensors.{name}.noise_std = {noise_std:.4e} (σ = {sigma:.4e} less the \
             quantization of sensors.{name}.resolution = {resolution:.4e})\n"
        ));
        if noise_std == 0.0 && resolution > 0.0 {
            s.push_str(&format!(
                "warning: σ of {name} is below the quantization of its configured resolution: \
                 sensors.{name}.resolution is coarser than these readings\n"
            ));
        }
    }
    s
}

/// The human-readable table of a fit.
pub fn table(f: &Fit) -> String {
    let mut s = format!(
        "{:<24} {:>14} {:>11} {:>31} {:>9}\n",
        "parameter", "value", "std error", "95 % interval", "change"
    );
    for e in f.parameters.iter().chain(&f.initial_state) {
        let (lo, hi) = e.interval95();
        let change = if e.initial != 0.0 {
            format!("{:+.2} %", 100.0 * (e.value / e.initial - 1.0))
        } else {
            format!("{:+.3e}", e.value - e.initial)
        };
        s.push_str(&format!(
            "{:<24} {:>14.6e} {:>11.3e} [{:>13.6e}, {:>13.6e}] {:>9}\n",
            e.name, e.value, e.std_error, lo, hi, change
        ));
    }
    for e in &f.parameters {
        for flag in &e.flags {
            s.push_str(&format!(
                "warning: {} cannot be told apart: {flag}\n",
                e.name
            ));
        }
    }
    for ((o, rms), (_, sigma, estimated)) in f.residual_rms.iter().zip(&f.noise) {
        s.push_str(&format!(
            "residual RMS {:<18} {:.4e} (weighted with σ = {:.4e}, {})\n",
            o.column(),
            rms,
            sigma,
            if *estimated { "estimated" } else { "given" }
        ));
    }
    s.push_str(&format!(
        "start: the configured values; horizon grown over {} s; {} iterations; {}\n",
        f.horizons
            .iter()
            .map(|h| format!("{h:.2}"))
            .collect::<Vec<_>>()
            .join(", "),
        f.iterations,
        if f.converged {
            "converged"
        } else {
            "NOT converged"
        }
    ));
    s
}

/// Draws measured against fitted outputs with the residuals to `path`.
///
/// # Errors
/// As [`crate::plot::fit_figure`].
pub fn plot(record: &Record, f: &Fit, path: &std::path::Path) -> Result<()> {
    let out = crate::plot::PlotFile::new(
        path,
        "--plot",
        1024,
        300 + 260 * record.outputs.len() as u32,
    )?;
    let series = record
        .outputs
        .iter()
        .zip(&f.prediction.values)
        .map(|((o, s), fitted)| FitSeries {
            label: o.column(),
            time_s: &s.time,
            measured: &s.value,
            fitted,
        })
        .collect();
    let caption = format!(
        "Identification: {}",
        f.parameters
            .iter()
            .map(|e| format!("{} = {:.5e}", e.name, e.value))
            .collect::<Vec<_>>()
            .join(", ")
    );
    crate::plot::fit_figure(&FitFigure { caption, series }, &out)
}

/// Runs the fit: reads the data, fits, and returns the fit with its wall time (nothing
/// printed or written).
///
/// # Errors
/// [`Error::Usage`] for bad data or arguments; [`Error::Model`] if the model fails.
pub fn identify(cfg: &Config, args: &IdentifyArgs) -> Result<(Record, Fit, f64)> {
    let noise = parse_noise(&args.noise)?;
    if let Some(p) = &args.plot {
        crate::plot::ImageFormat::from_path(p, "--plot")?;
    }
    let record = read_record(cfg, args)?;
    let options = FitOptions {
        parameters: args.fit.iter().map(|s| s.trim().to_string()).collect(),
        noise,
        fit_initial_state: args.fit_initial_state,
        max_iterations: args.max_iterations.max(1),
    };
    let start = Instant::now();
    let f = fit(&record, &cfg.twin_settings(), &options)?;
    Ok((record, f, start.elapsed().as_secs_f64()))
}

/// `sff_twin identify` (see the module docs).
///
/// # Errors
/// As [`identify`]; [`Error::Model`] ([`ModelError::NoConvergence`]) for a fit that does not
/// converge; [`Error::Io`] if an output cannot be written.
pub fn run(cfg: &Config, args: &IdentifyArgs) -> Result<()> {
    let (record, f, wall) = identify(cfg, args)?;
    if args.json {
        let text = serde_json::to_string_pretty(&json_report(&f, wall))
            .map_err(|e| Error::Usage(format!("JSON report: {e}")))?;
        println!("{text}");
    } else {
        print!("{}", table(&f));
    }
    if !f.converged {
        return Err(Error::Model(ModelError::NoConvergence {
            what: match f.status {
                crate::identify::lm::LmStatus::MaxIterations => {
                    "the fit (iteration limit reached; raise --max-iterations or start nearer)"
                }
                _ => {
                    "the fit (no step lowered the cost; the data may not determine the parameters)"
                }
            },
        }));
    }
    if let Some(path) = &args.out {
        let fitted = fitted_config(cfg, &f)?;
        std::fs::write(path, fitted.to_yaml("/**")).map_err(|source| Error::Io {
            path: path.clone(),
            source,
        })?;
        if !args.json {
            print!("{}", noise_lines(cfg, &f));
        }
    }
    if let Some(path) = &args.plot {
        plot(&record, &f, path)?;
    }
    Ok(())
}
