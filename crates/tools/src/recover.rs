//! `stack-tools recover DIR`: a recording cut short (its supervisor killed, or the disk full) made
//! whole. MCAP's stream readers read such a file to its cut, but the indexed readers (Python's
//! `make_reader`, Foxglove's file loader) need the summary at its end. Every record up to the last
//! complete one is written into a fresh file with a summary and an index, which replaces run.mcap;
//! the file as it was is kept as `run.mcap.cut` first, so nothing is lost. A file that already has
//! its summary is left as it is. A run that wrote no report.json (its supervisor was killed) gets one
//! rebuilt from the recording and its interval logs, marked as recovered ([`crate::recovered`]).

use std::path::Path;

use mcap::records::Record;

use crate::ToolError;

/// The recording of a report directory.
pub const RECORDING: &str = "run.mcap";
/// The name the cut recording is kept under.
pub const KEPT: &str = "run.mcap.cut";

/// What `recover` did.
#[derive(Debug, PartialEq)]
pub enum Recovered {
    /// The file had its summary: nothing done.
    AlreadyWhole,
    /// Rewritten with a summary: the messages, attachments and metadata records kept, and whether
    /// the file ended at a cut (a killed writer: the record it was writing lost) rather than at its
    /// data end (a recorder that closed it without a summary, as on a full disk).
    Rewritten {
        messages: u64,
        attachments: u64,
        metadata: u64,
        cut: bool,
        /// A report.json was rebuilt (the run had none).
        report: bool,
    },
}

impl std::fmt::Display for Recovered {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        match self {
            Recovered::AlreadyWhole => write!(
                f,
                "{RECORDING} is whole (it has its summary): left as it is"
            ),
            Recovered::Rewritten {
                messages,
                attachments,
                metadata,
                cut,
                report,
            } => write!(
                f,
                "{RECORDING} rewritten with its summary: {messages} messages, {attachments} attachments, \
                 {metadata} metadata records{}; the file as it was is kept as {KEPT}{}",
                if *cut {
                    " (it ended in the middle of a record: that record is lost)"
                } else {
                    ""
                },
                if *report {
                    "; report.json rebuilt from it and the .hlog files (marked recovered: see its \
                     not_rebuilt)"
                } else {
                    ""
                }
            ),
        }
    }
}

/// Makes `dir`'s run.mcap whole (see the module).
pub fn recover(dir: &Path) -> Result<Recovered, ToolError> {
    let path = dir.join(RECORDING);
    let read_err = |source| ToolError::Read {
        path: path.display().to_string(),
        source,
    };
    let bytes =
        robot_config::untrusted::read_bytes(&path, robot_config::untrusted::RECORDING_LIMIT)
            .map_err(read_err)?;
    if !bytes.starts_with(b"\x89MCAP0\r\n") {
        return Err(ToolError::NotRecording {
            path: path.display().to_string(),
        });
    }
    if let Ok(Some(_)) = mcap::Summary::read(&bytes) {
        return Ok(Recovered::AlreadyWhole);
    }
    let report = report_format::ReportDir::open(dir).map_err(ToolError::Write)?;
    report.keep_as(RECORDING, KEPT).map_err(ToolError::Write)?;
    let mut done = None;
    report
        .write_with(RECORDING, |w| {
            done = Some(rewrite(&bytes, w).map_err(std::io::Error::other)?);
            Ok(())
        })
        .map_err(ToolError::Write)?;
    let (mut done, seen) = done.expect("written");
    let has_report = std::fs::symlink_metadata(dir.join("report.json")).is_ok();
    if !has_report {
        let size = std::fs::symlink_metadata(&path).map_or(0, |m| m.len());
        let text = serde_json::to_string_pretty(&crate::recovered::report(dir, &seen, size))
            .map_err(report_format::ReportError::encode("report.json"))
            .map_err(ToolError::Write)?;
        report
            .write("report.json", text.as_bytes())
            .map_err(ToolError::Write)?;
        if let Recovered::Rewritten { report, .. } = &mut done {
            *report = true;
        }
    }
    Ok(done)
}

/// Writes every complete record of `bytes` into `out`, as MCAP with a summary.
fn rewrite(
    bytes: &[u8],
    out: &mut std::io::BufWriter<std::fs::File>,
) -> mcap::McapResult<(Recovered, crate::recovered::Seen)> {
    let mut seen = crate::recovered::Seen::default();
    let mut topics = std::collections::BTreeMap::new();
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("")
        .create(out)?;
    let (mut messages, mut attachments, mut metadata) = (0, 0, 0);
    let options = mcap::read::Options::IgnoreEndMagic.into();
    let records = mcap::read::ChunkFlattener::new_with_options(bytes, options)?;
    let mut ended_cleanly = false;
    for record in records {
        let Ok(record) = record else { break };
        match record {
            Record::Schema { header, data } => {
                w.add_schema_with_id(header.id, &header.name, &header.encoding, &data)?;
            }
            Record::Channel(c) => {
                topics.insert(c.id, c.topic.clone());
                w.add_channel_with_id(
                    c.id,
                    c.schema_id,
                    &c.topic,
                    &c.message_encoding,
                    &c.metadata,
                )?;
            }
            Record::Message { header, data } => {
                if let Some(topic) = topics.get(&header.channel_id) {
                    seen.message(topic, header.log_time, &data);
                }
                w.write_to_known_channel(&header, &data)?;
                messages += 1;
            }
            Record::Attachment { header, data, .. } => {
                if header.name == robot_config::processes::CONFIG_ATTACHMENT {
                    seen.config_toml = String::from_utf8(data.to_vec()).ok();
                }
                w.attach(&mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                })?;
                attachments += 1;
            }
            Record::Metadata(m) => {
                if m.name == robot_config::processes::RECORDING_METADATA {
                    seen.metadata = m.metadata.clone();
                }
                w.write_metadata(&m)?;
                metadata += 1;
            }
            Record::DataEnd(_) => {
                ended_cleanly = true;
                break;
            }
            _ => {}
        }
    }
    w.finish()?;
    let done = Recovered::Rewritten {
        messages,
        attachments,
        metadata,
        cut: !ended_cleanly,
        report: false,
    };
    Ok((done, seen))
}
