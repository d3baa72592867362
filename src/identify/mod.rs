//! Identification: fits the arm's physical parameters to a recording of a real arm
//! (MODEL.md §7), with the reduced model and integrator the twin runs.
//!
//! - [`record`]: the recording as the fit reads it (torque and measured outputs).
//! - [`simulate`]: the model's prediction of a record.
//! - [`lm`]: the bounded Levenberg–Marquardt solver.
//! - [`fit`](mod@fit): the staged, weighted fit and its covariance.
//!
//! The recordings are read by [`crate::recording`].

pub mod fit;
pub mod lm;
mod params;
pub mod record;
pub mod simulate;

pub use fit::{Estimate, Fit, FitOptions, fit};
pub use params::{FITTABLE, Parameter};
pub use record::{Output, Record, Series};
pub use simulate::{InitialState, Prediction, Simulator};

use crate::model::ModelError;

/// What can make a fit impossible.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum IdentifyError {
    /// The data are unusable: names the column (or topic), where, and what is wrong.
    #[error("{column}: {message} ({at})")]
    Data {
        /// The column or topic concerned.
        column: String,
        /// Where: `row 12`, `t = 1.25 s`, `the record`.
        at: String,
        /// What is wrong, with the allowed range and the value.
        message: String,
    },
    /// A name given to `--fit` is not a fittable parameter.
    #[error("--fit: unknown parameter `{given}`; allowed: {allowed}")]
    UnknownParameter {
        /// The name given.
        given: String,
        /// The fittable names.
        allowed: String,
    },
    /// A parameter is named twice.
    #[error("--fit: parameter `{name}` named twice")]
    Duplicate {
        /// The name given.
        name: String,
    },
    /// Nothing to fit.
    #[error("--fit: no parameter named")]
    NoParameters,
    /// A start value is outside the parameter's range.
    #[error("{name}: start value outside its range: allowed {range}, got {value}")]
    StartOutOfRange {
        /// The parameter.
        name: &'static str,
        /// The allowed range.
        range: String,
        /// The start value.
        value: f64,
    },
    /// The model could not be simulated.
    #[error(transparent)]
    Model(#[from] ModelError),
}

impl IdentifyError {
    pub(crate) fn data(column: &str, at: String, message: String) -> Self {
        IdentifyError::Data {
            column: column.to_string(),
            at,
            message,
        }
    }

    /// Whether the error is the user's input (bad data or arguments) rather than a failure.
    pub fn is_usage(&self) -> bool {
        !matches!(self, IdentifyError::Model(ModelError::Diverged { .. }))
    }
}

impl From<IdentifyError> for crate::Error {
    fn from(e: IdentifyError) -> Self {
        match e {
            IdentifyError::Model(m) => crate::Error::Model(m),
            other => crate::Error::Usage(other.to_string()),
        }
    }
}
