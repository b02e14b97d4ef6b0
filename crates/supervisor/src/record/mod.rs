//! `run.mcap`: every message of the run, recorded for Foxglove (and any MCAP reader) by a thread of
//! its own, off the 1 kHz paths. The monitor hands each message it receives over a bounded,
//! preallocated channel (`try_send`: it never blocks, never allocates, and takes no lock: this thread
//! polls); what did not fit is counted per channel, not hidden. One channel per stream: the stack's
//! messages in protobuf (`proto`), the status and the events in JSON with a JSON Schema, in
//! zstd-compressed chunks; the live view (`live`) gets each message the recorder wrote.

pub mod live;
pub mod proto;
pub mod scene;

use std::collections::BTreeMap;
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, TrySendError, sync_channel};

use ipc_types::{ControlCommand, Heartbeat, ImpedanceProfile, PlantState, Process};
use robot_config::processes;
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

pub use proto::{Decoder, ProtoSchema};

use crate::output::ReportError;
use crate::output::dir::ReportDir;
pub use live::{Live, LiveReport};

type Result<T> = std::result::Result<T, ReportError>;

/// An MCAP or JSON error of the recording.
fn mcap_err(e: impl std::error::Error + Send + Sync + 'static) -> ReportError {
    ReportError::encode("run.mcap")(e)
}

/// One recorded message, with the supervisor's receive time (CLOCK_MONOTONIC, ns).
#[derive(Debug)]
pub(crate) enum Rec {
    State(u64, PlantState),
    Command(u64, ControlCommand),
    Profile(u64, ImpedanceProfile),
    /// A heartbeat, with the process whose port it came on (its channel).
    Heartbeat(u64, ipc_types::Process, Heartbeat),
    /// The status of the second that ended (from the report thread): its JSON.
    Status(u64, String),
    /// A supervisor event (from the report thread, which may allocate): its JSON.
    Event(u64, String),
    /// The run's last word (how it ended), after every other message: a last line of the events
    /// channel, and what the live view says to its clients before it closes.
    End(u64, live::Level, String),
}

/// How many processes have a data channel (the process table's rows with a `topic`, which come
/// first: the plant's states, the controller's commands, the estimator's profiles).
const DATA: usize = data_channels();
/// How many channels the recording has: each process's data (those that publish any) and
/// heartbeats, the status, the events, the robot's scene and frames.
pub const N: usize = DATA + Process::COUNT + 4;

/// The recorded streams, in channel order, from the process table: each process's data (in
/// `Process::ALL` order), each process's heartbeats, the status, the events, the scene, the frames.
pub const CHANNELS: [&str; N] = channels();
const HEARTBEATS: usize = DATA;
const STATUS: usize = DATA + Process::COUNT;
const EVENTS: usize = STATUS + 1;
const SCENE: usize = EVENTS + 1;
const TF: usize = EVENTS + 2;

const fn data_channels() -> usize {
    let mut n = 0;
    while n < Process::COUNT && processes::PROCESSES.0[n].topic.is_some() {
        n += 1;
    }
    let mut i = n;
    while i < Process::COUNT {
        assert!(
            processes::PROCESSES.0[i].topic.is_none(),
            "the process table's rows with a topic come first"
        );
        i += 1;
    }
    n
}

const fn channels() -> [&'static str; N] {
    let mut c = [""; N];
    let mut i = 0;
    while i < Process::COUNT {
        if let Some(t) = processes::PROCESSES.0[i].topic {
            c[i] = t;
        }
        c[HEARTBEATS + i] = processes::PROCESSES.0[i].heartbeat_topic;
        i += 1;
    }
    c[STATUS] = processes::STATUS_TOPIC;
    c[EVENTS] = processes::EVENTS_TOPIC;
    c[SCENE] = processes::SCENE_TOPIC;
    c[TF] = processes::TF_TOPIC;
    c
}

impl Rec {
    fn channel(&self) -> usize {
        match self {
            Rec::State(..) => Process::Plant as usize,
            Rec::Command(..) => Process::Controller as usize,
            Rec::Profile(..) => Process::Estimator as usize,
            Rec::Heartbeat(_, p, _) => HEARTBEATS + *p as usize,
            Rec::Status(..) => STATUS,
            Rec::Event(..) | Rec::End(..) => EVENTS,
        }
    }
}

/// How many messages of the channel the recorder can hold before the monitor drops: about 3 s of
/// the 1 kHz streams.
const CAPACITY: usize = 8192;
const POLL_MS: u64 = 5;

