//! Prints the accuracy table of the README: the frequency solvers against published values
//! and against each other. Run with `cargo run --release --example accuracy`.
//!
//! No ROS here: only the physics core.

use sff_twin::model::test_models::{
    CLAMPED_FREE_BETA_L, beta_l, point_payload_arm, uniform_cantilever,
};
use sff_twin::model::{
    ArmParams, Boundary, Centrifugal, FemModel, ModelError, exact_modes, exact_spectrum,
};

fn rel(a: f64, b: f64) -> f64 {
    ((a - b) / b).abs()
}

fn omega_sq(f_hz: f64) -> f64 {
    (2.0 * std::f64::consts::PI * f_hz).powi(2)
}

fn main() -> Result<(), ModelError> {
    println!("| check | reference | computed | relative error |");
    println!("|---|---|---|---|");

    // Clamped-free cantilever: locked hub, R = 0, no payload (Blevins 1979, Table 8-1).
    let cant = uniform_cantilever();
    let exact = exact_modes(&cant, Boundary::LockedHub, 4)?;
    let fem =
        FemModel::new(&cant, 40)?.spectrum(0.0, Boundary::LockedHub, Centrifugal::Stiffening, 4)?;
    for (i, reference) in CLAMPED_FREE_BETA_L.iter().enumerate() {
        let e = exact[i].lambda;
        let f = beta_l(&cant, omega_sq(fem.frequencies_hz[i]));
        println!(
            "| clamped-free βL{} (exact / FEM 40) | {reference:.6} | {e:.9} / {f:.9} | {:.1e} / {:.1e} |",
            i + 1,
            rel(e, *reference),
            rel(f, *reference)
        );
    }

    // Pinned-free: free hub of vanishing inertia, R = 0 (Blevins 1979, Table 8-1).
    let pinned = ArmParams {
        hub_inertia: 0.0,
        motor_inertia: 1e-15,
        ..cant
    };
    let modes = exact_modes(&pinned, Boundary::RigidJoint, 3)?;
    for (i, reference) in [3.926602, 7.068583, 10.210176].iter().enumerate() {
        let e = modes[i].lambda;
        println!(
            "| pinned-free βL{} (exact) | {reference:.6} | {e:.9} | {:.1e} |",
            i + 1,
            rel(e, *reference)
        );
    }

    // Tip mass ratio mp/(ρL) = 1, Jp = 0, locked hub: Math. Probl. Eng. 2017, 1568019, Table 1.
    let tip = ArmParams {
        payload_mass: cant.mass_per_length * cant.link_length,
        ..cant
    };
    let modes = exact_modes(&tip, Boundary::LockedHub, 3)?;
    for (i, reference) in [1.557298, 16.25009, 50.89584].iter().enumerate() {
        let e = modes[i].lambda.powi(2);
        println!(
            "| tip mass ratio 1: (βL{})² (exact) | {reference} | {e:.7} | {:.1e} |",
            i + 1,
            rel(e, *reference)
        );
    }

    // FEM (40 elements) against the exact roots, default arm, every boundary.
    let arm = ArmParams::default();
    let fem = FemModel::new(&arm, 40)?;
    for b in Boundary::ALL {
        let e = exact_spectrum(&arm, b, Centrifugal::Stiffening, 5)?.frequencies_hz;
        let f = fem
            .spectrum(0.0, b, Centrifugal::Stiffening, 5)?
            .frequencies_hz;
        let err: Vec<f64> = e.iter().zip(&f).map(|(e, f)| rel(*f, *e)).collect();
        let low = err[..3].iter().cloned().fold(0.0, f64::max);
        let high = err[3..].iter().cloned().fold(0.0, f64::max);
        println!(
            "| default arm, {b}: FEM 40 vs exact, modes 1–3 / 4–5 (f1 = {:.6} Hz) | < 1e-6 / < 1e-5 | | {low:.1e} / {high:.1e} |",
            e[0]
        );
    }

    // Convergence order of the FEM in the second free-motor mode.
    let exact2 =
        exact_spectrum(&arm, Boundary::FreeMotor, Centrifugal::Stiffening, 2)?.frequencies_hz[1];
    let err = |n: usize| -> Result<f64, ModelError> {
        let f = FemModel::new(&arm, n)?.spectrum(
            0.0,
            Boundary::FreeMotor,
            Centrifugal::Stiffening,
            2,
        )?;
        Ok(rel(f.frequencies_hz[1], exact2))
    };
    let (e8, e16) = (err(8)?, err(16)?);
    println!(
        "| FEM convergence order (free motor, mode 2, 8→16 elements) | 4 | {:.3} | |",
        (e8 / e16).log2()
    );

    // Southwell coefficient of the rotating uniform cantilever (Wright et al. 1982: 1.1933).
    let fem = FemModel::new(&cant, 40)?;
    let w0 = omega_sq(
        fem.spectrum(0.0, Boundary::LockedHub, Centrifugal::Stiffening, 1)?
            .frequencies_hz[0],
    );
    let speed = 0.01 * w0.sqrt();
    let w = omega_sq(
        fem.spectrum(speed, Boundary::LockedHub, Centrifugal::Stiffening, 1)?
            .frequencies_hz[0],
    );
    println!(
        "| Southwell coefficient, mode 1 (Ω = 0.01 ω₀) | 1.1935 ± 0.001 | {:.5} | |",
        (w - w0) / speed.powi(2)
    );

    // Softening: ω²(ε=1) = ω²(ε=0) − Ω² for the locked hub without payload inertia.
    let pp = point_payload_arm();
    let fem = FemModel::new(&pp, 40)?;
    let speed = 5.0;
    let stiff = fem
        .spectrum(speed, Boundary::LockedHub, Centrifugal::Stiffening, 4)?
        .frequencies_hz;
    let soft = fem
        .spectrum(
            speed,
            Boundary::LockedHub,
            Centrifugal::StiffeningSoftening,
            4,
        )?
        .frequencies_hz;
    let worst = stiff
        .iter()
        .zip(&soft)
        .map(|(a, b)| rel(omega_sq(*b), omega_sq(*a) - speed * speed))
        .fold(0.0, f64::max);
    println!(
        "| softening shift ω²_soft = ω²_stiff − Ω² (Ω = 5 rad/s, 4 modes) | exact | | {worst:.1e} |"
    );
    Ok(())
}
