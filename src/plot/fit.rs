//! Measured against fitted outputs of an identification: for each measured output a panel
//! with the measurement (grey) and the fitted model (colour), and under it the residual
//! (fitted − measured).

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::plot::SERIES_COLOURS;
use crate::plot::output::{FONT, Figure, PlotFile, render, tick, title, title_height};

/// One measured output and the fitted model's values at the same times.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitSeries<'a> {
    /// Axis label, with the unit.
    pub label: &'a str,
    /// Sample times in s.
    pub time_s: &'a [f64],
    /// Measured values.
    pub measured: &'a [f64],
    /// Fitted values.
    pub fitted: &'a [f64],
}

/// A figure of measured and fitted outputs with residuals.
#[derive(Debug, Clone, PartialEq)]
pub struct FitFigure<'a> {
    /// The caption.
    pub caption: String,
    /// The outputs, one pair of panels each.
    pub series: Vec<FitSeries<'a>>,
}

fn range(values: &[f64]) -> std::ops::Range<f64> {
    let (lo, hi) = values
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &v| {
            (l.min(v), h.max(v))
        });
    let pad = if hi > lo {
        0.05 * (hi - lo)
    } else {
        (0.05 * hi.abs()).max(1e-9)
    };
    (lo - pad)..(hi + pad)
}

impl Figure for FitFigure<'_> {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let (top, body) = root.split_vertically(title_height(1));
        title(
            top,
            &self.caption,
            &[
                "grey: measured; colour: fitted model; under each, the residual fitted − measured"
                    .to_string(),
            ],
            BLACK,
        )?;
        let panels = body.split_evenly((2 * self.series.len(), 1));
        for (i, s) in self.series.iter().enumerate() {
            let (t0, t1) = (s.time_s[0], s.time_s[s.time_s.len() - 1]);
            let residual: Vec<f64> = s
                .fitted
                .iter()
                .zip(s.measured)
                .map(|(f, m)| f - m)
                .collect();
            let mut both = s.measured.to_vec();
            both.extend_from_slice(s.fitted);
            let last = i + 1 == self.series.len();
            for (k, area) in [&panels[2 * i], &panels[2 * i + 1]].into_iter().enumerate() {
                let values: &[f64] = if k == 0 { &both } else { &residual };
                let mut chart = ChartBuilder::on(area)
                    .margin_left(16)
                    .margin_right(24)
                    .margin_top(6)
                    .x_label_area_size(if last && k == 1 { 44 } else { 20 })
                    .y_label_area_size(96)
                    .build_cartesian_2d(t0..t1, range(values))?;
                let mut mesh = chart.configure_mesh();
                let label = if k == 0 {
                    s.label.to_string()
                } else {
                    "residual".to_string()
                };
                mesh.y_desc(label)
                    .label_style((FONT, 13))
                    .axis_desc_style((FONT, 14))
                    .light_line_style(RGBColor(235, 235, 235))
                    .x_label_formatter(&tick)
                    .y_label_formatter(&tick);
                if last && k == 1 {
                    mesh.x_desc("time t [s]");
                }
                mesh.draw()?;
                let colour = SERIES_COLOURS[i % SERIES_COLOURS.len()];
                if k == 0 {
                    chart.draw_series(LineSeries::new(
                        s.time_s.iter().copied().zip(s.measured.iter().copied()),
                        RGBColor(150, 150, 150).stroke_width(1),
                    ))?;
                    chart.draw_series(LineSeries::new(
                        s.time_s.iter().copied().zip(s.fitted.iter().copied()),
                        colour.stroke_width(2),
                    ))?;
                } else {
                    chart.draw_series(LineSeries::new(
                        s.time_s.iter().copied().zip(residual.iter().copied()),
                        colour.stroke_width(1),
                    ))?;
                }
            }
        }
        Ok(())
    }
}

/// Draws `figure` to `out`.
///
/// # Errors
/// [`crate::Error::Usage`] for a figure without series or a series of fewer than two
/// samples; [`crate::Error::Io`] naming the file if drawing or writing fails.
pub fn fit_figure(figure: &FitFigure<'_>, out: &PlotFile) -> crate::Result<()> {
    if figure.series.is_empty() {
        return Err(crate::Error::Usage("--plot: nothing to draw".into()));
    }
    for s in &figure.series {
        assert!(
            s.measured.len() == s.time_s.len() && s.fitted.len() == s.time_s.len(),
            "fit series lengths differ"
        );
        if s.time_s.len() < 2 {
            return Err(crate::Error::Usage(format!(
                "--plot: {} has {} samples, at least 2 needed",
                s.label,
                s.time_s.len()
            )));
        }
    }
    render(figure, out)
}
