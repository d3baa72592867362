//! Recordings of the arm, as `identify` and `estimate` read them (and `recover` the MCAP
//! files): CSV files, and the bags `ros2 bag record` writes, by the storage each has.
//!
//! - [`reader`]: which reader a path goes to, and the arm's record read from it.
//! - [`csv`]: CSV files of the columns `simulate --out` writes.
//! - [`arm`]: the arm's record from a bag's messages, decoded by their declared types.
//! - [`storage`]: a bag's messages, whatever stores them.
//! - [`mcap_file`]: MCAP files (uncompressed, zstd and lz4 chunks).
//! - [`sqlite`]: rosbag2 sqlite3 files (`.db3`).
//! - [`rosbag2`]: rosbag2 directories (`metadata.yaml`, one or several split files).
//! - [`error`]: what makes a recording unreadable.

pub mod arm;
pub mod csv;
pub mod error;
pub mod mcap_file;
pub mod reader;
pub mod rosbag2;
pub mod sqlite;
pub mod storage;

pub use arm::{ArmTopics, Stamps};
pub use error::RecordingError;
pub use reader::{Format, Recording, read_record};
