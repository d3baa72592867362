//! Campbell diagram: the flexible natural frequencies against hub speed (MODEL.md §4.2), for
//! stiffening only (`ε = 0`) and with in-plane softening (`ε = 1`) on the same axes.
//!
//! The frequencies come from one [`FemModel`] re-solved at each speed of a uniform grid
//! `0..=Ω_max`; mode `k` is the `k`-th eigenvalue `ω²` in ascending order, so a curve keeps
//! its identity through the sweep. Where the linearised arm loses stability (some `ω² ≤ 0`,
//! MODEL.md §4.2) the grid bracket is refined by bisection to the speed where it happens,
//! the stable-side sample is added to the curves (so a diverging mode is drawn down to where
//! it vanishes) and the range is shaded and labelled in the figure. The `1×` per-revolution
//! line `f = Ω/2π` is drawn for reference (its crossings are the critical speeds), and the
//! exact frequencies at rest (MODEL.md §4.1) are marked on the `Ω = 0` axis as a check on
//! the FEM curves.

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::model::{
    ArmParams, Boundary, Centrifugal, FemModel, MAX_HUB_SPEED_RAD_S, ModelError, exact_spectrum,
};
use crate::plot::output::{
    FONT, Figure, PlotFile, Swatch, legend, legend_width, render, tick, title, title_height,
};
use crate::plot::{MAX_CURVES, SERIES_COLOURS, UNSTABLE_COLOUR};

/// Largest number of grid speeds of a Campbell sweep.
pub const MAX_CAMPBELL_POINTS: usize = 10_001;

/// Bisection steps that refine a stability boundary between two grid speeds (the bracket
/// shrinks by `2⁻⁴⁸`, below the rounding of any speed the grid can hold).
const BISECTION_STEPS: usize = 48;

/// A closed range of hub speeds in rad/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpeedRange {
    /// Lower end in rad/s.
    pub from_rad_s: f64,
    /// Upper end in rad/s.
    pub to_rad_s: f64,
}

/// The frequencies of one centrifugal model along the sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct CampbellCurves {
    /// The centrifugal model.
    pub centrifugal: Centrifugal,
    /// Hub speeds in rad/s, ascending: the grid plus any refined stability boundaries.
    pub speeds_rad_s: Vec<f64>,
    /// `frequencies_hz[k][i]`: mode `k + 1` at `speeds_rad_s[i]` in Hz, `None` where its
    /// `ω² ≤ 0` (it has diverged there).
    pub frequencies_hz: Vec<Vec<Option<f64>>>,
    /// Speed ranges in which the linearised arm is unstable (some `ω² ≤ 0`), ascending.
    pub unstable: Vec<SpeedRange>,
}

impl CampbellCurves {
    /// The lowest speed at which this model turns unstable, if it does within the sweep.
    pub fn onset_rad_s(&self) -> Option<f64> {
        self.unstable.first().map(|r| r.from_rad_s)
    }
}

/// Everything a Campbell diagram shows.
#[derive(Debug, Clone, PartialEq)]
pub struct CampbellDiagram {
    /// Drive-side boundary condition.
    pub boundary: Boundary,
    /// FEM link elements behind the curves.
    pub elements: usize,
    /// Upper end of the sweep in rad/s.
    pub max_speed_rad_s: f64,
    /// Stiffening only (`ε = 0`).
    pub stiffening: CampbellCurves,
    /// Stiffening plus in-plane softening (`ε = 1`).
    pub softening: CampbellCurves,
    /// Exact frequencies at rest in Hz (MODEL.md §4.1), one per mode, ascending.
    pub exact_at_rest_hz: Vec<f64>,
}

/// One sample of a sweep: whether the arm is stable at that speed, and each kept mode's
/// frequency in Hz (`None` where its `ω² ≤ 0`).
type Sample = (bool, Vec<Option<f64>>);

