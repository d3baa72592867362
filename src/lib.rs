//! # sff_twin
//!
//! A real-time digital twin of a single flexible-link, flexible-joint (SFF) manipulator: a
//! motor drives a hub through a torsional spring, an Euler–Bernoulli link clamped to the hub
//! carries a payload, and centrifugal tension stiffens the link when the arm spins.
//!
//! Module map:
//! - [`model`]: the pure physics (parameters, exact and FEM natural frequencies, the reduced
//!   modal model and its integrator). No I/O.
//! - [`config`]: the ROS-parameter-file configuration, its validation and `-p` overrides.
//! - [`ros`]: the ROS 2 node (topics, services, parameters, the real-time loop).
//! - [`identify`]: fitting the parameters to a recording of a real arm (MODEL.md §7).
//! - [`recording`]: reading recordings of the arm (CSV files, MCAP, sqlite3 and rosbag2 bags).
//! - [`plot`]: Campbell diagrams, mode shapes and time histories as SVG or PNG.
//! - [`cli`]: the command line of the `sff_twin` binary.
//! - [`error`]: the crate's error type.

pub mod cli;
pub mod config;
pub mod error;
pub mod identify;
pub mod model;
pub mod plot;
pub mod profile;
pub mod recording;
pub mod ros;

pub use error::{Error, Result};
