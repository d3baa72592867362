//! Mode shapes of the arm at rest: the link deflection `w(s)` of the first exact natural
//! modes (MODEL.md §4.1, the null vectors of the characteristic matrix), each scaled to
//! `max |w| = 1` along the link.
//!
//! `w(s) = u(s) − (R+s)Θ` is measured in the hub's frame, so for the boundaries that let the
//! hub turn it is the bending alone, without the rigid rotation the mode also carries. The
//! sign makes the tip deflection `w(L)` positive (or, if the tip does not move, the extreme
//! value positive).

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::model::{ArmParams, Boundary, ModelError, exact_modes};
use crate::plot::output::{
    FONT, Figure, PlotFile, Swatch, legend, legend_width, render, tick, title, title_height,
};
use crate::plot::{MAX_CURVES, SERIES_COLOURS};

/// Samples along the link per mode shape (401: a panel per 2.5 mm of a 1 m link, ≥ 12 per
/// half-wave up to the 10th mode).
pub const SHAPE_SAMPLES: usize = 401;

/// One normalised mode shape.
#[derive(Debug, Clone, PartialEq)]
pub struct ModeShape {
    /// Natural frequency in Hz.
    pub frequency_hz: f64,
    /// Arc lengths `s` along the link in m, `0..=L`, equally spaced.
    pub arc_length_m: Vec<f64>,
    /// `w(s) / max |w|` at each arc length, dimensionless; `max |·| = 1`.
    pub deflection: Vec<f64>,
}

/// The first mode shapes of one boundary, at rest.
#[derive(Debug, Clone, PartialEq)]
pub struct ModeShapes {
    /// Drive-side boundary condition.
    pub boundary: Boundary,
    /// Link length `L` in m.
    pub link_length_m: f64,
    /// The modes, ascending in frequency.
    pub modes: Vec<ModeShape>,
}

impl ModeShapes {
    /// The first `modes` exact mode shapes of `arm` with `boundary`, sampled at
    /// [`SHAPE_SAMPLES`] points.
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] for an invalid arm or `modes` outside
    /// `1..=`[`MAX_CURVES`]; [`ModelError::NoConvergence`] from the exact solver, or if a
    /// mode's deflection vanishes along the whole link (no shape to normalise).
    pub fn compute(arm: &ArmParams, boundary: Boundary, modes: usize) -> Result<Self, ModelError> {
        if !(1..=MAX_CURVES).contains(&modes) {
            return Err(ModelError::InvalidParameter {
                name: "modes",
                range: "integer in 1..=10",
                value: modes as f64,
            });
        }
        let l = arm.link_length;
        let arc: Vec<f64> = (0..SHAPE_SAMPLES)
            .map(|i| l * i as f64 / (SHAPE_SAMPLES - 1) as f64)
            .collect();
        let shapes = exact_modes(arm, boundary, modes)?
            .iter()
            .map(|m| {
                let w: Vec<f64> = arc.iter().map(|&s| m.deflection(s)).collect();
                let (peak, extreme) = w.iter().fold((0.0_f64, 0.0_f64), |(p, e), &v| {
                    if v.abs() > p { (v.abs(), v) } else { (p, e) }
                });
                if !(peak.is_finite() && peak > 0.0) {
                    return Err(ModelError::NoConvergence {
                        what: "mode shape: the link deflection vanishes",
                    });
                }
                let tip = w[w.len() - 1];
                let reference = if tip.abs() > 1e-9 * peak {
                    tip
                } else {
                    extreme
                };
                let scale = reference.signum() / peak;
                Ok(ModeShape {
                    frequency_hz: m.frequency_hz(),
                    arc_length_m: arc.clone(),
                    deflection: w.iter().map(|v| v * scale).collect(),
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            boundary,
            link_length_m: l,
            modes: shapes,
        })
    }
}

impl Figure for ModeShapes {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let caption = format!(
            "Mode shapes at rest: {} boundary (exact solution)",
            self.boundary.name()
        );
        let note = vec!["link deflection w(s) in the hub frame, scaled to max |w| = 1".to_string()];
        let (top, body) = root.split_vertically(title_height(note.len()));
        title(top, &caption, &note, RGBColor(60, 60, 60))?;
        let key: Vec<(Swatch, String)> = self
            .modes
            .iter()
            .zip(SERIES_COLOURS.iter().cycle())
            .enumerate()
            .map(|(k, (m, c))| {
                (
                    Swatch::Line(*c),
                    format!("mode {}: {:.4} Hz", k + 1, m.frequency_hz),
                )
            })
            .collect();
        let labels: Vec<&str> = key.iter().map(|(_, l)| l.as_str()).collect();
        let key_width = legend_width(&body, &labels, body.dim_in_pixel().0 / 3);
        let (plot, side) = body.split_horizontally(body.dim_in_pixel().0 - key_width);
        let mut chart = ChartBuilder::on(&plot)
            .margin(16)
            .margin_right(28)
            .x_label_area_size(48)
            .y_label_area_size(64)
            .build_cartesian_2d(0.0..self.link_length_m, -1.1..1.1)?;
        chart
            .configure_mesh()
            .x_desc("arc length s [m]")
            .y_desc("normalised deflection w/max|w| [-]")
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 17))
            .light_line_style(RGBColor(235, 235, 235))
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .draw()?;
        chart.draw_series(LineSeries::new(
            [(0.0, 0.0), (self.link_length_m, 0.0)],
            RGBColor(120, 120, 120),
        ))?;
        for (mode, colour) in self.modes.iter().zip(SERIES_COLOURS.iter().cycle()) {
            chart.draw_series(LineSeries::new(
                mode.arc_length_m
                    .iter()
                    .copied()
                    .zip(mode.deflection.iter().copied()),
                colour.stroke_width(2),
            ))?;
        }
        let plot_top = chart.plotting_area().get_pixel_range().1.start - side.get_base_pixel().1;
        legend(&side, &key, plot_top)
    }
}

/// Draws `shapes` to `out`.
///
/// # Errors
/// [`crate::Error::Io`] naming the file if drawing or writing fails.
pub fn mode_shapes(shapes: &ModeShapes, out: &PlotFile) -> crate::Result<()> {
    render(shapes, out)
}
