//! The twin as the real-time loop sees it: [`Plant`] for [`Twin`], and how a [`Twin`] is built
//! from the configuration.

use crate::config::Config;
use crate::model::{Command, Damping, ModelError, ReducedModel, ServoGains, Twin};
use crate::ros::realtime::{Drive, Plant, Sample};

/// Builds the twin the node runs for `cfg`, at rest at `t = 0`.
///
/// # Errors
/// The model's refusal of the configuration.
pub fn build(cfg: &Config) -> Result<Twin, ModelError> {
    Twin::new(&cfg.twin_settings())
}

impl Plant for Twin {
    type Model = ReducedModel;

    fn step(&mut self, drive: Drive) -> Result<(), ModelError> {
        Twin::step(
            self,
            match drive {
                Drive::Torque(t) => Command::Torque(t),
                Drive::Speed(s) => Command::Speed(s),
            },
        )
    }

    fn time(&self) -> f64 {
        Twin::time(self)
    }

    fn sample(&self, out: &mut Sample) {
        let o = self.outputs();
        out.t = o.time;
        out.motor_angle = o.motor_angle;
        out.motor_rate = o.motor_speed;
        out.hub_angle = o.hub_angle;
        out.hub_rate = o.hub_speed;
        out.applied_torque = o.torque;
        out.spring_torque = o.spring_torque;
        out.tip_deflection = o.tip_deflection;
        out.tip_deflection_rate = o.tip_deflection_rate;
        out.tip_slope = o.tip_slope;
        out.tip_x = o.tip_position[0];
        out.tip_y = o.tip_position[1];
        out.modal.clear();
        out.modal.extend_from_slice(&o.modal);
    }

    fn reset(&mut self) {
        Twin::reset(self);
    }

    fn swap_model(&mut self, model: ReducedModel) -> Result<(), ModelError> {
        Twin::swap_model(self, model)
    }

    fn set_damping(&mut self, damping: Damping) -> Result<(), ModelError> {
        Twin::set_damping(self, damping)
    }

    fn set_servo(&mut self, servo: ServoGains) -> Result<(), ModelError> {
        self.set_servo_gains(servo)
    }

    fn prepare(cfg: &Config) -> Result<ReducedModel, ModelError> {
        Twin::prepare(&cfg.arm, cfg.model.modes, cfg.model.elements)
    }
}