/// The monitor's end: hands messages over, counts what it had to drop.
pub(crate) struct RecordLink {
    tx: Option<SyncSender<Rec>>,
    pub(crate) dropped: [u64; N],
}

impl RecordLink {
    /// A link that records nothing (`--no-record`).
    pub(crate) fn off() -> RecordLink {
        RecordLink {
            tx: None,
            dropped: [0; N],
        }
    }

    /// Hands `r` to the recorder; allocation-free, never blocks.
    pub(crate) fn record(&mut self, r: Rec) {
        let Some(tx) = &self.tx else { return };
        let ch = r.channel();
        if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) = tx.try_send(r) {
            self.dropped[ch] += 1;
        }
    }

    /// A sender for the report thread's events (None when not recording).
    pub(crate) fn events(&self) -> Option<SyncSender<Rec>> {
        self.tx.clone()
    }

    /// Ends recording with the run's last word, `text` (the thread writes it, then the file's
    /// summary, and ends; the live view says it to its clients before it closes).
    pub(crate) fn close(&mut self, level: live::Level, text: String) {
        if let Some(tx) = self.tx.take() {
            let _ = tx.send(Rec::End(rt::clock::monotonic_ns(), level, text));
        }
    }
}

/// What the recording holds, in the report.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RecordingReport {
    pub file: String,
    /// Messages written per channel that has any (a reader of the file sees no other: the
    /// bridge's heartbeats are absent from a run without the fleet).
    pub messages: BTreeMap<String, u64>,
    /// Messages the monitor had to drop per channel (the recorder fell behind).
    pub dropped: BTreeMap<String, u64>,
    pub bytes: u64,
    /// Whether the recording ended with its summary, as planned.
    #[serde(default = "yes")]
    pub complete: bool,
    /// Why it ended early (a write error, as a full disk): the file then holds every complete chunk
    /// written before, up to about a second before the error, without a summary.
    #[serde(default)]
    pub error: Option<String>,
    /// The live view's, with `--live`.
    #[serde(default)]
    pub live: Option<LiveReport>,
    /// The recorder thread's CPU time, s (its own CLOCK_THREAD_CPUTIME_ID: encoding, compressing
    /// and writing every message; the live view's thread is not in it).
    #[serde(default)]
    pub cpu_s: f64,
    /// How long the recorder thread ran, s: `cpu_s / wall_s` is what recording costs of one core.
    #[serde(default)]
    pub wall_s: f64,
}

fn yes() -> bool {
    true
}

/// A channel's schema, as MCAP and the Foxglove WebSocket protocol take it.
#[derive(Clone, Debug)]
pub struct ChannelSchema {
    /// The schema's name (for protobuf the full message name, `ipc_types.PlantState`).
    pub name: String,
    /// `protobuf` (the data: a `FileDescriptorSet`) or `jsonschema`.
    pub encoding: &'static str,
    pub data: Vec<u8>,
    /// The channel's message encoding: `protobuf` or `json`.
    pub message_encoding: &'static str,
}

/// The protobufs of the recorded `ipc-types` messages.
pub struct Protos {
    pub state: ProtoSchema,
    pub command: ProtoSchema,
    pub profile: ProtoSchema,
    pub heartbeat: ProtoSchema,
}

impl Protos {
    pub fn new() -> std::result::Result<Protos, proto::SchemaError> {
        Ok(Protos {
            state: ProtoSchema::of::<PlantState>()?,
            command: ProtoSchema::of::<ControlCommand>()?,
            profile: ProtoSchema::of::<ImpedanceProfile>()?,
            heartbeat: ProtoSchema::of::<Heartbeat>()?,
        })
    }

