//! The sensors of a real flexible-link rig, modelled on the reduced model's state (MODEL.md §7).
//!
//! [`Readings`] are the exact values a rig's sensors measure in one state: the motor and hub
//! encoders, the root strain gauge (the root bending moment `M0 = EI w''(0)`) and a two-axis
//! tip accelerometer (the specific force at `s = L` in the frame of the deformed link's tip).
//! The same functions serve the simulated sensors, identification residuals and an
//! estimator's measurement equations. [`SensorSuite`] turns exact values into what the
//! sensors report: `quantize(value(t − delay) + bias + N(0, σ²), resolution)`, sampled at each
//! sensor's rate and held between samples, with noise from a seeded generator (ChaCha8, whose
//! stream is fixed by its seed on every platform), so a run repeats.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::model::{ModelError, ReducedModel};

/// The sensors of the rig, in the order of [`SensorSuite::new`]'s specifications.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sensor {
    /// Motor encoder: `θm` in rad.
    MotorAngle,
    /// Hub encoder: `θ` in rad.
    HubAngle,
    /// Root strain gauge: `M0 = EI w''(0)` in N·m.
    RootMoment,
    /// Tip accelerometer, two axes, in m/s².
    TipAcceleration,
}

impl Sensor {
    /// Every sensor, in specification order.
    pub const ALL: [Sensor; 4] = [
        Sensor::MotorAngle,
        Sensor::HubAngle,
        Sensor::RootMoment,
        Sensor::TipAcceleration,
    ];

    /// The sensor's name in parameters and columns (`sensors.<name>.…`).
    pub fn name(self) -> &'static str {
        match self {
            Sensor::MotorAngle => "motor_angle",
            Sensor::HubAngle => "hub_angle",
            Sensor::RootMoment => "root_moment",
            Sensor::TipAcceleration => "tip_acceleration",
        }
    }
}

/// What the rig's sensors read in one state, exact or as reported.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Readings {
    /// Motor angle `θm` in rad.
    pub motor_angle: f64,
    /// Hub angle `θ` in rad.
    pub hub_angle: f64,
    /// Root bending moment `M0 = EI w''(0)` in N·m; positive when the tip deflects towards
    /// `+w` (a static tip force `P` in `+w` gives `M0 = P L`).
    pub root_moment: f64,
    /// Specific force at the tip in m/s², in the frame turned by `θ + w'(L)`: `[0]` along
    /// the deformed link's tangent (outwards), `[1]` normal to it (towards `+w`). The arm moves
    /// in the horizontal plane, so gravity has no part in it.
    pub tip_acceleration: [f64; 2],
}

impl ReducedModel {
    /// The exact [`Readings`] in the state `(q, q̇)` with accelerations `q̈` (from
    /// [`ReducedModel::accelerations`]).
    pub fn readings(&self, q: &[f64], qdot: &[f64], qddot: &[f64]) -> Readings {
        Readings {
            motor_angle: q[0],
            hub_angle: q[1],
            root_moment: self.root_moment(&q[2..]),
            tip_acceleration: self.tip_specific_force(q, qdot, qddot),
        }
    }
}

/// How one sensor reports: `quantize(value(t − delay) + bias + N(0, noise_std²), resolution)`,
/// sampled at `rate_hz` and held between samples. Units are the sensor's (rad, N·m, m/s²).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorSpec {
    /// Standard deviation of the white Gaussian noise, ≥ 0 (0: none).
    pub noise_std: f64,
    /// Constant bias added to every reading.
    pub bias: f64,
    /// Quantization step, ≥ 0 (0: none); readings are rounded to the nearest multiple.
    pub resolution: f64,
    /// Sampling rate in Hz, > 0.
    pub rate_hz: f64,
    /// Transport delay in s, `0 ..= MAX_SENSOR_DELAY_S`: a reading at `t` is the value at
    /// `t − delay_s`.
    pub delay_s: f64,
}

impl SensorSpec {
    /// An exact sensor sampled at `rate_hz`: no noise, bias, quantization or delay.
    pub const fn exact(rate_hz: f64) -> Self {
        Self {
            noise_std: 0.0,
            bias: 0.0,
            resolution: 0.0,
            rate_hz,
            delay_s: 0.0,
        }
    }

