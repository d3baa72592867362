//! The exported tensors ([`ReducedModel::tensors`]) rebuild the model's own mass matrix and
//! potential energy through the formulas their documentation states.
//!
//! Independent implementations (the numpy baseline of `scripts/bench`) integrate the twin's
//! model from these tensors alone; a tensor exported in the wrong index order, a missing tip
//! term or a documented formula that differs from the one the model uses would make them
//! integrate a different model, and this check fails.

use sff_twin::model::test_models::default_arm;
use sff_twin::model::{ModalTensors, ReducedModel};

/// Round-off tolerance relative to the largest entry (sums of a few hundred products).
const TOL: f64 = 1e-12;

/// `[M_θθ, M_θz, M_zz]` of the arm part from the tensors, as [`ModalTensors`] documents it.
fn arm_mass(t: &ModalTensors<'_>, z: &[f64]) -> Vec<Vec<f64>> {
    let n = z.len();
    let mut m = vec![vec![0.0; n + 1]; n + 1];
    let mut quad = 0.0;
    let mut quart = 0.0;
    for i in 0..n {
        for j in 0..n {
            quad += z[i] * t.mw_minus_g[i * n + j] * z[j];
            for k in 0..n {
                for l in 0..n {
                    quart += t.q4[((i * n + j) * n + k) * n + l] * z[i] * z[j] * z[k] * z[l];
                }
            }
        }
    }
    m[0][0] = t.j0 + quad + 0.25 * quart;
    for k in 0..n {
        let mut s = t.c[k];
        for j in 0..n {
            for l in 0..n {
                s += t.s3[(k * n + j) * n + l] * z[j] * z[l];
            }
        }
        m[0][1 + k] = s;
        m[1 + k][0] = s;
    }
    for i in 0..n {
        for j in 0..n {
            let mut y = t.mj[i * n + j];
            for k in 0..n {
                for l in 0..n {
                    y += t.q4[((i * n + k) * n + j) * n + l] * z[k] * z[l];
                }
            }
            m[1 + i][1 + j] = y;
        }
    }
    m
}

#[test]
fn tensors_rebuild_the_mass_matrix_and_potential() {
    let arm = default_arm();
    let model = ReducedModel::new(&arm, 4, 10).expect("default arm builds");
    let t = model.tensors();
    // A large deformed state (tip deflection of several cm), angles arbitrary.
    let q = [0.3, -0.2, 0.05, -0.02, 0.01, 0.004];
    let z = &q[2..];
    let m = model.mass_matrix(&q);
    let ours = arm_mass(&t, z);
    let scale = m.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    for i in 0..=z.len() {
        for j in 0..=z.len() {
            let d = (ours[i][j] - m[(1 + i, 1 + j)]).abs();
            assert!(
                d <= TOL * scale,
                "M[{i}][{j}]: tensors {} vs model {}",
                ours[i][j],
                m[(1 + i, 1 + j)]
            );
        }
    }
    assert_eq!(
        m[(0, 0)],
        arm.motor_inertia,
        "the motor inertia stands alone"
    );
    let n = z.len();
    let mut v = 0.5 * arm.joint_stiffness * (q[0] - q[1]).powi(2);
    for i in 0..n {
        for j in 0..n {
            v += 0.5 * z[i] * t.kz[i * n + j] * z[j];
        }
    }
    let want = model.potential_energy(&q);
    assert!(
        (v - want).abs() <= TOL * want.abs(),
        "V: tensors {v} vs model {want}"
    );
    // The tip row: w(L) = ψ(L)ᵀz, w'(L) = ψ'(L)ᵀz, as the model's own tip kinematics.
    let tip = model.tip(&q, &[0.0; 6]);
    let w: f64 = t.tip_w.iter().zip(z).map(|(a, b)| a * b).sum();
    let s: f64 = t.tip_slope.iter().zip(z).map(|(a, b)| a * b).sum();
    assert!((w - tip.deflection).abs() <= TOL * tip.deflection.abs());
    assert!((s - tip.slope).abs() <= TOL * tip.slope.abs().max(1e-3));
}
