//! Configuration: the ROS parameter file, its validation and `-p name:=value` overrides.
//!
//! One parameter table ([`PARAMS`]) is the single source of truth for every configurable
//! value: its name (the ROS parameter name), type, unit, allowed range, whether it may change
//! while the node runs, and how it maps onto [`Config`]. The YAML loader, the `-p` parser, the
//! node's declared ROS parameters and the README's parameter table all go through it, so they
//! cannot drift apart.
//!
//! The file format is the ROS 2 parameter file (`sff_twin: ros__parameters: …`, nested maps
//! flattened with `.`), so `ros2 param load` accepts the same file. `config/default.yaml` is
//! embedded in the binary ([`DEFAULT_YAML`]) and must equal [`Config::default`] (a test checks).

mod error;
mod file;
mod param;
mod table;

pub use error::ConfigError;
pub use param::{Live, ParamKind, ParamSpec, ParamValue, Rule, parse_sensor_list};
pub use table::{PARAMS, markdown_table, spec};

use crate::model::estimator::{EstimatorSettings, MismatchTest};
use crate::model::{ArmParams, Damping, Sensor, SensorSpec, ServoGains, TwinSettings};
use param::format_f64;

/// The embedded default configuration file, `config/default.yaml`.
pub const DEFAULT_YAML: &str = include_str!("../../config/default.yaml");

/// How simulation time relates to the wall clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClockMode {
    /// Physics paced by the wall clock (times `sim.real_time_factor`).
    Realtime,
    /// As fast as allowed by `sim.real_time_factor` (0: as fast as possible), with `/clock`.
    Fast,
}

impl ClockMode {
    /// `"realtime"` or `"fast"`.
    pub fn name(self) -> &'static str {
        match self {
            ClockMode::Realtime => "realtime",
            ClockMode::Fast => "fast",
        }
    }
}

/// What the node's twin does: simulate the arm, or follow a real one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TwinMode {
    /// The twin is the arm: it integrates the model under the commanded torque.
    Simulate,
    /// The twin follows a real arm: the state estimator runs on the arm's measurements
    /// (`measured/joint_states`, `measured/sensors`) and the commanded torque.
    Shadow,
}

impl TwinMode {
    /// `"simulate"` or `"shadow"`.
    pub fn name(self) -> &'static str {
        match self {
            TwinMode::Simulate => "simulate",
            TwinMode::Shadow => "shadow",
        }
    }
}

/// Shadow mode (`twin.mode: shadow`): what the estimator reads and how it judges the arm.
#[derive(Debug, Clone, PartialEq)]
pub struct ShadowSettings {
    /// The sensors the estimator uses (default `[motor_angle, hub_angle]`): the encoders from
    /// `measured/joint_states`, the root moment and the accelerometer from `measured/sensors`.
    pub sensors: Vec<Sensor>,
    /// Filter time over which the innovations' NIS is summed and shown against its χ² bound,
    /// in s (default `0.25`).
    pub nis_window_s: f64,
    /// `λ`: the innovations' variance over the filter's own that the mismatch test detects
    /// (default `8`; see [`MismatchTest`]).
    pub mismatch_variance_ratio: f64,
    /// `h`: the evidence of a mismatch, nats (default `60`).
    pub mismatch_evidence: f64,
    /// How long a mismatch may outlast its evidence on an arm that agrees again, in s
    /// (default `5`).
    pub mismatch_hold_s: f64,
    /// How long without a measurement before they are reported missing, in s (default `0.1`).
    pub measurement_timeout_s: f64,
}

/// The estimator's tuning (`estimator.*`; [`EstimatorSettings`] has the meaning of each).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorParams {
    /// Torque error density, N·m/√Hz.
    pub torque_noise: f64,
    /// Acceleration error density on both rigid angles, rad/s²/√Hz.
    pub rigid_acceleration_noise: f64,
    /// Acceleration error density of every mode, as tip acceleration, m/s²/√Hz.
    pub modal_acceleration_noise: f64,
    /// Initial standard deviation of the angles, rad.
    pub initial_angle_std: f64,
    /// Initial standard deviation of the rates, rad/s.
    pub initial_speed_std: f64,
    /// Initial standard deviation of the first mode's tip deflection, m.
    pub initial_tip_deflection_std: f64,
    /// How far back a late measurement is still used, s.
    pub history_s: f64,
}

