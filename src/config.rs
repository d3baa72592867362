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

use std::fmt;
use std::path::Path;

use serde_norway::Value;

use crate::model::{ArmParams, Damping, ModelError, ServoGains, TwinSettings};

/// The embedded default configuration file, `config/default.yaml`.
pub const DEFAULT_YAML: &str = include_str!("../config/default.yaml");

/// A configuration failure. Every variant names the parameter concerned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// No parameter of that name exists.
    #[error("unknown parameter `{name}`")]
    UnknownParameter {
        /// The name given.
        name: String,
    },
    /// The value has the wrong type.
    #[error("invalid parameter `{name}`: expected {expected}, got {given}")]
    WrongType {
        /// Parameter name.
        name: String,
        /// The type expected, in words.
        expected: &'static str,
        /// The value given, as text.
        given: String,
    },
    /// The value is outside the allowed range.
    #[error("invalid parameter `{name}`: allowed {range}, got {given}")]
    OutOfRange {
        /// Parameter name.
        name: String,
        /// The allowed range, in words.
        range: String,
        /// The value given, as text.
        given: String,
    },
    /// The parameter may not change while the node runs.
    #[error(
        "parameter `{name}` is read-only while the node runs (set it in the configuration file)"
    )]
    ReadOnly {
        /// Parameter name.
        name: String,
    },
    /// A `-p` override is not of the form `name:=value`.
    #[error("malformed override `{given}`: expected name:=value, e.g. payload.mass:=1.0")]
    MalformedOverride {
        /// The text given.
        given: String,
    },
    /// The file is not a ROS 2 parameter file.
    #[error("{source_name}: {message}")]
    Syntax {
        /// The file (or `-p`) the text came from.
        source_name: String,
        /// What is wrong.
        message: String,
    },
}

impl From<ModelError> for ConfigError {
    fn from(e: ModelError) -> Self {
        match e {
            ModelError::InvalidParameter { name, range, value } => ConfigError::OutOfRange {
                name: name.to_string(),
                range: range.to_string(),
                given: format_f64(value),
            },
            other => ConfigError::Syntax {
                source_name: "configuration".into(),
                message: other.to_string(),
            },
        }
    }
}

/// A parameter value, typed as ROS 2 parameters are.
#[derive(Debug, Clone, PartialEq)]
pub enum ParamValue {
    /// A boolean.
    Bool(bool),
    /// A 64-bit integer.
    Integer(i64),
    /// A double.
    Double(f64),
    /// A string.
    String(String),
}

impl fmt::Display for ParamValue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ParamValue::Bool(b) => write!(f, "{b}"),
            ParamValue::Integer(i) => write!(f, "{i}"),
            ParamValue::Double(x) => f.write_str(&format_f64(*x)),
            ParamValue::String(s) => write!(f, "\"{s}\""),
        }
    }
}

/// Formats a double so that integers keep a decimal point (`1.0`, not `1`) and NaN reads `NaN`.
fn format_f64(x: f64) -> String {
    if x.is_finite() && x.fract() == 0.0 && x.abs() < 1e15 {
        format!("{x:.1}")
    } else {
        format!("{x}")
    }
}

/// The type of a parameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamKind {
    /// `bool`.
    Bool,
    /// `integer`.
    Integer,
    /// `double`.
    Double,
    /// `string`.
    String,
}

impl ParamKind {
    /// The ROS type name: `bool`, `integer`, `double`, `string`.
    pub fn name(self) -> &'static str {
        match self {
            ParamKind::Bool => "bool",
            ParamKind::Integer => "integer",
            ParamKind::Double => "double",
            ParamKind::String => "string",
        }
    }
}

/// The allowed values of a parameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rule {
    /// Any boolean.
    AnyBool,
    /// A finite double `> 0`.
    Positive,
    /// A finite double `>= 0`.
    NonNegative,
    /// A finite double in `[min, max]`.
    Within(f64, f64),
    /// An integer in `[min, max]`.
    IntWithin(i64, i64),
    /// One of these strings.
    OneOf(&'static [&'static str]),
    /// A non-empty ROS name (letters, digits, `_`, `/`), not starting with a digit.
    Name,
}

