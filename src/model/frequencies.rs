//! One front for every natural-frequency question: the CLI's `frequencies` command and the
//! node's `get_natural_frequencies` service both answer through [`natural_frequencies`], so
//! they give the same numbers for the same request.

use crate::model::params::check_hub_speed;
use crate::model::{
    ArmParams, Boundary, Centrifugal, FemModel, Method, ModelError, Spectrum, exact_spectrum,
};

/// A natural-frequency question.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrequencyRequest {
    /// Hub speed Ω in rad/s (finite, |Ω| ≤ [`MAX_HUB_SPEED_RAD_S`](crate::model::MAX_HUB_SPEED_RAD_S)).
    pub hub_speed_rad_s: f64,
    /// Drive-side boundary condition.
    pub boundary: Boundary,
    /// Centrifugal model.
    pub centrifugal: Centrifugal,
    /// Number of flexible modes wanted (≥ 1).
    pub modes: usize,
    /// FEM link elements, used when the FEM answers.
    pub elements: usize,
    /// `None`: exact at Ω = 0, FEM otherwise. `Some(Method::Exact)` at Ω ≠ 0 is an error.
    pub method: Option<Method>,
}

impl FrequencyRequest {
    /// The method that answers this request.
    ///
    /// # Errors
    /// [`ModelError::Unsupported`] for the exact method at a non-zero speed.
    pub fn resolved_method(&self) -> Result<Method, ModelError> {
        match self.method {
            None if self.hub_speed_rad_s == 0.0 => Ok(Method::Exact),
            None => Ok(Method::Fem {
                elements: self.elements,
            }),
            Some(Method::Exact) if self.hub_speed_rad_s != 0.0 => {
                Err(ModelError::Unsupported(format!(
                    "method exact solves the non-rotating characteristic equation only (hub speed 0), \
                 got hub speed {} rad/s: use method fem for a rotating arm",
                    self.hub_speed_rad_s
                )))
            }
            Some(m) => Ok(m),
        }
    }
}

/// Answers `request` for the arm `arm`.
///
/// # Errors
/// [`ModelError::InvalidParameter`] for an invalid arm, a non-finite or absurd hub speed
/// (`hub_speed`), a zero mode count (`model.modes`) or element count (`model.elements`);
/// [`ModelError::Unsupported`] for the exact method at a non-zero speed; solver failures.
pub fn natural_frequencies(
    arm: &ArmParams,
    request: &FrequencyRequest,
) -> Result<Spectrum, ModelError> {
    let speed = request.hub_speed_rad_s;
    check_hub_speed(speed)?;
    arm.validate()?;
    match request.resolved_method()? {
        Method::Exact => exact_spectrum(arm, request.boundary, request.centrifugal, request.modes),
        Method::Fem { elements } => FemModel::new(arm, elements)?.spectrum(
            speed,
            request.boundary,
            request.centrifugal,
            request.modes,
        ),
    }
}
