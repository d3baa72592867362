//! The model's prediction of a record: the reduced model and integrator the twin uses, driven
//! by the recorded torque held from each sample to the next, sampled at each series' times.
//!
//! The physics runs on its fixed grid `t₀ + j h` (`h = 1/sim.physics_rate_hz`, `t₀` the
//! record's first sample): the torque of step `j` is that of the last torque sample at or
//! before `t₀ + j h` (0 before the first), and a measurement between two grid points is
//! compared with the linear interpolation of the two (exact on the grid, as for a record
//! sampled at a divisor of the physics rate).

use crate::model::{ArmParams, Integrator, ModelError, ReducedModel, TwinSettings};

use super::record::{Output, Record};

/// The state the simulation starts from: at rest by default, the common angle always
/// estimated (the arm moves in the horizontal plane, so a rotation of the whole arm changes
/// only the angle readings and turns the tip position).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct InitialState {
    /// Hub angle `θ(t₀)`, rad (the motor angle is `θ(t₀)` plus the twist).
    pub angle: f64,
    /// Joint twist `θm(t₀) − θ(t₀)`, rad.
    pub twist: f64,
    /// Motor speed `θ̇m(t₀)`, rad/s.
    pub motor_speed: f64,
    /// Hub speed `θ̇(t₀)`, rad/s (the link starts undeformed, moving rigidly with the hub).
    pub hub_speed: f64,
}

/// The predicted outputs of one run: per measured series (in the record's order) the values
/// at its sample times up to the horizon, and for a tip coordinate the other coordinate at the
/// same times (for the rotation by the initial angle).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Prediction {
    /// `values[i][k]`: series `i` at its sample `k`.
    pub values: Vec<Vec<f64>>,
    /// For `TipX`/`TipY` series, the other tip coordinate at the same times.
    pub other_tip: Vec<Vec<f64>>,
}

/// Runs the model on a record, reusing the reduced model while the arm parameters repeat.
#[derive(Debug)]
pub struct Simulator<'a> {
    record: &'a Record,
    t0: f64,
    cache: Option<(ArmParams, usize, usize, ReducedModel)>,
}

/// The model outputs at one state, in [`Output::ALL`] order, before the initial rotation.
fn outputs(model: &ReducedModel, q: &[f64], qdot: &[f64]) -> [f64; 8] {
    let tip = model.tip(q, qdot);
    [
        q[0],
        q[1],
        qdot[0],
        qdot[1],
        tip.deflection,
        model.arm().joint_stiffness * (q[0] - q[1]),
        tip.position[0],
        tip.position[1],
    ]
}

impl<'a> Simulator<'a> {
    /// A simulator of `record` (already validated).
    pub fn new(record: &'a Record) -> Self {
        Self {
            record,
            t0: record.start_time(),
            cache: None,
        }
    }

    /// The simulation's start time `t₀`, s.
    pub fn start_time(&self) -> f64 {
        self.t0
    }

    /// The reduced model for `settings` (built, or the cached one).
    ///
    /// # Errors
    /// As [`ReducedModel::new`].
    pub fn model(&mut self, settings: &TwinSettings) -> Result<&ReducedModel, ModelError> {
        let key = (settings.arm, settings.modes, settings.elements);
        let hit = self
            .cache
            .as_ref()
            .is_some_and(|(a, m, e, _)| (*a, *m, *e) == key);
        if !hit {
            let model = ReducedModel::new(&settings.arm, settings.modes, settings.elements)?;
            self.cache = Some((key.0, key.1, key.2, model));
        }
        Ok(&self.cache.as_ref().expect("just built").3)
    }

