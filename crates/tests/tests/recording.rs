//! The run's recording: run.mcap holds every plant state the supervisor saw (minus what it counted
//! as dropped), each channel with its schema, and recording costs the 1 kHz monitor no allocation.

mod common;

use std::time::Duration;

use common::*;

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
    assert_eq!(rep.hot_loop_allocations.supervisor_monitor, 0);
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
