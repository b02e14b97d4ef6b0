//! The fleet over Zenoh (issue 31): stacks with their bridges (`supervisor run --zenoh`) and
//! `stack-tools fleet` on one machine, as Zenoh peers on 127.0.0.1 endpoints (no multicast).
//! Every test's endpoints are free ports it drew, so tests and other runs never meet.

mod common;

use std::time::{Duration, Instant};

use common::fleet::*;
use common::*;
use ipc_types::Loop;

#[test]
fn two_stacks_appear_within_2_s_and_the_one_that_safe_stopped_shows_its_reason() {
    let _g = serial();
    let (pa, pb) = (unique_prefix("fleeta"), unique_prefix("fleetb"));
    let (ea, eb) = (free_endpoint(), free_endpoint());
    let (ca, cb) = (robot_config(&pa, "rig-a"), robot_config(&pb, "rig-b"));
    let mut a = Run::start(&pa, &["--duration", "8", "--config", &ca, "--zenoh", &ea]);
    let mut b = Run::start(
        &pb,
        &[
            "--duration",
            "8",
            "--config",
            &cb,
            "--zenoh",
            &eb,
            "--inject",
            "kill:controller@1",
        ],
    );
    wait_status_lines(&a, 2, Duration::from_secs(30));
    wait_stderr(&b, "SAFE STOP", 1, Duration::from_secs(30));
    // Both robots within 2 s of the fleet's start: the bridges send their info once a second.
    let rows = fleet_json(2.0, &[&ea, &eb]);
    let ra = row(&rows, "rig-a");
    assert_eq!(ra["state"], "armed", "{ra}");
    assert_eq!(ra["preset"], "default", "{ra}");
    assert!(ra["rate_hz"].as_f64().is_some_and(|r| r > 500.0), "{ra}");
    let rb = row(&rows, "rig-b");
    assert!(
        rb["safe_stop"]
            .as_str()
            .is_some_and(|s| s.contains("ControllerDied")),
        "{rb}"
    );
    assert_eq!(rows.len(), 2, "{rows:?}");
    // The same as a table.
    let (code, out, err) = tools(&[
        "fleet",
        "--print",
        "--for",
        "2",
        "--connect",
        &ea,
        "--connect",
        &eb,
    ]);
    assert_eq!(code, Some(0), "{err}");
    let text = String::from_utf8_lossy(&out);
    for want in ["rig-a", "rig-b", "armed", "ControllerDied"] {
        assert!(text.contains(want), "{want} not in\n{text}");
    }
    // A robot's dashboard, as `top` draws it, fed over Zenoh.
    let run_a = ra["run"].as_str().unwrap();
    let (code, out, err) = tools(&[
        "fleet",
        "top",
        "rig-a",
        run_a,
        "--for",
        "2",
        "--connect",
        &ea,
    ]);
    assert_eq!(code, Some(0), "{err}");
    let text = String::from_utf8_lossy(&out);
    // Its header counts the messages it read: 2 s of states and commands at 50 Hz, and the rest.
    let read: u64 = text
        .split(" messages; q quits")
        .next()
        .and_then(|h| h.rsplit('(').next())
        .and_then(|n| n.trim().parse().ok())
        .unwrap_or(0);
    assert!(
        read > 50 && text.contains("zenoh rig-a/"),
        "{read} messages read:\n{text}"
    );
    a.expect_exit(0, Duration::from_secs(60));
    b.expect_exit(3, Duration::from_secs(60));
    assert_eq!(a.report().run_id, ra["run"].as_str().unwrap());
    for (run, p) in [(a, pa), (b, pb)] {
        drop(run);
        assert_no_trace(&p, Duration::from_secs(2));
    }
}

