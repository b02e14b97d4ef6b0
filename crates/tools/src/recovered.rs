//! The report.json of a run whose supervisor was killed (it wrote none), rebuilt by `recover` from
//! what the run left: its recording (the messages of each channel, the newest `/supervisor/status`,
//! the metadata record, the config it ran) and its `.hlog` interval logs (each metric's histogram,
//! written interval by interval). It is marked `recovered` and names what it could not rebuild, so
//! no reader takes it for a report the supervisor wrote; `compare`, `top --from`, `replay` and
//! tools/mcap_check.py read it as one.

use std::collections::BTreeMap;
use std::path::Path;

use report_format::{Counts, Metric, Percentiles, StatusMessage};
use serde_json::{Value, json};

/// What the recording told, gathered as `recover` rewrites it.
#[derive(Debug, Default)]
pub struct Seen {
    /// Messages per channel.
    pub messages: BTreeMap<String, u64>,
    /// The first and the newest `/supervisor/status`, with their log times, ns.
    pub first_status: Option<(u64, StatusMessage)>,
    pub last_status: Option<(u64, StatusMessage)>,
    /// The newest log time of any message, and the first plant state's, ns.
    pub last_log_ns: u64,
    pub first_state_ns: Option<u64>,
    /// The metadata record `robot-stack`.
    pub metadata: BTreeMap<String, String>,
    /// The attachment config.toml.
    pub config_toml: Option<String>,
}

impl Seen {
    /// Takes one message of `topic`, logged at `log_ns`.
    pub fn message(&mut self, topic: &str, log_ns: u64, data: &[u8]) {
        *self.messages.entry(topic.to_string()).or_default() += 1;
        self.last_log_ns = self.last_log_ns.max(log_ns);
        if topic == PLANT_STATE && self.first_state_ns.is_none() {
            self.first_state_ns = Some(log_ns);
        }
        if topic == robot_config::processes::STATUS_TOPIC
            && let Some(s) = status_counts(data)
        {
            if self.first_status.is_none() {
                self.first_status = Some((log_ns, s.clone()));
            }
            self.last_status = Some((log_ns, s));
        }
    }

    /// Time from arming to the newest message, s: the arming instant from the first status (its log
    /// time less its time armed), or, when the cut took every status (a stall of the recorder before
    /// the kill can), the first plant state's (the plant's first tick is the arming's). None without
    /// either.
    pub fn cut_at_s(&self) -> Option<f64> {
        let armed_ns = match (&self.first_status, self.first_state_ns) {
            (Some((log, s)), _) => *log as f64 - s.armed_s * 1e9,
            (None, Some(first)) => first as f64,
            (None, None) => return None,
        };
        Some(((self.last_log_ns as f64 - armed_ns) * 1e-9).max(0.0))
    }
}

/// What the report takes of a status message (time armed, missed commands, overruns, stalls), read
/// field by field: a status whose other fields do not read (a percentile written as null) still
/// counts.
fn status_counts(data: &[u8]) -> Option<StatusMessage> {
    let v: Value = serde_json::from_slice(data).ok()?;
    let n = |k: &str| v[k].as_u64().unwrap_or(0);
    Some(StatusMessage {
        armed_s: v["armed_s"].as_f64()?,
        missed_commands: n("missed_commands"),
        overruns: n("overruns"),
        stalls: n("stalls"),
        ..StatusMessage::default()
    })
}

/// The plant's states.
const PLANT_STATE: &str = "/plant/state";

/// The fields of the report that nothing the run left can rebuild.
const NOT_REBUILT: [&str; 10] = [
    "requested_duration_s",
    "exit_code",
    "realtime",
    "timing (but period_us)",
    "stalls (but count)",
    "counts (but the messages received, missed_commands and plant_overruns)",
    "control",
    "warnings",
    "safe_stop and the restarts, faults and forced stops",
    "hot_loop_allocations and ipc_allocations",
];

/// Each metric's percentiles from its `.hlog` in `dir`; the metrics without a readable one, by name.
fn metrics(dir: &Path) -> (BTreeMap<String, Percentiles>, Vec<String>) {
    let (mut got, mut missing) = (BTreeMap::new(), Vec::new());
    for m in Metric::ALL {
        let path = dir.join(format!("{}.hlog", m.name()));
        let read = robot_config::untrusted::read_bytes(&path, 256 << 20)
            .ok()
            .and_then(|b| report_format::hlog::read(&b).ok());
        match read {
            Some(h) => {
                got.insert(m.name().to_string(), Percentiles::of(&h));
            }
            None => missing.push(format!("metrics.{}", m.name())),
        }
    }
    (got, missing)
}