/// Samples the FEM model at one speed, keeping the `modes` lowest eigenvalues.
fn fem_sample(
    fem: &FemModel,
    speed: f64,
    boundary: Boundary,
    centrifugal: Centrifugal,
    modes: usize,
) -> Result<Sample, ModelError> {
    let sol = fem.modes(speed, boundary, centrifugal)?;
    let freqs = sol.omega_sq[..modes]
        .iter()
        .map(|&w2| (w2 > 0.0).then(|| w2.sqrt() / std::f64::consts::TAU))
        .collect();
    Ok((sol.stable, freqs))
}

/// Refines a stability change between `stable_at` (stable) and `unstable_at` (unstable,
/// either side) by bisection; returns the stable-side end of the final bracket with its
/// sample, and the unstable-side end.
fn refine(
    sample: &mut impl FnMut(f64) -> Result<Sample, ModelError>,
    mut stable_at: f64,
    mut unstable_at: f64,
) -> Result<(f64, Vec<Option<f64>>, f64), ModelError> {
    let mut best = sample(stable_at)?.1;
    for _ in 0..BISECTION_STEPS {
        let mid = 0.5 * (stable_at + unstable_at);
        if mid == stable_at || mid == unstable_at {
            break;
        }
        let (stable, freqs) = sample(mid)?;
        if stable {
            stable_at = mid;
            best = freqs;
        } else {
            unstable_at = mid;
        }
    }
    Ok((stable_at, best, unstable_at))
}

/// Sweeps `grid` (ascending) with `sample`, refining every change of stability.
fn sweep(
    grid: &[f64],
    centrifugal: Centrifugal,
    modes: usize,
    mut sample: impl FnMut(f64) -> Result<Sample, ModelError>,
) -> Result<CampbellCurves, ModelError> {
    let mut speeds = Vec::with_capacity(grid.len() + 2);
    let mut columns: Vec<Vec<Option<f64>>> = Vec::with_capacity(grid.len() + 2);
    let mut unstable = Vec::new();
    let mut open_from: Option<f64> = None;
    let mut previous: Option<(f64, bool)> = None;
    for &speed in grid {
        let (stable, freqs) = sample(speed)?;
        match previous {
            Some((prev, true)) if !stable => {
                let (edge, edge_freqs, from) = refine(&mut sample, prev, speed)?;
                if edge > prev {
                    speeds.push(edge);
                    columns.push(edge_freqs);
                }
                open_from = Some(from);
            }
            Some((prev, false)) if stable => {
                let (edge, edge_freqs, to) = refine(&mut sample, speed, prev)?;
                unstable.push(SpeedRange {
                    from_rad_s: open_from.take().unwrap_or(prev),
                    to_rad_s: to,
                });
                if edge < speed {
                    speeds.push(edge);
                    columns.push(edge_freqs);
                }
            }
            None if !stable => open_from = Some(speed),
            _ => {}
        }
        speeds.push(speed);
        columns.push(freqs);
        previous = Some((speed, stable));
    }
    if let (Some(from), Some(&last)) = (open_from, grid.last()) {
        unstable.push(SpeedRange {
            from_rad_s: from,
            to_rad_s: last,
        });
    }
    let frequencies_hz = (0..modes)
        .map(|k| columns.iter().map(|c| c[k]).collect())
        .collect();
    Ok(CampbellCurves {
        centrifugal,
        speeds_rad_s: speeds,
        frequencies_hz,
        unstable,
    })
}

