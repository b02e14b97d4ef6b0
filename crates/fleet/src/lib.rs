//! `stack-tools fleet`: every robot and run seen on Zenoh, as a refreshed table (ratatui), once as
//! text (`--print`) or as JSON (`--json`); and `fleet report ROBOT RUN`, a finished run's
//! report.json fetched from its bridge. A Zenoh peer of its own (no multicast scouting: it reaches
//! the endpoints it is given, `--connect`), never a part of any stack.

pub mod certs;
pub mod dashboard;
pub mod model;
pub mod view;

use std::time::{Duration, Instant};

use zenoh::Wait as _;

pub use model::{Fleet, Row};

/// Why the fleet could not be read.
#[derive(Debug, thiserror::Error)]
pub enum FleetError {
    #[error("--connect {0}")]
    Endpoint(String),
    #[error("--zenoh-config {path}: {cause}")]
    ReadConfig {
        path: String,
        #[source]
        cause: std::io::Error,
    },
    #[error("--zenoh-config: {0}")]
    Security(#[from] robot_config::fleet_security::SecurityError),
    #[error("Zenoh: {0}")]
    Zenoh(String),
    #[error(
        "no Zenoh node reached at {endpoints} within {secs} s (is a bridge listening there, and, \
         with TLS, is this viewer's certificate one it accepts?)"
    )]
    Unreachable { endpoints: String, secs: f64 },
    #[error("{key}: no answer within {secs} s (is the bridge of that run up, and reachable?)")]
    NoAnswer { key: String, secs: f64 },
    #[error("{key}: {why}")]
    Refused { key: String, why: String },
    #[error("the terminal: {0}")]
    Terminal(#[source] std::io::Error),
}

pub(crate) fn zerr(e: impl std::fmt::Display) -> FleetError {
    FleetError::Zenoh(e.to_string())
}

/// Where and how a viewer reaches the fleet.
#[derive(Clone, Debug, Default)]
pub struct Reach {
    /// Endpoints to connect to (none: the file's, else the bridge's default, loopback).
    pub connect: Vec<String>,
    /// A Zenoh config file (the format the bridge takes): TLS, the viewer's certificate, its
    /// access rules (`stack-tools fleet certs` writes one).
    pub zenoh_config: Option<std::path::PathBuf>,
    /// How long to wait for a first Zenoh node, s.
    pub within_s: f64,
}

/// A viewer's session, and whether every node it can hear is authenticated (mutual TLS, TLS
/// links only, access control on: then Zenoh refuses what a node may not say).
pub struct Viewer {
    pub session: zenoh::Session,
    pub authenticated: bool,
    pub endpoints: Vec<String>,
}

