//! The twin as the hardware behind ros2_control's topic hardware interface
//! (`joint_state_topic_hardware_interface/JointStateTopicSystem`, and its predecessor
//! `topic_based_ros2_control/TopicBasedSystem`): reading the interface's command
//! `sensor_msgs/JointState` into one command of the motor ([`parse_command`]), and following
//! the command topic (`follow_commands`). The state message is built with the other state
//! messages ([`StateFrames::messages`](crate::ros::state::StateFrames::messages)).
//!
//! What the interface sends (its `write()`): `name` lists every joint of its `<ros2_control>`
//! block in order, and each of `position`, `velocity`, `effort` holds one value per joint that
//! has that command interface, in the same order, so an array is shorter than `name` when
//! some joints have no such interface. Only the motor joint takes commands here (the hub and
//! the tip are state-only), so an array carries either one value, the motor's, or one per
//! name. A command interface no controller has claimed holds NaN; a NaN beside a finite value
//! of the motor's other interface is that unclaimed interface, not a command.

use std::sync::Arc;
use std::sync::atomic::Ordering;

use ros2_client::Subscription;

use crate::config::Config;
use crate::ros::commands::{Commands, each_message};
use crate::ros::msgs::JointState;
use crate::ros::rt::protocol::Hold;

/// The joint names of the contract: the motor takes commands, the hub and the tip are
/// state-only.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HardwareJoints {
    /// `names.motor_joint`.
    pub motor: String,
    /// `names.hub_joint`.
    pub hub: String,
    /// `topic_hardware.tip_joint`.
    pub tip: String,
}

impl HardwareJoints {
    /// From the configuration's `names.*` and `topic_hardware.tip_joint`.
    pub fn of(cfg: &Config) -> Self {
        Self {
            motor: cfg.names.motor_joint.clone(),
            hub: cfg.names.hub_joint.clone(),
            tip: cfg.topic_hardware.tip_joint.clone(),
        }
    }

    /// The names in the order of the state message: motor, hub, tip.
    pub fn names(&self) -> Vec<String> {
        vec![self.motor.clone(), self.hub.clone(), self.tip.clone()]
    }

    fn known(&self, name: &str) -> bool {
        name == self.motor || name == self.hub || name == self.tip
    }
}

/// The one command a valid command message carries.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum JointCommand {
    /// The motor's `effort`: a torque [N·m], as on `torque_cmd`.
    Effort(f64),
    /// The motor's `velocity`: a speed set-point [rad/s] for the speed servo, as on
    /// `hub_speed_cmd`.
    Velocity(f64),
}

/// A command message refused: nothing of it reaches the loop.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum JointCommandError {
    /// A name that is none of the twin's joints.
    #[error("joint `{joint}` is not one of the twin's joints ({known})")]
    UnknownJoint {
        /// The name given.
        joint: String,
        /// The twin's joints.
        known: String,
    },
    /// A joint named more than once.
    #[error("joint `{joint}` is named {count} times; at most once")]
    Repeated {
        /// The name.
        joint: String,
        /// How often it was named.
        count: usize,
    },
    /// The motor joint is not named.
    #[error("the command does not name the motor joint `{motor}` (names: {names:?})")]
    NoMotorJoint {
        /// `names.motor_joint`.
        motor: String,
        /// The names given.
        names: Vec<String>,
    },
    /// Position commands: the motor takes effort or velocity only.
    #[error(
        "position commands are not taken (the motor joint has effort and velocity command \
         interfaces only), got {len} positions"
    )]
    Position {
        /// Number of positions given.
        len: usize,
    },
    /// An array whose length is neither 1 (the motor's value) nor one per name.
    #[error("{field} must hold 0, 1 (the motor's) or {names} (one per name) values, got {len}")]
    Length {
        /// `effort` or `velocity`.
        field: &'static str,
        /// Its length.
        len: usize,
        /// Number of names.
        names: usize,
    },
    /// A value for a state-only joint (the hub or the tip).
    #[error("joint `{joint}` is state-only: its {field} must be NaN (unset), got {value}")]
    StateOnly {
        /// The joint.
        joint: String,
        /// `effort` or `velocity`.
        field: &'static str,
        /// The value given.
        value: f64,
    },
    /// The motor's command is NaN or ±inf.
    #[error("{field} of `{joint}` must be finite, got {value}")]
    NonFinite {
        /// The motor joint.
        joint: String,
        /// `effort` or `velocity`.
        field: &'static str,
        /// The value given.
        value: f64,
    },
    /// Both an effort and a velocity for the motor.
    #[error(
        "both effort ({effort}) and velocity ({velocity}) given for `{joint}`; one command \
         interface at a time (leave the other empty or NaN)"
    )]
    Both {
        /// The motor joint.
        joint: String,
        /// The effort given.
        effort: f64,
        /// The velocity given.
        velocity: f64,
    },
    /// Neither an effort nor a velocity for the motor.
    #[error("no effort and no velocity given for `{joint}`")]
    NoCommand {
        /// The motor joint.
        joint: String,
    },
    /// Stamped before the last command taken: delivered out of order.
    #[error(
        "stamped {stamp_s} s, before the last command taken ({last_s} s): an older command \
         delivered late"
    )]
    Stale {
        /// The message's stamp \[s\].
        stamp_s: f64,
        /// The stamp of the last command taken \[s\].
        last_s: f64,
    },
}

