//! `sff_twin simulate`: runs the twin offline, as fast as it computes, under a torque profile
//! or a speed set-point, and writes the sampled outputs as CSV and/or a JSON summary.
//!
//! With `--sensors` each CSV row also carries what the simulated sensors (`sensors.*`,
//! [`SensorSuite`]) report at that sample, read from the twin's exact [`Twin::readings`]:
//! the columns [`SENSOR_COLUMNS`], after the modal coordinates. Without it the CSV is the same
//! to the byte.
//!
//! The twin always integrates the exact in-plane kinematics (MODEL.md §5), so its vibration
//! frequencies are the `stiffening+softening` ones whatever `model.softening` says (that flag
//! selects the frequency answers only).

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use crate::config::Config;
use crate::model::{Command, Readings, SensorSuite, Twin};
use crate::plot::HistoryPlot;
use crate::profile::{SpeedProfile, TorqueProfile};
use crate::{Error, Result};

/// Arguments of `sff_twin simulate`.
#[derive(clap::Args, Debug, Clone)]
pub struct SimulateArgs {
    /// Simulated duration in s.
    #[arg(long, value_name = "S", default_value_t = 10.0)]
    pub duration: f64,
    /// Torque profile: `step:AMP[@T0]`, `pulse:AMP:WIDTH[@T0]`, sine:AMP:FREQ_HZ,
    /// chirp:AMP:F0:F1 or file:PATH.csv (N·m, s, Hz).
    #[arg(long, value_name = "PROFILE", conflicts_with = "speed")]
    pub torque: Option<TorqueProfile>,
    /// Motor-speed set-point for the PI servo, `SETPOINT[@T0]` (rad/s, s).
    #[arg(long, value_name = "SETPOINT[@T0]")]
    pub speed: Option<SpeedProfile>,
    /// Write the sampled outputs to this CSV file.
    #[arg(long, value_name = "FILE.csv")]
    pub out: Option<PathBuf>,
    /// CSV sample rate in Hz (default: `sim.publish_rate_hz`); at most the physics rate.
    #[arg(long, value_name = "HZ")]
    pub sample_rate: Option<f64>,
    /// Add the simulated sensors' readings (`sensors.*`) to the CSV, as the columns
    /// motor_angle_meas_rad, hub_angle_meas_rad, root_moment_meas_Nm,
    /// tip_accel_tangential_meas_m_s2, tip_accel_normal_meas_m_s2.
    #[arg(long, requires = "out")]
    pub sensors: bool,
    /// Print a JSON summary on stdout.
    #[arg(long)]
    pub json: bool,
    /// Plot hub angle, tip deflection and torque against time (at the CSV sample rate) to
    /// this file: .svg or .png.
    #[arg(long, value_name = "FILE")]
    pub plot: Option<PathBuf>,
}

/// The JSON summary of a run.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Summary {
    /// Largest |w(L)| over the run, in m.
    pub peak_tip_deflection_m: f64,
    /// Hub speed at the end, in rad/s.
    pub final_hub_speed_rad_s: f64,
    /// `(E_end − E₀ − (work in − dissipated)) / max E`.
    pub energy_balance_error: f64,
    /// Largest relative change of the angular momentum (corrected for motor friction) after
    /// the last step with a non-zero torque.
    pub momentum_drift: f64,
    /// Wall-clock time of the integration, in s.
    pub wall_time_s: f64,
}

/// The sensor columns of `--sensors`, in order: the motor and hub encoders (rad), the root
/// strain gauge's bending moment (N·m) and the tip accelerometer's axes along and normal to
/// the deformed link's tip (m/s²), each as the sensor reports it ([`Readings`]).
pub const SENSOR_COLUMNS: [&str; 5] = [
    "motor_angle_meas_rad",
    "hub_angle_meas_rad",
    "root_moment_meas_Nm",
    "tip_accel_tangential_meas_m_s2",
    "tip_accel_normal_meas_m_s2",
];

/// CSV column header (names with units), with the sensor columns when asked.
fn header(modes: usize, sensors: bool) -> String {
    let mut h = String::from(
        "t_s,torque_Nm,motor_angle_rad,motor_speed_rad_s,hub_angle_rad,hub_speed_rad_s,\
         spring_torque_Nm,tip_deflection_m,tip_deflection_rate_m_s,tip_slope_rad,\
         tip_x_m,tip_y_m,energy_J,angular_momentum_Nms",
    );
    for i in 1..=modes {
        h.push_str(&format!(",z{i}_sqrtkg"));
    }
    if sensors {
        for c in SENSOR_COLUMNS {
            h.push(',');
            h.push_str(c);
        }
    }
    h
}

fn row(out: &mut impl Write, twin: &Twin, sensed: Option<&Readings>) -> std::io::Result<()> {
    let o = twin.outputs();
    write!(
        out,
        "{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
        o.time,
        o.torque,
        o.motor_angle,
        o.motor_speed,
        o.hub_angle,
        o.hub_speed,
        o.spring_torque,
        o.tip_deflection,
        o.tip_deflection_rate,
        o.tip_slope,
        o.tip_position[0],
        o.tip_position[1],
        twin.energy(),
        twin.angular_momentum()
    )?;
    for z in &o.modal {
        write!(out, ",{z}")?;
    }
    if let Some(r) = sensed {
        let [tangential, normal] = r.tip_acceleration;
        write!(
            out,
            ",{},{},{},{tangential},{normal}",
            r.motor_angle, r.hub_angle, r.root_moment
        )?;
    }
    writeln!(out)
}

