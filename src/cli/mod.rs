//! Command-line front ends of the library (argument types and their conversions).

pub mod run;
