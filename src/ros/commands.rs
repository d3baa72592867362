//! The command path, shared by the command topics and `set_torque`: each command is validated
//! ([`check_torque`], [`check_speed`]: NaN, ±inf and wrong-length arrays are refused and
//! counted), saturated to `command.torque_limit`, and handed to the loop with how long it holds
//! ([`Hold`]). Warnings about refused or saturated commands are logged at most once a second,
//! so a flood of bad commands cannot flood the log.

use std::pin::pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicI64, Ordering};
use std::sync::mpsc::{SyncSender, TrySendError};

use futures::StreamExt;
use ros2_client::Subscription;

use crate::model::Command;
use crate::ros::msgs::{Float64, Float64MultiArray};
use crate::ros::params::LiveConfig;
use crate::ros::rt::os::monotonic_ns;
use crate::ros::rt::protocol::{Control, Hold, Stats};

/// A command refused before it reaches the loop.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Rejected {
    /// NaN or ±inf.
    #[error("{what} must be finite, got {value}")]
    NonFinite {
        /// Which value.
        what: &'static str,
        /// The value given.
        value: f64,
    },
    /// A `Float64MultiArray` command without exactly one element.
    #[error("effort command must have exactly 1 element, got {len}")]
    WrongLength {
        /// Number of elements received.
        len: usize,
    },
}

/// Validates and saturates a torque command: `Ok((τ_applied, saturated))`.
///
/// # Errors
/// [`Rejected::NonFinite`] for NaN / ±inf.
pub fn check_torque(torque: f64, limit: f64) -> Result<(f64, bool), Rejected> {
    if !torque.is_finite() {
        return Err(Rejected::NonFinite {
            what: "torque",
            value: torque,
        });
    }
    let applied = torque.clamp(-limit, limit);
    Ok((applied, applied != torque))
}

/// Validates a hub-speed set-point.
///
/// # Errors
/// [`Rejected::NonFinite`] for NaN / ±inf.
pub fn check_speed(speed: f64) -> Result<f64, Rejected> {
    if speed.is_finite() {
        Ok(speed)
    } else {
        Err(Rejected::NonFinite {
            what: "hub speed",
            value: speed,
        })
    }
}

/// Hands `control` to the loop without waiting: `false` when the channel is full (logged, the
/// request dropped) or the loop is gone.
pub(crate) fn send_control<M>(ctl: &SyncSender<Control<M>>, control: Control<M>) -> bool {
    match ctl.try_send(control) {
        Ok(()) => true,
        Err(TrySendError::Full(_)) => {
            log::error!("real-time loop control channel full; a request was dropped");
            false
        }
        Err(TrySendError::Disconnected(_)) => false,
    }
}

/// At most one log line per second for a recurring event.
#[derive(Debug, Default)]
pub(crate) struct RateLimited {
    last_ns: AtomicI64,
}

impl RateLimited {
    pub(crate) fn ready(&self) -> bool {
        let now = monotonic_ns();
        let last = self.last_ns.load(Ordering::Relaxed);
        (last == 0 || now - last >= 1_000_000_000)
            && self
                .last_ns
                .compare_exchange(last, now, Ordering::Relaxed, Ordering::Relaxed)
                .is_ok()
    }
}

/// The command path shared by the topics and `set_torque`: validation, saturation, counting.
pub(crate) struct Commands<M> {
    pub ctl: SyncSender<Control<M>>,
    pub stats: Arc<Stats>,
    pub live: Arc<LiveConfig>,
    pub log: RateLimited,
}

impl<M> Commands<M> {
    pub(crate) fn reject(&self, source: &str, r: Rejected) {
        let counter = match r {
            Rejected::NonFinite { .. } => &self.stats.rejected_non_finite,
            Rejected::WrongLength { .. } => &self.stats.rejected_length,
        };
        counter.fetch_add(1, Ordering::Relaxed);
        if self.log.ready() {
            log::warn!("{source}: command rejected: {r}");
        }
    }

