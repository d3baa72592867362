//! Time history of a simulation: hub angle, tip deflection and drive torque against time, in
//! three stacked panels on a shared time axis.
//!
//! A long history is drawn through its min/max envelope: the samples are binned by time into
//! one bin per horizontal pixel and each bin contributes its lowest and its highest sample
//! (in time order), so every peak and trough a pixel column could show is kept while the
//! file stays a few thousand points per curve.

use plotters::coord::Shift;
use plotters::prelude::*;

use std::path::Path;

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

/// The points of `(time, values)` to draw across `bins` pixel columns: all of them when
/// there are at most `4·bins`, else the min/max envelope (the first and last sample kept).
fn envelope(time: &[f64], values: &[f64], bins: usize) -> Vec<(f64, f64)> {
    let n = time.len();
    if n <= 4 * bins.max(1) {
        return time.iter().copied().zip(values.iter().copied()).collect();
    }
    let (t0, t1) = (time[0], time[n - 1]);
    let mut out = Vec::with_capacity(2 * bins + 2);
    out.push((t0, values[0]));
    let mut start = 1;
    for b in 1..=bins {
        let edge = t0 + (t1 - t0) * b as f64 / bins as f64;
        let mut end = start;
        while end < n - 1 && (time[end] < edge || b == bins) {
            end += 1;
        }
        if end > start {
            let slice = &values[start..end];
            let (mut lo, mut hi) = (0, 0);
            for (i, v) in slice.iter().enumerate() {
                if *v < slice[lo] {
                    lo = i;
                }
                if *v > slice[hi] {
                    hi = i;
                }
            }
            let (a, z) = (lo.min(hi), lo.max(hi));
            out.push((time[start + a], values[start + a]));
            if z != a {
                out.push((time[start + z], values[start + z]));
            }
        }
        start = end;
    }
    out.push((t1, values[n - 1]));
    out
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
            let bins = chart.plotting_area().dim_in_pixel().0 as usize;
            chart.draw_series(LineSeries::new(
                envelope(self.time_s, values, bins),
                SERIES_COLOURS[i].stroke_width(2),
            ))?;
        }
        Ok(())
    }
}

/// A time history collected sample by sample during a run, then drawn to its file.
#[derive(Debug, Clone)]
pub struct HistoryPlot {
    out: PlotFile,
    time_s: Vec<f64>,
    hub_angle_rad: Vec<f64>,
    tip_deflection_m: Vec<f64>,
    torque_n_m: Vec<f64>,
}

impl HistoryPlot {
    /// Figure size of a history plot in pixels.
    pub const SIZE_PX: (u32, u32) = (1024, 900);

    /// An empty history to be drawn to `path` (the `--plot` flag) at [`HistoryPlot::SIZE_PX`].
    ///
    /// # Errors
    /// [`crate::Error::Usage`] naming `--plot` for an extension other than `.svg` / `.png`,
    /// so that a bad name is refused before the run.
    pub fn new(path: &Path) -> crate::Result<Self> {
        Ok(Self {
            out: PlotFile::new(path, "--plot", Self::SIZE_PX.0, Self::SIZE_PX.1)?,
            time_s: Vec::new(),
            hub_angle_rad: Vec::new(),
            tip_deflection_m: Vec::new(),
            torque_n_m: Vec::new(),
        })
    }

    /// Appends one sample: time in s, hub angle in rad, tip deflection in m, torque in N·m.
    pub fn push(
        &mut self,
        time_s: f64,
        hub_angle_rad: f64,
        tip_deflection_m: f64,
        torque_n_m: f64,
    ) {
        self.time_s.push(time_s);
        self.hub_angle_rad.push(hub_angle_rad);
        self.tip_deflection_m.push(tip_deflection_m);
        self.torque_n_m.push(torque_n_m);
    }

    /// The samples so far.
    pub fn history(&self) -> TimeHistory<'_> {
        TimeHistory {
            time_s: &self.time_s,
            hub_angle_rad: &self.hub_angle_rad,
            tip_deflection_m: &self.tip_deflection_m,
            torque_n_m: &self.torque_n_m,
        }
    }

    /// Draws the samples to the file.
    ///
    /// # Errors
    /// As [`time_history`].
    pub fn write(&self) -> crate::Result<()> {
        time_history(&self.history(), &self.out)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_histories_are_drawn_whole() {
        let t = [0.0, 1.0, 2.0];
        let v = [3.0, -1.0, 2.0];
        assert_eq!(
            envelope(&t, &v, 1),
            vec![(0.0, 3.0), (1.0, -1.0), (2.0, 2.0)]
        );
    }

    #[test]
    fn envelope_keeps_every_bins_extremes_in_time_order() {
        let n = 100_001;
        let t: Vec<f64> = (0..n).map(|i| i as f64 * 1e-3).collect();
        let mut v: Vec<f64> = t
            .iter()
            .map(|t| (2.0 * std::f64::consts::PI * 7.0 * t).sin())
            .collect();
        v[54_321] = 5.0;
        v[77_777] = -4.0;
        let bins = 250;
        let e = envelope(&t, &v, bins);
        assert!(e.len() <= 2 * bins + 2, "{}", e.len());
        assert!(e.windows(2).all(|p| p[0].0 < p[1].0), "time order");
        assert_eq!(e[0], (0.0, v[0]));
        assert_eq!(e[e.len() - 1], (t[n - 1], v[n - 1]));
        assert!(e.contains(&(t[54_321], 5.0)) && e.contains(&(t[77_777], -4.0)));
        // Per bin, the envelope's range is the data's range.
        let width = t[n - 1] / bins as f64;
        for b in 0..bins {
            let (a, z) = (b as f64 * width, (b + 1) as f64 * width);
            let inside = |p: &(f64, f64)| p.0 > a && p.0 < z;
            let data = t.iter().zip(&v).filter(|(t, _)| inside(&(**t, 0.0)));
            let (dlo, dhi) = data.fold((f64::MAX, f64::MIN), |(l, h), (_, v)| {
                (l.min(*v), h.max(*v))
            });
            let (elo, ehi) = e
                .iter()
                .filter(|p| inside(p))
                .fold((f64::MAX, f64::MIN), |(l, h), p| (l.min(p.1), h.max(p.1)));
            assert_eq!((elo, ehi), (dlo, dhi), "bin {b}");
        }
    }
}
