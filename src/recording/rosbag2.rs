//! A rosbag2 directory (what `ros2 bag record -o run1` creates): its `metadata.yaml` names
//! the storage (`mcap` or `sqlite3`) and the storage files, one or several when the recording
//! was split, which are read in the order it lists them. The message counts it declares are
//! checked against what the files hold, so a missing or cut split is told, not skipped.
//! Compression by rosbag2 itself (`--compression-mode file|message`) is read for zstd.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::RecordingError;
use super::storage::{Each, Message};
use super::{mcap_file, sqlite};

/// The file every rosbag2 directory has.
pub const METADATA: &str = "metadata.yaml";

/// The compressions rosbag2 writes that are read.
const COMPRESSIONS: &str = "zstd or none";

#[derive(Debug, Deserialize)]
struct Document {
    rosbag2_bagfile_information: Information,
}

#[derive(Debug, Deserialize)]
struct Information {
    version: Option<u32>,
    storage_identifier: String,
    #[serde(default)]
    relative_file_paths: Vec<String>,
    #[serde(default)]
    topics_with_message_count: Vec<TopicCount>,
    #[serde(default)]
    compression_format: String,
    #[serde(default)]
    compression_mode: String,
}

#[derive(Debug, Deserialize)]
struct TopicCount {
    topic_metadata: TopicMetadata,
    message_count: u64,
}

#[derive(Debug, Deserialize)]
struct TopicMetadata {
    name: String,
}

/// How rosbag2 compressed the bag.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Compression {
    None,
    /// Each storage file is a zstd stream (`run1_0.mcap.zstd`).
    File,
    /// Each message's data is a zstd frame.
    Message,
}

/// Whether `path` is a rosbag2 directory (a directory holding `metadata.yaml`).
pub fn is_bag(path: &Path) -> bool {
    path.is_dir() && path.join(METADATA).is_file()
}

fn metadata_error(file: &Path, field: &str, what: String) -> crate::Error {
    RecordingError::Metadata {
        file: file.to_path_buf(),
        field: format!("rosbag2_bagfile_information.{field}"),
        what,
    }
    .into()
}

fn compression(meta: &Path, info: &Information) -> crate::Result<Compression> {
    let mode = info.compression_mode.to_ascii_uppercase();
    let mode = match mode.as_str() {
        "" | "NONE" => return Ok(Compression::None),
        "FILE" => Compression::File,
        "MESSAGE" => Compression::Message,
        _ => {
            return Err(metadata_error(
                meta,
                "compression_mode",
                format!(
                    "allowed FILE, MESSAGE, NONE or empty, got `{}`",
                    info.compression_mode
                ),
            ));
        }
    };
    if info.compression_format != "zstd" {
        return Err(RecordingError::UnknownCompression {
            file: meta.to_path_buf(),
            what: format!(
                "the bag (compression_mode {})",
                info.compression_mode.to_ascii_uppercase()
            ),
            codec: info.compression_format.clone(),
            allowed: COMPRESSIONS,
        }
        .into());
    }
    Ok(mode)
}

fn unzstd(path: &Path, what: &str, data: &[u8]) -> crate::Result<Vec<u8>> {
    zstd::stream::decode_all(data).map_err(|e| {
        RecordingError::unreadable(path, format!("{what} is not a whole zstd stream: {e}")).into()
    })
}