impl Default for EstimatorParams {
    fn default() -> Self {
        let d = EstimatorSettings::default();
        Self {
            torque_noise: d.torque_noise,
            rigid_acceleration_noise: d.rigid_acceleration_noise[0],
            modal_acceleration_noise: d.modal_acceleration_noise[0],
            initial_angle_std: d.initial_angle_std,
            initial_speed_std: d.initial_speed_std,
            initial_tip_deflection_std: d.initial_tip_deflection_std,
            history_s: d.history_s,
        }
    }
}

/// Model resolution settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelSettings {
    /// Number of FEM link elements (default `40`, 1 to 400).
    pub elements: usize,
    /// Flexible modes kept by the reduced model and reported by default (default `4`).
    pub modes: usize,
    /// In-plane centrifugal softening in frequency answers (default `false`).
    pub softening: bool,
}

/// Timing of the twin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimSettings {
    /// Physics step rate in Hz (default `1000.0`).
    pub physics_rate_hz: f64,
    /// State publication rate in Hz (default `200.0`, at most the physics rate).
    pub publish_rate_hz: f64,
    /// Clock mode (default `realtime`).
    pub clock_mode: ClockMode,
    /// Simulation seconds per wall second (default `1.0`; 0 in `fast` mode: unthrottled).
    pub real_time_factor: f64,
    /// Publish `/clock` even at 1× real time (default `false`).
    pub publish_clock: bool,
    /// CPU the real-time loop and the middleware's event-loop thread share (default `-1`: not
    /// pinned).
    pub cpu_affinity: i64,
    /// Resident memory in MiB over which the twin reports ERROR and exits (default `512`; 0
    /// disables).
    pub max_rss_mb: f64,
    /// Longest time in s the middleware may deliver none of the twin's own liveliness probes
    /// before `/diagnostics` reports it stalled (default `5.0`; 0 disables).
    pub middleware_stall_s: f64,
    /// Exit when the middleware stalls, so that a supervisor restarts the twin (default
    /// `false`: report only).
    pub middleware_stall_exit: bool,
}

/// Command handling.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandSettings {
    /// Deadman timeout in s: torque back to 0 when no command came for this long (default
    /// `0.5`; 0 disables).
    pub timeout_s: f64,
    /// Torque commands are saturated to ±this, in N·m (default `5.0`).
    pub torque_limit: f64,
    /// Reliable (default) or best-effort command subscriptions.
    pub reliable: bool,
}

/// Names used in published messages.
#[derive(Debug, Clone, PartialEq)]
pub struct Names {
    /// JointState name of the motor (default `motor_joint`).
    pub motor_joint: String,
    /// JointState name of the hub (default `hub_joint`).
    pub hub_joint: String,
    /// Base (inertial) frame id (default `base_link`).
    pub base_frame: String,
    /// Link (hub, tangential) frame id (default `link`).
    pub link_frame: String,
}

/// The topic hardware interface's contract (ros2_control's `JointStateTopicSystem`): a
/// command `JointState` in, a state `JointState` out.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicHardwareSettings {
    /// Subscribe to the commands and publish the states (default `false`).
    pub enabled: bool,
    /// Command topic, relative to the node's namespace (default `robot_joint_commands`).
    pub command_topic: String,
    /// State topic, relative to the node's namespace (default `robot_joint_states`).
    pub state_topic: String,
    /// Name of the state-only joint that carries the tip deflection (default `tip_joint`).
    pub tip_joint: String,
}

/// The `natural_frequencies` topic.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrequencySettings {
    /// Re-publish when the hub speed moved by more than this, in rad/s (default `0.1`).
    pub republish_step: f64,
}

/// How a `--record` file is written: what a crash or a power cut can cost.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordTiming {
    /// A chunk is closed (written, readable after a crash) once its messages span this much
    /// message time or it has been open this long, in s (default `1.0`).
    pub chunk_s: f64,
    /// The file is synced to the disk at least this often, in s (default `1.0`).
    pub sync_s: f64,
}

