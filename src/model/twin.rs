//! The stateful twin: the reduced model, its integrator, the speed servo and the outputs, as
//! the ROS node and the `simulate` command drive it.
//!
//! One [`Twin::step`] advances the physics by `h = 1/physics_rate_hz` with the commanded
//! torque held over the step (zero-order hold; a speed command runs the PI servo once per step
//! on the motor speed at the start of the step). After each step [`Twin::outputs`] holds the
//! state at the new time. A step whose result would be non-finite returns
//! [`ModelError::Diverged`] and leaves the twin in its last finite state.
//!
//! Payload change in two halves: [`Twin::prepare`] (slow: FEM eigen-solve and tensors, run it
//! off the real-time thread) builds a [`ReducedModel`]; [`Twin::swap_model`] (cheap) installs
//! it, carrying the physical state over: the angles and angular rates unchanged, the beam shape
//! `w(s)` and velocity `ẇ(s)` projected on the new basis (link-mass-weighted least squares,
//! arc length scaled by the ratio of link lengths), the momenta recomputed from the new mass
//! matrix. The tip position moves only by what the new basis cannot represent.
//!
//! Bookkeeping for the balances (MODEL.md §5): with `τ` held over a step the work in is exactly
//! `τ Δθm`; the dissipated energy is the scheme's own quadrature of the dissipated power; the
//! torque impulse `τh` and friction impulse `bm Δθm` close the momentum balance to round-off.
//! The balances restart at [`Twin::new`], [`Twin::reset`], [`Twin::swap_model`] and
//! [`Twin::set_damping`].

use crate::model::integrator::{Integrator, StepReport};
use crate::model::reduced::{AccelerationWorkspace, DampingForces, EvalWorkspace, ReducedModel};
use crate::model::servo::SpeedServo;
use crate::model::{ArmParams, Damping, ModelError, Readings, ServoGains};

/// Everything a [`Twin`] is built from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwinSettings {
    /// The arm.
    pub arm: ArmParams,
    /// Retained flexible modes `n` (default `4`).
    pub modes: usize,
    /// FEM link elements the modes are computed with (default `10`).
    pub elements: usize,
    /// Dissipation (default none).
    pub damping: Damping,
    /// Speed-servo gains.
    pub servo: ServoGains,
    /// Physics rate `1/h` in Hz (default `1000`).
    pub physics_rate_hz: f64,
}

impl Default for TwinSettings {
    fn default() -> Self {
        Self {
            arm: ArmParams::default(),
            modes: 4,
            elements: 10,
            damping: Damping::default(),
            servo: ServoGains::default(),
            physics_rate_hz: 1000.0,
        }
    }
}

/// The command held over one physics step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Motor torque `τ` in N·m.
    Torque(f64),
    /// Motor-speed set-point in rad/s for the PI servo.
    Speed(f64),
}

/// The twin's outputs after a step (SI units, angles in rad).
#[derive(Debug, Clone, PartialEq)]
pub struct Outputs {
    /// Simulation time `t` in s.
    pub time: f64,
    /// Motor angle `θm`.
    pub motor_angle: f64,
    /// Motor speed `θ̇m` in rad/s.
    pub motor_speed: f64,
    /// Hub angle `θ`.
    pub hub_angle: f64,
    /// Hub speed `θ̇` in rad/s.
    pub hub_speed: f64,
    /// Torque applied over the last step, in N·m.
    pub torque: f64,
    /// Joint spring torque `k(θm − θ)` in N·m.
    pub spring_torque: f64,
    /// Tip deflection `w(L)` in the hub frame, in m.
    pub tip_deflection: f64,
    /// Tip deflection rate `ẇ(L)` in m/s.
    pub tip_deflection_rate: f64,
    /// Tip slope `w'(L)` in rad.
    pub tip_slope: f64,
    /// Tip foreshortening `u(L)` in m.
    pub tip_foreshortening: f64,
    /// Tip position `[x, y]` in the base frame, in m.
    pub tip_position: [f64; 2],
    /// Modal coordinates `z` (`w = ψᵀz`).
    pub modal: Vec<f64>,
    /// Modal rates `ż`.
    pub modal_rates: Vec<f64>,
}

