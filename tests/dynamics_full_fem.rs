//! The reduced model against a full-FEM time integration of the same exact kinematics (the
//! same code with every FEM beam DOF as a coordinate, `ReducedModel::with_full_fem_basis`): a
//! rest-to-rest bang-bang manoeuvre must give tip-deflection histories within 2 % RMS with 4
//! modes, and the error must shrink as modes are added. This checks the modal truncation, not
//! just self-consistency: a basis that is not the free-motor modes, or a tensor that misses the
//! payload, converges to the wrong history.
//!
//! Past 8 modes (the modes reach the kHz range, the basis' mass matrix is ill-conditioned)
//! the hub angle and the tip deflection keep converging to the same truth at 12 and 16 modes,
//! and the undamped energy balance closes. (20 modes on these 10 elements, the whole FEM
//! space, has a mass matrix singular to working precision, cond 5.8e15: it is not run.) That comparison runs at 20 kHz: at 1 kHz the time step's
//! own error on the modes near 60 Hz (their phase error grows as `(hω)⁴`) hides the modal
//! truncation past 8 modes.

use sff_twin::model::{ArmParams, Command, Damping, ReducedModel, ServoGains, Twin};

const ELEMENTS: usize = 10;
const RATE: f64 = 1000.0;
/// Physics rate of the comparison past 8 modes.
const FINE_RATE: f64 = 20_000.0;

fn history(model: ReducedModel) -> Vec<f64> {
    histories(model, RATE).tip
}

/// The manoeuvre's tip-deflection and hub-angle histories, and its largest energy-balance
/// residual relative to the largest work done.
struct Histories {
    tip: Vec<f64>,
    hub: Vec<f64>,
    balance: f64,
}

fn histories(model: ReducedModel, rate: f64) -> Histories {
    let mut twin =
        Twin::from_model(model, Damping::default(), ServoGains::default(), rate).unwrap();
    let (mut tip, mut hub) = (Vec::new(), Vec::new());
    let (mut work, mut residual) = (0.0f64, 0.0f64);
    for k in 0..(2.0 * rate) as usize {
        let t = k as f64 / rate;
        let tau = if t < 0.5 {
            1.0
        } else if t < 1.0 {
            -1.0
        } else {
            0.0
        };
        twin.step(Command::Torque(tau)).unwrap();
        tip.push(twin.outputs().tip_deflection);
        hub.push(twin.outputs().hub_angle);
        work = work.max(twin.balance().work_in.abs());
        residual = residual.max(twin.energy_residual().abs());
    }
    Histories {
        tip,
        hub,
        balance: residual / work,
    }
}

/// RMS of `a − b` relative to the RMS of `b`.
fn relative_rms(a: &[f64], b: &[f64]) -> f64 {
    let diff: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    rms(&diff) / rms(b)
}

fn rms(x: &[f64]) -> f64 {
    (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt()
}

#[test]
fn reduced_tip_history_converges_to_the_full_fem() {
    let arm = ArmParams::default();
    let full = history(ReducedModel::with_full_fem_basis(&arm, ELEMENTS).unwrap());
    let scale = rms(&full);
    let mut last = f64::INFINITY;
    for modes in [1, 2, 4, 8] {
        let red = history(ReducedModel::new(&arm, modes, ELEMENTS).unwrap());
        let diff: Vec<f64> = red.iter().zip(&full).map(|(a, b)| a - b).collect();
        let e = rms(&diff) / scale;
        eprintln!(
            "{modes} modes: RMS tip-deflection error {:.3e} (reference RMS {scale:.4} m)",
            e
        );
        if modes == 4 {
            assert!(e < 0.02, "4 modes: {e}");
        }
        assert!(e < last, "error must shrink with modes: {e} after {last}");
        last = e;
    }
}

#[test]
fn high_mode_histories_converge_to_the_full_fem() {
    let arm = ArmParams::default();
    let full = histories(
        ReducedModel::with_full_fem_basis(&arm, ELEMENTS).unwrap(),
        FINE_RATE,
    );
    assert!(
        full.balance < 1e-8,
        "full FEM energy balance {:.3e}",
        full.balance
    );
    let (mut last_tip, mut last_hub) = (f64::INFINITY, f64::INFINITY);
    for modes in [8, 12, 16] {
        let red = histories(ReducedModel::new(&arm, modes, ELEMENTS).unwrap(), FINE_RATE);
        let tip = relative_rms(&red.tip, &full.tip);
        let hub = relative_rms(&red.hub, &full.hub);
        eprintln!(
            "{modes} modes: RMS error tip {tip:.3e}, hub angle {hub:.3e}, energy balance {:.2e}",
            red.balance
        );
        assert!(
            red.balance < 1e-8,
            "{modes} modes: energy balance {:.3e}",
            red.balance
        );
        assert!(
            tip < last_tip && hub < last_hub,
            "{modes} modes: errors tip {tip:.3e}, hub {hub:.3e} after {last_tip:.3e}, {last_hub:.3e}"
        );
        (last_tip, last_hub) = (tip, hub);
    }
}
