//! The Zenoh side of the bridge, on a thread of its own (ordinary priority, like the whole
//! process): the session, a publisher per stream of the run, and the queryables of the run's
//! config, its report.json and its runs. It takes what the loop hands it from a bounded queue and
//! publishes it with Zenoh's default congestion control for puts (drop, never block), and sends the
//! bridge's `FleetInfo` once a second and at every change of the run's state.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, sync_channel};
use std::time::Duration;

use ipc_types::fleet::{self, FleetInfo, Query, RunEntry, RunState, Stream};
use ipc_types::{
    ControlCommand, Heartbeat, ImpedanceProfile, PerProcess, PlantState, Process, RunId,
    SupervisorJson,
};
use robot_config::Config;
use zenoh::Wait as _;

/// What the loop hands the Zenoh thread.
pub(crate) enum Out {
    /// The run's state changed.
    State(RunState),
    Plant(PlantState),
    Command(ControlCommand),
    Profile(ImpedanceProfile),
    Heartbeat(Process, Heartbeat),
    Status(SupervisorJson),
    Event(SupervisorJson),
    /// The bridge ends: the thread closes the session and returns.
    Close,
}

/// How many messages the queue holds (about 1 s of what the gates pass at the default rate).
const QUEUE: usize = 128;

/// Why the bridge could not reach Zenoh.
#[derive(Debug, thiserror::Error)]
pub(crate) enum LinkError {
    #[error("fleet.zenoh_config {path}: {cause}")]
    ReadConfig {
        path: String,
        #[source]
        cause: std::io::Error,
    },
    #[error("Zenoh config: {0}")]
    Config(String),
    #[error("opening the Zenoh session: {0}")]
    Open(String),
    #[error("declaring {what} on Zenoh: {cause}")]
    Declare { what: String, cause: String },
    #[error("starting the Zenoh thread: {0}")]
    Thread(#[source] std::io::Error),
}

/// The running Zenoh thread.
pub(crate) struct Link {
    thread: std::thread::JoinHandle<()>,
}

/// What the queryables read, shared with Zenoh's threads.
struct Shared {
    robot: String,
    run: String,
    config_text: String,
    report: PathBuf,
    state: AtomicU8,
    report_written: AtomicBool,
}

/// The safe stop an event line tells of (`kind` "safe-stop"): its reason and process.
fn safe_stop_of(line: &str) -> Option<String> {
    let v: serde_json::Value = serde_json::from_str(line).ok()?;
    (v.get("kind")?.as_str()? == "safe-stop").then_some(())?;
    let reason = v.get("reason")?.as_str()?;
    Some(match v.get("process").and_then(serde_json::Value::as_str) {
        Some(p) => format!("{reason} ({p})"),
        None => reason.to_string(),
    })
}

impl Shared {
    fn state(&self) -> RunState {
        match self.state.load(Ordering::Relaxed) {
            0 => RunState::Starting,
            1 => RunState::Armed,
            2 => RunState::SafeStopped,
            _ => RunState::Ended,
        }
    }
    fn set_state(&self, s: RunState) {
        self.state.store(s as u8, Ordering::Relaxed);
    }
    /// Whether report.json is there (a file of its own: a symlink or a directory is not).
    fn check_report(&self) -> bool {
        let there = std::fs::symlink_metadata(&self.report).is_ok_and(|m| m.file_type().is_file());
        self.report_written.store(there, Ordering::Relaxed);
        there
    }
}

impl Link {
    /// Opens the session and declares everything (an error here is the bridge's start-up error: the
    /// supervisor restarts it within its budget), then starts the thread.
    pub(crate) fn start(
        cfg: &Config,
        run: &RunId,
        args: &rt::child::ChildArgs,
    ) -> Result<(Link, SyncSender<Out>), LinkError> {
        let zcfg = zenoh_config(cfg)?;
        let session = zenoh::open(zcfg)
            .wait()
            .map_err(|e| LinkError::Open(e.to_string()))?;
        let config_text = match &args.config {
            Some(p) => robot_config::untrusted::read_text(p, robot_config::untrusted::CONFIG_LIMIT)
                .unwrap_or_default(),
            None => cfg.to_toml(),
        };
        let report_dir = args
            .report_dir
            .clone()
            .unwrap_or_else(|| PathBuf::from("."));
        let shared = Arc::new(Shared {
            robot: cfg.fleet.robot_name(),
            run: run.to_string(),
            config_text,
            report: report_dir.join("report.json"),
            state: AtomicU8::new(RunState::Starting as u8),
            report_written: AtomicBool::new(false),
        });
        let pubs = Publishers::declare(&session, &shared)?;
        let queryables = declare_queryables(&session, &shared)?;
        let listen = cfg.fleet.listen.clone();
        rt::say!(
            "bridge-proc: on Zenoh as robot '{}', run {} ({} mode, listening on {})",
            shared.robot,
            shared.run,
            cfg.fleet.mode.name(),
            if listen.is_empty() {
                robot_config::FLEET_DEFAULT_LISTEN.to_string()
            } else {
                listen.join(", ")
            }
        );
        let (tx, rx) = sync_channel(QUEUE);
        let info = Info {
            preset: cfg.preset.to_string(),
            host: host_name(),
            seq: 0,
            safe_stop: None,
        };
        let thread = std::thread::Builder::new()
            .name("zenoh-link".into())
            .spawn(move || {
                forward(rx, &pubs, &shared, info);
                drop((pubs, queryables));
                let _ = session.close().wait();
            })
            .map_err(LinkError::Thread)?;
        Ok((Link { thread }, tx))
    }

