//! [`PARAMS`], the table of every configurable value, and the access to [`Config`] through it.

use super::{
    ClockMode, Config, ConfigError, Live, ParamSpec, ParamValue, Rule, TwinMode, parse_sensor_list,
};

/// [`model::MAX_MODES`](crate::model::MAX_MODES) as a parameter-rule bound.
const MAX_MODES: i64 = crate::model::MAX_MODES as i64;

fn double(v: ParamValue) -> f64 {
    match v {
        ParamValue::Double(x) => x,
        other => unreachable!("checked double parameter got {other:?}"),
    }
}

fn integer(v: ParamValue) -> usize {
    match v {
        ParamValue::Integer(i) => usize::try_from(i).unwrap_or(0),
        other => unreachable!("checked integer parameter got {other:?}"),
    }
}

fn boolean(v: ParamValue) -> bool {
    match v {
        ParamValue::Bool(b) => b,
        other => unreachable!("checked bool parameter got {other:?}"),
    }
}

fn string(v: ParamValue) -> String {
    match v {
        ParamValue::String(s) => s,
        other => unreachable!("checked string parameter got {other:?}"),
    }
}

/// Declares one double parameter stored at `$($field).+` of [`Config`].
macro_rules! f64_param {
    ($name:literal, $unit:literal, $rule:expr, $live:ident, $doc:literal, $($field:ident).+) => {
        ParamSpec {
            name: $name,
            unit: $unit,
            rule: $rule,
            live: Live::$live,
            description: $doc,
            get: |c| ParamValue::Double(c.$($field).+),
            set: |c, v| c.$($field).+ = double(v),
        }
    };
}

/// Declares one field of a simulated sensor, `sensors.<sensor>.<field>`, stored at
/// `sensors.<sensor>.<field>` of [`Config`] (the name and the place are the same words).
macro_rules! sensor_param {
    ($sensor:ident . $field:ident, $unit:literal, $rule:expr, $live:ident, $doc:literal) => {
        ParamSpec {
            name: concat!("sensors.", stringify!($sensor), ".", stringify!($field)),
            unit: $unit,
            rule: $rule,
            live: Live::$live,
            description: $doc,
            get: |c| ParamValue::Double(c.sensors.$sensor.$field),
            set: |c, v| c.sensors.$sensor.$field = double(v),
        }
    };
}

/// The allowed transport delay of a sensor ([`MAX_SENSOR_DELAY_S`](crate::model::MAX_SENSOR_DELAY_S)).
const SENSOR_DELAY: Rule = Rule::Within(0.0, crate::model::MAX_SENSOR_DELAY_S);

