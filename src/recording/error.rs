//! What can make a recording unreadable: each error names the file and what is wrong in it.

use std::path::PathBuf;

/// A recording that cannot be read, or that does not hold what the reader needs.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordingError {
    /// The file is not of the format its name or first bytes say, or cannot be parsed.
    #[error("{file}: {what}")]
    Unreadable {
        /// The file concerned.
        file: PathBuf,
        /// What is wrong, in words.
        what: String,
    },
    /// The file ends inside a record: the recording was not finished or was cut short.
    #[error("{file}: {what}: the file is cut short (a recording that was not finished?{hint})")]
    Truncated {
        /// The file concerned.
        file: PathBuf,
        /// Where it ends.
        what: String,
        /// How to complete it, where the twin can (`; sff_twin recover FILE completes it`).
        hint: String,
    },
    /// Data compressed with a codec the reader does not have.
    #[error("{file}: {what} is compressed with `{codec}`, which is not read (allowed: {allowed})")]
    UnknownCompression {
        /// The file concerned.
        file: PathBuf,
        /// What is compressed (`the chunk at byte 112`, `the bag`).
        what: String,
        /// The codec's name as the file gives it.
        codec: String,
        /// The codecs that are read.
        allowed: &'static str,
    },
    /// A topic the reader needs is declared with another message type or serialization.
    #[error("{file}: topic {topic} is declared as `{declared}`; allowed: {allowed}")]
    WrongType {
        /// The file concerned.
        file: PathBuf,
        /// The topic.
        topic: String,
        /// The type (or serialization) the recording declares for it.
        declared: String,
        /// What the reader can decode there.
        allowed: String,
    },
    /// A field of a rosbag2 directory's `metadata.yaml` is missing or out of its range.
    #[error("{file}: {field}: {what}")]
    Metadata {
        /// The `metadata.yaml` concerned.
        file: PathBuf,
        /// The field (`rosbag2_bagfile_information.storage_identifier`).
        field: String,
        /// What is wrong, with the allowed values and the value found.
        what: String,
    },
}

impl RecordingError {
    pub(crate) fn unreadable(file: &std::path::Path, what: impl Into<String>) -> Self {
        RecordingError::Unreadable {
            file: file.to_path_buf(),
            what: what.into(),
        }
    }
}

impl From<RecordingError> for crate::Error {
    fn from(e: RecordingError) -> Self {
        crate::Error::Usage(e.to_string())
    }
}
