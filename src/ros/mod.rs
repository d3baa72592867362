//! The ROS 2 node: every input and output of the twin (ROS_INTERFACE.md is its contract).
//!
//! - [`node`]: [`run`] — the wiring: context, node, endpoints, the loop and the tasks around it;
//! - [`topics`]: every topic and service endpoint with its name, type and QoS;
//! - [`state`]: the loop's outputs as `joint_states`, `tip_deflection`, `tip_position`, `/clock`;
//! - [`measured`]: shadow mode's inputs, the real arm's `measured/joint_states` and
//!   `measured/sensors`;
//! - [`topic_hardware`]: the twin as the hardware of ros2_control's topic hardware interface
//!   (`topic_hardware.command_topic` in, `topic_hardware.state_topic` out);
//! - [`commands`]: the command path (validation, saturation, hold) of the topics and `set_torque`;
//! - [`diagnostics`]: `/diagnostics`, the twin's status and figures once a second;
//! - [`natural_frequencies`]: the spectrum at the current hub speed, republished as it moves;
//! - [`rt`]: the loop thread that steps the physics on absolute deadlines, what crosses
//!   between it and the node, and the real-time OS calls;
//! - [`params`]: the configuration table as declared ROS parameters, and live changes handed
//!   to where they take effect;
//! - [`services`]: the frequency service (off the real-time path, cached) and the command
//!   services;
//! - [`msgs`]: the wire types;
//! - [`tools`]: `sff_twin drive` and `sff_twin hz`, the client tools for a running twin;
//! - [`record`]: `--record FILE.mcap`, every published topic in the ROS 2 MCAP profile;
//! - [`guard`]: the node watching its own memory, middleware and real-time threads.

pub mod commands;
pub mod diagnostics;
pub mod guard;
pub mod measured;
pub mod msgs;
pub mod natural_frequencies;
pub mod node;
pub mod params;
pub mod record;
pub mod rt;
pub mod services;
pub mod state;
pub mod tools;
pub mod topic_hardware;
pub mod topics;

pub use node::{RunOptions, run, run_with};

/// A middleware error as the crate's [`Error::Ros`](crate::Error::Ros).
pub(crate) fn ros_err(e: impl std::fmt::Display) -> crate::Error {
    crate::Error::Ros(e.to_string())
}