impl Outputs {
    /// Copies `other` into `self`, a value for the same number of modes (no allocation).
    pub fn copy_from(&mut self, other: &Outputs) {
        let Outputs {
            modal, modal_rates, ..
        } = self;
        modal.copy_from_slice(&other.modal);
        modal_rates.copy_from_slice(&other.modal_rates);
        self.time = other.time;
        self.motor_angle = other.motor_angle;
        self.motor_speed = other.motor_speed;
        self.hub_angle = other.hub_angle;
        self.hub_speed = other.hub_speed;
        self.torque = other.torque;
        self.spring_torque = other.spring_torque;
        self.tip_deflection = other.tip_deflection;
        self.tip_deflection_rate = other.tip_deflection_rate;
        self.tip_slope = other.tip_slope;
        self.tip_foreshortening = other.tip_foreshortening;
        self.tip_position = other.tip_position;
    }

    /// All outputs zero, for a model of `modes` flexible coordinates.
    pub fn zeros(modes: usize) -> Self {
        Self {
            time: 0.0,
            motor_angle: 0.0,
            motor_speed: 0.0,
            hub_angle: 0.0,
            hub_speed: 0.0,
            torque: 0.0,
            spring_torque: 0.0,
            tip_deflection: 0.0,
            tip_deflection_rate: 0.0,
            tip_slope: 0.0,
            tip_foreshortening: 0.0,
            tip_position: [0.0; 2],
            modal: vec![0.0; modes],
            modal_rates: vec![0.0; modes],
        }
    }

    /// Fills every output from the state `(q, q̇)` of `model` at `time` (s), with `torque`
    /// (N·m) applied over the last step; no allocation (`modal` and `modal_rates` must have
    /// the model's length).
    pub fn fill(&mut self, model: &ReducedModel, time: f64, torque: f64, q: &[f64], qdot: &[f64]) {
        let tip = model.tip(q, qdot);
        self.time = time;
        self.motor_angle = q[0];
        self.motor_speed = qdot[0];
        self.hub_angle = q[1];
        self.hub_speed = qdot[1];
        self.torque = torque;
        self.spring_torque = model.arm().joint_stiffness * (q[0] - q[1]);
        self.tip_deflection = tip.deflection;
        self.tip_deflection_rate = tip.deflection_rate;
        self.tip_slope = tip.slope;
        self.tip_foreshortening = tip.foreshortening;
        self.tip_position = tip.position;
        self.modal.copy_from_slice(&q[2..]);
        self.modal_rates.copy_from_slice(&qdot[2..]);
    }
}

/// Running energy and momentum balances since the last restart (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Balance {
    /// Energy `E` at the restart, in J.
    pub initial_energy: f64,
    /// Angular momentum `p` at the restart, in N·m·s.
    pub initial_momentum: f64,
    /// Work done by the torque, `Σ τ Δθm`, in J.
    pub work_in: f64,
    /// Energy dissipated, in J.
    pub dissipated: f64,
    /// Torque impulse `Σ τ h`, in N·m·s.
    pub torque_impulse: f64,
    /// Motor-friction impulse `Σ bm Δθm`, in N·m·s.
    pub friction_impulse: f64,
}

/// The digital twin: state, model, integrator and servo.
#[derive(Debug, Clone)]
pub struct Twin {
    model: ReducedModel,
    damping: Damping,
    forces: DampingForces,
    integrator: Integrator,
    servo: SpeedServo,
    step: f64,
    /// `[q, p]`.
    y: Vec<f64>,
    y_prev: Vec<f64>,
    qdot: Vec<f64>,
    work: EvalWorkspace,
    /// `q̈` and its workspace, for the sensors' [`Twin::readings`].
    qddot: Vec<f64>,
    sensing: AccelerationWorkspace,
    base_time: f64,
    steps: u64,
    outputs: Outputs,
    balance: Balance,
    last_report: StepReport,
}

