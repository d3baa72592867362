//! `sff_twin estimate`: runs the state estimator (MODEL.md §7) over a recording of the arm
//! (CSV or a ROS 2 bag) and writes the estimated outputs with their standard deviations, the
//! innovations and the NIS as CSV; optionally a JSON summary of the filter's health and a plot.
//!
//! Input: the torque and the angles `identify` reads (the angles count as the encoders), and
//! in a CSV the sensor columns `simulate --sensors` writes ([`SENSOR_COLUMNS`]:
//! `motor_angle_meas_rad`, `hub_angle_meas_rad`, `root_moment_meas_Nm`,
//! `tip_accel_tangential_meas_m_s2`, `tip_accel_normal_meas_m_s2`; a `*_meas_*` angle column is
//! used before the plain one). Each reading is used at its stamp, the row's time less its
//! sensor's `sensors.<name>.delay_s` (late, when the filter has passed it); the torque of a row
//! is held until the next. The sensors' noise, quantization, bias and delay are the
//! `sensors.*` parameters. A row's `nis` is the sum over its updates (one per distinct delay).
//! A sensor slower than the rows (`sensors.<name>.rate_hz`) holds its reading between its
//! samples, on its own grid from the first row: only the first row of each sample period is a
//! new reading, the held repeats are left out and counted (`readings_held`).
//!
//! Times: the filter runs on the seconds since the record's first time, so a record stamped
//! by a driver's clock (seconds since 1970, ≈ 1.8e9, where an `f64` resolves only 0.24 µs)
//! gives the estimates the same readings stamped from 0 give. A CSV's `t_s` is taken as
//! written: decimals to the nanosecond (a driver's stamps) as integer nanoseconds less the
//! first's; longer ones (an `f64`'s shortest digits) as their whole seconds less the first's
//! in integers, then the remainder as the number its text says. A bag's times are its stamps'
//! integer nanoseconds less the first's, so a bag and a CSV of the same stamps agree to the
//! bit. A record from 0 gives its times to the bit. The `t_s` column written is the record's time.
//!
//! Exit status: 0 when the filter ran, 2 for unusable data or arguments (nothing written), 1
//! for a prediction that diverged.

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::cli::simulate::SENSOR_COLUMNS;
use crate::config::Config;
use crate::identify::IdentifyError;
use crate::identify::record::check_series;
use crate::identify::{Output, Record, Series};
use crate::model::estimator::{CHANNELS, Channel, Estimator, Measurement, NisStats, TimeBase};
use crate::model::{Sensor, Twin};
use crate::plot::HistoryPlot;
use crate::recording::{Stamps, read_record};
use crate::{Error, Result};

/// Arguments of `sff_twin estimate`.
#[derive(clap::Args, Debug, Clone)]
pub struct EstimateArgs {
    /// The recording: a CSV file (the columns `identify` reads, plus the sensor columns), or a
    /// ROS 2 bag (`joint_states`): a rosbag2 directory, an `.mcap` or a `.db3` file.
    #[arg(long, value_name = "FILE")]
    pub data: PathBuf,
    /// The sensors to use, comma-separated: motor_angle, hub_angle, root_moment,
    /// tip_acceleration (default: every one the data has).
    #[arg(long, value_name = "SENSOR[,SENSOR…]", value_delimiter = ',')]
    pub sensors: Vec<String>,
    /// Write the estimates to this CSV file.
    #[arg(long, value_name = "EST.csv")]
    pub out: PathBuf,
    /// Plot the estimated hub angle and tip deflection with the torque to this file: .svg or
    /// .png.
    #[arg(long, value_name = "FILE")]
    pub plot: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Bags: the torque topic (`std_msgs/msg/Float64`, relative to `--namespace`); default
    /// `effort[0]` of `joint_states`.
    #[arg(long, value_name = "TOPIC")]
    pub torque_topic: Option<String>,
    /// Bags: the namespace of the arm's topics (e.g. `/arm1`).
    #[arg(long, value_name = "NS", default_value = "/")]
    pub namespace: String,
}

/// The CSV column of each channel's reading ([`Channel::ALL`] order, `simulate --sensors`'
/// names).
pub const MEASURED_COLUMNS: [(Channel, &str); CHANNELS] = [
    (Channel::MotorAngle, SENSOR_COLUMNS[0]),
    (Channel::HubAngle, SENSOR_COLUMNS[1]),
    (Channel::RootMoment, SENSOR_COLUMNS[2]),
    (Channel::TipAccelerationTangential, SENSOR_COLUMNS[3]),
    (Channel::TipAccelerationNormal, SENSOR_COLUMNS[4]),
];

