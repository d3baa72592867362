//! A recording of the arm as the fit reads it: the applied torque and the measured outputs,
//! each a time series of its own (times strictly increasing, values finite).

use super::IdentifyError;
use crate::model::Outputs;

/// A measured output the fit can compare with the model, named by its `simulate --out` column.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Output {
    /// Motor angle `θm`, rad.
    MotorAngle,
    /// Hub angle `θ`, rad.
    HubAngle,
    /// Motor speed `θ̇m`, rad/s.
    MotorSpeed,
    /// Hub speed `θ̇`, rad/s.
    HubSpeed,
    /// Tip deflection `w(L)` in the hub frame, m.
    TipDeflection,
    /// Joint spring torque `k(θm − θ)`, N·m.
    SpringTorque,
    /// Tip position `x` in the base frame, m.
    TipX,
    /// Tip position `y` in the base frame, m.
    TipY,
}

impl Output {
    /// Every output, in the order of the residual vector and the reports.
    pub const ALL: [Output; 8] = [
        Output::MotorAngle,
        Output::HubAngle,
        Output::MotorSpeed,
        Output::HubSpeed,
        Output::TipDeflection,
        Output::SpringTorque,
        Output::TipX,
        Output::TipY,
    ];

    /// The CSV column name (as `simulate --out` writes it).
    pub fn column(self) -> &'static str {
        match self {
            Output::MotorAngle => "motor_angle_rad",
            Output::HubAngle => "hub_angle_rad",
            Output::MotorSpeed => "motor_speed_rad_s",
            Output::HubSpeed => "hub_speed_rad_s",
            Output::TipDeflection => "tip_deflection_m",
            Output::SpringTorque => "spring_torque_Nm",
            Output::TipX => "tip_x_m",
            Output::TipY => "tip_y_m",
        }
    }

    /// The output named by a CSV column, if any.
    pub fn from_column(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|o| o.column() == name)
    }

    /// Position in [`Output::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }

    /// The value of this output in a twin's [`Outputs`].
    pub fn of(self, o: &Outputs) -> f64 {
        match self {
            Output::MotorAngle => o.motor_angle,
            Output::HubAngle => o.hub_angle,
            Output::MotorSpeed => o.motor_speed,
            Output::HubSpeed => o.hub_speed,
            Output::TipDeflection => o.tip_deflection,
            Output::SpringTorque => o.spring_torque,
            Output::TipX => o.tip_position[0],
            Output::TipY => o.tip_position[1],
        }
    }
}

/// One sampled signal: `value[k]` at `time[k]` (s).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Series {
    /// Sample times in s, strictly increasing.
    pub time: Vec<f64>,
    /// Sample values.
    pub value: Vec<f64>,
}

impl Series {
    /// The number of samples.
    pub fn len(&self) -> usize {
        self.time.len()
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.time.is_empty()
    }
}

/// How a reader names sample `k` of a series in an error: `row 12` for a CSV, `t = 1.25 s`
/// for a recording.
pub type Locate<'a> = &'a dyn Fn(usize, f64) -> String;

/// A recording: the applied torque (held from each sample to the next) and the measured
/// outputs, each with its own sample times.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Record {
    /// Applied motor torque in N·m.
    pub torque: Series,
    /// Measured outputs (at most one series per output).
    pub outputs: Vec<(Output, Series)>,
}

/// Checks that a series' times strictly increase and its times and values are finite, naming
/// `column` and the sample (through `locate`) otherwise.
pub(crate) fn check_series(
    column: &str,
    series: &Series,
    locate: Locate<'_>,
) -> Result<(), IdentifyError> {
    assert_eq!(
        series.time.len(),
        series.value.len(),
        "{column}: times and values differ in length"
    );
    for k in 0..series.len() {
        let (t, v) = (series.time[k], series.value[k]);
        if !t.is_finite() {
            return Err(IdentifyError::data(
                "t_s",
                locate(k, t),
                format!("allowed finite, got {t}"),
            ));
        }
        if !v.is_finite() {
            return Err(IdentifyError::data(
                column,
                locate(k, t),
                format!("allowed finite, got {v}"),
            ));
        }
        if k > 0 && t <= series.time[k - 1] {
            return Err(IdentifyError::data(
                "t_s",
                locate(k, t),
                format!(
                    "time must increase strictly, got {t} after {}",
                    series.time[k - 1]
                ),
            ));
        }
    }
    Ok(())
}

impl Record {
    /// Checks every series (times strictly increasing, times and values finite) and that the
    /// torque moves the arm: some torque sample before the last measurement is not zero.
    ///
    /// # Errors
    /// [`IdentifyError::Data`] naming the column (the series' name: `torque_Nm` or an output
    /// column), the sample through `locate`, and what is wrong.
    pub fn validate(&self, locate: Locate<'_>) -> Result<(), IdentifyError> {
        if self.torque.is_empty() {
            return Err(IdentifyError::data(
                "torque_Nm",
                "the record".into(),
                "no samples".into(),
            ));
        }
        check_series("torque_Nm", &self.torque, locate)?;
        if self.outputs.is_empty() {
            return Err(IdentifyError::data(
                Output::ALL.map(Output::column).join(", ").as_str(),
                "the record".into(),
                "no measured output: at least one of these columns is needed".into(),
            ));
        }
        for (o, s) in &self.outputs {
            check_series(o.column(), s, locate)?;
        }
        let end = self.end_time();
        let moves = self
            .torque
            .time
            .iter()
            .zip(&self.torque.value)
            .any(|(&t, &v)| t < end && v != 0.0);
        if !moves {
            return Err(IdentifyError::data(
                "torque_Nm",
                format!("{} up to t = {end} s", locate(0, self.torque.time[0])),
                "the torque is zero throughout: it never moves the arm, so nothing can be fitted"
                    .into(),
            ));
        }
        Ok(())
    }

    /// The earliest sample time of any series, in s: the start of the simulation.
    pub fn start_time(&self) -> f64 {
        self.outputs
            .iter()
            .filter_map(|(_, s)| s.time.first().copied())
            .chain(self.torque.time.first().copied())
            .fold(f64::INFINITY, f64::min)
    }

    /// The latest measurement time, in s.
    pub fn end_time(&self) -> f64 {
        self.outputs
            .iter()
            .filter_map(|(_, s)| s.time.last().copied())
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// The number of measured values (over every output).
    pub fn measurements(&self) -> usize {
        self.outputs.iter().map(|(_, s)| s.len()).sum()
    }

    /// The series of `output`, if measured.
    pub fn output(&self, output: Output) -> Option<&Series> {
        self.outputs
            .iter()
            .find(|(o, _)| *o == output)
            .map(|(_, s)| s)
    }
}
