//! The answer to a natural-frequency question, shared by the exact and the FEM solvers.

use crate::model::{Boundary, Centrifugal};

/// How a set of natural frequencies was computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// The exact non-rotating characteristic equation (MODEL.md §4.1).
    Exact,
    /// The Hermite-cubic FEM with this many link elements (MODEL.md §4.2).
    Fem {
        /// Number of link elements.
        elements: usize,
    },
}

impl Method {
    /// `"exact"` or `"fem"`.
    pub fn name(self) -> &'static str {
        match self {
            Method::Exact => "exact",
            Method::Fem { .. } => "fem",
        }
    }

    /// The element count, `None` for the exact method.
    pub fn elements(self) -> Option<usize> {
        match self {
            Method::Exact => None,
            Method::Fem { elements } => Some(elements),
        }
    }
}

/// Natural frequencies of the arm at one hub speed, for one boundary and centrifugal model.
#[derive(Debug, Clone, PartialEq)]
pub struct Spectrum {
    /// Hub speed Ω the answer belongs to, in rad/s.
    pub hub_speed_rad_s: f64,
    /// Drive-side boundary condition.
    pub boundary: Boundary,
    /// Centrifugal model (stiffening only, or with in-plane softening).
    pub centrifugal: Centrifugal,
    /// How the frequencies were computed.
    pub method: Method,
    /// `false` when the linearised system loses positive definiteness at this speed
    /// (buckling / divergence); `frequencies_hz` then holds only the modes that are still
    /// oscillatory, and may be empty.
    pub stable: bool,
    /// Flexible-mode natural frequencies in Hz, ascending; the rigid-body mode is excluded.
    pub frequencies_hz: Vec<f64>,
}
