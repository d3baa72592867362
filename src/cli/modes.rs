//! `sff_twin modes`: the first mode shapes of the arm at rest (exact solution), as SVG or PNG.

use std::path::PathBuf;

use crate::config::Config;
use crate::model::Boundary;
use crate::plot::{MAX_CURVES, ModeShapes, PlotFile, mode_shapes, parse_size};

/// Arguments of `sff_twin modes`.
#[derive(Debug, Clone, clap::Args)]
pub struct ModesArgs {
    /// Output file; the extension picks the format: .svg or .png.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Drive-side boundary: free-motor, locked-motor, locked-hub, rigid-joint.
    #[arg(long, default_value = "free-motor")]
    pub boundary: String,
    /// Mode shapes to draw, 1 to 10 (default: `model.modes`).
    #[arg(long, value_name = "N")]
    pub modes: Option<usize>,
    /// Figure size in pixels.
    #[arg(long, value_name = "WIDTHxHEIGHT", default_value = "1024x768")]
    pub size: String,
}

/// Runs `sff_twin modes`.
///
/// # Errors
/// [`crate::Error::Usage`] for an invalid flag (named, with its range and value);
/// [`crate::Error::Model`] for an invalid arm or boundary, or an exact-solver failure;
/// [`crate::Error::Io`] if the file cannot be written.
pub fn run(cfg: &Config, args: &ModesArgs) -> crate::Result<()> {
    let (w, h) = parse_size(&args.size, "--size")?;
    let out = PlotFile::new(&args.out, "--out", w, h)?;
    let modes = args.modes.unwrap_or(cfg.model.modes);
    if !(1..=MAX_CURVES).contains(&modes) {
        return Err(crate::Error::Usage(format!(
            "invalid --modes {modes}: allowed 1 to {MAX_CURVES}"
        )));
    }
    let boundary = Boundary::from_name(&args.boundary)?;
    let shapes = ModeShapes::compute(&cfg.arm, boundary, modes)?;
    mode_shapes(&shapes, &out)
}