impl CampbellDiagram {
    /// Sweeps `points` equally spaced hub speeds `0..=max_speed_rad_s` with an `elements`-
    /// element FEM model of `arm`, for both centrifugal models, and solves the exact
    /// frequencies at rest; `modes` flexible modes are kept.
    ///
    /// # Errors
    /// [`ModelError::InvalidParameter`] for an invalid arm or element count, `max_speed`
    /// not in `(0, 1e4]` rad/s, `modes` not in `1..=`[`MAX_CURVES`] or more than the FEM
    /// model has, `points` not in `2..=`[`MAX_CAMPBELL_POINTS`]; solver failures.
    pub fn compute(
        arm: &ArmParams,
        boundary: Boundary,
        max_speed_rad_s: f64,
        modes: usize,
        elements: usize,
        points: usize,
    ) -> Result<Self, ModelError> {
        if !(max_speed_rad_s.is_finite()
            && max_speed_rad_s > 0.0
            && max_speed_rad_s <= MAX_HUB_SPEED_RAD_S)
        {
            return Err(ModelError::InvalidParameter {
                name: "max_speed",
                range: "finite, > 0 and <= 10000 rad/s",
                value: max_speed_rad_s,
            });
        }
        if !(2..=MAX_CAMPBELL_POINTS).contains(&points) {
            return Err(ModelError::InvalidParameter {
                name: "points",
                range: "integer in 2..=10001",
                value: points as f64,
            });
        }
        let fem = FemModel::new(arm, elements)?;
        let available = fem.flexible_mode_count(boundary).min(MAX_CURVES);
        if !(1..=available).contains(&modes) {
            return Err(ModelError::InvalidParameter {
                name: "modes",
                range: "1..=10, and at most the FEM model's 2N+1 (free or locked motor) or 2N (rigid joint, locked hub) modes",
                value: modes as f64,
            });
        }
        let step = max_speed_rad_s / (points - 1) as f64;
        let grid: Vec<f64> = (0..points)
            .map(|i| {
                if i + 1 == points {
                    max_speed_rad_s
                } else {
                    i as f64 * step
                }
            })
            .collect();
        let [stiffening, softening] = [Centrifugal::Stiffening, Centrifugal::StiffeningSoftening]
            .map(|c| {
                sweep(&grid, c, modes, |speed| {
                    fem_sample(&fem, speed, boundary, c, modes)
                })
            });
        let (stiffening, softening) = (stiffening?, softening?);
        let exact = exact_spectrum(arm, boundary, Centrifugal::Stiffening, modes)?;
        Ok(Self {
            boundary,
            elements,
            max_speed_rad_s,
            stiffening,
            softening,
            exact_at_rest_hz: exact.frequencies_hz,
        })
    }

    /// Highest frequency anywhere in the diagram, in Hz.
    fn max_frequency_hz(&self) -> f64 {
        [&self.stiffening, &self.softening]
            .iter()
            .flat_map(|c| c.frequencies_hz.iter().flatten().flatten())
            .chain(self.exact_at_rest_hz.iter())
            .copied()
            .fold(0.0, f64::max)
    }
}

/// The connected runs of a curve where the mode is oscillatory.
fn runs(speeds: &[f64], freqs: &[Option<f64>]) -> Vec<Vec<(f64, f64)>> {
    let mut out = Vec::new();
    let mut run = Vec::new();
    for (&s, f) in speeds.iter().zip(freqs) {
        match f {
            Some(f) => run.push((s, *f)),
            None if !run.is_empty() => out.push(std::mem::take(&mut run)),
            None => {}
        }
    }
    if !run.is_empty() {
        out.push(run);
    }
    out
}

/// Opacity of the shading over an unstable speed range.
const UNSTABLE_ALPHA: f64 = 0.15;

/// `c` at opacity `alpha` over white, as one opaque colour (for the legend swatch).
fn on_white(c: RGBColor, alpha: f64) -> RGBColor {
    let mix = |v: u8| (255.0 - alpha * (255.0 - f64::from(v))).round() as u8;
    RGBColor(mix(c.0), mix(c.1), mix(c.2))
}

/// Dash length and gap of the softening curves, in pixels.
const DASH_PX: (u32, u32) = (9, 5);

