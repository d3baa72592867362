//! Configuration: the ROS parameter file, its validation and `-p name:=value` overrides.
//!
//! One parameter table ([`PARAMS`]) is the single source of truth for every configurable
//! value: its name (the ROS parameter name), type, unit, allowed range, whether it may change
//! while the node runs, and how it maps onto [`Config`]. The YAML loader, the `-p` parser, the
//! node's declared ROS parameters and the README's parameter table all go through it, so they
//! cannot drift apart.
//!
//! The file format is the ROS 2 parameter file (`sff_twin: ros__parameters: …`, nested maps
//! flattened with `.`), so `ros2 param load` accepts the same file. `config/default.yaml` is
//! embedded in the binary ([`DEFAULT_YAML`]) and must equal [`Config::default`] (a test checks).

mod error;
mod file;
mod param;
mod table;

pub use error::ConfigError;
pub use param::{Live, ParamKind, ParamSpec, ParamValue, Rule};
pub use table::{PARAMS, markdown_table, spec};

use crate::model::{ArmParams, Damping, ServoGains, TwinSettings};
use param::format_f64;

/// The embedded default configuration file, `config/default.yaml`.
pub const DEFAULT_YAML: &str = include_str!("../../config/default.yaml");

/// How simulation time relates to the wall clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClockMode {
    /// Physics paced by the wall clock (times `sim.real_time_factor`).
    Realtime,
    /// As fast as allowed by `sim.real_time_factor` (0: as fast as possible), with `/clock`.
    Fast,
}

impl ClockMode {
    /// `"realtime"` or `"fast"`.
    pub fn name(self) -> &'static str {
        match self {
            ClockMode::Realtime => "realtime",
            ClockMode::Fast => "fast",
        }
    }
}

/// Model resolution settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelSettings {
    /// Number of FEM link elements (default `40`, 1 to 400).
    pub elements: usize,
    /// Flexible modes kept by the reduced model and reported by default (default `4`).
    pub modes: usize,
    /// In-plane centrifugal softening in frequency answers (default `false`).
    pub softening: bool,
}

/// Timing of the twin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimSettings {
    /// Physics step rate in Hz (default `1000.0`).
    pub physics_rate_hz: f64,
    /// State publication rate in Hz (default `200.0`, at most the physics rate).
    pub publish_rate_hz: f64,
    /// Clock mode (default `realtime`).
    pub clock_mode: ClockMode,
    /// Simulation seconds per wall second (default `1.0`; 0 in `fast` mode: unthrottled).
    pub real_time_factor: f64,
    /// Publish `/clock` even at 1× real time (default `false`).
    pub publish_clock: bool,
    /// CPU the real-time loop and the middleware's event-loop thread share (default `-1`: not
    /// pinned).
    pub cpu_affinity: i64,
    /// Resident memory in MiB over which the twin reports ERROR and exits (default `512`; 0
    /// disables).
    pub max_rss_mb: f64,
    /// Longest time in s the middleware may deliver none of the twin's own liveliness probes
    /// before `/diagnostics` reports it stalled (default `5.0`; 0 disables).
    pub middleware_stall_s: f64,
    /// Exit when the middleware stalls, so that a supervisor restarts the twin (default
    /// `false`: report only).
    pub middleware_stall_exit: bool,
}

/// Command handling.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandSettings {
    /// Deadman timeout in s: torque back to 0 when no command came for this long (default
    /// `0.5`; 0 disables).
    pub timeout_s: f64,
    /// Torque commands are saturated to ±this, in N·m (default `5.0`).
    pub torque_limit: f64,
    /// Reliable (default) or best-effort command subscriptions.
    pub reliable: bool,
}

/// Names used in published messages.
#[derive(Debug, Clone, PartialEq)]
pub struct Names {
    /// JointState name of the motor (default `motor_joint`).
    pub motor_joint: String,
    /// JointState name of the hub (default `hub_joint`).
    pub hub_joint: String,
    /// Base (inertial) frame id (default `base_link`).
    pub base_frame: String,
    /// Link (hub, tangential) frame id (default `link`).
    pub link_frame: String,
}

