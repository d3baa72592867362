//! State estimation on the reduced model (MODEL.md §7): an extended Kalman filter whose
//! prediction is the twin's own physics step and whose measurement equations are the sensor
//! models of [`ReducedModel::readings`](crate::model::ReducedModel::readings).
//!
//! # Why an extended, not an unscented, filter
//! Over one physics step the uncertainty of a converged filter (millimetres of tip
//! deflection, milliradians) sits where the model is linear to a part in a thousand, so the
//! EKF's first-order propagation loses nothing an unscented transform would keep. The costs
//! are alike (the EKF's central differences take `4d + 3` model steps per prediction, the
//! unscented transform `4d + 1` sigma points plus a matrix square root of `P`), but the EKF
//! reduces exactly to the Kalman filter of the linearised arm (a test checks it), its
//! transition is a deterministic function of `(x, τ)` (so a late measurement's re-run gives
//! the in-order result to the bit), and it never steps the model from sigma points spread
//! over the whole initial uncertainty (5 cm of tip deflection per mode by default), far from
//! any state the arm is in.
//!
//! # The filter
//! - state `x = (q, q̇)`, `q = [θm, θ, z]`, `2d` entries;
//! - prediction `x⁺ = Φ(x, τ)`, one step of the twin's integrator with the torque held
//!   ([`Integrator::advance_state`](crate::model::Integrator::advance_state)),
//!   `P⁺ = F P Fᵀ + Q` with `F = ∂Φ/∂x`, `G = ∂Φ/∂τ` by central differences;
//! - process noise `Q = (σ_τ²/h) G Gᵀ` for a white torque error of density `σ_τ`, plus a white
//!   acceleration error on each coordinate (rigid angles and modes), discretised exactly;
//! - measurements: any subset of the encoders, the root strain gauge and the two accelerometer
//!   axes, each at its own stamp, variance `noise_std² + resolution²/12`, bias subtracted;
//!   late ones re-run the kept history (see [`Estimator`]'s file docs for the horizon);
//! - per update the innovation, its covariance and the NIS; per step the state, the twin's
//!   outputs and their standard deviations.
//!
//! # Cost
//! At 4 modes (`2d = 12`) a prediction is 27 integrator steps and two `12³` products, an
//! update with the accelerometer 49 evaluations of the accelerations; nothing allocates once
//! the filter is built, except a step to a stamp between grid points of a length none of the
//! last three such steps had (it builds an integrator for it).
//!
//! # Layout
//! - `settings`: the channels and the tuning ([`EstimatorSettings`]);
//! - `transition`: `Φ`, `F`, `G` and `Q`;
//! - `measurement`: [`Measurement`], `h` and `H`;
//! - `ekf`: the filter ([`Estimator`]): time, update, history, refusals, outputs;
//! - `time_base`: a driver's stamps (integer nanoseconds since 1970) as the filter's seconds
//!   since an origin ([`TimeBase`]);
//! - `consistency`: the NIS statistics and their χ² band ([`NisStats`]);
//! - `monitor`: the sequential test of the innovations that says when the arm no longer
//!   behaves like the model ([`NisMonitor`]).

mod consistency;
mod ekf;
mod measurement;
mod monitor;
mod settings;
mod time_base;
mod transition;

pub use consistency::{NisStats, chi_square_quantile};
pub use ekf::{Counts, Estimator, Innovation, Refusal};
pub use measurement::Measurement;
pub use monitor::{Agreement, MAX_EVIDENCE_PER_READING, MismatchTest, NisMonitor};
pub use settings::{CHANNELS, Channel, EstimatorSettings};
pub use time_base::TimeBase;

#[cfg(test)]
mod tests;
