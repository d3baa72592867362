//! The weighted least-squares fit of the model to a record (MODEL.md §7).
//!
//! Minimises `J(p) = Σ_y Σ_k ((ŷ_k(p) − y_k) / σ_y)²` over the chosen parameters (in scaled
//! coordinates, inside their `PARAMS` ranges) and the initial hub angle (always; with
//! [`FitOptions::fit_initial_state`] also the joint twist and both speeds), by
//! Levenberg–Marquardt with central finite-difference Jacobians (the integrator iterates its
//! stages to round-off, so the simulation is smooth in the parameters far below the 1e-6
//! difference step).
//!
//! Oscillatory records make `J` multimodal, so the horizon grows: the first fit covers three
//! periods of the start model's lowest flexible mode after the torque first moves, each next
//! one 1.6 times as long from the last optimum, the final one the whole record. The noise
//! `σ_y` of each output is the given one, or the RMS residual of the previous stage (at the
//! start, of the start values); the final stage is repeated until the estimates settle.
//!
//! At the optimum, with the weighted Jacobian `Jr` and `s² = J / (N − n)`, the covariance of
//! the estimates is `s² (JrᵀJr)⁻¹`.

use nalgebra::{DMatrix, DVector};

use super::IdentifyError;
use super::lm::{LeastSquares, LmOptions, LmOutcome, LmStatus, minimise};
use super::params::{Parameter, Scaling};
use super::record::{Output, Record};
use super::simulate::{InitialState, Prediction, Simulator};
use crate::model::{ModelError, TwinSettings};

/// Measured values needed per estimated quantity.
pub const SAMPLES_PER_UNKNOWN: usize = 10;
/// Largest |correlation| with another parameter before the pair is flagged.
pub const CORRELATION_FLAG: f64 = 0.95;
/// Largest standard error, as a fraction of the value, before a parameter is flagged.
pub const RELATIVE_ERROR_FLAG: f64 = 0.1;
/// Growth of the horizon from one stage to the next.
const HORIZON_GROWTH: f64 = 1.6;
/// Periods of the lowest flexible mode in the first stage.
const FIRST_PERIODS: f64 = 3.0;
/// Most repetitions of the final stage while the noise estimates settle.
const REWEIGHTS: usize = 4;
/// Relative change of every noise estimate below which they have settled.
const REWEIGHT_TOL: f64 = 0.02;
/// Finite-difference step in the scaled coordinates.
const FD_STEP: f64 = 1e-6;

/// What to fit and how.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FitOptions {
    /// Configuration names of the parameters to estimate (see [`super::FITTABLE`]).
    pub parameters: Vec<String>,
    /// Known noise `σ` of some outputs (the others are estimated from the residuals).
    pub noise: Vec<(Output, f64)>,
    /// Also estimate the joint twist and both speeds at the first sample (else at rest).
    pub fit_initial_state: bool,
    /// Iteration limit of the final stage (default 100 when 0).
    pub max_iterations: usize,
}

/// One estimated parameter.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    /// The name (a configuration name, or `initial.*` for the initial state).
    pub name: String,
    /// The estimate.
    pub value: f64,
    /// Its standard error (`inf` if the data do not determine it).
    pub std_error: f64,
    /// The start value.
    pub initial: f64,
    /// Why the data cannot tell it apart, if they cannot (empty when they can).
    pub flags: Vec<String>,
}

impl Estimate {
    /// The 95 % interval `value ± 1.96 σ`.
    pub fn interval95(&self) -> (f64, f64) {
        (
            self.value - 1.96 * self.std_error,
            self.value + 1.96 * self.std_error,
        )
    }
}