    /// Each channel's schema. The `ipc-types` messages, some 20 000 a second at 10 kHz, are
    /// protobuf (their descriptors from their types' JSON Schemas: units as comments, enums named;
    /// see [`proto`]); the status (once a second) is JSON with its type's JSON Schema; the events
    /// are Foxglove's well-known `foxglove.Log`, in JSON.
    pub fn schemas(&self) -> [ChannelSchema; N] {
        let proto = |s: &ProtoSchema| ChannelSchema {
            name: s.name.clone(),
            encoding: "protobuf",
            data: s.descriptor.clone(),
            message_encoding: "protobuf",
        };
        let json = |name: &str, schema: Value| ChannelSchema {
            name: name.into(),
            encoding: "jsonschema",
            data: schema.to_string().into_bytes(),
            message_encoding: "json",
        };
        let status = inline_json_schema::<report_format::StatusMessage>();
        std::array::from_fn(|i| match Process::ALL.get(i).filter(|_| i < DATA) {
            Some(Process::Plant) => proto(&self.state),
            Some(Process::Controller) => proto(&self.command),
            Some(Process::Estimator) => proto(&self.profile),
            Some(Process::Bridge) => unreachable!("the bridge has no data channel"),
            None if i < STATUS => proto(&self.heartbeat),
            None if i == STATUS => json("SupervisorStatus", status.clone()),
            None if i == EVENTS => json("foxglove.Log", foxglove_log_schema()),
            None if i == SCENE => foxglove_schema::<foxglove::messages::SceneUpdate>(),
            None => foxglove_schema::<foxglove::messages::FrameTransform>(),
        })
    }
}

/// A well-known Foxglove message's protobuf schema, from the `foxglove` crate.
fn foxglove_schema<T: foxglove::Encode>() -> ChannelSchema {
    let s = T::get_schema().expect("the foxglove crate's messages have their schemas");
    ChannelSchema {
        name: s.name,
        encoding: "protobuf",
        data: s.data.into_owned(),
        message_encoding: "protobuf",
    }
}

/// `T`'s JSON Schema with every subschema written out in place. Foxglove's JSON-schema reader
/// (Lichtblick's `parseJsonSchema`) follows no `$ref`: a field given by one, such as the status's
/// `limits`, fails the whole channel there ("Unsupported type undefined for limits").
fn inline_json_schema<T: schemars::JsonSchema>() -> Value {
    schemars::generate::SchemaSettings::draft2020_12()
        .with(|s| s.inline_subschemas = true)
        .into_generator()
        .into_root_schema_for::<T>()
        .to_value()
}

/// Each channel's schema (see [`Protos::schemas`]).
pub fn schemas() -> std::result::Result<[ChannelSchema; N], proto::SchemaError> {
    Ok(Protos::new()?.schemas())
}

/// The JSON Schema of `foxglove.Log` (Foxglove's well-known log message: its Log panel shows it).
fn foxglove_log_schema() -> Value {
    let levels: Vec<Value> = ["UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"]
        .iter()
        .enumerate()
        .map(|(i, n)| json!({"title": n, "const": i}))
        .collect();
    json!({
        "title": "foxglove.Log",
        "description": "A log message",
        "type": "object",
        "properties": {
            "timestamp": {
                "type": "object",
                "title": "time",
                "description": "Timestamp of the log message",
                "properties": {
                    "sec": {"type": "integer", "minimum": 0},
                    "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}
                }
            },
            "level": {"title": "foxglove.LogLevel", "description": "Log level", "oneOf": levels},
            "message": {"type": "string", "description": "Log message"},
            "name": {"type": "string", "description": "Process or node name"},
            "file": {"type": "string", "description": "Filename"},
            "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"}
        }
    })
}

/// The `foxglove.Log` level of an event (its line of events.jsonl): a safe stop or a hang is an
/// error; a stall, fault, restart, warning or a death a warning; the phases and the children's
/// ordered ends at shutdown information.
fn log_level(e: &Value) -> u8 {
    const INFO: u8 = 2;
    const WARNING: u8 = 3;
    const ERROR: u8 = 4;
    match (e["kind"].as_str().unwrap_or(""), e["cause"].as_str()) {
        ("safe-stop" | "hung", _) => ERROR,
        ("phase", _) | ("child-exited", Some("ended-on-shutdown")) => INFO,
        _ => WARNING,
    }
}

/// An event's line of events.jsonl as `foxglove.Log` at wall-clock time `wall_ns`: its text is
/// the message and its kind the name (the figures stay in events.jsonl).
fn as_log(line: &str, wall_ns: u64) -> Value {
    let e: Value = serde_json::from_str(line).unwrap_or_default();
    let kind = e["kind"].as_str().unwrap_or("");
    json!({
        "timestamp": {"sec": wall_ns / 1_000_000_000, "nsec": wall_ns % 1_000_000_000},
        "level": log_level(&e),
        "message": e["text"].as_str().unwrap_or(line),
        "name": format!("supervisor/{kind}"),
        "file": "",
        "line": 0
    })
}