/// Every configurable value of the twin, in the order of `config/default.yaml`.
pub static PARAMS: &[ParamSpec] = &[
    f64_param!(
        "link.length",
        "m",
        Rule::Positive,
        ReadOnly,
        "link length L",
        arm.link_length
    ),
    f64_param!(
        "link.flexural_rigidity",
        "N·m²",
        Rule::Positive,
        ReadOnly,
        "bending stiffness EI",
        arm.flexural_rigidity
    ),
    f64_param!(
        "link.mass_per_length",
        "kg/m",
        Rule::Positive,
        ReadOnly,
        "mass per unit length ρ",
        arm.mass_per_length
    ),
    f64_param!(
        "link.damping_ratio",
        "-",
        Rule::NonNegative,
        Damping,
        "modal damping ratio ζ of every flexible mode",
        damping.link_damping_ratio
    ),
    f64_param!(
        "hub.radius",
        "m",
        Rule::NonNegative,
        ReadOnly,
        "hub radius R (link root offset from the axis)",
        arm.hub_radius
    ),
    f64_param!(
        "hub.inertia",
        "kg·m²",
        Rule::NonNegative,
        ReadOnly,
        "hub inertia Jh",
        arm.hub_inertia
    ),
    f64_param!(
        "motor.inertia",
        "kg·m²",
        Rule::Positive,
        ReadOnly,
        "motor rotor inertia Jm",
        arm.motor_inertia
    ),
    f64_param!(
        "motor.friction",
        "N·m·s/rad",
        Rule::NonNegative,
        Damping,
        "motor viscous friction bm",
        damping.motor_friction
    ),
    f64_param!(
        "joint.stiffness",
        "N·m/rad",
        Rule::Positive,
        ReadOnly,
        "joint torsional stiffness k",
        arm.joint_stiffness
    ),
    f64_param!(
        "joint.damping",
        "N·m·s/rad",
        Rule::NonNegative,
        Damping,
        "joint damping c, parallel to k",
        damping.joint_damping
    ),
    f64_param!(
        "payload.mass",
        "kg",
        Rule::NonNegative,
        Payload,
        "payload mass mp at the tip (live: pick and place)",
        arm.payload_mass
    ),
    f64_param!(
        "payload.inertia",
        "kg·m²",
        Rule::NonNegative,
        Payload,
        "payload inertia Jp about the tip (live)",
        arm.payload_inertia
    ),
    ParamSpec {
        name: "model.elements",
        unit: "-",
        rule: Rule::IntWithin(1, crate::model::MAX_ELEMENTS as i64),
        live: Live::ReadOnly,
        description: "FEM link elements (frequencies and the reduced model's basis)",
        get: |c| ParamValue::Integer(c.model.elements as i64),
        set: |c, v| c.model.elements = integer(v),
    },
    ParamSpec {
        name: "model.modes",
        unit: "-",
        rule: Rule::IntWithin(1, MAX_MODES),
        live: Live::ReadOnly,
        description: "flexible modes kept by the reduced model and reported by default",
        get: |c| ParamValue::Integer(c.model.modes as i64),
        set: |c, v| c.model.modes = integer(v),
    },
    ParamSpec {
        name: "model.softening",
        unit: "-",
        rule: Rule::AnyBool,
        live: Live::ReadWhereUsed,
        description: "include in-plane centrifugal softening in frequency answers",
        get: |c| ParamValue::Bool(c.model.softening),
        set: |c, v| c.model.softening = boolean(v),
    },
    f64_param!(
        "servo.kp",
        "N·m·s/rad",
        Rule::NonNegative,
        Servo,
        "speed servo proportional gain",
        servo.kp
    ),
    f64_param!(
        "servo.ki",
        "N·m/rad",
        Rule::NonNegative,
        Servo,
        "speed servo integral gain",
        servo.ki
    ),
    f64_param!(
        "servo.torque_limit",
        "N·m",
        Rule::Positive,
        Servo,
        "speed servo torque saturation",
        servo.torque_limit
    ),
    f64_param!(
        "sim.physics_rate_hz",
        "Hz",
        Rule::Within(100.0, 20000.0),
        ReadOnly,
        "physics step rate",
        sim.physics_rate_hz
    ),
    f64_param!(
        "sim.publish_rate_hz",
        "Hz",
        Rule::Within(1.0, 1000.0),
        ReadOnly,
        "state publication rate (at most the physics rate)",
        sim.publish_rate_hz
    ),
    ParamSpec {
        name: "sim.clock_mode",
        unit: "-",
        rule: Rule::OneOf(&["realtime", "fast"]),
        live: Live::ReadOnly,
        description: "realtime: paced by the wall clock; fast: as fast as sim.real_time_factor allows, with /clock",
        get: |c| ParamValue::String(c.sim.clock_mode.name().into()),
        set: |c, v| {
            c.sim.clock_mode = if string(v) == "fast" {
                ClockMode::Fast
            } else {
                ClockMode::Realtime
            }
        },
    },
    f64_param!(
        "sim.real_time_factor",
        "-",
        Rule::Within(0.0, 1000.0),
        Pacing,
        "simulation seconds per wall second (0 in fast mode: unthrottled)",
        sim.real_time_factor
    ),
    ParamSpec {
        name: "sim.publish_clock",
        unit: "-",
        rule: Rule::AnyBool,
        live: Live::ReadOnly,
        description: "publish /clock even when running at 1x real time",
        get: |c| ParamValue::Bool(c.sim.publish_clock),
        set: |c, v| c.sim.publish_clock = boolean(v),
    },
    ParamSpec {
        name: "sim.cpu_affinity",
        unit: "-",
        rule: Rule::IntWithin(-1, 1023),
        live: Live::ReadOnly,
        description: "CPU shared by the real-time loop and the middleware's event-loop thread (-1: not pinned)",
        get: |c| ParamValue::Integer(c.sim.cpu_affinity),
        set: |c, v| {
            c.sim.cpu_affinity = match v {
                ParamValue::Integer(i) => i,
                other => unreachable!("checked integer parameter got {other:?}"),
            }
        },
    },
    f64_param!(
        "sim.max_rss_mb",
        "MiB",
        Rule::Within(0.0, 1048576.0),
        ReadOnly,
        "resident memory over which the twin reports ERROR and exits with status 3 (0 disables)",
        sim.max_rss_mb
    ),
    f64_param!(
        "sim.middleware_stall_s",
        "s",
        Rule::Within(0.0, 3600.0),
        ReadOnly,
        "longest middleware silence to the twin's own liveliness probe before ERROR (0 disables)",
        sim.middleware_stall_s
    ),
    ParamSpec {
        name: "sim.middleware_stall_exit",
        unit: "-",
        rule: Rule::AnyBool,
        live: Live::ReadOnly,
        description: "exit with status 3 when the middleware stalls (false: report only)",
        get: |c| ParamValue::Bool(c.sim.middleware_stall_exit),
        set: |c, v| c.sim.middleware_stall_exit = boolean(v),
    },
    f64_param!(
        "command.timeout_s",
        "s",
        Rule::NonNegative,
        Limits,
        "deadman: torque back to 0 after this long without a command (0 disables)",
        command.timeout_s
    ),
    f64_param!(
        "command.torque_limit",
        "N·m",
        Rule::Positive,
        Limits,
        "torque commands are saturated to ±this",
        command.torque_limit
    ),
    ParamSpec {
        name: "command.reliability",
        unit: "-",
        rule: Rule::OneOf(&["reliable", "best_effort"]),
        live: Live::ReadOnly,
        description: "QoS reliability of the command subscriptions",
        get: |c| {
            ParamValue::String(
                if c.command.reliable {
                    "reliable"
                } else {
                    "best_effort"
                }
                .into(),
            )
        },
        set: |c, v| c.command.reliable = string(v) == "reliable",
    },
    ParamSpec {
        name: "names.motor_joint",
        unit: "-",
        rule: Rule::Name,
        live: Live::ReadOnly,
        description: "JointState name of the motor",
        get: |c| ParamValue::String(c.names.motor_joint.clone()),
        set: |c, v| c.names.motor_joint = string(v),
    },
    ParamSpec {
        name: "names.hub_joint",
        unit: "-",
        rule: Rule::Name,
        live: Live::ReadOnly,
        description: "JointState name of the hub",
        get: |c| ParamValue::String(c.names.hub_joint.clone()),
        set: |c, v| c.names.hub_joint = string(v),
    },
    ParamSpec {
        name: "names.base_frame",
        unit: "-",
        rule: Rule::Name,
        live: Live::ReadOnly,
        description: "frame id of the base (inertial) frame",
        get: |c| ParamValue::String(c.names.base_frame.clone()),
        set: |c, v| c.names.base_frame = string(v),
    },
    ParamSpec {
        name: "names.link_frame",
        unit: "-",
        rule: Rule::Name,
        live: Live::ReadOnly,
        description: "frame id of the link (hub, tangential) frame",
        get: |c| ParamValue::String(c.names.link_frame.clone()),
        set: |c, v| c.names.link_frame = string(v),
    },
    ParamSpec {
        name: "topic_hardware.enabled",
        unit: "-",
        rule: Rule::AnyBool,
        live: Live::ReadOnly,
        description: "take commands on topic_hardware.command_topic and publish topic_hardware.state_topic (ros2_control's topic hardware interface)",
        get: |c| ParamValue::Bool(c.topic_hardware.enabled),
        set: |c, v| c.topic_hardware.enabled = boolean(v),
    },
    ParamSpec {
        name: "topic_hardware.command_topic",
        unit: "-",
        rule: Rule::Name,
        live: Live::ReadOnly,
        description: "sensor_msgs/JointState commands: effort or velocity of names.motor_joint",
        get: |c| ParamValue::String(c.topic_hardware.command_topic.clone()),
        set: |c, v| c.topic_hardware.command_topic = string(v),
    },
    ParamSpec {
        name: "topic_hardware.state_topic",
        unit: "-",
        rule: Rule::Name,
        live: Live::ReadOnly,
        description: "sensor_msgs/JointState states: position, velocity and effort of every joint named",
        get: |c| ParamValue::String(c.topic_hardware.state_topic.clone()),
        set: |c, v| c.topic_hardware.state_topic = string(v),
    },
    ParamSpec {
        name: "topic_hardware.tip_joint",
        unit: "-",
        rule: Rule::Name,
        live: Live::ReadOnly,
        description: "state-only joint of the state topic that carries the tip deflection [m] and its rate",
        get: |c| ParamValue::String(c.topic_hardware.tip_joint.clone()),
        set: |c, v| c.topic_hardware.tip_joint = string(v),
    },
    f64_param!(
        "frequencies.republish_step",
        "rad/s",
        Rule::Positive,
        ReadWhereUsed,
        "re-publish natural_frequencies when the hub speed moved by more than this",
        frequencies.republish_step
    ),
    f64_param!(
        "record.chunk_s",
        "s",
        Rule::Within(0.01, 60.0),
        ReadOnly,
        "--record: a chunk is written once it spans this much time; a crash loses at most the chunk in progress",
        record.chunk_s
    ),
    f64_param!(
        "record.sync_s",
        "s",
        Rule::Within(0.01, 600.0),
        ReadOnly,
        "--record: the file is synced to disk at least this often; a power cut loses at most this much more",
        record.sync_s
    ),
    sensor_param!(
        motor_angle.noise_std,
        "rad",
        Rule::NonNegative,
        Sensors,
        "motor encoder: standard deviation of the white noise on each reading"
    ),
    sensor_param!(
        motor_angle.bias,
        "rad",
        Rule::Finite,
        Sensors,
        "motor encoder: constant offset added to every reading"
    ),
    sensor_param!(
        motor_angle.resolution,
        "rad",
        Rule::NonNegative,
        Sensors,
        "motor encoder: quantization step, readings are multiples of it (0: none)"
    ),
    sensor_param!(
        motor_angle.rate_hz,
        "Hz",
        Rule::Positive,
        ReadOnly,
        "motor encoder: sampling rate, each reading held until the next"
    ),
    sensor_param!(
        motor_angle.delay_s,
        "s",
        SENSOR_DELAY,
        ReadOnly,
        "motor encoder: transport delay, a reading at t is the value at t - delay"
    ),
    sensor_param!(
        hub_angle.noise_std,
        "rad",
        Rule::NonNegative,
        Sensors,
        "hub encoder: standard deviation of the white noise on each reading"
    ),
    sensor_param!(
        hub_angle.bias,
        "rad",
        Rule::Finite,
        Sensors,
        "hub encoder: constant offset added to every reading"
    ),
    sensor_param!(
        hub_angle.resolution,
        "rad",
        Rule::NonNegative,
        Sensors,
        "hub encoder: quantization step, readings are multiples of it (0: none)"
    ),
    sensor_param!(
        hub_angle.rate_hz,
        "Hz",
        Rule::Positive,
        ReadOnly,
        "hub encoder: sampling rate, each reading held until the next"
    ),
    sensor_param!(
        hub_angle.delay_s,
        "s",
        SENSOR_DELAY,
        ReadOnly,
        "hub encoder: transport delay, a reading at t is the value at t - delay"
    ),
    sensor_param!(
        root_moment.noise_std,
        "N·m",
        Rule::NonNegative,
        Sensors,
        "root strain gauge (bending moment EI w''(0)): standard deviation of the white noise on each reading"
    ),
    sensor_param!(
        root_moment.bias,
        "N·m",
        Rule::Finite,
        Sensors,
        "root strain gauge (bending moment EI w''(0)): constant offset added to every reading"
    ),
    sensor_param!(
        root_moment.resolution,
        "N·m",
        Rule::NonNegative,
        Sensors,
        "root strain gauge (bending moment EI w''(0)): quantization step, readings are multiples of it (0: none)"
    ),
    sensor_param!(
        root_moment.rate_hz,
        "Hz",
        Rule::Positive,
        ReadOnly,
        "root strain gauge (bending moment EI w''(0)): sampling rate, each reading held until the next"
    ),
    sensor_param!(
        root_moment.delay_s,
        "s",
        SENSOR_DELAY,
        ReadOnly,
        "root strain gauge (bending moment EI w''(0)): transport delay, a reading at t is the value at t - delay"
    ),
    sensor_param!(
        tip_acceleration.noise_std,
        "m/s²",
        Rule::NonNegative,
        Sensors,
        "tip accelerometer (both axes): standard deviation of the white noise on each reading"
    ),
    sensor_param!(
        tip_acceleration.bias,
        "m/s²",
        Rule::Finite,
        Sensors,
        "tip accelerometer (both axes): constant offset added to every reading"
    ),
    sensor_param!(
        tip_acceleration.resolution,
        "m/s²",
        Rule::NonNegative,
        Sensors,
        "tip accelerometer (both axes): quantization step, readings are multiples of it (0: none)"
    ),
    sensor_param!(
        tip_acceleration.rate_hz,
        "Hz",
        Rule::Positive,
        ReadOnly,
        "tip accelerometer (both axes): sampling rate, each reading held until the next"
    ),
    sensor_param!(
        tip_acceleration.delay_s,
        "s",
        SENSOR_DELAY,
        ReadOnly,
        "tip accelerometer (both axes): transport delay, a reading at t is the value at t - delay"
    ),
    ParamSpec {
        name: "sensors.seed",
        unit: "-",
        rule: Rule::IntWithin(0, i64::MAX),
        live: Live::ReadOnly,
        description: "seed of the sensors' noise: the same seed repeats the noise bit for bit",
        get: |c| ParamValue::Integer(i64::try_from(c.sensors.seed).unwrap_or(-1)),
        set: |c, v| {
            c.sensors.seed = match v {
                ParamValue::Integer(i) => u64::try_from(i).unwrap_or(0),
                other => unreachable!("checked integer parameter got {other:?}"),
            }
        },
    },
    ParamSpec {
        name: "twin.mode",
        unit: "-",
        rule: Rule::OneOf(&["simulate", "shadow"]),
        live: Live::ReadOnly,
        description: "simulate: the twin is the arm; shadow: it follows a real arm, estimating its state from measured/joint_states and measured/sensors",
        get: |c| ParamValue::String(c.mode.name().into()),
        set: |c, v| {
            c.mode = if string(v) == "shadow" {
                TwinMode::Shadow
            } else {
                TwinMode::Simulate
            }
        },
    },
    ParamSpec {
        name: "shadow.sensors",
        unit: "-",
        rule: Rule::SensorList,
        live: Live::ReadOnly,
        description: "shadow mode: the sensors the estimator uses (encoders from measured/joint_states, root_moment and tip_acceleration from measured/sensors)",
        get: |c| {
            ParamValue::String(
                c.shadow
                    .sensors
                    .iter()
                    .map(|s| s.name())
                    .collect::<Vec<_>>()
                    .join(","),
            )
        },
        set: |c, v| c.shadow.sensors = parse_sensor_list(&string(v)).unwrap_or_default(),
    },
    f64_param!(
        "shadow.nis_window_s",
        "s",
        Rule::Within(0.01, 10.0),
        ReadOnly,
        "shadow mode: filter time over which the NIS is summed and shown against its 99.9 % chi-square bound (estimate's window_nis)",
        shadow.nis_window_s
    ),
    f64_param!(
        "shadow.mismatch_variance_ratio",
        "-",
        Rule::Within(1.5, 1000.0),
        ReadOnly,
        "shadow mode: the mismatch test (a CUSUM of the innovations' log-likelihood ratio) detects innovations this many times the variance the filter expects; the right arm's own model error must stay well under it",
        shadow.mismatch_variance_ratio
    ),
    f64_param!(
        "shadow.mismatch_evidence",
        "nats",
        Rule::Within(1.0, 10000.0),
        ReadOnly,
        "shadow mode: evidence (log-likelihood ratio) at which the arm is a mismatch (ERROR); WARN from half of it",
        shadow.mismatch_evidence
    ),
    f64_param!(
        "shadow.mismatch_hold_s",
        "s",
        Rule::Within(0.0, 600.0),
        ReadOnly,
        "shadow mode: how long a mismatch may outlast its evidence once the arm agrees with the model again",
        shadow.mismatch_hold_s
    ),
    f64_param!(
        "shadow.measurement_timeout_s",
        "s",
        Rule::Within(0.001, 60.0),
        ReadOnly,
        "shadow mode: no measurement for this long is reported as measurements missing (WARN)",
        shadow.measurement_timeout_s
    ),
    f64_param!(
        "estimator.torque_noise",
        "N·m/√Hz",
        Rule::NonNegative,
        ReadOnly,
        "estimator: density of a white torque error on the motor (process noise)",
        estimator.torque_noise
    ),
    f64_param!(
        "estimator.rigid_acceleration_noise",
        "rad/s²/√Hz",
        Rule::NonNegative,
        ReadOnly,
        "estimator: density of a white acceleration error on the motor and hub angles (friction, disturbances)",
        estimator.rigid_acceleration_noise
    ),
    f64_param!(
        "estimator.modal_acceleration_noise",
        "m/s²/√Hz",
        Rule::NonNegative,
        ReadOnly,
        "estimator: density of a white acceleration error on every mode, as the tip acceleration it gives (truncation, model error)",
        estimator.modal_acceleration_noise
    ),
    f64_param!(
        "estimator.initial_angle_std",
        "rad",
        Rule::NonNegative,
        ReadOnly,
        "estimator: initial standard deviation of both angles",
        estimator.initial_angle_std
    ),
    f64_param!(
        "estimator.initial_speed_std",
        "rad/s",
        Rule::NonNegative,
        ReadOnly,
        "estimator: initial standard deviation of both angular rates",
        estimator.initial_speed_std
    ),
    f64_param!(
        "estimator.initial_tip_deflection_std",
        "m",
        Rule::NonNegative,
        ReadOnly,
        "estimator: initial standard deviation of the first mode's tip deflection (higher modes less, as a static load shares)",
        estimator.initial_tip_deflection_std
    ),
    f64_param!(
        "estimator.history_s",
        "s",
        Rule::Within(0.001, 10.0),
        ReadOnly,
        "estimator: how far back a late measurement is still used at its stamp (older ones are refused)",
        estimator.history_s
    ),
];

