//! Time history of a simulation: hub angle, tip deflection and drive torque against time, in
//! three stacked panels on a shared time axis.

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::model::ModelError;
use crate::plot::SERIES_COLOURS;
use crate::plot::output::{FONT, Figure, PlotFile, render, tick, title, title_height};

/// A simulated time history, borrowed from the simulation's samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeHistory<'a> {
    /// Sample times in s, ascending.
    pub time_s: &'a [f64],
    /// Hub angle `θ` in rad at each time.
    pub hub_angle_rad: &'a [f64],
    /// Tip deflection `w(L)` in m at each time.
    pub tip_deflection_m: &'a [f64],
    /// Drive (motor) torque `τ` in N·m at each time.
    pub torque_n_m: &'a [f64],
}

impl TimeHistory<'_> {
    /// Checks the history can be drawn: at least two samples, every value finite, times
    /// strictly ascending.
    ///
    /// # Panics
    /// If the four slices differ in length (a programming error).
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] named `time_s` for fewer than two samples or times
    /// not strictly ascending; [`ModelError::Diverged`] at the first time with a non-finite
    /// value.
    #[track_caller]
    pub fn validate(&self) -> Result<(), ModelError> {
        let n = self.time_s.len();
        assert!(
            self.hub_angle_rad.len() == n
                && self.tip_deflection_m.len() == n
                && self.torque_n_m.len() == n,
            "time history columns differ in length"
        );
        if n < 2 {
            return Err(ModelError::InvalidParameter {
                name: "time_s",
                range: "at least 2 samples",
                value: n as f64,
            });
        }
        for i in 0..n {
            let t = self.time_s[i];
            let finite = t.is_finite()
                && self.hub_angle_rad[i].is_finite()
                && self.tip_deflection_m[i].is_finite()
                && self.torque_n_m[i].is_finite();
            if !finite {
                return Err(ModelError::Diverged { t });
            }
            // Both times are finite here, so `<=` is the negation of "ascending".
            if i > 0 && t <= self.time_s[i - 1] {
                return Err(ModelError::InvalidParameter {
                    name: "time_s",
                    range: "strictly ascending",
                    value: t,
                });
            }
        }
        Ok(())
    }
}

/// `lo..hi` of `values` widened by 5 % (or by a small margin around a constant).
fn value_range(values: &[f64]) -> std::ops::Range<f64> {
    let (lo, hi) = values
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    let span = hi - lo;
    let pad = if span > 1e-12 * hi.abs().max(lo.abs()) && span > 0.0 {
        0.05 * span
    } else {
        (0.05 * hi.abs()).max(1e-6)
    };
    (lo - pad)..(hi + pad)
}

impl Figure for TimeHistory<'_> {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let t0 = self.time_s[0];
        let t1 = self.time_s[self.time_s.len() - 1];
        let (top, body) = root.split_vertically(title_height(0));
        title(
            top,
            "Simulation: hub angle, tip deflection and drive torque",
            &[],
            BLACK,
        )?;
        let panels = body.split_evenly((3, 1));
        let rows: [(&[f64], &str); 3] = [
            (self.hub_angle_rad, "hub angle θ [rad]"),
            (self.tip_deflection_m, "tip deflection w(L) [m]"),
            (self.torque_n_m, "torque τ [N·m]"),
        ];
        for (i, ((values, label), area)) in rows.iter().zip(&panels).enumerate() {
            let last = i + 1 == rows.len();
            let mut chart = ChartBuilder::on(area)
                .margin_left(16)
                .margin_right(24)
                .margin_top(8)
                .x_label_area_size(if last { 48 } else { 24 })
                .y_label_area_size(88)
                .build_cartesian_2d(t0..t1, value_range(values))?;
            let mut mesh = chart.configure_mesh();
            mesh.y_desc(*label)
                .label_style((FONT, 14))
                .axis_desc_style((FONT, 16))
                .light_line_style(RGBColor(235, 235, 235))
                .x_label_formatter(&tick)
                .y_label_formatter(&tick);
            if last {
                mesh.x_desc("time t [s]");
            }
            mesh.draw()?;
            chart.draw_series(LineSeries::new(
                self.time_s.iter().copied().zip(values.iter().copied()),
                SERIES_COLOURS[i].stroke_width(2),
            ))?;
        }
        Ok(())
    }
}

/// Draws `history` to `out`.
///
/// # Errors
/// [`crate::Error::Model`] if [`TimeHistory::validate`] refuses it; [`crate::Error::Io`]
/// naming the file if drawing or writing fails.
pub fn time_history(history: &TimeHistory<'_>, out: &PlotFile) -> crate::Result<()> {
    history.validate()?;
    render(history, out)
}
