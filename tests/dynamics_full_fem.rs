//! The reduced model against a full-FEM time integration of the same exact kinematics (the
//! same code with every FEM beam DOF as a coordinate, `ReducedModel::with_full_fem_basis`): a
//! rest-to-rest bang-bang manoeuvre must give tip-deflection histories within 2 % RMS with 4
//! modes, and the error must shrink as modes are added. This checks the modal truncation, not
//! just self-consistency: a basis that is not the free-motor modes, or a tensor that misses the
//! payload, converges to the wrong history.

use sff_twin::model::{ArmParams, Command, Damping, ReducedModel, ServoGains, Twin};

const ELEMENTS: usize = 10;
const RATE: f64 = 1000.0;

fn history(model: ReducedModel) -> Vec<f64> {
    let mut twin =
        Twin::from_model(model, Damping::default(), ServoGains::default(), RATE).unwrap();
    let mut tip = Vec::new();
    for k in 0..(2.0 * RATE) as usize {
        let t = k as f64 / RATE;
        let tau = if t < 0.5 {
            1.0
        } else if t < 1.0 {
            -1.0
        } else {
            0.0
        };
        twin.step(Command::Torque(tau)).unwrap();
        tip.push(twin.outputs().tip_deflection);
    }
    tip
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
