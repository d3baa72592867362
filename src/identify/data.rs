//! Reading a [`Record`] from a CSV file (the columns `simulate --out` writes) or from an MCAP
//! recording of ROS 2 topics (`ros2 bag record`, or the twin's own `--record`).
//!
//! CSV: a header line of column names; `t_s` and `torque_Nm` are required, every measured
//! output column present ([`Output::column`]) is read, other columns are ignored. Errors name
//! the column and the line (`row 1` is the header).
//!
//! MCAP: `<namespace>/joint_states` (`sensor_msgs/msg/JointState`, CDR) gives the motor and
//! hub positions and velocities by joint name, and `effort[0]` (the motor's effort, where the
//! twin publishes the applied torque) as the torque unless a torque topic
//! (`std_msgs/msg/Float64`) is named; `<namespace>/tip_deflection` (`std_msgs/msg/Float64`) is
//! used where recorded. Times are the messages' header stamps (the log time for `Float64`).

use std::path::Path;

use super::IdentifyError;
use super::record::{Output, Record, Series};

/// Reads a CSV record (see the module docs) and validates it ([`Record::validate`]).
///
/// # Errors
/// [`IdentifyError::Data`] naming the column and row: a missing column, a cell that is not a
/// number, NaN or inf, time not strictly increasing, a torque that is zero throughout.
pub fn read_csv_text(text: &str, source: &str) -> Result<Record, IdentifyError> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else {
        return Err(IdentifyError::data(
            "t_s",
            format!("{source}, row 1"),
            "missing column: the file is empty".into(),
        ));
    };
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let find = |name: &str| names.iter().position(|n| *n == name);
    let missing = |name: &str| {
        IdentifyError::data(
            name,
            format!("{source}, row 1"),
            format!("missing column (the header has: {})", names.join(", ")),
        )
    };
    let t_col = find("t_s").ok_or_else(|| missing("t_s"))?;
    let tau_col = find("torque_Nm").ok_or_else(|| missing("torque_Nm"))?;
    let out_cols: Vec<(Output, usize)> = Output::ALL
        .into_iter()
        .filter_map(|o| find(o.column()).map(|c| (o, c)))
        .collect();
    if out_cols.is_empty() {
        return Err(missing(&Output::ALL.map(Output::column).join(" | ")));
    }
    let mut rows: Vec<usize> = Vec::new();
    let mut time = Vec::new();
    let mut torque = Vec::new();
    let mut values: Vec<Vec<f64>> = vec![Vec::new(); out_cols.len()];
    for (index, line) in lines {
        let row = index + 1;
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let cell = |col: usize| -> Result<f64, IdentifyError> {
            let name = names[col];
            let text = cells.get(col).copied().unwrap_or("");
            text.parse::<f64>().map_err(|_| {
                IdentifyError::data(
                    name,
                    format!("{source}, row {row}"),
                    format!("not a number: `{text}`"),
                )
            })
        };
        time.push(cell(t_col)?);
        torque.push(cell(tau_col)?);
        for (i, (_, col)) in out_cols.iter().enumerate() {
            values[i].push(cell(*col)?);
        }
        rows.push(row);
    }
    let record = Record {
        torque: Series {
            time: time.clone(),
            value: torque,
        },
        outputs: out_cols
            .iter()
            .zip(values)
            .map(|((o, _), value)| {
                (
                    *o,
                    Series {
                        time: time.clone(),
                        value,
                    },
                )
            })
            .collect(),
    };
    let locate = |k: usize, _t: f64| format!("{source}, row {}", rows.get(k).copied().unwrap_or(1));
    record.validate(&locate)?;
    Ok(record)
}

/// Reads a CSV record from a file (see [`read_csv_text`]).
///
/// # Errors
/// [`crate::Error::Io`] if the file cannot be read; the errors of [`read_csv_text`].
pub fn read_csv(path: &Path) -> crate::Result<Record> {
    let text = std::fs::read_to_string(path).map_err(|source| crate::Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    Ok(read_csv_text(&text, &path.display().to_string())?)
}

/// What [`read_mcap`] reads from a recording.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct McapOptions {
    /// The arm's namespace (`/` or `/arm1`).
    pub namespace: String,
    /// A `std_msgs/msg/Float64` torque topic (relative to the namespace unless absolute);
    /// `None`: `effort[0]` of `joint_states`.
    pub torque_topic: Option<String>,
    /// The JointState name of the motor.
    pub motor_joint: String,
    /// The JointState name of the hub.
    pub hub_joint: String,
}

