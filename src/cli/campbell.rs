//! `sff_twin campbell`: the Campbell diagram (natural frequencies against hub speed) of one
//! boundary, stiffening only and with softening, as SVG or PNG.

use std::path::PathBuf;

use crate::config::Config;
use crate::model::{Boundary, MAX_HUB_SPEED_RAD_S};
use crate::plot::{
    CampbellDiagram, MAX_CAMPBELL_POINTS, MAX_CURVES, PlotFile, campbell, parse_size,
};

/// Arguments of `sff_twin campbell`.
#[derive(Debug, Clone, clap::Args)]
pub struct CampbellArgs {
    /// Highest hub speed Ω of the sweep in rad/s (the sweep runs from 0).
    #[arg(long, value_name = "RAD_S", allow_negative_numbers = true)]
    pub max_speed: f64,
    /// Output file; the extension picks the format: .svg or .png.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Drive-side boundary: free-motor, locked-motor, locked-hub, rigid-joint.
    #[arg(long, default_value = "free-motor")]
    pub boundary: String,
    /// Flexible modes to draw, 1 to 10 (default: `model.modes`).
    #[arg(long, value_name = "N")]
    pub modes: Option<usize>,
    /// FEM link elements (default: `model.elements`).
    #[arg(long, value_name = "N")]
    pub elements: Option<usize>,
    /// Hub speeds in the sweep, equally spaced from 0 to --max-speed.
    #[arg(long, value_name = "N", default_value_t = 101)]
    pub points: usize,
    /// Figure size in pixels.
    #[arg(long, value_name = "WIDTHxHEIGHT", default_value = "1024x768")]
    pub size: String,
}

/// Checks the arguments that the model does not know by their flag names.
fn check(cfg: &Config, args: &CampbellArgs) -> crate::Result<PlotFile> {
    let (w, h) = parse_size(&args.size, "--size")?;
    let out = PlotFile::new(&args.out, "--out", w, h)?;
    let speed = args.max_speed;
    if !(speed.is_finite() && speed > 0.0 && speed <= MAX_HUB_SPEED_RAD_S) {
        return Err(crate::Error::Usage(format!(
            "invalid --max-speed {speed}: allowed finite, > 0 and <= {MAX_HUB_SPEED_RAD_S} rad/s"
        )));
    }
    if !(2..=MAX_CAMPBELL_POINTS).contains(&args.points) {
        return Err(crate::Error::Usage(format!(
            "invalid --points {}: allowed 2 to {MAX_CAMPBELL_POINTS}",
            args.points
        )));
    }
    let modes = args.modes.unwrap_or(cfg.model.modes);
    if !(1..=MAX_CURVES).contains(&modes) {
        return Err(crate::Error::Usage(format!(
            "invalid --modes {modes}: allowed 1 to {MAX_CURVES}"
        )));
    }
    Ok(out)
}

/// Runs `sff_twin campbell`.
///
/// # Errors
/// [`crate::Error::Usage`] for an invalid flag (named, with its range and value);
/// [`crate::Error::Model`] for an invalid arm, boundary, element count or a mode count the
/// FEM model cannot give; [`crate::Error::Io`] if the file cannot be written.
pub fn run(cfg: &Config, args: &CampbellArgs) -> crate::Result<()> {
    let out = check(cfg, args)?;
    let boundary = Boundary::from_name(&args.boundary)?;
    let diagram = CampbellDiagram::compute(
        &cfg.arm,
        boundary,
        args.max_speed,
        args.modes.unwrap_or(cfg.model.modes),
        args.elements.unwrap_or(cfg.model.elements),
        args.points,
    )?;
    campbell(&diagram, &out)
}