/// Runs the simulation and returns its summary (without printing it).
///
/// # Errors
/// [`Error::Usage`] for bad arguments; [`Error::Model`] for bad parameters or a diverging
/// state (the error says when; rows up to then are written, never a non-finite one);
/// [`Error::Io`] if the CSV cannot be written.
pub fn simulate(cfg: &Config, args: &SimulateArgs) -> Result<Summary> {
    if !(args.duration.is_finite() && args.duration > 0.0) {
        return Err(Error::Usage(format!(
            "--duration: allowed finite, > 0 s, got {}",
            args.duration
        )));
    }
    let mut twin = Twin::new(&cfg.twin_settings())?;
    let rate = cfg.sim.physics_rate_hz;
    let sample_rate = args
        .sample_rate
        .unwrap_or(cfg.sim.publish_rate_hz.min(rate));
    if !(sample_rate.is_finite() && sample_rate > 0.0 && sample_rate <= rate) {
        return Err(Error::Usage(format!(
            "--sample-rate: allowed 0 < HZ <= sim.physics_rate_hz = {rate}, got {sample_rate}"
        )));
    }
    let decimation = ((rate / sample_rate).round() as u64).max(1);
    let mut plot = args.plot.as_deref().map(HistoryPlot::new).transpose()?;
    let steps = (args.duration * rate).round() as u64;
    let mut writer = match &args.out {
        Some(path) => {
            let file = std::fs::File::create(path).map_err(|source| Error::Io {
                path: path.clone(),
                source,
            })?;
            Some((std::io::BufWriter::new(file), path.clone()))
        }
        None => None,
    };
    let io_err = |path: &PathBuf, source| Error::Io {
        path: path.clone(),
        source,
    };
    let mut sensors = if args.sensors && writer.is_some() {
        Some(SensorSuite::new(cfg.sensor_specs(), cfg.sensors.seed)?)
    } else {
        None
    };
    // What the sensors report at the current sample (read only when asked for).
    let mut sense = |twin: &mut Twin| -> Result<Option<Readings>> {
        match sensors.as_mut() {
            Some(suite) => {
                let exact = twin.readings()?;
                Ok(Some(suite.observe(twin.time(), &exact)))
            }
            None => Ok(None),
        }
    };
    if let Some((w, path)) = writer.as_mut() {
        let sensed = sense(&mut twin)?;
        let modes = twin.model().flexible_coordinates();
        writeln!(w, "{}", header(modes, sensed.is_some()))
            .and_then(|_| row(w, &twin, sensed.as_ref()))
            .map_err(|e| io_err(path, e))?;
    }
    let mut record = |twin: &Twin| {
        if let Some(p) = plot.as_mut() {
            let o = twin.outputs();
            p.push(o.time, o.hub_angle, o.tip_deflection, o.torque);
        }
    };
    record(&twin);
    let e0 = twin.energy();
    let mut e_max = e0.abs();
    let mut peak = 0.0f64;
    let mut p_ref_res = twin.momentum_residual();
    let mut p_ref = twin.angular_momentum().abs();
    let mut drift = 0.0f64;
    let start = Instant::now();
    for k in 0..steps {
        let t = twin.time();
        let command = match (&args.torque, &args.speed) {
            (_, Some(speed)) => Command::Speed(speed.setpoint(t)),
            (Some(profile), None) => Command::Torque(profile.torque(t, args.duration)),
            (None, None) => Command::Torque(0.0),
        };
        twin.step(command)?;
        let o = twin.outputs();
        peak = peak.max(o.tip_deflection.abs());
        e_max = e_max.max(twin.energy().abs());
        if o.torque != 0.0 {
            p_ref_res = twin.momentum_residual();
            p_ref = twin.angular_momentum().abs();
            drift = 0.0;
        } else {
            let scale = if p_ref > 0.0 { p_ref } else { 1.0 };
            drift = drift.max((twin.momentum_residual() - p_ref_res).abs() / scale);
        }
        if (k + 1) % decimation == 0 {
            record(&twin);
            if let Some((w, path)) = writer.as_mut() {
                let sensed = sense(&mut twin)?;
                row(w, &twin, sensed.as_ref()).map_err(|e| io_err(path, e))?;
            }
        }
    }
    let wall = start.elapsed().as_secs_f64();
    if let Some((w, path)) = writer.as_mut() {
        w.flush().map_err(|e| io_err(path, e))?;
    }
    if let Some(p) = &plot {
        p.write()?;
    }
    let scale = if e_max > 0.0 { e_max } else { 1.0 };
    Ok(Summary {
        peak_tip_deflection_m: peak,
        final_hub_speed_rad_s: twin.outputs().hub_speed,
        energy_balance_error: twin.energy_residual() / scale,
        momentum_drift: drift,
        wall_time_s: wall,
    })
}

/// `sff_twin simulate`: runs [`simulate`] and prints the summary (JSON with `--json`).
///
/// # Errors
/// As [`simulate`].
pub fn run(cfg: &Config, args: &SimulateArgs) -> Result<()> {
    let summary = simulate(cfg, args)?;
    if args.json {
        let text = serde_json::to_string_pretty(&summary)
            .map_err(|e| Error::Usage(format!("JSON summary: {e}")))?;
        println!("{text}");
    } else {
        println!(
            "peak tip deflection {:.6} m, final hub speed {:.6} rad/s, energy balance error {:.3e}, \
             momentum drift {:.3e}, wall time {:.3} s",
            summary.peak_tip_deflection_m,
            summary.final_hub_speed_rad_s,
            summary.energy_balance_error,
            summary.momentum_drift,
            summary.wall_time_s
        );
    }
    Ok(())
}
