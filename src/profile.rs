//! Command profiles for offline simulation: motor torque against time ([`TorqueProfile`]) and
//! a motor-speed set-point step ([`SpeedProfile`]).
//!
//! Torque profiles (`τ` in N·m, times in s, frequencies in Hz):
//!
//! | text | `τ(t)` |
//! |---|---|
//! | `step:AMP[@T0]` | `AMP` for `t ≥ T0` (default `T0 = 0`), else 0 |
//! | `pulse:AMP:WIDTH[@T0]` | `AMP` for `T0 ≤ t < T0 + WIDTH`, else 0 |
//! | `sine:AMP:FREQ_HZ` | `AMP sin(2π f t)` |
//! | `chirp:AMP:F0:F1` | `AMP sin(2π (F0 t + (F1 − F0) t² / 2D))`, linear sweep over the duration `D` |
//! | `file:PATH.csv` | columns `t,torque` (optional header line), linear interpolation, strictly increasing `t`; the end values are held outside the table |
//!
//! Speed profile: `SETPOINT[@T0]`, a set-point of `SETPOINT` rad/s from `T0` (default 0) on,
//! 0 rad/s before.

use std::path::Path;
use std::str::FromStr;

use crate::{Error, Result};

/// Motor torque against time.
#[derive(Debug, Clone, PartialEq)]
pub enum TorqueProfile {
    /// `amplitude` (N·m) from `start` (s) on.
    Step {
        /// Torque in N·m.
        amplitude: f64,
        /// Start time in s.
        start: f64,
    },
    /// `amplitude` (N·m) over `[start, start + width)`.
    Pulse {
        /// Torque in N·m.
        amplitude: f64,
        /// Duration in s.
        width: f64,
        /// Start time in s.
        start: f64,
    },
    /// `amplitude · sin(2π f t)`.
    Sine {
        /// Amplitude in N·m.
        amplitude: f64,
        /// Frequency in Hz.
        frequency_hz: f64,
    },
    /// Linear frequency sweep from `f0_hz` at `t = 0` to `f1_hz` at the end of the run.
    Chirp {
        /// Amplitude in N·m.
        amplitude: f64,
        /// Start frequency in Hz.
        f0_hz: f64,
        /// End frequency in Hz.
        f1_hz: f64,
    },
    /// Table `(t, τ)` with linear interpolation.
    Table {
        /// Strictly increasing times in s.
        times: Vec<f64>,
        /// Torques in N·m.
        torques: Vec<f64>,
    },
}

fn usage(msg: String) -> Error {
    Error::Usage(msg)
}

/// Parses one number of a profile, naming the field on failure.
fn number(what: &str, field: &str, text: &str) -> Result<f64> {
    let v: f64 = text
        .trim()
        .parse()
        .map_err(|_| usage(format!("{what}: {field} must be a number, got `{text}`")))?;
    if !v.is_finite() {
        return Err(usage(format!(
            "{what}: {field} must be finite, got `{text}`"
        )));
    }
    Ok(v)
}

fn non_negative(what: &str, field: &str, text: &str) -> Result<f64> {
    let v = number(what, field, text)?;
    if v < 0.0 {
        return Err(usage(format!("{what}: {field} must be >= 0, got {v}")));
    }
    Ok(v)
}

/// Splits an optional `@T0` suffix.
fn split_start<'a>(what: &str, text: &'a str) -> Result<(&'a str, f64)> {
    match text.split_once('@') {
        Some((body, t0)) => Ok((body, non_negative(what, "start time T0 (s)", t0)?)),
        None => Ok((text, 0.0)),
    }
}

