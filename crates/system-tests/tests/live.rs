//! `supervisor run --live`: a Foxglove WebSocket client (the `foxglove.sdk.v1` protocol, spoken
//! with tungstenite by `supervisor::tools::foxglove_client`, independently of the server's SDK)
//! subscribes to a running stack and
//! receives every channel with its schema, the decimated rate, and the events as `foxglove.Log`;
//! the loops allocate nothing meanwhile. And a live view that cannot start refuses the run.

mod common;

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use common::*;
use ipc_types::Loop;
use serde_json::Value;
use stack_tools::foxglove_client::{Client, Received, address_in};

/// The address the run printed for its live view.
fn live_address(run: &Run) -> String {
    wait_stderr(run, "live view on ws://", 1, Duration::from_secs(30));
    address_in(&run.stderr()).unwrap()
}

/// What the client saw: the server's info, the advertised channels (topic -> channel), the
/// messages per topic as (log time, JSON), and when each event came (wall-clock ns).
#[derive(Default)]
struct Seen {
    server_info: Value,
    channels: BTreeMap<String, Value>,
    messages: BTreeMap<String, Vec<(u64, Value)>>,
    events_came: Vec<u64>,
}

fn wall_ns() -> u64 {
    let since = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH);
    since.unwrap().as_nanos() as u64
}

/// Reads until the server closes (the run ended) or `limit`; the client subscribes to every
/// channel as it is advertised.
fn listen(c: &mut Client, limit: Duration) -> Seen {
    let mut seen = Seen::default();
    let t0 = Instant::now();
    while t0.elapsed() < limit {
        match c.read() {
            Received::Control(v) if v["op"] == "serverInfo" => seen.server_info = v,
            Received::Control(v) if v["op"] == "advertise" => {
                for ch in v["channels"].as_array().unwrap() {
                    let topic = ch["topic"].as_str().unwrap().to_string();
                    seen.channels.insert(topic, ch.clone());
                }
            }
            Received::Message(topic, at, v) => {
                if topic == "/supervisor/events" {
                    seen.events_came.push(wall_ns());
                }
                seen.messages.entry(topic).or_default().push((at, v));
            }
            Received::Closed => break,
            Received::Control(_) | Received::Nothing => {}
        }
    }
    seen
}

fn connect(addr: &str) -> Client {
    Client::connect(addr, Duration::from_millis(500)).expect("the live view accepts a client")
}

/// Every channel of the recording is advertised with its schema, as recorded.
fn assert_every_channel_advertised_as_recorded(seen: &Seen) {
    // Every channel of the recording with its schema, as recorded: the stack's messages protobuf
    // (a descriptor set, base64 on the wire), the status JSON with its JSON Schema.
    let advertised = &seen.channels;
    let recorded = supervisor::record::schemas().unwrap();
    for (topic, r) in supervisor::record::CHANNELS.iter().zip(&recorded) {
        let c = advertised
            .get(*topic)
            .unwrap_or_else(|| panic!("{topic} not advertised"));
        assert_eq!(c["encoding"], r.message_encoding, "{c}");
        assert_eq!(c["schemaEncoding"], r.encoding, "{c}");
        assert_eq!(c["schemaName"], r.name.as_str(), "{c}");
        let schema = c["schema"].as_str().unwrap();
        if r.encoding == "protobuf" {
            use base64::Engine as _;
            let data = base64::engine::general_purpose::STANDARD
                .decode(schema)
                .unwrap();
            assert_eq!(data, r.data, "{topic}");
        } else {
            let schema: Value = serde_json::from_str(schema).unwrap();
            assert!(schema["properties"].is_object(), "{topic}: {schema}");
        }
    }
    assert_eq!(
        advertised["/supervisor/events"]["schemaName"],
        "foxglove.Log"
    );
}