/// The absolute name of `topic` in `namespace`.
fn absolute(namespace: &str, topic: &str) -> String {
    if topic.starts_with('/') {
        topic.to_string()
    } else {
        format!("{}/{topic}", namespace.trim_end_matches('/'))
    }
}

/// Decodes one CDR message (4-byte encapsulation header, then little- or big-endian CDR).
fn decode<T: serde::de::DeserializeOwned>(
    data: &[u8],
    topic: &str,
    t: f64,
) -> Result<T, IdentifyError> {
    let bad = |what: String| IdentifyError::data(topic, format!("t = {t} s"), what);
    if data.len() < 4 {
        return Err(bad(format!(
            "message of {} bytes is shorter than its CDR header",
            data.len()
        )));
    }
    let body = &data[4..];
    let result = match data[1] {
        0x01 | 0x03 => cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(body),
        0x00 | 0x02 => cdr_encoding::from_bytes::<T, byteorder::BigEndian>(body),
        other => return Err(bad(format!("unknown CDR encapsulation {other:#04x}"))),
    };
    result
        .map(|(m, _)| m)
        .map_err(|e| bad(format!("not a message of the expected type: {e}")))
}

/// Reads a record from an MCAP recording (see the module docs) and validates it.
///
/// # Errors
/// [`crate::Error::Io`] if the file cannot be read; [`crate::Error::Usage`] naming the topic
/// and time for a missing topic or joint, an undecodable message, NaN or inf, time not
/// strictly increasing, a torque that never moves the arm.
pub fn read_mcap(path: &Path, options: &McapOptions) -> crate::Result<Record> {
    use crate::ros::msgs::{Float64, JointState, TipDeflection};
    let bytes = std::fs::read(path).map_err(|source| crate::Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let source = path.display().to_string();
    let js_topic = absolute(&options.namespace, "joint_states");
    let tip_topic = absolute(&options.namespace, "tip_deflection");
    let tau_topic = options
        .torque_topic
        .as_deref()
        .map(|t| absolute(&options.namespace, t));
    let stream = mcap::MessageStream::new(&bytes)
        .map_err(|e| crate::Error::Usage(format!("{source}: not a readable MCAP file: {e}")))?;
    let mut motor = (Series::default(), Series::default());
    let mut hub = (Series::default(), Series::default());
    let mut torque = Series::default();
    let mut tip = Series::default();
    let mut joint_index: Option<(usize, usize)> = None;
    let mut topics = std::collections::BTreeSet::new();
    for message in stream {
        let message = message.map_err(|e| {
            crate::Error::Usage(format!(
                "{source}: unreadable MCAP record: {e} (compressed chunks are not read: record \
                 with --storage-preset-profile none or without compression)"
            ))
        })?;
        let topic = message.channel.topic.as_str();
        topics.insert(topic.to_string());
        let log_t = message.log_time as f64 * 1e-9;
        if topic == js_topic {
            let js: JointState = decode(&message.data, topic, log_t)?;
            let t = js.header.stamp.as_secs_f64();
            let (m, h) = match joint_index {
                Some(ix) => ix,
                None => {
                    let find = |name: &str| {
                        js.name.iter().position(|n| n == name).ok_or_else(|| {
                            IdentifyError::data(
                                topic,
                                format!("t = {t} s"),
                                format!("no joint named `{name}` (names: {})", js.name.join(", ")),
                            )
                        })
                    };
                    let ix = (find(&options.motor_joint)?, find(&options.hub_joint)?);
                    joint_index = Some(ix);
                    ix
                }
            };
            let field = |v: &Vec<f64>, i: usize, what: &str| {
                v.get(i).copied().ok_or_else(|| {
                    IdentifyError::data(
                        topic,
                        format!("t = {t} s"),
                        format!("{what} has {} entries, joint index {i} needed", v.len()),
                    )
                })
            };
            motor.0.time.push(t);
            motor.0.value.push(field(&js.position, m, "position")?);
            hub.0.time.push(t);
            hub.0.value.push(field(&js.position, h, "position")?);
            if !js.velocity.is_empty() {
                motor.1.time.push(t);
                motor.1.value.push(field(&js.velocity, m, "velocity")?);
                hub.1.time.push(t);
                hub.1.value.push(field(&js.velocity, h, "velocity")?);
            }
            if tau_topic.is_none() {
                torque.time.push(t);
                torque.value.push(field(&js.effort, 0, "effort")?);
            }
        } else if topic == tip_topic {
            let td: TipDeflection = decode(&message.data, topic, log_t)?;
            tip.time.push(td.header.stamp.as_secs_f64());
            tip.value.push(td.deflection);
        } else if tau_topic.as_deref() == Some(topic) {
            let f: Float64 = decode(&message.data, topic, log_t)?;
            torque.time.push(log_t);
            torque.value.push(f.data);
        }
    }
    let listed = || topics.iter().cloned().collect::<Vec<_>>().join(", ");
    if motor.0.is_empty() {
        return Err(IdentifyError::data(
            &js_topic,
            source.clone(),
            format!(
                "missing topic (the recording has: {}); --namespace selects the arm",
                listed()
            ),
        )
        .into());
    }
    if let Some(t) = &tau_topic
        && torque.is_empty()
    {
        return Err(IdentifyError::data(
            t,
            source,
            format!("missing topic (the recording has: {})", listed()),
        )
        .into());
    }
    let mut outputs = vec![(Output::MotorAngle, motor.0), (Output::HubAngle, hub.0)];
    if !motor.1.is_empty() {
        outputs.push((Output::MotorSpeed, motor.1));
        outputs.push((Output::HubSpeed, hub.1));
    }
    if !tip.is_empty() {
        outputs.push((Output::TipDeflection, tip));
    }
    let record = Record { torque, outputs };
    // Name the topic rather than the CSV column in errors.
    let column_topic = |column: &str| match column {
        "torque_Nm" => tau_topic
            .clone()
            .unwrap_or_else(|| format!("{js_topic} effort[0]")),
        "tip_deflection_m" => tip_topic.clone(),
        "t_s" => format!("{js_topic} (stamps)"),
        _ => js_topic.clone(),
    };
    record
        .validate(&|_, t| format!("t = {t} s"))
        .map_err(|e| match e {
            IdentifyError::Data {
                column,
                at,
                message,
            } => IdentifyError::Data {
                column: format!("{} ({column})", column_topic(&column)),
                at,
                message,
            },
            other => other,
        })?;
    Ok(record)
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str =
        "t_s,torque_Nm,hub_angle_rad,energy_J\n0,0.5,0,0\n0.005,0.5,1e-4,0\n0.01,0,3e-4,0\n";

    #[test]
    fn reads_the_columns_it_knows_and_ignores_the_rest() {
        let r = read_csv_text(GOOD, "x.csv").unwrap();
        assert_eq!(r.torque.value, vec![0.5, 0.5, 0.0]);
        assert_eq!(r.outputs.len(), 1);
        assert_eq!(r.outputs[0].0, Output::HubAngle);
        assert_eq!(r.outputs[0].1.time, vec![0.0, 0.005, 0.01]);
    }

    #[test]
    fn errors_name_the_column_and_the_row() {
        let cases = [
            ("t_s,hub_angle_rad\n0,0\n", "torque_Nm", "row 1"),
            (
                "t_s,torque_Nm,hub_angle_rad\n0,1,0\n0.1,1,NaN\n",
                "hub_angle_rad",
                "row 3",
            ),
            (
                "t_s,torque_Nm,hub_angle_rad\n0,1,0\n0.1,inf,0\n",
                "torque_Nm",
                "row 3",
            ),
            (
                "t_s,torque_Nm,hub_angle_rad\n0,1,0\n0.1,1,0\n0.1,1,0\n",
                "t_s",
                "row 4",
            ),
            (
                "t_s,torque_Nm,hub_angle_rad\n0,1,0\n0.1,x,0\n",
                "torque_Nm",
                "row 3",
            ),
            (
                "t_s,torque_Nm,hub_angle_rad\n0,0,0\n0.1,0,0\n",
                "torque_Nm",
                "row 2",
            ),
        ];
        for (text, column, row) in cases {
            let e = read_csv_text(text, "f.csv").unwrap_err().to_string();
            assert!(e.starts_with(column), "{text:?}: {e}");
            assert!(e.contains(row), "{text:?}: {e}");
        }
    }
}