/// The `natural_frequencies` topic.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrequencySettings {
    /// Re-publish when the hub speed moved by more than this, in rad/s (default `0.1`).
    pub republish_step: f64,
}

/// How a `--record` file is written: what a crash or a power cut can cost.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordTiming {
    /// A chunk is closed (written, readable after a crash) once its messages span this much
    /// message time or it has been open this long, in s (default `1.0`).
    pub chunk_s: f64,
    /// The file is synced to the disk at least this often, in s (default `1.0`).
    pub sync_s: f64,
}

/// The whole configuration of the twin.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// Physical parameters of the arm.
    pub arm: ArmParams,
    /// Model resolution.
    pub model: ModelSettings,
    /// Optional dissipation.
    pub damping: Damping,
    /// Speed-servo gains.
    pub servo: ServoGains,
    /// Timing.
    pub sim: SimSettings,
    /// Command handling.
    pub command: CommandSettings,
    /// Names in messages.
    pub names: Names,
    /// Frequency topic.
    pub frequencies: FrequencySettings,
    /// `--record` files.
    pub record: RecordTiming,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            arm: ArmParams::default(),
            model: ModelSettings {
                elements: 40,
                modes: 4,
                softening: false,
            },
            damping: Damping::default(),
            servo: ServoGains::default(),
            sim: SimSettings {
                physics_rate_hz: 1000.0,
                publish_rate_hz: 200.0,
                clock_mode: ClockMode::Realtime,
                real_time_factor: 1.0,
                publish_clock: false,
                cpu_affinity: -1,
                max_rss_mb: 512.0,
                middleware_stall_s: 5.0,
                middleware_stall_exit: false,
            },
            command: CommandSettings {
                timeout_s: 0.5,
                torque_limit: 5.0,
                reliable: true,
            },
            names: Names {
                motor_joint: "motor_joint".into(),
                hub_joint: "hub_joint".into(),
                base_frame: "base_link".into(),
                link_frame: "link".into(),
            },
            frequencies: FrequencySettings {
                republish_step: 0.1,
            },
            record: RecordTiming {
                chunk_s: 1.0,
                sync_s: 1.0,
            },
        }
    }
}

impl Config {
    /// Checks the ranges of every value and the relations between them.
    ///
    /// # Errors
    /// [`ConfigError::OutOfRange`] naming the parameter.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for p in PARAMS {
            p.check(p.get(self))?;
        }
        self.arm.validate()?;
        self.damping.validate()?;
        self.servo.validate()?;
        if self.sim.publish_rate_hz > self.sim.physics_rate_hz {
            return Err(ConfigError::OutOfRange {
                name: "sim.publish_rate_hz".into(),
                range: format!(
                    "1.0 to sim.physics_rate_hz ({})",
                    format_f64(self.sim.physics_rate_hz)
                ),
                given: format_f64(self.sim.publish_rate_hz),
            });
        }
        Ok(())
    }

    /// The settings of the twin this configuration describes (the node and `simulate`
    /// build the same twin from it).
    pub fn twin_settings(&self) -> TwinSettings {
        TwinSettings {
            arm: self.arm,
            modes: self.model.modes,
            elements: self.model.elements,
            damping: self.damping,
            servo: self.servo,
            physics_rate_hz: self.sim.physics_rate_hz,
        }
    }
}

#[cfg(test)]
mod tests {
    use serde_norway::Value;

    use super::file::flatten;
    use super::*;

    #[test]
    fn embedded_default_file_is_the_default_and_lists_every_parameter() {
        let parsed = Config::from_yaml(DEFAULT_YAML, "config/default.yaml").unwrap();
        assert_eq!(parsed, Config::default());
        let mut flat = Vec::new();
        let root: Value = serde_norway::from_str(DEFAULT_YAML).unwrap();
        flatten("", &root["sff_twin"]["ros__parameters"], &mut flat).unwrap();
        let names: Vec<&str> = flat.iter().map(|(n, _)| n.as_str()).collect();
        let table: Vec<&str> = PARAMS.iter().map(|p| p.name).collect();
        assert_eq!(
            names, table,
            "config/default.yaml must list every parameter in table order"
        );
    }