/// The simulated sensors (`sensors.*`): how each reports (noise, bias, resolution, rate,
/// delay; [`SensorSpec`]) and the seed of their noise. Defaults are those of a real rig; the
/// sources of each number are in `config/default.yaml`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorSettings {
    /// Motor encoder, rad (default: a 4096-line quadrature encoder, 2π/16384 rad, 1 kHz).
    pub motor_angle: SensorSpec,
    /// Hub encoder, rad (default: as the motor encoder).
    pub hub_angle: SensorSpec,
    /// Root strain gauge, N·m (default: 1 µε of bridge noise on the default strip, 1 kHz).
    pub root_moment: SensorSpec,
    /// Tip accelerometer, both axes, m/s² (default: a ±3 g MEMS part, 500 Hz).
    pub tip_acceleration: SensorSpec,
    /// Seed of the noise generator: the same seed repeats the noise (default `0`).
    pub seed: u64,
}

impl SensorSettings {
    /// The specification of `sensor`.
    pub fn spec(&self, sensor: Sensor) -> SensorSpec {
        match sensor {
            Sensor::MotorAngle => self.motor_angle,
            Sensor::HubAngle => self.hub_angle,
            Sensor::RootMoment => self.root_moment,
            Sensor::TipAcceleration => self.tip_acceleration,
        }
    }

    /// Every specification, in [`Sensor::ALL`] order (as
    /// [`SensorSuite::new`](crate::model::SensorSuite::new) takes them).
    pub fn specs(&self) -> [SensorSpec; 4] {
        Sensor::ALL.map(|s| self.spec(s))
    }
}

impl Default for SensorSettings {
    fn default() -> Self {
        // A 4096-line quadrature encoder counts 4 × 4096 edges per turn.
        let count = std::f64::consts::TAU / 16384.0;
        let encoder = SensorSpec {
            noise_std: count / 12f64.sqrt(),
            bias: 0.0,
            resolution: count,
            rate_hz: 1000.0,
            delay_s: 0.0,
        };
        Self {
            motor_angle: encoder,
            hub_angle: encoder,
            root_moment: SensorSpec {
                noise_std: 4.14e-3,
                bias: 0.0,
                resolution: 1.263427734375e-4,
                rate_hz: 1000.0,
                delay_s: 0.0,
            },
            tip_acceleration: SensorSpec {
                noise_std: 2.33e-2,
                bias: 0.0,
                resolution: 1.43652099609375e-2,
                rate_hz: 500.0,
                delay_s: 0.0,
            },
            seed: 0,
        }
    }
}

/// The whole configuration of the twin.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// Physical parameters of the arm.
    pub arm: ArmParams,
    /// Model resolution.
    pub model: ModelSettings,
    /// Optional dissipation.
    pub damping: Damping,
    /// Speed-servo gains.
    pub servo: ServoGains,
    /// Timing.
    pub sim: SimSettings,
    /// Command handling.
    pub command: CommandSettings,
    /// Names in messages.
    pub names: Names,
    /// The topic hardware interface.
    pub topic_hardware: TopicHardwareSettings,
    /// Frequency topic.
    pub frequencies: FrequencySettings,
    /// `--record` files.
    pub record: RecordTiming,
    /// The simulated sensors (in shadow mode: the real arm's, as the estimator assumes them).
    pub sensors: SensorSettings,
    /// Simulate or shadow a real arm.
    pub mode: TwinMode,
    /// Shadow mode.
    pub shadow: ShadowSettings,
    /// The estimator (shadow mode and `sff_twin estimate`).
    pub estimator: EstimatorParams,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            arm: ArmParams::default(),
            model: ModelSettings {
                elements: 40,
                modes: 4,
                softening: false,
            },
            damping: Damping::default(),
            servo: ServoGains::default(),
            sim: SimSettings {
                physics_rate_hz: 1000.0,
                publish_rate_hz: 200.0,
                clock_mode: ClockMode::Realtime,
                real_time_factor: 1.0,
                publish_clock: false,
                cpu_affinity: -1,
                max_rss_mb: 512.0,
                middleware_stall_s: 5.0,
                middleware_stall_exit: false,
            },
            command: CommandSettings {
                timeout_s: 0.5,
                torque_limit: 5.0,
                reliable: true,
            },
            names: Names {
                motor_joint: "motor_joint".into(),
                hub_joint: "hub_joint".into(),
                base_frame: "base_link".into(),
                link_frame: "link".into(),
            },
            topic_hardware: TopicHardwareSettings {
                enabled: false,
                command_topic: "robot_joint_commands".into(),
                state_topic: "robot_joint_states".into(),
                tip_joint: "tip_joint".into(),
            },
            frequencies: FrequencySettings {
                republish_step: 0.1,
            },
            record: RecordTiming {
                chunk_s: 1.0,
                sync_s: 1.0,
            },
            sensors: SensorSettings::default(),
            mode: TwinMode::Simulate,
            shadow: ShadowSettings {
                sensors: vec![Sensor::MotorAngle, Sensor::HubAngle],
                nis_window_s: 0.25,
                mismatch_variance_ratio: 8.0,
                mismatch_evidence: 60.0,
                mismatch_hold_s: 5.0,
                measurement_timeout_s: 0.1,
            },
            estimator: EstimatorParams::default(),
        }
    }
}