/// The JSON summary of a run.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Summary {
    /// The sensors used.
    pub sensors: Vec<String>,
    /// Rows written (one per distinct time of the record).
    pub samples: usize,
    /// Measurements the filter used (one per row and distinct sensor delay).
    pub samples_used: usize,
    /// Measurements it refused.
    pub samples_refused: usize,
    /// Readings left out as held: a row between two samples of a sensor slower than the rows
    /// (`sensors.<name>.rate_hz`) repeats the last sample, which is no new measurement.
    pub readings_held: usize,
    /// Mean NIS over the updates.
    pub nis_mean: f64,
    /// Mean number of readings per update (the NIS's mean for a right model).
    pub nis_degrees_of_freedom: f64,
    /// The 95 % band of the mean NIS for a right model.
    pub nis_band_95: [f64; 2],
    /// Share of the innovations inside their 95 % bounds (`|ν| ≤ 1.96 √S`).
    pub inside_95_share: f64,
    /// Wall-clock time of the filter, in s.
    pub wall_time_s: f64,
}

/// Parses `--sensors` (empty: `None`, every sensor the data has).
fn parse_sensors(items: &[String]) -> Result<Option<Vec<Sensor>>> {
    if items.is_empty() {
        return Ok(None);
    }
    let allowed = || Sensor::ALL.map(Sensor::name).join(", ");
    let mut out = Vec::new();
    for item in items {
        let name = item.trim();
        let sensor = Sensor::ALL
            .into_iter()
            .find(|s| s.name() == name)
            .ok_or_else(|| {
                Error::Usage(format!(
                    "--sensors: unknown sensor `{name}`; allowed: {}",
                    allowed()
                ))
            })?;
        if out.contains(&sensor) {
            return Err(Error::Usage(format!("--sensors: `{name}` named twice")));
        }
        out.push(sensor);
    }
    Ok(Some(out))
}

/// The sensor columns present in a CSV text, as series on its `t_s` (`None` where absent), in
/// [`Channel::ALL`] order. The file has passed [`crate::recording::csv::read_csv`], so its
/// rows are complete.
fn read_sensor_columns(
    text: &str,
    source: &str,
) -> std::result::Result<Vec<Option<Series>>, IdentifyError> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let names: Vec<&str> = lines
        .next()
        .map(|(_, h)| h.split(',').map(str::trim).collect())
        .unwrap_or_default();
    let find = |name: &str| names.iter().position(|n| *n == name);
    let t_col = find("t_s").unwrap_or(0);
    let cols: Vec<Option<usize>> = MEASURED_COLUMNS.iter().map(|(_, c)| find(c)).collect();
    let mut series: Vec<Option<Series>> =
        cols.iter().map(|c| c.map(|_| Series::default())).collect();
    let mut rows = Vec::new();
    for (index, line) in lines {
        let row = index + 1;
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let cell = |col: usize| -> std::result::Result<f64, IdentifyError> {
            let text = cells.get(col).copied().unwrap_or("");
            text.parse::<f64>().map_err(|_| {
                IdentifyError::data(
                    names[col],
                    format!("{source}, row {row}"),
                    format!("not a number: `{text}`"),
                )
            })
        };
        let t = cell(t_col)?;
        for (s, col) in series.iter_mut().zip(&cols) {
            if let (Some(s), Some(col)) = (s.as_mut(), col) {
                s.time.push(t);
                s.value.push(cell(*col)?);
            }
        }
        rows.push(row);
    }
    let locate = |k: usize, _t: f64| format!("{source}, row {}", rows.get(k).copied().unwrap_or(1));
    for (s, (_, column)) in series.iter().zip(MEASURED_COLUMNS) {
        if let Some(s) = s {
            check_series(column, s, &locate)?;
        }
    }
    Ok(series)
}