/// The outcome of [`fit`].
#[derive(Debug, Clone)]
pub struct Fit {
    /// The physical parameters, in the order asked for.
    pub parameters: Vec<Estimate>,
    /// The initial-state estimates (`initial.angle`, and with `fit_initial_state`
    /// `initial.twist`, `initial.motor_speed`, `initial.hub_speed`).
    pub initial_state: Vec<Estimate>,
    /// Correlation matrix of the physical parameters (rows in the order of `parameters`).
    pub correlation: Vec<Vec<f64>>,
    /// RMS residual of each measured output (its unit).
    pub residual_rms: Vec<(Output, f64)>,
    /// The noise `σ` each output was weighted with, and whether it was estimated.
    pub noise: Vec<(Output, f64, bool)>,
    /// Levenberg–Marquardt iterations over all stages.
    pub iterations: usize,
    /// Whether the final stage converged.
    pub converged: bool,
    /// Why the final stage stopped.
    pub status: LmStatus,
    /// The horizons of the stages, s after the first sample.
    pub horizons: Vec<f64>,
    /// The settings with the estimates in.
    pub settings: TwinSettings,
    /// The fitted initial state.
    pub initial: InitialState,
    /// The fitted model's prediction of every measured series (whole record).
    pub prediction: Prediction,
    /// `J / (N − n)` at the optimum.
    pub reduced_chi_square: f64,
}

/// The least-squares problem of one stage.
struct Problem<'r> {
    sim: Simulator<'r>,
    record: &'r Record,
    base: TwinSettings,
    params: Vec<&'static Parameter>,
    scalings: Vec<Scaling>,
    fit_init: bool,
    horizon: f64,
    sigma: Vec<f64>,
    /// The prediction at the point and horizon of `pred_at`: the last point evaluated (a
    /// trial step, or the accepted point the solver then asks the Jacobian at).
    pred: Prediction,
    pred_at: Option<(Vec<f64>, f64)>,
    /// The prediction at a finite-difference point, apart from `pred`.
    fd_pred: Prediction,
    plus: DVector<f64>,
    minus: DVector<f64>,
}

impl Problem<'_> {
    fn unknowns(&self) -> usize {
        self.params.len() + if self.fit_init { 4 } else { 1 }
    }

    fn decode(&self, x: &[f64]) -> (TwinSettings, InitialState) {
        let mut s = self.base;
        for (i, p) in self.params.iter().enumerate() {
            p.set(&mut s, self.scalings[i].to_p(x[i]));
        }
        let n = self.params.len();
        let mut init = InitialState {
            angle: x[n],
            ..InitialState::default()
        };
        if self.fit_init {
            init.twist = x[n + 1] * 1e-3;
            init.motor_speed = x[n + 2];
            init.hub_speed = x[n + 3];
        }
        (s, init)
    }

    /// Makes `pred` the prediction at `x` over the current horizon (simulating only if it is
    /// not that already: the simulation is deterministic).
    fn predict(&mut self, x: &[f64]) -> Result<(), ModelError> {
        if self
            .pred_at
            .as_ref()
            .is_some_and(|(at, h)| at == x && *h == self.horizon)
        {
            return Ok(());
        }
        self.pred_at = None;
        let (s, init) = self.decode(x);
        self.sim.run(&s, &init, self.horizon, &mut self.pred)?;
        self.pred_at = Some((x.to_vec(), self.horizon));
        Ok(())
    }

    /// Writes the prediction at `x` into `fd_pred`, leaving `pred` as it is.
    fn predict_fd(&mut self, x: &[f64]) -> Result<(), ModelError> {
        let (s, init) = self.decode(x);
        self.sim.run(&s, &init, self.horizon, &mut self.fd_pred)
    }
}

/// The weighted residuals `(ŷ − y) / σ` of `pred` against `record`, series after series.
fn pack(record: &Record, sigma: &[f64], pred: &Prediction, out: &mut DVector<f64>) {
    let len: usize = pred.values.iter().map(Vec::len).sum();
    if out.len() != len {
        *out = DVector::zeros(len);
    }
    let mut k = 0;
    for (i, (_, series)) in record.outputs.iter().enumerate() {
        for (j, v) in pred.values[i].iter().enumerate() {
            out[k] = (v - series.value[j]) / sigma[i];
            k += 1;
        }
    }
}

