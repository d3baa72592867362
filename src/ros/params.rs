//! The configuration as ROS parameters: every entry of [`crate::config::PARAMS`] is declared
//! on the node; sets from the parameter services go through [`Config::set_live`] (so they are
//! refused exactly as the CLI refuses them, with the parameter name, the allowed range and the
//! value, and read-only ones with a reason), and an accepted change is handed on as an
//! [`Live`] effect (each parameter's own, in `PARAMS`) for the running twin.

use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::mpsc::{Receiver, Sender, SyncSender, channel};
use std::sync::{Arc, Mutex, MutexGuard};

use ros2_client::{NodeOptions, ParameterValue};

use crate::Error;
use crate::config::{Config, Live, PARAMS, ParamValue, TwinMode, spec};
use crate::ros::commands::send_control;
use crate::ros::rt::os::monotonic_ns;
use crate::ros::rt::protocol::{CommandLimits, Control, Pacing, Plant, Stats};

/// A configuration value as a ROS parameter value.
pub fn to_ros(value: ParamValue) -> ParameterValue {
    match value {
        ParamValue::Bool(b) => ParameterValue::Boolean(b),
        ParamValue::Integer(i) => ParameterValue::Integer(i),
        ParamValue::Double(x) => ParameterValue::Double(x),
        ParamValue::String(s) => ParameterValue::String(s),
    }
}

/// A ROS parameter value as a configuration value.
///
/// # Errors
/// The reason, for arrays and unset values (no configuration value has those types).
pub fn from_ros(name: &str, value: &ParameterValue) -> Result<ParamValue, String> {
    match value {
        ParameterValue::Boolean(b) => Ok(ParamValue::Bool(*b)),
        ParameterValue::Integer(i) => Ok(ParamValue::Integer(*i)),
        ParameterValue::Double(x) => Ok(ParamValue::Double(*x)),
        ParameterValue::String(s) => Ok(ParamValue::String(s.clone())),
        other => Err(format!(
            "invalid parameter `{name}`: expected a single bool, integer, double or string, got \
             {:?}",
            other.to_parameter_type()
        )),
    }
}

/// Every parameter of the table with its value in `cfg`, for `NodeOptions::declare_parameter`.
pub fn declared(cfg: &Config) -> Vec<(&'static str, ParameterValue)> {
    PARAMS
        .iter()
        .map(|p| (p.name, to_ros(p.get(cfg))))
        .collect()
}

/// Called with each accepted change and the configuration after it.
pub type EffectSink = dyn Fn(Live, &Config) + Send + Sync;

/// The running configuration, shared by the parameter callbacks and the node's tasks.
pub struct LiveConfig {
    cfg: Mutex<Config>,
    on_change: Box<EffectSink>,
}

impl std::fmt::Debug for LiveConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveConfig")
            .field("cfg", &self.cfg)
            .finish_non_exhaustive()
    }
}

impl LiveConfig {
    /// Wraps `cfg`; `on_change` runs after every accepted change (outside the lock).
    pub fn new(cfg: Config, on_change: Box<EffectSink>) -> Arc<Self> {
        Arc::new(Self {
            cfg: Mutex::new(cfg),
            on_change,
        })
    }

    fn lock(&self) -> MutexGuard<'_, Config> {
        // A panic while holding the lock cannot leave a half-applied value: every change is
        // built on a clone and committed with one assignment.
        self.cfg.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// A copy of the current configuration.
    pub fn snapshot(&self) -> Config {
        self.lock().clone()
    }

    /// `Ok(None)` when `value` is what `name` already holds (declaring a parameter re-sets
    /// its own value, also for read-only ones), `Ok(Some(next))` with the configuration it
    /// would give, or the reason it is refused.
    fn proposal(&self, name: &str, value: &ParameterValue) -> Result<Option<Config>, String> {
        let value = from_ros(name, value)?;
        let spec = spec(name).map_err(|e| e.to_string())?;
        let current = self.lock().clone();
        if let Ok(v) = spec.check(value.clone())
            && v == spec.get(&current)
        {
            return Ok(None);
        }
        let mut next = current;
        next.set_live(name, value).map_err(|e| e.to_string())?;
        Ok(Some(next))
    }

    /// The parameter validator: whether `name` may take `value` now.
    ///
    /// # Errors
    /// The reason (unknown, read-only, wrong type, out of range, inconsistent with another
    /// value), naming the parameter, the allowed range and the value.
    pub fn validate(&self, name: &str, value: &ParameterValue) -> Result<(), String> {
        self.proposal(name, value).map(|_| ())
    }

    /// The parameter set action: commits the change and hands on its [`Live`] effect.
    ///
    /// # Errors
    /// As [`LiveConfig::validate`].
    pub fn apply(&self, name: &str, value: &ParameterValue) -> Result<(), String> {
        let Some(next) = self.proposal(name, value)? else {
            return Ok(());
        };
        let live = spec(name).map_err(|e| e.to_string())?.live;
        *self.lock() = next.clone();
        log::info!("parameter {name} set to {value:?}");
        (self.on_change)(live, &next);
        Ok(())
    }
}