/// Hands each message of the rosbag2 directory `dir` to `each`: the storage files in the
/// order `metadata.yaml` lists them, each in storage order. Returns the files read.
///
/// # Errors
/// [`crate::Error::Io`] if `metadata.yaml` or a storage file cannot be read;
/// [`RecordingError`] (as [`crate::Error::Usage`]) for a `metadata.yaml` that is not rosbag2
/// metadata, an unknown storage or compression, a listed file that is missing, message counts
/// that differ from the metadata's; the errors of the storage readers; whatever `each`
/// returns.
pub fn messages(dir: &Path, each: &mut Each<'_>) -> crate::Result<Vec<PathBuf>> {
    let meta = dir.join(METADATA);
    let text = std::fs::read_to_string(&meta).map_err(|source| crate::Error::Io {
        path: meta.clone(),
        source,
    })?;
    let doc: Document = serde_norway::from_str(&text)
        .map_err(|e| RecordingError::unreadable(&meta, format!("not rosbag2 metadata: {e}")))?;
    let info = doc.rosbag2_bagfile_information;
    let storage = info.storage_identifier.as_str();
    if !matches!(storage, "mcap" | "sqlite3") {
        return Err(metadata_error(
            &meta,
            "storage_identifier",
            format!("allowed mcap or sqlite3, got `{storage}`"),
        ));
    }
    if info.relative_file_paths.is_empty() {
        return Err(metadata_error(
            &meta,
            "relative_file_paths",
            "lists no storage file".into(),
        ));
    }
    let compression = compression(&meta, &info)?;
    let files: Vec<PathBuf> = info
        .relative_file_paths
        .iter()
        .map(|f| {
            // Versions before 4 list the paths with the bag's directory in front.
            let p = Path::new(f);
            match (
                info.version,
                p.strip_prefix(dir.file_name().unwrap_or_default()),
            ) {
                (Some(v), Ok(rest)) if v < 4 && !dir.join(p).is_file() => dir.join(rest),
                _ => dir.join(p),
            }
        })
        .collect();
    if let Some(missing) = files.iter().find(|f| !f.is_file()) {
        return Err(metadata_error(
            &meta,
            "relative_file_paths",
            format!(
                "lists {}, which is not in the directory ({} files listed)",
                missing.display(),
                files.len()
            ),
        ));
    }
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    for file in &files {
        let mut counted = |m: Message<'_>| -> crate::Result<()> {
            *counts.entry(m.topic.name.clone()).or_default() += 1;
            if compression == Compression::Message {
                let data = unzstd(file, &format!("a message of {}", m.topic.name), m.data)?;
                each(Message { data: &data, ..m })
            } else {
                each(m)
            }
        };
        if compression == Compression::File {
            let packed = std::fs::read(file).map_err(|source| crate::Error::Io {
                path: file.clone(),
                source,
            })?;
            let bytes = unzstd(file, "the file", &packed)?;
            if storage == "mcap" {
                mcap_file::messages_in(file, &bytes, &mut counted)?;
            } else {
                let plain = decompressed_copy(file, &bytes)?;
                let read = sqlite::messages_as(plain.path(), file, &mut counted);
                drop(plain);
                read?;
            }
        } else if storage == "mcap" {
            mcap_file::messages(file, &mut counted)?;
        } else {
            sqlite::messages(file, &mut counted)?;
        }
    }
    for t in &info.topics_with_message_count {
        let held = counts.get(&t.topic_metadata.name).copied().unwrap_or(0);
        if held != t.message_count {
            return Err(metadata_error(
                &meta,
                "topics_with_message_count",
                format!(
                    "declares {} messages on {}, the storage files hold {held} (a split missing \
                     or cut short?)",
                    t.message_count, t.topic_metadata.name
                ),
            ));
        }
    }
    Ok(files)
}

/// A decompressed storage file, removed when dropped.
#[derive(Debug)]
struct Scratch(PathBuf);

impl Scratch {
    fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// Writes `bytes` (the decompressed `file`) to a scratch file of the system's temporary
/// directory, for sqlite, which reads only files.
fn decompressed_copy(file: &Path, bytes: &[u8]) -> crate::Result<Scratch> {
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let name = format!(
        "sff_twin_{}_{}_{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed),
        file.file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default()
    );
    let scratch = Scratch(std::env::temp_dir().join(name));
    std::fs::write(scratch.path(), bytes).map_err(|source| crate::Error::Io {
        path: scratch.path().to_path_buf(),
        source,
    })?;
    Ok(scratch)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bag(name: &str, metadata: &str) -> PathBuf {
        let dir = std::env::temp_dir()
            .join(format!("sff_twin_rosbag2_{}", std::process::id()))
            .join(name);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join(METADATA), metadata).unwrap();
        dir
    }

    fn error_of(dir: &Path) -> String {
        messages(dir, &mut |_| Ok(())).unwrap_err().to_string()
    }

    #[test]
    fn metadata_out_of_range_is_refused_naming_the_field_and_the_value() {
        let head = "rosbag2_bagfile_information:\n  version: 9\n";
        let cases = [
            (
                "storage",
                format!("{head}  storage_identifier: rosbag_v1\n  relative_file_paths: [a]\n"),
                "storage_identifier: allowed mcap or sqlite3, got `rosbag_v1`",
            ),
            (
                "files",
                format!("{head}  storage_identifier: mcap\n"),
                "relative_file_paths: lists no storage file",
            ),
            (
                "mode",
                format!(
                    "{head}  storage_identifier: mcap\n  relative_file_paths: [a.mcap]\n  \
                     compression_mode: chunk\n  compression_format: zstd\n"
                ),
                "compression_mode: allowed FILE, MESSAGE, NONE or empty, got `chunk`",
            ),
            (
                "codec",
                format!(
                    "{head}  storage_identifier: mcap\n  relative_file_paths: [a.mcap.lz4]\n  \
                     compression_mode: file\n  compression_format: lz4\n"
                ),
                "the bag (compression_mode FILE) is compressed with `lz4`, which is not read \
                 (allowed: zstd or none)",
            ),
            (
                "missing",
                format!("{head}  storage_identifier: sqlite3\n  relative_file_paths: [b_0.db3]\n"),
                "b_0.db3, which is not in the directory (1 files listed)",
            ),
            (
                "not metadata",
                "[1, 2]\n".to_string(),
                "not rosbag2 metadata",
            ),
        ];
        for (name, text, want) in cases {
            let dir = bag(name, &text);
            let e = error_of(&dir);
            assert!(
                e.starts_with(&dir.join(METADATA).display().to_string()) && e.contains(want),
                "{name}: {e}"
            );
        }
        let _ = std::fs::remove_dir_all(
            std::env::temp_dir().join(format!("sff_twin_rosbag2_{}", std::process::id())),
        );
    }
}