/// The stamp of the last command taken: the interface stamps each command with its clock's
/// now, so a message stamped before it is an older command that arrived late (a reliable
/// repair behind a newer sample), and applying it would undo the newer one.
#[derive(Debug, Default, Clone, Copy, PartialEq)]
pub struct CommandOrder {
    last: Option<(i32, u32)>,
}

impl CommandOrder {
    /// Checks `msg`'s stamp against the last command taken, then reads it
    /// ([`parse_command`]); the stamp of a command taken becomes the last.
    ///
    /// # Errors
    /// [`JointCommandError::Stale`] for a stamp before the last command taken, else the
    /// errors of [`parse_command`].
    pub fn take(
        &mut self,
        msg: &JointState,
        joints: &HardwareJoints,
    ) -> Result<JointCommand, JointCommandError> {
        let stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec);
        let seconds = |(s, ns): (i32, u32)| f64::from(s) + f64::from(ns) * 1e-9;
        if let Some(last) = self.last
            && stamp < last
        {
            return Err(JointCommandError::Stale {
                stamp_s: seconds(stamp),
                last_s: seconds(last),
            });
        }
        let command = parse_command(msg, joints)?;
        self.last = Some(stamp);
        Ok(command)
    }
}

/// The motor's value in `values` (`field` of a message naming `names`; the motor at index
/// `motor`): `None` when the array is empty.
fn motor_value(
    values: &[f64],
    field: &'static str,
    names: &[String],
    motor: usize,
) -> Result<Option<f64>, JointCommandError> {
    if values.is_empty() {
        return Ok(None);
    }
    if values.len() == names.len() {
        for (j, (name, v)) in names.iter().zip(values).enumerate() {
            if j != motor && !v.is_nan() {
                return Err(JointCommandError::StateOnly {
                    joint: name.clone(),
                    field,
                    value: *v,
                });
            }
        }
        return Ok(Some(values[motor]));
    }
    if values.len() == 1 {
        return Ok(Some(values[0]));
    }
    Err(JointCommandError::Length {
        field,
        len: values.len(),
        names: names.len(),
    })
}

/// Reads a command message of the topic hardware interface into the motor's command.
///
/// # Errors
/// [`JointCommandError`]: an unknown or repeated joint, no motor joint, a position command,
/// arrays that match neither form, a value for a state-only joint, a non-finite command, both
/// an effort and a velocity, or neither.
pub fn parse_command(
    msg: &JointState,
    joints: &HardwareJoints,
) -> Result<JointCommand, JointCommandError> {
    for name in &msg.name {
        if !joints.known(name) {
            return Err(JointCommandError::UnknownJoint {
                joint: name.clone(),
                known: joints.names().join(", "),
            });
        }
        let count = msg.name.iter().filter(|n| *n == name).count();
        if count > 1 {
            return Err(JointCommandError::Repeated {
                joint: name.clone(),
                count,
            });
        }
    }
    let Some(motor) = msg.name.iter().position(|n| *n == joints.motor) else {
        return Err(JointCommandError::NoMotorJoint {
            motor: joints.motor.clone(),
            names: msg.name.clone(),
        });
    };
    if !msg.position.is_empty() {
        return Err(JointCommandError::Position {
            len: msg.position.len(),
        });
    }
    let effort = motor_value(&msg.effort, "effort", &msg.name, motor)?;
    let velocity = motor_value(&msg.velocity, "velocity", &msg.name, motor)?;
    let non_finite = |field, value| JointCommandError::NonFinite {
        joint: joints.motor.clone(),
        field,
        value,
    };
    // NaN is an unset command interface; ±inf is a value, and refused.
    let set = |v: Option<f64>| v.filter(|x| !x.is_nan());
    match (set(effort), set(velocity)) {
        (Some(e), Some(v)) => {
            if !e.is_finite() {
                Err(non_finite("effort", e))
            } else if !v.is_finite() {
                Err(non_finite("velocity", v))
            } else {
                Err(JointCommandError::Both {
                    joint: joints.motor.clone(),
                    effort: e,
                    velocity: v,
                })
            }
        }
        (Some(e), None) if e.is_finite() => Ok(JointCommand::Effort(e)),
        (Some(e), None) => Err(non_finite("effort", e)),
        (None, Some(v)) if v.is_finite() => Ok(JointCommand::Velocity(v)),
        (None, Some(v)) => Err(non_finite("velocity", v)),
        (None, None) => match (effort, velocity) {
            (Some(e), _) => Err(non_finite("effort", e)),
            (None, Some(v)) => Err(non_finite("velocity", v)),
            (None, None) => Err(JointCommandError::NoCommand {
                joint: joints.motor.clone(),
            }),
        },
    }
}

