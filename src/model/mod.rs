//! Pure physics of the SFF arm: parameters, exact and FEM natural frequencies, and the
//! reduced nonlinear modal model the twin advances. No ROS, no async runtime, no CLI, no
//! wall clock in here: time comes in as arguments.

mod error;
pub mod estimator;
mod exact;
pub mod fem;
mod frequencies;
mod integrator;
mod linalg;
mod params;
mod reduced;
mod sensors;
mod servo;
mod spectrum;
#[doc(hidden)]
pub mod test_models;
mod twin;

pub use error::ModelError;
pub use exact::{ExactMode, MAX_EXACT_MODES, exact_modes, exact_spectrum};
pub use fem::assembly::{FemModel, QuadraturePoint};
pub use fem::beam::{HermiteElement, ShapeValues};
pub use fem::modal::{ModalSolution, SystemMatrices};
pub use frequencies::{FrequencyRequest, natural_frequencies};
pub use integrator::{Integrator, MAX_H_OMEGA, StepReport};
pub use linalg::{PencilSolution, solve_symmetric_definite};
pub use params::{
    ArmParams, Boundary, Centrifugal, Damping, MAX_ELEMENTS, MAX_HUB_SPEED_RAD_S, MAX_MODES,
    ServoGains,
};
pub use reduced::{
    AccelerationWorkspace, DampingForces, EvalWorkspace, ModalTensors, ReducedModel, TipState,
};
pub use sensors::{MAX_SENSOR_DELAY_S, Readings, Sensor, SensorSpec, SensorSuite};
pub use servo::SpeedServo;
pub use spectrum::{Method, Spectrum};
pub use twin::{Balance, Command, Outputs, Twin, TwinSettings};
