//! Centrifugal stiffening in the time domain (MODEL.md §4.2, §5.1): the exact-kinematics
//! model, linearised about steady rotation, is the §4.2 FEM **with softening**. So the tip
//! vibration while coasting at Ω (motor free) must ring at the FEM free-motor frequency at Ω
//! with softening (within 1 %, clearly above the speed-0 value), and with a stiff speed servo
//! holding Ω at the FEM locked-motor frequency at Ω with softening (within 2 %: the servo is
//! a finite, ~5000 N·m/rad, lock). A model missing the stiffening or the softening term shifts
//! the first mode by several per cent at 10 rad/s.

mod dynamics_common;

use sff_twin::model::{ArmParams, Command, ServoGains, Twin, TwinSettings};

const FREE_TOLERANCE: f64 = 0.01;
const LOCKED_TOLERANCE: f64 = 0.02;

#[test]
fn coasting_frequency_follows_the_rotating_fem() {
    let settings = TwinSettings::default();
    let arm = ArmParams::default();
    let f0 = dynamics_common::fem_frequencies(&arm, settings.elements, 0.0, false)[0];
    for omega in [4.0, 10.0] {
        let mut twin = Twin::new(&settings).unwrap();
        let rate = settings.physics_rate_hz;
        let j_total = 0.6952; // Jm + J0 of the default arm (MODEL.md §4.2), kg·m².
        let spin = 4.0;
        let tau0 = 2.0 * j_total * omega / spin;
        let mut k = 0usize;
        while (k as f64) < spin * rate {
            let t = k as f64 / rate;
            let s = (std::f64::consts::PI * t / spin).sin();
            twin.step(Command::Torque(tau0 * s * s)).unwrap();
            k += 1;
        }
        twin.step(Command::Torque(0.2)).unwrap();
        let (mut tip, mut speed) = (Vec::new(), 0.0);
        let n = (30.0 * rate) as usize;
        for _ in 0..n {
            twin.step(Command::Torque(0.0)).unwrap();
            tip.push(twin.outputs().tip_deflection);
            speed += twin.outputs().hub_speed / n as f64;
        }
        let expected = dynamics_common::fem_frequencies(&arm, settings.elements, speed, false)[0];
        let measured = dynamics_common::peak_frequency(&tip, rate, 0.8 * f0, 1.5 * f0);
        eprintln!(
            "free motor at {speed:.3} rad/s: FEM {expected:.4} Hz (speed 0: {f0:.4}), measured {measured:.4} Hz"
        );
        assert!((measured / expected - 1.0).abs() < FREE_TOLERANCE);
        assert!(
            measured > f0 * (1.0 + 0.1 * (speed / 10.0).powi(2)),
            "not stiffened"
        );
    }
}

#[test]
fn servo_held_frequency_follows_the_locked_motor_fem() {
    let settings = TwinSettings {
        servo: ServoGains {
            kp: 8.0,
            ki: 5000.0,
            torque_limit: 50.0,
        },
        ..TwinSettings::default()
    };
    let arm = ArmParams::default();
    for omega in [4.0, 10.0] {
        let mut twin = Twin::new(&settings).unwrap();
        let rate = settings.physics_rate_hz;
        let ramp = 3.0;
        for k in 0..(ramp * rate) as usize {
            let t = k as f64 / rate;
            twin.step(Command::Speed(omega * t / ramp)).unwrap();
        }
        let mut tip = Vec::new();
        let n = (30.0 * rate) as usize;
        let mut speed = 0.0;
        for _ in 0..n {
            twin.step(Command::Speed(omega)).unwrap();
            tip.push(twin.outputs().tip_deflection);
            speed += twin.outputs().hub_speed / n as f64;
        }
        let f_locked = dynamics_common::fem_frequencies(&arm, settings.elements, omega, true)[0];
        let measured = dynamics_common::peak_frequency(&tip, rate, 0.7 * f_locked, 1.3 * f_locked);
        eprintln!(
            "servo at {omega} rad/s (mean hub {speed:.4}): FEM locked {f_locked:.4} Hz, measured {measured:.4} Hz"
        );
        assert!((speed - omega).abs() < 0.01 * omega);
        assert!((measured / f_locked - 1.0).abs() < LOCKED_TOLERANCE);
    }
}