/// A client that joins once the estimator's death is told (a probe client waits for it), on a
/// thread of its own: when it joined (wall-clock ns) and what it saw.
fn join_after_the_death(addr: String) -> std::thread::JoinHandle<(u64, Seen)> {
    std::thread::spawn(move || {
        let mut probe = connect(&addr);
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(40) {
            match probe.read() {
                Received::Message(_, _, v) if v["name"] == "supervisor/child-exited" => break,
                Received::Closed => break,
                _ => {}
            }
        }
        drop(probe);
        std::thread::sleep(Duration::from_millis(200));
        let joined = wall_ns();
        (joined, listen(&mut connect(&addr), Duration::from_secs(40)))
    })
}

/// How late an event may reach a live client on an idle machine, ms.
const EVENT_LATE_MS: f64 = 100.0;
/// One host steal of the CPU the live view or the client is on, which no loop of the run sees, ms.
const UNSEEN_STEAL_MS: f64 = 150.0;

/// The events came as they happened, and the client that joined at `joined` got those before it.
fn assert_events_live_and_for_late_clients(seen: &Seen, late: &Seen, joined: u64, rep: &RunReport) {
    let logs = &seen.messages["/supervisor/events"];
    // Each event as it happens, not held: the estimator's death within EVENT_LATE_MS of its time,
    // plus the time the machine itself paused in the run (every stall it measured: an event is said
    // once no loop can still say one from before it, so a stall of any loop holds it that long), plus
    // UNSEEN_STEAL_MS.
    let (i, (died, _)) = (logs.iter().enumerate())
        .find(|(_, (_, v))| v["name"] == "supervisor/child-exited")
        .unwrap();
    let late_by_ms = seen.events_came[i].saturating_sub(*died) as f64 / 1e6;
    let bound_ms = EVENT_LATE_MS + UNSEEN_STEAL_MS + rep.stalls.total_ms + rep.stalls.injected_ms;
    eprintln!(
        "the estimator's death reached the live client {late_by_ms:.1} ms after it happened \
         (bound {bound_ms:.1} ms: 100 ms, one 150 ms steal and the run's stalls)"
    );
    assert!(
        late_by_ms < bound_ms,
        "the death came {late_by_ms:.1} ms late, above {bound_ms:.1} ms: {:?}",
        rep.stalls.records
    );
    // The late client got every event from before it joined, then the rest, each once.
    let late_logs = &late.messages["/supervisor/events"];
    let before: Vec<&(u64, Value)> = logs.iter().filter(|(at, _)| *at < joined).collect();
    assert!(
        before
            .iter()
            .any(|(_, v)| v["name"] == "supervisor/child-exited"),
        "joined at {joined}, before the death at {died}?"
    );
    // Two events may be alike to the nanosecond: two streaks of stale commands of one length,
    // said by one monitor tick (found under steals at a6ab72a). Each is sent as often as it is.
    let times = |logs: &[(u64, Value)], e: &(u64, Value)| logs.iter().filter(|l| l == &e).count();
    for e in &before {
        assert_eq!(
            times(late_logs, e),
            times(logs, e),
            "{e:?} not sent to the late client as often as it happened"
        );
    }
    // Both got the run's last word, the last event (sent before the end, so before the close).
    assert_eq!(late_logs.last(), logs.last());
    assert_eq!(logs.last().unwrap().1["message"], "the run completed");
    // And none more often than it happened (a slow client may lose some to its backlog's bound,
    // never get one twice).
    for e in late_logs {
        assert!(times(late_logs, e) <= times(logs, e), "{e:?} sent twice");
    }
}

