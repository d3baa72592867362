//! PI speed servo on the motor speed, saturated, with anti-windup (MODEL.md §5 extension).
//!
//! `τ = sat(kp e + ki ∫e dt, ±τmax)`, `e = Ω* − θ̇m`. Anti-windup by conditional integration:
//! the integral is advanced only when the output is not saturated, or when the error drives it
//! back into range, so a long saturation does not wind the integral up.

use crate::model::{ModelError, ServoGains};

/// The servo's state: its gains and the integral of the speed error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedServo {
    gains: ServoGains,
    /// `∫e dt`, in rad.
    integral: f64,
}

impl SpeedServo {
    /// A servo at rest (zero integral).
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] naming the offending gain.
    pub fn new(gains: ServoGains) -> Result<Self, ModelError> {
        gains.validate()?;
        Ok(Self {
            gains,
            integral: 0.0,
        })
    }

    /// The gains.
    pub fn gains(&self) -> ServoGains {
        self.gains
    }

    /// Replaces the gains, keeping the integral.
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] naming the offending gain.
    pub fn set_gains(&mut self, gains: ServoGains) -> Result<(), ModelError> {
        gains.validate()?;
        self.gains = gains;
        Ok(())
    }

    /// Zeroes the integral.
    pub fn reset(&mut self) {
        self.integral = 0.0;
    }

    /// The integral of the speed error, in rad.
    pub fn integral(&self) -> f64 {
        self.integral
    }

    /// The torque (N·m) for set-point `setpoint` and measured motor speed `speed` (rad/s),
    /// advancing the integral over `dt` (s).
    pub fn torque(&mut self, setpoint: f64, speed: f64, dt: f64) -> f64 {
        let ServoGains {
            kp,
            ki,
            torque_limit,
        } = self.gains;
        let e = setpoint - speed;
        let candidate = self.integral + e * dt;
        let u = kp * e + ki * candidate;
        let inside = u.abs() <= torque_limit;
        let unwinding = (u > torque_limit && e < 0.0) || (u < -torque_limit && e > 0.0);
        if inside || unwinding {
            self.integral = candidate;
        }
        (kp * e + ki * self.integral).clamp(-torque_limit, torque_limit)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn saturates_and_does_not_wind_up() {
        let mut s = SpeedServo::new(ServoGains {
            kp: 1.0,
            ki: 10.0,
            torque_limit: 2.0,
        })
        .unwrap();
        // Large error: saturated at +2, integral frozen.
        for _ in 0..1000 {
            assert_eq!(s.torque(100.0, 0.0, 1e-3), 2.0);
        }
        assert_eq!(s.integral(), 0.0);
        // Error reverses: the output leaves saturation at once (no wound-up integral).
        let t = s.torque(0.0, 1.0, 1e-3);
        assert!((t - (-1.0 + 10.0 * -1e-3)).abs() < 1e-12, "{t}");
    }

    #[test]
    fn integrates_inside_the_range() {
        let mut s = SpeedServo::new(ServoGains {
            kp: 0.0,
            ki: 2.0,
            torque_limit: 5.0,
        })
        .unwrap();
        let mut t = 0.0;
        for _ in 0..100 {
            t = s.torque(1.0, 0.0, 0.01);
        }
        // ki ∫e dt = 2 · 1 · 1 s.
        assert!((t - 2.0).abs() < 1e-12);
        assert!(
            SpeedServo::new(ServoGains {
                kp: f64::NAN,
                ..ServoGains::default()
            })
            .is_err()
        );
    }
}