impl Figure for CampbellDiagram {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        let x_max = self.max_speed_rad_s;
        let y_max = (self.max_frequency_hz() * 1.08).max(1e-3);
        let caption = format!(
            "Campbell diagram: {} boundary (FEM, {} elements)",
            self.boundary.name(),
            self.elements
        );
        let ranges = self.stiffening.unstable.len() + self.softening.unstable.len();
        let (top, body) = root.split_vertically(title_height(ranges.max(1)));
        let grey = RGBColor(150, 150, 150);
        let modes = self.stiffening.frequencies_hz.len();
        let mut key: Vec<(Swatch, String)> = (0..modes)
            .zip(SERIES_COLOURS.iter().cycle())
            .map(|(k, c)| (Swatch::Block(*c), format!("mode {}", k + 1)))
            .collect();
        key.extend([
            (
                Swatch::Line(BLACK),
                "stiffening only (ε = 0), solid".to_string(),
            ),
            (
                Swatch::Dashed(BLACK),
                "with softening (ε = 1), dashed".to_string(),
            ),
            (Swatch::Circle(BLACK), "exact at rest".to_string()),
            (Swatch::ThinLine(grey), "1× per rev, f = Ω/2π".to_string()),
        ]);
        if ranges > 0 {
            key.push((
                Swatch::Block(on_white(UNSTABLE_COLOUR, UNSTABLE_ALPHA)),
                "unstable".to_string(),
            ));
        }
        let labels: Vec<&str> = key.iter().map(|(_, l)| l.as_str()).collect();
        let key_width = legend_width(&body, &labels, body.dim_in_pixel().0 / 3);
        let (plot, side) = body.split_horizontally(body.dim_in_pixel().0 - key_width);
        let mut chart = ChartBuilder::on(&plot)
            .margin(16)
            .margin_right(28)
            .x_label_area_size(48)
            .y_label_area_size(64)
            .build_cartesian_2d(0.0..x_max, 0.0..y_max)?;
        chart
            .configure_mesh()
            .x_desc("hub speed Ω [rad/s]")
            .y_desc("natural frequency f [Hz]")
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 17))
            .light_line_style(RGBColor(235, 235, 235))
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .draw()?;

        // Unstable ranges first, under the curves: shaded, edged and labelled.
        let mut notes = Vec::new();
        for curves in [&self.stiffening, &self.softening] {
            for r in &curves.unstable {
                chart.draw_series(std::iter::once(Rectangle::new(
                    [(r.from_rad_s, 0.0), (r.to_rad_s, y_max)],
                    UNSTABLE_COLOUR.mix(UNSTABLE_ALPHA).filled(),
                )))?;
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![(r.from_rad_s, 0.0), (r.from_rad_s, y_max)],
                    UNSTABLE_COLOUR.stroke_width(2),
                )))?;
                notes.push(format!(
                    "{}: unstable (divergence) for Ω in {:.4} to {:.4} rad/s",
                    curves.centrifugal.name(),
                    r.from_rad_s,
                    r.to_rad_s
                ));
            }
        }
        if notes.is_empty() {
            notes.push(format!("both models stable for Ω in 0 to {x_max} rad/s"));
        }

        // The 1× per-revolution line f = Ω/2π, cut where it leaves the frequency axis.
        let rev_end = x_max.min(y_max * std::f64::consts::TAU);
        chart.draw_series(LineSeries::new(
            [(0.0, 0.0), (rev_end, rev_end / std::f64::consts::TAU)],
            grey.stroke_width(1),
        ))?;

        for (k, colour) in (0..modes).zip(SERIES_COLOURS.iter().cycle()) {
            let c = *colour;
            for run in runs(
                &self.stiffening.speeds_rad_s,
                &self.stiffening.frequencies_hz[k],
            ) {
                chart.draw_series(LineSeries::new(run, c.stroke_width(2)))?;
            }
            for run in runs(
                &self.softening.speeds_rad_s,
                &self.softening.frequencies_hz[k],
            ) {
                chart.draw_series(DashedLineSeries::new(
                    run,
                    DASH_PX.0,
                    DASH_PX.1,
                    c.stroke_width(2),
                ))?;
            }
        }
        chart.draw_series(
            self.exact_at_rest_hz
                .iter()
                .map(|&f| Circle::new((0.0, f), 5, BLACK.stroke_width(2))),
        )?;

        // The key beside the chart, level with the top of the plot.
        let plot_top = chart.plotting_area().get_pixel_range().1.start - side.get_base_pixel().1;
        legend(&side, &key, plot_top)?;
        let colour = if ranges == 0 {
            RGBColor(60, 60, 60)
        } else {
            UNSTABLE_COLOUR
        };
        title(top, &caption, &notes, colour)
    }
}

