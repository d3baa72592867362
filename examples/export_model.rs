//! Writes, as one JSON document, everything an independent implementation needs to solve the
//! same problems as the twin, and the twin's own answers to compare against:
//!
//! - `arm`: the default arm's parameters (SI units);
//! - `fem`: for 10, 20, 40 and 80 link elements, the MODEL.md §4.2 free-motor matrices `M`
//!   and `K(Ω)` at `Ω = 20 rad/s` with softening (coordinates `[θm, θ, η]`), and the five
//!   lowest flexible frequencies this crate computes for them (Hz);
//! - `reduced`: the reduced modal model of MODEL.md §5 as the twin builds it by default
//!   (4 modes on 10 elements): its tensors ([`sff_twin::model::ModalTensors`]), the motor
//!   inertia, joint stiffness, physics step and the sub-step count the integrator uses;
//! - `trajectory`: the twin's states `q`, `q̇` after every physics step of a 3 N·m × 2 s
//!   spin-up followed by 0.5 s of free motion (the state `benches/step.rs` measures in).
//!
//! Floats are written in shortest round-trip form, so the reader gets the exact bits.
//!
//! Usage: `cargo run --release --example export_model -- OUT.json`

use std::f64::consts::TAU;
use std::io::Write;

use anyhow::{Context, Result};
use serde_json::{Value, json};
use sff_twin::model::test_models::{MESHES, default_arm};
use sff_twin::model::{Boundary, Centrifugal, Command, FemModel, MAX_H_OMEGA, Twin, TwinSettings};

/// Hub speed of the FEM comparison, in rad/s (the one `benches/frequencies.rs` uses).
const HUB_SPEED_RAD_S: f64 = 20.0;
/// Flexible frequencies compared per mesh (the count `benches/frequencies.rs` asks for).
const FREQUENCIES: usize = 5;
/// Spin-up torque in N·m and its duration in physics steps, then free steps.
const SPIN_UP_TORQUE: f64 = 3.0;
const SPIN_UP_STEPS: usize = 2000;
const FREE_STEPS: usize = 500;

fn matrix(m: faer::MatRef<'_, f64>) -> Value {
    Value::from(
        (0..m.nrows())
            .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect::<Vec<f64>>())
            .collect::<Vec<_>>(),
    )
}

fn fem_cases() -> Result<Vec<Value>> {
    let arm = default_arm();
    let mut out = Vec::new();
    for n in MESHES {
        let fem = FemModel::new(&arm, n)?;
        let sys = fem.system(
            HUB_SPEED_RAD_S,
            Boundary::FreeMotor,
            Centrifugal::StiffeningSoftening,
        )?;
        let spectrum = fem.spectrum(
            HUB_SPEED_RAD_S,
            Boundary::FreeMotor,
            Centrifugal::StiffeningSoftening,
            FREQUENCIES,
        )?;
        out.push(json!({
            "elements": n,
            "hub_speed_rad_s": HUB_SPEED_RAD_S,
            "mass": matrix(sys.mass.as_ref()),
            "stiffness": matrix(sys.stiffness.as_ref()),
            "frequencies_hz": spectrum.frequencies_hz,
        }));
    }
    Ok(out)
}

fn main() -> Result<()> {
    let path = std::env::args()
        .nth(1)
        .context("usage: export_model OUT.json")?;
    let arm = default_arm();
    let settings = TwinSettings {
        arm,
        ..TwinSettings::default()
    };
    let mut twin = Twin::new(&settings)?;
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
    let mut q = Vec::with_capacity(SPIN_UP_STEPS + FREE_STEPS + 1);
    let mut qdot = Vec::with_capacity(SPIN_UP_STEPS + FREE_STEPS + 1);
    let mut torque = Vec::with_capacity(SPIN_UP_STEPS + FREE_STEPS);
    q.push(twin.coordinates().to_vec());
    qdot.push(twin.velocities().to_vec());
    for k in 0..SPIN_UP_STEPS + FREE_STEPS {
        let tau = if k < SPIN_UP_STEPS {
            SPIN_UP_TORQUE
        } else {
            0.0
        };
        twin.step(Command::Torque(tau))?;
        torque.push(tau);
        q.push(twin.coordinates().to_vec());
        qdot.push(twin.velocities().to_vec());
    }
    let doc = json!({
        "arm": {
            "link_length": arm.link_length,
            "flexural_rigidity": arm.flexural_rigidity,
            "mass_per_length": arm.mass_per_length,
            "hub_radius": arm.hub_radius,
            "hub_inertia": arm.hub_inertia,
            "motor_inertia": arm.motor_inertia,
            "joint_stiffness": arm.joint_stiffness,
            "payload_mass": arm.payload_mass,
            "payload_inertia": arm.payload_inertia,
        },
        "fem": fem_cases()?,
        "reduced": {
            "modes": model.flexible_coordinates(),
            "elements": model.elements(),
            "retained_hz": model.retained_frequencies_hz(),
            "motor_inertia": arm.motor_inertia,
            "joint_stiffness": arm.joint_stiffness,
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
        "trajectory": {
            "torque": torque,
            "q": q,
            "qdot": qdot,
        },
    });
    let mut f = std::io::BufWriter::new(
        std::fs::File::create(&path).with_context(|| format!("creating {path}"))?,
    );
    serde_json::to_writer(&mut f, &doc).with_context(|| format!("writing {path}"))?;
    f.flush().with_context(|| format!("writing {path}"))?;
    Ok(())
}