    /// Validates, saturates and forwards a torque; the applied value, or the reason.
    pub(crate) fn torque(
        &self,
        source: &str,
        torque: f64,
        hold: Hold,
    ) -> std::result::Result<(f64, bool), String> {
        let limit = self.live.snapshot().command.torque_limit;
        match check_torque(torque, limit) {
            Ok((applied, saturated)) => {
                if saturated {
                    self.stats.saturated.fetch_add(1, Ordering::Relaxed);
                    if self.log.ready() {
                        log::warn!(
                            "{source}: torque {torque} N·m saturated to {applied} N·m \
                             (command.torque_limit)"
                        );
                    }
                }
                if send_control(
                    &self.ctl,
                    Control::Command {
                        command: Command::Torque(applied),
                        hold,
                    },
                ) {
                    Ok((applied, saturated))
                } else {
                    Err("the real-time loop is not accepting commands".into())
                }
            }
            Err(r) => {
                self.reject(source, r);
                Err(r.to_string())
            }
        }
    }

    pub(crate) fn speed(&self, speed: f64) {
        match check_speed(speed) {
            Ok(s) => {
                send_control(
                    &self.ctl,
                    Control::Command {
                        command: Command::Speed(s),
                        hold: Hold::UntilTimeout,
                    },
                );
            }
            Err(r) => self.reject("hub_speed_cmd", r),
        }
    }
}

/// Each message of `sub` handed to `on`; a message that cannot be read is logged as `what`.
pub(crate) async fn each_message<T>(sub: Subscription<T>, what: &str, mut on: impl FnMut(T))
where
    T: serde::de::DeserializeOwned + 'static,
{
    let mut s = pin!(sub.async_stream());
    while let Some(r) = s.next().await {
        match r {
            Ok((m, _)) => on(m),
            Err(e) => log::warn!("{what}: {e:?}"),
        }
    }
}

/// Follows `torque_cmd`: each torque held until the next command or the deadman.
pub(crate) async fn follow_torque<M>(sub: Subscription<Float64>, c: Arc<Commands<M>>) {
    each_message(sub, "torque_cmd", |m| {
        let _ = c.torque("torque_cmd", m.data, Hold::UntilTimeout);
    })
    .await;
}

/// Follows `effort_controller/commands` (ros2_control's forward command controller): exactly
/// one element, the torque.
pub(crate) async fn follow_effort<M>(sub: Subscription<Float64MultiArray>, c: Arc<Commands<M>>) {
    each_message(sub, "effort_controller/commands", |m| {
        match m.data.as_slice() {
            [tau] => {
                let _ = c.torque("effort_controller/commands", *tau, Hold::UntilTimeout);
            }
            other => c.reject(
                "effort_controller/commands",
                Rejected::WrongLength { len: other.len() },
            ),
        }
    })
    .await;
}

/// Follows `hub_speed_cmd`: each set-point for the speed servo.
pub(crate) async fn follow_speed<M>(sub: Subscription<Float64>, c: Arc<Commands<M>>) {
    each_message(sub, "hub_speed_cmd", |m| c.speed(m.data)).await;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_commands_are_refused_and_limits_saturate() {
        assert!(matches!(
            check_torque(f64::NAN, 5.0),
            Err(Rejected::NonFinite { .. })
        ));
        assert!(check_torque(f64::INFINITY, 5.0).is_err());
        assert_eq!(check_torque(7.0, 5.0).unwrap(), (5.0, true));
        assert_eq!(check_torque(-0.2, 5.0).unwrap(), (-0.2, false));
        assert!(check_speed(f64::NEG_INFINITY).is_err());
        let msg = check_torque(f64::NAN, 1.0).unwrap_err().to_string();
        assert!(msg.contains("torque") && msg.contains("NaN"), "{msg}");
    }
}
