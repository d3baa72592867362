//! The errors of loading, overriding and validating a configuration.

use super::param::format_f64;
use crate::model::ModelError;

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
            ModelError::InvalidSensor {
                sensor,
                field,
                range,
                value,
            } => ConfigError::OutOfRange {
                name: format!("sensors.{}.{field}", sensor.name()),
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
