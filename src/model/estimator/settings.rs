//! What the estimator is tuned with: the sensors' noise, the process noise and the initial
//! uncertainty, with their defaults and checks.

use crate::model::{ModelError, Sensor, SensorSpec};

/// One scalar reading the filter can use: the four sensors, the accelerometer as its two axes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Channel {
    /// Motor encoder `θm`, rad.
    MotorAngle,
    /// Hub encoder `θ`, rad.
    HubAngle,
    /// Root strain gauge `M0`, N·m.
    RootMoment,
    /// Tip accelerometer, axis along the deformed link's tangent, m/s².
    TipAccelerationTangential,
    /// Tip accelerometer, axis normal to the deformed link, m/s².
    TipAccelerationNormal,
}

/// Most channels one measurement can carry.
pub const CHANNELS: usize = 5;

impl Channel {
    /// Every channel, in the order of [`Measurement::values`](super::Measurement::values).
    pub const ALL: [Channel; CHANNELS] = [
        Channel::MotorAngle,
        Channel::HubAngle,
        Channel::RootMoment,
        Channel::TipAccelerationTangential,
        Channel::TipAccelerationNormal,
    ];

    /// The sensor that reads this channel.
    pub fn sensor(self) -> Sensor {
        match self {
            Channel::MotorAngle => Sensor::MotorAngle,
            Channel::HubAngle => Sensor::HubAngle,
            Channel::RootMoment => Sensor::RootMoment,
            Channel::TipAccelerationTangential | Channel::TipAccelerationNormal => {
                Sensor::TipAcceleration
            }
        }
    }

    /// The channel's name in reports (`motor_angle`, …, `tip_acceleration_normal`).
    pub fn name(self) -> &'static str {
        match self {
            Channel::MotorAngle => "motor_angle",
            Channel::HubAngle => "hub_angle",
            Channel::RootMoment => "root_moment",
            Channel::TipAccelerationTangential => "tip_acceleration_tangential",
            Channel::TipAccelerationNormal => "tip_acceleration_normal",
        }
    }

    /// The channels a sensor reports.
    pub fn of_sensor(sensor: Sensor) -> &'static [Channel] {
        match sensor {
            Sensor::MotorAngle => &[Channel::MotorAngle],
            Sensor::HubAngle => &[Channel::HubAngle],
            Sensor::RootMoment => &[Channel::RootMoment],
            Sensor::TipAcceleration => &[
                Channel::TipAccelerationTangential,
                Channel::TipAccelerationNormal,
            ],
        }
    }

    /// Position in [`Channel::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }
}

/// The estimator's tuning (SI units; densities of white noise per √Hz).
#[derive(Debug, Clone, PartialEq)]
pub struct EstimatorSettings {
    /// The sensors in [`Sensor::ALL`] order: a reading's variance is
    /// `noise_std² + resolution²/12` (the quantization's), and `bias` is subtracted from it.
    /// `rate_hz` and `delay_s` are not used: each measurement carries its own stamp.
    /// Default [`EstimatorSettings::DEFAULT_SENSORS`].
    pub sensors: [SensorSpec; 4],
    /// Density of a white torque error on the motor, in N·m/√Hz (default `1e-3`): held over a
    /// step of `h` its variance is `σ_τ²/h`.
    pub torque_noise: f64,
    /// Density of a white acceleration error on `θm` and `θ`, in rad/s²/√Hz (default
    /// `[0.01, 0.01]`): unmodelled friction and disturbances of the rigid motion.
    pub rigid_acceleration_noise: [f64; 2],
    /// Density of a white acceleration error on each retained mode's coordinate (unit link
    /// mass, so a distributed random force drives every mode alike), given as the tip
    /// acceleration it gives on the mode that moves the tip most, in m/s²/√Hz (default
    /// `[0.01]`): the modal truncation and model errors. One value for every mode, or one per
    /// mode.
    pub modal_acceleration_noise: Vec<f64>,
    /// Initial standard deviation of both angles, rad (default `0.01`).
    pub initial_angle_std: f64,
    /// Initial standard deviation of both angular rates, rad/s (default `0.1`).
    pub initial_speed_std: f64,
    /// Initial standard deviation of the first mode's tip deflection, m (default `0.05`);
    /// mode `i`'s coordinate gets that of the first times `(ω₁/ωᵢ)²` (how a static load
    /// shares among the modes), its rate the coordinate's times `ωᵢ`.
    pub initial_tip_deflection_std: f64,
    /// How far back a late measurement is still used at its stamp, s (default `0.1`).
    pub history_s: f64,
}

impl EstimatorSettings {
    /// Sensors of a plausible rig: 2e-4 rad encoders; a root strain gauge of 1 µε RMS on an
    /// aluminium strip 2.8 mm thick with the default `EI` (`M = 2 EI ε / t` ≈ 5e-3 N·m); a
    /// MEMS accelerometer of 150 µg/√Hz over 500 Hz (≈ 0.03 m/s²). No bias, no quantization.
    pub const DEFAULT_SENSORS: [SensorSpec; 4] = [
        Self::sensor(2e-4),
        Self::sensor(2e-4),
        Self::sensor(5e-3),
        Self::sensor(0.03),
    ];