impl Config {
    /// Checks the ranges of every value and the relations between them.
    ///
    /// # Errors
    /// [`ConfigError::OutOfRange`] naming the parameter.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for p in PARAMS {
            p.check(p.get(self))?;
        }
        self.arm.validate()?;
        self.damping.validate()?;
        self.servo.validate()?;
        for sensor in Sensor::ALL {
            self.sensors.spec(sensor).validate(sensor)?;
        }
        let realtime =
            self.sim.clock_mode == ClockMode::Realtime && self.sim.real_time_factor == 1.0;
        if self.mode == TwinMode::Shadow && !realtime {
            // The real arm runs in real time; a shadow paced otherwise would never keep up
            // with its measurements, or run ahead of them.
            return Err(ConfigError::OutOfRange {
                name: "twin.mode".into(),
                range:
                    "simulate, or shadow with sim.clock_mode realtime and sim.real_time_factor 1.0"
                        .into(),
                given: format!(
                    "shadow with sim.clock_mode {} and sim.real_time_factor {}",
                    self.sim.clock_mode.name(),
                    format_f64(self.sim.real_time_factor)
                ),
            });
        }
        let th = &self.topic_hardware;
        if th.enabled {
            let taken = [&self.names.motor_joint, &self.names.hub_joint];
            if taken.contains(&&th.tip_joint) {
                // A state message naming one joint twice would give the interface two
                // values for it.
                return Err(ConfigError::OutOfRange {
                    name: "topic_hardware.tip_joint".into(),
                    range: format!(
                        "a joint name other than names.motor_joint ({}) and names.hub_joint ({})",
                        self.names.motor_joint, self.names.hub_joint
                    ),
                    given: th.tip_joint.clone(),
                });
            }
            if th.command_topic == th.state_topic {
                return Err(ConfigError::OutOfRange {
                    name: "topic_hardware.state_topic".into(),
                    range: format!(
                        "a topic other than topic_hardware.command_topic ({})",
                        th.command_topic
                    ),
                    given: th.state_topic.clone(),
                });
            }
        }
        if self.sim.publish_rate_hz > self.sim.physics_rate_hz {
            return Err(ConfigError::OutOfRange {
                name: "sim.publish_rate_hz".into(),
                range: format!(
                    "1.0 to sim.physics_rate_hz ({})",
                    format_f64(self.sim.physics_rate_hz)
                ),
                given: format_f64(self.sim.publish_rate_hz),
            });
        }
        Ok(())
    }

    /// The specifications of the simulated sensors, in [`Sensor::ALL`] order: what the
    /// sensors' model reports ([`SensorSuite`](crate::model::SensorSuite), with the seed
    /// `self.sensors.seed`), and the measurement noise an estimator of the same rig assumes.
    pub fn sensor_specs(&self) -> [SensorSpec; 4] {
        self.sensors.specs()
    }

    /// Shadow mode's mismatch test (`shadow.nis_window_s`, `shadow.mismatch_*`).
    pub fn mismatch_test(&self) -> MismatchTest {
        let s = &self.shadow;
        MismatchTest {
            window_s: s.nis_window_s,
            variance_ratio: s.mismatch_variance_ratio,
            evidence: s.mismatch_evidence,
            hold_s: s.mismatch_hold_s,
        }
    }

    /// The estimator's settings: the `estimator.*` tuning, and the `sensors.*` noise as the
    /// measurement noise.
    pub fn estimator_settings(&self) -> EstimatorSettings {
        let e = &self.estimator;
        EstimatorSettings {
            sensors: self.sensor_specs(),
            torque_noise: e.torque_noise,
            rigid_acceleration_noise: [e.rigid_acceleration_noise; 2],
            modal_acceleration_noise: vec![e.modal_acceleration_noise],
            initial_angle_std: e.initial_angle_std,
            initial_speed_std: e.initial_speed_std,
            initial_tip_deflection_std: e.initial_tip_deflection_std,
            history_s: e.history_s,
        }
    }

    /// The settings of the twin this configuration describes (the node and `simulate`
    /// build the same twin from it).
    pub fn twin_settings(&self) -> TwinSettings {
        TwinSettings {
            arm: self.arm,
            modes: self.model.modes,
            elements: self.model.elements,
            damping: self.damping,
            servo: self.servo,
            physics_rate_hz: self.sim.physics_rate_hz,
        }
    }
}

