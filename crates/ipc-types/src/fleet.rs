//! The fleet's contract over Zenoh (the bridge publishes, `stack-tools fleet` reads): the key of each
//! stream and query, and the bridge's own message. Every other payload is the JSON of the iceoryx2
//! message it passes on (the `ipc-types` messages, the supervisor's status and events as they are).
//! Robot names and run ids are key-safe by construction: `[A-Za-z0-9_-]` only (the config's
//! `fleet.robot` is checked, a host name is made so, and a run id is a prefix and hex digits).

use serde::{Deserialize, Serialize};

/// The first part of every key.
pub const ROOT: &str = "robot-stack";

/// What a key under a run names (`robot-stack/<robot>/<run id>/<stream>`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stream {
    /// The bridge's [`FleetInfo`], once a second and on every change.
    Info,
    /// `PlantState`, decimated to `fleet.rate_hz`.
    State,
    /// `ControlCommand`, decimated to `fleet.rate_hz`.
    Command,
    /// `ImpedanceProfile`, every one.
    Profile,
    /// The supervisor's status (`report_format::StatusMessage`), once a second. Its Zenoh
    /// attachment is the supervisor's send time, CLOCK_MONOTONIC ns, 8 bytes little-endian (the
    /// delay to a reader on the same machine).
    Status,
    /// The supervisor's events, as they happen (the lines of events.jsonl).
    Event,
    /// A process's `Heartbeat` (`heartbeat/<process>`), decimated to `fleet.rate_hz`; the last one
    /// of a process always goes out.
    Heartbeat(crate::Process),
}

/// The encoding of every JSON payload (`Encoding::APPLICATION_JSON` in Zenoh's words).
pub const JSON: &str = "application/json";
/// The encoding of the run's config (a custom encoding in Zenoh's words: no id of its own).
pub const TOML: &str = "text/toml";

impl Stream {
    /// Every stream a bridge publishes, the heartbeat of each process but its own.
    pub fn all() -> impl Iterator<Item = Stream> {
        [
            Stream::Info,
            Stream::State,
            Stream::Command,
            Stream::Profile,
            Stream::Status,
            Stream::Event,
        ]
        .into_iter()
        .chain(
            crate::Process::ALL
                .into_iter()
                .filter(|p| *p != crate::Process::Bridge)
                .map(Stream::Heartbeat),
        )
    }

    /// The encoding its samples declare: JSON, every one.
    pub fn encoding(self) -> &'static str {
        JSON
    }

    pub fn suffix(self) -> String {
        match self {
            Stream::Info => "info".into(),
            Stream::State => "state".into(),
            Stream::Command => "command".into(),
            Stream::Profile => "profile".into(),
            Stream::Status => "status".into(),
            Stream::Event => "event".into(),
            Stream::Heartbeat(p) => format!("heartbeat/{}", p.name()),
        }
    }

    /// The stream a key's tail names (`status`, `heartbeat/plant`).
    pub fn of_suffix(s: &str) -> Option<Stream> {
        Some(match s {
            "info" => Stream::Info,
            "state" => Stream::State,
            "command" => Stream::Command,
            "profile" => Stream::Profile,
            "status" => Stream::Status,
            "event" => Stream::Event,
            _ => Stream::Heartbeat(s.strip_prefix("heartbeat/")?.parse().ok()?),
        })
    }
}

/// What a query under a robot or a run asks (`robot-stack/<robot>/<run id>/<query>`, or
/// `robot-stack/<robot>/runs`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Query {
    /// The run's config, the TOML text every process read.
    Config,
    /// The run's report.json, byte for byte, once written.
    Report,
}

impl Query {
    pub const ALL: [Query; 2] = [Query::Config, Query::Report];

    /// The encoding of its answer: the config is TOML, the report JSON.
    pub fn encoding(self) -> &'static str {
        match self {
            Query::Config => TOML,
            Query::Report => JSON,
        }
    }

    pub fn suffix(self) -> &'static str {
        match self {
            Query::Config => "config",
            Query::Report => "report",
        }
    }
}

/// The key of `stream` of `run` of `robot`.
pub fn stream_key(robot: &str, run: &str, stream: Stream) -> String {
    format!("{ROOT}/{robot}/{run}/{}", stream.suffix())
}