/// Draws `diagram` to `out`.
///
/// # Errors
/// [`crate::Error::Io`] naming the file if drawing or writing fails.
pub fn campbell(diagram: &CampbellDiagram, out: &PlotFile) -> crate::Result<()> {
    render(diagram, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A one-mode spectrum `ω² = a − Ω²` (the locked-hub softening shift of MODEL.md §4.2
    /// taken to a mode with no stiffening): stable exactly for `Ω < √a`.
    fn diverging(a: f64) -> impl FnMut(f64) -> Result<Sample, ModelError> {
        move |w: f64| {
            let w2 = a - w * w;
            Ok((
                w2 > 0.0,
                vec![(w2 > 0.0).then(|| w2.sqrt() / std::f64::consts::TAU)],
            ))
        }
    }

    #[test]
    fn onset_is_refined_to_where_the_mode_vanishes() {
        let grid: Vec<f64> = (0..=10).map(|i| f64::from(i) * 2.0).collect();
        let c = sweep(&grid, Centrifugal::StiffeningSoftening, 1, diverging(110.0)).unwrap();
        let onset = 110.0_f64.sqrt();
        assert_eq!(c.unstable.len(), 1);
        let r = c.unstable[0];
        // 48 halvings of the 2 rad/s bracket: 7e-15 rad/s, at the rounding of Ω ≈ 10.
        assert!((r.from_rad_s - onset).abs() < 1e-13, "{r:?}");
        assert_eq!(r.to_rad_s, 20.0);
        assert_eq!(c.onset_rad_s(), Some(r.from_rad_s));
        // The stable side of the bracket is inserted, so the curve runs down to f ≈ 0.
        assert_eq!(c.speeds_rad_s.len(), grid.len() + 1);
        let k = c
            .speeds_rad_s
            .iter()
            .position(|&w| w > 10.0 && w < 12.0)
            .unwrap();
        let f = c.frequencies_hz[0][k].unwrap();
        assert!(f < 1e-5, "f at onset {f}");
        assert!(c.frequencies_hz[0][k + 1].is_none());
    }

    #[test]
    fn a_range_that_restabilises_is_closed_on_both_sides() {
        // ω² = (Ω − 3)(Ω − 5) + 0 … negative exactly on (3, 5).
        let sample = |w: f64| {
            let w2 = (w - 3.0) * (w - 5.0);
            Ok((w2 > 0.0, vec![(w2 > 0.0).then(|| w2.sqrt())]))
        };
        let grid: Vec<f64> = (0..=8).map(f64::from).map(|i| i + 0.5).collect();
        let c = sweep(&grid, Centrifugal::StiffeningSoftening, 1, sample).unwrap();
        assert_eq!(c.unstable.len(), 1);
        let r = c.unstable[0];
        assert!(
            (r.from_rad_s - 3.0).abs() < 1e-13 && (r.to_rad_s - 5.0).abs() < 1e-13,
            "{r:?}"
        );
        assert_eq!(c.speeds_rad_s.len(), grid.len() + 2);
        assert!(c.speeds_rad_s.windows(2).all(|p| p[0] < p[1]));
        let runs = runs(&c.speeds_rad_s, &c.frequencies_hz[0]);
        assert_eq!(runs.len(), 2);
    }

    #[test]
    fn unstable_from_the_start_and_stable_throughout() {
        let grid = [0.0, 1.0, 2.0];
        let c = sweep(&grid, Centrifugal::Stiffening, 1, diverging(-1.0)).unwrap();
        assert_eq!(
            c.unstable,
            vec![SpeedRange {
                from_rad_s: 0.0,
                to_rad_s: 2.0
            }]
        );
        assert!(runs(&c.speeds_rad_s, &c.frequencies_hz[0]).is_empty());
        let c = sweep(&grid, Centrifugal::Stiffening, 1, diverging(100.0)).unwrap();
        assert!(c.unstable.is_empty() && c.onset_rad_s().is_none());
        assert_eq!(c.speeds_rad_s, grid);
    }
}
