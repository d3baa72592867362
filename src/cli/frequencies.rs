//! `sff_twin frequencies`: natural frequencies at one hub speed or along a sweep.

use std::io::Write;

use serde::Serialize;

use crate::config::Config;
use crate::model::{
    Boundary, Centrifugal, FrequencyRequest, Method, Spectrum, natural_frequencies,
};

/// Arguments of `sff_twin frequencies`.
#[derive(Debug, Clone, clap::Args)]
pub struct FrequenciesArgs {
    /// Hub speed Ω in rad/s.
    #[arg(
        long,
        default_value_t = 0.0,
        value_name = "RAD_S",
        allow_negative_numbers = true
    )]
    pub hub_speed: f64,
    /// Drive-side boundary: free-motor, locked-motor, locked-hub, rigid-joint.
    #[arg(long, default_value = "free-motor")]
    pub boundary: String,
    /// Include in-plane centrifugal softening (also on when `model.softening` is true).
    #[arg(long)]
    pub softening: bool,
    /// Flexible modes to report (default: `model.modes`).
    #[arg(long, value_name = "N")]
    pub modes: Option<usize>,
    /// FEM link elements (default: `model.elements`).
    #[arg(long, value_name = "N")]
    pub elements: Option<usize>,
    /// exact (hub speed 0 only) or fem; default: exact at speed 0, fem otherwise.
    #[arg(long, value_name = "exact|fem")]
    pub method: Option<String>,
    /// Frequencies against hub speed, FROM:TO:STEP in rad/s (FEM unless `--method exact`).
    #[arg(long, value_name = "FROM:TO:STEP", allow_hyphen_values = true)]
    pub sweep: Option<String>,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// One answer as `--json` prints it (also what the service test compares against).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrequencyReport {
    /// Hub speed in rad/s.
    pub hub_speed_rad_s: f64,
    /// Boundary name.
    pub boundary: &'static str,
    /// Whether in-plane softening is included.
    pub softening: bool,
    /// `"stiffening"` or `"stiffening+softening"`.
    pub model: &'static str,
    /// `"exact"` or `"fem"`.
    pub method: &'static str,
    /// FEM elements, `null` for the exact method.
    pub elements: Option<usize>,
    /// `false`: the linearised system diverges at this speed.
    pub stable: bool,
    /// Flexible-mode frequencies in Hz, ascending; the rigid-body mode excluded.
    pub frequencies_hz: Vec<f64>,
}

impl From<&Spectrum> for FrequencyReport {
    fn from(s: &Spectrum) -> Self {
        Self {
            hub_speed_rad_s: s.hub_speed_rad_s,
            boundary: s.boundary.name(),
            softening: s.centrifugal.softening(),
            model: s.centrifugal.name(),
            method: s.method.name(),
            elements: s.method.elements(),
            stable: s.stable,
            frequencies_hz: s.frequencies_hz.clone(),
        }
    }
}

/// Parses `FROM:TO:STEP` into the list of speeds (TO included when the steps land on it).
///
/// # Errors
/// [`crate::Error::Usage`] naming `--sweep`, what is allowed and what was given.
pub fn parse_sweep(text: &str) -> crate::Result<Vec<f64>> {
    let bad = |why: &str| {
        crate::Error::Usage(format!(
            "invalid --sweep `{text}`: {why} (allowed FROM:TO:STEP in rad/s, finite, STEP > 0, TO >= FROM, at most 10001 points)"
        ))
    };
    let parts: Vec<&str> = text.split(':').collect();
    let [from, to, step] = parts.as_slice() else {
        return Err(bad("expected three numbers"));
    };
    let num = |s: &str| s.trim().parse::<f64>().ok().filter(|x| x.is_finite());
    let (Some(from), Some(to), Some(step)) = (num(from), num(to), num(step)) else {
        return Err(bad("not finite numbers"));
    };
    if step <= 0.0 || to < from {
        return Err(bad("STEP must be > 0 and TO >= FROM"));
    }
    let count = ((to - from) / step * (1.0 + 1e-12)).floor() + 1.0;
    if count > 10001.0 {
        return Err(bad("too many points"));
    }
    Ok((0..count as usize)
        .map(|i| from + i as f64 * step)
        .collect())
}