/// The readings of each channel of `sensors` (every sensor with data when `None`): a sensor
/// column, or for the encoders the record's angle. Errors are located `at`, with `hint`.
fn channel_series(
    record: &Record,
    columns: &[Option<Series>],
    sensors: Option<&[Sensor]>,
    at: &str,
    hint: &str,
) -> std::result::Result<Vec<(Channel, Series)>, IdentifyError> {
    let of = |channel: Channel| -> Option<Series> {
        columns[channel.index()].clone().or_else(|| match channel {
            Channel::MotorAngle => record.output(Output::MotorAngle).cloned(),
            Channel::HubAngle => record.output(Output::HubAngle).cloned(),
            _ => None,
        })
    };
    let mut out = Vec::new();
    for sensor in Sensor::ALL {
        let wanted = sensors.is_none_or(|list| list.contains(&sensor));
        if !wanted {
            continue;
        }
        let found: Vec<(Channel, Option<Series>)> = Channel::of_sensor(sensor)
            .iter()
            .map(|&c| (c, of(c)))
            .collect();
        let missing = found.iter().find(|(_, s)| s.is_none()).map(|(c, _)| *c);
        match (sensors, missing) {
            (None, Some(_)) => continue,
            (Some(_), Some(channel)) => {
                let column = MEASURED_COLUMNS[channel.index()].1;
                let also = match channel {
                    Channel::MotorAngle => " or motor_angle_rad",
                    Channel::HubAngle => " or hub_angle_rad",
                    _ => "",
                };
                return Err(IdentifyError::data(
                    column,
                    at.to_string(),
                    format!(
                        "missing column{also}: --sensors names {}{hint}",
                        sensor.name()
                    ),
                ));
            }
            _ => out.extend(found.into_iter().filter_map(|(c, s)| s.map(|s| (c, s)))),
        }
    }
    if out.is_empty() {
        return Err(IdentifyError::data(
            "motor_angle_rad, hub_angle_rad",
            at.to_string(),
            "no sensor reading: at least one angle or sensor column is needed".into(),
        ));
    }
    Ok(out)
}

/// The record's times on the filter's time base (see the module docs, "Times").
#[derive(Debug, Default)]
struct RecordTimes {
    /// The CSV's times, by the bits of the `f64` its `t_s` text parses to.
    exact: HashMap<u64, f64>,
    /// The origin of a time not among them, s.
    origin_s: f64,
}

impl RecordTimes {
    /// For a record whose first time is `first` (s), and a CSV's `t_s` texts: a driver's
    /// stamps (decimals to the nanosecond) as the seconds since the first, their difference
    /// in integer nanoseconds; other decimals as the seconds since the first one's whole
    /// second.
    fn new(first: f64, texts: &[&str]) -> Self {
        let ns: Option<Vec<i64>> = texts.iter().map(|t| nanoseconds(t)).collect();
        let parsed = |text: &str| text.parse::<f64>().ok().map(f64::to_bits);
        if let Some(ns) = ns.filter(|ns| !ns.is_empty()) {
            let base = TimeBase::at(ns.iter().copied().min().unwrap_or(0));
            let exact = texts
                .iter()
                .zip(&ns)
                .filter_map(|(text, &n)| Some((parsed(text)?, base.seconds(n))))
                .collect();
            return Self {
                exact,
                origin_s: first,
            };
        }
        let origin = texts
            .first()
            .and_then(|t| whole_seconds(t))
            .unwrap_or(first.floor() as i64);
        let exact = texts
            .iter()
            .filter_map(|text| Some((parsed(text)?, seconds_since(text, origin)?)))
            .collect();
        Self {
            exact,
            origin_s: origin as f64,
        }
    }

    /// For a record read from a bag whose first time is `first` (s): its times as the
    /// nanoseconds of their stamps less the first's, as for a CSV of the same stamps.
    fn from_stamps(first: f64, stamps: &Stamps) -> Self {
        let Some(&origin) = stamps.values().min() else {
            return Self::new(first, &[]);
        };
        let base = TimeBase::at(origin);
        Self {
            exact: stamps
                .iter()
                .map(|(&bits, &ns)| (bits, base.seconds(ns)))
                .collect(),
            origin_s: first,
        }
    }

    /// The record's time `t` (s) on the time base.
    fn seconds(&self, t: f64) -> f64 {
        self.exact
            .get(&t.to_bits())
            .copied()
            .unwrap_or(t - self.origin_s)
    }
}

/// The whole and fractional digits of a plain decimal `digits[.digits]`, `None` for any
/// other text.
fn decimal(text: &str) -> Option<(i64, &str)> {
    let (whole, fraction) = text.split_once('.').unwrap_or((text, ""));
    let digits = |s: &str| s.bytes().all(|b| b.is_ascii_digit());
    if whole.is_empty() || !digits(whole) || !digits(fraction) {
        return None;
    }
    Some((whole.parse().ok()?, fraction))
}