/// The running configuration for `cfg`: each accepted change goes to the loop through `ctl`,
/// or, for a payload change, to a rebuild thread that prepares the new model off the loop.
///
/// # Errors
/// [`Error::Io`] when the rebuild thread cannot be started.
pub(crate) fn start_live<P: Plant>(
    cfg: &Config,
    ctl: &SyncSender<Control<P::Model>>,
) -> crate::Result<Arc<LiveConfig>> {
    let (rebuild_tx, rebuild_rx) = channel::<Config>();
    let live = {
        let ctl = ctl.clone();
        let rebuild = Mutex::new(rebuild_tx);
        LiveConfig::new(
            cfg.clone(),
            Box::new(move |effect, cfg| {
                let rebuild = rebuild.lock().unwrap_or_else(|e| e.into_inner());
                dispatch(effect, cfg, &ctl, &rebuild);
            }),
        )
    };
    let ctl = ctl.clone();
    std::thread::Builder::new()
        .name("sff_twin-rebuild".into())
        .spawn(move || rebuild_worker::<P>(rebuild_rx, ctl))
        .map_err(|source| Error::Io {
            path: PathBuf::from("<rebuild thread>"),
            source,
        })?;
    Ok(live)
}

/// Pushes an accepted parameter change to where it takes effect.
fn dispatch<M>(effect: Live, cfg: &Config, ctl: &SyncSender<Control<M>>, rebuild: &Sender<Config>) {
    // The shadow's filter holds the damping and the sensors' noise in its transition and
    // update: a change of either rebuilds it, as a payload change does.
    let rebuilds = match effect {
        Live::Payload => true,
        Live::Damping | Live::Sensors => cfg.mode == TwinMode::Shadow,
        _ => false,
    };
    let control = match effect {
        _ if rebuilds => {
            if rebuild.send(cfg.clone()).is_err() {
                log::error!("model rebuild worker is gone; the change is not applied");
            }
            return;
        }
        Live::Damping => Control::Damping(cfg.damping),
        Live::Servo => Control::Servo(cfg.servo),
        Live::Limits => Control::Limits(CommandLimits::of(cfg)),
        Live::Pacing => Control::Pacing(Pacing::of(cfg)),
        Live::Sensors => Control::Sensors(cfg.sensor_specs()),
        // Refused while running, or read where it is used (a payload change always rebuilds).
        Live::ReadOnly | Live::ReadWhereUsed | Live::Payload => return,
    };
    send_control(ctl, control);
}

/// Builds each replacement model off the loop thread; only the latest request counts.
fn rebuild_worker<P: Plant>(rx: Receiver<Config>, ctl: SyncSender<Control<P::Model>>) {
    while let Ok(mut cfg) = rx.recv() {
        while let Ok(newer) = rx.try_recv() {
            cfg = newer;
        }
        let t0 = monotonic_ns();
        match P::prepare(&cfg) {
            Ok(model) => {
                log::info!(
                    "model rebuilt for payload {} kg, {} kg·m² in {:.1} ms",
                    cfg.arm.payload_mass,
                    cfg.arm.payload_inertia,
                    (monotonic_ns() - t0) as f64 * 1e-6
                );
                if ctl.send(Control::Swap(Box::new(model))).is_err() {
                    return;
                }
            }
            Err(e) => log::error!("model rebuild failed, the previous model stays: {e}"),
        }
    }
}

/// The node's options: rosout, every parameter declared with its value in `cfg`, and every
/// set checked against `live` (refusals counted in `stats`).
pub(crate) fn node_options(
    cfg: &Config,
    live: &Arc<LiveConfig>,
    stats: &Arc<Stats>,
) -> NodeOptions {
    let mut node_options = NodeOptions::new().enable_rosout(true);
    for (name, value) in declared(cfg) {
        node_options = node_options.declare_parameter(name, value);
    }
    let lv = live.clone();
    let la = live.clone();
    let (sv, sa) = (stats.clone(), stats.clone());
    // Every set goes through the validator, which knows every parameter's type and refuses
    // unknown names itself: otherwise the middleware would refuse a wrong type or an unknown
    // name before it, and that refusal could not be counted in /diagnostics.
    node_options
        .allow_undeclared_parameters(true)
        .parameter_validator(Box::new(move |n, v| {
            count_refusal(
                &sv.rejected_parameters,
                declared_type(n, v).and_then(|()| lv.validate(n, v)),
            )
        }))
        .parameter_set_action(Box::new(move |n, v| {
            count_refusal(&sa.rejected_parameters, la.apply(n, v))
        }))
}