/// Checks a physics rate and returns the step.
fn physics_step(rate: f64) -> Result<f64, ModelError> {
    if rate.is_finite() && (1.0..=1.0e6).contains(&rate) {
        Ok(1.0 / rate)
    } else {
        Err(ModelError::InvalidParameter {
            name: "sim.physics_rate_hz",
            range: "1 ..= 1e6",
            value: rate,
        })
    }
}

impl Twin {
    /// Builds a twin at rest at `t = 0`.
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] naming the invalid setting; the errors of
    /// [`ReducedModel::new`].
    pub fn new(settings: &TwinSettings) -> Result<Self, ModelError> {
        let step = physics_step(settings.physics_rate_hz)?;
        let servo = SpeedServo::new(settings.servo)?;
        settings.damping.validate()?;
        let model = ReducedModel::new(&settings.arm, settings.modes, settings.elements)?;
        Self::with_model(model, settings.damping, servo, step)
    }

    /// Builds a twin at rest on a given model (e.g. the full-FEM reference basis).
    ///
    /// # Errors
    /// As [`Twin::new`].
    pub fn from_model(
        model: ReducedModel,
        damping: Damping,
        servo: ServoGains,
        physics_rate_hz: f64,
    ) -> Result<Self, ModelError> {
        let step = physics_step(physics_rate_hz)?;
        let servo = SpeedServo::new(servo)?;
        Self::with_model(model, damping, servo, step)
    }

    fn with_model(
        model: ReducedModel,
        damping: Damping,
        servo: SpeedServo,
        step: f64,
    ) -> Result<Self, ModelError> {
        let forces = model.damping_forces(&damping)?;
        let integrator = Integrator::new(&model, &forces, step)?;
        let d = model.dofs();
        let n = model.flexible_coordinates();
        let work = model.workspace();
        let sensing = model.acceleration_workspace();
        let mut twin = Self {
            model,
            damping,
            forces,
            integrator,
            servo,
            step,
            y: vec![0.0; 2 * d],
            y_prev: vec![0.0; 2 * d],
            qdot: vec![0.0; d],
            work,
            qddot: vec![0.0; d],
            sensing,
            base_time: 0.0,
            steps: 0,
            outputs: Outputs::zeros(n),
            balance: Balance::default(),
            last_report: StepReport::default(),
        };
        twin.refresh_outputs(0.0);
        twin.restart_balance();
        Ok(twin)
    }

    /// Slow half of a payload (or any arm) change: builds the reduced model for `arm`. Run it
    /// off the real-time thread, then hand the result to [`Twin::swap_model`].
    ///
    /// # Errors
    /// As [`ReducedModel::new`].
    pub fn prepare(
        arm: &ArmParams,
        modes: usize,
        elements: usize,
    ) -> Result<ReducedModel, ModelError> {
        ReducedModel::new(arm, modes, elements)
    }

    /// Cheap half of a model change: installs `model`, carrying the physical state over by
    /// projection (see the module docs). The balances restart.
    ///
    /// # Errors
    /// The errors of [`ReducedModel::damping_forces`] and [`Integrator::new`]; the twin is
    /// unchanged on error.
    pub fn swap_model(&mut self, model: ReducedModel) -> Result<(), ModelError> {
        let forces = model.damping_forces(&self.damping)?;
        let integrator = Integrator::new(&model, &forces, self.step)?;
        let old = &self.model;
        let n_old = old.flexible_coordinates();
        let d = model.dofs();
        let n = model.flexible_coordinates();
        let ratio = old.arm().link_length / model.arm().link_length;
        let (z_old, zd_old) = (&self.y[2..2 + n_old], &self.qdot[2..]);
        let mut q = vec![0.0; d];
        let mut qdot = vec![0.0; d];
        q[0] = self.y[0];
        q[1] = self.y[1];
        qdot[0] = self.qdot[0];
        qdot[1] = self.qdot[1];
        model.project_field(|s| old.field_at(z_old, s * ratio), &mut q[2..]);
        model.project_field(|s| old.field_at(zd_old, s * ratio), &mut qdot[2..]);
        let mut p = vec![0.0; d];
        model.momenta(&q, &qdot, &mut p);
        let mut y = q;
        y.extend_from_slice(&p);
        if !y.iter().all(|v| v.is_finite()) {
            return Err(ModelError::Diverged { t: self.time() });
        }
        self.work = model.workspace();
        self.sensing = model.acceleration_workspace();
        self.qddot = vec![0.0; d];
        self.model = model;
        self.forces = forces;
        self.integrator = integrator;
        self.y_prev = y.clone();
        self.y = y;
        self.qdot = qdot;
        self.outputs.modal = vec![0.0; n];
        self.outputs.modal_rates = vec![0.0; n];
        let torque = self.outputs.torque;
        self.refresh_outputs(torque);
        self.restart_balance();
        Ok(())
    }

    /// Advances one physics step under `command`.
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] for a non-finite command (`command.torque` /
    /// `command.speed`); [`ModelError::Diverged`] with the step's start time if the state
    /// would turn non-finite. On error the state is the last finite one and time does not
    /// advance.
    pub fn step(&mut self, command: Command) -> Result<(), ModelError> {
        let servo_before = self.servo;
        let torque = match command {
            Command::Torque(tau) => {
                if !tau.is_finite() {
                    return Err(ModelError::InvalidParameter {
                        name: "command.torque",
                        range: "finite",
                        value: tau,
                    });
                }
                tau
            }
            Command::Speed(w) => {
                if !w.is_finite() {
                    return Err(ModelError::InvalidParameter {
                        name: "command.speed",
                        range: "finite",
                        value: w,
                    });
                }
                self.servo.torque(w, self.qdot[0], self.step)
            }
        };
        let t = self.time();
        self.y_prev.copy_from_slice(&self.y);
        let report =
            match self
                .integrator
                .advance(&self.model, &self.forces, &mut self.y, torque, t)
            {
                Ok(r) => r,
                Err(e) => {
                    self.servo = servo_before;
                    return Err(e);
                }
            };
        let d = self.model.dofs();
        // The integrator formed q̇ = M(q)⁻¹p at the new state (for its next predictor).
        let ok = match self.integrator.end_velocities() {
            Some(v) => {
                self.qdot.copy_from_slice(v);
                true
            }
            None => false,
        } && self.energy().is_finite();
        if !ok {
            self.y.copy_from_slice(&self.y_prev);
            let (q, p) = self.y.split_at(d);
            // The previous state was finite and factorised before: this cannot fail.
            let _ = self
                .model
                .velocities_with(q, p, &mut self.qdot, &mut self.work);
            self.servo = servo_before;
            self.integrator.invalidate_predictor();
            return Err(ModelError::Diverged { t });
        }
        let dthm = self.y[0] - self.y_prev[0];
        self.balance.work_in += torque * dthm;
        self.balance.dissipated += report.dissipated;
        self.balance.torque_impulse += torque * self.step;
        self.balance.friction_impulse += self.forces.motor * dthm;
        self.last_report = report;
        self.steps += 1;
        self.refresh_outputs(torque);
        Ok(())
    }

    fn refresh_outputs(&mut self, torque: f64) {
        let d = self.model.dofs();
        let time = self.base_time + self.steps as f64 * self.step;
        self.outputs
            .fill(&self.model, time, torque, &self.y[..d], &self.qdot);
    }

    fn restart_balance(&mut self) {
        self.balance = Balance {
            initial_energy: self.energy(),
            initial_momentum: self.angular_momentum(),
            ..Balance::default()
        };
    }

    /// The outputs at the current time.
    pub fn outputs(&self) -> &Outputs {
        &self.outputs
    }

    /// What the rig's sensors read, exactly, in the current state (MODEL.md §7): the angles,
    /// the root moment and the tip's specific force, the last from the accelerations of the
    /// state under the torque of the step that ended in it ([`Outputs::torque`]: at a torque
    /// change, the acceleration just before it). No allocation; feed the result to a
    /// [`SensorSuite`](crate::model::SensorSuite) for what the sensors report.
    ///
    /// # Errors
    /// [`ModelError::NotPositiveDefinite`] if the state is not finite.
    pub fn readings(&mut self) -> Result<Readings, ModelError> {
        let d = self.model.dofs();
        let q = &self.y[..d];
        self.model.accelerations_with(
            q,
            &self.qdot,
            self.outputs.torque,
            &self.forces,
            &mut self.qddot,
            &mut self.sensing,
        )?;
        Ok(self.model.readings(q, &self.qdot, &self.qddot))
    }

    /// Simulation time in s.
    pub fn time(&self) -> f64 {
        self.base_time + self.steps as f64 * self.step
    }

    /// The physics step `h` in s.
    pub fn step_size(&self) -> f64 {
        self.step
    }

    /// Total energy `E = T + V` in J.
    pub fn energy(&self) -> f64 {
        let d = self.model.dofs();
        let (q, p) = self.y.split_at(d);
        let t: f64 = 0.5 * p.iter().zip(&self.qdot).map(|(a, b)| a * b).sum::<f64>();
        t + self.model.potential_energy(q)
    }

    /// Kinetic energy `T` in J.
    pub fn kinetic_energy(&self) -> f64 {
        let d = self.model.dofs();
        0.5 * self.y[d..]
            .iter()
            .zip(&self.qdot)
            .map(|(a, b)| a * b)
            .sum::<f64>()
    }

    /// Total angular momentum about the axis, `p = ∂T/∂θ̇m + ∂T/∂θ̇`, in N·m·s.
    pub fn angular_momentum(&self) -> f64 {
        let d = self.model.dofs();
        self.y[d] + self.y[d + 1]
    }

    /// The running balances since the last restart.
    pub fn balance(&self) -> &Balance {
        &self.balance
    }

    /// `E − E₀ − (work in − dissipated)`, in J: zero up to the scheme's error.
    pub fn energy_residual(&self) -> f64 {
        let b = &self.balance;
        self.energy() - b.initial_energy - (b.work_in - b.dissipated)
    }

    /// `p − p₀ − (torque impulse − friction impulse)`, in N·m·s: zero to round-off.
    pub fn momentum_residual(&self) -> f64 {
        let b = &self.balance;
        self.angular_momentum() - b.initial_momentum - (b.torque_impulse - b.friction_impulse)
    }

    /// What the last step's integrator did (sub-steps, iterations, dissipation).
    pub fn last_step_report(&self) -> StepReport {
        self.last_report
    }

    /// The model in use.
    pub fn model(&self) -> &ReducedModel {
        &self.model
    }

    /// Generalised coordinates `q = [θm, θ, z]`.
    pub fn coordinates(&self) -> &[f64] {
        &self.y[..self.model.dofs()]
    }

    /// Generalised velocities `q̇`.
    pub fn velocities(&self) -> &[f64] {
        &self.qdot
    }

    /// Back to rest (all coordinates, rates and the servo integral zero); time keeps running.
    pub fn reset(&mut self) {
        self.base_time = self.time();
        self.steps = 0;
        self.y.iter_mut().for_each(|v| *v = 0.0);
        self.qdot.iter_mut().for_each(|v| *v = 0.0);
        self.servo.reset();
        self.integrator.invalidate_predictor();
        self.refresh_outputs(0.0);
        self.restart_balance();
    }

    /// Replaces the dissipation; the balances restart.
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] naming the offending value; the twin is unchanged on
    /// error.
    pub fn set_damping(&mut self, damping: Damping) -> Result<(), ModelError> {
        let forces = self.model.damping_forces(&damping)?;
        let mut integrator = self.integrator.clone();
        integrator.rebuild(&self.model, &forces)?;
        self.integrator = integrator;
        self.forces = forces;
        self.damping = damping;
        self.restart_balance();
        Ok(())
    }

    /// The dissipation in use.
    pub fn damping(&self) -> Damping {
        self.damping
    }

    /// Replaces the servo gains (the integral is kept).
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] naming the offending gain.
    pub fn set_servo_gains(&mut self, gains: ServoGains) -> Result<(), ModelError> {
        self.servo.set_gains(gains)
    }
}
