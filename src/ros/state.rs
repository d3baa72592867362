//! The state topics: what the loop's outputs become on the wire at each publish instant
//! (`joint_states`, `tip_deflection`, `tip_position`, `sensors` or in shadow mode
//! `estimate`, and `/clock`), and
//! `RosSink`, the loop's [`Sink`] that publishes them (and hands each to the recording, when
//! there is one).
//!
//! The messages are built on the loop thread from the model's [`Outputs`] read in place and
//! the [`Readings`] the simulated sensors report at the same instant; a publication the
//! middleware refuses (its send window full) is counted, never waited for.

use std::sync::Arc;
use std::sync::atomic::Ordering;

use ros2_client::Publisher;

use crate::config::Config;
use crate::model::{Outputs, Readings};
use crate::ros::msgs::{
    self, Clock, Header, JointState, Point, PointStamped, Sensors, Time, TipDeflection,
};
use crate::ros::record::{Stream, Tap};
use crate::ros::rt::protocol::{Sink, Stats};
use crate::ros::rt::shadow::Estimate;

/// The ROS stamp of simulation time `t` \[s\].
pub(crate) fn stamp_of(t: f64) -> Time {
    Time::from_nanos((t * 1e9).round() as i64)
}

/// The names and frames the state messages carry (from `names.*`).
#[derive(Debug, Clone, PartialEq)]
pub struct StateFrames {
    /// `joint_states` names: motor joint, hub joint.
    pub joint_names: Vec<String>,
    /// Frame of `tip_position`.
    pub base_frame: String,
    /// Frame of `tip_deflection` and `sensors`.
    pub link_frame: String,
}

/// The state messages of one publish instant.
#[derive(Debug, Clone, PartialEq)]
pub struct StateMessages {
    /// `joint_states`.
    pub joint_states: JointState,
    /// `tip_deflection`.
    pub tip_deflection: TipDeflection,
    /// `tip_position`.
    pub tip_position: PointStamped,
    /// `sensors`.
    pub sensors: Sensors,
    /// `estimate` (shadow mode).
    pub estimate: Option<msgs::Estimate>,
}

impl StateFrames {
    /// From the configuration's `names.*`.
    pub fn of(cfg: &Config) -> Self {
        Self {
            joint_names: vec![cfg.names.motor_joint.clone(), cfg.names.hub_joint.clone()],
            base_frame: cfg.names.base_frame.clone(),
            link_frame: cfg.names.link_frame.clone(),
        }
    }

