//! The authenticated fleet (issue 44): robots and a viewer with their own certificates (`stack-tools
//! fleet certs`), over TLS on 127.0.0.1 with the secure mode forced (`fleet.security = "mtls"`).
//! What Zenoh refuses is judged against a control that Zenoh lets through on the same link, so a
//! link that never came up cannot pass for a refusal.

mod common;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use common::fleet::*;
use common::*;
use ipc_types::fleet::{FleetInfo, RunState};
use serde_json::Value;
use zenoh::Wait as _;

/// A certificate set for `robots` and the viewer `lab`, in a directory of the test's prefix.
fn certs(prefix: &str, robots: &[&str]) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("{prefix}-certs"));
    let _ = std::fs::remove_dir_all(&dir);
    let mut args = vec![
        "fleet",
        "certs",
        "--ca",
        dir.to_str().unwrap(),
        "--viewer",
        "lab",
    ];
    for r in robots {
        args.extend(["--robot", r]);
    }
    let (code, _, err) = tools(&args);
    assert_eq!(code, Some(0), "certs: {err}");
    dir
}

/// The certificate directory goes with the test, however it ends.
struct Cleanup(PathBuf);
impl Drop for Cleanup {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A robot's stack config: its name, its Zenoh file, listening on `endpoint`, TLS forced.
fn secure_robot(prefix: &str, dir: &Path, robot: &str, endpoint: &str) -> String {
    let z = dir.join(format!("{robot}.json5"));
    write_config(
        prefix,
        &format!("{robot}.toml"),
        &format!(
            "[fleet]\nenabled = true\nrobot = \"{robot}\"\nsecurity = \"mtls\"\n\
             zenoh_config = \"{}\"\nlisten = [\"{endpoint}\"]\n",
            z.display()
        ),
    )
    .display()
    .to_string()
}

/// A Zenoh session from the file `name.json5` of the set, `edit`ed first (a hostile peer writes
/// its own config: it may turn its own access control off).
fn session_of(dir: &Path, name: &str, edit: &[(&str, String)]) -> zenoh::Session {
    let text = std::fs::read_to_string(dir.join(format!("{name}.json5"))).unwrap();
    let mut c = zenoh::Config::from_json5(&text).unwrap();
    for (k, v) in edit {
        c.insert_json5(k, v).unwrap_or_else(|e| panic!("{k}: {e}"));
    }
    zenoh::open(c).wait().unwrap()
}

fn has_peer(s: &zenoh::Session) -> bool {
    s.info().peers_zid().wait().next().is_some()
}

/// Waits up to `limit` for `s` to have a peer.
fn wait_peer(s: &zenoh::Session, limit: Duration) -> bool {
    let end = Instant::now() + limit;
    while Instant::now() < end {
        if has_peer(s) {
            return true;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    false
}

fn info(robot: &str, run: &str, state: RunState, stop: Option<&str>) -> Vec<u8> {
    serde_json::to_vec(&FleetInfo {
        robot: robot.into(),
        run: run.into(),
        preset: "default".into(),
        state,
        host: "forger".into(),
        bridge_pid: 1,
        seq: 0,
        report: false,
        safe_stop: stop.map(str::to_string),
        reached_s: Some(0.0),
        open_tries: 1,
    })
    .unwrap()
}

/// `fleet --json` with the viewer's file and `endpoints`: the whole answer.
fn secure_fleet_json(dir: &Path, for_s: f64, endpoints: &[&str]) -> Value {
    let z = dir.join("lab.json5");
    fleet_answer(for_s, endpoints, &["--zenoh-config", z.to_str().unwrap()])
}

#[test]
fn two_robots_show_to_their_viewer_and_a_peer_with_a_robots_certificate_cannot_speak_for_another() {
    let _g = serial();
    let (pa, pb) = (unique_prefix("tlsa"), unique_prefix("tlsb"));
    let dir = certs(&pa, &["tls-a", "tls-b"]);
    let _clean = Cleanup(dir.clone());
    let (ea, eb) = (free_endpoint_of("tls"), free_endpoint_of("tls"));
    let (ca, cb) = (
        secure_robot(&pa, &dir, "tls-a", &ea),
        secure_robot(&pb, &dir, "tls-b", &eb),
    );
    let a = Run::start(&pa, &["--duration", "14", "--config", &ca]);
    let b = Run::start(&pb, &["--duration", "14", "--config", &cb]);
    let (run_a, run_b) = (bridged_run_id(&a), bridged_run_id(&b));
    wait_status_lines(&a, 2, Duration::from_secs(30));
    wait_status_lines(&b, 2, Duration::from_secs(30));
    assert!(
        a.stderr().contains("mutual TLS and access control"),
        "{}",
        a.stderr()
    );

    forger_is_refused(&dir, [&ea, &eb], &run_a, &run_b);
    // The table as text, with the viewer's file: both robots, authenticated.
    let z = dir.join("lab.json5");
    let (code, out, err) = tools(&[
        "fleet",
        "--print",
        "--zenoh-config",
        z.to_str().unwrap(),
        "--connect",
        &ea,
        "--connect",
        &eb,
    ]);
    assert_eq!(code, Some(0), "{err}");
    let text = String::from_utf8_lossy(&out);
    for want in ["tls-a", "tls-b", "armed", "authenticated (mutual TLS"] {
        assert!(text.contains(want), "{want} not in\n{text}");
    }
    assert!(!text.contains("(unauthenticated)"), "{text}");

    wildcard_query_gets_each_run_under_its_key(&dir, [&ea, &eb], [&run_a, &run_b]);
    viewer_put_is_refused(&dir, &run_b);
    no_certificate_no_link(&dir, &ea);
    drop((a, b));
    assert_no_trace(&pa, Duration::from_secs(30));
    assert_no_trace(&pb, Duration::from_secs(30));
}

/// The forger: robot A's certificate, its own rules off, says B stopped and `evil-bot` is armed.
fn forger_is_refused(dir: &Path, [ea, eb]: [&str; 2], run_a: &str, run_b: &str) {
    let ef = free_endpoint_of("tls");
    // The forger: robot A's certificate, its own access control off, listening where the viewer
    // connects. It says robot B safe-stopped (info and event), that a robot `evil-bot` is armed,
    // and, the control, that robot A has a run `forged-run` (which A's certificate may say).
    let forger = session_of(
        dir,
        "tls-a",
        &[
            ("access_control/enabled", "false".into()),
            ("listen/endpoints", format!("[\"{ef}\"]")),
        ],
    );
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let pusher = {
        let (stop, forger, run_b) = (stop.clone(), forger.clone(), run_b.to_string());
        std::thread::spawn(move || {
            let event =
                br#"{"kind":"safe-stop","reason":"Forged","process":"controller","text":"x"}"#;
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                let b = info(
                    "tls-b",
                    &run_b,
                    RunState::SafeStopped,
                    Some("Forged (controller)"),
                );
                let puts = [
                    (format!("robot-stack/tls-b/{run_b}/info"), b),
                    (format!("robot-stack/tls-b/{run_b}/event"), event.to_vec()),
                    (
                        "robot-stack/evil-bot/rs1_00000001/info".to_string(),
                        info("evil-bot", "rs1_00000001", RunState::Armed, None),
                    ),
                    (
                        "robot-stack/tls-a/forged-run/info".to_string(),
                        info("tls-a", "forged-run", RunState::Armed, None),
                    ),
                ];
                for (k, v) in puts {
                    let _ = forger.put(k, v).wait();
                }
                std::thread::sleep(Duration::from_millis(50));
            }
        })
    };
    let v = secure_fleet_json(dir, 3.0, &[ea, eb, &ef]);
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    pusher.join().unwrap();
    let rows = v["robots"].as_array().cloned().unwrap_or_default();
    assert_eq!(v["authenticated"], true, "{v}");
    let find = |robot: &str, run: &str| {
        rows.iter()
            .find(|r| r["robot"] == robot && r["run"] == run)
            .cloned()
    };
    // The control: the forger's link is up, and what its certificate may say got through.
    assert!(
        find("tls-a", "forged-run").is_some(),
        "the forger never reached the viewer: {v}"
    );
    // What it may not say was refused by Zenoh: B is as it is, evil-bot is nowhere.
    let ra = find("tls-a", run_a).unwrap_or_else(|| panic!("robot A missing: {v}"));
    let rb = find("tls-b", run_b).unwrap_or_else(|| panic!("robot B missing: {v}"));
    for r in [&ra, &rb] {
        assert_eq!(r["state"], "armed", "{r}");
        assert_eq!(r["authenticated"], true, "{r}");
        assert_eq!(r["unreadable"], 0, "{r}");
    }
    assert!(rb["safe_stop"].is_null(), "a forged safe stop shown: {rb}");
    assert_eq!(rb["bridge_pids"].as_array().map(Vec::len), Some(1), "{rb}");
    assert!(
        !rows.iter().any(|r| r["robot"] == "evil-bot"),
        "a forged robot shown: {v}"
    );
    let _ = forger.close().wait();
}

/// A wildcard query over the two runs.
fn wildcard_query_gets_each_run_under_its_key(
    dir: &Path,
    [ea, eb]: [&str; 2],
    [run_a, run_b]: [&str; 2],
) {
    // A wildcard query over the two runs: two replies, each under its own run's key, in TOML.
    let viewer = session_of(
        dir,
        "lab",
        &[("connect/endpoints", format!("[\"{ea}\", \"{eb}\"]"))],
    );
    let end = Instant::now() + Duration::from_secs(10);
    while viewer.info().peers_zid().wait().count() < 2 && Instant::now() < end {
        std::thread::sleep(Duration::from_millis(50));
    }
    let replies = viewer
        .get("robot-stack/**/config")
        .timeout(Duration::from_secs(5))
        .wait()
        .unwrap();
    let mut keys = Vec::new();
    while let Ok(r) = replies.recv() {
        let s = r
            .result()
            .unwrap_or_else(|e| panic!("an error reply: {e:?}"));
        assert_eq!(s.encoding().to_string(), "text/toml");
        assert!(s.timestamp().is_some(), "a reply without a timestamp");
        keys.push(s.key_expr().to_string());
    }
    keys.sort();
    assert_eq!(
        keys,
        [
            format!("robot-stack/tls-a/{run_a}/config"),
            format!("robot-stack/tls-b/{run_b}/config")
        ]
    );

    let _ = viewer.close().wait();
}

/// A viewer's put, refused by its own rules.
fn viewer_put_is_refused(dir: &Path, run_b: &str) {
    // A viewer's put is refused. The witness: robot B's certificate, its access control off, so
    // only the viewer's own rules stand between; the control is the witness's own put, which the
    // viewer hears.
    let ew = free_endpoint_of("tls");
    let witness = session_of(
        dir,
        "tls-b",
        &[
            ("access_control/enabled", "false".into()),
            ("listen/endpoints", format!("[\"{ew}\"]")),
        ],
    );
    let heard = witness.declare_subscriber("robot-stack/**").wait().unwrap();
    let viewer2 = session_of(dir, "lab", &[("connect/endpoints", format!("[\"{ew}\"]"))]);
    assert!(
        wait_peer(&viewer2, Duration::from_secs(10)),
        "the viewer never reached the witness"
    );
    let sub = viewer2.declare_subscriber("robot-stack/**").wait().unwrap();
    let mut control = false;
    let end = Instant::now() + Duration::from_secs(3);
    while Instant::now() < end {
        let _ = viewer2
            .put(
                format!("robot-stack/tls-b/{run_b}/event"),
                b"{\"kind\":\"safe-stop\"}".to_vec(),
            )
            .wait();
        let _ = witness
            .put("robot-stack/tls-b/witness/info", b"{}".to_vec())
            .wait();
        control |= sub.try_recv().ok().flatten().is_some();
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(
        control,
        "the witness's own put never reached the viewer: no link to judge by"
    );
    let got: Vec<String> = std::iter::from_fn(|| heard.try_recv().ok().flatten())
        .map(|s| s.key_expr().to_string())
        .filter(|k| !k.contains("/witness/"))
        .collect();
    assert!(got.is_empty(), "the viewer's put got through: {got:?}");
    for s in [witness, viewer2] {
        let _ = s.close().wait();
    }
}

/// No certificate of the CA's, no link.
fn no_certificate_no_link(dir: &Path, ea: &str) {
    // A peer with no certificate of the CA's cannot connect: not with TLS and no certificate, not
    // with plain TCP, not through `fleet` without the viewer's file.
    let ca_only = format!("\"{}\"", dir.join("ca.crt").display());
    let mut c = zenoh::Config::default();
    for (k, v) in [
        ("connect/endpoints", format!("[\"{ea}\"]")),
        ("listen/endpoints", "[]".into()),
        ("scouting/multicast/enabled", "false".into()),
        ("transport/link/tls/root_ca_certificate", ca_only),
    ] {
        c.insert_json5(k, &v).unwrap();
    }
    let anonymous = zenoh::open(c).wait().unwrap();
    assert!(
        !wait_peer(&anonymous, Duration::from_secs(3)),
        "a peer without a client certificate connected"
    );
    let _ = anonymous.close().wait();
    let plain = ea.replacen("tls/", "tcp/", 1);
    for e in [ea, plain.as_str()] {
        let (code, _, err) = tools(&["fleet", "--print", "--reach", "2", "--connect", e]);
        assert_eq!(code, Some(2), "{e}: {err}");
        assert!(err.contains("no Zenoh node reached"), "{err}");
    }
}

#[test]
fn a_bridge_past_loopback_without_tls_is_refused_and_an_unreachable_fleet_exits_2() {
    let _g = serial();
    let prefix = unique_prefix("tlsno");
    let port = free_endpoint().rsplit(':').next().unwrap().to_string();
    let past = format!("tcp/0.0.0.0:{port}");
    let mut run = Run::start(&prefix, &["--duration", "2", "--zenoh", &past]);
    run.expect_exit(2, Duration::from_secs(30));
    let err = run.stderr();
    assert!(err.contains("past loopback"), "{err}");
    assert!(err.contains("insecure-plain-tcp"), "{err}");
    assert!(processes_of(&prefix).is_empty());
    drop(run);
    // `fleet` with nothing at its endpoint: exit 2, within its stated time and a margin.
    let t = Instant::now();
    let (code, _, err) = tools(&["fleet", "--print", "--connect", "tcp/127.0.0.1:1"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("within 3 s"), "{err}");
    assert!(t.elapsed() < Duration::from_secs(30), "{:?}", t.elapsed());
    // The options go anywhere on the line: after `report` as before it.
    for args in [
        ["fleet", "--connect", "tcp/127.0.0.1:1", "report", "a", "b"],
        ["fleet", "report", "a", "b", "--connect", "tcp/127.0.0.1:1"],
    ] {
        let (code, _, err) = tools(&args);
        assert_eq!(code, Some(2), "{args:?}: {err}");
        assert!(err.contains("no Zenoh node reached"), "{args:?}: {err}");
    }
    assert_no_trace(&prefix, Duration::from_secs(2));
}