    /// Ends the thread (after what is queued) and waits for it.
    pub(crate) fn close(self, out: &SyncSender<Out>) {
        let _ = out.send(Out::Close);
        let _ = self.thread.join();
    }
}

fn host_name() -> String {
    rustix::system::uname()
        .nodename()
        .to_string_lossy()
        .into_owned()
}

/// The session's config: the user's Zenoh file if any (read as the stack's config is: no symlink,
/// bounded), with the `[fleet]` fields over it. Without a file, multicast scouting is off: the
/// bridge talks to the endpoints it is given and to the peers they tell it of, nothing else.
fn zenoh_config(cfg: &Config) -> Result<zenoh::Config, LinkError> {
    let f = &cfg.fleet;
    let mut z = match &f.zenoh_config {
        Some(p) => {
            let text = robot_config::untrusted::read_text(p, robot_config::untrusted::CONFIG_LIMIT)
                .map_err(|cause| LinkError::ReadConfig {
                    path: p.display().to_string(),
                    cause,
                })?;
            zenoh::Config::from_json5(&text).map_err(|e| LinkError::Config(e.to_string()))?
        }
        None => zenoh::Config::default(),
    };
    let set = |z: &mut zenoh::Config, key: &str, v: String| {
        z.insert_json5(key, &v)
            .map_err(|e| LinkError::Config(format!("{key}: {e}")))
    };
    let list = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    set(&mut z, "mode", format!("\"{}\"", f.mode.name()))?;
    if !f.listen.is_empty() || f.zenoh_config.is_none() {
        let listen = if f.listen.is_empty() {
            vec![robot_config::FLEET_DEFAULT_LISTEN.to_string()]
        } else {
            f.listen.clone()
        };
        set(&mut z, "listen/endpoints", list(&listen))?;
    }
    if !f.connect.is_empty() {
        set(&mut z, "connect/endpoints", list(&f.connect))?;
    }
    if f.zenoh_config.is_none() {
        set(&mut z, "scouting/multicast/enabled", "false".into())?;
    }
    Ok(z)
}

/// One publisher per stream of the run.
struct Publishers {
    info: zenoh::pubsub::Publisher<'static>,
    state: zenoh::pubsub::Publisher<'static>,
    command: zenoh::pubsub::Publisher<'static>,
    profile: zenoh::pubsub::Publisher<'static>,
    status: zenoh::pubsub::Publisher<'static>,
    event: zenoh::pubsub::Publisher<'static>,
    heartbeat: PerProcess<zenoh::pubsub::Publisher<'static>>,
}

impl Publishers {
    fn declare(session: &zenoh::Session, sh: &Shared) -> Result<Publishers, LinkError> {
        let one = |s: Stream| {
            let key = fleet::stream_key(&sh.robot, &sh.run, s);
            session
                .declare_publisher(key.clone())
                .wait()
                .map_err(|e| LinkError::Declare {
                    what: key,
                    cause: e.to_string(),
                })
        };
        Ok(Publishers {
            info: one(Stream::Info)?,
            state: one(Stream::State)?,
            command: one(Stream::Command)?,
            profile: one(Stream::Profile)?,
            status: one(Stream::Status)?,
            event: one(Stream::Event)?,
            heartbeat: PerProcess::try_from_fn(|p| one(Stream::Heartbeat(p)))?,
        })
    }
}

/// The queryables of the run's config and report, and of the robot's runs.
fn declare_queryables(
    session: &zenoh::Session,
    sh: &Arc<Shared>,
) -> Result<Vec<zenoh::query::Queryable<()>>, LinkError> {
    let declare = |key: String, answer: fn(&Shared) -> Result<Vec<u8>, String>| {
        let sh = sh.clone();
        session
            .declare_queryable(key.clone())
            .callback(move |q| {
                let k = q.key_expr().clone();
                let _ = match answer(&sh) {
                    Ok(bytes) => q.reply(k, bytes).wait(),
                    Err(why) => q.reply_err(why).wait(),
                };
            })
            .wait()
            .map_err(|e| LinkError::Declare {
                what: key,
                cause: e.to_string(),
            })
    };
    Ok(vec![
        declare(fleet::query_key(&sh.robot, &sh.run, Query::Config), |sh| {
            Ok(sh.config_text.clone().into_bytes())
        })?,
        declare(fleet::query_key(&sh.robot, &sh.run, Query::Report), |sh| {
            read_report(&sh.report)
        })?,
        declare(fleet::runs_key(&sh.robot), |sh| {
            let runs = [RunEntry {
                run: sh.run.clone(),
                state: sh.state(),
                report: sh.check_report(),
            }];
            serde_json::to_vec(&runs).map_err(|e| e.to_string())
        })?,
    ])
}

/// report.json as written, byte for byte (no symlink followed, bounded), or why not.
fn read_report(path: &Path) -> Result<Vec<u8>, String> {
    robot_config::untrusted::read_bytes(path, robot_config::untrusted::REPORT_LIMIT).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            "report.json is not written yet: the run has not ended".to_string()
        } else {
            format!("report.json: {e}")
        }
    })
}

