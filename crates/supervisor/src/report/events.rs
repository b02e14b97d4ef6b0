//! The run's events as they happen, written by the report thread (never by the monitor): one line on
//! stderr, one JSON line of `events.jsonl` in the report directory (flushed line by line, so a
//! supervisor that dies keeps what it had) and one message of the recording's events channel.
//! The file and the recording get every event; stderr gets at most [`LINES_PER_S`] of each kind per
//! status second (a safe stop, and any event said with [`EventLog::emit_always`], always), and the
//! status line counts the others. Each line has the
//! run-relative time (`at_s`, from arming, to the microsecond) and the UTC time (`utc`, RFC 3339);
//! numbers are rounded to what they mean (`*_ms` to the microsecond, `*_s` to the microsecond,
//! other floats to 6 significant digits). A stall is judged after it ends, so its line can come after
//! later events: stderr says its lines in event order ([`super::in_order`]), and at the end of the
//! run the file is rewritten in time order ([`EventLog::in_order`]).

use std::collections::BTreeMap;
use std::io::Write as _;
use std::sync::mpsc::SyncSender;

use robot_config::units::ns_to_s;
use serde_json::{Map, Value, json};

use crate::record::Rec;
use crate::report::in_order::InOrder;

/// Lines per kind and status second on stderr.
pub const LINES_PER_S: u32 = 5;

/// Kinds never held back on stderr.
const ALWAYS_PRINTED: [&str; 1] = ["safe-stop"];

/// Where the events go.
pub(crate) struct EventLog {
    base_ns: u64,
    file: Option<std::io::BufWriter<std::fs::File>>,
    record: Option<SyncSender<Rec>>,
    /// The lines not yet passed on to iceoryx2 (`Service::SupervisorEvents`), while it is on: the
    /// report thread sends them (`take_forward`).
    forward: Option<Vec<(u64, String)>>,
    /// Per kind: lines printed this second, lines held back.
    lines: BTreeMap<&'static str, (u32, u32)>,
    /// Events written to `events.jsonl`.
    pub(crate) written: u64,
    /// The arming instant on the wall clock (UTC).
    base_utc: std::time::SystemTime,
    /// Every line written, with its time (ns), for the rewrite in time order.
    kept: Vec<(u64, String)>,
    /// The stderr lines and the recording's events waiting for their turn.
    stderr: InOrder<Said>,
}

/// What is said of one event in its turn: its stderr line (unless held back), its line for the
/// recording.
struct Said {
    line: Option<String>,
    event: Option<String>,
}

/// `x` rounded to what the field `key` means: ms and s to the microsecond, others to 6 significant
/// digits.
fn rounded(key: &str, x: f64) -> f64 {
    let to = |digits: i32| {
        let k = 10f64.powi(digits);
        (x * k).round() / k
    };
    if key.ends_with("_ms") {
        to(3)
    } else if key.ends_with("_s") {
        to(6)
    } else if x == 0.0 || !x.is_finite() {
        x
    } else {
        to(5 - x.abs().log10().floor() as i32)
    }
}

/// Rounds every float of `v` (an event's fields) by its key.
fn round_fields(v: &mut Map<String, Value>) {
    for (k, x) in v.iter_mut() {
        match x {
            Value::Number(n) if n.is_f64() => {
                if let Some(f) = n.as_f64() {
                    *x = json!(rounded(k, f));
                }
            }
            Value::Array(a) => {
                for e in a.iter_mut() {
                    if let Some(f) = e.as_f64().filter(|_| e.is_f64()) {
                        *e = json!(rounded(k, f));
                    }
                }
            }
            Value::Object(o) => round_fields(o),
            _ => {}
        }
    }
}

impl EventLog {
    /// `file` is `events.jsonl` (None: stderr and the recording only); `base_ns` the arming instant.
    pub(crate) fn new(
        base_ns: u64,
        file: Option<std::fs::File>,
        record: Option<SyncSender<Rec>>,
    ) -> Self {
        let since_base = rt::clock::monotonic_ns().saturating_sub(base_ns);
        EventLog {
            base_ns,
            file: file.map(std::io::BufWriter::new),
            record,
            forward: None,
            lines: BTreeMap::new(),
            written: 0,
            base_utc: std::time::SystemTime::now() - std::time::Duration::from_nanos(since_base),
            kept: Vec::with_capacity(256),
            stderr: InOrder::default(),
        }
    }

