//! The small dense linear algebra of the model: factorisations and inverses on the
//! integrator's per-step path, the exact solver's LU and inertia routines on stack matrices,
//! and the generalized symmetric-definite eigen-solve every modal computation goes through.
//!
//! Kept apart from the physics so that each routine exists once and its numerical contract
//! (operation order, failure reporting) is stated in one place.

mod cholesky;
mod eigen;
mod inverse;
mod small;

pub(crate) use cholesky::{
    LdltFixed, cholesky_in_place, cholesky_solve, first_bad_pivot, ldlt_solve_fixed,
};
pub use eigen::{PencilSolution, solve_symmetric_definite};
pub(crate) use inverse::{invert_fixed, invert_in_place, invert_sized};
pub(crate) use small::{lu_determinant, lu_solve4, negative_eigenvalues};
