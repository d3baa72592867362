//! sqlite3 storage: the messages of a rosbag2 `.db3` file (ROS 2 Humble's default storage; a
//! bare file, or one file of a rosbag2 directory), in the order rosbag2 plays them (by
//! timestamp, then by insertion). The `topics` table declares each topic's name, type and
//! serialization; `messages` holds `topic_id`, `timestamp` \[ns\] and the serialized `data`.

use std::collections::HashMap;
use std::path::Path;

use rusqlite::{Connection, OpenFlags};

use super::RecordingError;
use super::storage::{Each, Message, Topic};

/// The first 16 bytes of every sqlite3 database file.
pub const MAGIC: &[u8; 16] = b"SQLite format 3\0";

/// The database's size in pages and its page size, from its 100-byte header, where the
/// header holds a valid size (sqlite ≥ 3.7.0 keeps it up to date).
fn declared_size(header: &[u8]) -> Option<(u64, u64)> {
    let be32 = |at: usize| {
        header
            .get(at..at + 4)
            .and_then(|b| b.try_into().ok())
            .map(u32::from_be_bytes)
    };
    let page = header
        .get(16..18)
        .map(|b| u16::from_be_bytes([b[0], b[1]]))?;
    let page = if page == 1 { 65_536 } else { u64::from(page) };
    let pages = be32(28)?;
    (pages > 0 && be32(24)? == be32(92)?).then_some((u64::from(pages), page))
}

/// Refuses a file that is not a sqlite3 database, or is shorter than its header says.
fn check_file(open: &Path, path: &Path) -> crate::Result<()> {
    use std::io::Read;
    let io = |source| crate::Error::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut file = std::fs::File::open(open).map_err(io)?;
    let len = file.metadata().map_err(io)?.len();
    let mut header = Vec::with_capacity(100);
    file.by_ref()
        .take(100)
        .read_to_end(&mut header)
        .map_err(io)?;
    if header.len() < 16 || &header[..16] != MAGIC {
        return Err(RecordingError::unreadable(
            path,
            "not a sqlite3 database (it does not start with `SQLite format 3`)",
        )
        .into());
    }
    if header.len() < 100 {
        return Err(RecordingError::Truncated {
            file: path.to_path_buf(),
            what: format!("the database header has {} of its 100 bytes", header.len()),
            hint: String::new(),
        }
        .into());
    }
    if let Some((pages, page)) = declared_size(&header)
        && len < pages * page
    {
        return Err(RecordingError::Truncated {
            file: path.to_path_buf(),
            what: format!(
                "the database holds {len} bytes of the {} its header declares ({pages} pages \
                 of {page} bytes)",
                pages * page
            ),
            hint: String::new(),
        }
        .into());
    }
    Ok(())
}

/// Hands each message of the rosbag2 sqlite3 file `path` to `each`, ordered by timestamp.
///
/// # Errors
/// [`crate::Error::Io`] if the file cannot be opened; [`RecordingError`] (as
/// [`crate::Error::Usage`]) for a file that is not a sqlite3 database, is cut short or damaged,
/// lacks the rosbag2 tables, or has a message of an undeclared topic; whatever `each` returns.
pub fn messages(path: &Path, each: &mut Each<'_>) -> crate::Result<()> {
    messages_as(path, path, each)
}

/// As [`messages`], for the database at `open` (a decompressed copy), naming `path` in errors.
///
/// # Errors
/// As [`messages`].
pub fn messages_as(open: &Path, path: &Path, each: &mut Each<'_>) -> crate::Result<()> {
    check_file(open, path)?;
    let bad = |e: rusqlite::Error| RecordingError::unreadable(path, format!("sqlite3: {e}"));
    let conn = Connection::open_with_flags(
        open,
        OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
    )
    .map_err(bad)?;
    let tables: Vec<String> = conn
        .prepare("SELECT name FROM sqlite_master WHERE type = 'table' ORDER BY name")
        .and_then(|mut s| {
            s.query_map([], |r| r.get::<_, String>(0))?
                .collect::<rusqlite::Result<Vec<_>>>()
        })
        .map_err(bad)?;
    for needed in ["topics", "messages"] {
        if !tables.iter().any(|t| t == needed) {
            return Err(RecordingError::unreadable(
                path,
                format!(
                    "not a rosbag2 sqlite3 storage: no table `{needed}` (tables: {})",
                    if tables.is_empty() {
                        "none".to_string()
                    } else {
                        tables.join(", ")
                    }
                ),
            )
            .into());
        }
    }
    let topics: HashMap<i64, Topic> = conn
        .prepare("SELECT id, name, type, serialization_format FROM topics")
        .and_then(|mut s| {
            s.query_map([], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    Topic {
                        name: r.get(1)?,
                        type_name: r.get(2)?,
                        encoding: r.get(3)?,
                    },
                ))
            })?
            .collect::<rusqlite::Result<HashMap<_, _>>>()
        })
        .map_err(bad)?;
    let mut statement = conn
        .prepare("SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp, id")
        .map_err(bad)?;
    let mut rows = statement.query([]).map_err(bad)?;
    while let Some(row) = rows.next().map_err(bad)? {
        let id: i64 = row.get(0).map_err(bad)?;
        let stamp: i64 = row.get(1).map_err(bad)?;
        let data = row
            .get_ref(2)
            .map_err(bad)?
            .as_blob()
            .map_err(|e| bad(e.into()))?;
        let topic = topics.get(&id).ok_or_else(|| {
            RecordingError::unreadable(
                path,
                format!(
                    "a message at {stamp} ns names topic id {id}, which `topics` does not declare"
                ),
            )
        })?;
        let log_time_ns = u64::try_from(stamp).map_err(|_| {
            RecordingError::unreadable(
                path,
                format!(
                    "a message of {} has the timestamp {stamp} ns, before 0",
                    topic.name
                ),
            )
        })?;
        each(Message {
            topic,
            log_time_ns,
            data,
        })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_header_size_counts_only_when_its_validity_stamp_matches() {
        let mut h = vec![0_u8; 100];
        h[..16].copy_from_slice(MAGIC);
        h[16..18].copy_from_slice(&4096_u16.to_be_bytes());
        h[24..28].copy_from_slice(&7_u32.to_be_bytes());
        h[28..32].copy_from_slice(&3_u32.to_be_bytes());
        assert_eq!(declared_size(&h), None);
        h[92..96].copy_from_slice(&7_u32.to_be_bytes());
        assert_eq!(declared_size(&h), Some((3, 4096)));
        h[16..18].copy_from_slice(&1_u16.to_be_bytes());
        assert_eq!(declared_size(&h), Some((3, 65_536)));
    }
}