/// Follows the command topic `topic`: an effort is a torque held until the next command or
/// the deadman (as on `torque_cmd`), a velocity a set-point of the speed servo (as on
/// `hub_speed_cmd`); a message stamped before the last command taken is dropped
/// ([`CommandOrder`]); a refused message is counted (non-finite commands with the other
/// non-finite commands, the rest as `rejected_joint_command`) and logged at most once a
/// second.
pub(crate) async fn follow_commands<M>(
    sub: Subscription<JointState>,
    c: Arc<Commands<M>>,
    joints: HardwareJoints,
    topic: String,
) {
    let mut order = CommandOrder::default();
    each_message(sub, &topic, |m| match order.take(&m, &joints) {
        Ok(JointCommand::Effort(tau)) => {
            let _ = c.torque(&topic, tau, Hold::UntilTimeout);
        }
        Ok(JointCommand::Velocity(speed)) => c.speed(speed),
        Err(e) => {
            let counter = match e {
                JointCommandError::NonFinite { .. } => &c.stats.rejected_non_finite,
                _ => &c.stats.rejected_joint,
            };
            counter.fetch_add(1, Ordering::Relaxed);
            if c.log.ready() {
                log::warn!("{topic}: command rejected: {e}");
            }
        }
    })
    .await;
}

#[cfg(test)]
mod tests {
    use super::*;

    fn joints() -> HardwareJoints {
        HardwareJoints::of(&Config::default())
    }

    fn msg(name: &[&str], position: &[f64], velocity: &[f64], effort: &[f64]) -> JointState {
        JointState {
            name: name.iter().map(|s| s.to_string()).collect(),
            position: position.to_vec(),
            velocity: velocity.to_vec(),
            effort: effort.to_vec(),
            ..JointState::default()
        }
    }

    const ALL: [&str; 3] = ["motor_joint", "hub_joint", "tip_joint"];

    #[test]
    fn the_interfaces_packed_form_and_the_full_form_give_the_motors_command() {
        let j = joints();
        // What JointStateTopicSystem::write() sends for the example's block: every joint
        // named, one effort (the motor's, the only effort command interface).
        let packed = parse_command(&msg(&ALL, &[], &[], &[0.25]), &j);
        assert_eq!(packed, Ok(JointCommand::Effort(0.25)));
        let alone = parse_command(&msg(&["motor_joint"], &[], &[-1.5], &[]), &j);
        assert_eq!(alone, Ok(JointCommand::Velocity(-1.5)));
        // One value per name, the motor's at its name's place; the state-only joints' unset.
        let full = msg(&["hub_joint", "motor_joint"], &[], &[], &[f64::NAN, 0.5]);
        assert_eq!(parse_command(&full, &j), Ok(JointCommand::Effort(0.5)));
        // A motor with both interfaces, one claimed: the unclaimed one holds NaN.
        let claimed = msg(&ALL, &[], &[0.75], &[f64::NAN]);
        assert_eq!(
            parse_command(&claimed, &j),
            Ok(JointCommand::Velocity(0.75))
        );
    }

