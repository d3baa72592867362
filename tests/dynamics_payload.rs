//! Payload change in two halves (`Twin::prepare` then `Twin::swap_model`): the angles and
//! rates carry over exactly, the beam shape by projection (the tip moves only by what the new
//! basis cannot represent), and the vibration frequencies become the new payload's.

mod dynamics_common;

use sff_twin::model::{ArmParams, Command, Twin, TwinSettings};

#[test]
fn swap_keeps_the_motion_and_moves_the_frequencies() {
    let settings = TwinSettings::default();
    let mut twin = Twin::new(&settings).unwrap();
    for k in 0..1500 {
        twin.step(Command::Torque(if k < 1000 { 2.0 } else { 0.0 }))
            .unwrap();
    }
    let heavy = ArmParams {
        payload_mass: 1.0,
        payload_inertia: 1.0e-3,
        ..settings.arm
    };
    let model = Twin::prepare(&heavy, settings.modes, settings.elements).unwrap();
    let before = twin.outputs().clone();
    let f_old = twin.model().retained_frequencies_hz()[0];
    twin.swap_model(model).unwrap();
    let after = twin.outputs().clone();
    assert_eq!(after.motor_angle, before.motor_angle);
    assert_eq!(after.hub_angle, before.hub_angle);
    assert_eq!(after.motor_speed, before.motor_speed);
    assert_eq!(after.hub_speed, before.hub_speed);
    assert_eq!(after.time, before.time);
    let jump = (after.tip_deflection - before.tip_deflection).abs();
    eprintln!(
        "tip deflection {:.6} m → {:.6} m, slope {:.6} → {:.6}",
        before.tip_deflection, after.tip_deflection, before.tip_slope, after.tip_slope
    );
    assert!(
        jump < 0.02 * before.tip_deflection.abs() + 1e-5,
        "jump {jump}"
    );
    // Runs on with the new model.
    for _ in 0..1000 {
        twin.step(Command::Torque(0.0)).unwrap();
    }
    // The new frequencies, in the time domain from rest.
    twin.reset();
    let f_new = twin.model().retained_frequencies_hz()[0];
    // Doubling the payload lowers f1 by ~2.6 % (its mode is mostly the joint spring's), far
    // beyond the 0.2 % the measurement resolves.
    assert!(
        f_new < 0.98 * f_old,
        "heavier payload must lower f1: {f_new} vs {f_old}"
    );
    let mut tip = Vec::new();
    for k in 0..20_000 {
        twin.step(Command::Torque(if k == 0 { 0.05 } else { 0.0 }))
            .unwrap();
        tip.push(twin.outputs().tip_deflection);
    }
    let measured = dynamics_common::peak_frequency(&tip, 1000.0, 0.9 * f_new, 1.1 * f_new);
    eprintln!("f1: old {f_old:.4} Hz, new FEM {f_new:.4} Hz, measured {measured:.4} Hz");
    assert!((measured / f_new - 1.0).abs() < 2e-3);
}
