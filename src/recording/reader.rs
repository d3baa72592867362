//! Which reader a recording goes to, and the arm's record read from it: a rosbag2 directory
//! (or its `metadata.yaml`), an MCAP or sqlite3 file by its first bytes (or, for a file too
//! short or damaged to tell, its `.mcap` or `.db3` extension), else a CSV file.

use std::io::Read;
use std::path::{Path, PathBuf};

use super::RecordingError;
use super::arm::{ArmTopics, Stamps, read_arm};
use super::csv::read_csv;
use super::rosbag2::{METADATA, is_bag};
use super::sqlite::MAGIC as SQLITE_MAGIC;
use crate::identify::Record;

/// The kind of a recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Format {
    /// A CSV file of the columns `simulate --out` writes.
    Csv,
    /// An MCAP file (uncompressed, zstd or lz4 chunks).
    Mcap,
    /// A rosbag2 sqlite3 file (`.db3`).
    Sqlite3,
    /// A rosbag2 directory: `metadata.yaml` and its storage files.
    Rosbag2,
}

impl Format {
    /// The recording at `path` and its format (`dir/metadata.yaml` is the bag `dir`).
    ///
    /// # Errors
    /// [`crate::Error::Io`] if the file cannot be opened; [`RecordingError::Unreadable`] (as
    /// [`crate::Error::Usage`]) for a directory that is not a rosbag2 bag, naming what it
    /// holds.
    pub fn detect(path: &Path) -> crate::Result<(PathBuf, Format)> {
        if path.file_name().is_some_and(|n| n == METADATA) && path.is_file() {
            let dir = path.parent().unwrap_or(Path::new("."));
            return Ok((dir.to_path_buf(), Format::Rosbag2));
        }
        if is_bag(path) {
            return Ok((path.to_path_buf(), Format::Rosbag2));
        }
        if path.is_dir() {
            let mut names: Vec<String> = std::fs::read_dir(path)
                .map_err(|source| crate::Error::Io {
                    path: path.to_path_buf(),
                    source,
                })?
                .filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect();
            names.sort();
            return Err(RecordingError::unreadable(
                path,
                format!(
                    "a directory without {METADATA}: not a rosbag2 bag (it holds: {})",
                    if names.is_empty() {
                        "nothing".into()
                    } else {
                        names.join(", ")
                    }
                ),
            )
            .into());
        }
        let mut head = Vec::with_capacity(16);
        std::fs::File::open(path)
            .and_then(|f| f.take(16).read_to_end(&mut head))
            .map_err(|source| crate::Error::Io {
                path: path.to_path_buf(),
                source,
            })?;
        let extension = |e: &str| path.extension().is_some_and(|x| x.eq_ignore_ascii_case(e));
        let format = if head.starts_with(::mcap::MAGIC) || extension("mcap") {
            Format::Mcap
        } else if head.starts_with(SQLITE_MAGIC) || extension("db3") {
            Format::Sqlite3
        } else {
            Format::Csv
        };
        Ok((path.to_path_buf(), format))
    }

    /// Whether the recording is a bag of ROS 2 messages (not a CSV file).
    pub fn is_bag(self) -> bool {
        self != Format::Csv
    }
}

/// A recording as read.
#[derive(Debug, Clone)]
pub struct Recording {
    /// The arm's record.
    pub record: Record,
    /// What it was read from.
    pub format: Format,
    /// The files read, in order (the CSV, the MCAP or sqlite3 file, or a bag's storage files).
    pub files: Vec<PathBuf>,
    /// For a bag, the integer nanoseconds each of the record's times was read from (empty for
    /// a CSV, whose times are its `t_s` text).
    pub stamps: Stamps,
}

/// Reads the arm's record from the recording at `path` (see the module docs); `topics` says
/// where the arm is in a bag.
///
/// # Errors
/// As [`Format::detect`], [`read_csv`] and [`read_arm`].
pub fn read_record(path: &Path, topics: &ArmTopics) -> crate::Result<Recording> {
    let (path, format) = Format::detect(path)?;
    let (record, files, stamps) = match format {
        Format::Csv => (read_csv(&path)?, vec![path.clone()], Stamps::new()),
        bag => read_arm(&path, bag, topics)?,
    };
    Ok(Recording {
        record,
        format,
        files,
        stamps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("sff_twin_reader_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    #[test]
    fn the_first_bytes_tell_the_format_before_the_extension() {
        let mcap = scratch("named.csv");
        let mut bytes = ::mcap::MAGIC.to_vec();
        bytes.extend_from_slice(b"rest");
        std::fs::write(&mcap, &bytes).unwrap();
        assert_eq!(Format::detect(&mcap).unwrap().1, Format::Mcap);
        let db = scratch("run1_0.bin");
        std::fs::write(&db, b"SQLite format 3\0and more").unwrap();
        assert_eq!(Format::detect(&db).unwrap().1, Format::Sqlite3);
        let short = scratch("empty.mcap");
        std::fs::write(&short, b"").unwrap();
        assert_eq!(Format::detect(&short).unwrap().1, Format::Mcap);
        let csv = scratch("arm.txt");
        std::fs::write(&csv, b"t_s,torque_Nm\n").unwrap();
        assert_eq!(Format::detect(&csv).unwrap().1, Format::Csv);
        for p in [mcap, db, short, csv] {
            std::fs::remove_file(p).unwrap();
        }
    }

    #[test]
    fn a_bag_is_its_directory_or_its_metadata_and_another_directory_is_refused() {
        let bag = scratch("run1");
        std::fs::create_dir_all(&bag).unwrap();
        let e = Format::detect(&bag).unwrap_err().to_string();
        assert!(
            e.contains("run1: a directory without metadata.yaml") && e.contains("nothing"),
            "{e}"
        );
        std::fs::write(bag.join("metadata.yaml"), "x: 1\n").unwrap();
        assert_eq!(
            Format::detect(&bag).unwrap(),
            (bag.clone(), Format::Rosbag2)
        );
        assert_eq!(
            Format::detect(&bag.join("metadata.yaml")).unwrap(),
            (bag.clone(), Format::Rosbag2)
        );
        std::fs::remove_dir_all(&bag).unwrap();
    }
}