impl TorqueProfile {
    /// Parses a profile (see the module docs); a `file:` profile is read at once.
    ///
    /// # Errors
    /// [`Error::Usage`] naming what is wrong; [`Error::Io`] if the file cannot be read.
    pub fn parse(text: &str) -> Result<Self> {
        let (kind, rest) = text.split_once(':').ok_or_else(|| {
            usage(format!(
                "torque profile `{text}`: expected step:AMP[@T0], pulse:AMP:WIDTH[@T0], \
                 sine:AMP:FREQ_HZ, chirp:AMP:F0:F1 or file:PATH.csv"
            ))
        })?;
        let what = format!("torque profile `{text}`");
        let fields = |n: usize, body: &str, form: &str| -> Result<Vec<String>> {
            let parts: Vec<String> = body.split(':').map(str::to_string).collect();
            if parts.len() == n {
                Ok(parts)
            } else {
                Err(usage(format!(
                    "{what}: expected {form} ({n} value(s) after `{kind}:`), got {}",
                    parts.len()
                )))
            }
        };
        match kind {
            "step" => {
                let (body, start) = split_start(&what, rest)?;
                let f = fields(1, body, "step:AMP[@T0]")?;
                Ok(Self::Step {
                    amplitude: number(&what, "amplitude AMP (N·m)", &f[0])?,
                    start,
                })
            }
            "pulse" => {
                let (body, start) = split_start(&what, rest)?;
                let f = fields(2, body, "pulse:AMP:WIDTH[@T0]")?;
                let width = number(&what, "width WIDTH (s)", &f[1])?;
                if width <= 0.0 {
                    return Err(usage(format!(
                        "{what}: width WIDTH must be > 0 s, got {width}"
                    )));
                }
                Ok(Self::Pulse {
                    amplitude: number(&what, "amplitude AMP (N·m)", &f[0])?,
                    width,
                    start,
                })
            }
            "sine" => {
                let f = fields(2, rest, "sine:AMP:FREQ_HZ")?;
                Ok(Self::Sine {
                    amplitude: number(&what, "amplitude AMP (N·m)", &f[0])?,
                    frequency_hz: non_negative(&what, "frequency FREQ_HZ (Hz)", &f[1])?,
                })
            }
            "chirp" => {
                let f = fields(3, rest, "chirp:AMP:F0:F1")?;
                Ok(Self::Chirp {
                    amplitude: number(&what, "amplitude AMP (N·m)", &f[0])?,
                    f0_hz: non_negative(&what, "start frequency F0 (Hz)", &f[1])?,
                    f1_hz: non_negative(&what, "end frequency F1 (Hz)", &f[2])?,
                })
            }
            "file" => Self::from_csv_file(Path::new(rest)),
            other => Err(usage(format!(
                "{what}: unknown kind `{other}`; allowed step, pulse, sine, chirp, file"
            ))),
        }
    }

    /// Reads a `t,torque` CSV table.
    ///
    /// # Errors
    /// [`Error::Io`] if the file cannot be read; [`Error::Usage`] naming the line at fault.
    pub fn from_csv_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_csv(&text, &path.display().to_string())
    }

    /// Parses a `t,torque` CSV table from text (`source` names it in errors).
    ///
    /// # Errors
    /// [`Error::Usage`] naming the line at fault.
    pub fn from_csv(text: &str, source: &str) -> Result<Self> {
        let mut times = Vec::new();
        let mut torques = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let cols: Vec<&str> = line.split(',').map(str::trim).collect();
            let parsed =
                (cols.len() == 2).then(|| (cols[0].parse::<f64>(), cols[1].parse::<f64>()));
            match parsed {
                Some((Ok(t), Ok(tau))) => {
                    if !t.is_finite() || !tau.is_finite() {
                        return Err(usage(format!(
                            "{source}:{}: values must be finite, got `{line}`",
                            i + 1
                        )));
                    }
                    if let Some(&last) = times.last()
                        && t <= last
                    {
                        return Err(usage(format!(
                            "{source}:{}: times must be strictly increasing, got {t} after {last}",
                            i + 1
                        )));
                    }
                    times.push(t);
                    torques.push(tau);
                }
                _ if times.is_empty() && i == first_data_line(text) => {
                    // A header line.
                }
                _ => {
                    return Err(usage(format!(
                        "{source}:{}: expected two numbers `t,torque`, got `{line}`",
                        i + 1
                    )));
                }
            }
        }
        if times.is_empty() {
            return Err(usage(format!("{source}: no `t,torque` rows")));
        }
        Ok(Self::Table { times, torques })
    }

    /// Torque in N·m at time `t` (s) of a run lasting `duration` (s).
    pub fn torque(&self, t: f64, duration: f64) -> f64 {
        use std::f64::consts::TAU;
        match self {
            Self::Step { amplitude, start } => {
                if t >= *start {
                    *amplitude
                } else {
                    0.0
                }
            }
            Self::Pulse {
                amplitude,
                width,
                start,
            } => {
                if t >= *start && t < start + width {
                    *amplitude
                } else {
                    0.0
                }
            }
            Self::Sine {
                amplitude,
                frequency_hz,
            } => amplitude * (TAU * frequency_hz * t).sin(),
            Self::Chirp {
                amplitude,
                f0_hz,
                f1_hz,
            } => {
                let rate = if duration > 0.0 {
                    (f1_hz - f0_hz) / duration
                } else {
                    0.0
                };
                amplitude * (TAU * (f0_hz * t + 0.5 * rate * t * t)).sin()
            }
            Self::Table { times, torques } => {
                let n = times.len();
                if t <= times[0] {
                    return torques[0];
                }
                if t >= times[n - 1] {
                    return torques[n - 1];
                }
                let k = times.partition_point(|&x| x <= t);
                let (t0, t1) = (times[k - 1], times[k]);
                let a = (t - t0) / (t1 - t0);
                torques[k - 1] + a * (torques[k] - torques[k - 1])
            }
        }
    }
}

