//! The messages of a bag, whatever stores them: each with its topic as the bag declares it
//! (name, message type, serialization), its log time and its serialized bytes, handed on in
//! the order the storage holds them.

use std::path::Path;

use super::reader::Format;
use super::{mcap_file, rosbag2, sqlite};

/// A topic as a bag declares it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Topic {
    /// The absolute topic name (`/arm1/joint_states`).
    pub name: String,
    /// The message type, `pkg/msg/Name` (`sensor_msgs/msg/JointState`); empty where the bag
    /// declares none.
    pub type_name: String,
    /// The serialization of its messages (`cdr`).
    pub encoding: String,
}

/// One message of a bag.
#[derive(Debug, Clone, Copy)]
pub struct Message<'a> {
    /// Its topic.
    pub topic: &'a Topic,
    /// When it was logged (received by the recorder) \[ns\].
    pub log_time_ns: u64,
    /// Its serialized bytes.
    pub data: &'a [u8],
}

/// What is done with each message; an error stops the reading and is returned.
pub type Each<'e> = dyn FnMut(Message<'_>) -> crate::Result<()> + 'e;

/// Hands each message of the bag at `path` (a storage file of `format`, or a rosbag2
/// directory) to `each`, in storage order, and returns the files read, in order.
///
/// # Errors
/// [`super::RecordingError`] (as [`crate::Error::Usage`]) for a file that is not of its format,
/// damaged, cut short or compressed with a codec not read; [`crate::Error::Io`] for a file that
/// cannot be read; whatever `each` returns.
pub fn messages(
    path: &Path,
    format: Format,
    each: &mut Each<'_>,
) -> crate::Result<Vec<std::path::PathBuf>> {
    match format {
        Format::Mcap => mcap_file::messages(path, each).map(|()| vec![path.to_path_buf()]),
        Format::Sqlite3 => sqlite::messages(path, each).map(|()| vec![path.to_path_buf()]),
        Format::Rosbag2 => rosbag2::messages(path, each),
        Format::Csv => {
            Err(super::RecordingError::unreadable(path, "a CSV file holds no bag messages").into())
        }
    }
}
