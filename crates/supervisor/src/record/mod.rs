//! `run.mcap`: every message of the run, recorded for Foxglove (and any MCAP reader) by a thread of
//! its own, off the 1 kHz paths. The monitor hands each message it receives over a bounded,
//! preallocated channel (`try_send`: it never blocks, never allocates, and takes no lock: this thread
//! polls); what did not fit is counted per channel, not hidden. One channel per stream, JSON messages
//! with a JSON Schema each, in zstd-compressed chunks.

use std::collections::BTreeMap;
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, TrySendError, sync_channel};

use crate::report::ReportError;

type Result<T> = std::result::Result<T, ReportError>;

/// An MCAP or JSON error of the recording.
fn mcap_err(e: impl std::error::Error) -> ReportError {
    match e.source() {
        Some(cause) => ReportError::encode("run.mcap")(&format!("{e}: {cause}")),
        None => ReportError::encode("run.mcap")(&e),
    }
}
use ipc_types::{ControlCommand, Heartbeat, ImpedanceProfile, PlantState};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use crate::report::dir::ReportDir;

/// One recorded message, with the supervisor's receive time (CLOCK_MONOTONIC, ns).
#[derive(Debug)]
pub(crate) enum Rec {
    State(u64, PlantState),
    Command(u64, ControlCommand),
    Profile(u64, ImpedanceProfile),
    Heartbeat(u64, Heartbeat),
    /// A supervisor event (from the report thread, which may allocate): its JSON.
    Event(u64, String),
}

/// The recorded streams, in channel order.
pub const CHANNELS: [&str; 5] = [
    "/plant/state",
    "/controller/command",
    "/estimator/impedance",
    "/heartbeats",
    "/supervisor/events",
];

