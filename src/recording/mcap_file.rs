//! MCAP storage: the messages of an MCAP file (a bare `.mcap`, or one file of a rosbag2
//! directory), read as a stream reader reads them, with uncompressed, zstd and lz4 chunks.
//! Each channel declares its topic, its message encoding and, through its schema, its type.

use std::collections::HashMap;
use std::path::Path;

use super::RecordingError;
use super::storage::{Each, Message, Topic};

/// The chunk compressions read (`""` is none).
pub const CODECS: &str = "zstd, lz4 or none";

/// The [`RecordingError`] of an MCAP reading failure in `file`; `what` says where.
pub fn error(file: &Path, what: &str, e: ::mcap::McapError) -> RecordingError {
    use ::mcap::McapError as E;
    match e {
        E::BadMagic => RecordingError::unreadable(
            file,
            "not an MCAP file (it does not start with the MCAP magic)",
        ),
        E::UnexpectedEof | E::UnexpectedEoc => RecordingError::Truncated {
            file: file.to_path_buf(),
            what: format!("{what} ends inside a record"),
            hint: format!("; `sff_twin recover {}` completes it", file.display()),
        },
        E::UnsupportedCompression(codec) => RecordingError::UnknownCompression {
            file: file.to_path_buf(),
            what: "a chunk".into(),
            codec,
            allowed: CODECS,
        },
        other => RecordingError::unreadable(file, format!("{what} is damaged: {other}")),
    }
}

/// Hands each message of the MCAP file `path` to `each`, in file order.
///
/// # Errors
/// [`crate::Error::Io`] if the file cannot be read; [`RecordingError`] (as
/// [`crate::Error::Usage`]) for a file that is not MCAP, is damaged or cut short, or has
/// chunks compressed with another codec than [`CODECS`]; whatever `each` returns.
pub fn messages(path: &Path, each: &mut Each<'_>) -> crate::Result<()> {
    let bytes = std::fs::read(path).map_err(|source| crate::Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    messages_in(path, &bytes, each)
}

/// As [`messages`], for the bytes of the file `path`.
///
/// # Errors
/// As [`messages`].
pub fn messages_in(path: &Path, bytes: &[u8], each: &mut Each<'_>) -> crate::Result<()> {
    let stream = ::mcap::MessageStream::new(bytes).map_err(|e| error(path, "the file", e))?;
    let mut topics: HashMap<u16, Topic> = HashMap::new();
    for message in stream {
        let message = message.map_err(|e| error(path, "the file", e))?;
        let channel = &message.channel;
        let topic = topics.entry(channel.id).or_insert_with(|| Topic {
            name: channel.topic.clone(),
            type_name: channel
                .schema
                .as_ref()
                .map(|s| s.name.clone())
                .unwrap_or_default(),
            encoding: channel.message_encoding.clone(),
        });
        each(Message {
            topic,
            log_time_ns: message.log_time,
            data: &message.data,
        })?;
    }
    Ok(())
}

/// The records inside one complete chunk (decompressed with its codec, its CRC checked), or
/// why they cannot be had, in words.
///
/// # Errors
/// The reason: a codec other than [`CODECS`], a CRC that does not match, a record cut inside
/// the chunk.
pub fn chunk_records(
    header: ::mcap::records::ChunkHeader,
    data: &[u8],
) -> Result<Vec<::mcap::records::Record<'static>>, String> {
    use ::mcap::McapError as E;
    let records = ::mcap::read::ChunkReader::new(header, data).and_then(|r| {
        r.map(|x| x.map(::mcap::records::Record::into_owned))
            .collect::<::mcap::McapResult<Vec<_>>>()
    });
    records.map_err(|e| match e {
        E::UnsupportedCompression(codec) => {
            format!("it is compressed with `{codec}`, which is not read (allowed: {CODECS})")
        }
        other => format!("it is damaged: {other}"),
    })
}
