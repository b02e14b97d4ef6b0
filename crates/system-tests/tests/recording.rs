//! The run's recording: run.mcap holds every plant state the supervisor saw (minus what it counted
//! as dropped), each channel with its schema, and recording costs the 1 kHz monitor no allocation;
//! events go to stderr, events.jsonl and the recording as they happen; every report has its
//! latency plot.

mod common;

use std::time::Duration;

use std::collections::BTreeMap;

use common::scene::{SceneCheck, assert_layout_topics_recorded};
use common::*;
use ipc_types::Loop;

#[test]
fn a_5_s_runs_mcap_holds_every_state_with_every_channels_schema() {
    let _g = serial();
    let prefix = unique_prefix("mcap");
    let (code, rep, run) = run_to_end(
        &prefix,
        &["--duration", "5", "--inject", "kill:estimator@2"],
    );
    assert_eq!(code, Some(0), "{}", run.stderr());
    let rec = rep.recording.clone().expect("recording in the report");
    let bytes = std::fs::read(run.report_dir().join("run.mcap")).unwrap();
    assert_eq!(bytes.len() as u64, rec.bytes);
    let mut per_topic: std::collections::BTreeMap<String, u64> = Default::default();
    let mut last_time: std::collections::BTreeMap<String, u64> = Default::default();
    let mut scene = SceneCheck::new(&run.report_dir());
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let topic = m.channel.topic.clone();
        let schema = m
            .channel
            .schema
            .as_ref()
            .expect("every channel has a schema");
        check_schema(&topic, schema);
        let v = report_format::Decoder::for_channel(&m.channel)
            .unwrap()
            .decode(&m.data)
            .unwrap_or_else(|| panic!("{topic}: a message that does not decode"));
        check_message(&topic, &v);
        scene.message(&topic, m.log_time, &v);
        // In time order per channel (the events too: they are held back to be sorted).
        let last = last_time.insert(topic.clone(), m.log_time).unwrap_or(0);
        assert!(m.log_time >= last, "{topic}: {} after {last}", m.log_time);
        *per_topic.entry(topic).or_default() += 1;
    }
    // A status a second (5 s armed; a stalled second may be late).
    assert!(per_topic["/supervisor/status"] >= 3, "{per_topic:?}");
    // One heartbeat channel per process, each with its own process's heartbeats.
    for p in ["plant", "controller", "estimator"] {
        assert!(per_topic[&format!("/heartbeats/{p}")] >= 5, "{per_topic:?}");
    }
    let states = per_topic["/plant/state"];
    assert_eq!(
        states + rec.dropped["/plant/state"],
        rep.counts.states_received,
        "{per_topic:?} {rec:?}"
    );
    assert_eq!(per_topic, rec.messages);
    assert!(rec.complete && rec.error.is_none(), "{rec:?}");
    // The timeline starts at the first message: no chunk starts at time 0.
    let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
    assert!(!summary.chunk_indexes.is_empty());
    for c in &summary.chunk_indexes {
        assert!(c.message_start_time > 1 << 60, "a chunk starts at {c:?}");
    }
    assert_report_attached(&bytes, &summary, &run.report_dir());
    // The robot in 3D at its default rate, every frame from the state of its time.
    let frames = scene.assert_drawn(
        f64::from(supervisor::record::scene::DEFAULT_SCENE_HZ),
        true,
        0,
    );
    assert!(frames >= 10, "{frames} frames in 5 s");
    assert_layout_topics_recorded(&per_topic);
    // The estimator's death and restart are events of the recording.
    assert!(per_topic["/supervisor/events"] >= 3, "{per_topic:?}");
    // Handing messages to the recorder allocates nothing in the monitor.
    assert_eq!(rep.hot_loop_allocations[Loop::Monitor], 0);
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));

    // --no-record: no file, no recording in the report.
    let (code, rep, run) = run_to_end(&prefix, &["--duration", "1", "--no-record"]);
    assert_eq!(code, Some(0), "{}", run.stderr());
    assert!(rep.recording.is_none());
    assert!(!run.report_dir().join("run.mcap").exists());
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

