//! The fleet's table, pure: every robot and run seen on Zenoh, from the samples under
//! `robot-stack/**` (what the bridges publish: `ipc_types::fleet`). A sample that is not one of
//! ours, or whose payload does not read, is counted as unreadable on its row (or the table's), never
//! a crash. Times are the reader's CLOCK_MONOTONIC, ns.

use std::collections::BTreeMap;

use ipc_types::fleet::{FleetInfo, RunState, Stream};
use serde::Serialize;
use serde_json::Value;

/// A silence of every stream of a run longer than this is a gap (the states alone come at
/// `fleet.rate_hz`, 50 Hz by default; a stall of the machine of tens of ms is none).
pub const GAP_NS: u64 = 250_000_000;

/// One robot's run.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Row {
    pub robot: String,
    pub run: String,
    pub preset: Option<String>,
    pub state: Option<RunState>,
    /// When the newest status came, and its figures.
    #[serde(skip)]
    pub last_status_ns: Option<u64>,
    pub status_age_s: Option<f64>,
    pub rate_hz: Option<f64>,
    pub missed_commands: Option<u64>,
    pub worst_wake_us: Option<f64>,
    /// The newest safe stop: its reason (and process), from the events.
    pub safe_stop: Option<String>,
    /// Silences of the run's streams over [`GAP_NS`] while it ran (a bridge restarted, a stalled
    /// link): (when it began, s after the first sample; how long, s).
    pub gaps: Vec<(f64, f64)>,
    #[serde(skip)]
    first_ns: Option<u64>,
    #[serde(skip)]
    last_ns: Option<u64>,
    /// Bridge processes seen (a new pid: a restarted bridge).
    pub bridge_pids: Vec<u32>,
    /// Samples of this run that did not read.
    pub unreadable: u64,
    /// The delays from a status leaving the supervisor to its arrival here, us (meaningful on one
    /// machine: the stamp is the supervisor's CLOCK_MONOTONIC).
    #[serde(skip)]
    pub status_delays_us: Vec<f64>,
    pub report: bool,
    /// Whether it was heard over an authenticated session (mutual TLS, access control: Zenoh let
    /// only this robot say it). False: any local user (or anyone, past loopback) could have.
    pub authenticated: bool,
}

/// Every row, by robot and run.
#[derive(Clone, Debug, Default)]
pub struct Fleet {
    pub rows: BTreeMap<(String, String), Row>,
    /// Samples under `robot-stack/**` whose key is not one of ours.
    pub foreign: u64,
    /// Whether the session it is read over is authenticated (each row says so too).
    pub authenticated: bool,
}

/// What one status message carries that the table shows.
fn status_figures(v: &Value) -> Option<(f64, u64, f64)> {
    Some((
        v.get("rate_hz")?.as_f64()?,
        v.get("missed_commands")?.as_u64()?,
        v.get("worst_wake_us")?.as_f64()?,
    ))
}

impl Fleet {
    /// An empty table, read over a session that is `authenticated` or not.
    pub fn new(authenticated: bool) -> Fleet {
        Fleet {
            authenticated,
            ..Fleet::default()
        }
    }

    /// One sample on `key`, arrived at `now_ns`; `stamp_ns`: its attachment (a status's send time).
    pub fn on_sample(&mut self, key: &str, payload: &[u8], stamp_ns: Option<u64>, now_ns: u64) {
        let Some((robot, run, stream)) = ipc_types::fleet::parse_stream_key(key) else {
            self.foreign += 1;
            return;
        };
        let row = self
            .rows
            .entry((robot.to_string(), run.to_string()))
            .or_insert_with(|| Row {
                robot: robot.into(),
                run: run.into(),
                authenticated: self.authenticated,
                ..Row::default()
            });
        row.heard(now_ns);
        if row.take(stream, payload, stamp_ns, now_ns).is_none() {
            row.unreadable += 1;
        }
    }

    /// The ages of the newest status, as of `now_ns`.
    pub fn age(&mut self, now_ns: u64) {
        for r in self.rows.values_mut() {
            r.status_age_s = r
                .last_status_ns
                .map(|t| now_ns.saturating_sub(t) as f64 / 1e9);
        }
    }
}

impl Row {
    /// A sample of the run at `now`: a silence before it over [`GAP_NS`], while the run was not
    /// over, is a gap.
    fn heard(&mut self, now: u64) {
        let first = *self.first_ns.get_or_insert(now);
        if let Some(last) = self.last_ns
            && now.saturating_sub(last) > GAP_NS
            && self.state != Some(RunState::Ended)
        {
            let at = last.saturating_sub(first) as f64 / 1e9;
            self.gaps.push((at, (now - last) as f64 / 1e9));
        }
        self.last_ns = Some(now.max(self.last_ns.unwrap_or(0)));
    }