/// The recorder thread and the monitor's link to it; `cpus`: where it may run (away from the plant
/// and the controller when there is a CPU to spare); `scene`: the robot in 3D, drawn from the states
/// (None: `--scene-hz 0`). The file is written under its final name as the run goes (see
/// [`record`]), so a supervisor that dies leaves a readable recording.
pub(crate) fn spawn(
    dir: &ReportDir,
    (cpus, fifo): (Vec<usize>, bool),
    (live, scene): (Option<Live>, Option<scene::Scene>),
    header: &Header,
) -> Result<(RecordLink, Recorder)> {
    let file = dir.create_new("run.mcap")?;
    let sink = file
        .try_clone()
        .map_err(ReportError::io("duplicating the fd of", "run.mcap".into()))?;
    let protos = Protos::new().map_err(ReportError::encode("run.mcap"))?;
    let (w, ids) = start_file(file, protos.schemas(), header)?;
    let (tx, rx) = sync_channel::<Rec>(CAPACITY);
    let (recorded_tx, recorded) = sync_channel::<RecordingReport>(1);
    let (seal, seal_rx) = sync_channel::<Vec<u8>>(1);
    let thread = std::thread::Builder::new()
        .name("record".into())
        .spawn(move || {
            rt::priority::make_housekeeping_thread(&cpus, fifo);
            let end = (recorded_tx, seal_rx);
            Ok(record(rx, (w, ids, protos), sink, (live, scene), end))
        })
        .map_err(ReportError::io(
            "starting the recorder thread for",
            "run.mcap".into(),
        ))?;
    let link = RecordLink {
        tx: Some(tx),
        dropped: [0; N],
    };
    Ok((
        link,
        Recorder {
            thread,
            recorded,
            seal,
        },
    ))
}

/// The recorder thread, ended in two steps: [`Recorder::recorded`] (every message is written once
/// the monitor closed its link and the report thread ended), then [`Recorder::seal`] (the report
/// attached, the summary written).
pub(crate) struct Recorder {
    thread: std::thread::JoinHandle<Result<RecordingReport>>,
    recorded: Receiver<RecordingReport>,
    seal: SyncSender<Vec<u8>>,
}

impl Recorder {
    /// What the recording holds, once its last message is written; None when the thread ended
    /// before (its error comes with [`Recorder::seal`]).
    pub(crate) fn recorded(&self) -> Option<RecordingReport> {
        self.recorded.recv().ok()
    }

    /// Attaches `report` (report.json's text; None: no report), ends the file with its summary,
    /// and says what it holds: the same as [`Recorder::recorded`] but for the file's final `bytes`,
    /// `complete` and `error`.
    pub(crate) fn seal(
        self,
        report: Option<Vec<u8>>,
    ) -> std::result::Result<RecordingReport, SealError> {
        if let Some(r) = report {
            let _ = self.seal.send(r);
        }
        drop(self.seal);
        match self.thread.join() {
            Ok(Ok(r)) => Ok(r),
            Ok(Err(e)) => Err(SealError::Failed(e)),
            Err(_) => Err(SealError::Panicked),
        }
    }
}