/// The recording carries its config and, at its end, its report: report.json as it stood when the
/// recording closed, the same as the file but for the file's final size and state.
fn assert_report_attached(bytes: &[u8], summary: &mcap::Summary, dir: &std::path::Path) {
    let names: Vec<&str> = (summary.attachment_indexes.iter())
        .map(|a| a.name.as_str())
        .collect();
    assert_eq!(names, ["config.toml", "report.json"]);
    let index = &summary.attachment_indexes[1];
    assert_eq!(index.media_type, "application/json");
    let attached = mcap::read::attachment(bytes, index).unwrap();
    let strip = |mut v: serde_json::Value| {
        for key in ["bytes", "complete", "error"] {
            v["recording"].as_object_mut().unwrap().remove(key);
        }
        v
    };
    let theirs: serde_json::Value = serde_json::from_slice(&attached.data).unwrap();
    let ours: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    assert!(theirs["recording"]["bytes"].as_u64() < ours["recording"]["bytes"].as_u64());
    assert_eq!(strip(theirs), strip(ours));
}

/// A schema's fields: name -> (description, enum names), from a JSON Schema or from a protobuf
/// descriptor set (its comments, its enums).
fn fields_of(schema: &mcap::Schema) -> BTreeMap<String, (String, Vec<String>)> {
    if schema.encoding == "jsonschema" {
        let s: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
        let props = s["properties"].as_object().cloned().unwrap_or_default();
        let names = |e: &serde_json::Value| {
            let all = e.as_array().into_iter().flatten();
            all.filter_map(|n| Some(n.as_str()?.to_string())).collect()
        };
        return (props.iter())
            .map(|(k, v)| {
                let d = v["description"].as_str().unwrap_or_default().to_string();
                (k.clone(), (d, names(&v["enum"])))
            })
            .collect();
    }
    assert_eq!(schema.encoding, "protobuf", "{}", schema.name);
    let set: prost_types::FileDescriptorSet = prost::Message::decode(&schema.data[..]).unwrap();
    let file = &set.file[0];
    let msg = &file.message_type[0];
    assert_eq!(schema.name, format!("{}.{}", file.package(), msg.name()));
    let comments = &file.source_code_info.as_ref().unwrap().location;
    (msg.field.iter().enumerate())
        .map(|(i, f)| {
            let at = [4, 0, 2, i as i32];
            let d = comments.iter().find(|l| l.path == at);
            let d = d.map(|l| l.leading_comments().trim().to_string());
            let wrapper = f.type_name().rsplit('.').nth(1).unwrap_or_default();
            let names = (msg.nested_type.iter())
                .filter(|n| !f.type_name().is_empty() && n.name() == wrapper)
                .flat_map(|n| n.enum_type[0].value.iter().map(|v| v.name().to_string()))
                .collect();
            (f.name().to_string(), (d.unwrap_or_default(), names))
        })
        .collect()
}

/// A channel's schema: protobuf from the message types (units in the comments, enums named), JSON
/// Schema for the status, Foxglove's `foxglove.Log` for the events, its `foxglove.SceneUpdate` and
/// `foxglove.FrameTransform` for the robot in 3D.
fn check_schema(topic: &str, schema: &mcap::Schema) {
    if let Some(name) = [
        ("/robot/scene", "foxglove.SceneUpdate"),
        ("/robot/tf", "foxglove.FrameTransform"),
    ]
    .iter()
    .find_map(|(t, n)| (*t == topic).then_some(*n))
    {
        // Foxglove's own schema (from the `foxglove` crate), which its 3D panel draws.
        assert_eq!(
            (schema.name.as_str(), schema.encoding.as_str()),
            (name, "protobuf")
        );
        return;
    }
    let p = fields_of(schema);
    assert!(!p.contains_key("_pad"), "{topic}: {p:?}");
    let described = |f: &str, unit: &str| {
        let d = p.get(f).map(|(d, _)| d.as_str()).unwrap_or_default();
        assert!(d.contains(unit), "{topic}.{f}: '{d}' has no unit {unit}");
    };
    let named = |f: &str, name: &str| {
        let names = p.get(f).map(|(_, n)| n.clone()).unwrap_or_default();
        assert!(names.iter().any(|n| n == name), "{topic}.{f}: {names:?}");
    };
    match topic {
        "/plant/state" => {
            assert_eq!(schema.name, "ipc_types.PlantState");
            described("t", ", s.");
            described("x", ", m.");
            described("tau", ", N m.");
            named("mode", "Braking");
            named("brake_cause", "OutOfWorkspace");
        }
        "/controller/command" => {
            assert_eq!(schema.name, "ipc_types.ControlCommand");
            described("tde_error", "m/s^2");
            described("admittance_trajectory", ", m.");
        }
        "/estimator/impedance" => described("stiffness_estimate", "N/m"),
        "/supervisor/events" => assert_eq!(schema.name, "foxglove.Log"),
        "/supervisor/status" => {
            assert_eq!(schema.name, "SupervisorStatus");
            described("rate_hz", "Hz");
            described("worst_wake_us", "us");
        }
        t if t.starts_with("/heartbeats/") => {
            assert_eq!(schema.name, "ipc_types.Heartbeat");
            named("state", "Running");
            named("process", "controller");
        }
        t => panic!("unexpected channel {t}"),
    }
}