    #[test]
    fn to_yaml_round_trips() {
        let mut cfg = Config::default();
        cfg.apply_override("payload.mass:=1.25").unwrap();
        cfg.apply_override("sim.clock_mode:=fast").unwrap();
        let back = Config::from_yaml(&cfg.to_yaml("sff_twin"), "generated").unwrap();
        assert_eq!(back, cfg);
    }

    #[test]
    fn overrides_are_typed_and_checked() {
        let mut cfg = Config::default();
        cfg.apply_override("joint.stiffness:=80").unwrap();
        assert_eq!(cfg.arm.joint_stiffness, 80.0);
        let e = cfg
            .apply_override("link.length:=-1")
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "invalid parameter `link.length`: allowed finite, > 0, got -1.0"
        );
        let e = cfg
            .apply_override("hub.radius:=.nan")
            .unwrap_err()
            .to_string();
        assert!(e.contains("hub.radius") && e.contains("NaN"), "{e}");
        let e = cfg
            .apply_override("model.elements:=0")
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "invalid parameter `model.elements`: allowed 1 to 400, got 0"
        );
        let e = cfg
            .apply_override("model.softening:=maybe")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("model.softening") && e.contains("expected bool"),
            "{e}"
        );
        assert!(matches!(
            cfg.apply_override("no.such:=1"),
            Err(ConfigError::UnknownParameter { .. })
        ));
        assert!(matches!(
            cfg.apply_override("payload.mass=1"),
            Err(ConfigError::MalformedOverride { .. })
        ));
        assert_eq!(
            cfg.arm.link_length, 1.0,
            "a refused override leaves the value alone"
        );
    }

    #[test]
    fn file_overrides_only_what_it_names_and_rejects_unknown_keys() {
        let cfg = Config::from_yaml(
            "sff_twin:\n  ros__parameters:\n    payload:\n      mass: 1.0\n",
            "t",
        )
        .unwrap();
        assert_eq!(cfg.arm.payload_mass, 1.0);
        assert_eq!(cfg.arm.link_length, 1.0);
        let e = Config::from_yaml(
            "sff_twin:\n  ros__parameters:\n    payload:\n      mas: 1.0\n",
            "t",
        )
        .unwrap_err();
        assert_eq!(
            e,
            ConfigError::UnknownParameter {
                name: "payload.mas".into()
            }
        );
        let e = Config::from_yaml(
            "/**:\n  ros__parameters:\n    sim:\n      publish_rate_hz: 2000.0\n",
            "t",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("sim.publish_rate_hz"), "{e}");
    }

    #[test]
    fn live_set_refuses_read_only_and_cross_checks() {
        let mut cfg = Config::default();
        assert!(matches!(
            cfg.set_live("model.modes", ParamValue::Integer(3)),
            Err(ConfigError::ReadOnly { .. })
        ));
        cfg.set_live("payload.mass", ParamValue::Double(2.0))
            .unwrap();
        assert_eq!(cfg.arm.payload_mass, 2.0);
        let before = cfg.clone();
        assert!(
            cfg.set_live("payload.mass", ParamValue::String("heavy".into()))
                .is_err()
        );
        assert!(
            cfg.set_live("payload.mass", ParamValue::Double(f64::INFINITY))
                .is_err()
        );
        assert_eq!(cfg, before);
    }

    #[test]
    fn readme_parameter_table_is_the_generated_one() {
        let readme = include_str!("../../README.md");
        assert!(
            readme.contains(&markdown_table()),
            "README.md's parameter table is out of date; paste config::markdown_table():\n{}",
            markdown_table()
        );
    }

    #[test]
    fn every_default_passes_its_own_rule() {
        let cfg = Config::default();
        for p in PARAMS {
            assert!(p.check(p.get(&cfg)).is_ok(), "{}", p.name);
        }
    }
}