impl LeastSquares for Problem<'_> {
    type Error = ModelError;

    fn residuals(&mut self, x: &[f64], out: &mut DVector<f64>) -> Result<(), ModelError> {
        self.predict(x)?;
        pack(self.record, &self.sigma, &self.pred, out);
        Ok(())
    }

    fn jacobian(
        &mut self,
        x: &[f64],
        r: &DVector<f64>,
        jac: &mut DMatrix<f64>,
    ) -> Result<(), ModelError> {
        let n = x.len();
        if jac.shape() != (r.len(), n) {
            *jac = DMatrix::zeros(r.len(), n);
        }
        let angle = self.params.len();
        // The initial angle, analytically: angles shift by it, the tip position turns by it.
        self.predict(x)?;
        let mut k = 0;
        for (i, (output, _)) in self.record.outputs.iter().enumerate() {
            for m in 0..self.pred.values[i].len() {
                let d = match output {
                    Output::MotorAngle | Output::HubAngle => 1.0,
                    Output::TipX => -self.pred.other_tip[i][m],
                    Output::TipY => self.pred.other_tip[i][m],
                    _ => 0.0,
                };
                jac[(k, angle)] = d / self.sigma[i];
                k += 1;
            }
        }
        let mut xs = x.to_vec();
        let mut plus = std::mem::take(&mut self.plus);
        let mut minus = std::mem::take(&mut self.minus);
        for j in 0..n {
            if j == angle {
                continue;
            }
            let lower = if j < angle {
                let (lo, _, _) = self.params[j].bounds();
                self.scalings[j].x_bounds(lo, f64::INFINITY).0
            } else {
                f64::NEG_INFINITY
            };
            let central = x[j] - FD_STEP >= lower;
            xs[j] = x[j] + FD_STEP;
            self.predict_fd(&xs)?;
            pack(self.record, &self.sigma, &self.fd_pred, &mut plus);
            if central {
                xs[j] = x[j] - FD_STEP;
                self.predict_fd(&xs)?;
                pack(self.record, &self.sigma, &self.fd_pred, &mut minus);
                jac.set_column(j, &((&plus - &minus) / (2.0 * FD_STEP)));
            } else {
                jac.set_column(j, &((&plus - r) / FD_STEP));
            }
            xs[j] = x[j];
        }
        self.plus = plus;
        self.minus = minus;
        Ok(())
    }
}

/// RMS of each series' residuals in `pred` over the samples it holds.
fn residual_rms(record: &Record, pred: &Prediction) -> Vec<f64> {
    record
        .outputs
        .iter()
        .enumerate()
        .map(|(i, (_, s))| {
            let v = &pred.values[i];
            if v.is_empty() {
                return 0.0;
            }
            let ss: f64 = v.iter().zip(&s.value).map(|(a, b)| (a - b).powi(2)).sum();
            (ss / v.len() as f64).sqrt()
        })
        .collect()
}

/// A noise estimate kept away from zero: a noise-free series would otherwise get an infinite
/// weight.
fn floor_sigma(sigma: f64, series: &[f64]) -> f64 {
    let scale = series.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    sigma.max(1e-9 * scale).max(1e-15)
}

/// Fits `options.parameters` of `base` (the start values) to `record`.
///
/// # Errors
/// [`IdentifyError::UnknownParameter`], [`IdentifyError::Duplicate`] and
/// [`IdentifyError::StartOutOfRange`] for a bad parameter list; [`IdentifyError::Data`] for a
/// record that fails [`Record::validate`] or has too few samples
/// ([`SAMPLES_PER_UNKNOWN`] per estimated quantity); [`IdentifyError::Model`] if the start
/// values cannot be simulated. A fit that does not converge is not an error: see
/// [`Fit::converged`].
pub fn fit(
    record: &Record,
    base: &TwinSettings,
    options: &FitOptions,
) -> Result<Fit, IdentifyError> {
    record.validate(&|k, t| format!("sample {k} (t = {t} s)"))?;
    let params = chosen_parameters(base, options)?;
    let unknowns = params.len() + if options.fit_initial_state { 4 } else { 1 };
    check_data(record, options, params.len(), unknowns)?;
    let start = Start::new(&params, base, options.fit_initial_state);
    let mut sim = Simulator::new(record);
    let horizons = stage_horizons(record, base, &mut sim)?;
    let given: Vec<Option<f64>> = record
        .outputs
        .iter()
        .map(|(o, _)| options.noise.iter().find(|(g, _)| g == o).map(|(_, s)| *s))
        .collect();
    let mut problem = Problem {
        sim,
        record,
        base: *base,
        params: params.clone(),
        scalings: start.scalings.clone(),
        fit_init: options.fit_initial_state,
        horizon: horizons[0],
        sigma: vec![1.0; record.outputs.len()],
        pred: Prediction::default(),
        pred_at: None,
        fd_pred: Prediction::default(),
        plus: DVector::zeros(0),
        minus: DVector::zeros(0),
    };
    debug_assert_eq!(problem.unknowns(), unknowns);
    let mut x = start.x.clone();
    problem.predict(&x)?;
    problem.reweight(&given);
    let (out, iterations) = run_stages(&mut problem, &horizons, &start, &given, options, &mut x)?;
    let (cov, s2) = covariance(&mut problem, &x)?;
    let se = standard_errors(&cov, &start.scalings, &x);
    let (settings, initial) = problem.decode(&x);
    let n = params.len();
    let parameters = parameter_estimates(&params, &settings, base, &start, &x, &cov, &se);
    let initial_state = initial_estimates(&initial, &se[n..], options.fit_initial_state);
    let correlation = (0..n)
        .map(|i| {
            (0..n)
                .map(|j| if i == j { 1.0 } else { correlation(&cov, i, j) })
                .collect()
        })
        .collect();
    let rms = residual_rms(record, &problem.pred);
    Ok(Fit {
        parameters,
        initial_state,
        correlation,
        residual_rms: record.outputs.iter().map(|(o, _)| *o).zip(rms).collect(),
        noise: record
            .outputs
            .iter()
            .enumerate()
            .map(|(i, (o, _))| (*o, problem.sigma[i], given[i].is_none()))
            .collect(),
        iterations,
        converged: out.status.converged(),
        status: out.status,
        horizons,
        settings,
        initial,
        prediction: problem.pred.clone(),
        reduced_chi_square: s2,
    })
}

