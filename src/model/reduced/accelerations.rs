//! The generalised accelerations `q̈` of a state (what the tip accelerometer senses, MODEL.md
//! §7), with a caller-held workspace so that a real-time caller never allocates.
//!
//! In the Hamiltonian form the equations of motion give `ṗ` (module docs of [`super`]); with
//! `p = M(q) q̇`, `ṗ = M(q) q̈ + Ṁ q̇`, so `M(q) q̈ = ṗ − Ṁ q̇`. The term
//! `Ṁ q̇ = ∂(M(q) v)/∂q · q̇ |_{v = q̇}` is a central difference of the momenta along `q̇`
//! (relative error ~1e-10). `M(q)` is `Jm` on `θm` and the arm's `M(z)` on `[θ, z]`, factored
//! in place.

use super::*;

/// Reusable buffers for [`ReducedModel::accelerations_with`], sized for one model (no
/// allocation per call).
#[derive(Debug, Clone)]
pub struct AccelerationWorkspace {
    eval: EvalWorkspace,
    /// `p = M(q) q̇` and `ṗ` at the state (each `dofs`).
    p: Vec<f64>,
    pdot: Vec<f64>,
    /// `q ± ε q̇` and the momenta `M(q ± ε q̇) q̇` there (each `dofs`).
    shifted: Vec<f64>,
    plus: Vec<f64>,
    minus: Vec<f64>,
}

impl ReducedModel {
    /// A workspace for [`ReducedModel::accelerations_with`] sized for this model.
    pub fn acceleration_workspace(&self) -> AccelerationWorkspace {
        let d = self.dofs();
        AccelerationWorkspace {
            eval: self.workspace(),
            p: vec![0.0; d],
            pdot: vec![0.0; d],
            shifted: vec![0.0; d],
            plus: vec![0.0; d],
            minus: vec![0.0; d],
        }
    }

    /// Generalised accelerations `q̈` in the state `(q, q̇)` under `torque` (N·m, on `θm`) and
    /// the dissipative `forces` (module docs). Allocates its result and a workspace; the
    /// real-time path is [`ReducedModel::accelerations_with`].
    ///
    /// # Errors
    /// [`ModelError::NotPositiveDefinite`] if the state is not finite.
    pub fn accelerations(
        &self,
        q: &[f64],
        qdot: &[f64],
        torque: f64,
        forces: &DampingForces,
    ) -> Result<Vec<f64>, ModelError> {
        let mut w = self.acceleration_workspace();
        let mut qddot = vec![0.0; self.dofs()];
        self.accelerations_with(q, qdot, torque, forces, &mut qddot, &mut w)?;
        Ok(qddot)
    }

    /// [`ReducedModel::accelerations`] into `qddot` (`dofs`), on a workspace from
    /// [`ReducedModel::acceleration_workspace`]: no allocation.
    ///
    /// # Errors
    /// [`ModelError::NotPositiveDefinite`] if the state is not finite; `qddot` is then
    /// unspecified.
    pub fn accelerations_with(
        &self,
        q: &[f64],
        qdot: &[f64],
        torque: f64,
        forces: &DampingForces,
        qddot: &mut [f64],
        w: &mut AccelerationWorkspace,
    ) -> Result<(), ModelError> {
        let speed = qdot.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        // Ṁ q̇ by a central difference along q̇ (zero at rest).
        let eps = if speed > 0.0 { 1e-5 / speed } else { 0.0 };
        if speed > 0.0 {
            for (sign, out) in [(1.0, &mut w.plus), (-1.0, &mut w.minus)] {
                for ((s, a), v) in w.shifted.iter_mut().zip(q).zip(qdot) {
                    *s = a + sign * eps * v;
                }
                self.momenta_with(&w.shifted, qdot, out, &mut w.eval);
            }
        }
        // Last, so that `w.eval` holds the mass matrix of the state itself.
        self.momenta_forces(q, qdot, torque, forces, &mut w.p, &mut w.pdot, &mut w.eval);
        qddot.copy_from_slice(&w.pdot);
        if speed > 0.0 {
            for ((r, a), b) in qddot.iter_mut().zip(&w.plus).zip(&w.minus) {
                *r -= (a - b) / (2.0 * eps);
            }
        }
        qddot[0] /= self.arm.motor_inertia;
        let n1 = self.n + 1;
        cholesky_in_place(&mut w.eval.m, n1).map_err(|pivot| ModelError::NotPositiveDefinite {
            what: "mass matrix of the sensed state",
            pivot,
        })?;
        cholesky_solve(&w.eval.m, n1, &mut qddot[1..]);
        Ok(())
    }
}