/// Why the recording could not be sealed.
#[derive(Debug, thiserror::Error)]
pub(crate) enum SealError {
    #[error("the recording failed: {0}")]
    Failed(#[source] ReportError),
    #[error("the recorder thread panicked")]
    Panicked,
}

/// What the recording holds before its first message: the run's config, the TOML text every child
/// read (an attachment: what `stack-tools replay` runs the cores with), and who recorded what (a
/// metadata record: the program's version and commit, the preset, the run).
pub(crate) struct Header {
    pub(crate) config_toml: String,
    pub(crate) metadata: BTreeMap<String, String>,
}

/// CLOCK_REALTIME minus CLOCK_MONOTONIC, ns: MCAP times are wall-clock times.
fn realtime_offset_ns() -> u64 {
    let wall = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    wall.saturating_sub(rt::clock::monotonic_ns())
}

type McapWriter = mcap::Writer<std::io::BufWriter<std::fs::File>>;

/// How often the recorder ends its chunk and writes it out: what a crash can lose at most.
const CHUNK_EVERY: std::time::Duration = std::time::Duration::from_secs(1);

/// The writer with every channel and its schema. Chunks are built in memory and written whole
/// (no placeholder header patched in place), so the file on disk always ends with complete
/// chunks, except for the one a crash cuts in the middle of its write.
fn start_file(
    file: std::fs::File,
    schemas: [ChannelSchema; N],
    header: &Header,
) -> Result<(McapWriter, [u16; N])> {
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        // zstd level 1: measured on a 10 kHz run's 411 636 messages, 1.7 us a message against
        // 2.8 us at the default level 3, and a smaller file (61 MB against 70 MB).
        .compression_level(1)
        // In this thread: zstd's own workers (mcap's default, one per core) would run beside the
        // loops at normal priority, on any CPU, and cost more in all.
        .compression_threads(0)
        .profile("")
        .disable_seeking(true)
        .create(std::io::BufWriter::new(file))
        .map_err(mcap_err)?;
    // Before the first schema: an attachment ends the chunk it comes in, which would leave one
    // without messages (and without a time).
    let config = header.config_toml.as_bytes();
    attach(
        &mut w,
        processes::CONFIG_ATTACHMENT,
        "application/toml",
        config.into(),
    )?;
    w.write_metadata(&mcap::records::Metadata {
        name: processes::RECORDING_METADATA.into(),
        metadata: header.metadata.clone(),
    })
    .map_err(mcap_err)?;
    let mut ids = [0u16; N];
    let mut schema_ids = BTreeMap::new();
    for (i, (topic, schema)) in CHANNELS.iter().zip(schemas).enumerate() {
        let sid = match schema_ids.get(&schema.name) {
            Some(sid) => *sid,
            None => {
                (w.add_schema(&schema.name, schema.encoding, &schema.data)).map_err(mcap_err)?
            }
        };
        schema_ids.insert(schema.name, sid);
        ids[i] = w
            .add_channel(sid, topic, schema.message_encoding, &BTreeMap::new())
            .map_err(mcap_err)?;
    }
    Ok((w, ids))
}

/// Records until the monitor closes its link, writing a chunk out every [`CHUNK_EVERY`]; the file
/// ends with MCAP's summary. A write error (a full disk) ends the recording early: the file is cut
/// back to its last complete chunk and closed without a summary (readable to its end by the
/// standard readers), and the report says why.
fn record(
    rx: Receiver<Rec>,
    (mut w, ids, protos): (McapWriter, [u16; N], Protos),
    sink: std::fs::File,
    (mut live, scene): (Option<Live>, Option<scene::Scene>),
    (recorded, seal): (SyncSender<RecordingReport>, Receiver<Vec<u8>>),
) -> RecordingReport {
    let (wall0, cpu0) = (rt::clock::monotonic_ns(), rt::clock::thread_cpu_ns());
    let mut counts = [0u64; N];
    let mut complete_len = 0;
    let mut out = Channels {
        w: &mut w,
        ids,
        protos: &protos,
        counts: &mut counts,
        offset: realtime_offset_ns(),
        live: live.as_mut(),
        last_word: None,
        scene,
        scene_bytes: Vec::with_capacity(8192),
    };
    let written = write_all(&rx, &mut out, || {
        complete_len = sink.metadata().map_or(complete_len, |m| m.len());
    });
    let last_word = out.last_word.take();
    // Every message is in: the chunk out, and what the file holds said, before the report is
    // written (it says it) and handed back to be attached.
    let written = written.and_then(|_| w.flush().map_err(mcap_err));
    let mut report = RecordingReport {
        file: "run.mcap".into(),
        messages: CHANNELS
            .iter()
            .zip(counts)
            .filter(|(_, n)| *n > 0)
            .map(|(c, n)| (c.to_string(), n))
            .collect(),
        dropped: BTreeMap::new(),
        bytes: sink.metadata().map_or(0, |m| m.len()),
        complete: written.is_ok(),
        error: None,
        live: live.map(|l| l.finish(last_word)),
        cpu_s: (rt::clock::thread_cpu_ns() - cpu0) as f64 * 1e-9,
        wall_s: (rt::clock::monotonic_ns() - wall0) as f64 * 1e-9,
    };
    if report.complete {
        complete_len = report.bytes;
    }
    let _ = recorded.send(report.clone());
    let written = written.and_then(|_| seal_file(&mut w, seal.recv().ok()));
    drop(w);
    report.error = written.err().map(|e| {
        let closed = close_cut(&sink, complete_len);
        match closed {
            Ok(()) => e.to_string(),
            Err(c) => format!("{e} (and closing the file: {c})"),
        }
    });
    report.complete = report.error.is_none();
    report.bytes = sink.metadata().map_or(0, |m| m.len());
    report
}

/// An attachment `name` of `media_type`, stamped now (wall-clock time, as MCAP's times are).
fn attach(
    w: &mut McapWriter,
    name: &str,
    media_type: &str,
    data: std::borrow::Cow<'_, [u8]>,
) -> Result<()> {
    let now = realtime_offset_ns() + rt::clock::monotonic_ns();
    w.attach(&mcap::Attachment {
        log_time: now,
        create_time: now,
        name: name.into(),
        media_type: media_type.into(),
        data,
    })
    .map_err(mcap_err)
}

/// Ends the file: the run's report attached (when there is one), then MCAP's summary.
fn seal_file(w: &mut McapWriter, report: Option<Vec<u8>>) -> Result<()> {
    if let Some(data) = report {
        attach(
            w,
            processes::REPORT_ATTACHMENT,
            "application/json",
            data.into(),
        )?;
    }
    w.finish().map(|_| ()).map_err(mcap_err)
}

/// Cuts the file back to `len`, the end of its last complete chunk, and closes it as MCAP without a
/// summary: a Data End record (no CRC), a Footer pointing at no summary, the magic. Where the cut-off
/// part holds those 42 bytes, they are written over it before the cut, so they need no room the full
/// disk may not have. Cutting first freed room that another writer of the same disk (the report
/// thread's `.hlog` files) could take before the tail was written, leaving the file without its end:
/// the likely cause of one failure of the disk-full test in six suite runs.
fn close_cut(file: &std::fs::File, len: u64) -> std::io::Result<()> {
    use std::io::{Seek as _, Write as _};
    const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
    const DATA_END: u8 = 0x0f;
    const FOOTER: u8 = 0x02;
    let mut tail = Vec::with_capacity(42);
    tail.push(DATA_END);
    tail.extend_from_slice(&4u64.to_le_bytes());
    tail.extend_from_slice(&0u32.to_le_bytes());
    tail.push(FOOTER);
    tail.extend_from_slice(&20u64.to_le_bytes());
    tail.extend_from_slice(&[0; 20]);
    tail.extend_from_slice(MAGIC);
    let end = len + tail.len() as u64;
    let in_place = file.metadata()?.len() >= end;
    if !in_place {
        file.set_len(len)?;
    }
    let mut f = file;
    f.seek(std::io::SeekFrom::Start(len))?;
    f.write_all(&tail)?;
    file.set_len(end)?;
    f.sync_all()
}

/// The MCAP writer and its channels, with each channel's message count, and the live view.
struct Channels<'a> {
    w: &'a mut McapWriter,
    ids: [u16; N],
    /// How the `ipc-types` messages are encoded.
    protos: &'a Protos,
    counts: &'a mut [u64; N],
    /// CLOCK_REALTIME minus CLOCK_MONOTONIC: MCAP times are wall-clock times.
    offset: u64,
    live: Option<&'a mut Live>,
    /// The run's last word, once it came.
    last_word: Option<(live::Level, String)>,
    /// The robot in 3D, drawn from the states and commands (None: no scene).
    scene: Option<scene::Scene>,
    scene_bytes: Vec<u8>,
}

