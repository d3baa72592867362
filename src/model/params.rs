//! Physical parameters of the SFF arm and their validation (MODEL.md §1).

use crate::model::ModelError;

/// Most FEM link elements (`model.elements`) that any part of the model accepts: the FEM
/// frequencies, the reduced model's basis and the full-FEM reference model.
pub const MAX_ELEMENTS: usize = 400;

/// Most flexible modes (`model.modes`) the reduced model keeps and a frequency answer lists.
pub const MAX_MODES: usize = 20;

/// Largest hub speed magnitude `|Ω|` at which frequencies and modes are computed \[rad/s\]
/// (about 95 000 rpm, far beyond any physical arm).
pub const MAX_HUB_SPEED_RAD_S: f64 = 1.0e4;

/// Checks `model.elements` against `1..=`[`MAX_ELEMENTS`].
pub(crate) fn check_elements(elements: usize) -> Result<(), ModelError> {
    if (1..=MAX_ELEMENTS).contains(&elements) {
        Ok(())
    } else {
        Err(ModelError::InvalidParameter {
            name: "model.elements",
            range: "integer in 1..=400",
            value: elements as f64,
        })
    }
}

/// Checks a hub speed `Ω` is finite with `|Ω| ≤` [`MAX_HUB_SPEED_RAD_S`].
pub(crate) fn check_hub_speed(hub_speed_rad_s: f64) -> Result<(), ModelError> {
    if hub_speed_rad_s.is_finite() && hub_speed_rad_s.abs() <= MAX_HUB_SPEED_RAD_S {
        Ok(())
    } else {
        Err(ModelError::InvalidParameter {
            name: "hub_speed",
            range: "finite, -10000 to 10000 rad/s",
            value: hub_speed_rad_s,
        })
    }
}

/// Physical description of the single flexible-link, flexible-joint arm (SI units).
///
/// Symbols follow MODEL.md §1. Build one with [`ArmParams::default`] (the project's default
/// arm: a 1 m × 40 mm × 3 mm aluminium strip on a small geared motor) and call
/// [`ArmParams::validate`] before use.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmParams {
    /// Link length `L` in m (default `1.0`).
    pub link_length: f64,
    /// Flexural rigidity `EI` in N·m² (default `6.21`).
    pub flexural_rigidity: f64,
    /// Mass per unit length `ρ` in kg/m (default `0.324`).
    pub mass_per_length: f64,
    /// Hub radius `R` in m (default `0.05`).
    pub hub_radius: f64,
    /// Hub inertia `Jh` in kg·m² (default `2.0e-3`).
    pub hub_inertia: f64,
    /// Motor rotor inertia `Jm` in kg·m² (default `1.6e-2`).
    pub motor_inertia: f64,
    /// Joint (torsional spring) stiffness `k` in N·m/rad (default `50.0`).
    pub joint_stiffness: f64,
    /// Payload mass `mp` in kg (default `0.5`).
    pub payload_mass: f64,
    /// Payload inertia about the tip `Jp` in kg·m² (default `5.0e-4`).
    pub payload_inertia: f64,
}

impl Default for ArmParams {
    fn default() -> Self {
        Self {
            link_length: 1.0,
            flexural_rigidity: 6.21,
            mass_per_length: 0.324,
            hub_radius: 0.05,
            hub_inertia: 2.0e-3,
            motor_inertia: 1.6e-2,
            joint_stiffness: 50.0,
            payload_mass: 0.5,
            payload_inertia: 5.0e-4,
        }
    }
}

/// Checks that `value` is finite and `> 0`, naming `field` otherwise.
pub(crate) fn positive(field: &'static str, value: f64) -> Result<(), ModelError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ModelError::InvalidParameter {
            name: field,
            range: "finite, > 0",
            value,
        })
    }
}

/// Checks that `value` is finite and `>= 0`, naming `field` otherwise.
pub(crate) fn non_negative(field: &'static str, value: f64) -> Result<(), ModelError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(ModelError::InvalidParameter {
            name: field,
            range: "finite, >= 0",
            value,
        })
    }
}