    /// Checks every field; an invalid one is named as the parameter `sensors.<sensor>.<field>`.
    ///
    /// # Errors
    /// [`ModelError::InvalidSensor`] for a negative or non-finite noise or resolution, a
    /// non-finite bias, a rate that is not positive and finite, or a delay outside
    /// `0 ..= MAX_SENSOR_DELAY_S`.
    pub fn validate(&self, sensor: Sensor) -> Result<(), ModelError> {
        let checks = [
            (
                "noise_std",
                self.noise_std,
                self.noise_std >= 0.0,
                "finite, >= 0",
            ),
            ("bias", self.bias, true, "finite"),
            (
                "resolution",
                self.resolution,
                self.resolution >= 0.0,
                "finite, >= 0",
            ),
            ("rate_hz", self.rate_hz, self.rate_hz > 0.0, "finite, > 0"),
            (
                "delay_s",
                self.delay_s,
                (0.0..=MAX_SENSOR_DELAY_S).contains(&self.delay_s),
                DELAY_RANGE,
            ),
        ];
        for (field, value, ok, range) in checks {
            if !(value.is_finite() && ok) {
                return Err(ModelError::InvalidSensor {
                    sensor,
                    field,
                    range,
                    value,
                });
            }
        }
        Ok(())
    }
}

/// The longest transport delay a sensor may have, in s. The suite keeps the exact readings
/// of that long a past, so the bound is the bound of its memory (at a 1 kHz observation rate,
/// a thousand readings).
pub const MAX_SENSOR_DELAY_S: f64 = 1.0;

/// [`MAX_SENSOR_DELAY_S`] as a range, in the words of every other range.
const DELAY_RANGE: &str = "0.0 to 1.0";

/// One sensor's sampling state.
#[derive(Debug, Clone)]
struct Channel {
    spec: SensorSpec,
    /// Time of the next sample, in s.
    next_sample: f64,
    /// Samples taken so far (the next sample time is `count / rate` from the first).
    count: u64,
    /// The held reported values (one per axis; one axis except the accelerometer's two).
    held: [f64; 2],
}

/// The rig's sensors over a run: exact readings in, reported readings out.
///
/// Feed [`SensorSuite::observe`] the exact [`Readings`] at each time step, in increasing
/// time; it returns what each sensor holds at that time. A sensor is read at the first step
/// at or after each of its sample times `t₀ + k/rate` (every step if it is faster than the
/// steps), and reads the exact value at `t − delay`, linearly interpolated in the exact values
/// of the last `max delay` seconds it keeps; before the history reaches back that far, the
/// first value seen.
#[derive(Debug, Clone)]
pub struct SensorSuite {
    channels: [Channel; 4],
    rng: ChaCha8Rng,
    /// `(t, exact readings)`, oldest first.
    history: std::collections::VecDeque<(f64, Readings)>,
    max_delay: f64,
    /// Time of the first observation: sample `k` of a sensor is due at `first_time + k/rate`.
    first_time: f64,
}

impl SensorSuite {
    /// Sensors with `specs` in [`Sensor::ALL`] order and noise seeded by `seed`.
    ///
    /// # Errors
    /// The first invalid field, as [`SensorSpec::validate`].
    pub fn new(specs: [SensorSpec; 4], seed: u64) -> Result<Self, ModelError> {
        for (spec, sensor) in specs.iter().zip(Sensor::ALL) {
            spec.validate(sensor)?;
        }
        let channel = |spec: SensorSpec| Channel {
            spec,
            next_sample: 0.0,
            count: 0,
            held: [0.0; 2],
        };
        Ok(Self {
            channels: specs.map(channel),
            rng: ChaCha8Rng::seed_from_u64(seed),
            history: std::collections::VecDeque::new(),
            max_delay: specs.iter().fold(0.0, |m, s| s.delay_s.max(m)),
            first_time: 0.0,
        })
    }

    /// Makes room for the history the delays need when the suite is observed at up to
    /// `observation_rate_hz`, so that [`SensorSuite::observe`] at that rate never allocates
    /// (the real-time loop's case). Without it the history grows on its first observations.
    pub fn reserve(&mut self, observation_rate_hz: f64) {
        // Kept: every reading of the last `max_delay`, one before them, and the new one.
        let span = (self.max_delay * observation_rate_hz).ceil();
        if span.is_finite() && span >= 0.0 {
            let needed = span as usize + 4;
            self.history
                .reserve(needed.saturating_sub(self.history.len()));
        }
    }

