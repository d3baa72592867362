//! Determinism: the same settings and commands give bit-identical outputs (no uninitialised
//! workspace, no dependence on allocation or timing), also across a reset.

use sff_twin::model::{Command, Twin, TwinSettings};

fn run() -> Vec<u64> {
    let mut twin = Twin::new(&TwinSettings::default()).unwrap();
    let mut bits = Vec::new();
    for k in 0..3000 {
        let cmd = if k < 1000 {
            Command::Torque(2.0 * (k as f64 * 0.01).sin())
        } else {
            Command::Speed(4.0)
        };
        twin.step(cmd).unwrap();
        let o = twin.outputs();
        bits.extend(
            [
                o.time,
                o.motor_angle,
                o.hub_speed,
                o.tip_deflection,
                o.torque,
            ]
            .map(f64::to_bits),
        );
        bits.extend(o.modal.iter().map(|z| z.to_bits()));
    }
    bits
}

#[test]
fn identical_inputs_give_identical_bits() {
    assert_eq!(run(), run());
}

#[test]
fn reset_returns_to_rest_and_time_runs_on() {
    let mut twin = Twin::new(&TwinSettings::default()).unwrap();
    for _ in 0..500 {
        twin.step(Command::Torque(1.0)).unwrap();
    }
    twin.reset();
    assert_eq!(twin.energy(), 0.0);
    assert_eq!(twin.outputs().tip_deflection, 0.0);
    assert!((twin.time() - 0.5).abs() < 1e-12);
    twin.step(Command::Torque(0.0)).unwrap();
    assert!((twin.time() - 0.501).abs() < 1e-12);
    assert_eq!(twin.outputs().hub_speed, 0.0);
}