/// A message: enums by name, no number a JavaScript reader would round (above 2^53), the events
/// as `foxglove.Log`, each heartbeat on its own process's channel.
fn check_message(topic: &str, v: &serde_json::Value) {
    fn numbers_fit(v: &serde_json::Value) -> bool {
        match v {
            serde_json::Value::Number(n) => n.as_u64().is_none_or(|u| u < 1 << 53),
            serde_json::Value::Array(a) => a.iter().all(numbers_fit),
            serde_json::Value::Object(o) => o.values().all(numbers_fit),
            _ => true,
        }
    }
    assert!(numbers_fit(v), "{topic}: {v}");
    match topic {
        "/plant/state" => assert!(v["mode"].is_string() && v["brake_cause"].is_string(), "{v}"),
        "/supervisor/events" => {
            assert!(
                v["timestamp"]["sec"].as_u64().unwrap() > 1_600_000_000,
                "{v}"
            );
            assert!((1..=5).contains(&v["level"].as_u64().unwrap()), "{v}");
            assert!(!v["message"].as_str().unwrap().is_empty(), "{v}");
        }
        t if t.starts_with("/heartbeats/") => {
            assert_eq!(format!("/heartbeats/{}", v["process"].as_str().unwrap()), t);
            assert!(v["fifo"].is_boolean(), "{v}");
        }
        _ => {}
    }
}

/// Each event but the stalls and the decisions (debug lines, which `-v` says) is a line of `err`.
fn assert_each_on_stderr(events: &[serde_json::Value], err: &str) {
    for e in (events.iter()).filter(|e| e["kind"] != "stall" && e["kind"] != "decision") {
        let line = format!("supervisor: {}", e["text"].as_str().unwrap());
        assert!(err.contains(&line), "{line} not on stderr:\n{err}");
    }
}

/// The events of a run with two faults, in `events.jsonl`, on stderr and in the recording.
/// The streak of stale commands that the controller's stop caused, the first one after that stop's
/// event (a host that steals a CPU may cause a short one of its own earlier), told whole: its ticks
/// and its end. Returns the stop event's index.
fn assert_streak_after_stop(events: &[serde_json::Value], kinds: &[&str]) -> usize {
    let stop = (events.iter())
        .position(|e| e["kind"] == "fault" && e["signal"] == rt::sys::SIGSTOP)
        .unwrap_or_else(|| panic!("no stop event: {kinds:?}"));
    let streak = (events[stop..].iter())
        .find(|e| e["kind"] == "missed-commands")
        .unwrap_or_else(|| panic!("no stale commands after the stop: {kinds:?}"));
    let ticks = streak["plant_ticks"].as_u64().unwrap();
    // Stopped 8 ms at 1 kHz: about 8 stale ticks; fewer than the 20 that trip.
    assert!((3..20).contains(&ticks), "{streak}");
    // Its end is the plant's simulated time, which keeps to the armed time (both start at arming)
    // but for the stalls the plant pauses through (this run's own, as measured); 0.1 s more for the
    // monitor's reading and the periods the overrun policy skips.
    let stalled_s: f64 = (events.iter())
        .filter(|e| e["kind"] == "stall")
        .map(|e| e["length_ms"].as_f64().unwrap() / 1e3)
        .sum();
    let ended = streak["sim_time_s"].as_f64().unwrap();
    let read = streak["at_s"].as_f64().unwrap();
    assert!(
        ended > 0.0 && (read - ended).abs() <= 0.1 + stalled_s,
        "{streak}"
    );
    stop
}

