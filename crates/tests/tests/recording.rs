//! The run's recording: run.mcap holds every plant state the supervisor saw (minus what it counted
//! as dropped), each channel with its schema, and recording costs the 1 kHz monitor no allocation;
//! events go to stderr, events.jsonl and the recording as they happen; every report has its
//! latency plot.

mod common;

use std::time::Duration;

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
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m
            .channel
            .schema
            .as_ref()
            .expect("every channel has a schema");
        assert_eq!(schema.encoding, "jsonschema");
        assert!(!schema.data.is_empty());
        assert_eq!(m.channel.message_encoding, "json");
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        assert!(v.is_object());
        *per_topic.entry(m.channel.topic.clone()).or_default() += 1;
    }
    let states = per_topic["/plant/state"];
    assert_eq!(
        states + rec.dropped["/plant/state"],
        rep.counts.states_received,
        "{per_topic:?} {rec:?}"
    );
    assert_eq!(per_topic, rec.messages);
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

/// The events of a run with two faults, in `events.jsonl`, on stderr and in the recording.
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
    // The streak of stale commands the controller's stop caused is the first one after that stop's
    // event (a host that steals a CPU may cause a short one of its own earlier).
    let stop = (events.iter())
        .position(|e| e["kind"] == "fault" && e["signal"] == rt::sys::SIGSTOP)
        .unwrap_or_else(|| panic!("no stop event: {kinds:?}"));
    let streak = (events[stop..].iter())
        .find(|e| e["kind"] == "missed-commands")
        .unwrap_or_else(|| panic!("no stale commands after the stop: {kinds:?}"));
    let ticks = streak["plant_ticks"].as_u64().unwrap();
    // Stopped 8 ms at 1 kHz: about 8 stale ticks; fewer than the 20 that trip.
    assert!((3..20).contains(&ticks), "{streak}");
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
    let err = run.stderr();
    for e in events.iter().filter(|e| e["kind"] != "stall") {
        let line = format!("supervisor: {}", e["text"].as_str().unwrap());
        assert!(err.contains(&line), "{line} not on stderr:\n{err}");
    }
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
