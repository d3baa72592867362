//! Pure physics of the SFF arm: parameters, exact and FEM natural frequencies, and the
//! reduced nonlinear modal model the twin advances. No ROS, no async runtime, no CLI, no
//! wall clock in here: time comes in as arguments.

pub mod assembly;
pub mod beam;
mod error;
mod params;
mod reduced;
mod spectrum;

pub use assembly::{FemModel, QuadraturePoint};
pub use beam::{HermiteElement, ShapeValues};
pub use error::ModelError;
pub use params::{ArmParams, Boundary, Centrifugal, Damping, ServoGains};
pub use spectrum::{Method, Spectrum};
pub use reduced::{DampingForces, EvalWorkspace, ReducedModel, TipState};