/// The whole seconds of a plain decimal.
fn whole_seconds(text: &str) -> Option<i64> {
    decimal(text).map(|(whole, _)| whole)
}

/// A plain decimal of seconds with at most nine decimals, in integer nanoseconds.
fn nanoseconds(text: &str) -> Option<i64> {
    let (whole, fraction) = decimal(text)?;
    if fraction.len() > 9 {
        return None;
    }
    let part: i64 = format!("{fraction:0<9}").parse().ok()?;
    whole.checked_mul(1_000_000_000)?.checked_add(part)
}

/// A plain decimal `text` of seconds less `origin_s` whole seconds, in decimal: the number
/// the text of the difference says. `None` for any other text or a time before the origin.
fn seconds_since(text: &str, origin_s: i64) -> Option<f64> {
    let (whole, fraction) = decimal(text)?;
    let whole = whole.checked_sub(origin_s).filter(|w| *w >= 0)?;
    let fraction = if fraction.is_empty() { "0" } else { fraction };
    format!("{whole}.{fraction}").parse().ok()
}

/// The `t_s` cells of a CSV text, one per row (the file has passed
/// [`crate::recording::csv::read_csv`]).
fn csv_times(text: &str) -> Vec<&str> {
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let column = lines
        .next()
        .and_then(|h| h.split(',').map(str::trim).position(|n| n == "t_s"))
        .unwrap_or(0);
    lines
        .filter_map(|l| l.split(',').nth(column).map(str::trim))
        .collect()
}

/// A record, the readings of each channel to use, and the record's time base.
type Data = (Record, Vec<(Channel, Series)>, RecordTimes);

/// Reads the record and the channels to use, and the record's time base.
fn read_data(cfg: &Config, args: &EstimateArgs) -> Result<Data> {
    let sensors = parse_sensors(&args.sensors)?;
    let topics =
        crate::cli::identify::arm_topics(cfg, &args.namespace, args.torque_topic.as_deref());
    let recording = read_record(&args.data, &topics)?;
    let source = args.data.display().to_string();
    let (record, columns, at, hint, base) = if recording.format.is_bag() {
        let hint = " (a recording gives only the encoders, from joint_states)";
        let base = RecordTimes::from_stamps(recording.record.start_time(), &recording.stamps);
        (recording.record, vec![None; CHANNELS], source, hint, base)
    } else {
        let text = crate::recording::csv::read_text(&args.data)?;
        let columns = read_sensor_columns(&text, &source)?;
        let base = RecordTimes::new(recording.record.start_time(), &csv_times(&text));
        (
            recording.record,
            columns,
            format!("{source}, row 1"),
            "",
            base,
        )
    };
    let channels = channel_series(&record, &columns, sensors.as_deref(), &at, hint)?;
    Ok((record, channels, base))
}

/// One estimated quantity of the CSV: its name and unit, as `simulate` writes them.
struct Column {
    quantity: String,
    unit: &'static str,
}

impl Column {
    fn new(quantity: &str, unit: &'static str) -> Self {
        Self {
            quantity: quantity.to_string(),
            unit,
        }
    }
}

/// The estimated quantities, in `simulate`'s column order, then the modal rates.
fn columns(modes: usize) -> Vec<Column> {
    let mut c = vec![
        Column::new("motor_angle", "rad"),
        Column::new("motor_speed", "rad_s"),
        Column::new("hub_angle", "rad"),
        Column::new("hub_speed", "rad_s"),
        Column::new("spring_torque", "Nm"),
        Column::new("tip_deflection", "m"),
        Column::new("tip_deflection_rate", "m_s"),
        Column::new("tip_slope", "rad"),
        Column::new("tip_x", "m"),
        Column::new("tip_y", "m"),
        Column::new("energy", "J"),
        Column::new("angular_momentum", "Nms"),
    ];
    for i in 1..=modes {
        c.push(Column::new(&format!("z{i}"), "sqrtkg"));
    }
    for i in 1..=modes {
        c.push(Column::new(&format!("z{i}_rate"), "sqrtkg_s"));
    }
    c
}