    /// A sensor of noise `noise_std` read at 1 kHz, with no bias, quantization or delay.
    const fn sensor(noise_std: f64) -> SensorSpec {
        SensorSpec {
            noise_std,
            ..SensorSpec::exact(1000.0)
        }
    }

    /// The spec of the sensor that reads `channel`.
    pub fn spec(&self, channel: Channel) -> &SensorSpec {
        &self.sensors[channel.sensor() as usize]
    }

    /// The variance of a reading of `channel`: `noise_std² + resolution²/12`.
    pub fn variance(&self, channel: Channel) -> f64 {
        let s = self.spec(channel);
        s.noise_std * s.noise_std + s.resolution * s.resolution / 12.0
    }

    /// The modal acceleration noise density of mode `i` (see the field).
    pub(super) fn modal_noise(&self, i: usize) -> f64 {
        let v = &self.modal_acceleration_noise;
        v[if v.len() == 1 { 0 } else { i }]
    }

    /// Checks every field for a model of `modes` flexible coordinates, naming the first
    /// invalid one (`estimator.<field>` or `sensors.<sensor>.<field>`).
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] for a negative or non-finite noise or standard
    /// deviation, a modal noise list whose length is neither 1 nor `modes`, or a history that
    /// is not in `(0, 10]` s.
    pub fn validate(&self, modes: usize) -> Result<(), ModelError> {
        for (spec, sensor) in self.sensors.iter().zip(Sensor::ALL) {
            spec.validate(sensor)?;
        }
        let non_negative = |name: &'static str, value: f64| {
            if value.is_finite() && value >= 0.0 {
                Ok(())
            } else {
                Err(ModelError::InvalidParameter {
                    name,
                    range: "finite, >= 0",
                    value,
                })
            }
        };
        non_negative("estimator.torque_noise", self.torque_noise)?;
        for v in self.rigid_acceleration_noise {
            non_negative("estimator.rigid_acceleration_noise", v)?;
        }
        let count = self.modal_acceleration_noise.len();
        if count != 1 && count != modes {
            return Err(ModelError::InvalidParameter {
                name: "estimator.modal_acceleration_noise",
                range: "one value, or one per mode (model.modes)",
                value: count as f64,
            });
        }
        for &v in &self.modal_acceleration_noise {
            non_negative("estimator.modal_acceleration_noise", v)?;
        }
        non_negative("estimator.initial_angle_std", self.initial_angle_std)?;
        non_negative("estimator.initial_speed_std", self.initial_speed_std)?;
        non_negative(
            "estimator.initial_tip_deflection_std",
            self.initial_tip_deflection_std,
        )?;
        if !(self.history_s.is_finite() && self.history_s > 0.0 && self.history_s <= 10.0) {
            return Err(ModelError::InvalidParameter {
                name: "estimator.history_s",
                range: "finite, > 0, <= 10",
                value: self.history_s,
            });
        }
        Ok(())
    }
}

impl Default for EstimatorSettings {
    fn default() -> Self {
        Self {
            sensors: Self::DEFAULT_SENSORS,
            torque_noise: 1e-3,
            rigid_acceleration_noise: [0.01, 0.01],
            modal_acceleration_noise: vec![0.01],
            initial_angle_std: 0.01,
            initial_speed_std: 0.1,
            initial_tip_deflection_std: 0.05,
            history_s: 0.1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_are_valid_and_bad_values_are_named() {
        assert_eq!(EstimatorSettings::default().validate(4), Ok(()));
        let mut s = EstimatorSettings {
            torque_noise: f64::NAN,
            ..EstimatorSettings::default()
        };
        let e = s.validate(4).unwrap_err().to_string();
        assert!(
            e.contains("estimator.torque_noise") && e.contains("NaN"),
            "{e}"
        );
        s.torque_noise = 1e-3;
        s.modal_acceleration_noise = vec![0.1, 0.1];
        let e = s.validate(4).unwrap_err().to_string();
        assert!(e.contains("estimator.modal_acceleration_noise"), "{e}");
        s.modal_acceleration_noise = vec![0.1; 4];
        s.sensors[2].noise_std = -1.0;
        let e = s.validate(4).unwrap_err().to_string();
        assert!(e.contains("sensors.root_moment.noise_std"), "{e}");
    }

    #[test]
    fn a_reading_s_variance_adds_the_quantization_s() {
        let mut s = EstimatorSettings::default();
        s.sensors[0].noise_std = 3e-4;
        s.sensors[0].resolution = 6e-4;
        let expected = 9e-8 + 3.6e-7 / 12.0;
        assert!((s.variance(Channel::MotorAngle) / expected - 1.0).abs() < 1e-12);
        assert_eq!(
            s.variance(Channel::TipAccelerationNormal),
            s.variance(Channel::TipAccelerationTangential)
        );
    }
}
