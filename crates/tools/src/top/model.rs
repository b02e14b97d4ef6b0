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

/// A loop whose newest heartbeat is this much older than the newest of any loop is shown silent, ns.
pub const SILENT_AFTER_NS: u64 = 500_000_000;

/// One loop's row: its rate (from its heartbeats' iteration counts), state and priority.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LoopRow {
    /// Loop iterations per second over the last second of heartbeats, Hz.
    pub rate_hz: f64,
    pub state: String,
    pub fifo: bool,
    /// The heartbeat the rate is measured from: (stamp, iterations).
    anchor: Option<(u64, u64)>,
    /// The newest heartbeat's stamp, ns.
    last_ns: u64,
    /// What the supervisor said of its end (`exited`, `killed as hung`), until it beats again.
    ended: Option<&'static str>,
}

impl LoopRow {
    fn on_heartbeat(&mut self, v: &Value) {
        self.state = v["state"].as_str().unwrap_or("?").to_string();
        self.fifo = v["fifo"].as_bool().unwrap_or(false);
        self.ended = None;
        let (Some(at), Some(it)) = (v["stamp_ns"].as_u64(), v["iterations"].as_u64()) else {
            return;
        };
        self.last_ns = self.last_ns.max(at);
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
    /// The newest heartbeat stamp of any loop, ns.
    newest_beat_ns: u64,
    /// The stream ended (the run is over, or the file read to its end).
    pub ended: bool,
    /// The run's end was seen (its shutdown, a safe stop, or the live view's last word): a stream
    /// that ends without it was cut (a recording) or lost its supervisor (live).
    finished: bool,
    /// Simulated time of the newest plant state, s.
    newest_state_s: f64,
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

    /// What a loop's row shows as its state: how it ended, silent when its heartbeats stopped while
    /// others went on, else the state its heartbeat says.
    pub fn state_of(&self, row: &LoopRow) -> String {
        let silent_ns = self.newest_beat_ns.saturating_sub(row.last_ns);
        match row.ended {
            Some(how) => how.to_string(),
            None if row.last_ns > 0 && silent_ns > SILENT_AFTER_NS => {
                format!("silent {:.1} s", silent_ns as f64 * 1e-9)
            }
            None => row.state.clone(),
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
                self.newest_beat_ns = self.newest_beat_ns.max(l.last_ns);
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
        self.newest_state_s = v["t"].as_f64().unwrap_or(self.newest_state_s);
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
            Some("supervisor/safe-stop") => {
                self.run_state = message.clone();
                self.finished = true;
            }
            Some("supervisor/phase") if message.starts_with("shutting down") => {
                self.run_state = "shutting down".into();
                self.finished = true;
            }
            _ => {}
        }
        self.on_child_news(&message);
        self.events
            .push_back((v["level"].as_u64().unwrap_or(0), message));
        while self.events.len() > EVENTS_KEPT {
            self.events.pop_front();
        }
    }

    /// A process's end or restart, from the supervisor's words (`controller-proc exited at ...`).
    fn on_child_news(&mut self, message: &str) {
        for p in Process::ALL {
            let Some(rest) = message.strip_prefix(p.binary()) else {
                continue;
            };
            let ended = match () {
                _ if rest.starts_with(" exited at ") => "exited",
                _ if rest.starts_with(" silent for ") && rest.contains("killed as hung") => {
                    "killed as hung"
                }
                _ => continue,
            };
            self.loops.entry(p.name().to_string()).or_default().ended = Some(ended);
        }
        if let Some(p) = (Process::ALL.into_iter())
            .find(|p| message.starts_with(&format!("restarting {} at ", p.binary())))
        {
            self.loops.entry(p.name().to_string()).or_default().ended = Some("restarting");
        }
    }

    /// The live view's own word (a `status` operation): its last one, when it lost the supervisor,
    /// says so.
    pub fn on_control(&mut self, v: &Value) {
        let message = v["message"].as_str().unwrap_or("");
        if v["op"] == "status" && message.contains("lost the supervisor") {
            self.run_state = format!("supervisor lost at {:.1} s", self.newest_state_s);
            self.finished = true;
            self.events
                .push_back((v["level"].as_u64().unwrap_or(0), message.to_string()));
        }
    }

    /// The stream ended: the run over, or, for one whose end was never seen (a recording whose
    /// supervisor was killed), `cut at T s` (T: the newest state's simulated time).
    pub fn end(&mut self) {
        self.ended = true;
        if !self.finished && self.messages > 0 {
            self.run_state = format!("cut at {:.1} s", self.newest_state_s);
        } else if !self.run_state.starts_with("SAFE STOP")
            && !self.run_state.starts_with("supervisor lost")
        {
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

    #[test]
    fn a_stream_that_ends_without_the_runs_end_was_cut() {
        let mut d = Dashboard::new("run.mcap");
        d.on_message("/plant/state", &json!({"mode": "Running", "t": 2.25}));
        d.end();
        assert_eq!(d.run_state, "cut at 2.2 s");
        let mut d = Dashboard::new("run.mcap");
        d.on_message("/plant/state", &json!({"mode": "Running", "t": 2.25}));
        let phase =
            json!({"name": "supervisor/phase", "level": 2, "message": "shutting down: done"});
        d.on_message("/supervisor/events", &phase);
        d.end();
        assert_eq!(d.run_state, "ended");
        let mut d = Dashboard::new("ws://x");
        d.on_message("/plant/state", &json!({"mode": "Running", "t": 3.0}));
        d.on_control(&json!({"op": "status", "level": 2,
                             "message": "the live view lost the supervisor (it is gone)"}));
        d.end();
        assert_eq!(d.run_state, "supervisor lost at 3.0 s");
    }

    #[test]
    fn a_dead_or_silent_loop_is_not_shown_running() {
        let mut d = Dashboard::new("test");
        let beat =
            |k: u64| json!({"state": "Running", "fifo": true, "stamp_ns": k, "iterations": 1});
        let ms = 1_000_000;
        d.on_message("/heartbeats/controller", &beat(100 * ms));
        d.on_message("/heartbeats/estimator", &beat(100 * ms));
        d.on_message("/heartbeats/plant", &beat(500 * ms));
        assert_eq!(d.state_of(&d.loops["controller"]), "Running");
        d.on_message("/heartbeats/plant", &beat(700 * ms));
        assert_eq!(d.state_of(&d.loops["controller"]), "silent 0.6 s");
        let exited = json!({"name": "supervisor/child-exited", "level": 4,
                            "message": "controller-proc exited at 2.000 s: killed by SIGKILL"});
        d.on_message("/supervisor/events", &exited);
        assert_eq!(d.state_of(&d.loops["controller"]), "exited");
        let again = json!({"name": "supervisor/restart", "level": 2,
                           "message": "restarting estimator-proc at 2.100 s afresh"});
        d.on_message("/supervisor/events", &again);
        assert_eq!(d.state_of(&d.loops["estimator"]), "restarting");
        d.on_message("/heartbeats/estimator", &beat(800 * ms));
        assert_eq!(d.state_of(&d.loops["estimator"]), "Running");
    }
}