    /// A line of stderr about the instant `at_ns` that is no event (the status of a second), said
    /// in its turn.
    pub(crate) fn say_at(&mut self, at_ns: u64, line: String) {
        let said = Said {
            line: Some(line),
            event: None,
        };
        self.stderr.push(at_ns, said);
    }

    /// Says the stderr lines whose turn has come: those before `horizon_ns` (nothing can still come
    /// that happened before it), and any held too long at `now_ns`.
    pub(crate) fn say_due(&mut self, horizon_ns: u64, now_ns: u64) {
        let due = self.stderr.due(horizon_ns, now_ns);
        self.say(due);
    }

    /// Says every stderr line still held, in order (the run is over).
    pub(crate) fn say_all(&mut self) {
        let all = self.stderr.all();
        self.say(all);
    }

    fn say(&mut self, said: Vec<(u64, Said)>) {
        for (at_ns, s) in said {
            if let Some(line) = s.line {
                rt::say!("{line}");
            }
            if let (Some(r), Some(event)) = (&self.record, s.event) {
                let _ = r.try_send(Rec::Event(at_ns, event));
            }
        }
    }

    /// From now on, every event is kept for iceoryx2 too, until taken.
    pub(crate) fn forward(&mut self) {
        self.forward = Some(Vec::with_capacity(64));
    }

