//! Pure physics of the SFF arm: parameters, exact and FEM natural frequencies, and the
//! reduced nonlinear modal model the twin advances. No ROS, no async runtime, no CLI, no
//! wall clock in here: time comes in as arguments.

mod error;
mod exact;
mod params;
mod spectrum;

pub use error::ModelError;
pub use exact::{ExactMode, MAX_EXACT_MODES, exact_modes, exact_spectrum};
pub use params::{ArmParams, Boundary, Centrifugal, Damping, ServoGains};
pub use spectrum::{Method, Spectrum};