    /// Files a sample of `stream`; None when its payload does not read as that stream's.
    fn take(&mut self, stream: Stream, payload: &[u8], stamp: Option<u64>, now: u64) -> Option<()> {
        match stream {
            Stream::Info => {
                let i: FleetInfo = serde_json::from_slice(payload).ok()?;
                (i.robot == self.robot && i.run == self.run).then_some(())?;
                self.preset = Some(i.preset);
                self.state = Some(i.state);
                if i.safe_stop.is_some() {
                    self.safe_stop = i.safe_stop;
                }
                self.report = i.report;
                if self.bridge_pids.last() != Some(&i.bridge_pid) {
                    self.bridge_pids.push(i.bridge_pid);
                }
            }
            Stream::Status => {
                let v: Value = serde_json::from_slice(payload).ok()?;
                let (rate, missed, worst) = status_figures(&v)?;
                (self.rate_hz, self.missed_commands, self.worst_wake_us) =
                    (Some(rate), Some(missed), Some(worst));
                self.last_status_ns = Some(now);
                if let Some(s) = stamp {
                    self.status_delays_us
                        .push(now.saturating_sub(s) as f64 / 1e3);
                }
            }
            Stream::Event => {
                let v: Value = serde_json::from_slice(payload).ok()?;
                let kind = v.get("kind")?.as_str()?;
                if kind == "safe-stop" {
                    let reason = v.get("reason")?.as_str()?;
                    let of = v.get("process").and_then(Value::as_str);
                    self.safe_stop = Some(match of {
                        Some(p) => format!("{reason} ({p})"),
                        None => reason.to_string(),
                    });
                }
            }
            // Read to be judged readable; the table shows none of their figures.
            Stream::State | Stream::Command | Stream::Profile | Stream::Heartbeat(_) => {
                let v: Value = serde_json::from_slice(payload).ok()?;
                v.is_object().then_some(())?;
            }
        }
        Some(())
    }

    /// The state column: what the bridge says, or "unknown" before its first info.
    pub fn state_name(&self) -> &'static str {
        self.state.map_or("unknown", RunState::name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::fleet::stream_key;

    const S: u64 = 1_000_000_000;

    fn info(robot: &str, run: &str, state: RunState, pid: u32) -> Vec<u8> {
        serde_json::to_vec(&FleetInfo {
            robot: robot.into(),
            run: run.into(),
            preset: "default".into(),
            state,
            host: "h".into(),
            bridge_pid: pid,
            seq: 0,
            report: false,
            safe_stop: None,
            reached_s: Some(0.1),
            open_tries: 1,
        })
        .unwrap()
    }

    #[test]
    fn two_robots_their_states_and_a_safe_stop_with_its_reason() {
        let mut f = Fleet::default();
        f.on_sample(
            &stream_key("a", "r1", Stream::Info),
            &info("a", "r1", RunState::Armed, 1),
            None,
            0,
        );
        f.on_sample(
            &stream_key("b", "r2", Stream::Info),
            &info("b", "r2", RunState::SafeStopped, 2),
            None,
            0,
        );
        let ev = br#"{"kind":"safe-stop","reason":"ChildDied","process":"controller","text":"x"}"#;
        f.on_sample(&stream_key("b", "r2", Stream::Event), ev, None, S);
        let st = br#"{"rate_hz":1000,"missed_commands":3,"worst_wake_us":41.5}"#;
        f.on_sample(
            &stream_key("a", "r1", Stream::Status),
            st,
            Some(S - 2000),
            S,
        );
        let a = &f.rows[&("a".into(), "r1".into())];
        assert_eq!(
            (a.state_name(), a.rate_hz, a.missed_commands),
            ("armed", Some(1000.0), Some(3))
        );
        assert_eq!(a.status_delays_us, [2.0]);
        let b = &f.rows[&("b".into(), "r2".into())];
        assert_eq!(b.safe_stop.as_deref(), Some("ChildDied (controller)"));
        assert_eq!(b.state_name(), "safe-stopped");
    }

    #[test]
    fn garbage_is_counted_unreadable_and_nothing_else_changes() {
        let mut f = Fleet::default();
        let key = stream_key("a", "r1", Stream::Status);
        for junk in [
            &b"\xff\xfe"[..],
            b"{}",
            b"[1,2]",
            b"{\"rate_hz\":\"fast\"}",
            b"",
        ] {
            f.on_sample(&key, junk, None, 0);
        }
        f.on_sample(&stream_key("a", "r1", Stream::Info), b"null", None, 0);
        f.on_sample("robot-stack/a/r1/nonsense", b"{}", None, 0);
        f.on_sample("robot-stack/a/r1/heartbeat/nobody", b"{}", None, 0);
        let a = &f.rows[&("a".into(), "r1".into())];
        assert_eq!((a.unreadable, a.rate_hz, a.state), (6, None, None));
        assert_eq!(f.foreign, 2);
    }

    #[test]
    fn a_silence_of_the_run_is_a_gap_and_a_new_bridge_pid_is_seen() {
        let mut f = Fleet::default();
        let st = br#"{"rate_hz":1000,"missed_commands":0,"worst_wake_us":10}"#;
        let key = stream_key("a", "r1", Stream::Status);
        for t in [0, 1, 2, 6, 7] {
            f.on_sample(&key, st, None, t * S);
        }
        // States every 20 ms: no gap among them.
        for i in 0..50 {
            f.on_sample(
                &stream_key("a", "r1", Stream::State),
                b"{}",
                None,
                7 * S + i * S / 50,
            );
        }
        f.on_sample(
            &stream_key("a", "r1", Stream::Info),
            &info("a", "r1", RunState::Armed, 10),
            None,
            0,
        );
        f.on_sample(
            &stream_key("a", "r1", Stream::Info),
            &info("a", "r1", RunState::Armed, 11),
            None,
            6 * S,
        );
        let a = &f.rows[&("a".into(), "r1".into())];
        assert_eq!(a.gaps, [(0.0, 1.0), (1.0, 1.0), (2.0, 4.0), (6.0, 1.0)]);
        assert_eq!(a.bridge_pids, [10, 11]);
    }
}