/// Refuses a value whose ROS type is not the parameter's declared type (an integer for a
/// double too: the parameter keeps the type it was declared with). Unknown names pass here;
/// the configuration refuses them by name.
fn declared_type(
    name: &str,
    value: &ros2_client::ParameterValue,
) -> std::result::Result<(), String> {
    use crate::config::ParamKind;
    use ros2_client::ParameterValue as V;
    let Ok(spec) = crate::config::spec(name) else {
        return Ok(());
    };
    let same = matches!(
        (spec.kind(), value),
        (ParamKind::Bool, V::Boolean(_))
            | (ParamKind::Integer, V::Integer(_))
            | (ParamKind::Double, V::Double(_))
            | (ParamKind::String, V::String(_))
    );
    if same {
        Ok(())
    } else {
        Err(format!(
            "invalid parameter `{name}`: expected {}, got {value:?}",
            spec.kind().name()
        ))
    }
}

/// Counts `result` in `counter` when it is a refusal, and passes it on.
fn count_refusal<T, E>(
    counter: &std::sync::atomic::AtomicU64,
    result: std::result::Result<T, E>,
) -> std::result::Result<T, E> {
    if result.is_err() {
        counter.fetch_add(1, Ordering::Relaxed);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    fn live() -> (Arc<LiveConfig>, Arc<Mutex<Vec<Live>>>) {
        let seen = Arc::new(Mutex::new(Vec::new()));
        let s2 = seen.clone();
        let cfg = LiveConfig::new(
            Config::default(),
            Box::new(move |e, _| s2.lock().unwrap().push(e)),
        );
        (cfg, seen)
    }

    #[test]
    fn every_table_entry_is_declared_with_its_type() {
        let d = declared(&Config::default());
        assert_eq!(d.len(), PARAMS.len());
        let mass = d.iter().find(|(n, _)| *n == "payload.mass").unwrap();
        // config/default.yaml: payload.mass 0.5 kg.
        assert_eq!(mass.1, ParameterValue::Double(0.5));
        let elements = d.iter().find(|(n, _)| *n == "model.elements").unwrap();
        assert_eq!(elements.1, ParameterValue::Integer(40));
    }

    #[test]
    fn live_set_applies_and_reports_its_effect() {
        let (cfg, seen) = live();
        cfg.apply("payload.mass", &ParameterValue::Double(0.8))
            .unwrap();
        assert_eq!(cfg.snapshot().arm.payload_mass, 0.8);
        cfg.apply("command.torque_limit", &ParameterValue::Double(2.0))
            .unwrap();
        // Re-setting the current value is accepted and changes nothing.
        cfg.apply("command.torque_limit", &ParameterValue::Double(2.0))
            .unwrap();
        assert_eq!(*seen.lock().unwrap(), vec![Live::Payload, Live::Limits]);
    }

    #[test]
    fn refusals_carry_the_reason() {
        let (cfg, seen) = live();
        let e = cfg
            .validate("model.elements", &ParameterValue::Integer(10))
            .unwrap_err();
        assert!(
            e.contains("model.elements") && e.contains("read-only"),
            "{e}"
        );
        // Declaring a read-only parameter with its own value is fine.
        cfg.validate("model.elements", &ParameterValue::Integer(40))
            .unwrap();
        let e = cfg
            .validate("payload.mass", &ParameterValue::Double(-1.0))
            .unwrap_err();
        assert!(
            e.contains("payload.mass") && e.contains(">= 0") && e.contains("-1"),
            "{e}"
        );
        let e = cfg
            .validate("payload.mass", &ParameterValue::String("heavy".into()))
            .unwrap_err();
        assert!(e.contains("payload.mass") && e.contains("double"), "{e}");
        let e = cfg
            .validate("payload.mass", &ParameterValue::Double(f64::NAN))
            .unwrap_err();
        assert!(e.contains("NaN"), "{e}");
        let e = cfg
            .validate("payload.mass", &ParameterValue::DoubleArray(vec![1.0]))
            .unwrap_err();
        assert!(e.contains("payload.mass"), "{e}");
        assert!(cfg.apply("no.such", &ParameterValue::Double(1.0)).is_err());
        assert!(seen.lock().unwrap().is_empty());
        assert_eq!(cfg.snapshot(), Config::default());
    }

    #[test]
    fn effects_by_name() {
        let live = |name| spec(name).unwrap().live;
        assert_eq!(live("payload.inertia"), Live::Payload);
        assert_eq!(live("joint.damping"), Live::Damping);
        assert_eq!(live("servo.kp"), Live::Servo);
        assert_eq!(live("command.timeout_s"), Live::Limits);
        assert_eq!(live("sim.real_time_factor"), Live::Pacing);
        assert_eq!(live("sensors.tip_acceleration.noise_std"), Live::Sensors);
        assert_eq!(live("sensors.hub_angle.rate_hz"), Live::ReadOnly);
        assert_eq!(live("frequencies.republish_step"), Live::ReadWhereUsed);
        assert_eq!(live("link.length"), Live::ReadOnly);
    }
}