impl Channels<'_> {
    fn write(&mut self, ch: usize, at: u64, data: &[u8]) -> Result<()> {
        self.counts[ch] += 1;
        let header = mcap::records::MessageHeader {
            channel_id: self.ids[ch],
            sequence: self.counts[ch] as u32,
            log_time: at + self.offset,
            publish_time: at + self.offset,
        };
        self.w
            .write_to_known_channel(&header, data)
            .map_err(mcap_err)?;
        if let Some(l) = &mut self.live {
            l.log(ch, header.log_time, data);
        }
        Ok(())
    }

    /// Writes the scene's frame of state `s` (received at `at`) when one is due: the entities, then
    /// the frames world -> base -> end effector.
    fn write_scene(&mut self, at: u64, s: &PlantState) -> Result<()> {
        use foxglove::Encode as _;
        let Some(frame) = self
            .scene
            .as_mut()
            .and_then(|sc| sc.state(s, at + self.offset))
        else {
            return Ok(());
        };
        let mut bytes = std::mem::take(&mut self.scene_bytes);
        bytes.clear();
        frame.update.encode(&mut bytes).map_err(mcap_err)?;
        self.write(SCENE, at, &bytes)?;
        for t in &frame.transforms {
            bytes.clear();
            t.encode(&mut bytes).map_err(mcap_err)?;
            self.write(TF, at, &bytes)?;
        }
        self.scene_bytes = bytes;
        Ok(())
    }

    /// Writes an event of `events.jsonl` at its time `at` (monotonic ns). The report thread sends
    /// them in time order, once nothing can still come from before (`report::in_order`), so they
    /// are written, and reach the live view, as they come.
    fn write_event(&mut self, at: u64, line: &str) -> Result<()> {
        let log = as_log(line, at + self.offset).to_string();
        self.write(EVENTS, at, log.as_bytes())?;
        self.write_replayed_event(line, at + self.offset)
    }

    /// The figures of the events a replay compares (the safe stop, the data triggers' warnings, the
    /// phases), which `foxglove.Log` does not carry: an MCAP metadata record
    /// ([`processes::EVENT_METADATA`]) of the event's fields as text, with its `log_time`.
    fn write_replayed_event(&mut self, line: &str, log_time: u64) -> Result<()> {
        let Ok(Value::Object(e)) = serde_json::from_str::<Value>(line) else {
            return Ok(());
        };
        if !matches!(e["kind"].as_str(), Some("safe-stop" | "warning" | "phase")) {
            return Ok(());
        }
        let mut metadata: BTreeMap<String, String> = (e.iter())
            .map(|(k, v)| match v {
                Value::String(s) => (k.clone(), s.clone()),
                other => (k.clone(), other.to_string()),
            })
            .collect();
        metadata.insert("log_time".into(), log_time.to_string());
        self.w
            .write_metadata(&mcap::records::Metadata {
                name: processes::EVENT_METADATA.into(),
                metadata,
            })
            .map_err(mcap_err)
    }
}