    #[test]
    fn bad_command_messages_are_refused_with_the_reason() {
        let j = joints();
        let err = |m: JointState| parse_command(&m, &j).unwrap_err();
        let e = err(msg(&["motor_joint", "elbow"], &[], &[], &[0.1]));
        assert!(
            matches!(&e, JointCommandError::UnknownJoint { joint, .. } if joint == "elbow"),
            "{e}"
        );
        let text = e.to_string();
        assert!(
            text.contains("elbow") && text.contains("motor_joint, hub_joint, tip_joint"),
            "{text}"
        );
        assert!(matches!(
            err(msg(&["motor_joint", "motor_joint"], &[], &[], &[0.1])),
            JointCommandError::Repeated { count: 2, .. }
        ));
        assert!(matches!(
            err(msg(&["hub_joint"], &[], &[], &[0.1])),
            JointCommandError::NoMotorJoint { .. }
        ));
        assert!(matches!(
            err(msg(&ALL, &[0.5], &[], &[])),
            JointCommandError::Position { len: 1 }
        ));
        assert!(matches!(
            err(msg(&ALL, &[], &[], &[0.1, 0.2])),
            JointCommandError::Length {
                field: "effort",
                len: 2,
                names: 3
            }
        ));
        let e = err(msg(&ALL, &[], &[], &[0.1, 0.2, f64::NAN]));
        assert!(
            matches!(&e, JointCommandError::StateOnly { joint, field: "effort", .. } if joint == "hub_joint"),
            "{e}"
        );
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let e = err(msg(&ALL, &[], &[], &[bad]));
            assert!(
                matches!(
                    e,
                    JointCommandError::NonFinite {
                        field: "effort",
                        ..
                    }
                ),
                "{bad}: {e}"
            );
        }
        assert!(matches!(
            err(msg(&ALL, &[], &[f64::NAN], &[f64::NAN])),
            JointCommandError::NonFinite { .. }
        ));
        assert!(matches!(
            err(msg(&ALL, &[], &[f64::INFINITY], &[f64::NAN])),
            JointCommandError::NonFinite {
                field: "velocity",
                ..
            }
        ));
        assert!(matches!(
            err(msg(&ALL, &[], &[1.0], &[0.1])),
            JointCommandError::Both { .. }
        ));
        assert!(matches!(
            err(msg(&ALL, &[], &[], &[])),
            JointCommandError::NoCommand { .. }
        ));
        let text = err(msg(&ALL, &[], &[], &[f64::NAN])).to_string();
        assert!(text.contains("effort") && text.contains("NaN"), "{text}");
    }

    #[test]
    fn the_tip_joint_and_the_two_topics_must_be_distinct() {
        let mut cfg = Config::default();
        cfg.topic_hardware.enabled = true;
        cfg.validate().unwrap();
        cfg.topic_hardware.tip_joint = "hub_joint".into();
        let e = cfg.validate().unwrap_err().to_string();
        assert!(
            e.contains("topic_hardware.tip_joint") && e.contains("names.hub_joint (hub_joint)"),
            "{e}"
        );
        cfg.topic_hardware.tip_joint = "tip_joint".into();
        cfg.topic_hardware.state_topic = "robot_joint_commands".into();
        let e = cfg.validate().unwrap_err().to_string();
        assert!(
            e.contains("topic_hardware.state_topic") && e.contains("robot_joint_commands"),
            "{e}"
        );
        // Disabled, the names are not used and not checked against each other.
        cfg.topic_hardware.enabled = false;
        cfg.validate().unwrap();
    }

    #[test]
    fn a_command_stamped_before_the_last_one_taken_is_dropped() {
        let j = joints();
        let at = |sec: i32, nanosec: u32, tau: f64| {
            let mut m = msg(&ALL, &[], &[], &[tau]);
            m.header.stamp.sec = sec;
            m.header.stamp.nanosec = nanosec;
            m
        };
        let mut order = CommandOrder::default();
        assert_eq!(
            order.take(&at(5, 20, 0.1), &j),
            Ok(JointCommand::Effort(0.1))
        );
        let late = order.take(&at(5, 10, 0.2), &j).unwrap_err();
        assert!(matches!(late, JointCommandError::Stale { .. }), "{late}");
        // A refused message does not move the mark; an equal stamp is not older.
        assert!(order.take(&at(6, 0, f64::NAN), &j).is_err());
        assert_eq!(
            order.take(&at(5, 20, 0.3), &j),
            Ok(JointCommand::Effort(0.3))
        );
        assert_eq!(
            order.take(&at(5, 30, 0.4), &j),
            Ok(JointCommand::Effort(0.4))
        );
    }
}