/// The recovered report of the run in `dir` whose recording showed `seen` and is now `bytes` long.
pub fn report(dir: &Path, seen: &Seen, bytes: u64) -> Value {
    let (metrics, mut not_rebuilt) = metrics(dir);
    not_rebuilt.splice(0..0, NOT_REBUILT.iter().map(|s| s.to_string()));
    let status = seen
        .last_status
        .as_ref()
        .map(|(_, s)| s.clone())
        .unwrap_or_default();
    let n = |topic: &str| seen.messages.get(topic).copied().unwrap_or(0);
    let counts = Counts {
        states_received: n(PLANT_STATE),
        commands_received: n("/controller/command"),
        profiles_received: n("/estimator/impedance"),
        missed_commands: status.missed_commands,
        plant_overruns: status.overruns,
        ..Counts::default()
    };
    let cfg = (seen.config_toml.as_deref()).and_then(|t| {
        robot_config::Config::from_preset_and_toml(robot_config::Preset::Default, t, "config.toml")
            .ok()
    });
    let meta = |k: &str| seen.metadata.get(k).cloned().unwrap_or_default();
    let cut_at_s = seen.cut_at_s().unwrap_or(0.0);
    let mut files: Vec<String> = (std::fs::read_dir(dir).into_iter().flatten().flatten())
        .filter_map(|e| e.file_name().to_str().map(str::to_string))
        .filter(|f| f != "report.json")
        .collect();
    files.push("report.json".into());
    files.sort();
    json!({
        "recovered": {
            "from": crate::recover::RECORDING,
            "cut_at_s": cut_at_s,
            "not_rebuilt": not_rebuilt,
        },
        "metadata": {
            "program_version": meta("program_version"),
            "started_utc": meta("started_utc"),
            "kernel_release": meta("kernel_release"),
            "cpu_model": meta("cpu_model"),
            "preempt_rt": meta("preempt_rt") == "true",
        },
        "prefix": meta("prefix"),
        "run_id": meta("run"),
        "preset": meta("preset"),
        "requested_duration_s": Value::Null,
        "armed_duration_s": cut_at_s,
        "outcome": "cut",
        "exit_code": Value::Null,
        "timing": {"period_us": cfg.as_ref().map_or(0.0, |c| f64::from(c.timing.period_us))},
        "metrics": metrics,
        "stalls": {"count": status.stalls},
        "counts": counts,
        "estimator_restarts": [],
        "forced_stop": [],
        "safe_stop": Value::Null,
        "recording": {
            "file": crate::recover::RECORDING,
            "messages": seen.messages,
            "dropped": {},
            "bytes": bytes,
            "complete": false,
        },
        "files": files,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cut_is_timed_from_the_arming_the_first_status_gives() {
        let mut seen = Seen::default();
        let status = |armed_s: f64| {
            serde_json::to_vec(&StatusMessage {
                armed_s,
                stalls: 2,
                missed_commands: 5,
                ..StatusMessage::default()
            })
            .unwrap()
        };
        seen.message("/supervisor/status", 11_000_000_000, &status(1.0));
        seen.message("/plant/state", 12_500_000_000, b"");
        seen.message("/supervisor/status", 12_000_000_000, &status(2.0));
        assert_eq!(seen.cut_at_s(), Some(2.5));
        let mut no_status = Seen::default();
        no_status.message("/plant/state", 10_000_000_000, b"");
        no_status.message("/plant/state", 10_750_000_000, b"");
        assert_eq!(no_status.cut_at_s(), Some(0.75));
        let dir = std::env::temp_dir();
        let r = report(&dir, &seen, 10);
        assert_eq!(r["outcome"], "cut");
        assert_eq!(r["counts"]["states_received"], 1);
        assert_eq!(r["counts"]["missed_commands"], 5);
        assert_eq!(r["stalls"]["count"], 2);
        assert!(r["recovered"]["not_rebuilt"].as_array().unwrap().len() >= NOT_REBUILT.len());
        let c: crate::compare::Compared = serde_json::from_value(r).unwrap();
        assert_eq!(c.outcome, "cut");
    }
}