impl Rec {
    fn channel(&self) -> usize {
        match self {
            Rec::State(..) => 0,
            Rec::Command(..) => 1,
            Rec::Profile(..) => 2,
            Rec::Heartbeat(..) => 3,
            Rec::Event(..) => 4,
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
    pub(crate) dropped: [u64; 5],
}

impl RecordLink {
    /// A link that records nothing (`--no-record`).
    pub(crate) fn off() -> RecordLink {
        RecordLink {
            tx: None,
            dropped: [0; 5],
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

    /// Ends recording (the thread writes the file's summary and ends).
    pub(crate) fn close(&mut self) {
        self.tx = None;
    }
}

/// What the recording holds, in the report.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RecordingReport {
    pub file: String,
    /// Messages written per channel.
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
}

fn yes() -> bool {
    true
}

/// The JSON Schema of a message, from the shape of its JSON.
fn schema_of(v: &Value) -> Value {
    match v {
        Value::Object(m) => json!({
            "type": "object",
            "properties": m.iter().map(|(k, v)| (k.clone(), schema_of(v))).collect::<serde_json::Map<_, _>>(),
        }),
        Value::Array(a) => {
            json!({"type": "array", "items": a.first().map(schema_of).unwrap_or(json!({}))})
        }
        Value::Number(n) if n.is_f64() => json!({"type": ["number", "null"]}),
        Value::Number(_) => json!({"type": "integer"}),
        Value::Bool(_) => json!({"type": "boolean"}),
        Value::String(_) => json!({"type": "string"}),
        Value::Null => json!({"type": ["number", "null"]}),
    }
}

/// A float-typed sample of each channel's message, so the schema calls floats numbers.
fn samples() -> [Value; 5] {
    let mut st = PlantState::new();
    st.t = 0.5;
    st.x = [0.5; 2];
    st.v = [0.5; 2];
    st.f_sensor = [0.5; 2];
    st.tau = [0.5; 2];
    st.u_applied = [0.5; 2];
    let mut c = ControlCommand::new();
    for a in [
        &mut c.u,
        &mut c.tde_error,
        &mut c.adaptive_gain,
        &mut c.admittance_error,
        &mut c.admittance_trajectory,
        &mut c.desired_trajectory,
        &mut c.desired_force,
        &mut c.filtered_error,
    ] {
        *a = [0.5; 2];
    }
    let mut p = ImpedanceProfile::new();
    p.t = 0.5;
    for a in [
        &mut p.stiffness_estimate,
        &mut p.damping_estimate,
        &mut p.desired_stiffness,
        &mut p.desired_damping,
        &mut p.desired_mass,
    ] {
        *a = [0.5; 2];
    }
    [
        serde_json::to_value(st).unwrap_or_default(),
        serde_json::to_value(c).unwrap_or_default(),
        serde_json::to_value(p).unwrap_or_default(),
        serde_json::to_value(Heartbeat::new(ipc_types::Process::Plant)).unwrap_or_default(),
        json!({"at_s": 0.5, "kind": "", "text": ""}),
    ]
}

/// The recorder thread and the monitor's link to it; `cpus`: where it may run (away from the plant
/// and the controller when there is a CPU to spare). The file is written under its final name as
/// the run goes (see [`record`]), so a supervisor that dies leaves a readable recording.
pub(crate) fn spawn(
    dir: &ReportDir,
    cpus: Vec<usize>,
    fifo: bool,
) -> Result<(RecordLink, std::thread::JoinHandle<Result<RecordingReport>>)> {
    let file = dir.create_new("run.mcap")?;
    let sink = file
        .try_clone()
        .map_err(ReportError::io("duplicating the fd of", "run.mcap".into()))?;
    let (w, ids) = start_file(file)?;
    let (tx, rx) = sync_channel::<Rec>(CAPACITY);
    let thread = std::thread::Builder::new()
        .name("record".into())
        .spawn(move || {
            rt::priority::make_housekeeping_thread(&cpus, fifo);
            Ok(record(rx, w, ids, sink))
        })
        .map_err(ReportError::io(
            "starting the recorder thread for",
            "run.mcap".into(),
        ))?;
    Ok((
        RecordLink {
            tx: Some(tx),
            dropped: [0; 5],
        },
        thread,
    ))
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
fn start_file(file: std::fs::File) -> Result<(McapWriter, [u16; 5])> {
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("")
        .disable_seeking(true)
        .create(std::io::BufWriter::new(file))
        .map_err(mcap_err)?;
    let mut ids = [0u16; 5];
    for (i, (topic, sample)) in CHANNELS.iter().zip(samples()).enumerate() {
        let schema = serde_json::to_vec(&schema_of(&sample)).map_err(mcap_err)?;
        let sid = (w.add_schema(&topic[1..].replace('/', "."), "jsonschema", &schema))
            .map_err(mcap_err)?;
        ids[i] = w
            .add_channel(sid, topic, "json", &BTreeMap::new())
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
    mut w: McapWriter,
    ids: [u16; 5],
    sink: std::fs::File,
) -> RecordingReport {
    let mut counts = [0u64; 5];
    let mut complete_len = 0;
    let written = write_all(&rx, &mut w, ids, &mut counts, || {
        complete_len = sink.metadata().map_or(complete_len, |m| m.len());
    })
    .and_then(|_| w.finish().map(|_| ()).map_err(mcap_err));
    drop(w);
    let error = written.err().map(|e| {
        let closed = close_cut(&sink, complete_len);
        match closed {
            Ok(()) => e.to_string(),
            Err(c) => format!("{e} (and closing the file: {c})"),
        }
    });
    RecordingReport {
        file: "run.mcap".into(),
        messages: CHANNELS
            .iter()
            .zip(counts)
            .map(|(c, n)| (c.to_string(), n))
            .collect(),
        dropped: BTreeMap::new(),
        bytes: sink.metadata().map_or(0, |m| m.len()),
        complete: error.is_none(),
        error,
    }
}

/// Cuts the file back to `len`, the end of its last complete chunk, and closes it as MCAP without a
/// summary: a Data End record (no CRC), a Footer pointing at no summary, the magic. Those 42
/// bytes fit in what cutting freed.
fn close_cut(file: &std::fs::File, len: u64) -> std::io::Result<()> {
    use std::io::{Seek as _, Write as _};
    const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";
    const DATA_END: u8 = 0x0f;
    const FOOTER: u8 = 0x02;
    file.set_len(len)?;
    let mut tail = Vec::with_capacity(42);
    tail.push(DATA_END);
    tail.extend_from_slice(&4u64.to_le_bytes());
    tail.extend_from_slice(&0u32.to_le_bytes());
    tail.push(FOOTER);
    tail.extend_from_slice(&20u64.to_le_bytes());
    tail.extend_from_slice(&[0; 20]);
    tail.extend_from_slice(MAGIC);
    let mut f = file;
    f.seek(std::io::SeekFrom::Start(len))?;
    f.write_all(&tail)?;
    f.sync_all()
}

/// Writes every message the link brings; `chunk_written` runs after each chunk is on disk.
fn write_all(
    rx: &Receiver<Rec>,
    w: &mut McapWriter,
    ids: [u16; 5],
    counts: &mut [u64; 5],
    mut chunk_written: impl FnMut(),
) -> Result<()> {
    let offset = realtime_offset_ns();
    let mut bytes = Vec::with_capacity(2048);
    let mut chunk_start = std::time::Instant::now();
    loop {
        if chunk_start.elapsed() >= CHUNK_EVERY {
            w.flush().map_err(mcap_err)?;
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
        bytes.clear();
        // Serializing plain numbers into a Vec cannot fail.
        let at = match &r {
            Rec::State(at, m) => serde_json::to_writer(&mut bytes, m).map(|_| *at),
            Rec::Command(at, m) => serde_json::to_writer(&mut bytes, m).map(|_| *at),
            Rec::Profile(at, m) => serde_json::to_writer(&mut bytes, m).map(|_| *at),
            Rec::Heartbeat(at, m) => serde_json::to_writer(&mut bytes, m).map(|_| *at),
            Rec::Event(at, text) => {
                bytes.extend_from_slice(text.as_bytes());
                Ok(*at)
            }
        }
        .map_err(mcap_err)?;
        let ch = r.channel();
        counts[ch] += 1;
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ids[ch],
                sequence: counts[ch] as u32,
                log_time: at + offset,
                publish_time: at + offset,
            },
            &bytes,
        )
        .map_err(mcap_err)?;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_schema_describes_its_messages_fields() {
        let s = schema_of(&samples()[0]);
        assert_eq!(s["type"], "object");
        assert_eq!(s["properties"]["seq"]["type"], "integer");
        assert_eq!(s["properties"]["x"]["type"], "array");
        assert_eq!(s["properties"]["x"]["items"]["type"][0], "number");
    }
}
