//! The crate's error type.

use std::path::PathBuf;

use crate::model::ModelError;

/// Everything that can fail in the library, outside the physics core's own [`ModelError`].
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A physics-core failure.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A configuration value or file is invalid.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// A command-line argument is invalid.
    #[error("{0}")]
    Usage(String),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file concerned.
        path: PathBuf,
        /// The underlying failure.
        #[source]
        source: std::io::Error,
    },
    /// A ROS 2 / DDS failure.
    #[error("ROS 2: {0}")]
    Ros(String),
}

/// The crate's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