#[test]
fn a_foxglove_client_sees_every_channel_at_the_decimated_rate_and_the_events_as_logs() {
    let _g = serial();
    let prefix = unique_prefix("live");
    let args = [
        "--duration",
        "7",
        "--live",
        "127.0.0.1:0",
        "--live-rate",
        "100",
        "--inject",
        "kill:estimator@2",
    ];
    let mut run = Run::start(&prefix, &args);
    let addr = live_address(&run);
    // A stuck client: it subscribes to everything, then never reads again.
    let mut stuck = connect(&addr);
    let _ = listen(&mut stuck, Duration::from_millis(800));
    let mut ws = connect(&addr);
    let late = join_after_the_death(addr.clone());
    let seen = listen(&mut ws, Duration::from_secs(40));
    let (joined, late) = late.join().unwrap();
    run.expect_exit(0, Duration::from_secs(30));
    let rep = run.report();

    // Read-only: no capability at all (no publishing, services, parameters).
    let caps = seen.server_info["capabilities"].as_array().unwrap();
    assert!(caps.is_empty(), "{}", seen.server_info);
    assert_every_channel_advertised_as_recorded(&seen);

    // The states at 100 Hz of the plant's 1 kHz: every tenth tick, and at least 90 % of those
    // the plant ran while the client listened (counted by the states' own tick numbers).
    let states = &seen.messages["/plant/state"];
    let seqs: Vec<u64> = states
        .iter()
        .map(|(_, v)| v["seq"].as_u64().unwrap())
        .collect();
    let expected = (seqs.last().unwrap() - seqs[0]) / 10 + 1;
    assert!(expected >= 200, "{} s of states only", expected / 100);
    assert!(
        seqs.len() as u64 * 10 >= expected * 9,
        "{} of {expected} decimated states",
        seqs.len()
    );
    assert!(
        seqs.windows(2)
            .all(|w| w[1] > w[0] && (w[1] - w[0]) % 10 == 0)
    );
    // The rest whole: a heartbeat channel per process, a status a second, the profiles.
    for p in ["plant", "controller", "estimator"] {
        let hb = &seen.messages[&format!("/heartbeats/{p}")];
        assert!(hb.iter().all(|(_, v)| v["process"] == p), "{p}");
    }
    assert!(seen.messages["/supervisor/status"].len() >= 4);
    assert!(seen.messages["/estimator/impedance"].len() >= 300);
    // The estimator's death and restart, as foxglove.Log, in time order.
    let logs = &seen.messages["/supervisor/events"];
    let names: Vec<&str> = logs
        .iter()
        .map(|(_, v)| v["name"].as_str().unwrap())
        .collect();
    assert!(names.contains(&"supervisor/child-exited"), "{names:?}");
    assert!(names.contains(&"supervisor/restart"), "{names:?}");
    for (_, v) in logs {
        assert!((1..=5).contains(&v["level"].as_u64().unwrap()), "{v}");
        assert!(
            v["timestamp"]["sec"].as_u64().unwrap() > 1_600_000_000,
            "{v}"
        );
    }
    assert!(logs.windows(2).all(|w| w[0].0 <= w[1].0), "{names:?}");
    assert_events_live_and_for_late_clients(&seen, &late, joined, &rep);

    // The report says what the live view sent; the loops allocated nothing with a client on, and
    // the stuck client cost the recorder nothing (it dropped no message).
    let rec = rep.recording.as_ref().unwrap();
    assert!(rec.dropped.values().all(|n| *n == 0), "{rec:?}");
    let live = rec.live.as_ref().expect("live");
    assert_eq!(live.rate_hz, 100);
    assert!(live.sent["/plant/state"] >= seqs.len() as u64);
    for l in Loop::ALL {
        assert_eq!(rep.hot_loop_allocations[l], 0, "{l:?}");
    }
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

/// The robot in 3D reaches a live client as `foxglove.SceneUpdate` and `foxglove.FrameTransform`,
/// decoded with the schemas advertised, at the set rate, each frame drawn from the state of its time
/// (the states not decimated here, so the client sees them).
#[test]
fn the_robot_in_3d_reaches_a_live_client_at_its_rate_drawn_from_the_states() {
    let _g = serial();
    let prefix = unique_prefix("scene");
    let args = [
        "--duration",
        "3",
        "--live",
        "127.0.0.1:0",
        "--live-rate",
        "1000",
        "--scene-hz",
        "50",
    ];
    let mut run = Run::start(&prefix, &args);
    let addr = live_address(&run);
    let seen = listen(&mut connect(&addr), Duration::from_secs(40));
    run.expect_exit(0, Duration::from_secs(30));
    for (topic, schema) in [
        ("/robot/scene", "foxglove.SceneUpdate"),
        ("/robot/tf", "foxglove.FrameTransform"),
    ] {
        assert_eq!(seen.channels[topic]["schemaName"], schema);
    }
    let mut scene = common::scene::SceneCheck::new(&run.report_dir());
    for (topic, messages) in &seen.messages {
        for (at, v) in messages {
            scene.message(topic, *at, v);
        }
    }
    // What the live view counted as lost on the way (its link's room, a slow client's backlog):
    // found once idle at 136201a, a frame whose transform this client never got.
    let rep = run.report();
    let live = rep.recording.as_ref().and_then(|r| r.live.clone());
    let live = live.expect("the live view's report");
    let frames = scene.assert_drawn(50.0, false, live.link_dropped + live.dropped);
    assert!(frames >= 20, "{frames} frames");
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn a_live_view_that_cannot_start_refuses_the_run_before_any_process() {
    let _g = serial();
    let prefix = unique_prefix("livebusy");
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let at = taken.local_addr().unwrap().to_string();
    let mut run = Run::start(&prefix, &["--duration", "2", "--live", &at]);
    run.expect_exit(2, Duration::from_secs(20));
    assert!(run.stderr().contains("--live"), "{}", run.stderr());
    assert!(!run.report_dir().join("report.json").exists());
    let mut run = Run::start(&prefix, &["--duration", "2", "--live", "--no-record"]);
    run.expect_exit(2, Duration::from_secs(20));
    assert!(run.stderr().contains("--no-record"), "{}", run.stderr());
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

/// The live view's process (`live-proc`) of the run of `prefix`, once it runs.
fn live_proc_of(prefix: &str) -> i32 {
    let t = Instant::now();
    loop {
        let found = (system_tests::processes_of(prefix).into_iter())
            .find(|(pid, _)| system_tests::cmdline(*pid)[0].ends_with("live-proc"));
        if let Some((pid, _)) = found {
            return pid;
        }
        assert!(
            t.elapsed() < Duration::from_secs(30),
            "no live-proc of {prefix}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The live view is a process of its own: killed mid-run, the run goes on to its end, exit 0, with
/// every message recorded, and the report says what happened to the view. And it never outlives its
/// supervisor by more than a second: a SIGKILLed supervisor takes its live view with it, once the
/// view has told its clients.
#[test]
fn the_live_view_dies_alone_and_never_outlives_its_supervisor() {
    let _g = serial();
    let prefix = unique_prefix("liveproc");
    let mut run = Run::start(&prefix, &["--duration", "3", "--live", "127.0.0.1:0"]);
    live_address(&run);
    let viewer = live_proc_of(&prefix);
    rt::sys::kill(viewer, rt::sys::SIGKILL);
    run.expect_exit(0, Duration::from_secs(60));
    let rep = run.report();
    let rec = rep.recording.as_ref().unwrap();
    assert!(rec.dropped.values().all(|n| *n == 0), "{rec:?}");
    let live = rec.live.as_ref().expect("live");
    let failed = live.failed.as_deref().unwrap_or_default();
    assert!(failed.contains("live view"), "{live:?}");
    assert!(
        run.stderr().contains("warning: the live view"),
        "{}",
        run.stderr()
    );

    // A client of a supervisor that is SIGKILLed gets a last status that says the supervisor was
    // lost and a close frame that says so (1011), not a dropped connection (1006); the view is
    // gone within its 1 s grace.
    let run = Run::start(&prefix, &["--duration", "30", "--live", "127.0.0.1:0"]);
    let addr = live_address(&run);
    let viewer = live_proc_of(&prefix);
    let mut client = connect(&addr);
    wait_status_lines(&run, 1, Duration::from_secs(30));
    run.signal(rt::sys::SIGKILL);
    let (t0, mut last) = (Instant::now(), None);
    while t0.elapsed() < Duration::from_secs(5) {
        match client.read() {
            Received::Control(v) if v["op"] == "status" => last = Some(v),
            Received::Closed => break,
            _ => {}
        }
    }
    let last = last.expect("a last status");
    let said = last["message"].as_str().unwrap_or_default();
    assert!(said.contains("lost the supervisor"), "{last}");
    assert_eq!(
        client.close.as_ref().map(|c| c.0),
        Some(1011),
        "{:?}",
        client.close
    );
    wait_gone(&[viewer], Duration::from_secs(2));
    drop(run);
    let mut run = Run::start(&prefix, &["--duration", "1"]);
    run.expect_exit(0, Duration::from_secs(30));
    assert_no_trace(&prefix, Duration::from_secs(2));
}

/// `supervisor top`, as text: on a live stack (its loops running at their rates, the address said
/// under -q), and at the end of the run's recording, where it shows the numbers the report has.
#[test]
fn the_dashboard_shows_a_live_stack_and_a_recordings_end_as_the_report_does() {
    let _g = serial();
    let prefix = unique_prefix("top");
    // -q: the address of the live view is still said (a system-chosen port is learnt only so).
    let args = ["--duration", "5", "--live", "127.0.0.1:0", "-q"];
    let mut run = Run::start(&prefix, &args);
    let addr = live_address(&run);
    let live = std::process::Command::new(supervisor_bin())
        .args(["top", &addr, "--print", "--for", "2.5"])
        .output()
        .unwrap();
    assert!(live.status.success(), "{live:?}");
    let screen = String::from_utf8(live.stdout).unwrap();
    assert!(screen.contains(" running "), "{screen}");
    let plant = (screen.lines())
        .find_map(|l| {
            l.split("plant ")
                .nth(1)
                .filter(|r| r.contains("FIFO") || r.contains("normal"))
        })
        .unwrap_or_else(|| panic!("no plant row:\n{screen}"));
    let rate: f64 = plant.split_whitespace().next().unwrap().parse().unwrap();
    assert!(
        (500.0..1100.0).contains(&rate),
        "plant at {rate} Hz:\n{screen}"
    );
    // Each process with its pid, CPU % and resident memory; the supervisor's row is its own.
    // A row of the processes' box: its cells, between the box's first two borders.
    let row = |name: &str| -> Vec<String> {
        let cells = |l: &str| -> Vec<String> {
            let inside = l.split('│').nth(1).unwrap_or_default();
            inside.split_whitespace().map(str::to_string).collect()
        };
        (screen.lines().map(cells))
            .find(|c| c.first().map(String::as_str) == Some(name))
            .unwrap_or_else(|| panic!("no {name} row:\n{screen}"))
    };
    let sup = row("supervisor");
    assert_eq!(sup[sup.len() - 3], run.pid().to_string(), "{screen}");
    for name in ["plant", "controller", "estimator", "supervisor"] {
        let cols = row(name);
        let n = cols.len();
        let pid: i32 = cols[n - 3].parse().unwrap_or(0);
        let (cpu, rss): (f64, f64) = (cols[n - 2].parse().unwrap(), cols[n - 1].parse().unwrap());
        assert!(pid > 0 && (0.0..=200.0).contains(&cpu), "{name}: {cols:?}");
        assert!(rss > 1.0 && rss < 1024.0, "{name}: {rss} MiB\n{screen}");
    }
    run.expect_exit(0, Duration::from_secs(30));
    let rep = run.report();

    let mcap = run.report_dir().join("run.mcap");
    let end = std::process::Command::new(supervisor_bin())
        .args(["top", "--from"])
        .arg(&mcap)
        .arg("--print")
        .output()
        .unwrap();
    assert!(end.status.success(), "{end:?}");
    let screen = String::from_utf8(end.stdout).unwrap();
    let (k, w) = (
        rep.control.stiffness_estimate,
        rep.control.adaptive_gain_max,
    );
    for want in [
        format!("missed commands {}", rep.counts.missed_commands),
        format!("plant overruns {}", rep.counts.plant_overruns),
        format!("k_hat [{:.3}, {:.3}]", k[0], k[1]),
        format!("W max so far [{:.3}, {:.3}]", w[0], w[1]),
        " ended ".to_string(),
    ] {
        assert!(
            screen.contains(&want),
            "'{want}' not on the screen:\n{screen}"
        );
    }
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}