#[test]
fn events_are_written_as_they_happen_to_stderr_events_jsonl_and_the_recording() {
    let _g = serial();
    let prefix = unique_prefix("events");
    let (code, rep, run) = run_to_end(
        &prefix,
        &[
            "--duration",
            "3",
            "--inject",
            "kill:estimator@1",
            "--inject",
            "stop:controller@2+0.008",
        ],
    );
    assert_eq!(code, Some(0), "{}", run.stderr());
    let text = std::fs::read_to_string(run.report_dir().join("events.jsonl")).unwrap();
    let events: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let kinds: Vec<&str> = events.iter().map(|e| e["kind"].as_str().unwrap()).collect();
    // In time order, each with the run's time and the UTC time.
    let at: Vec<f64> = events.iter().map(|e| e["at_s"].as_f64().unwrap()).collect();
    assert!(at.windows(2).all(|w| w[0] <= w[1]), "{at:?}");
    for e in &events {
        let utc = e["utc"].as_str().unwrap_or_default();
        assert!(utc.starts_with("20") && utc.ends_with('Z'), "{e}");
    }
    let first = |kind: &str| {
        events
            .iter()
            .position(|e| e["kind"] == kind)
            .unwrap_or_else(|| panic!("no {kind} event: {kinds:?}"))
    };
    assert_eq!(events[0]["kind"], "phase", "{kinds:?}");
    // In the order they happened: the fault, the estimator's death (with its signal), its restart,
    // the controller stopped, the streak of stale commands it caused, the shutdown.
    let died = &events[first("child-exited")];
    assert_eq!(died["process"], "estimator");
    assert_eq!(died["signal"], 9);
    assert!(first("fault") < first("child-exited"));
    assert!(first("child-exited") <= first("restart"));
    let stop = assert_streak_after_stop(&events, &kinds);
    assert!(first("restart") < stop, "{kinds:?}");
    // The shutdown is the last phase event (a stall may still be classified after it).
    let shutdown = events.iter().rposition(|e| e["kind"] == "phase").unwrap();
    assert!(
        events[shutdown]["text"]
            .as_str()
            .unwrap()
            .starts_with("shutting down")
    );
    assert!(first("missed-commands") < shutdown, "{kinds:?}");
    let at: Vec<f64> = events.iter().map(|e| e["at_s"].as_f64().unwrap()).collect();
    assert!(at.iter().all(|t| (0.0..4.0).contains(t)), "{at:?}");
    // Each event a line on stderr too (nothing here is held back: a few of each kind).
    assert_each_on_stderr(&events, &run.stderr());
    // And every one in the recording, or counted as dropped there.
    let rec = rep.recording.clone().expect("recording");
    assert_eq!(
        rec.messages["/supervisor/events"] + rec.dropped["/supervisor/events"],
        events.len() as u64
    );
    assert!(
        rep.files.iter().any(|f| f == "events.jsonl"),
        "{:?}",
        rep.files
    );
    // The latency plot of the report.
    let png = std::fs::read(run.report_dir().join("latency.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert!(
        rep.files.iter().any(|f| f == "latency.png"),
        "{:?}",
        rep.files
    );
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

/// The hidden files (a temporary file is one) of a report directory.
fn hidden_files(dir: &std::path::Path) -> Vec<String> {
    (std::fs::read_dir(dir).unwrap().flatten())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect()
}

/// The states of a recording cut short, as the standard reader streams them up to its last
/// complete chunk: how many, and the log time of the last (ns since 1970).
fn states_until_cut(bytes: &[u8]) -> (u64, u64) {
    let (mut n, mut last) = (0, 0);
    for m in mcap::MessageStream::new(bytes).unwrap() {
        let Ok(m) = m else { break };
        if m.channel.topic == "/plant/state" {
            n += 1;
            last = m.log_time;
        }
    }
    (n, last)
}

/// Whether the events.jsonl of `dir` holds a stall of at least `ms`.
fn long_stall_in_events(dir: &std::path::Path, ms: f64) -> bool {
    let text = std::fs::read_to_string(dir.join("events.jsonl")).unwrap_or_default();
    text.lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .any(|e| e["kind"] == "stall" && e["length_ms"].as_f64().is_some_and(|l| l >= ms))
}

/// A supervisor SIGKILLed in the middle of its run, five times in a row at different moments,
/// leaves each time a run.mcap that the standard reader reads up to its last complete chunk (a
/// chunk is written every second), and no temporary file; the next run replaces it.
#[test]
fn a_supervisor_killed_mid_run_leaves_a_readable_recording_and_no_temporary_file() {
    let _g = serial();
    let prefix = unique_prefix("crashrec");
    let kept = scratch(&format!("{prefix}-recovered"));
    for i in 0..5u64 {
        let mut run = Run::start(&prefix, &["--duration", "30"]);
        wait_status_lines(&run, 2, Duration::from_secs(30));
        std::thread::sleep(Duration::from_millis(173 * i));
        let killed_at = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos() as u64;
        run.signal(rt::sys::SIGKILL);
        run.wait(Duration::from_secs(5));
        let bytes = std::fs::read(run.report_dir().join("run.mcap")).unwrap();
        let (states, last) = states_until_cut(&bytes);
        // At least a second of states (two status lines: two seconds armed), and at most about a
        // second lost (3 s allowed on a machine that stalls).
        assert!(states >= 500, "kill {i}: {states} states read back");
        let lost_s = killed_at.saturating_sub(last) as f64 * 1e-9;
        assert!(
            lost_s < 3.0,
            "kill {i}: the last state read back is {lost_s:.3} s old"
        );
        // And it replays up to its cut, saying so: every command read back is the cores' own.
        let r = stack_tools::replay::replay(&bytes, "killed", None).unwrap();
        assert!(r.cut.is_some(), "kill {i}: {}", r.text());
        assert!(r.text().contains("the recording is cut"), "{}", r.text());
        assert!(r.all_equal(), "kill {i}: {}", r.text());
        // Up to its cut, or to a gap a long stall of the run left: a steal of the supervisor's CPU
        // can overrun its subscriber's buffer (found under steals at 7eb0d1b: 12 profiles lost).
        // A killed run writes no report, but its events.jsonl, flushed line by line, has the
        // stalls.
        let stalled = long_stall_in_events(&run.report_dir(), 50.0);
        assert!(
            r.controller.compared >= 400 || (r.controller.compared >= 100 && stalled),
            "kill {i}: {}",
            r.text()
        );
        let hidden = hidden_files(&run.report_dir());
        assert!(hidden.is_empty(), "kill {i}: {hidden:?}");
        // The interval logs were written as the run went: a second or more of intervals is there.
        let hlog = std::fs::read(run.report_dir().join("plant_wake_latency.hlog")).unwrap();
        let intervals = intervals_of(&hlog);
        assert!(
            intervals >= 1,
            "kill {i}: {intervals} intervals in the live .hlog"
        );
        if i == 0 {
            assert_recovered_whole(&run.report_dir(), states);
            std::fs::copy(
                run.report_dir().join("report.json"),
                kept.join("report.json"),
            )
            .unwrap();
        }
        // The children end with their supervisor; its run directory is the next run's to sweep.
        let t = std::time::Instant::now();
        while !system_tests::processes_of(&prefix).is_empty() {
            assert!(
                t.elapsed() < Duration::from_secs(5),
                "kill {i}: children left"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    let (code, rep, run) = run_to_end(&prefix, &["--duration", "1"]);
    assert_eq!(code, Some(0), "{}", run.stderr());
    assert!(rep.recording.is_some_and(|r| r.complete));
    // The recovered report compares with a finished run's, as any report does.
    let out = std::process::Command::new(supervisor_bin())
        .arg("compare")
        .arg(&kept)
        .arg(run.report_dir())
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("plant_wake_latency"), "{text}");
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

/// `stack-tools recover` makes the cut recording of `dir` whole (its `states` kept, with MCAP's
/// summary, the cut file kept beside it; a second pass leaves it as it is), and `stack-plot` draws
/// the run from its `.hlog` files, as a killed supervisor writes no `.hgrm`.
fn assert_recovered_whole(dir: &std::path::Path, states: u64) {
    let tool = |bin: &str, args: &[&std::ffi::OsStr]| {
        let out = std::process::Command::new(bin_dir().join(bin))
            .args(args)
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout).into_owned()
            + &String::from_utf8_lossy(&out.stderr);
        (out.status.code(), text)
    };
    let cut = std::fs::read(dir.join("run.mcap")).unwrap();
    assert!(
        mcap::Summary::read(&cut).map_or(true, |s| s.is_none()),
        "a summary before?"
    );
    let recover = [std::ffi::OsStr::new("recover"), dir.as_os_str()];
    let (code, out) = tool("stack-tools", &recover);
    assert_eq!(code, Some(0), "{out}");
    assert!(out.contains("rewritten with its summary"), "{out}");
    let whole = std::fs::read(dir.join("run.mcap")).unwrap();
    let summary = mcap::Summary::read(&whole).unwrap().expect("a summary");
    let stats = summary.stats.expect("statistics");
    let state_channel = (summary.channels.values())
        .find(|c| c.topic == "/plant/state")
        .unwrap()
        .id;
    assert_eq!(stats.channel_message_counts[&state_channel], states);
    assert_eq!(states_until_cut(&whole).0, states);
    assert_eq!(std::fs::read(dir.join("run.mcap.cut")).unwrap(), cut);
    // The config attachment and the metadata record came along (the report is attached at the
    // end of a run: a killed one has none).
    assert_eq!(summary.attachment_indexes.len(), 1);
    assert!(!summary.metadata_indexes.is_empty());
    // A report.json rebuilt from the recording and the interval logs, marked as recovered.
    assert!(out.contains("report.json rebuilt"), "{out}");
    let rep: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    assert_eq!(rep["outcome"], "cut", "{rep}");
    assert_eq!(rep["recovered"]["from"], "run.mcap", "{rep}");
    assert!(
        !rep["recovered"]["not_rebuilt"]
            .as_array()
            .unwrap()
            .is_empty()
    );
    assert_eq!(rep["counts"]["states_received"], states, "{rep}");
    assert_eq!(
        rep["recording"]["messages"]["/plant/state"], states,
        "{rep}"
    );
    assert!(
        rep["metrics"]["plant_wake_latency"]["count"]
            .as_u64()
            .unwrap_or(0)
            > 0,
        "{rep}"
    );
    // At least the states' own span after the arming (a stall only makes the wall-clock time longer).
    let cut_at = rep["recovered"]["cut_at_s"].as_f64().unwrap();
    assert!(
        cut_at >= 0.9e-3 * (states - 1) as f64,
        "cut at {cut_at} s, {states} states"
    );
    // The dashboard of the file says it was cut, and when.
    let file = dir.join("run.mcap");
    let top = [
        std::ffi::OsStr::new("top"),
        std::ffi::OsStr::new("--from"),
        file.as_os_str(),
        std::ffi::OsStr::new("--print"),
    ];
    let (code, out) = tool("stack-tools", &top);
    assert_eq!(code, Some(0), "{out}");
    assert!(out.contains("cut at "), "{out}");
    let (code, out) = tool("stack-tools", &recover);
    assert_eq!(code, Some(0), "{out}");
    assert!(out.contains("is whole"), "{out}");
    assert!(!dir.join("plant_wake_latency.hgrm").exists());
    let plot = [std::ffi::OsStr::new("run"), dir.as_os_str()];
    let (code, out) = tool("stack-plot", &plot);
    assert_eq!(code, Some(0), "{out}");
    let png = std::fs::read(dir.join("latency.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
}

/// The intervals of an `.hlog` (HdrHistogram's reader, which checks each line and histogram).
fn intervals_of(hlog: &[u8]) -> usize {
    use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
    IntervalLogIterator::new(hlog)
        .map(|e| e.expect("an .hlog line HdrHistogram reads"))
        .filter(|e| matches!(e, LogEntry::Interval(_)))
        .count()
}

/// Unmounts a test's small tmpfs, whatever the test's end.
struct Mounted(std::path::PathBuf);

impl Drop for Mounted {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(&self.0).status();
        let _ = std::fs::remove_dir(&self.0);
    }
}

/// A report directory on a disk that fills during the run (a 2 MiB tmpfs; root): the recording
/// ends early and says why, run.mcap is cut back to its last complete chunk and reads back, no
/// partial or temporary file is left, and the report itself is still written in the room the
/// supervisor reserved for it (1 MiB).
#[test]
fn a_disk_that_fills_cuts_the_recording_back_to_its_last_complete_chunk() {
    let _g = serial();
    let prefix = unique_prefix("fullrec");
    let disk = std::env::temp_dir().join(format!("robot-stack-test-{prefix}-disk"));
    std::fs::create_dir_all(&disk).unwrap();
    let mounted = std::process::Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=2m,mode=0755", "tmpfs"])
        .arg(&disk)
        .status()
        .expect("mount");
    assert!(mounted.success(), "mounting a tmpfs needs root");
    let disk = Mounted(disk);
    let report = disk.0.join("report");
    let mut run = Run::start_full(&prefix, &["--duration", "8"], &[], Some(&report));
    run.expect_exit(0, Duration::from_secs(60));
    let text = std::fs::read_to_string(report.join("report.json")).unwrap();
    let rep: supervisor::report::RunReport = serde_json::from_str(&text).unwrap();
    let rec = rep.recording.expect("the recording's report");
    assert!(!rec.complete, "{rec:?}");
    let error = rec.error.unwrap_or_default();
    assert!(error.contains("No space left"), "{error}");
    assert!(run.stderr().contains("the recording ended early"));
    let bytes = std::fs::read(report.join("run.mcap")).unwrap();
    assert_eq!(bytes.len() as u64, rec.bytes);
    // Cut at a chunk's end: every record reads back, nothing partial after the last chunk.
    let (states, _) = states_until_cut(&bytes);
    assert!(states >= 500, "{states} states read back");
    let all_read = mcap::MessageStream::new(&bytes).unwrap().all(|m| m.is_ok());
    assert!(all_read, "a partial record after the last chunk");
    let hidden = hidden_files(&report);
    assert!(hidden.is_empty(), "{hidden:?}");
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

/// The names of a process's threads (procfs, /proc/PID/task/*/comm).
fn thread_names(pid: i32) -> Vec<String> {
    let p = procfs::process::Process::new(pid).unwrap();
    p.tasks()
        .unwrap()
        .filter_map(|t| t.ok()?.stat().ok().map(|s| s.comm))
        .collect()
}

/// The recording is compressed on the recorder's own thread (where it is placed, away from the
/// loops, at the housekeeping priority), not by compression workers beside it, and the report says
/// what that thread cost.
#[test]
fn the_recording_is_compressed_on_its_own_thread_and_its_cost_reported() {
    let _g = serial();
    let prefix = unique_prefix("recthread");
    let mut run = Run::start(&prefix, &["--duration", "4"]);
    wait_status_lines(&run, 2, Duration::from_secs(30));
    let names = thread_names(run.pid());
    assert!(names.iter().any(|n| n == "record"), "{names:?}");
    // The main thread is the one thread with the process's name; every other one is named.
    let unnamed = names.iter().filter(|n| *n == "supervisor").count();
    assert_eq!(unnamed, 1, "{names:?}");
    assert!(
        run.wait(Duration::from_secs(30)).success(),
        "{}",
        run.stderr()
    );
    let rec = run.report().recording.expect("a recording");
    // The thread did work, and a bounded part of its time: generous bounds, for a noisy machine.
    assert!(rec.cpu_s > 0.0 && rec.wall_s >= 3.5, "{rec:?}");
    assert!(rec.cpu_s < 0.5 * rec.wall_s, "{rec:?}");
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}
