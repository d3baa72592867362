//! The finite-element model of the arm (MODEL.md §4.2): the Hermite beam element, the
//! assembled link, the `[θm, θ, η]` system of each boundary with its speed-dependent
//! stiffness `K(Ω)`, and its modes and spectrum.

pub mod assembly;
pub mod beam;
pub mod modal;
mod pencil;