/// The CSV header: time and torque, the estimates, their standard deviations, the NIS and the
/// innovation of each channel used.
fn header(modes: usize, channels: &[Channel]) -> String {
    let cols = columns(modes);
    let mut h = String::from("t_s,torque_Nm");
    for c in &cols {
        h.push_str(&format!(",{}_{}", c.quantity, c.unit));
    }
    for c in &cols {
        h.push_str(&format!(",{}_std_{}", c.quantity, c.unit));
    }
    h.push_str(",nis");
    for c in channels {
        h.push_str(&format!(",{}_innovation", c.name()));
    }
    h
}

/// The estimates and their standard deviations of one row, in [`columns`] order.
fn row_values(ekf: &mut Estimator, model: &crate::model::ReducedModel) -> (Vec<f64>, Vec<f64>) {
    let s = ekf.state().len();
    let d = s / 2;
    let energy =
        |x: &[f64]| model.kinetic_energy(&x[..d], &x[d..]) + model.potential_energy(&x[..d]);
    let momentum = |x: &[f64]| {
        let mut p = vec![0.0; d];
        model.momenta(&x[..d], &x[d..], &mut p);
        p[0] + p[1]
    };
    let x = ekf.state().to_vec();
    let (e_value, p_value) = (energy(&x), momentum(&x));
    let e_std = ekf.std_of(energy);
    let p_std = ekf.std_of(momentum);
    let state_std = ekf.state_std().to_vec();
    let (o, sd) = ekf.outputs();
    let mut values = vec![
        o.motor_angle,
        o.motor_speed,
        o.hub_angle,
        o.hub_speed,
        o.spring_torque,
        o.tip_deflection,
        o.tip_deflection_rate,
        o.tip_slope,
        o.tip_position[0],
        o.tip_position[1],
        e_value,
        p_value,
    ];
    let mut stds = vec![
        sd.motor_angle,
        sd.motor_speed,
        sd.hub_angle,
        sd.hub_speed,
        sd.spring_torque,
        sd.tip_deflection,
        sd.tip_deflection_rate,
        sd.tip_slope,
        sd.tip_position[0],
        sd.tip_position[1],
        e_std,
        p_std,
    ];
    values.extend_from_slice(&x[2..d]);
    values.extend_from_slice(&x[d + 2..]);
    stds.extend_from_slice(&state_std[2..d]);
    stds.extend_from_slice(&state_std[d + 2..]);
    (values, stds)
}