/// A peer session that listens on nothing and connects to `reach` (each endpoint checked as the
/// stack's config checks one), once it has reached a Zenoh node: else `Unreachable`.
pub fn session(reach: &Reach) -> Result<Viewer, FleetError> {
    for e in &reach.connect {
        robot_config::check_endpoint(e).map_err(FleetError::Endpoint)?;
    }
    let text = match &reach.zenoh_config {
        Some(p) => Some(
            robot_config::untrusted::read_text(p, robot_config::untrusted::CONFIG_LIMIT).map_err(
                |cause| FleetError::ReadConfig {
                    path: p.display().to_string(),
                    cause,
                },
            )?,
        ),
        None => None,
    };
    let t = robot_config::fleet_security::viewer(text.as_deref(), &reach.connect)?;
    let mut c = match &text {
        Some(t) => zenoh::Config::from_json5(t).map_err(zerr)?,
        None => zenoh::Config::default(),
    };
    let list = serde_json::to_string(&t.connect).unwrap_or_else(|_| "[]".into());
    c.insert_json5("mode", "\"peer\"").map_err(zerr)?;
    c.insert_json5("connect/endpoints", &list).map_err(zerr)?;
    c.insert_json5("listen/endpoints", "[]").map_err(zerr)?;
    c.insert_json5("scouting/multicast/enabled", "false")
        .map_err(zerr)?;
    if t.authenticated {
        c.insert_json5("transport/link/protocols", r#"["tls"]"#)
            .map_err(zerr)?;
    }
    let session = zenoh::open(c).wait().map_err(zerr)?;
    let end = Instant::now() + Duration::from_secs_f64(reach.within_s.clamp(0.1, 600.0));
    loop {
        let i = session.info();
        if i.peers_zid().wait().next().is_some() || i.routers_zid().wait().next().is_some() {
            break;
        }
        if Instant::now() >= end {
            let _ = session.close().wait();
            return Err(FleetError::Unreachable {
                endpoints: t.connect.join(", "),
                secs: reach.within_s,
            });
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(Viewer {
        session,
        authenticated: t.authenticated,
        endpoints: t.connect,
    })
}

/// The reader's clock, ns (CLOCK_MONOTONIC: the supervisor's status stamps are on it).
fn now_ns() -> u64 {
    rt::clock::monotonic_ns()
}

/// Watches `robot-stack/**` on `session` for `for_s` seconds (or, with `until`, until it says the
/// table is complete): the table then.
pub fn watch(
    v: &Viewer,
    for_s: f64,
    mut until: impl FnMut(&Fleet) -> bool,
) -> Result<Fleet, FleetError> {
    let sub = v
        .session
        .declare_subscriber("robot-stack/**")
        .wait()
        .map_err(zerr)?;
    let mut f = Fleet::new(v.authenticated);
    let end = Instant::now() + Duration::from_secs_f64(for_s.clamp(0.0, 3600.0));
    while Instant::now() < end && !until(&f) {
        let left = end.saturating_duration_since(Instant::now());
        if let Ok(Some(s)) = sub.recv_timeout(left.min(Duration::from_millis(100))) {
            take(&mut f, &s);
        }
    }
    f.age(now_ns());
    Ok(f)
}

/// One sample into the table.
fn take(f: &mut Fleet, s: &zenoh::sample::Sample) {
    let stamp = s.attachment().and_then(|a| {
        let b = a.to_bytes();
        <[u8; 8]>::try_from(&b[..]).ok().map(u64::from_le_bytes)
    });
    f.on_sample(
        s.key_expr().as_str(),
        &s.payload().to_bytes(),
        stamp,
        now_ns(),
    );
}

/// What a key asks of the table.
enum Key {
    Quit,
    Up,
    Down,
    Open,
    Back,
    Nothing,
}

fn key() -> Key {
    use ratatui::crossterm::event::{self, Event, KeyCode, KeyModifiers};
    if !event::poll(Duration::from_millis(0)).unwrap_or(false) {
        return Key::Nothing;
    }
    let Ok(Event::Key(k)) = event::read() else {
        return Key::Nothing;
    };
    let ctrl_c = k.code == KeyCode::Char('c') && k.modifiers.contains(KeyModifiers::CONTROL);
    match k.code {
        _ if ctrl_c => Key::Quit,
        KeyCode::Char('q') => Key::Quit,
        KeyCode::Esc | KeyCode::Backspace => Key::Back,
        KeyCode::Up | KeyCode::Char('k') => Key::Up,
        KeyCode::Down | KeyCode::Char('j') => Key::Down,
        KeyCode::Enter => Key::Open,
        _ => Key::Nothing,
    }
}

/// The refreshed table on this terminal until `q` (or Ctrl-C); redrawn 4 times a second. Up and
/// down select a run, Enter opens its dashboard (`top`'s, fed over Zenoh), Esc goes back.
pub fn attach(v: &Viewer) -> Result<(), FleetError> {
    let sub = v
        .session
        .declare_subscriber("robot-stack/**")
        .wait()
        .map_err(zerr)?;
    let mut f = Fleet::new(v.authenticated);
    let mut selected = 0usize;
    // The dashboard open, with the run it shows.
    let mut open: Option<((String, String), stack_tools::top::Dashboard)> = None;
    let mut terminal = ratatui::init();
    let result = loop {
        let until = Instant::now() + Duration::from_millis(250);
        while let Ok(Some(s)) = sub.recv_timeout(until.saturating_duration_since(Instant::now())) {
            take(&mut f, &s);
            if let Some((_, d)) = &mut open {
                dashboard::feed(d, &s);
            }
        }
        f.age(now_ns());
        selected = selected.min(f.rows.len().saturating_sub(1));
        let drawn = match &open {
            Some((_, d)) => terminal.draw(|fr| stack_tools::top::view::draw(fr, d)),
            None => terminal.draw(|fr| view::draw_selected(fr, &f, Some(selected))),
        };
        if let Err(e) = drawn {
            break Err(FleetError::Terminal(e));
        }
        match key() {
            Key::Quit => break Ok(()),
            Key::Back if open.is_some() => open = None,
            Key::Back => break Ok(()),
            Key::Up => selected = selected.saturating_sub(1),
            Key::Down => selected += 1,
            Key::Open if open.is_none() => {
                open = f.rows.keys().nth(selected).map(|k| {
                    let d = stack_tools::top::Dashboard::new(&format!("zenoh {}/{}", k.0, k.1));
                    (k.clone(), d)
                });
            }
            Key::Open | Key::Nothing => {}
        }
        if let Some(((robot, run), _)) = &open
            && !f.rows.contains_key(&(robot.clone(), run.clone()))
        {
            open = None;
        }
    };
    ratatui::restore();
    result
}

/// The answer to the query `key`, byte for byte, within `secs`.
pub fn fetch(session: &zenoh::Session, key: &str, secs: f64) -> Result<Vec<u8>, FleetError> {
    let replies = session
        .get(key)
        .timeout(Duration::from_secs_f64(secs))
        .wait()
        .map_err(zerr)?;
    match replies.recv() {
        Ok(r) => match r.result() {
            Ok(s) => Ok(s.payload().to_bytes().into_owned()),
            Err(e) => Err(FleetError::Refused {
                key: key.into(),
                why: String::from_utf8_lossy(&e.payload().to_bytes()).into_owned(),
            }),
        },
        Err(_) => Err(FleetError::NoAnswer {
            key: key.into(),
            secs,
        }),
    }
}

/// The table as JSON: one object per row, and the samples that were not ours.
pub fn to_json(f: &Fleet) -> serde_json::Value {
    let rows: Vec<serde_json::Value> = f
        .rows
        .values()
        .map(|r| {
            let mut v = serde_json::to_value(r).unwrap_or_default();
            if let Some(o) = v.as_object_mut() {
                o.insert("state".into(), r.state_name().into());
                o.insert("status_delay_us".into(), delays(&r.status_delays_us));
            }
            v
        })
        .collect();
    serde_json::json!({
        "authenticated": f.authenticated,
        "robots": rows,
        "foreign_samples": f.foreign,
    })
}

/// p50 and the maximum of the delays seen, and how many.
fn delays(d: &[f64]) -> serde_json::Value {
    if d.is_empty() {
        return serde_json::Value::Null;
    }
    let mut s = d.to_vec();
    s.sort_by(f64::total_cmp);
    serde_json::json!({"count": s.len(), "p50": s[s.len() / 2], "max": s[s.len() - 1]})
}
