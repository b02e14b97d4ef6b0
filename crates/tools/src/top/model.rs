//! What the dashboard shows, fed one message at a time (topic and JSON, as the recording and the
//! live view carry them). Pure: no terminal, no clock; the same model renders a live stream and a
//! recording.

use std::collections::{BTreeMap, VecDeque};

use serde_json::Value;

use report_format::StatusMessage;
use robot_config::Process;
use robot_config::processes;

/// How many events the dashboard keeps.
pub const EVENTS_KEPT: usize = 8;

/// One loop's row: its rate (from its heartbeats' iteration counts), state and priority.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LoopRow {
    /// Loop iterations per second over the last second of heartbeats, Hz.
    pub rate_hz: f64,
    pub state: String,
    pub fifo: bool,
    /// The heartbeat the rate is measured from: (stamp, iterations).
    anchor: Option<(u64, u64)>,
}

impl LoopRow {
    fn on_heartbeat(&mut self, v: &Value) {
        self.state = v["state"].as_str().unwrap_or("?").to_string();
        self.fifo = v["fifo"].as_bool().unwrap_or(false);
        let (Some(at), Some(it)) = (v["stamp_ns"].as_u64(), v["iterations"].as_u64()) else {
            return;
        };
        match self.anchor {
            Some((t0, i0)) if at >= t0 + 1_000_000_000 => {
                self.rate_hz = it.saturating_sub(i0) as f64 / ((at - t0) as f64 * 1e-9);
                self.anchor = Some((at, it));
            }
            Some(_) => {}
            None => self.anchor = Some((at, it)),
        }
    }
}

/// The dashboard's state.
#[derive(Clone, Debug, Default)]
pub struct Dashboard {
    /// Where the messages come from (`ws://...` or a file).
    pub source: String,
    /// The run's state in words: waiting, running, braking, SAFE STOP, shutting down, ended.
    pub run_state: String,
    /// Per process.
    pub loops: BTreeMap<String, LoopRow>,
    /// The newest `/supervisor/status`: time armed, stalls, worst wake-up, the triggers' limits,
    /// each metric's percentiles over the newest interval (1 s).
    pub status: StatusMessage,
    /// From the newest plant state.
    pub missed_commands: u64,
    pub overruns: u64,
    pub stiffness_estimate: [f64; 2],
    pub damping_estimate: [f64; 2],
    pub adaptive_gain: [f64; 2],
    pub adaptive_gain_max: [f64; 2],
    pub tde_error: [f64; 2],
    /// The newest events: (level, message).
    pub events: VecDeque<(u64, String)>,
    pub messages: u64,
    /// The stream ended (the run is over, or the file read to its end).
    pub ended: bool,
}

fn pair(v: &Value) -> [f64; 2] {
    [v[0].as_f64().unwrap_or(0.0), v[1].as_f64().unwrap_or(0.0)]
}

impl Dashboard {
    pub fn new(source: &str) -> Dashboard {
        Dashboard {
            source: source.to_string(),
            run_state: "waiting for the run".into(),
            ..Dashboard::default()
        }
    }

    /// Takes one message of `topic`.
    pub fn on_message(&mut self, topic: &str, v: &Value) {
        self.messages += 1;
        if topic == processes::STATUS_TOPIC {
            if let Ok(s) = serde_json::from_value(v.clone()) {
                self.status = s;
            }
            return;
        }
        if topic == processes::EVENTS_TOPIC {
            return self.on_event(v);
        }
        match processes::of_topic(topic) {
            Some((p, true)) => {
                let l = self.loops.entry(p.name().to_string()).or_default();
                l.on_heartbeat(v);
            }
            Some((Process::Plant, false)) => self.on_state(v),
            Some((Process::Controller, false)) => {
                self.adaptive_gain = pair(&v["adaptive_gain"]);
                self.tde_error = pair(&v["tde_error"]);
                for i in 0..2 {
                    self.adaptive_gain_max[i] =
                        self.adaptive_gain_max[i].max(self.adaptive_gain[i]);
                }
            }
            Some((Process::Estimator, false)) => {
                self.stiffness_estimate = pair(&v["stiffness_estimate"]);
                self.damping_estimate = pair(&v["damping_estimate"]);
            }
            // The bridge has no data channel.
            Some((Process::Bridge, false)) | None => {}
        }
    }

    fn on_state(&mut self, v: &Value) {
        self.missed_commands = v["missed_commands"].as_u64().unwrap_or(0);
        self.overruns = v["overruns"].as_u64().unwrap_or(0);
        if self.run_state.starts_with("SAFE STOP") || self.run_state == "shutting down" {
            return;
        }
        self.run_state = match v["mode"].as_str() {
            Some("Running") => "running".into(),
            Some(m) => format!("{m} ({})", v["brake_cause"].as_str().unwrap_or("?")),
            None => "?".into(),
        };
    }

    fn on_event(&mut self, v: &Value) {
        let message = v["message"].as_str().unwrap_or("").to_string();
        match v["name"].as_str() {
            Some("supervisor/safe-stop") => self.run_state = message.clone(),
            Some("supervisor/phase") if message.starts_with("shutting down") => {
                self.run_state = "shutting down".into();
            }
            _ => {}
        }
        self.events
            .push_back((v["level"].as_u64().unwrap_or(0), message));
        while self.events.len() > EVENTS_KEPT {
            self.events.pop_front();
        }
    }

    /// The stream ended.
    pub fn end(&mut self) {
        self.ended = true;
        if !self.run_state.starts_with("SAFE STOP") {
            self.run_state = "ended".into();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn a_loops_rate_comes_from_its_heartbeats_iterations() {
        let mut d = Dashboard::new("test");
        for k in 0..=20u64 {
            let hb = json!({"state": "Running", "fifo": true, "stamp_ns": k * 100_000_000,
                            "iterations": k * 100});
            d.on_message("/heartbeats/plant", &hb);
        }
        let row = &d.loops["plant"];
        assert!((row.rate_hz - 1000.0).abs() < 1e-6, "{row:?}");
        assert!(row.fifo && row.state == "Running");
    }

    #[test]
    fn a_safe_stop_stays_the_run_state_and_events_are_kept_newest_last() {
        let mut d = Dashboard::new("test");
        d.on_message(
            "/plant/state",
            &json!({"mode": "Running", "missed_commands": 3}),
        );
        assert_eq!(d.run_state, "running");
        for i in 0..10 {
            let e =
                json!({"name": "supervisor/stall", "level": 3, "message": format!("stall {i}")});
            d.on_message("/supervisor/events", &e);
        }
        let stop =
            json!({"name": "supervisor/safe-stop", "level": 4, "message": "SAFE STOP at 2.5 s"});
        d.on_message("/supervisor/events", &stop);
        d.on_message(
            "/plant/state",
            &json!({"mode": "Braking", "brake_cause": "Commanded"}),
        );
        d.end();
        assert_eq!(d.run_state, "SAFE STOP at 2.5 s");
        assert_eq!(d.events.len(), EVENTS_KEPT);
        assert_eq!(d.events.back().unwrap().1, "SAFE STOP at 2.5 s");
    }
}