impl ArmParams {
    /// Checks every value against its physical range; NaN and ±inf never pass.
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] naming the first offending parameter (by its
    /// configuration name), the allowed range and the value.
    pub fn validate(&self) -> Result<(), ModelError> {
        positive("link.length", self.link_length)?;
        positive("link.flexural_rigidity", self.flexural_rigidity)?;
        positive("link.mass_per_length", self.mass_per_length)?;
        non_negative("hub.radius", self.hub_radius)?;
        non_negative("hub.inertia", self.hub_inertia)?;
        positive("motor.inertia", self.motor_inertia)?;
        positive("joint.stiffness", self.joint_stiffness)?;
        non_negative("payload.mass", self.payload_mass)?;
        non_negative("payload.inertia", self.payload_inertia)?;
        Ok(())
    }

    /// Centrifugal tension per unit `θ̇²` at arc length `s` (MODEL.md §2):
    /// $\hat P(s) = \rho [R(L-s) + (L^2-s^2)/2] + m_p (R+L)$, in N·s².
    pub fn tension_per_speed_sq(&self, s: f64) -> f64 {
        let (r, l, rho) = (self.hub_radius, self.link_length, self.mass_per_length);
        rho * (r * (l - s) + 0.5 * (l * l - s * s)) + self.payload_mass * (r + l)
    }
}

/// Optional dissipation (MODEL.md §1, beyond the paper); all zero by default.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Damping {
    /// Modal damping ratio `ζ` of every flexible mode, dimensionless (default `0.0`).
    pub link_damping_ratio: f64,
    /// Joint damping `c`, parallel to the spring, in N·m·s/rad (default `0.0`).
    pub joint_damping: f64,
    /// Motor viscous friction `bm` in N·m·s/rad (default `0.0`).
    pub motor_friction: f64,
}

impl Damping {
    /// Checks every value is finite and `>= 0` (over-damped modes, `ζ > 1`, are allowed).
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] naming the offending parameter.
    pub fn validate(&self) -> Result<(), ModelError> {
        non_negative("link.damping_ratio", self.link_damping_ratio)?;
        non_negative("joint.damping", self.joint_damping)?;
        non_negative("motor.friction", self.motor_friction)?;
        Ok(())
    }

    /// Whether every dissipation term is zero (the conservative model).
    pub fn is_zero(&self) -> bool {
        self.link_damping_ratio == 0.0 && self.joint_damping == 0.0 && self.motor_friction == 0.0
    }
}

/// Gains of the optional PI speed servo on the motor speed (MODEL.md §5 extension).
///
/// `τ = sat(kp (Ω* − θ̇m) + ki ∫(Ω* − θ̇m) dt, ±torque_limit)`, with anti-windup.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoGains {
    /// Proportional gain in N·m·s/rad (default `0.5`).
    pub kp: f64,
    /// Integral gain in N·m/rad (default `2.0`).
    pub ki: f64,
    /// Torque saturation in N·m (default `5.0`).
    pub torque_limit: f64,
}

impl Default for ServoGains {
    fn default() -> Self {
        Self {
            kp: 0.5,
            ki: 2.0,
            torque_limit: 5.0,
        }
    }
}

impl ServoGains {
    /// Checks the gains are finite and `>= 0` and the limit finite and `> 0`.
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] naming the offending parameter.
    pub fn validate(&self) -> Result<(), ModelError> {
        non_negative("servo.kp", self.kp)?;
        non_negative("servo.ki", self.ki)?;
        positive("servo.torque_limit", self.torque_limit)?;
        Ok(())
    }
}

/// Which drive-side boundary condition a frequency answer is for (MODEL.md §4.2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Boundary {
    /// The paper's SFF arm: motor free (torque driven); one rigid-body mode.
    FreeMotor,
    /// Motor angle held by a stiff servo: the hub sits on the spring to a frame turning at Ω.
    LockedMotor,
    /// The paper's §4 case: hub held, a rotating cantilever with tip mass.
    LockedHub,
    /// `k → ∞`: motor and hub move as one (the SFR arm); one rigid-body mode.
    RigidJoint,
}

