//! The Zenoh side of the bridge, on a thread of its own (ordinary priority, like the whole
//! process): the session, a publisher per stream of the run, and the queryables of the run's
//! config, its report.json and its runs. It takes what the loop hands it from a bounded queue and
//! publishes it with Zenoh's default congestion control for puts (drop, never block), and sends the
//! bridge's `FleetInfo` once a second and at every change of the run's state.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, sync_channel};
use std::time::{Duration, Instant};

use ipc_types::fleet::{self, FleetInfo, Query, RunEntry, RunState, Stream};
use ipc_types::{
    ControlCommand, Heartbeat, ImpedanceProfile, PerProcess, PlantState, Process, RunId,
    SupervisorJson,
};
use robot_config::Config;
use zenoh::Wait as _;
use zenoh::bytes::Encoding;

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
    #[error(transparent)]
    Insecure(#[from] robot_config::fleet_security::SecurityError),
    #[error("Zenoh config {key}: {cause}")]
    Config { key: String, cause: String },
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

/// The first and the longest wait between two tries at opening the session.
const RETRY_FIRST: Duration = Duration::from_millis(250);
const RETRY_MAX: Duration = Duration::from_secs(8);

impl Link {
    /// Builds the session's config (an error here, an insecure fleet among them, is the bridge's
    /// start-up error), then starts the thread, which opens the session, retrying with back-off
    /// for the run's whole length, and declares everything.
    pub(crate) fn start(
        cfg: &Config,
        run: &RunId,
        args: &rt::child::ChildArgs,
    ) -> Result<(Link, SyncSender<Out>), LinkError> {
        let (zcfg, transport) = zenoh_config(cfg)?;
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
        rt::say!(
            "bridge-proc: on Zenoh as robot '{}', run {} ({} mode, {}, listening on {}{})",
            shared.robot,
            shared.run,
            cfg.fleet.mode.name(),
            if transport.authenticated {
                "mutual TLS and access control"
            } else {
                "not authenticated: any local user can read and forge it"
            },
            transport.listen.join(", "),
            if transport.connect.is_empty() {
                String::new()
            } else {
                format!(", connecting to {}", transport.connect.join(", "))
            }
        );
        let (tx, rx) = sync_channel(QUEUE);
        let mut info = Info {
            preset: cfg.preset.to_string(),
            host: host_name(),
            seq: 0,
            safe_stop: None,
            started: Instant::now(),
            reached_s: None,
            open_tries: 0,
        };
        let thread = std::thread::Builder::new()
            .name("zenoh-link".into())
            .spawn(move || {
                let Some(session) = open_with_backoff(&zcfg, &rx, &shared, &mut info) else {
                    return;
                };
                match declare(&session, &shared) {
                    Ok((pubs, queryables)) => {
                        forward(rx, &session, &pubs, &shared, info);
                        drop((pubs, queryables));
                    }
                    Err(e) => rt::say!("bridge-proc: error: {e}; nothing goes to Zenoh"),
                }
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

/// The session, opened as soon as Zenoh lets it (a client whose router is not up yet fails to
/// open): tried again after 0.25 s, then twice as long each time up to 8 s, until the bridge
/// closes. Meanwhile what the loop hands over is dropped but the run's state and safe stop.
fn open_with_backoff(
    zcfg: &zenoh::Config,
    rx: &Receiver<Out>,
    sh: &Shared,
    info: &mut Info,
) -> Option<zenoh::Session> {
    let mut wait = RETRY_FIRST;
    loop {
        info.open_tries += 1;
        match zenoh::open(zcfg.clone()).wait() {
            Ok(s) => {
                if info.open_tries > 1 {
                    rt::say!(
                        "bridge-proc: Zenoh session opened at try {}, {:.1} s after start",
                        info.open_tries,
                        info.started.elapsed().as_secs_f64()
                    );
                }
                return Some(s);
            }
            Err(e) if info.open_tries == 1 => rt::say!(
                "bridge-proc: warning: opening the Zenoh session: {e}; trying again with \
                 back-off ({} s to {} s) for the run's whole length",
                RETRY_FIRST.as_secs_f64(),
                RETRY_MAX.as_secs()
            ),
            Err(_) => {}
        }
        let until = Instant::now() + wait;
        loop {
            match rx.recv_timeout(until.saturating_duration_since(Instant::now())) {
                Ok(Out::Close) | Err(RecvTimeoutError::Disconnected) => return None,
                Ok(Out::State(s)) => sh.set_state(s),
                Ok(Out::Event(e)) => {
                    if let Some(stop) = e.json().and_then(safe_stop_of) {
                        info.safe_stop = Some(stop);
                    }
                }
                Ok(_) => {}
                Err(RecvTimeoutError::Timeout) => break,
            }
        }
        wait = (wait * 2).min(RETRY_MAX);
    }
}

fn host_name() -> String {
    rustix::system::uname()
        .nodename()
        .to_string_lossy()
        .into_owned()
}

/// The session's config: the user's Zenoh file if any (read as the stack's config is: no symlink,
/// bounded), with the `[fleet]` fields over it, judged by `robot_config::fleet_security` (past
/// loopback: mutual TLS and access control, or refused). Without a file, multicast scouting is
/// off: the bridge talks to the endpoints it is given and to the peers they tell it of, nothing
/// else. An authenticated session opens TLS links only (gossip cannot lead it to a plain one).
/// Every sample is stamped from the session's clock (`timestamping`).
fn zenoh_config(
    cfg: &Config,
) -> Result<(zenoh::Config, robot_config::fleet_security::Transport), LinkError> {
    let f = &cfg.fleet;
    let text = match &f.zenoh_config {
        Some(p) => Some(
            robot_config::untrusted::read_text(p, robot_config::untrusted::CONFIG_LIMIT).map_err(
                |cause| LinkError::ReadConfig {
                    path: p.display().to_string(),
                    cause,
                },
            )?,
        ),
        None => None,
    };
    let transport = robot_config::fleet_security::transport(f, text.as_deref())?;
    let mut z = match &text {
        Some(t) => zenoh::Config::from_json5(t).map_err(|e| LinkError::Config {
            key: "(the file)".into(),
            cause: e.to_string(),
        })?,
        None => zenoh::Config::default(),
    };
    let set = |z: &mut zenoh::Config, key: &str, v: String| {
        z.insert_json5(key, &v).map_err(|e| LinkError::Config {
            key: key.into(),
            cause: e.to_string(),
        })
    };
    let list = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    set(&mut z, "mode", format!("\"{}\"", f.mode.name()))?;
    set(&mut z, "listen/endpoints", list(&transport.listen))?;
    set(&mut z, "connect/endpoints", list(&transport.connect))?;
    set(&mut z, "timestamping/enabled", "true".into())?;
    if transport.authenticated {
        set(&mut z, "transport/link/protocols", r#"["tls"]"#.into())?;
    }
    if f.zenoh_config.is_none() {
        set(&mut z, "scouting/multicast/enabled", "false".into())?;
    }
    Ok((z, transport))
}

/// One publisher per stream of the run, each declaring its encoding.
struct Publishers {
    info: zenoh::pubsub::Publisher<'static>,
    state: zenoh::pubsub::Publisher<'static>,
    command: zenoh::pubsub::Publisher<'static>,
    profile: zenoh::pubsub::Publisher<'static>,
    status: zenoh::pubsub::Publisher<'static>,
    event: zenoh::pubsub::Publisher<'static>,
    heartbeat: PerProcess<Option<zenoh::pubsub::Publisher<'static>>>,
}

impl Publishers {
    fn declare(session: &zenoh::Session, sh: &Shared) -> Result<Publishers, LinkError> {
        let one = |s: Stream| {
            let key = fleet::stream_key(&sh.robot, &sh.run, s);
            session
                .declare_publisher(key.clone())
                .encoding(Encoding::from(s.encoding()))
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
            heartbeat: PerProcess::try_from_fn(|p| match p {
                Process::Bridge => Ok(None),
                p => one(Stream::Heartbeat(p)).map(Some),
            })?,
        })
    }

    /// The keys declared (for the test that holds docs/ZENOH.md to them).
    #[cfg(test)]
    fn keys(&self) -> Vec<String> {
        let mut k: Vec<String> = [
            &self.info,
            &self.state,
            &self.command,
            &self.profile,
            &self.status,
            &self.event,
        ]
        .into_iter()
        .chain(self.heartbeat.iter().filter_map(|(_, p)| p.as_ref()))
        .map(|p| p.key_expr().to_string())
        .collect();
        k.sort();
        k
    }
}

type Queryables = Vec<(String, zenoh::query::Queryable<()>)>;

/// The publishers and the queryables.
fn declare(
    session: &zenoh::Session,
    sh: &Arc<Shared>,
) -> Result<(Publishers, Queryables), LinkError> {
    Ok((
        Publishers::declare(session, sh)?,
        declare_queryables(session, sh)?,
    ))
}

/// An answer: its bytes and encoding, or why there is none.
type Answer = Result<(Vec<u8>, &'static str), String>;

/// The queryables of the run's config and report, and of the robot's runs. Each answers under
/// its own key (so a wildcard query gets every run's answer, each saying whose it is), with its
/// encoding and a timestamp.
fn declare_queryables(session: &zenoh::Session, sh: &Arc<Shared>) -> Result<Queryables, LinkError> {
    let declare = |key: String, answer: fn(&Shared) -> Answer| {
        let sh = sh.clone();
        let own = key.clone();
        let clock = session.clone();
        session
            .declare_queryable(key.clone())
            .callback(move |q| {
                let _ = match answer(&sh) {
                    Ok((bytes, enc)) => q
                        .reply(own.clone(), bytes)
                        .encoding(Encoding::from(enc))
                        .timestamp(clock.new_timestamp())
                        .wait(),
                    Err(why) => q.reply_err(why).wait(),
                };
            })
            .wait()
            .map(|q| (key.clone(), q))
            .map_err(|e| LinkError::Declare {
                what: key,
                cause: e.to_string(),
            })
    };
    Ok(vec![
        declare(fleet::query_key(&sh.robot, &sh.run, Query::Config), |sh| {
            Ok((
                sh.config_text.clone().into_bytes(),
                Query::Config.encoding(),
            ))
        })?,
        declare(fleet::query_key(&sh.robot, &sh.run, Query::Report), |sh| {
            read_report(&sh.report).map(|b| (b, Query::Report.encoding()))
        })?,
        declare(fleet::runs_key(&sh.robot), |sh| {
            let runs = [RunEntry {
                run: sh.run.clone(),
                state: sh.state(),
                report: sh.check_report(),
            }];
            serde_json::to_vec(&runs)
                .map(|b| (b, fleet::JSON))
                .map_err(|e| e.to_string())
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
    /// When the bridge started its link.
    started: Instant,
    /// When it first had a peer or a router, s after `started`.
    reached_s: Option<f64>,
    open_tries: u32,
}

/// Whether the session has another Zenoh node to talk to.
fn reached(session: &zenoh::Session) -> bool {
    let i = session.info();
    i.peers_zid().wait().next().is_some() || i.routers_zid().wait().next().is_some()
}

/// Publishes what the loop hands over until it closes, and the info once a second.
fn forward(
    rx: Receiver<Out>,
    session: &zenoh::Session,
    pubs: &Publishers,
    sh: &Shared,
    mut info: Info,
) {
    let mut next_info = Instant::now();
    loop {
        let now = Instant::now();
        if now >= next_info {
            if info.reached_s.is_none() && reached(session) {
                let at = info.started.elapsed().as_secs_f64();
                info.reached_s = Some(at);
                rt::say!("bridge-proc: reached Zenoh (a peer or a router) {at:.1} s after start");
            }
            sh.check_report();
            send_info(session, pubs, sh, &mut info);
            next_info = now + Duration::from_secs(1);
        }
        match rx.recv_timeout(next_info.saturating_duration_since(now)) {
            Ok(Out::Close) | Err(RecvTimeoutError::Disconnected) => {
                sh.check_report();
                send_info(session, pubs, sh, &mut info);
                return;
            }
            Ok(Out::State(s)) => {
                sh.set_state(s);
                send_info(session, pubs, sh, &mut info);
            }
            Ok(Out::Event(e)) => {
                if let Some(stop) = e.json().and_then(safe_stop_of) {
                    info.safe_stop = Some(stop);
                }
                publish(session, pubs, Out::Event(e));
                send_info(session, pubs, sh, &mut info);
            }
            Ok(m) => publish(session, pubs, m),
            Err(RecvTimeoutError::Timeout) => {}
        }
    }
}

fn send_info(session: &zenoh::Session, pubs: &Publishers, sh: &Shared, info: &mut Info) {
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
        reached_s: info.reached_s,
        open_tries: info.open_tries,
    };
    info.seq += 1;
    if let Ok(bytes) = serde_json::to_vec(&m) {
        let _ = pubs
            .info
            .put(bytes)
            .timestamp(session.new_timestamp())
            .wait();
    }
}

/// One message to its stream, as JSON (the supervisor's texts as they are), stamped.
fn publish(session: &zenoh::Session, pubs: &Publishers, m: Out) {
    let (p, bytes, stamp) = match m {
        Out::Plant(s) => (&pubs.state, json(&s), None),
        Out::Command(c) => (&pubs.command, json(&c), None),
        Out::Profile(p) => (&pubs.profile, json(&p), None),
        Out::Heartbeat(p, h) => match &pubs.heartbeat[p] {
            Some(hb) => (hb, json(&h), None),
            None => return,
        },
        Out::Status(s) => match s.json() {
            Some(text) => (&pubs.status, text.as_bytes().to_vec(), Some(s.stamp_ns)),
            None => return,
        },
        Out::Event(e) => match e.json() {
            Some(text) => (&pubs.event, text.as_bytes().to_vec(), None),
            None => return,
        },
        Out::State(_) | Out::Close => return,
    };
    let put = p.put(bytes).timestamp(session.new_timestamp());
    let _ = match stamp {
        Some(ns) => put.attachment(ns.to_le_bytes().to_vec()).wait(),
        None => put.wait(),
    };
}

fn json<T: serde::Serialize>(v: &T) -> Vec<u8> {
    serde_json::to_vec(v).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The rows of a table of docs/ZENOH.md: (key, encoding), the key's first column.
    fn documented(md: &str, heading: &str) -> Vec<(String, String)> {
        let section = md.split(heading).nth(1).unwrap_or("");
        let section = section.split("\n## ").next().unwrap_or("");
        let mut rows: Vec<(String, String)> = section
            .lines()
            .filter(|l| l.starts_with("| `robot-stack/"))
            .map(|l| {
                let cells: Vec<&str> = l.split(" | ").collect();
                let key = cells[0]
                    .trim_start_matches("| ")
                    .trim_matches('`')
                    .to_string();
                // key | payload | encoding (| rate)
                let enc = cells[2].trim_end_matches(" |").trim_matches('`');
                (key, enc.to_string())
            })
            .collect();
        rows.sort();
        rows
    }

    #[test]
    fn the_documented_keys_are_the_declared_ones() {
        let md = std::fs::read_to_string(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/ZENOH.md"),
        )
        .unwrap();
        let mut z = zenoh::Config::default();
        z.insert_json5("listen/endpoints", "[]").unwrap();
        z.insert_json5("scouting/multicast/enabled", "false")
            .unwrap();
        let session = zenoh::open(z).wait().unwrap();
        let sh = Arc::new(Shared {
            robot: "ROBOT".into(),
            run: "RUN".into(),
            config_text: String::new(),
            report: PathBuf::from("/nonexistent/report.json"),
            state: AtomicU8::new(0),
            report_written: AtomicBool::new(false),
        });
        let (pubs, queryables) = declare(&session, &sh).unwrap();
        let generic = |k: &str| k.replace("ROBOT", "<robot>").replace("RUN", "<run>");
        let mut published: Vec<(String, String)> = pubs
            .keys()
            .iter()
            .map(|k| {
                let tail = k.splitn(4, '/').nth(3).unwrap();
                let enc = Stream::of_suffix(tail).unwrap().encoding();
                (generic(k), enc.to_string())
            })
            .collect();
        published.sort();
        assert_eq!(published, documented(&md, "## Published"));
        assert_eq!(pubs.keys().len(), Stream::all().count());
        // The queryables, with the encoding of each answer (asked of the session itself).
        let mut queried: Vec<(String, String)> = queryables
            .iter()
            .map(|(k, _)| {
                let r = session.get(k.as_str()).wait().unwrap().recv().unwrap();
                let enc = match r.result() {
                    Ok(s) => {
                        assert_eq!(s.key_expr().as_str(), k, "answered under its own key");
                        assert!(s.timestamp().is_some());
                        s.encoding().to_string()
                    }
                    // The report is not written: its encoding is the query's.
                    Err(_) => Query::Report.encoding().to_string(),
                };
                (generic(k), enc)
            })
            .collect();
        queried.sort();
        assert_eq!(queried, documented(&md, "## Queried"));
        drop((pubs, queryables));
        session.close().wait().unwrap();
    }
    #[test]
    fn the_documented_zenoh_file_is_one_zenoh_reads_and_the_fleet_fields_go_over_it() {
        let file =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/fleet-zenoh.json5");
        let mut cfg = robot_config::Config::default();
        cfg.fleet.zenoh_config = Some(file.canonicalize().unwrap());
        cfg.fleet.connect = vec!["tls/10.0.0.2:7447".into()];
        let (z, t) = super::zenoh_config(&cfg).unwrap_or_else(|e| panic!("{e}"));
        assert!(t.authenticated, "{:?}", t.missing);
        assert!(
            z.get_json("transport/link/protocols")
                .unwrap()
                .contains("tls")
        );
        let json = |k: &str| z.get_json(k).unwrap();
        assert!(json("access_control/enabled").contains("true"));
        assert!(json("listen/endpoints").contains("tls/0.0.0.0:7447"));
        assert!(json("connect/endpoints").contains("tls/10.0.0.2:7447"));
    }

    #[test]
    fn without_a_file_it_listens_on_loopback_and_scouts_no_multicast() {
        let (z, t) = super::zenoh_config(&robot_config::Config::default()).unwrap();
        assert!(!t.authenticated);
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