    /// Predicts every series up to `horizon` s after `t₀` (inclusive) into `out`.
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] for invalid settings; [`ModelError::Diverged`] if the
    /// integration fails.
    pub fn run(
        &mut self,
        settings: &TwinSettings,
        init: &InitialState,
        horizon: f64,
        out: &mut Prediction,
    ) -> Result<(), ModelError> {
        settings.damping.validate()?;
        let record = self.record;
        let t0 = self.t0;
        let rate = settings.physics_rate_hz;
        if !(rate.is_finite() && (1.0..=1.0e6).contains(&rate)) {
            return Err(ModelError::InvalidParameter {
                name: "sim.physics_rate_hz",
                range: "1 ..= 1e6",
                value: rate,
            });
        }
        let h = 1.0 / rate;
        let model = self.model(settings)?.clone();
        let forces = model.damping_forces(&settings.damping)?;
        let mut integrator = Integrator::new(&model, &forces, h)?;
        let d = model.dofs();
        let mut y = vec![0.0; 2 * d];
        let mut qdot = vec![0.0; d];
        y[0] = init.twist;
        qdot[0] = init.motor_speed;
        qdot[1] = init.hub_speed;
        let mut p = vec![0.0; d];
        model.momenta(&y[..d], &qdot, &mut p);
        y[d..].copy_from_slice(&p);

        let series = &record.outputs;
        let end = t0 + horizon;
        let counts: Vec<usize> = series
            .iter()
            .map(|(_, s)| s.time.partition_point(|&t| t <= end))
            .collect();
        out.values.resize(series.len(), Vec::new());
        out.other_tip.resize(series.len(), Vec::new());
        for i in 0..series.len() {
            out.values[i].clear();
            out.other_tip[i].clear();
        }
        let (sn, cs) = init.angle.sin_cos();
        let rotate = |v: [f64; 8]| {
            let mut r = v;
            r[0] += init.angle;
            r[1] += init.angle;
            r[6] = cs * v[6] - sn * v[7];
            r[7] = sn * v[6] + cs * v[7];
            r
        };
        let tol = 1e-9 * h;
        let mut prev = rotate(outputs(&model, &y[..d], &qdot));
        let mut cur = prev;
        let mut cursor = vec![0usize; series.len()];
        let mut torque_cursor: Option<usize> = None;
        let torque = &record.torque;
        let mut j: u64 = 0;
        loop {
            let tj = t0 + j as f64 * h;
            // Emit every sample at or before tj, interpolated on [t_{j−1}, t_j].
            let mut done = true;
            for (i, (output, s)) in series.iter().enumerate() {
                while cursor[i] < counts[i] && s.time[cursor[i]] <= tj + tol {
                    let w = if j == 0 {
                        1.0
                    } else {
                        ((s.time[cursor[i]] - (tj - h)) / h).clamp(0.0, 1.0)
                    };
                    let at = |k: usize| prev[k] + w * (cur[k] - prev[k]);
                    let idx = output.index();
                    out.values[i].push(at(idx));
                    match output {
                        Output::TipX => out.other_tip[i].push(at(Output::TipY.index())),
                        Output::TipY => out.other_tip[i].push(at(Output::TipX.index())),
                        _ => {}
                    }
                    cursor[i] += 1;
                }
                done &= cursor[i] == counts[i];
            }
            if done {
                return Ok(());
            }
            while torque_cursor.map_or(0, |c| c + 1) < torque.len()
                && torque.time[torque_cursor.map_or(0, |c| c + 1)] <= tj + tol
            {
                torque_cursor = Some(torque_cursor.map_or(0, |c| c + 1));
            }
            let tau = torque_cursor.map_or(0.0, |c| torque.value[c]);
            integrator.advance(&model, &forces, &mut y, tau, tj)?;
            let (q, pm) = y.split_at(d);
            match integrator.end_velocities() {
                Some(v) => qdot.copy_from_slice(v),
                None => model.velocities(q, pm, &mut qdot)?,
            }
            if !qdot.iter().all(|v| v.is_finite()) {
                return Err(ModelError::Diverged { t: tj });
            }
            prev = cur;
            cur = rotate(outputs(&model, q, &qdot));
            j += 1;
        }
    }
}