/// Index of the first non-empty, non-comment line.
fn first_data_line(text: &str) -> usize {
    text.lines()
        .position(|l| {
            let l = l.trim();
            !l.is_empty() && !l.starts_with('#')
        })
        .unwrap_or(0)
}

impl FromStr for TorqueProfile {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        Self::parse(s)
    }
}

/// A motor-speed set-point step: `setpoint` rad/s from `start` s on, 0 before.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedProfile {
    /// Set-point in rad/s.
    pub setpoint: f64,
    /// Start time in s.
    pub start: f64,
}

impl SpeedProfile {
    /// Parses `SETPOINT[@T0]`.
    ///
    /// # Errors
    /// [`Error::Usage`] naming what is wrong.
    pub fn parse(text: &str) -> Result<Self> {
        let what = format!("speed set-point `{text}`");
        let (body, start) = split_start(&what, text)?;
        Ok(Self {
            setpoint: number(&what, "SETPOINT (rad/s)", body)?,
            start,
        })
    }

    /// Set-point in rad/s at time `t`.
    pub fn setpoint(&self, t: f64) -> f64 {
        if t >= self.start { self.setpoint } else { 0.0 }
    }
}

impl FromStr for SpeedProfile {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        Self::parse(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_kind() {
        assert_eq!(
            TorqueProfile::parse("step:1.5@0.2").unwrap(),
            TorqueProfile::Step {
                amplitude: 1.5,
                start: 0.2
            }
        );
        let p = TorqueProfile::parse("pulse:3:0.1@1").unwrap();
        assert_eq!(p.torque(0.99, 10.0), 0.0);
        assert_eq!(p.torque(1.05, 10.0), 3.0);
        assert_eq!(p.torque(1.1, 10.0), 0.0);
        let s = TorqueProfile::parse("sine:2:0.25").unwrap();
        assert!((s.torque(1.0, 10.0) - 2.0).abs() < 1e-12);
        // Chirp from 0 to 2 Hz over 1 s: phase 2π(t²) → sin(2π · 0.25) at t = 0.5.
        let c = TorqueProfile::parse("chirp:1:0:2").unwrap();
        assert!((c.torque(0.5, 1.0) - 1.0).abs() < 1e-12);
        assert_eq!(SpeedProfile::parse("5@2").unwrap().setpoint(1.0), 0.0);
        assert_eq!(SpeedProfile::parse("5@2").unwrap().setpoint(2.0), 5.0);
    }

    #[test]
    fn table_interpolates_and_rejects_bad_rows() {
        let p = TorqueProfile::from_csv("t,torque\n0,0\n1,2\n3,0\n", "x.csv").unwrap();
        assert!((p.torque(0.5, 0.0) - 1.0).abs() < 1e-12);
        assert!((p.torque(2.0, 0.0) - 1.0).abs() < 1e-12);
        assert_eq!(p.torque(5.0, 0.0), 0.0);
        let e = TorqueProfile::from_csv("0,0\n1,2\n1,3\n", "x.csv").unwrap_err();
        assert!(e.to_string().contains("strictly increasing"), "{e}");
        let e = TorqueProfile::from_csv("0,0\nfoo,2\n", "x.csv").unwrap_err();
        assert!(e.to_string().contains("x.csv:2"), "{e}");
    }

    #[test]
    fn errors_name_the_problem() {
        let e = TorqueProfile::parse("pulse:3").unwrap_err().to_string();
        assert!(e.contains("pulse:AMP:WIDTH"), "{e}");
        let e = TorqueProfile::parse("pulse:3:-1").unwrap_err().to_string();
        assert!(e.contains("WIDTH must be > 0"), "{e}");
        let e = TorqueProfile::parse("ramp:1").unwrap_err().to_string();
        assert!(e.contains("unknown kind `ramp`"), "{e}");
        let e = TorqueProfile::parse("step:abc").unwrap_err().to_string();
        assert!(e.contains("amplitude"), "{e}");
        let e = SpeedProfile::parse("5@-1").unwrap_err().to_string();
        assert!(e.contains(">= 0"), "{e}");
    }
}