/// The key of `query` of `run` of `robot`.
pub fn query_key(robot: &str, run: &str, query: Query) -> String {
    format!("{ROOT}/{robot}/{run}/{}", query.suffix())
}

/// The key of the list of runs of `robot` (a JSON array of [`RunEntry`]).
pub fn runs_key(robot: &str) -> String {
    format!("{ROOT}/{robot}/runs")
}

/// Every stream of every robot and run.
pub const ALL_STREAMS: &str = "robot-stack/*/*/**";

/// Whether `s` may be a robot name or run id in a key: 1 to 64 of A-Z, a-z, 0-9, '_' and '-'.
pub fn is_key_safe(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 64
        && s.bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
}

/// A key split into robot, run and stream; None for a key that is not one of ours (or a part that
/// is not key-safe).
pub fn parse_stream_key(key: &str) -> Option<(&str, &str, Stream)> {
    let rest = key.strip_prefix(ROOT)?.strip_prefix('/')?;
    let (robot, rest) = rest.split_once('/')?;
    let (run, tail) = rest.split_once('/')?;
    (is_key_safe(robot) && is_key_safe(run)).then_some(())?;
    Some((robot, run, Stream::of_suffix(tail)?))
}

/// The state of a run, as the fleet shows it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RunState {
    /// The processes are starting (the supervisor says Standby).
    Starting,
    /// The loops run (Run).
    Armed,
    /// Braked and held on a trigger (SafeStop).
    SafeStopped,
    /// The run is over (Shutdown, or the supervisor gone).
    Ended,
}

impl RunState {
    pub fn name(self) -> &'static str {
        match self {
            RunState::Starting => "starting",
            RunState::Armed => "armed",
            RunState::SafeStopped => "safe-stopped",
            RunState::Ended => "ended",
        }
    }
}

/// The bridge's own message ([`Stream::Info`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FleetInfo {
    pub robot: String,
    pub run: String,
    /// The config's preset.
    pub preset: String,
    pub state: RunState,
    /// The host the stack runs on.
    pub host: String,
    /// The bridge's process id: a new one after a gap is a restarted bridge.
    pub bridge_pid: u32,
    /// Info message number of this bridge process, from 0.
    pub seq: u64,
    /// Whether the run's report.json is written (then `Query::Report` answers it).
    pub report: bool,
    /// The run's safe stop, once there is one: its reason and the process it names
    /// (`ControllerDied (controller)`), from the supervisor's events.
    pub safe_stop: Option<String>,
    /// When the bridge first reached another Zenoh node (a peer or a router), s after it started;
    /// None before (a bridge publishes to nobody until then, and retries with back-off).
    #[serde(default)]
    pub reached_s: Option<f64>,
    /// How many times the bridge opened its Zenoh session before one opened (1: at once).
    #[serde(default)]
    pub open_tries: u32,
}

/// One run a bridge knows of (the answer to [`runs_key`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunEntry {
    pub run: String,
    pub state: RunState,
    pub report: bool,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_parse_back_and_foreign_keys_do_not() {
        let k = stream_key(
            "rig-1",
            "rs12_0000abcd",
            Stream::Heartbeat(crate::Process::Plant),
        );
        assert_eq!(k, "robot-stack/rig-1/rs12_0000abcd/heartbeat/plant");
        assert_eq!(
            parse_stream_key(&k),
            Some((
                "rig-1",
                "rs12_0000abcd",
                Stream::Heartbeat(crate::Process::Plant)
            ))
        );
        for s in [Stream::Info, Stream::State, Stream::Status, Stream::Event] {
            assert_eq!(
                parse_stream_key(&stream_key("a", "b", s)).map(|k| k.2),
                Some(s)
            );
        }
        assert_eq!(parse_stream_key("robot-stack/a/b/nonsense"), None);
        assert_eq!(parse_stream_key("robot-stack/a b/c/info"), None);
        assert_eq!(parse_stream_key("other/a/b/info"), None);
        assert_eq!(parse_stream_key("robot-stack/a/b/heartbeat/nobody"), None);
    }
}