/// The parameters named in `options`, each once, with start values in `base` inside their
/// ranges.
fn chosen_parameters(
    base: &TwinSettings,
    options: &FitOptions,
) -> Result<Vec<&'static Parameter>, IdentifyError> {
    if options.parameters.is_empty() {
        return Err(IdentifyError::NoParameters);
    }
    let mut params: Vec<&'static Parameter> = Vec::new();
    for name in &options.parameters {
        let p = Parameter::named(name)?;
        if params.iter().any(|q| q.name == p.name) {
            return Err(IdentifyError::Duplicate { name: name.clone() });
        }
        params.push(p);
    }
    for p in &params {
        let v = p.get(base);
        let (lo, hi, open) = p.bounds();
        let ok = v.is_finite() && v <= hi && if open { v > lo } else { v >= lo };
        if !ok {
            return Err(IdentifyError::StartOutOfRange {
                name: p.name,
                range: p.range_text(),
                value: v,
            });
        }
    }
    Ok(params)
}

/// That `record` has [`SAMPLES_PER_UNKNOWN`] measured values per estimated quantity
/// (`unknowns`, of which `n_params` parameters) and that the given noise levels are usable.
fn check_data(
    record: &Record,
    options: &FitOptions,
    n_params: usize,
    unknowns: usize,
) -> Result<(), IdentifyError> {
    let needed = SAMPLES_PER_UNKNOWN * unknowns;
    if record.measurements() < needed {
        let columns: Vec<&str> = record.outputs.iter().map(|(o, _)| o.column()).collect();
        return Err(IdentifyError::data(
            &columns.join(", "),
            "the record".into(),
            format!(
                "too few samples: {} measured values for {} estimated quantities ({} parameters \
                 and the initial state), at least {needed} needed ({SAMPLES_PER_UNKNOWN} per \
                 quantity)",
                record.measurements(),
                unknowns,
                n_params
            ),
        ));
    }
    for (o, s) in &options.noise {
        if !(s.is_finite() && *s > 0.0) {
            return Err(IdentifyError::data(
                o.column(),
                "--noise".into(),
                format!("allowed finite, > 0, got {s}"),
            ));
        }
    }
    Ok(())
}

/// The scaled coordinates of the fit: each parameter's scaling, the start point (the start
/// values, the initial state at rest) and the bounds (the parameters' ranges; the initial
/// state is free).
struct Start {
    scalings: Vec<Scaling>,
    x: Vec<f64>,
    lower: Vec<f64>,
    upper: Vec<f64>,
}