impl Boundary {
    /// All four boundaries, in the order of the CLI and the service constants.
    pub const ALL: [Boundary; 4] = [
        Boundary::FreeMotor,
        Boundary::LockedMotor,
        Boundary::LockedHub,
        Boundary::RigidJoint,
    ];

    /// The CLI / JSON name (`free-motor`, `locked-motor`, `locked-hub`, `rigid-joint`).
    pub fn name(self) -> &'static str {
        match self {
            Boundary::FreeMotor => "free-motor",
            Boundary::LockedMotor => "locked-motor",
            Boundary::LockedHub => "locked-hub",
            Boundary::RigidJoint => "rigid-joint",
        }
    }

    /// Parses a CLI / JSON name.
    ///
    /// # Errors
    /// [`ModelError::UnknownBoundary`] for any other text.
    pub fn from_name(name: &str) -> Result<Self, ModelError> {
        Self::ALL
            .into_iter()
            .find(|b| b.name() == name)
            .ok_or_else(|| ModelError::UnknownBoundary {
                given: name.to_string(),
            })
    }

    /// Whether this boundary leaves a rigid-body (zero-frequency) mode.
    pub fn has_rigid_body_mode(self) -> bool {
        matches!(self, Boundary::FreeMotor | Boundary::RigidJoint)
    }
}

impl std::fmt::Display for Boundary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Centrifugal model of the rotating link (MODEL.md §2, the switch `ε`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Centrifugal {
    /// `ε = 0`: stiffening only, the paper's model.
    Stiffening,
    /// `ε = 1`: stiffening plus in-plane softening, what the twin's dynamics follow.
    StiffeningSoftening,
}

impl Centrifugal {
    /// From the `model.softening` flag.
    pub fn from_softening(softening: bool) -> Self {
        if softening {
            Centrifugal::StiffeningSoftening
        } else {
            Centrifugal::Stiffening
        }
    }

    /// Whether the softening term is included.
    pub fn softening(self) -> bool {
        self == Centrifugal::StiffeningSoftening
    }

    /// The name used in answers: `"stiffening"` or `"stiffening+softening"`.
    pub fn name(self) -> &'static str {
        match self {
            Centrifugal::Stiffening => "stiffening",
            Centrifugal::StiffeningSoftening => "stiffening+softening",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The ranges the errors quote are the limits themselves, at both ends.
    #[test]
    fn limit_errors_quote_the_limits() {
        for bad in [0, MAX_ELEMENTS + 1] {
            let err = check_elements(bad).unwrap_err().to_string();
            assert!(err.contains(&format!("1..={MAX_ELEMENTS}")), "{err}");
        }
        assert!(check_elements(1).is_ok() && check_elements(MAX_ELEMENTS).is_ok());
        for bad in [f64::NAN, f64::INFINITY, MAX_HUB_SPEED_RAD_S * (1.0 + 1e-12)] {
            for sign in [1.0, -1.0] {
                let err = check_hub_speed(sign * bad).unwrap_err().to_string();
                let limit = format!("{MAX_HUB_SPEED_RAD_S}");
                assert!(err.contains(&format!("-{limit} to {limit}")), "{err}");
            }
        }
        assert!(check_hub_speed(MAX_HUB_SPEED_RAD_S).is_ok());
        assert!(check_hub_speed(-MAX_HUB_SPEED_RAD_S).is_ok());
    }

    #[test]
    fn default_is_valid_and_nan_is_not() {
        assert!(ArmParams::default().validate().is_ok());
        let bad = ArmParams {
            hub_radius: f64::NAN,
            ..ArmParams::default()
        };
        let err = bad.validate().unwrap_err().to_string();
        assert!(err.contains("hub.radius"), "{err}");
        let bad = ArmParams {
            joint_stiffness: 0.0,
            ..ArmParams::default()
        };
        assert!(
            bad.validate()
                .unwrap_err()
                .to_string()
                .contains("joint.stiffness")
        );
    }

    #[test]
    fn boundary_names_round_trip() {
        for b in Boundary::ALL {
            assert_eq!(Boundary::from_name(b.name()).unwrap(), b);
        }
        assert!(Boundary::from_name("clamped").is_err());
    }
}