fn parse_method(text: Option<&str>, elements: usize) -> crate::Result<Option<Method>> {
    match text {
        None => Ok(None),
        Some("exact") => Ok(Some(Method::Exact)),
        Some("fem") => Ok(Some(Method::Fem { elements })),
        Some(other) => Err(crate::Error::Usage(format!(
            "invalid --method `{other}`: allowed exact, fem"
        ))),
    }
}

/// Builds the requests `args` describe on top of `cfg`.
///
/// # Errors
/// [`crate::Error::Usage`] / [`crate::Error::Model`] for invalid arguments.
pub fn requests(cfg: &Config, args: &FrequenciesArgs) -> crate::Result<Vec<FrequencyRequest>> {
    let boundary = Boundary::from_name(&args.boundary)?;
    let elements = args.elements.unwrap_or(cfg.model.elements);
    let method = parse_method(args.method.as_deref(), elements)?;
    let speeds = match &args.sweep {
        Some(s) => parse_sweep(s)?,
        None => vec![args.hub_speed],
    };
    // A sweep through non-zero speeds uses one method throughout.
    let method = match method {
        None if args.sweep.is_some() && speeds.iter().any(|&w| w != 0.0) => {
            Some(Method::Fem { elements })
        }
        m => m,
    };
    let base = FrequencyRequest {
        hub_speed_rad_s: 0.0,
        boundary,
        centrifugal: Centrifugal::from_softening(args.softening || cfg.model.softening),
        modes: args.modes.unwrap_or(cfg.model.modes),
        elements,
        method,
    };
    Ok(speeds
        .into_iter()
        .map(|hub_speed_rad_s| FrequencyRequest {
            hub_speed_rad_s,
            ..base
        })
        .collect())
}

/// Runs `sff_twin frequencies`.
///
/// # Errors
/// Invalid arguments or requests, solver failures, a closed stdout.
pub fn run(cfg: &Config, args: &FrequenciesArgs) -> crate::Result<()> {
    let reports = requests(cfg, args)?
        .iter()
        .map(|r| natural_frequencies(&cfg.arm, r).map(|s| FrequencyReport::from(&s)))
        .collect::<Result<Vec<_>, _>>()?;
    let text = if args.json {
        let json = if args.sweep.is_some() {
            serde_json::to_string_pretty(&reports)
        } else {
            serde_json::to_string_pretty(&reports[0])
        };
        json.map_err(|e| crate::Error::Usage(e.to_string()))? + "\n"
    } else {
        table(&reports)
    };
    let stdout = std::io::stdout();
    stdout
        .lock()
        .write_all(text.as_bytes())
        .map_err(|source| crate::Error::Io {
            path: "<stdout>".into(),
            source,
        })
}

fn table(reports: &[FrequencyReport]) -> String {
    let first = &reports[0];
    let mut out = format!(
        "boundary {}, model {}, method {}{}\n",
        first.boundary,
        first.model,
        first.method,
        first
            .elements
            .map(|n| format!(" ({n} elements)"))
            .unwrap_or_default()
    );
    let modes = reports
        .iter()
        .map(|r| r.frequencies_hz.len())
        .max()
        .unwrap_or(0);
    out.push_str(&format!("{:>12}", "speed rad/s"));
    for i in 1..=modes {
        out.push_str(&format!("{:>14}", format!("f{i} [Hz]")));
    }
    out.push('\n');
    for r in reports {
        out.push_str(&format!("{:>12.4}", r.hub_speed_rad_s));
        for f in &r.frequencies_hz {
            out.push_str(&format!("{f:>14.6}"));
        }
        if !r.stable {
            out.push_str("   unstable (buckling/divergence) at this speed");
        }
        out.push('\n');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sweep_parses_and_refuses_nonsense() {
        assert_eq!(parse_sweep("0:1:0.5").unwrap(), vec![0.0, 0.5, 1.0]);
        assert_eq!(parse_sweep("0:0.3:0.1").unwrap().len(), 4);
        for bad in ["0:1", "0:1:0", "1:0:0.1", "a:1:1", "0:1:nan", "0:1e9:1e-3"] {
            let e = parse_sweep(bad).unwrap_err().to_string();
            assert!(e.contains("--sweep") && e.contains(bad), "{e}");
        }
    }
}