impl Rule {
    /// The parameter type this rule implies.
    pub fn kind(self) -> ParamKind {
        match self {
            Rule::AnyBool => ParamKind::Bool,
            Rule::Positive | Rule::NonNegative | Rule::Within(..) => ParamKind::Double,
            Rule::IntWithin(..) => ParamKind::Integer,
            Rule::OneOf(_) | Rule::Name => ParamKind::String,
        }
    }

    /// The allowed range, in words (as error messages and the README show it).
    pub fn describe(self) -> String {
        match self {
            Rule::AnyBool => "true or false".into(),
            Rule::Positive => "finite, > 0".into(),
            Rule::NonNegative => "finite, >= 0".into(),
            Rule::Within(a, b) => format!("{} to {}", format_f64(a), format_f64(b)),
            Rule::IntWithin(a, b) => format!("{a} to {b}"),
            Rule::OneOf(options) => format!("one of {}", options.join(", ")),
            Rule::Name => "a ROS name ([A-Za-z_][A-Za-z0-9_/]*)".into(),
        }
    }

    /// Whether `value` (already of [`Rule::kind`]) is allowed. NaN never is.
    fn admits(self, value: &ParamValue) -> bool {
        match (self, value) {
            (Rule::AnyBool, ParamValue::Bool(_)) => true,
            (Rule::Positive, ParamValue::Double(x)) => x.is_finite() && *x > 0.0,
            (Rule::NonNegative, ParamValue::Double(x)) => x.is_finite() && *x >= 0.0,
            (Rule::Within(a, b), ParamValue::Double(x)) => x.is_finite() && *x >= a && *x <= b,
            (Rule::IntWithin(a, b), ParamValue::Integer(i)) => (a..=b).contains(i),
            (Rule::OneOf(options), ParamValue::String(s)) => options.contains(&s.as_str()),
            (Rule::Name, ParamValue::String(s)) => {
                let mut chars = s.chars();
                chars
                    .next()
                    .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
                    && chars.all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '/')
            }
            _ => false,
        }
    }
}

/// What a change of a parameter means for a running twin: which part is rebuilt or told.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Live {
    /// Fixed once the node runs (structural or hardware values): refused while running.
    ReadOnly,
    /// Payload mass or inertia: the model is rebuilt off the loop thread, then swapped in.
    Payload,
    /// Link, joint or motor dissipation: handed to the loop.
    Damping,
    /// Speed-servo gains or limit: handed to the loop.
    Servo,
    /// Command timeout or torque limit: handed to the loop.
    Limits,
    /// Real-time factor: handed to the loop's pacing.
    Pacing,
    /// Read where it is used (e.g. the frequency re-publication step); nothing to hand on.
    ReadWhereUsed,
}

/// One configurable value: its ROS parameter name, type, range and where it lives in [`Config`].
#[derive(Clone, Copy)]
pub struct ParamSpec {
    /// The parameter name, e.g. `link.length`.
    pub name: &'static str,
    /// The unit (`m`, `kg`, `N·m/rad`, … or `-`).
    pub unit: &'static str,
    /// The allowed values (and so the type).
    pub rule: Rule,
    /// What a change means for a running twin, or that it is fixed once the node runs.
    pub live: Live,
    /// One-line description.
    pub description: &'static str,
    get: fn(&Config) -> ParamValue,
    set: fn(&mut Config, ParamValue),
}

impl fmt::Debug for ParamSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ParamSpec")
            .field("name", &self.name)
            .field("rule", &self.rule)
            .field("live", &self.live)
            .finish_non_exhaustive()
    }
}

impl ParamSpec {
    /// Whether the parameter is fixed once the node runs.
    pub fn read_only(&self) -> bool {
        self.live == Live::ReadOnly
    }