    /// Replaces the noise, bias and resolution of every sensor by those of `specs` (in
    /// [`Sensor::ALL`] order). The rates and delays stay as built (they fix the sample times
    /// and the history kept), and the sample times, the history and the noise stream go on.
    ///
    /// # Errors
    /// The first invalid field of `specs`, as [`SensorSpec::validate`]; the suite is then
    /// unchanged.
    pub fn set_measurement_errors(&mut self, specs: &[SensorSpec; 4]) -> Result<(), ModelError> {
        for (spec, sensor) in specs.iter().zip(Sensor::ALL) {
            spec.validate(sensor)?;
        }
        for (c, s) in self.channels.iter_mut().zip(specs) {
            c.spec.noise_std = s.noise_std;
            c.spec.bias = s.bias;
            c.spec.resolution = s.resolution;
        }
        Ok(())
    }

    /// Records the exact readings at time `t` (s, not before the previous call's) and returns
    /// what the sensors report at `t`: every sensor whose sample time has come takes a new
    /// sample, the others hold theirs.
    pub fn observe(&mut self, t: f64, exact: &Readings) -> Readings {
        if self.history.is_empty() {
            self.first_time = t;
            for c in &mut self.channels {
                c.next_sample = t;
            }
        }
        self.history.push_back((t, *exact));
        while self.history.len() > 2 && self.history[1].0 <= t - self.max_delay {
            self.history.pop_front();
        }
        for (k, sensor) in Sensor::ALL.into_iter().enumerate() {
            let spec = self.channels[k].spec;
            // Due within rounding of the step time: a sample falls on the first observation at
            // or after its time (the sensor is read at the twin's steps).
            let slack = 1e-9 / spec.rate_hz;
            if self.channels[k].next_sample > t + slack {
                continue;
            }
            let value = delayed(&self.history, t - spec.delay_s);
            let axes = match sensor {
                Sensor::MotorAngle => &[value.motor_angle][..],
                Sensor::HubAngle => &[value.hub_angle][..],
                Sensor::RootMoment => &[value.root_moment][..],
                Sensor::TipAcceleration => &value.tip_acceleration[..],
            };
            for (axis, v) in axes.iter().enumerate() {
                let noise: f64 = StandardNormal.sample(&mut self.rng);
                self.channels[k].held[axis] =
                    quantize(v + spec.bias + spec.noise_std * noise, spec.resolution);
            }
            // The next sample time after `t` on the sensor's grid (several periods on when the
            // sensor is faster than the steps: it then reports at every step).
            let c = &mut self.channels[k];
            c.count = ((t - self.first_time) * spec.rate_hz + 1e-9).floor() as u64 + 1;
            c.next_sample = self.first_time + c.count as f64 / spec.rate_hz;
        }
        let [m, h, r, a] = &self.channels;
        Readings {
            motor_angle: m.held[0],
            hub_angle: h.held[0],
            root_moment: r.held[0],
            tip_acceleration: a.held,
        }
    }
}

/// `value` rounded to the nearest multiple of `resolution` (unchanged for 0).
fn quantize(value: f64, resolution: f64) -> f64 {
    if resolution > 0.0 {
        (value / resolution).round() * resolution
    } else {
        value
    }
}

/// The exact readings at `t` by linear interpolation in `history` (clamped to its ends).
fn delayed(history: &std::collections::VecDeque<(f64, Readings)>, t: f64) -> Readings {
    let (first, last) = (history[0], history[history.len() - 1]);
    if t <= first.0 {
        return first.1;
    }
    if t >= last.0 {
        return last.1;
    }
    let k = history.partition_point(|h| h.0 <= t);
    let ((t0, a), (t1, b)) = (history[k - 1], history[k]);
    let f = (t - t0) / (t1 - t0);
    let lerp = |x: f64, y: f64| x + f * (y - x);
    Readings {
        motor_angle: lerp(a.motor_angle, b.motor_angle),
        hub_angle: lerp(a.hub_angle, b.hub_angle),
        root_moment: lerp(a.root_moment, b.root_moment),
        tip_acceleration: [
            lerp(a.tip_acceleration[0], b.tip_acceleration[0]),
            lerp(a.tip_acceleration[1], b.tip_acceleration[1]),
        ],
    }
}

#[cfg(test)]
mod tests {
    use nalgebra::{DMatrix, DVector};

    use super::*;
    use crate::model::{ArmParams, Damping, Integrator};

    /// A moving, deflected state of the 4-mode default model.
    fn moving_state(model: &ReducedModel) -> (Vec<f64>, Vec<f64>) {
        let d = model.dofs();
        let (mut q, mut v) = (vec![0.0; d], vec![0.0; d]);
        (q[0], q[1], v[0], v[1]) = (0.4, 0.3, 6.0, 5.0);
        for i in 0..model.flexible_coordinates() {
            q[2 + i] = 0.02 / (1.0 + i as f64).powi(2);
            v[2 + i] = -0.3 / (1.0 + i as f64);
        }
        (q, v)
    }

