//! The physics core's error type.

use crate::model::Sensor;

/// What can go wrong inside the physics core. Every variant carries the numbers that
/// explain the failure.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ModelError {
    /// A parameter is outside its allowed range (NaN and ±inf never pass).
    #[error("invalid parameter `{name}`: allowed {range}, got {value}")]
    InvalidParameter {
        /// Configuration name of the parameter, e.g. `link.length`.
        name: &'static str,
        /// The allowed range, in words.
        range: &'static str,
        /// The value given.
        value: f64,
    },
    /// A sensor's specification is outside its allowed range; named as its parameter
    /// `sensors.<sensor>.<field>`.
    #[error(
        "invalid parameter `sensors.{}.{field}`: allowed {range}, got {value}",
        .sensor.name()
    )]
    InvalidSensor {
        /// The sensor.
        sensor: Sensor,
        /// The field of its [`SensorSpec`](crate::model::SensorSpec), e.g. `noise_std`.
        field: &'static str,
        /// The allowed range, in words.
        range: &'static str,
        /// The value given.
        value: f64,
    },
    /// A boundary name that is not one of the four known ones.
    #[error(
        "unknown boundary `{given}`: allowed free-motor, locked-motor, locked-hub, rigid-joint"
    )]
    UnknownBoundary {
        /// The text given.
        given: String,
    },
    /// A matrix that must be symmetric positive definite is not.
    #[error("{what} is not positive definite (pivot {pivot})")]
    NotPositiveDefinite {
        /// Which matrix.
        what: &'static str,
        /// Index of the failing pivot.
        pivot: usize,
    },
    /// An iterative solve did not converge.
    #[error("{what} did not converge")]
    NoConvergence {
        /// What was being solved.
        what: &'static str,
    },
    /// The request cannot be answered by the chosen method.
    #[error("{0}")]
    Unsupported(String),
    /// The integrated state became non-finite.
    #[error("the state became non-finite at t = {t} s")]
    Diverged {
        /// Simulation time of the first non-finite state, in s.
        t: f64,
    },
}
