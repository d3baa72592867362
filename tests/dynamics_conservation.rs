//! Energy and angular-momentum conservation of the undamped twin (MODEL.md §5.1, §5.3), and
//! closure of the energy and momentum balances with torque and damping.
//!
//! The exact-kinematics Lagrangian is conservative and `θm`, `θ` are cyclic, so with `τ = 0`
//! and no damping `E = T + V` and `p = p_θm + p_θ` must stay constant; a wrong term in the
//! equations of motion (a gradient of `T` that is not the gradient, a non-symmetric mass
//! matrix) or a non-conservative scheme shows up as drift here.

use sff_twin::model::{Command, Damping, Twin, TwinSettings};

/// Relative energy drift allowed once the torque is off (brief: 1e-6).
const ENERGY_TOLERANCE: f64 = 1e-6;
/// Relative momentum drift allowed once the torque is off (brief: 1e-9).
const MOMENTUM_TOLERANCE: f64 = 1e-9;

struct Drift {
    energy: f64,
    momentum: f64,
    hub_speed: f64,
}

/// `torque` for `width` s, then free motion for `free` s; returns the relative drifts after
/// the torque is off.
fn pulse_then_free(torque: f64, width: f64, free: f64) -> Drift {
    let mut twin = Twin::new(&TwinSettings::default()).unwrap();
    let h = twin.step_size();
    let on = (width / h).round() as usize;
    for _ in 0..on {
        twin.step(Command::Torque(torque)).unwrap();
    }
    let (e0, p0) = (twin.energy(), twin.angular_momentum());
    let (mut de, mut dp) = (0.0f64, 0.0f64);
    for _ in 0..(free / h).round() as usize {
        twin.step(Command::Torque(0.0)).unwrap();
        de = de.max((twin.energy() - e0).abs());
        dp = dp.max((twin.angular_momentum() - p0).abs());
    }
    Drift {
        energy: de / e0,
        momentum: dp / p0.abs(),
        hub_speed: twin.outputs().hub_speed,
    }
}

#[test]
fn energy_and_momentum_are_conserved_after_a_pulse() {
    // Pulses giving mean hub speeds of about 0.7, 2.9 and 10 rad/s (J_total ≈ 0.695 kg·m²).
    for (torque, width) in [(1.0, 0.5), (2.0, 1.0), (3.5, 2.0)] {
        let d = pulse_then_free(torque, width, 60.0);
        eprintln!(
            "pulse {torque} N·m × {width} s: hub speed {:.3} rad/s, energy drift {:.3e}, momentum drift {:.3e}",
            d.hub_speed, d.energy, d.momentum
        );
        assert!(d.energy < ENERGY_TOLERANCE, "energy drift {}", d.energy);
        assert!(
            d.momentum < MOMENTUM_TOLERANCE,
            "momentum drift {}",
            d.momentum
        );
    }
}

#[test]
fn balances_close_with_torque_and_damping() {
    let settings = TwinSettings {
        damping: Damping {
            link_damping_ratio: 0.02,
            joint_damping: 0.05,
            motor_friction: 0.01,
        },
        ..TwinSettings::default()
    };
    let mut twin = Twin::new(&settings).unwrap();
    let h = twin.step_size();
    let mut e_max = 0.0f64;
    let mut p_max = 0.0f64;
    let (mut res_e, mut res_p) = (0.0f64, 0.0f64);
    for k in 0..(20.0 / h) as usize {
        let t = k as f64 * h;
        let tau = if t < 2.0 {
            3.0
        } else if t < 3.0 {
            -1.0
        } else {
            0.0
        };
        twin.step(Command::Torque(tau)).unwrap();
        e_max = e_max.max(twin.energy().abs());
        p_max = p_max.max(twin.angular_momentum().abs());
        res_e = res_e.max(twin.energy_residual().abs());
        res_p = res_p.max(twin.momentum_residual().abs());
    }
    let b = twin.balance();
    eprintln!(
        "work in {:.4} J, dissipated {:.4} J, energy residual {:.3e}, momentum residual {:.3e}",
        b.work_in,
        b.dissipated,
        res_e / e_max,
        res_p / p_max
    );
    assert!(b.dissipated > 0.1 * b.work_in, "damping must act");
    assert!(
        res_e / e_max < ENERGY_TOLERANCE,
        "energy balance {}",
        res_e / e_max
    );
    assert!(res_p / p_max < 1e-12, "momentum balance {}", res_p / p_max);
}