#[test]
fn the_bridge_killed_mid_run_changes_nothing_of_the_run_and_the_fleet_shows_the_gap() {
    let _g = serial();
    let prefix = unique_prefix("fleetk");
    let e = free_endpoint();
    let cfg = robot_config(&prefix, "rig-k");
    let mut run = Run::start(
        &prefix,
        &[
            "--duration",
            "9",
            "--config",
            &cfg,
            "--zenoh",
            &e,
            "--inject",
            "kill:bridge@3",
        ],
    );
    wait_status_lines(&run, 1, Duration::from_secs(30));
    let rows = fleet_json(6.0, &[&e]);
    run.expect_exit(0, Duration::from_secs(60));
    let rep = run.report();
    assert_eq!(rep.outcome, "completed", "{}", run.stderr());
    assert!(rep.safe_stop.is_none());
    // What the run did is what a run without the bridge does: few misses, tracking, no allocation
    // in any loop (the bridge's own included).
    let states = rep.counts.states_received as f64;
    assert!(
        (rep.counts.missed_commands as f64) < 0.02 * states,
        "{:?}",
        rep.counts
    );
    assert!(
        rep.control.e_r_max_after_2s_mm.iter().all(|e| *e < 1.0),
        "{:?}",
        rep.control
    );
    for l in Loop::ALL {
        assert_eq!(
            rep.hot_loop_allocations[l], 0,
            "{l:?}: {:?}",
            rep.hot_loop_allocations
        );
    }
    let restarts: Vec<_> = rep
        .estimator_restarts
        .iter()
        .filter(|r| r.process == "bridge")
        .collect();
    assert_eq!(restarts.len(), 1, "{:?}", rep.estimator_restarts);
    assert_eq!(restarts[0].cause, "killed-by-fault");
    assert!(
        restarts[0].degraded_s.is_some(),
        "the bridge came back: {restarts:?}"
    );
    // The fleet saw two bridges, and the silence between them.
    let r = row(&rows, "rig-k");
    assert_eq!(r["bridge_pids"].as_array().map(Vec::len), Some(2), "{r}");
    assert!(r["gaps"].as_array().is_some_and(|g| !g.is_empty()), "{r}");
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn a_finished_runs_report_fetched_over_zenoh_is_the_file_byte_for_byte() {
    let _g = serial();
    let prefix = unique_prefix("fleetr");
    let e = free_endpoint();
    let cfg = robot_config(&prefix, "rig-r");
    let mut run = Run::start(
        &prefix,
        &["--duration", "2", "--config", &cfg, "--zenoh", &e],
    );
    let file = run.report_dir().join("report.json");
    let t0 = Instant::now();
    while !file.is_file() {
        assert!(t0.elapsed() < Duration::from_secs(60), "{}", run.stderr());
        std::thread::sleep(Duration::from_millis(20));
    }
    let run_id = run.report().run_id;
    let (code, bytes, err) = tools(&["fleet", "report", "rig-r", &run_id, "--connect", &e]);
    assert_eq!(code, Some(0), "{err}\n{}", run.stderr());
    assert_eq!(bytes, std::fs::read(&file).unwrap(), "not the file's bytes");
    // A run nobody serves: a clear error, exit 2.
    let (code, _, err) = tools(&[
        "fleet",
        "report",
        "rig-r",
        "rs1_00000000",
        "--connect",
        &e,
        "--timeout",
        "1",
    ]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("no answer"), "{err}");
    run.expect_exit(0, Duration::from_secs(30));
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn a_hostile_fleet_config_is_refused_before_anything_starts() {
    let _g = serial();
    let prefix = unique_prefix("fleetbad");
    for (toml, field) in [
        ("[fleet]\nrobot = \"a/b\"\n", "fleet.robot"),
        (
            "[fleet]\nconnect = [\"udp/1.2.3.4:5\"]\n",
            "fleet.connect[0]",
        ),
        (
            "[fleet]\nenabled = true\nzenoh_config = \"/nonexistent/z.json5\"\n",
            "fleet.zenoh_config",
        ),
    ] {
        let cfg = write_config(&prefix, "bad.toml", toml);
        let mut run = Run::start(
            &prefix,
            &["--duration", "2", "--config", cfg.to_str().unwrap()],
        );
        run.expect_exit(2, Duration::from_secs(30));
        assert!(run.stderr().contains(field), "{field}: {}", run.stderr());
        assert!(processes_of(&prefix).is_empty());
    }
    let mut run = Run::start(&prefix, &["--duration", "2", "--zenoh", "tcp/127.0.0.1"]);
    run.expect_exit(0, Duration::from_secs(30));
    let mut run2 = Run::start(&prefix, &["--duration", "2", "--zenoh", "quic/127.0.0.1:1"]);
    run2.expect_exit(2, Duration::from_secs(30));
    assert!(run2.stderr().contains("--zenoh"), "{}", run2.stderr());
    drop((run, run2));
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn garbage_on_the_fleets_keys_is_shown_unreadable_and_crashes_nothing() {
    use zenoh::Wait as _;
    let _g = serial();
    let prefix = unique_prefix("fleetg");
    let e = free_endpoint();
    let cfg = robot_config(&prefix, "rig-g");
    let mut run = Run::start(
        &prefix,
        &["--duration", "6", "--config", &cfg, "--zenoh", &e],
    );
    wait_status_lines(&run, 1, Duration::from_secs(30));
    let run_id = bridged_run_id(&run);
    // Another peer on the same keys: junk of every kind, for 3 s, while the fleet watches.
    let mut c = zenoh::Config::default();
    c.insert_json5("connect/endpoints", &format!("[\"{e}\"]"))
        .unwrap();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    let peer = zenoh::open(c).wait().unwrap();
    let junk: [&[u8]; 5] = [
        b"\xff\x00\xfe",
        b"{",
        b"[]",
        b"{\"rate_hz\":\"fast\"}",
        &[0u8; 4096],
    ];
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let pusher = {
        let (stop, peer, run_id) = (stop.clone(), peer.clone(), run_id.clone());
        std::thread::spawn(move || {
            let mut n = 0;
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                for s in ["info", "status", "event", "state", "heartbeat/plant"] {
                    let key = format!("robot-stack/rig-g/{run_id}/{s}");
                    let _ = peer.put(key, junk[n % junk.len()].to_vec()).wait();
                    n += 1;
                }
                let _ = peer
                    .put("robot-stack/rig-g/x/nonsense/deeper", b"??".to_vec())
                    .wait();
                std::thread::sleep(Duration::from_millis(20));
            }
        })
    };
    let rows = fleet_json(3.0, &[&e]);
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    pusher.join().unwrap();
    let r = row(&rows, "rig-g");
    assert!(r["unreadable"].as_u64().is_some_and(|n| n > 0), "{r}");
    // The real stream still reads through it.
    assert_eq!(r["state"], "armed", "{r}");
    assert!(r["rate_hz"].as_f64().is_some_and(|x| x > 500.0), "{r}");
    run.expect_exit(0, Duration::from_secs(60));
    let _ = peer.close().wait();
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn a_client_bridge_whose_router_is_not_up_yet_retries_with_back_off_and_gets_through() {
    use zenoh::Wait as _;
    let _g = serial();
    let prefix = unique_prefix("fleetcl");
    let (router_at, own) = (free_endpoint(), free_endpoint());
    let cfg = write_config(
        &prefix,
        "client.toml",
        &format!(
            "[fleet]\nenabled = true\nrobot = \"rig-c\"\nmode = \"client\"\n\
             connect = [\"{router_at}\"]\nlisten = [\"{own}\"]\n"
        ),
    );
    let mut run = Run::start(
        &prefix,
        &["--duration", "12", "--config", cfg.to_str().unwrap()],
    );
    wait_stderr(
        &run,
        "trying again with back-off",
        1,
        Duration::from_secs(30),
    );
    // A few tries fail (0.25, 0.5, 1 s apart), then the router comes up.
    std::thread::sleep(Duration::from_secs(2));
    let mut c = zenoh::Config::default();
    for (k, v) in [
        ("mode", "\"router\"".to_string()),
        ("listen/endpoints", format!("[\"{router_at}\"]")),
        ("scouting/multicast/enabled", "false".into()),
    ] {
        c.insert_json5(k, &v).unwrap();
    }
    let router = zenoh::open(c).wait().unwrap();
    let sub = router
        .declare_subscriber("robot-stack/rig-c/*/info")
        .wait()
        .unwrap();
    // The next try is at most 8 s away (the longest back-off), the info a second after.
    let sample = sub
        .recv_timeout(Duration::from_secs(30))
        .ok()
        .flatten()
        .unwrap_or_else(|| panic!("the bridge never got through:\n{}", run.stderr()));
    let info: ipc_types::fleet::FleetInfo =
        serde_json::from_slice(&sample.payload().to_bytes()).unwrap();
    assert!(info.open_tries > 1, "{info:?}");
    assert!(info.reached_s.is_some(), "{info:?}");
    wait_stderr(
        &run,
        "Zenoh session opened at try",
        1,
        Duration::from_secs(10),
    );
    // The run never noticed.
    run.expect_exit(0, Duration::from_secs(60));
    let _ = router.close().wait();
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}