/// Writes every message the link brings; `chunk_written` runs after each chunk is on disk.
fn write_all(
    rx: &Receiver<Rec>,
    out: &mut Channels,
    mut chunk_written: impl FnMut(),
) -> Result<()> {
    let protos = out.protos;
    let mut bytes = Vec::with_capacity(2048);
    let mut chunk_start = std::time::Instant::now();
    loop {
        if chunk_start.elapsed() >= CHUNK_EVERY {
            out.w.flush().map_err(mcap_err)?;
            chunk_written();
            chunk_start = std::time::Instant::now();
        }
        let r = match rx.try_recv() {
            Ok(r) => r,
            Err(TryRecvError::Empty) => {
                std::thread::sleep(std::time::Duration::from_millis(POLL_MS));
                continue;
            }
            Err(TryRecvError::Disconnected) => return Ok(()),
        };
        // Encoding fails only for a message that does not fit its own type's schema.
        let at = match &r {
            Rec::State(at, m) => protos.state.encode(m, &mut bytes).map(|_| *at),
            Rec::Command(at, m) => protos.command.encode(m, &mut bytes).map(|_| *at),
            Rec::Profile(at, m) => protos.profile.encode(m, &mut bytes).map(|_| *at),
            Rec::Heartbeat(at, _, m) => protos.heartbeat.encode(m, &mut bytes).map(|_| *at),
            Rec::Status(at, json) => {
                bytes.clear();
                bytes.extend_from_slice(json.as_bytes());
                Ok(*at)
            }
            Rec::Event(at, line) => {
                out.write_event(*at, line)?;
                continue;
            }
            Rec::End(at, level, text) => {
                // After every event (the report thread said them all before): the last line.
                let kind = match level {
                    live::Level::Error => "safe-stop",
                    _ => "phase",
                };
                // To the live clients only: the file holds every event already, each one a line
                // of events.jsonl too, and the last word repeats the last of them.
                let line = json!({"kind": kind, "text": text}).to_string();
                let log = as_log(&line, at + out.offset).to_string();
                if let Some(l) = &mut out.live {
                    l.log(EVENTS, at + out.offset, log.as_bytes());
                }
                out.last_word = Some((*level, text.clone()));
                continue;
            }
        }
        .map_err(mcap_err)?;
        out.write(r.channel(), at, &bytes)?;
        match &r {
            Rec::State(_, s) => out.write_scene(at, s)?,
            Rec::Command(_, c) => {
                if let Some(sc) = &mut out.scene {
                    sc.command(c);
                }
            }
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_messages_are_protobuf_the_status_and_events_json_with_units() {
        let all = schemas().unwrap();
        let [
            state,
            command,
            profile,
            heartbeat,
            hb2,
            hb3,
            hb4,
            status,
            log,
            scene,
            tf,
        ] = &all;
        for (s, name) in [
            (state, "PlantState"),
            (command, "ControlCommand"),
            (profile, "ImpedanceProfile"),
            (heartbeat, "Heartbeat"),
            (hb2, "Heartbeat"),
            (hb3, "Heartbeat"),
            (hb4, "Heartbeat"),
        ] {
            assert_eq!(s.name, format!("ipc_types.{name}"));
            assert_eq!((s.encoding, s.message_encoding), ("protobuf", "protobuf"));
            assert!(Decoder::new(&s.name, s.encoding, &s.data).is_ok());
        }
        assert_eq!(
            (status.encoding, status.message_encoding),
            ("jsonschema", "json")
        );
        let st: Value = serde_json::from_slice(&status.data).unwrap();
        let sp = &st["properties"];
        assert!(sp["latency_interval"].is_object(), "{sp}");
        assert!(
            sp["worst_wake_us"]["description"]
                .as_str()
                .unwrap()
                .contains("us")
        );
        assert_eq!(log.name, "foxglove.Log");
        assert_eq!(log.message_encoding, "json");
        for s in [status, log] {
            let v: Value = serde_json::from_slice(&s.data).unwrap();
            foxglove_reads_json_schema(&v, &s.name);
        }
        for (s, name) in [
            (scene, "foxglove.SceneUpdate"),
            (tf, "foxglove.FrameTransform"),
        ] {
            assert_eq!(s.name, name);
            assert_eq!((s.encoding, s.message_encoding), ("protobuf", "protobuf"));
            assert!(Decoder::new(&s.name, s.encoding, &s.data).is_ok());
        }
    }

    /// What Foxglove's JSON-schema reader (Lichtblick's `parseJsonSchema`) takes: an object whose
    /// every field has one `type` (an object's own fields so too, an array's items one `type`), or
    /// a `oneOf` of numeric consts (an enum); no `$ref`, which it does not follow.
    fn foxglove_reads_json_schema(schema: &Value, at: &str) {
        assert_eq!(schema["type"], "object", "{at}: {schema}");
        let Some(fields) = schema["properties"].as_object() else {
            return;
        };
        for (name, field) in fields {
            let at = format!("{at}.{name}");
            assert!(field.get("$ref").is_none(), "{at} is a $ref: {field}");
            if let Some(alternatives) = field["oneOf"].as_array() {
                assert!(alternatives.iter().all(|a| a["const"].is_number()), "{at}");
                continue;
            }
            match field["type"].as_str() {
                Some("object") => foxglove_reads_json_schema(field, &at),
                Some("array") => {
                    let item = &field["items"];
                    assert!(item["type"].is_string(), "{at}[]: {item}");
                    if item["type"] == "object" {
                        foxglove_reads_json_schema(item, &format!("{at}[]"));
                    }
                }
                Some(_) => {}
                None => panic!("{at} has no single type: {field}"),
            }
        }
    }

    #[test]
    fn a_message_reads_with_names_booleans_and_null_for_none() {
        let mut st = ipc_types::PlantState::new();
        st.brake_seq = u64::MAX;
        st.mode = ipc_types::DriveMode::Held.wire();
        let v = serde_json::to_value(st).unwrap();
        assert_eq!(v["mode"], "Held");
        assert!(v["brake_seq"].is_null());
        assert!(v.get("_pad").is_none());
        st.mode = 200;
        assert_eq!(serde_json::to_value(st).unwrap()["mode"], "unknown");
        let hb = ipc_types::Heartbeat::new(ipc_types::Process::Estimator);
        let v = serde_json::to_value(hb).unwrap();
        assert_eq!(v["process"], "estimator");
        assert!(v["fifo"].is_boolean());
    }

    #[test]
    fn an_event_is_a_foxglove_log_at_its_wall_time() {
        let line = r#"{"at_s":1.5,"kind":"safe-stop","text":"SAFE STOP: tde error"}"#;
        let v = as_log(line, 1_700_000_000_123_456_789);
        assert_eq!(v["timestamp"]["sec"], 1_700_000_000u64);
        assert_eq!(v["timestamp"]["nsec"], 123_456_789);
        assert_eq!(v["level"], 4);
        assert_eq!(v["message"], "SAFE STOP: tde error");
        assert_eq!(v["name"], "supervisor/safe-stop");
        let ended = r#"{"kind":"child-exited","cause":"ended-on-shutdown","text":"ended"}"#;
        assert_eq!(as_log(ended, 0)["level"], 2);
        let died = r#"{"kind":"child-exited","cause":"signal-from-outside","text":"died"}"#;
        assert_eq!(as_log(died, 0)["level"], 3);
    }
}
