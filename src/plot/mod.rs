//! Figures from the model, written as SVG or PNG (chosen by the file extension): the
//! Campbell diagram (frequency against hub speed), the mode shapes at rest, and a
//! simulation's time history.
//!
//! Curves are coloured from [`SERIES_COLOURS`] in order (mode 1 first); an unstable range is
//! shaded in [`UNSTABLE_COLOUR`].

mod campbell;
mod fit;
mod history;
mod output;
mod shapes;

use plotters::style::RGBColor;

pub use campbell::{CampbellCurves, CampbellDiagram, MAX_CAMPBELL_POINTS, SpeedRange, campbell};
pub use fit::{FitFigure, FitSeries, fit_figure};
pub use history::{HistoryPlot, TimeHistory, time_history};
pub use output::{ImageFormat, MAX_SIZE_PX, MIN_SIZE_PX, PlotFile, parse_size};
pub use shapes::{ModeShape, ModeShapes, SHAPE_SAMPLES, mode_shapes};

/// Most curves (modes) one figure draws, so that each keeps a distinct colour.
pub const MAX_CURVES: usize = 10;

/// The colours of curves 1, 2, … in 8-bit RGB (the "Tableau 10" palette, chosen to stay
/// distinguishable, also for common colour-vision deficiencies).
pub const SERIES_COLOURS: [RGBColor; MAX_CURVES] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
    RGBColor(57, 59, 121),
];

/// The colour that marks a speed range where the linearised arm is unstable.
pub const UNSTABLE_COLOUR: RGBColor = RGBColor(214, 39, 40);
