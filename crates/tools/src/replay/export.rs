//! `replay --export T0..T1 FILE`: an incident cut into a small recording that replays on its own.
//! The cores' state at any tick depends on every tick before it, so the cut keeps from the start
//! what the cores read (states, commands, profiles) and the records a replay compares (the config,
//! the program, the events' metadata), and adds within the window every other channel (heartbeats,
//! status, events) for a reader such as Foxglove. After T1 nothing is kept: a safe stop inside the
//! window is the last thing replayed.

use std::path::Path;

use robot_config::processes::{self, CONFIG_ATTACHMENT, EVENT_METADATA, RECORDING_METADATA};

use super::ReplayError;

/// A window of a recording, s from its first message.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Window {
    pub from_s: f64,
    pub to_s: f64,
}

impl std::str::FromStr for Window {
    type Err = WindowError;

    /// `T0..T1`, or `..T1` (from the start), seconds from the recording's first message.
    fn from_str(s: &str) -> Result<Window, WindowError> {
        let (a, b) = s.split_once("..").ok_or(WindowError::Form)?;
        let num = |x: &str| x.trim().parse::<f64>().map_err(|_| WindowError::Form);
        let from_s = if a.trim().is_empty() { 0.0 } else { num(a)? };
        let to_s = num(b)?;
        if !(from_s.is_finite() && to_s.is_finite() && 0.0 <= from_s && from_s < to_s) {
            return Err(WindowError::Order);
        }
        Ok(Window { from_s, to_s })
    }
}

/// A window that does not read.
#[derive(Debug, thiserror::Error)]
pub enum WindowError {
    #[error("a window is T0..T1 or ..T1, seconds from the recording's first message")]
    Form,
    #[error("a window needs 0 <= T0 < T1, both finite")]
    Order,
}

/// What an export wrote.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Exported {
    pub messages: u64,
    pub bytes: u64,
}

/// Writes the cut of `bytes` (named `source`) to `out` (created new: an existing file or a symlink
/// there is refused).
pub fn export(bytes: &[u8], source: &str, w: Window, out: &Path) -> Result<Exported, ReplayError> {
    let bad = |e: mcap::McapError| ReplayError::NotARecording {
        path: source.to_string(),
        source: e,
    };
    let io = |e: std::io::Error| ReplayError::Write {
        path: out.display().to_string(),
        source: e,
    };
    let file = create_new(out).map_err(io)?;
    // Offline, so compressed hard: a fixture in a repository should be small.
    let mut writer = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_level(19)
        .chunk_size(Some(8 << 20))
        .profile("")
        .create(std::io::BufWriter::new(file))
        .map_err(bad)?;
    let first = mcap::MessageStream::new(bytes)
        .map_err(bad)?
        .find_map(Result::ok)
        .map_or(0, |m| m.log_time);
    let (from, to) = (
        first + (w.from_s * 1e9) as u64,
        first + (w.to_s * 1e9) as u64,
    );
    copy_records(bytes, &mut writer, to).map_err(bad)?;
    let mut n = 0;
    for m in mcap::MessageStream::new(bytes).map_err(bad)? {
        let Ok(m) = m else { break };
        if m.log_time > to {
            break;
        }
        let replayed = matches!(processes::of_topic(&m.channel.topic), Some((_, false)));
        if replayed || m.log_time >= from {
            writer.write(&m).map_err(bad)?;
            n += 1;
        }
    }
    writer.finish().map_err(bad)?;
    drop(writer);
    let bytes = std::fs::symlink_metadata(out).map_err(io)?.len();
    Ok(Exported { messages: n, bytes })
}

/// The config attachment, the program's metadata and the events' metadata up to `to` (ns).
fn copy_records(
    bytes: &[u8],
    w: &mut mcap::Writer<std::io::BufWriter<std::fs::File>>,
    to: u64,
) -> Result<(), mcap::McapError> {
    for record in mcap::read::LinearReader::new(bytes)? {
        let Ok(record) = record else { break };
        match record {
            mcap::records::Record::Attachment { header, data, .. }
                if header.name == CONFIG_ATTACHMENT =>
            {
                w.attach(&mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                })?;
            }
            mcap::records::Record::Metadata(m) if m.name == RECORDING_METADATA => {
                w.write_metadata(&m)?;
            }
            mcap::records::Record::Metadata(m) if m.name == EVENT_METADATA => {
                let at = m
                    .metadata
                    .get("log_time")
                    .and_then(|t| t.parse::<u64>().ok());
                if at.is_some_and(|t| t <= to) {
                    w.write_metadata(&m)?;
                }
            }
            _ => {}
        }
    }
    Ok(())
}

/// A new file at `path`: refused when anything is there (a link included: none is followed).
pub fn create_new(path: &Path) -> std::io::Result<std::fs::File> {
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(path)
}