/// What the info message carries besides the shared state.
struct Info {
    preset: String,
    host: String,
    seq: u64,
    safe_stop: Option<String>,
}

/// Publishes what the loop hands over until it closes, and the info once a second.
fn forward(rx: Receiver<Out>, pubs: &Publishers, sh: &Shared, mut info: Info) {
    let mut next_info = std::time::Instant::now();
    loop {
        let now = std::time::Instant::now();
        if now >= next_info {
            sh.check_report();
            send_info(pubs, sh, &mut info);
            next_info = now + Duration::from_secs(1);
        }
        match rx.recv_timeout(next_info.saturating_duration_since(now)) {
            Ok(Out::Close) | Err(RecvTimeoutError::Disconnected) => {
                sh.check_report();
                send_info(pubs, sh, &mut info);
                return;
            }
            Ok(Out::State(s)) => {
                sh.set_state(s);
                send_info(pubs, sh, &mut info);
            }
            Ok(Out::Event(e)) => {
                if let Some(stop) = e.json().and_then(safe_stop_of) {
                    info.safe_stop = Some(stop);
                }
                publish(pubs, Out::Event(e));
                send_info(pubs, sh, &mut info);
            }
            Ok(m) => publish(pubs, m),
            Err(RecvTimeoutError::Timeout) => {}
        }
    }
}

fn send_info(pubs: &Publishers, sh: &Shared, info: &mut Info) {
    let m = FleetInfo {
        robot: sh.robot.clone(),
        run: sh.run.clone(),
        preset: info.preset.clone(),
        state: sh.state(),
        host: info.host.clone(),
        bridge_pid: std::process::id(),
        seq: info.seq,
        report: sh.report_written.load(Ordering::Relaxed),
        safe_stop: info.safe_stop.clone(),
    };
    info.seq += 1;
    if let Ok(bytes) = serde_json::to_vec(&m) {
        let _ = pubs.info.put(bytes).wait();
    }
}

/// One message to its stream, as JSON (the supervisor's texts as they are).
fn publish(pubs: &Publishers, m: Out) {
    let _ = match m {
        Out::Plant(s) => pubs.state.put(json(&s)).wait(),
        Out::Command(c) => pubs.command.put(json(&c)).wait(),
        Out::Profile(p) => pubs.profile.put(json(&p)).wait(),
        Out::Heartbeat(p, h) => pubs.heartbeat[p].put(json(&h)).wait(),
        Out::Status(s) => match s.json() {
            Some(text) => pubs
                .status
                .put(text.as_bytes().to_vec())
                .attachment(s.stamp_ns.to_le_bytes().to_vec())
                .wait(),
            None => Ok(()),
        },
        Out::Event(e) => match e.json() {
            Some(text) => pubs.event.put(text.as_bytes().to_vec()).wait(),
            None => Ok(()),
        },
        Out::State(_) | Out::Close => Ok(()),
    };
}

fn json<T: serde::Serialize>(v: &T) -> Vec<u8> {
    serde_json::to_vec(v).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_documented_zenoh_file_is_one_zenoh_reads_and_the_fleet_fields_go_over_it() {
        let file =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/fleet-zenoh.json5");
        let mut cfg = robot_config::Config::default();
        cfg.fleet.zenoh_config = Some(file.canonicalize().unwrap());
        cfg.fleet.connect = vec!["tls/10.0.0.2:7447".into()];
        let z = super::zenoh_config(&cfg).unwrap_or_else(|e| panic!("{e}"));
        let json = |k: &str| z.get_json(k).unwrap();
        assert!(json("access_control/enabled").contains("true"));
        assert!(json("listen/endpoints").contains("tls/0.0.0.0:7447"));
        assert!(json("connect/endpoints").contains("tls/10.0.0.2:7447"));
    }

    #[test]
    fn without_a_file_it_listens_on_loopback_and_scouts_no_multicast() {
        let z = super::zenoh_config(&robot_config::Config::default()).unwrap();
        assert!(
            z.get_json("listen/endpoints")
                .unwrap()
                .contains("tcp/127.0.0.1:7447")
        );
        assert_eq!(z.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert!(z.get_json("mode").unwrap().contains("peer"));
    }

    #[test]
    fn a_safe_stop_event_names_its_reason_and_process() {
        let line = r#"{"kind":"safe-stop","reason":"ControllerDied","process":"controller"}"#;
        assert_eq!(
            super::safe_stop_of(line).as_deref(),
            Some("ControllerDied (controller)")
        );
        assert_eq!(super::safe_stop_of(r#"{"kind":"phase","text":"x"}"#), None);
        assert_eq!(super::safe_stop_of("not json"), None);
    }
}
