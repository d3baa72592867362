//! The physical parameters a fit can estimate, by their configuration names (`PARAMS`), with
//! the scaled coordinate the solver moves them in.
//!
//! A parameter whose range is `> 0` is fitted in `log p` (a relative step, never reaching the
//! bound); one whose range is `>= 0` (dampings, the payload) in `p / s`, `s` its start value or
//! a typical magnitude if it starts at 0, with the bound `p >= 0` kept by projection.

use super::IdentifyError;
use crate::config::{PARAMS, Rule};
use crate::model::TwinSettings;

/// One fittable parameter: its name and where it lives in [`TwinSettings`].
#[derive(Clone, Copy)]
pub struct Parameter {
    /// The configuration name, e.g. `joint.stiffness`.
    pub name: &'static str,
    /// The scale of the linear coordinate when the parameter starts at 0.
    typical: f64,
    get: fn(&TwinSettings) -> f64,
    set: fn(&mut TwinSettings, f64),
}

impl std::fmt::Debug for Parameter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Parameter")
            .field("name", &self.name)
            .finish_non_exhaustive()
    }
}

macro_rules! parameter {
    ($name:literal, $typical:expr, $($field:ident).+) => {
        Parameter {
            name: $name,
            typical: $typical,
            get: |s| s.$($field).+,
            set: |s, v| s.$($field).+ = v,
        }
    };
}

/// Every numeric physical parameter of the arm, by its configuration name.
pub static FITTABLE: &[Parameter] = &[
    parameter!("link.length", 1.0, arm.link_length),
    parameter!("link.flexural_rigidity", 1.0, arm.flexural_rigidity),
    parameter!("link.mass_per_length", 0.1, arm.mass_per_length),
    parameter!("link.damping_ratio", 0.01, damping.link_damping_ratio),
    parameter!("hub.radius", 0.01, arm.hub_radius),
    parameter!("hub.inertia", 1e-3, arm.hub_inertia),
    parameter!("motor.inertia", 1e-2, arm.motor_inertia),
    parameter!("motor.friction", 1e-3, damping.motor_friction),
    parameter!("joint.stiffness", 10.0, arm.joint_stiffness),
    parameter!("joint.damping", 1e-2, damping.joint_damping),
    parameter!("payload.mass", 0.1, arm.payload_mass),
    parameter!("payload.inertia", 1e-4, arm.payload_inertia),
];

/// How the solver moves a parameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Scaling {
    /// `x = ln p`.
    Log,
    /// `x = p / scale`.
    Linear {
        /// The scale `s`.
        scale: f64,
    },
}

impl Parameter {
    /// The parameter of that configuration name.
    ///
    /// # Errors
    /// [`IdentifyError::UnknownParameter`] listing the fittable names.
    pub fn named(name: &str) -> Result<&'static Parameter, IdentifyError> {
        FITTABLE
            .iter()
            .find(|p| p.name == name)
            .ok_or_else(|| IdentifyError::UnknownParameter {
                given: name.to_string(),
                allowed: FITTABLE
                    .iter()
                    .map(|p| p.name)
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    /// Its value in `settings`.
    pub fn get(&self, settings: &TwinSettings) -> f64 {
        (self.get)(settings)
    }

    /// Sets its value in `settings` (unchecked; [`Parameter::bounds`] gives the range).
    pub fn set(&self, settings: &mut TwinSettings, value: f64) {
        (self.set)(settings, value)
    }

    /// The allowed range `(lower, upper, lower_open)` from `PARAMS`.
    pub fn bounds(&self) -> (f64, f64, bool) {
        let spec = PARAMS
            .iter()
            .find(|p| p.name == self.name)
            .expect("every fittable parameter is in PARAMS");
        match spec.rule {
            Rule::Positive => (0.0, f64::INFINITY, true),
            Rule::NonNegative => (0.0, f64::INFINITY, false),
            Rule::Within(a, b) => (a, b, false),
            other => unreachable!("{}: not a double range: {other:?}", self.name),
        }
    }

    /// The range in words, as `PARAMS` states it.
    pub fn range_text(&self) -> String {
        let (lo, hi, open) = self.bounds();
        match (open, hi.is_finite()) {
            (true, false) => format!("> {lo}"),
            (false, false) => format!(">= {lo}"),
            _ => format!("{lo} to {hi}"),
        }
    }

    /// The scaled coordinate for a fit that starts at `start`.
    pub(crate) fn scaling(&self, start: f64) -> Scaling {
        let (lo, _, open) = self.bounds();
        if open && lo == 0.0 && start > 0.0 {
            Scaling::Log
        } else {
            Scaling::Linear {
                scale: if start != 0.0 {
                    start.abs()
                } else {
                    self.typical
                },
            }
        }
    }
}

impl Scaling {
    /// `x` from `p`.
    pub(crate) fn to_x(self, p: f64) -> f64 {
        match self {
            Scaling::Log => p.ln(),
            Scaling::Linear { scale } => p / scale,
        }
    }

    /// `p` from `x`.
    pub(crate) fn to_p(self, x: f64) -> f64 {
        match self {
            Scaling::Log => x.exp(),
            Scaling::Linear { scale } => x * scale,
        }
    }

    /// `dp/dx` at `x`.
    pub(crate) fn dp_dx(self, x: f64) -> f64 {
        match self {
            Scaling::Log => x.exp(),
            Scaling::Linear { scale } => scale,
        }
    }

    /// The bounds on `x` for the range `[lo, hi]` of `p`.
    pub(crate) fn x_bounds(self, lo: f64, hi: f64) -> (f64, f64) {
        match self {
            Scaling::Log => (if lo > 0.0 { lo.ln() } else { f64::NEG_INFINITY }, hi.ln()),
            Scaling::Linear { scale } => (lo / scale, hi / scale),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    #[test]
    fn every_fittable_name_reads_and_writes_the_configured_value() {
        let cfg = Config::default();
        for p in FITTABLE {
            let spec = crate::config::spec(p.name).unwrap();
            let mut settings = cfg.twin_settings();
            let want = match spec.get(&cfg) {
                crate::config::ParamValue::Double(x) => x,
                other => panic!("{}: {other:?}", p.name),
            };
            assert_eq!(p.get(&settings), want, "{}", p.name);
            p.set(&mut settings, want * 1.5 + 0.25);
            let mut cfg2 = cfg.clone();
            cfg2.set_value(p.name, crate::config::ParamValue::Double(want * 1.5 + 0.25))
                .unwrap();
            assert_eq!(settings, cfg2.twin_settings(), "{}", p.name);
        }
        assert!(
            Parameter::named("joint.stifness")
                .unwrap_err()
                .to_string()
                .contains("joint.stiffness")
        );
    }

    #[test]
    fn scalings_round_trip_and_follow_the_ranges() {
        let k = Parameter::named("joint.stiffness").unwrap();
        assert_eq!(k.scaling(50.0), Scaling::Log);
        let z = Parameter::named("link.damping_ratio").unwrap();
        assert_eq!(z.scaling(0.0), Scaling::Linear { scale: 0.01 });
        for s in [Scaling::Log, Scaling::Linear { scale: 0.3 }] {
            let x = s.to_x(2.5);
            assert!((s.to_p(x) - 2.5).abs() < 1e-14);
            let h = 1e-6;
            let fd = (s.to_p(x + h) - s.to_p(x - h)) / (2.0 * h);
            assert!((fd - s.dp_dx(x)).abs() < 1e-8);
        }
        assert_eq!(z.bounds(), (0.0, f64::INFINITY, false));
    }
}
