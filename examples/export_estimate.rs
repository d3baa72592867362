//! Writes, as one JSON document, a measurement sequence and this crate's estimator's answers
//! on it, for an independent implementation of the same filter to run and compare against
//! (`benches/baseline/ekf.py`):
//!
//! - `reduced`: the default twin's reduced modal model (4 modes), with the same keys as
//!   `examples/export_model.rs` writes (tensors, motor inertia, joint stiffness, physics step,
//!   sub-step count) and the retained frequencies;
//! - `settings`: the default [`EstimatorSettings`] the filter runs with (process noise
//!   densities, initial standard deviations, the encoders' noise);
//! - `sequence`: the torque held over each physics step (3 N·m for 150 steps, free for 150,
//!   −1.5 N·m for 100) and the two encoders' readings at the end of each step, as the twin's
//!   sensors report them (default sensors, noise seed 7);
//! - `estimate`: after each step's prediction and update, the filter's state `x = [q, q̇]`
//!   and the standard deviation of each coordinate, `√Pᵢᵢ`.
//!
//! The filter starts at the twin's start (at rest) with the default initial uncertainty.
//! Floats are written in shortest round-trip form, so the reader gets the exact bits.
//!
//! Usage: `cargo run --release --example export_estimate -- OUT.json`
//! (`tests/estimator_baseline.rs` includes this file for [`document`].)

use std::f64::consts::TAU;
use std::io::Write;

use anyhow::{Context, Result};
use serde_json::{Value, json};
use sff_twin::model::estimator::{Channel, Estimator, EstimatorSettings, Measurement};
use sff_twin::model::{Command, MAX_H_OMEGA, SensorSuite, Twin, TwinSettings};

/// The torque profile: `(torque in N·m, physics steps)`.
const PROFILE: [(f64, usize); 3] = [(3.0, 150), (0.0, 150), (-1.5, 100)];
/// Seed of the sensors' noise.
const SEED: u64 = 7;

fn main() -> Result<()> {
    let path = std::env::args()
        .nth(1)
        .context("usage: export_estimate OUT.json")?;
    let doc = document()?;
    let mut f = std::io::BufWriter::new(
        std::fs::File::create(&path).with_context(|| format!("creating {path}"))?,
    );
    serde_json::to_writer(&mut f, &doc).with_context(|| format!("writing {path}"))?;
    f.flush().with_context(|| format!("writing {path}"))?;
    Ok(())
}

/// The document described in the file docs.
///
/// # Errors
/// A model, filter or sensor that cannot be built, a step that diverges, a refused
/// measurement.
pub(crate) fn document() -> Result<Value> {
    let twin_settings = TwinSettings::default();
    let mut twin = Twin::new(&twin_settings)?;
    let settings = EstimatorSettings::default();
    let mut filter = Estimator::for_twin(&twin, &settings)?;
    let mut sensors = SensorSuite::new(settings.sensors, SEED)?;
    let model = twin.model().clone();
    let t = model.tensors();
    let h = twin.step_size();
    let f_max = model
        .retained_frequencies_hz()
        .iter()
        .copied()
        .fold(0.0, f64::max);
    // The integrator's own rule (src/model/integrator/mod.rs): hω ≤ MAX_H_OMEGA on the top mode.
    let substeps = ((h * TAU * f_max / MAX_H_OMEGA).ceil() as usize).max(1);

    let steps: usize = PROFILE.iter().map(|(_, n)| n).sum();
    let mut torque = Vec::with_capacity(steps);
    let mut readings = Vec::with_capacity(steps);
    let mut state = Vec::with_capacity(steps);
    let mut std = Vec::with_capacity(steps);
    let start = twin.time();
    let mut k = 0usize;
    for (tau, n) in PROFILE {
        for _ in 0..n {
            // Stamps on the grid exactly, as the filter steps (`start + k h`).
            filter.input(start + k as f64 * h, tau)?;
            twin.step(Command::Torque(tau))?;
            k += 1;
            let stamp = start + k as f64 * h;
            let exact = twin.readings()?;
            let sensed = sensors.observe(twin.time(), &exact);
            let m = Measurement::new(stamp)
                .with(Channel::MotorAngle, sensed.motor_angle)
                .with(Channel::HubAngle, sensed.hub_angle);
            filter
                .measure(&m)
                .map_err(|r| anyhow::anyhow!("step {k}: measurement refused: {r}"))?;
            torque.push(tau);
            readings.push([sensed.motor_angle, sensed.hub_angle]);
            state.push(filter.state().to_vec());
            std.push(filter.state_std().to_vec());
        }
    }
    let enc = &settings.sensors;
    let doc = json!({
        "reduced": {
            "modes": model.flexible_coordinates(),
            "retained_hz": model.retained_frequencies_hz(),
            "motor_inertia": twin_settings.arm.motor_inertia,
            "joint_stiffness": twin_settings.arm.joint_stiffness,
            "j0": t.j0,
            "c": t.c,
            "mw_minus_g": t.mw_minus_g,
            "mj": t.mj,
            "kz": t.kz,
            "s3": t.s3,
            "q4": t.q4,
            "tip_w": t.tip_w,
            "tip_slope": t.tip_slope,
            "step_s": h,
            "substeps": substeps,
        },
        "settings": {
            "torque_noise": settings.torque_noise,
            "rigid_acceleration_noise": settings.rigid_acceleration_noise,
            "modal_acceleration_noise": settings.modal_acceleration_noise,
            "initial_angle_std": settings.initial_angle_std,
            "initial_speed_std": settings.initial_speed_std,
            "initial_tip_deflection_std": settings.initial_tip_deflection_std,
            "encoder_noise_std": [enc[0].noise_std, enc[1].noise_std],
            "encoder_resolution": [enc[0].resolution, enc[1].resolution],
        },
        "sequence": {
            "seed": SEED,
            "torque": torque,
            "encoders": readings,
        },
        "estimate": {
            "state": state,
            "std": std,
        },
    });
    Ok(doc)
}