/// Runs the filter over the data and writes the CSV; returns the summary.
///
/// # Errors
/// [`Error::Usage`] for bad data or arguments (nothing written); [`Error::Model`] for a
/// prediction that diverged; [`Error::Io`] if a file cannot be read or written.
pub fn estimate(cfg: &Config, args: &EstimateArgs) -> Result<Summary> {
    let mut plot = args.plot.as_deref().map(HistoryPlot::new).transpose()?;
    let (record, channels, base) = read_data(cfg, args)?;
    let twin = Twin::new(&cfg.twin_settings())?;
    let settings = cfg.estimator_settings();
    let start_time = base.seconds(record.start_time());
    let mut ekf = Estimator::new(
        twin.model().clone(),
        &twin.damping(),
        twin.step_size(),
        &settings,
        start_time,
    )?;
    let model = twin.model().clone();
    let used: Vec<Channel> = channels.iter().map(|(c, _)| *c).collect();
    let mut times: Vec<f64> = channels
        .iter()
        .flat_map(|(_, s)| s.time.iter().copied())
        .chain(record.torque.time.iter().copied())
        .collect();
    times.sort_by(f64::total_cmp);
    times.dedup();
    let file = std::fs::File::create(&args.out).map_err(|source| Error::Io {
        path: args.out.clone(),
        source,
    })?;
    let mut out = std::io::BufWriter::new(file);
    let io_err = |path: &Path, source| Error::Io {
        path: path.to_path_buf(),
        source,
    };
    writeln!(out, "{}", header(model.flexible_coordinates(), &used))
        .map_err(|e| io_err(&args.out, e))?;
    let mut next = vec![0usize; channels.len()];
    // The sample period of each channel's last reading used: a sensor slower than the rows
    // holds its reading over several rows, and a held reading is not a new measurement.
    let mut last_period: Vec<Option<i64>> = vec![None; channels.len()];
    let mut held = 0usize;
    let mut next_torque = 0usize;
    let mut torque = 0.0;
    let mut stats = NisStats::default();
    let started = Instant::now();
    for &t in &times {
        let at = base.seconds(t);
        // The row's readings, one measurement per sensor delay, stamped when they were taken
        // (`t − delay_s`: a delayed reading is used late, at its stamp), the earliest first.
        let mut groups: Vec<Measurement> = Vec::new();
        for (((channel, series), k), last) in channels
            .iter()
            .zip(next.iter_mut())
            .zip(last_period.iter_mut())
        {
            if series.time.get(*k) == Some(&t) {
                let spec = settings.spec(*channel);
                let stamp = at - spec.delay_s;
                let value = series.value[*k];
                *k += 1;
                // The sensor samples on its own grid from the first row (as `simulate
                // --sensors` reads it): one reading per period.
                let first = base.seconds(series.time[0]);
                let period = ((at - first) * spec.rate_hz + 1e-9).floor() as i64;
                if *last == Some(period) {
                    held += 1;
                    continue;
                }
                *last = Some(period);
                match groups.iter_mut().find(|m| m.stamp == stamp) {
                    Some(m) => *m = m.with(*channel, value),
                    None => groups.push(Measurement::new(stamp).with(*channel, value)),
                }
            }
        }
        groups.sort_by(|a, b| a.stamp.total_cmp(&b.stamp));
        let mut innovations = Vec::new();
        for m in &groups {
            // A refusal is counted by the filter and reported in the summary.
            if let Ok(i) = ekf.measure(m) {
                stats.push(&i);
                innovations.push(i);
            }
        }
        ekf.advance_to(at)?;
        if record.torque.time.get(next_torque) == Some(&t) {
            torque = record.torque.value[next_torque];
            next_torque += 1;
            ekf.input(at, torque)?;
        }
        let (values, stds) = row_values(&mut ekf, &model);
        let mut line = format!("{t},{torque}");
        for v in values.iter().chain(&stds) {
            line.push_str(&format!(",{v}"));
        }
        if innovations.is_empty() {
            line.push(',');
        } else {
            let nis: f64 = innovations.iter().map(|i| i.nis).sum();
            line.push_str(&format!(",{nis}"));
        }
        for c in &used {
            let value = innovations.iter().find_map(|i| {
                i.channels[..i.len]
                    .iter()
                    .position(|x| x == c)
                    .map(|k| i.values[k])
            });
            match value {
                Some(v) => line.push_str(&format!(",{v}")),
                None => line.push(','),
            }
        }
        writeln!(out, "{line}").map_err(|e| io_err(&args.out, e))?;
        if let Some(p) = plot.as_mut() {
            p.push(t, values[2], values[5], torque);
        }
    }
    let wall = started.elapsed().as_secs_f64();
    out.flush().map_err(|e| io_err(&args.out, e))?;
    if let Some(p) = &plot {
        p.write()?;
    }
    let counts = ekf.counts();
    Ok(Summary {
        sensors: Sensor::ALL
            .into_iter()
            .filter(|s| used.iter().any(|c| c.sensor() == *s))
            .map(|s| s.name().to_string())
            .collect(),
        samples: times.len(),
        samples_used: counts.used,
        samples_refused: counts.refused(),
        readings_held: held,
        nis_mean: stats.mean(),
        nis_degrees_of_freedom: if stats.updates > 0 {
            stats.degrees_of_freedom as f64 / stats.updates as f64
        } else {
            0.0
        },
        nis_band_95: stats.band_95(),
        inside_95_share: stats.share_inside_95(),
        wall_time_s: wall,
    })
}

/// `sff_twin estimate` (see the module docs).
///
/// # Errors
/// As [`estimate`].
pub fn run(cfg: &Config, args: &EstimateArgs) -> Result<()> {
    let summary = estimate(cfg, args)?;
    if args.json {
        let text = serde_json::to_string_pretty(&summary)
            .map_err(|e| Error::Usage(format!("JSON summary: {e}")))?;
        println!("{text}");
    } else {
        println!(
            "{} rows, {} measurements used, {} refused; mean NIS {:.3} (95 % band {:.3}..{:.3} \
             for {:.2} readings per update), {:.1} % of innovations inside their 95 % bounds; \
             wall time {:.3} s",
            summary.samples,
            summary.samples_used,
            summary.samples_refused,
            summary.nis_mean,
            summary.nis_band_95[0],
            summary.nis_band_95[1],
            summary.nis_degrees_of_freedom,
            100.0 * summary.inside_95_share,
            summary.wall_time_s
        );
    }
    Ok(())
}
