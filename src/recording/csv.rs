//! CSV recordings: a header line of column names; `t_s` and `torque_Nm` are required, every
//! measured output column present ([`Output::column`]) is read, other columns are ignored.
//! Errors name the column and the line (`row 1` is the header).

use std::path::Path;

use super::RecordingError;
use crate::identify::IdentifyError;
use crate::identify::record::{Output, Record, Series};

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

/// The text of a CSV file.
///
/// # Errors
/// [`crate::Error::Io`] if the file cannot be read; [`RecordingError::Unreadable`] (as
/// [`crate::Error::Usage`]) if it is not UTF-8 text.
pub fn read_text(path: &Path) -> crate::Result<String> {
    std::fs::read_to_string(path).map_err(|source| {
        if source.kind() == std::io::ErrorKind::InvalidData {
            RecordingError::unreadable(
                path,
                "not a recording: not UTF-8 text (a CSV), and neither an MCAP file nor a \
                 sqlite3 database by its first bytes",
            )
            .into()
        } else {
            crate::Error::Io {
                path: path.to_path_buf(),
                source,
            }
        }
    })
}

/// Reads a CSV record from a file (see [`read_csv_text`]).
///
/// # Errors
/// As [`read_text`] and [`read_csv_text`].
pub fn read_csv(path: &Path) -> crate::Result<Record> {
    let text = read_text(path)?;
    Ok(read_csv_text(&text, &path.display().to_string())?)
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