    /// The value of this parameter in `cfg`.
    pub fn get(&self, cfg: &Config) -> ParamValue {
        (self.get)(cfg)
    }

    /// The parameter's type.
    pub fn kind(&self) -> ParamKind {
        self.rule.kind()
    }

    /// Checks the type and range of `value` for this parameter, converting an integer given
    /// for a double parameter (YAML `50` for `50.0`).
    ///
    /// # Errors
    /// [`ConfigError::WrongType`] or [`ConfigError::OutOfRange`], naming the parameter.
    pub fn check(&self, value: ParamValue) -> Result<ParamValue, ConfigError> {
        let value = match (self.kind(), value) {
            (ParamKind::Double, ParamValue::Integer(i)) => ParamValue::Double(i as f64),
            (_, v) => v,
        };
        let type_ok = matches!(
            (self.kind(), &value),
            (ParamKind::Bool, ParamValue::Bool(_))
                | (ParamKind::Integer, ParamValue::Integer(_))
                | (ParamKind::Double, ParamValue::Double(_))
                | (ParamKind::String, ParamValue::String(_))
        );
        if !type_ok {
            return Err(ConfigError::WrongType {
                name: self.name.to_string(),
                expected: self.kind().name(),
                given: value.to_string(),
            });
        }
        if !self.rule.admits(&value) {
            return Err(ConfigError::OutOfRange {
                name: self.name.to_string(),
                range: self.rule.describe(),
                given: value.to_string(),
            });
        }
        Ok(value)
    }
}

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
    /// Frequency topic.
    pub frequencies: FrequencySettings,
    /// `--record` files.
    pub record: RecordTiming,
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
            frequencies: FrequencySettings {
                republish_step: 0.1,
            },
            record: RecordTiming {
                chunk_s: 1.0,
                sync_s: 1.0,
            },
        }
    }
}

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
    /// The default configuration, overridden by `file` (only what it names) and then by each
    /// `name:=value` in `overrides`, in order; then validated as a whole.
    ///
    /// # Errors
    /// [`crate::Error::Io`] if the file cannot be read; [`crate::Error::Config`] for anything
    /// invalid, naming the parameter, the allowed range and the value.
    pub fn load(file: Option<&Path>, overrides: &[String]) -> crate::Result<Self> {
        let mut cfg = Config::default();
        if let Some(path) = file {
            let text = std::fs::read_to_string(path).map_err(|source| crate::Error::Io {
                path: path.to_path_buf(),
                source,
            })?;
            cfg.apply_yaml(&text, &path.display().to_string())?;
        }
        for o in overrides {
            cfg.apply_override(o)?;
        }
        cfg.validate()?;
        Ok(cfg)
    }

    /// Parses a whole parameter file on top of the defaults.
    ///
    /// # Errors
    /// As [`Config::apply_yaml`] and [`Config::validate`].
    pub fn from_yaml(text: &str, source_name: &str) -> Result<Self, ConfigError> {
        let mut cfg = Config::default();
        cfg.apply_yaml(text, source_name)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Applies every value a ROS 2 parameter file names. Accepted layouts: `NODE:
    /// ros__parameters: {…}` (any node name, `/**` included) or a bare map of parameters;
    /// nested maps are flattened with `.`.
    ///
    /// # Errors
    /// [`ConfigError::Syntax`] for text that is not such a file; the per-value errors of
    /// [`Config::set_value`]. On error `self` is unchanged.
    pub fn apply_yaml(&mut self, text: &str, source_name: &str) -> Result<(), ConfigError> {
        let syntax = |message: String| ConfigError::Syntax {
            source_name: source_name.to_string(),
            message,
        };
        let root: Value = serde_norway::from_str(text).map_err(|e| syntax(e.to_string()))?;
        let params = match &root {
            Value::Null => return Ok(()),
            Value::Mapping(m) => {
                let nodes: Vec<&Value> = m
                    .values()
                    .filter_map(|v| v.as_mapping().and_then(|n| n.get("ros__parameters")))
                    .collect();
                match nodes.as_slice() {
                    [] => &root,
                    [one] => one,
                    _ => {
                        return Err(syntax(
                            "more than one node section with ros__parameters".into(),
                        ));
                    }
                }
            }
            _ => return Err(syntax("expected a map of parameters".into())),
        };
        let mut flat = Vec::new();
        flatten("", params, &mut flat).map_err(syntax)?;
        let mut next = self.clone();
        for (name, value) in flat {
            next.set_value(&name, value)?;
        }
        *self = next;
        Ok(())
    }

    /// Applies one `name:=value` override (the value in YAML syntax, as `ros2 run … -p` takes it).
    ///
    /// # Errors
    /// [`ConfigError::MalformedOverride`], or the errors of [`Config::set_value`]. On error
    /// `self` is unchanged.
    pub fn apply_override(&mut self, text: &str) -> Result<(), ConfigError> {
        let malformed = || ConfigError::MalformedOverride {
            given: text.to_string(),
        };
        let (name, raw) = text.split_once(":=").ok_or_else(malformed)?;
        let name = name.trim();
        if name.is_empty() || raw.trim().is_empty() {
            return Err(malformed());
        }
        let value = parse_scalar(raw.trim()).ok_or_else(malformed)?;
        self.set_value(name, value)
    }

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

    /// The configuration as a ROS 2 parameter file for node `node_name` (every parameter).
    pub fn to_yaml(&self, node_name: &str) -> String {
        let mut out = format!("{node_name}:\n  ros__parameters:\n");
        let mut section = "";
        for p in PARAMS {
            let (head, leaf) = p.name.split_once('.').unwrap_or(("", p.name));
            if head != section {
                out.push_str(&format!("    {head}:\n"));
                section = head;
            }
            out.push_str(&format!("      {leaf}: {}\n", p.get(self)));
        }
        out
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

/// Flattens nested YAML maps into `(dotted.name, value)` pairs.
fn flatten(prefix: &str, value: &Value, out: &mut Vec<(String, ParamValue)>) -> Result<(), String> {
    match value {
        Value::Mapping(m) => {
            for (k, v) in m {
                let key = k
                    .as_str()
                    .ok_or_else(|| format!("parameter names must be text, got {k:?}"))?;
                let name = if prefix.is_empty() {
                    key.to_string()
                } else {
                    format!("{prefix}.{key}")
                };
                flatten(&name, v, out)?;
            }
            Ok(())
        }
        scalar => {
            let v = yaml_scalar(scalar).ok_or_else(|| {
                format!("parameter `{prefix}`: expected a single value, got {scalar:?}")
            })?;
            out.push((prefix.to_string(), v));
            Ok(())
        }
    }
}

fn yaml_scalar(v: &Value) -> Option<ParamValue> {
    match v {
        Value::Bool(b) => Some(ParamValue::Bool(*b)),
        Value::Number(n) => n
            .as_i64()
            .map(ParamValue::Integer)
            .or_else(|| n.as_f64().map(ParamValue::Double)),
        Value::String(s) => Some(ParamValue::String(s.clone())),
        _ => None,
    }
}

/// Parses a `-p` value as ROS does: a YAML scalar (`1`, `1.5`, `true`, `.nan`, `text`).
fn parse_scalar(raw: &str) -> Option<ParamValue> {
    match serde_norway::from_str::<Value>(raw).ok()? {
        Value::Null => None,
        v => yaml_scalar(&v),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let readme = include_str!("../README.md");
        assert!(
            readme.contains(&markdown_table()),
            "README.md's parameter table is out of date; paste config::markdown_table():\n{}",
            markdown_table()
        );
    }

    #[test]
    fn every_default_passes_its_own_rule() {
        let cfg = Config::default();
        for p in PARAMS {
            assert!(p.check(p.get(&cfg)).is_ok(), "{}", p.name);
        }
    }
}