    #[test]
    fn a_static_tip_force_gives_a_root_moment_of_force_times_length() {
        // Euler–Bernoulli cantilever: M0 = P L. The full FEM basis holds the exact cubic
        // static deflection, so the root curvature is exact to round-off.
        let arm = ArmParams::default();
        let model = ReducedModel::with_full_fem_basis(&arm, 10).unwrap();
        let n = model.flexible_coordinates();
        let t = model.tensors();
        let force = 0.7;
        let kz = DMatrix::from_row_slice(n, n, t.kz);
        let z = kz
            .lu()
            .solve(&(DVector::from_column_slice(t.tip_w) * force))
            .unwrap();
        let m0 = model.root_moment(z.as_slice());
        let expected = force * arm.link_length;
        assert!((m0 / expected - 1.0).abs() < 1e-9, "{m0} vs {expected}");
    }

    #[test]
    fn the_accelerometer_reads_centripetal_and_tangential_terms_of_the_rigid_arm() {
        let arm = ArmParams::default();
        let model = ReducedModel::new(&arm, 4, 8).unwrap();
        let d = model.dofs();
        let r = arm.hub_radius + arm.link_length;
        let (q, mut v, mut a) = (vec![0.0; d], vec![0.0; d], vec![0.0; d]);
        (v[0], v[1]) = (3.0, 3.0);
        let spin = model.readings(&q, &v, &a).tip_acceleration;
        assert!(
            (spin[0] + 9.0 * r).abs() < 1e-12 && spin[1].abs() < 1e-12,
            "{spin:?}"
        );
        (v[0], v[1], a[1]) = (0.0, 0.0, 2.5);
        let push = model.readings(&q, &v, &a).tip_acceleration;
        assert!(
            push[0].abs() < 1e-12 && (push[1] - 2.5 * r).abs() < 1e-12,
            "{push:?}"
        );
    }

    #[test]
    fn accelerations_are_the_integrated_motion_s_rate_of_velocity() {
        // q̈ against a second-order difference of the integrator's velocities after h and 2h,
        // h = 1e-5 s (error ~(ωh)² ≈ 1e-4 of the top mode's share), from a moving, deflected,
        // damped state.
        let arm = ArmParams::default();
        let model = ReducedModel::new(&arm, 4, 8).unwrap();
        let damping = Damping {
            link_damping_ratio: 0.02,
            joint_damping: 0.01,
            motor_friction: 0.002,
        };
        let forces = model.damping_forces(&damping).unwrap();
        let (q, v) = moving_state(&model);
        let (d, torque, h) = (model.dofs(), 0.3, 1e-5);
        let mut y = q.clone();
        let mut p = vec![0.0; d];
        model.momenta(&q, &v, &mut p);
        y.extend_from_slice(&p);
        let velocity_after = |step: f64| -> Vec<f64> {
            let mut integrator = Integrator::new(&model, &forces, step).unwrap();
            let mut y = y.clone();
            integrator
                .advance(&model, &forces, &mut y, torque, 0.0)
                .unwrap();
            integrator.end_velocities().unwrap().to_vec()
        };
        let (v1, v2) = (velocity_after(h), velocity_after(2.0 * h));
        let acc = model.accelerations(&q, &v, torque, &forces).unwrap();
        for i in 0..d {
            // Second-order one-sided difference: (−3v0 + 4v1 − v2)/(2h).
            let fd = (-3.0 * v[i] + 4.0 * v1[i] - v2[i]) / (2.0 * h);
            let scale = acc.iter().fold(1.0_f64, |m, x| m.max(x.abs()));
            assert!(
                (acc[i] - fd).abs() < 1e-4 * scale,
                "q̈[{i}] = {} vs {fd}",
                acc[i]
            );
        }
    }

    #[test]
    fn exact_sensors_report_the_exact_readings() {
        let exact = SensorSpec::exact(1000.0);
        let mut suite = SensorSuite::new([exact; 4], 7).unwrap();
        for k in 0..50 {
            let t = k as f64 * 1e-3;
            let r = Readings {
                motor_angle: t.sin(),
                hub_angle: 2.0 * t,
                root_moment: -t,
                tip_acceleration: [t * t, 1.0 - t],
            };
            assert_eq!(suite.observe(t, &r), r, "t = {t}");
        }
    }