#[cfg(test)]
mod tests {
    use serde_norway::Value;

    use super::file::flatten;
    use super::*;
    use crate::config::spec as spec_of;

    #[test]
    fn embedded_default_file_is_the_default_and_lists_every_parameter() {
        let parsed = Config::from_yaml(DEFAULT_YAML, "config/default.yaml").unwrap();
        assert_eq!(parsed, Config::default());
        let mut flat = Vec::new();
        let root: Value = serde_norway::from_str(DEFAULT_YAML).unwrap();
        flatten("", &root["sff_twin"]["ros__parameters"], &mut flat).unwrap();
        let names: Vec<&str> = flat.iter().map(|(n, _)| n.as_str()).collect();
        let table: Vec<&str> = PARAMS.iter().map(|p| p.name).collect();
        assert_eq!(
            names, table,
            "config/default.yaml must list every parameter in table order"
        );
    }

    #[test]
    fn to_yaml_round_trips() {
        let mut cfg = Config::default();
        cfg.apply_override("payload.mass:=1.25").unwrap();
        cfg.apply_override("sim.clock_mode:=fast").unwrap();
        let back = Config::from_yaml(&cfg.to_yaml("sff_twin"), "generated").unwrap();
        assert_eq!(back, cfg);
    }

    #[test]
    fn overrides_are_typed_and_checked() {
        let mut cfg = Config::default();
        cfg.apply_override("joint.stiffness:=80").unwrap();
        assert_eq!(cfg.arm.joint_stiffness, 80.0);
        let e = cfg
            .apply_override("link.length:=-1")
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "invalid parameter `link.length`: allowed finite, > 0, got -1.0"
        );
        let e = cfg
            .apply_override("hub.radius:=.nan")
            .unwrap_err()
            .to_string();
        assert!(e.contains("hub.radius") && e.contains("NaN"), "{e}");
        let e = cfg
            .apply_override("model.elements:=0")
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "invalid parameter `model.elements`: allowed 1 to 400, got 0"
        );
        let e = cfg
            .apply_override("model.softening:=maybe")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("model.softening") && e.contains("expected bool"),
            "{e}"
        );
        assert!(matches!(
            cfg.apply_override("no.such:=1"),
            Err(ConfigError::UnknownParameter { .. })
        ));
        assert!(matches!(
            cfg.apply_override("payload.mass=1"),
            Err(ConfigError::MalformedOverride { .. })
        ));
        assert_eq!(
            cfg.arm.link_length, 1.0,
            "a refused override leaves the value alone"
        );
    }

    #[test]
    fn file_overrides_only_what_it_names_and_rejects_unknown_keys() {
        let cfg = Config::from_yaml(
            "sff_twin:\n  ros__parameters:\n    payload:\n      mass: 1.0\n",
            "t",
        )
        .unwrap();
        assert_eq!(cfg.arm.payload_mass, 1.0);
        assert_eq!(cfg.arm.link_length, 1.0);
        let e = Config::from_yaml(
            "sff_twin:\n  ros__parameters:\n    payload:\n      mas: 1.0\n",
            "t",
        )
        .unwrap_err();
        assert_eq!(
            e,
            ConfigError::UnknownParameter {
                name: "payload.mas".into()
            }
        );
        let e = Config::from_yaml(
            "/**:\n  ros__parameters:\n    sim:\n      publish_rate_hz: 2000.0\n",
            "t",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("sim.publish_rate_hz"), "{e}");
    }

    #[test]
    fn live_set_refuses_read_only_and_cross_checks() {
        let mut cfg = Config::default();
        assert!(matches!(
            cfg.set_live("model.modes", ParamValue::Integer(3)),
            Err(ConfigError::ReadOnly { .. })
        ));
        cfg.set_live("payload.mass", ParamValue::Double(2.0))
            .unwrap();
        assert_eq!(cfg.arm.payload_mass, 2.0);
        let before = cfg.clone();
        assert!(
            cfg.set_live("payload.mass", ParamValue::String("heavy".into()))
                .is_err()
        );
        assert!(
            cfg.set_live("payload.mass", ParamValue::Double(f64::INFINITY))
                .is_err()
        );
        assert_eq!(cfg, before);
    }

    #[test]
    fn readme_parameter_table_is_the_generated_one() {
        let readme = include_str!("../../README.md");
        assert!(
            readme.contains(&markdown_table()),
            "README.md's parameter table is out of date; paste config::markdown_table():\n{}",
            markdown_table()
        );
    }

    /// The five fields of a sensor's specification, by their parameter names.
    const SENSOR_FIELDS: [&str; 5] = ["noise_std", "bias", "resolution", "rate_hz", "delay_s"];

    fn field_of(spec: &SensorSpec, field: &str) -> f64 {
        match field {
            "noise_std" => spec.noise_std,
            "bias" => spec.bias,
            "resolution" => spec.resolution,
            "rate_hz" => spec.rate_hz,
            _ => spec.delay_s,
        }
    }

    #[test]
    fn sensor_specs_are_the_sensors_parameters_in_sensor_order() {
        let mut cfg = Config::default();
        for (k, sensor) in Sensor::ALL.into_iter().enumerate() {
            for (f, field) in SENSOR_FIELDS.into_iter().enumerate() {
                // Distinct values, each allowed by every field's range (delays up to 1 s).
                let value = 0.01 * (1 + 5 * k + f) as f64;
                cfg.apply_override(&format!("sensors.{}.{field}:={value}", sensor.name()))
                    .unwrap();
            }
        }
        cfg.apply_override("sensors.seed:=42").unwrap();
        cfg.validate().unwrap();
        for (k, spec) in cfg.sensor_specs().iter().enumerate() {
            for (f, field) in SENSOR_FIELDS.into_iter().enumerate() {
                let value = 0.01 * (1 + 5 * k + f) as f64;
                assert_eq!(field_of(spec, field), value, "{:?} {field}", Sensor::ALL[k]);
            }
        }
        assert_eq!(cfg.sensors.seed, 42);
        let back = Config::from_yaml(&cfg.to_yaml("sff_twin"), "generated").unwrap();
        assert_eq!(back.sensor_specs(), cfg.sensor_specs());
    }

    #[test]
    fn default_encoders_count_the_edges_of_a_4096_line_disk() {
        let specs = Config::default().sensor_specs();
        for spec in &specs[..2] {
            assert_eq!(spec.resolution, std::f64::consts::TAU / 16384.0);
            assert_eq!(spec.noise_std, spec.resolution / 12f64.sqrt());
        }
        assert_eq!(Config::default().sensors.seed, 0);
        assert!(specs.iter().all(|s| s.delay_s == 0.0 && s.bias == 0.0));
    }

    #[test]
    fn bad_sensor_values_name_the_parameter_range_and_value_on_every_path() {
        let cases = [
            ("hub_angle", "noise_std", "-0.5", "finite, >= 0", "-0.5"),
            ("root_moment", "bias", ".inf", "finite", "inf"),
            (
                "tip_acceleration",
                "resolution",
                ".nan",
                "finite, >= 0",
                "NaN",
            ),
            ("motor_angle", "rate_hz", "0", "finite, > 0", "0.0"),
            ("root_moment", "delay_s", "1.5", "0.0 to 1.0", "1.5"),
        ];
        for (sensor, field, given, range, shown) in cases {
            let expected = format!(
                "invalid parameter `sensors.{sensor}.{field}`: allowed {range}, got {shown}"
            );
            let mut cfg = Config::default();
            let by_p = cfg
                .apply_override(&format!("sensors.{sensor}.{field}:={given}"))
                .unwrap_err();
            assert_eq!(by_p.to_string(), expected);
            let yaml = format!(
                "sff_twin:\n  ros__parameters:\n    sensors:\n      {sensor}:\n        {field}: {given}\n"
            );
            let by_file = Config::from_yaml(&yaml, "t").unwrap_err();
            assert_eq!(by_file.to_string(), expected);
            assert_eq!(
                cfg,
                Config::default(),
                "a refused value leaves the configuration alone"
            );
        }
        let e = Config::default()
            .apply_override("sensors.seed:=-1")
            .unwrap_err()
            .to_string();
        assert!(e.contains("sensors.seed") && e.contains("got -1"), "{e}");
    }

    #[test]
    fn the_table_and_the_sensor_model_refuse_the_same_values_in_the_same_words() {
        // Each field at values on both sides of its range: the parameter table's rule and
        // `SensorSpec::validate` (which `SensorSuite::new` applies) must give one verdict.
        let probes = [
            -1.0,
            0.0,
            1e-9,
            1.0,
            1.0 + 1e-9,
            50.0,
            f64::NAN,
            f64::INFINITY,
        ];
        for sensor in Sensor::ALL {
            for field in SENSOR_FIELDS {
                for value in probes {
                    let mut spec = Config::default().sensors.spec(sensor);
                    match field {
                        "noise_std" => spec.noise_std = value,
                        "bias" => spec.bias = value,
                        "resolution" => spec.resolution = value,
                        "rate_hz" => spec.rate_hz = value,
                        _ => spec.delay_s = value,
                    }
                    let name = format!("sensors.{}.{field}", sensor.name());
                    let by_table = spec_of(&name).unwrap().check(ParamValue::Double(value));
                    let by_model = spec.validate(sensor).map_err(ConfigError::from);
                    assert_eq!(by_table.map(|_| ()), by_model, "{name} = {value}");
                }
            }
        }
    }

    #[test]
    fn sensor_noise_is_live_and_its_sampling_is_not() {
        let mut cfg = Config::default();
        for field in ["noise_std", "bias", "resolution"] {
            cfg.set_live(
                &format!("sensors.tip_acceleration.{field}"),
                ParamValue::Double(0.25),
            )
            .unwrap();
        }
        let tip = cfg.sensors.tip_acceleration;
        assert_eq!(
            (tip.noise_std, tip.bias, tip.resolution),
            (0.25, 0.25, 0.25)
        );
        for name in [
            "sensors.hub_angle.rate_hz",
            "sensors.hub_angle.delay_s",
            "sensors.seed",
        ] {
            let value = if name == "sensors.seed" {
                ParamValue::Integer(3)
            } else {
                ParamValue::Double(0.5)
            };
            assert!(
                matches!(cfg.set_live(name, value), Err(ConfigError::ReadOnly { .. })),
                "{name}"
            );
        }
    }

    #[test]
    fn every_default_passes_its_own_rule() {
        let cfg = Config::default();
        for p in PARAMS {
            assert!(p.check(p.get(&cfg)).is_ok(), "{}", p.name);
        }
    }
}