    /// The messages the node publishes for `o`, the sensors' readings `sensed` and, in
    /// shadow mode, the estimate's standard deviations and health `e` at the same instant,
    /// stamped with its simulation time (in shadow mode the estimate's stamp, exact in the
    /// measurements' time base).
    pub fn messages(&self, o: &Outputs, sensed: &Readings, e: Option<&Estimate>) -> StateMessages {
        let stamp = e.map_or_else(|| stamp_of(o.time), |e| Time::from_nanos(e.stamp_ns));
        let header = |frame: &str| Header {
            stamp,
            frame_id: frame.to_owned(),
        };
        let tip = Point {
            x: o.tip_position[0],
            y: o.tip_position[1],
            z: 0.0,
        };
        StateMessages {
            joint_states: JointState {
                header: header(""),
                name: self.joint_names.clone(),
                position: vec![o.motor_angle, o.hub_angle],
                velocity: vec![o.motor_speed, o.hub_speed],
                effort: vec![o.torque, o.spring_torque],
            },
            tip_deflection: TipDeflection {
                header: header(&self.link_frame),
                deflection: o.tip_deflection,
                deflection_rate: o.tip_deflection_rate,
                slope: o.tip_slope,
                position: tip,
                modal_coordinates: o.modal.clone(),
            },
            tip_position: PointStamped {
                header: header(&self.base_frame),
                point: tip,
            },
            sensors: Sensors {
                header: header(&self.link_frame),
                motor_angle: sensed.motor_angle,
                hub_angle: sensed.hub_angle,
                root_moment: sensed.root_moment,
                tip_acceleration_tangential: sensed.tip_acceleration[0],
                tip_acceleration_normal: sensed.tip_acceleration[1],
            },
            estimate: e.map(|e| {
                let sd = &e.std;
                msgs::Estimate {
                    header: header(&self.link_frame),
                    motor_angle: o.motor_angle,
                    motor_angle_std: sd.motor_angle,
                    motor_speed: o.motor_speed,
                    motor_speed_std: sd.motor_speed,
                    hub_angle: o.hub_angle,
                    hub_angle_std: sd.hub_angle,
                    hub_speed: o.hub_speed,
                    hub_speed_std: sd.hub_speed,
                    spring_torque: o.spring_torque,
                    spring_torque_std: sd.spring_torque,
                    tip_deflection: o.tip_deflection,
                    tip_deflection_std: sd.tip_deflection,
                    tip_deflection_rate: o.tip_deflection_rate,
                    tip_deflection_rate_std: sd.tip_deflection_rate,
                    tip_slope: o.tip_slope,
                    tip_slope_std: sd.tip_slope,
                    tip_position: tip,
                    tip_position_std: Point {
                        x: sd.tip_position[0],
                        y: sd.tip_position[1],
                        z: 0.0,
                    },
                    modal_coordinates: o.modal.clone(),
                    modal_coordinates_std: sd.modal.clone(),
                    nis: e.nis,
                    nis_degrees_of_freedom: e.nis_degrees_of_freedom,
                    window_nis: e.window_nis,
                    window_nis_bound: e.window_nis_bound,
                    agreement: e.agreement,
                }
            }),
        }
    }
}

impl Sink for RosSink {
    fn publish(&mut self, o: &Outputs, sensed: &Readings, e: Option<&Estimate>, clock: bool) {
        let m = self.frames.messages(o, sensed, e);
        let stamp = m.joint_states.header.stamp;
        self.tee(Stream::JointStates, stamp, &m.joint_states);
        let r = self.joint_states.publish(m.joint_states);
        self.count(r);
        self.tee(Stream::TipDeflection, stamp, &m.tip_deflection);
        let r = self.tip_deflection.publish(m.tip_deflection);
        self.count(r);
        self.tee(Stream::TipPosition, stamp, &m.tip_position);
        let r = self.tip_position.publish(m.tip_position);
        self.count(r);
        if let Some(p) = &self.sensors {
            self.tee(Stream::Sensors, stamp, &m.sensors);
            let r = p.publish(m.sensors);
            self.count(r);
        }
        if let (Some(p), Some(msg)) = (&self.estimate, m.estimate) {
            self.tee(Stream::Estimate, stamp, &msg);
            let r = p.publish(msg);
            self.count(r);
        }
        if clock {
            self.publish_clock(o.time);
        }
    }

    fn publish_clock(&mut self, t: f64) {
        let c = Clock { clock: stamp_of(t) };
        self.tee(Stream::Clock, c.clock, &c);
        let r = self.clock.publish(c);
        self.count(r);
    }
}

/// The loop's publishers.
pub(crate) struct RosSink {
    pub joint_states: Publisher<JointState>,
    pub tip_deflection: Publisher<TipDeflection>,
    pub tip_position: Publisher<PointStamped>,
    /// `sensors` (simulate mode: shadow mode has the arm's own on `measured/sensors`).
    pub sensors: Option<Publisher<Sensors>>,
    /// `estimate` (shadow mode).
    pub estimate: Option<Publisher<msgs::Estimate>>,
    pub clock: Publisher<Clock>,
    pub frames: StateFrames,
    pub stats: Arc<Stats>,
    pub tap: Option<Tap>,
}

impl RosSink {
    fn count<T>(&self, r: std::result::Result<(), T>) {
        if r.is_err() {
            self.stats.publish_failures.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Hands `msg` to the recording, when there is one (never blocks).
    fn tee<M: serde::Serialize>(&self, stream: Stream, stamp: Time, msg: &M) {
        if let Some(tap) = &self.tap {
            tap.record(stream, stamp, msg);
        }
    }
}