impl Start {
    fn new(params: &[&'static Parameter], base: &TwinSettings, fit_init: bool) -> Self {
        let scalings: Vec<Scaling> = params.iter().map(|p| p.scaling(p.get(base))).collect();
        let mut x: Vec<f64> = params
            .iter()
            .zip(&scalings)
            .map(|(p, s)| s.to_x(p.get(base)))
            .collect();
        x.push(0.0);
        if fit_init {
            x.extend([0.0; 3]);
        }
        let mut lower = Vec::with_capacity(x.len());
        let mut upper = Vec::with_capacity(x.len());
        for (p, s) in params.iter().zip(&scalings) {
            let (lo, hi, _) = p.bounds();
            let (a, b) = s.x_bounds(lo, hi);
            lower.push(a);
            upper.push(b);
        }
        for _ in params.len()..x.len() {
            lower.push(f64::NEG_INFINITY);
            upper.push(f64::INFINITY);
        }
        Self {
            scalings,
            x,
            lower,
            upper,
        }
    }
}

/// The horizons of the stages, s after the first sample: three periods of the start model's
/// lowest flexible mode after the torque first moves, then growing to the whole record.
fn stage_horizons(
    record: &Record,
    base: &TwinSettings,
    sim: &mut Simulator<'_>,
) -> Result<Vec<f64>, IdentifyError> {
    let t0 = sim.start_time();
    let total = record.end_time() - t0;
    let f1 = sim
        .model(base)?
        .retained_frequencies_hz()
        .first()
        .copied()
        .unwrap_or(1.0);
    let first_torque = record
        .torque
        .time
        .iter()
        .zip(&record.torque.value)
        .find(|(_, v)| **v != 0.0)
        .map_or(t0, |(t, _)| *t);
    let mut horizons = Vec::new();
    let mut h = (first_torque - t0) + FIRST_PERIODS / f1.max(1e-3);
    while h < total {
        horizons.push(h);
        h = (first_torque - t0) + (h - (first_torque - t0)) * HORIZON_GROWTH;
    }
    horizons.push(total);
    Ok(horizons)
}

impl Problem<'_> {
    /// Sets the noise of each output to the given one, or else to the RMS residual of
    /// `pred` (floored); returns the largest relative change of an estimated one.
    fn reweight(&mut self, given: &[Option<f64>]) -> f64 {
        let rms = residual_rms(self.record, &self.pred);
        let mut change = 0.0f64;
        for i in 0..rms.len() {
            if let Some(s) = given[i] {
                self.sigma[i] = s;
            } else {
                let s = floor_sigma(rms[i], &self.record.outputs[i].1.value);
                change = change.max((s / self.sigma[i] - 1.0).abs());
                self.sigma[i] = s;
            }
        }
        change
    }
}

/// Minimises over each horizon in turn from `x`, leaving the optimum in `x` and `pred` and
/// the noise re-estimated there; the final stage is repeated until the noise estimates
/// settle. Returns the last outcome and the iterations over all stages.
fn run_stages(
    problem: &mut Problem<'_>,
    horizons: &[f64],
    start: &Start,
    given: &[Option<f64>],
    options: &FitOptions,
    x: &mut Vec<f64>,
) -> Result<(LmOutcome, usize), IdentifyError> {
    let mut iterations = 0;
    let last = horizons.len() - 1;
    let mut outcome = None;
    for (stage, &horizon) in horizons.iter().enumerate() {
        problem.horizon = horizon;
        let final_stage = stage == last;
        let opts = if final_stage {
            LmOptions {
                max_iterations: if options.max_iterations == 0 {
                    100
                } else {
                    options.max_iterations
                },
                ..LmOptions::default()
            }
        } else {
            LmOptions {
                max_iterations: 30,
                ftol: 1e-6,
                xtol: 1e-6,
                gtol: 1e-8,
            }
        };
        let reps = if final_stage { REWEIGHTS } else { 1 };
        for _ in 0..reps {
            let out = minimise(problem, x, &start.lower, &start.upper, &opts)?;
            iterations += out.iterations;
            x.clone_from(&out.x);
            problem.predict(x)?;
            let change = problem.reweight(given);
            outcome = Some(out);
            if change < REWEIGHT_TOL {
                break;
            }
        }
    }
    Ok((outcome.expect("at least one stage ran"), iterations))
}

