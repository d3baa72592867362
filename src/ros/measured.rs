//! Shadow mode's inputs: the real arm's measurements, read from `measured/joint_states`
//! (`sensor_msgs/JointState`: the encoders, by the joint names `names.motor_joint` and
//! `names.hub_joint`) and `measured/sensors` (`sff_twin_msgs/Sensors`: the root strain gauge
//! and the tip accelerometer), turned into [`Measurement`]s of the sensors `shadow.sensors`
//! names, stamped with their header's stamp (exact, in ns: [`Stamped`]), and handed to the
//! loop's inbox without waiting.
//!
//! Nothing is judged here but whether a message carries any sensor used: a non-finite reading
//! or stamp, a repeat or a measurement out of order is refused by the filter, which counts it
//! and changes nothing ([`ShadowStats`]).

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::sync::mpsc::TrySendError;

use ros2_client::Subscription;

use crate::config::Config;
use crate::model::Sensor;
use crate::model::estimator::{Channel, Measurement};
use crate::ros::commands::each_message;
use crate::ros::msgs::{JointState, Sensors};
use crate::ros::rt::shadow::{Inbox, ShadowStats, Stamped};

/// What the subscriptions need: where to hand the measurements and which to read.
#[derive(Debug)]
pub(crate) struct MeasuredInputs {
    inbox: Inbox,
    stats: Arc<ShadowStats>,
    motor_joint: String,
    hub_joint: String,
    used: [bool; 4],
}

impl MeasuredInputs {
    /// For the configuration's `shadow.sensors` and `names.*`.
    pub(crate) fn new(cfg: &Config, inbox: Inbox, stats: Arc<ShadowStats>) -> Self {
        Self {
            inbox,
            stats,
            motor_joint: cfg.names.motor_joint.clone(),
            hub_joint: cfg.names.hub_joint.clone(),
            used: Sensor::ALL.map(|s| cfg.shadow.sensors.contains(&s)),
        }
    }

    fn uses(&self, sensor: Sensor) -> bool {
        self.used[sensor as usize]
    }

    /// The encoder readings of a joint state, `None` when it has none of those used.
    pub(crate) fn read_joint_state(&self, m: &JointState) -> Option<Stamped> {
        // The shadow puts the stamp on the filter's time base.
        let mut out = Measurement::new(0.0);
        for (sensor, channel, name) in [
            (Sensor::MotorAngle, Channel::MotorAngle, &self.motor_joint),
            (Sensor::HubAngle, Channel::HubAngle, &self.hub_joint),
        ] {
            if !self.uses(sensor) {
                continue;
            }
            let position = m
                .name
                .iter()
                .position(|n| n == name)
                .and_then(|i| m.position.get(i));
            if let Some(&p) = position {
                out = out.with(channel, p);
            }
        }
        (!out.is_empty()).then_some(Stamped {
            stamp_ns: m.header.stamp.as_nanos(),
            readings: out,
        })
    }

    /// The strain gauge's and the accelerometer's readings of a sensors message, `None` when
    /// neither is used.
    pub(crate) fn read_sensors(&self, m: &Sensors) -> Option<Stamped> {
        let mut out = Measurement::new(0.0);
        if self.uses(Sensor::RootMoment) {
            out = out.with(Channel::RootMoment, m.root_moment);
        }
        if self.uses(Sensor::TipAcceleration) {
            out = out
                .with(
                    Channel::TipAccelerationTangential,
                    m.tip_acceleration_tangential,
                )
                .with(Channel::TipAccelerationNormal, m.tip_acceleration_normal);
        }
        (!out.is_empty()).then_some(Stamped {
            stamp_ns: m.header.stamp.as_nanos(),
            readings: out,
        })
    }

    /// Counts a message and hands its measurement, if any, to the loop.
    fn hand_over(&self, m: Option<Stamped>) {
        self.stats.received.fetch_add(1, Ordering::Relaxed);
        let Some(m) = m else {
            self.stats.unusable.fetch_add(1, Ordering::Relaxed);
            return;
        };
        match self.inbox.try_send(m) {
            Ok(()) | Err(TrySendError::Disconnected(_)) => {}
            Err(TrySendError::Full(_)) => {
                self.stats.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

/// Follows `measured/joint_states`.
pub(crate) async fn follow_joint_states(sub: Subscription<JointState>, i: Arc<MeasuredInputs>) {
    each_message(sub, "measured/joint_states", |m| {
        i.hand_over(i.read_joint_state(&m));
    })
    .await;
}

/// Follows `measured/sensors`.
pub(crate) async fn follow_sensors(sub: Subscription<Sensors>, i: Arc<MeasuredInputs>) {
    each_message(sub, "measured/sensors", |m| i.hand_over(i.read_sensors(&m))).await;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros::msgs::{Header, Time};
    use std::sync::mpsc::sync_channel;

    #[test]
    fn joint_states_are_read_by_name_and_only_the_sensors_used() {
        let (tx, rx) = sync_channel(4);
        let mut cfg = Config::default();
        cfg.shadow.sensors = vec![Sensor::HubAngle, Sensor::RootMoment];
        let i = MeasuredInputs::new(&cfg, tx, Arc::new(ShadowStats::default()));
        let js = JointState {
            header: Header {
                // A driver's stamp: 2026-12-24T00:00:03.005000007Z.
                stamp: Time {
                    sec: 1_798_070_403,
                    nanosec: 5_000_007,
                },
                frame_id: String::new(),
            },
            name: vec!["hub_joint".into(), "motor_joint".into()],
            position: vec![0.25, 0.5],
            velocity: vec![],
            effort: vec![],
        };
        let s = i.read_joint_state(&js).unwrap();
        assert_eq!(s.stamp_ns, 1_798_070_403_005_000_007);
        let m = s.readings;
        assert_eq!(m.values[Channel::HubAngle.index()], Some(0.25));
        assert_eq!(m.values[Channel::MotorAngle.index()], None);
        // No hub joint among the names: nothing to use, counted.
        let other = JointState {
            name: vec!["motor_joint".into()],
            position: vec![0.5],
            ..js.clone()
        };
        assert_eq!(i.read_joint_state(&other), None);
        i.hand_over(i.read_joint_state(&other));
        assert_eq!(i.stats.unusable.load(Ordering::Relaxed), 1);
        let s = Sensors {
            root_moment: 0.1,
            tip_acceleration_normal: 2.0,
            ..Default::default()
        };
        let m = i.read_sensors(&s).unwrap();
        assert_eq!(
            m.readings.channels().collect::<Vec<_>>(),
            vec![Channel::RootMoment]
        );
        i.hand_over(Some(m));
        assert_eq!(rx.try_recv().unwrap(), m);
    }
}
