//! The run's events as they happen, written by the report thread (never by the monitor): one line on
//! stderr, one JSON line of `events.jsonl` in the report directory (flushed line by line, so a
//! supervisor that dies keeps what it had) and one message of the recording's events channel.
//! The file and the recording get every event; stderr gets at most [`LINES_PER_S`] of each kind per
//! status second (a safe stop always), and the status line counts the others.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::sync::mpsc::SyncSender;

use robot_config::units::ns_to_s;
use serde_json::{Map, Value, json};

use crate::record::Rec;

/// Lines per kind and status second on stderr.
pub const LINES_PER_S: u32 = 5;

/// Kinds never held back on stderr.
const ALWAYS_PRINTED: [&str; 1] = ["safe-stop"];

/// Where the events go.
pub(crate) struct EventLog {
    base_ns: u64,
    file: Option<std::io::BufWriter<std::fs::File>>,
    record: Option<SyncSender<Rec>>,
    /// Per kind: lines printed this second, lines held back.
    lines: BTreeMap<&'static str, (u32, u32)>,
    /// Events written to `events.jsonl`.
    pub(crate) written: u64,
}

impl EventLog {
    /// `file` is `events.jsonl` (None: stderr and the recording only); `base_ns` the arming instant.
    pub(crate) fn new(
        base_ns: u64,
        file: Option<std::fs::File>,
        record: Option<SyncSender<Rec>>,
    ) -> Self {
        EventLog {
            base_ns,
            file: file.map(std::io::BufWriter::new),
            record,
            lines: BTreeMap::new(),
            written: 0,
        }
    }

    /// One event at monotonic `at_ns`: `text` for people, `fields` (an object, or null) for tools.
    pub(crate) fn emit(&mut self, at_ns: u64, kind: &'static str, text: &str, fields: Value) {
        let (printed, held) = self.lines.entry(kind).or_default();
        if *printed < LINES_PER_S || ALWAYS_PRINTED.contains(&kind) {
            *printed += 1;
            rt::say!("supervisor: {text}");
        } else {
            *held += 1;
        }
        // The event's own keys win over a field of the same name.
        let mut obj = match fields {
            Value::Object(f) => f,
            _ => Map::new(),
        };
        obj.insert(
            "at_s".into(),
            json!(ns_to_s(at_ns.saturating_sub(self.base_ns))),
        );
        obj.insert("kind".into(), json!(kind));
        obj.insert("text".into(), json!(text));
        let line = Value::Object(obj).to_string();
        if let Some(f) = &mut self.file {
            let ok = writeln!(f, "{line}").and_then(|_| f.flush());
            match ok {
                Ok(()) => self.written += 1,
                Err(e) => {
                    rt::say!(
                        "error: events.jsonl: {e}; events go to stderr and the recording only"
                    );
                    self.file = None;
                }
            }
        }
        if let Some(r) = &self.record {
            let _ = r.try_send(Rec::Event(at_ns, line));
        }
    }

    /// The note of the status line about the lines held back this second; a new second begins.
    pub(crate) fn take_note(&mut self) -> String {
        let mut held: Vec<String> = Vec::new();
        for (kind, (printed, h)) in &mut self.lines {
            if *h > 0 {
                held.push(format!("{h} {kind}"));
            }
            *printed = 0;
            *h = 0;
        }
        if held.is_empty() {
            String::new()
        } else {
            format!("  (not printed, in events.jsonl: {})", held.join(", "))
        }
    }

    /// Whether `events.jsonl` is still being written (no write failed).
    pub(crate) fn file_ok(&self) -> bool {
        self.file.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Read as _;

    #[test]
    fn every_event_is_a_json_line_and_stderr_is_throttled_per_kind() {
        let dir = std::env::temp_dir().join(format!("events-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("events.jsonl");
        let _ = std::fs::remove_file(&path);
        let file = std::fs::File::create(&path).unwrap();
        let mut log = EventLog::new(1_000_000_000, Some(file), None);
        for k in 0..(LINES_PER_S + 3) {
            log.emit(
                1_500_000_000 + u64::from(k),
                "stall",
                "a stall",
                json!({"length_ms": 12.5}),
            );
        }
        log.emit(2_000_000_000, "safe-stop", "SAFE STOP", Value::Null);
        assert_eq!(log.take_note(), "  (not printed, in events.jsonl: 3 stall)");
        assert_eq!(log.take_note(), "");
        assert_eq!(log.written, u64::from(LINES_PER_S) + 4);
        let mut text = String::new();
        std::fs::File::open(&path)
            .unwrap()
            .read_to_string(&mut text)
            .unwrap();
        let lines: Vec<Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), LINES_PER_S as usize + 4);
        assert_eq!(lines[0]["kind"], "stall");
        assert!((lines[0]["at_s"].as_f64().unwrap() - 0.5).abs() < 1e-6);
        assert_eq!(lines[0]["length_ms"], 12.5);
        assert_eq!(lines.last().unwrap()["kind"], "safe-stop");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
