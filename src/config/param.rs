//! What one parameter is: its value type, allowed range, when it may change while the node
//! runs, and how it reads and writes [`Config`].

use std::fmt;

use super::{Config, ConfigError};
use crate::model::Sensor;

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
pub(super) fn format_f64(x: f64) -> String {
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
    /// Any finite double.
    Finite,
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
    /// A non-empty, comma-separated list of sensor names ([`Sensor::name`]), each at most
    /// once.
    SensorList,
}

impl Rule {
    /// The parameter type this rule implies.
    pub fn kind(self) -> ParamKind {
        match self {
            Rule::AnyBool => ParamKind::Bool,
            Rule::Finite | Rule::Positive | Rule::NonNegative | Rule::Within(..) => {
                ParamKind::Double
            }
            Rule::IntWithin(..) => ParamKind::Integer,
            Rule::OneOf(_) | Rule::Name | Rule::SensorList => ParamKind::String,
        }
    }

    /// The allowed range, in words (as error messages and the README show it).
    pub fn describe(self) -> String {
        match self {
            Rule::AnyBool => "true or false".into(),
            Rule::Finite => "finite".into(),
            Rule::Positive => "finite, > 0".into(),
            Rule::NonNegative => "finite, >= 0".into(),
            Rule::Within(a, b) => format!("{} to {}", format_f64(a), format_f64(b)),
            Rule::IntWithin(a, b) => format!("{a} to {b}"),
            Rule::OneOf(options) => format!("one of {}", options.join(", ")),
            Rule::Name => "a ROS name ([A-Za-z_][A-Za-z0-9_/]*)".into(),
            Rule::SensorList => format!(
                "a comma-separated list of {}, each at most once",
                Sensor::ALL.map(Sensor::name).join(", ")
            ),
        }
    }

    /// Whether `value` (already of [`Rule::kind`]) is allowed. NaN never is.
    fn admits(self, value: &ParamValue) -> bool {
        match (self, value) {
            (Rule::AnyBool, ParamValue::Bool(_)) => true,
            (Rule::Finite, ParamValue::Double(x)) => x.is_finite(),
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
            (Rule::SensorList, ParamValue::String(s)) => parse_sensor_list(s).is_some(),
            _ => false,
        }
    }
}

/// The sensors a [`Rule::SensorList`] value names, in its order; `None` for an empty list,
/// an unknown name or a repeat.
pub fn parse_sensor_list(s: &str) -> Option<Vec<Sensor>> {
    let mut out = Vec::new();
    for item in s.split(',') {
        let sensor = Sensor::ALL.into_iter().find(|x| x.name() == item.trim())?;
        if out.contains(&sensor) {
            return None;
        }
        out.push(sensor);
    }
    Some(out)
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
    /// A sensor's noise, bias or resolution: handed to the simulated sensors, which go on
    /// with their sample times, delay history and noise stream. (Their rates, delays and the
    /// seed are read-only: they fix the sampling grid, the history kept and the stream.)
    Sensors,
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
    pub(super) get: fn(&Config) -> ParamValue,
    pub(super) set: fn(&mut Config, ParamValue),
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