    #[test]
    fn bias_quantization_rate_and_delay_act_as_specified() {
        let spec = SensorSpec {
            noise_std: 0.0,
            bias: 0.1,
            resolution: 0.5,
            rate_hz: 100.0,
            delay_s: 0.02,
        };
        let mut suite = SensorSuite::new([spec; 4], 1).unwrap();
        let ramp = |t: f64| Readings {
            motor_angle: 100.0 * t,
            ..Readings::default()
        };
        let mut seen = Vec::new();
        for k in 0..=100 {
            let t = k as f64 * 1e-3;
            seen.push(suite.observe(t, &ramp(t)).motor_angle);
        }
        for (k, got) in seen.iter().enumerate() {
            // Held from the last 10 ms sample, read 20 ms late (the first value before that).
            let sample_t = (k / 10) as f64 * 0.01;
            let value = (100.0 * (sample_t - 0.02)).max(0.0) + 0.1;
            let expected = (value / 0.5).round() * 0.5;
            assert!(
                (got - expected).abs() < 1e-12,
                "k = {k}: {got} vs {expected}"
            );
        }
    }

    #[test]
    fn noise_has_the_specified_spread_and_repeats_with_its_seed() {
        let spec = SensorSpec {
            noise_std: 0.1,
            ..SensorSpec::exact(1000.0)
        };
        let run = |seed: u64| -> Vec<f64> {
            let mut suite = SensorSuite::new([spec; 4], seed).unwrap();
            (0..20_000)
                .map(|k| {
                    suite
                        .observe(k as f64 * 1e-3, &Readings::default())
                        .root_moment
                })
                .collect()
        };
        let (a, b, c) = (run(3), run(3), run(4));
        assert_eq!(a, b);
        assert_ne!(a, c);
        let mean = a.iter().sum::<f64>() / a.len() as f64;
        let std = (a.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / a.len() as f64).sqrt();
        // 20 000 samples: the sample std is within 2 % of σ with overwhelming probability.
        assert!(
            mean.abs() < 0.004 && (std / 0.1 - 1.0).abs() < 0.02,
            "{mean} {std}"
        );
    }

    #[test]
    fn a_reserved_history_does_not_grow_at_its_rate() {
        let spec = SensorSpec {
            delay_s: 0.25,
            ..SensorSpec::exact(1000.0)
        };
        let mut suite = SensorSuite::new([spec; 4], 0).unwrap();
        suite.reserve(1000.0);
        let capacity = suite.history.capacity();
        assert!(capacity >= 254, "{capacity}");
        for k in 0..5000 {
            suite.observe(k as f64 * 1e-3, &Readings::default());
        }
        assert_eq!(suite.history.capacity(), capacity);
    }

    #[test]
    fn new_measurement_errors_apply_from_the_next_sample_on_the_same_grid() {
        let mut suite = SensorSuite::new([SensorSpec::exact(100.0); 4], 5).unwrap();
        let ramp = |t: f64| Readings {
            hub_angle: t,
            ..Readings::default()
        };
        for k in 0..=4 {
            let t = k as f64 * 1e-3;
            assert_eq!(suite.observe(t, &ramp(t)).hub_angle, 0.0, "held from t = 0");
        }
        let biased = SensorSpec {
            bias: 2.0,
            ..SensorSpec::exact(1.0)
        };
        suite.set_measurement_errors(&[biased; 4]).unwrap();
        // Still held until the 100 Hz grid's next sample at 10 ms, then biased.
        assert_eq!(suite.observe(0.009, &ramp(0.009)).hub_angle, 0.0);
        let got = suite.observe(0.010, &ramp(0.010)).hub_angle;
        assert!((got - 2.01).abs() < 1e-12, "{got}");
        let bad = SensorSpec {
            noise_std: -1.0,
            ..biased
        };
        let err = suite.set_measurement_errors(&[biased, bad, biased, biased]);
        assert!(
            err.unwrap_err()
                .to_string()
                .contains("sensors.hub_angle.noise_std"),
            "named"
        );
        let got = suite.observe(0.020, &ramp(0.020)).hub_angle;
        assert!((got - 2.02).abs() < 1e-12, "unchanged: {got}");
    }

    #[test]
    fn invalid_sensor_parameters_are_named() {
        let bad = SensorSpec {
            rate_hz: 0.0,
            ..SensorSpec::exact(1.0)
        };
        let mut specs = [SensorSpec::exact(100.0); 4];
        specs[2] = bad;
        let err = SensorSuite::new(specs, 0).unwrap_err().to_string();
        assert!(
            err.contains("sensors.root_moment.rate_hz") && err.contains("> 0"),
            "{err}"
        );
    }
}
