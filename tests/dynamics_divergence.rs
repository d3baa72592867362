//! Failure handling: an absurd command makes the state non-finite; the step must report
//! `Diverged { t }` with the step's time and leave the twin at its last finite state, never
//! NaN; non-finite commands are rejected by name.

use sff_twin::model::{Command, ModelError, Twin, TwinSettings};

#[test]
fn absurd_torque_is_reported_and_the_state_kept() {
    let mut twin = Twin::new(&TwinSettings::default()).unwrap();
    for _ in 0..100 {
        twin.step(Command::Torque(1.0)).unwrap();
    }
    let before = twin.outputs().clone();
    let err = twin.step(Command::Torque(1e300)).unwrap_err();
    match err {
        ModelError::Diverged { t } => assert!((t - 0.1).abs() < 1e-12, "t = {t}"),
        other => panic!("unexpected {other:?}"),
    }
    assert_eq!(twin.outputs(), &before);
    assert!(twin.energy().is_finite());
    // The twin goes on from the kept state.
    twin.step(Command::Torque(0.0)).unwrap();
    assert!(twin.outputs().tip_deflection.is_finite());
}

#[test]
fn non_finite_commands_are_rejected() {
    let mut twin = Twin::new(&TwinSettings::default()).unwrap();
    let e = twin
        .step(Command::Torque(f64::NAN))
        .unwrap_err()
        .to_string();
    assert!(e.contains("command.torque"), "{e}");
    let e = twin
        .step(Command::Speed(f64::INFINITY))
        .unwrap_err()
        .to_string();
    assert!(e.contains("command.speed"), "{e}");
    let bad = TwinSettings {
        physics_rate_hz: 0.0,
        ..TwinSettings::default()
    };
    let e = Twin::new(&bad).unwrap_err().to_string();
    assert!(e.contains("sim.physics_rate_hz"), "{e}");
    let bad = TwinSettings {
        modes: 0,
        ..TwinSettings::default()
    };
    assert!(
        Twin::new(&bad)
            .unwrap_err()
            .to_string()
            .contains("model.modes")
    );
}