    /// The lines kept for iceoryx2 since the last call.
    pub(crate) fn take_forward(&mut self) -> impl Iterator<Item = (u64, String)> + '_ {
        self.forward.iter_mut().flat_map(|f| f.drain(..))
    }

    /// One event at monotonic `at_ns`: `text` for people, `fields` (an object, or null) for tools.
    pub(crate) fn emit(&mut self, at_ns: u64, kind: &'static str, text: &str, fields: Value) {
        self.log(at_ns, kind, text, fields, "", false);
    }

    /// As [`EventLog::emit`], and its stderr line is never held back (it still counts toward its
    /// kind's [`LINES_PER_S`]): an event too important to be lost in a flood of its kind.
    pub(crate) fn emit_always(
        &mut self,
        at_ns: u64,
        kind: &'static str,
        text: &str,
        fields: Value,
    ) {
        self.log(at_ns, kind, text, fields, "", true);
    }

    /// A decision of the supervisor at `at_ns`, with its inputs: an event whose stderr line is a
    /// debug line (`-v`).
    pub(crate) fn decision(&mut self, at_ns: u64, text: &str, fields: Value) {
        self.log(at_ns, "decision", text, fields, "debug: ", false);
    }

    /// A detail of an event (the inputs of a judgement) for stderr alone, at the debug level.
    pub(crate) fn detail(&mut self, at_ns: u64, text: &str) {
        self.say_at(at_ns, format!("supervisor: debug: {text}"));
    }

    fn log(
        &mut self,
        at_ns: u64,
        kind: &'static str,
        text: &str,
        fields: Value,
        level: &str,
        always: bool,
    ) {
        let (printed, held) = self.lines.entry(kind).or_default();
        let said_line = if *printed < LINES_PER_S || always || ALWAYS_PRINTED.contains(&kind) {
            *printed += 1;
            Some(format!("supervisor: {level}{text}"))
        } else {
            *held += 1;
            None
        };
        // The event's own keys win over a field of the same name.
        let mut obj = match fields {
            Value::Object(f) => f,
            _ => Map::new(),
        };
        round_fields(&mut obj);
        let since = at_ns.saturating_sub(self.base_ns);
        obj.insert("at_s".into(), json!(rounded("at_s", ns_to_s(since))));
        let utc = self.base_utc + std::time::Duration::from_nanos(since);
        obj.insert(
            "utc".into(),
            json!(humantime::format_rfc3339_micros(utc).to_string()),
        );
        obj.insert("kind".into(), json!(kind));
        obj.insert("text".into(), json!(text));
        let line = Value::Object(obj).to_string();
        self.kept.push((at_ns, line.clone()));
        if let Some(f) = &mut self.file {
            let ok = writeln!(f, "{line}").and_then(|_| f.flush());
            match ok {
                Ok(()) => self.written += 1,
                Err(e) => {
                    rt::error!(
                        "error: events.jsonl: {e}; events go to stderr and the recording only"
                    );
                    self.file = None;
                }
            }
        }
        if let Some(f) = &mut self.forward {
            f.push((at_ns, line.clone()));
        }
        let event = self.record.is_some().then_some(line);
        let said = Said {
            line: said_line,
            event,
        };
        self.stderr.push(at_ns, said);
    }

    /// The note of the status line about the lines held back this second; a new second begins.
    pub(crate) fn take_note(&mut self) -> String {
        let held = self.take_held();
        if held.is_empty() {
            String::new()
        } else {
            format!("  (not printed, in events.jsonl: {})", held.join(", "))
        }
    }

    /// The lines held back this second, by kind (`3 stall`); a new second begins.
    pub(crate) fn take_held(&mut self) -> Vec<String> {
        let mut held: Vec<String> = Vec::new();
        for (kind, (printed, h)) in &mut self.lines {
            if *h > 0 {
                held.push(format!("{h} {kind}"));
            }
            *printed = 0;
            *h = 0;
        }
        held
    }

    /// Every line written, in time order (the order of writing among equal times), when the file
    /// was written to the end and is not in that order already: what to rewrite it with.
    pub(crate) fn in_order(&mut self) -> Option<Vec<String>> {
        let sorted = self.kept.windows(2).all(|w| w[0].0 <= w[1].0);
        if sorted || !self.file_ok() {
            return None;
        }
        let mut kept = std::mem::take(&mut self.kept);
        kept.sort_by_key(|(at, _)| *at);
        Some(kept.into_iter().map(|(_, l)| l).collect())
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
    fn the_recording_gets_every_event_in_its_turn_and_in_time_order() {
        let (tx, rx) = std::sync::mpsc::sync_channel(64);
        let mut log = EventLog::new(1_000_000_000, None, Some(tx));
        log.emit(2_073_000_000, "safe-stop", "SAFE STOP", Value::Null);
        for k in 0..(LINES_PER_S + 2) {
            log.emit(2_080_000_000 + u64::from(k), "warning", "w", Value::Null);
        }
        assert!(rx.try_recv().is_err(), "nothing before its turn");
        // A stall judged late, from before them: it goes first.
        log.emit(2_002_000_000, "stall", "stall", Value::Null);
        log.say_due(2_001_000_000, 2_100_000_000);
        assert!(rx.try_recv().is_err(), "the horizon is not past any");
        log.say_due(2_090_000_000, 2_100_000_000);
        let at: Vec<u64> = rx
            .try_iter()
            .map(|r| match r {
                Rec::Event(at, _) => at,
                _ => panic!("not an event"),
            })
            .collect();
        // Those held back from stderr too: the recording has every event.
        assert_eq!(at.len(), LINES_PER_S as usize + 4, "{at:?}");
        assert_eq!(at[0], 2_002_000_000);
        assert!(at.windows(2).all(|w| w[0] <= w[1]), "{at:?}");
    }

    #[test]
    fn an_event_said_always_is_not_held_back_by_a_flood_of_its_kind() {
        let mut log = EventLog::new(1_000_000_000, None, None);
        for k in 0..(LINES_PER_S + 2) {
            log.emit(1_500_000_000 + u64::from(k), "stall", "small", Value::Null);
        }
        log.emit_always(1_600_000_000, "stall", "long", Value::Null);
        log.emit(1_700_000_000, "stall", "small", Value::Null);
        assert_eq!(log.take_note(), "  (not printed, in events.jsonl: 3 stall)");
        let said: Vec<String> = (log.stderr.all().into_iter())
            .filter_map(|(_, s)| s.line)
            .collect();
        assert_eq!(said.len(), LINES_PER_S as usize + 1, "{said:?}");
        assert_eq!(said.last().map(String::as_str), Some("supervisor: long"));
    }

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
        assert!(lines[0]["utc"].as_str().unwrap().ends_with('Z'));
        assert!(log.in_order().is_none(), "already in order");
        // A stall judged late: the rewrite puts it in its place.
        log.emit(
            1_700_000_000,
            "stall",
            "late",
            json!({"length_ms": 1.23456789, "value": 3.029990837306619}),
        );
        let order = log.in_order().expect("out of order");
        let at: Vec<f64> = (order.iter())
            .map(|l| {
                serde_json::from_str::<Value>(l).unwrap()["at_s"]
                    .as_f64()
                    .unwrap()
            })
            .collect();
        assert!(at.windows(2).all(|w| w[0] <= w[1]), "{at:?}");
        let late: Value = serde_json::from_str(&order[LINES_PER_S as usize + 3]).unwrap();
        assert_eq!(late["text"], "late");
        assert_eq!(late["length_ms"], 1.235);
        assert_eq!(late["value"], 3.02999);
        assert_eq!(late["at_s"], 0.7);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
