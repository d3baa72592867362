//! The ROS 2 node: every input and output of the twin (ROS_INTERFACE.md is its contract).
//!
//! - [`node`]: [`run`] — context, node, topics, services, parameters and the tasks around
//!   the real-time loop;
//! - [`realtime`]: the loop thread that steps the physics on absolute deadlines;
//! - [`plant`]: the twin as the loop sees it;
//! - [`params`]: the configuration table as declared ROS parameters, and live changes;
//! - [`services`]: the frequency service (off the real-time path, cached) and the command
//!   services;
//! - [`msgs`]: the wire types;
//! - [`drive`]: `sff_twin drive`, a torque profile played into a running twin at a fixed rate;
//! - [`hz`]: `sff_twin hz`, the twin's stream seen from a real-time Rust subscriber;
//! - [`record`]: `--record FILE.mcap`, every published topic in the ROS 2 MCAP profile;
//! - [`guard`]: the node watching its own memory, middleware and real-time threads.

pub mod drive;
pub mod guard;
pub mod hz;
pub mod msgs;
pub mod node;
pub mod params;
pub mod plant;
pub mod realtime;
pub mod record;
pub mod services;

pub use node::{RunOptions, run, run_with};