/// The parameter of that name.
///
/// # Errors
/// [`ConfigError::UnknownParameter`].
pub fn spec(name: &str) -> Result<&'static ParamSpec, ConfigError> {
    PARAMS
        .iter()
        .find(|p| p.name == name)
        .ok_or_else(|| ConfigError::UnknownParameter {
            name: name.to_string(),
        })
}

impl Config {
    /// Sets one parameter after checking its type and range (no cross-parameter checks;
    /// [`Config::validate`] does those).
    ///
    /// # Errors
    /// [`ConfigError::UnknownParameter`], [`ConfigError::WrongType`], [`ConfigError::OutOfRange`].
    pub fn set_value(&mut self, name: &str, value: ParamValue) -> Result<(), ConfigError> {
        let spec = spec(name)?;
        let value = spec.check(value)?;
        (spec.set)(self, value);
        Ok(())
    }

    /// Sets one parameter while the node runs: refused for read-only parameters; the whole
    /// configuration is validated before anything changes.
    ///
    /// # Errors
    /// [`ConfigError::ReadOnly`] and the errors of [`Config::set_value`] and
    /// [`Config::validate`]. On error `self` is unchanged.
    pub fn set_live(&mut self, name: &str, value: ParamValue) -> Result<(), ConfigError> {
        if spec(name)?.read_only() {
            return Err(ConfigError::ReadOnly {
                name: name.to_string(),
            });
        }
        let mut next = self.clone();
        next.set_value(name, value)?;
        next.validate()?;
        *self = next;
        Ok(())
    }

    /// The value of parameter `name`.
    ///
    /// # Errors
    /// [`ConfigError::UnknownParameter`].
    pub fn get(&self, name: &str) -> Result<ParamValue, ConfigError> {
        Ok(spec(name)?.get(self))
    }
}

/// The parameter table in Markdown (name, type, default, unit, range, read-only,
/// description), as the README shows it; a test keeps the README in step.
pub fn markdown_table() -> String {
    let defaults = Config::default();
    let mut out = String::from(
        "| name | type | default | unit | range | read_only | description |\n|---|---|---|---|---|---|---|\n",
    );
    for p in PARAMS {
        out.push_str(&format!(
            "| `{}` | {} | `{}` | {} | {} | {} | {} |\n",
            p.name,
            p.kind().name(),
            p.get(&defaults),
            p.unit,
            p.rule.describe(),
            p.read_only(),
            p.description
        ));
    }
    out
}