/// The covariance `s² (JrᵀJr)⁻¹` of the estimates in the scaled coordinates at the optimum
/// `x` (infinite if `JrᵀJr` is singular) and `s² = J / (N − n)`, from the residuals and
/// Jacobian with the final weights.
fn covariance(problem: &mut Problem<'_>, x: &[f64]) -> Result<(DMatrix<f64>, f64), IdentifyError> {
    let mut r = DVector::zeros(0);
    problem.residuals(x, &mut r)?;
    let mut jac = DMatrix::zeros(r.len(), x.len());
    problem.jacobian(x, &r, &mut jac)?;
    let cost = r.norm_squared();
    let dof = (r.len() as f64 - x.len() as f64).max(1.0);
    let s2 = cost / dof;
    let cov = jac
        .tr_mul(&jac)
        .cholesky()
        .map(|c| c.inverse() * s2)
        .unwrap_or_else(|| DMatrix::from_element(x.len(), x.len(), f64::INFINITY));
    Ok((cov, s2))
}

/// The standard errors of the unknowns at `x` in their own units (the twist in rad, the
/// coordinate `x` of it in mrad), from the covariance `cov` in the scaled coordinates.
fn standard_errors(cov: &DMatrix<f64>, scalings: &[Scaling], x: &[f64]) -> Vec<f64> {
    let n = scalings.len();
    let dp: Vec<f64> = (0..x.len())
        .map(|i| {
            if i < n {
                scalings[i].dp_dx(x[i])
            } else if i == n + 1 {
                1e-3
            } else {
                1.0
            }
        })
        .collect();
    (0..x.len())
        .map(|i| dp[i].abs() * cov[(i, i)].max(0.0).sqrt())
        .collect()
}

/// The correlation of unknowns `i` and `j` from the covariance `cov`.
fn correlation(cov: &DMatrix<f64>, i: usize, j: usize) -> f64 {
    cov[(i, j)] / (cov[(i, i)] * cov[(j, j)]).sqrt()
}

/// The estimates of `params` at the optimum `x` (`settings` decoded from it) with their
/// standard errors `se`, flagged where the data cannot tell them apart: undetermined, a
/// large relative error, a high correlation with another parameter, at a bound.
fn parameter_estimates(
    params: &[&'static Parameter],
    settings: &TwinSettings,
    base: &TwinSettings,
    start: &Start,
    x: &[f64],
    cov: &DMatrix<f64>,
    se: &[f64],
) -> Vec<Estimate> {
    let mut estimates = Vec::with_capacity(params.len());
    for (i, p) in params.iter().enumerate() {
        let value = p.get(settings);
        let mut flags = Vec::new();
        if !se[i].is_finite() {
            flags.push("not determined by the data (singular information matrix)".to_string());
        } else if se[i] > RELATIVE_ERROR_FLAG * value.abs() {
            flags.push(format!(
                "standard error {:.0} % of the value",
                100.0 * se[i] / value.abs().max(f64::MIN_POSITIVE)
            ));
        }
        for (j, q) in params.iter().enumerate() {
            let c = correlation(cov, i, j);
            if j != i && c.abs() > CORRELATION_FLAG {
                flags.push(format!("correlation {c:+.3} with {}", q.name));
            }
        }
        if x[i] <= start.lower[i] || x[i] >= start.upper[i] {
            flags.push("at the bound of its range".to_string());
        }
        estimates.push(Estimate {
            name: p.name.to_string(),
            value,
            std_error: se[i],
            initial: p.get(base),
            flags,
        });
    }
    estimates
}

/// The initial-state estimates of `initial` with their standard errors `se` (the angle's,
/// then with `fit_init` the twist's and both speeds').
fn initial_estimates(initial: &InitialState, se: &[f64], fit_init: bool) -> Vec<Estimate> {
    let mut init_est = vec![Estimate {
        name: "initial.angle".into(),
        value: initial.angle,
        std_error: se[0],
        initial: 0.0,
        flags: Vec::new(),
    }];
    if fit_init {
        for (k, (name, v)) in [
            ("initial.twist", initial.twist),
            ("initial.motor_speed", initial.motor_speed),
            ("initial.hub_speed", initial.hub_speed),
        ]
        .into_iter()
        .enumerate()
        {
            init_est.push(Estimate {
                name: name.into(),
                value: v,
                std_error: se[1 + k],
                initial: 0.0,
                flags: Vec::new(),
            });
        }
    }
    init_est
}
