//! `top`'s dashboard of one run, fed over Zenoh: each stream of `robot-stack/<robot>/<run>/...`
//! given to the dashboard as the recording's channel of the same message (the payloads are the
//! same messages' JSON), an event line as the `foxglove.Log` the recording would hold.

use std::time::{Duration, Instant};

use ipc_types::fleet::Stream;
use robot_config::processes;
use serde_json::{Value, json};
use zenoh::Wait as _;

use super::{FleetError, zerr};
use stack_tools::top::Dashboard;

/// The recording's channel of a stream and the message as the dashboard reads it; None for the
/// bridge's own info (no channel) and for a payload that does not read.
pub fn as_recorded(stream: Stream, payload: &[u8]) -> Option<(String, Value)> {
    let v: Value = serde_json::from_slice(payload).ok()?;
    v.is_object().then_some(())?;
    let topic = |p: ipc_types::Process| processes::spec(p).topic.map(str::to_string);
    Some(match stream {
        Stream::Info => return None,
        Stream::State => (topic(ipc_types::Process::Plant)?, v),
        Stream::Command => (topic(ipc_types::Process::Controller)?, v),
        Stream::Profile => (topic(ipc_types::Process::Estimator)?, v),
        Stream::Heartbeat(p) => (processes::spec(p).heartbeat_topic.to_string(), v),
        Stream::Status => (processes::STATUS_TOPIC.to_string(), v),
        Stream::Event => {
            let kind = v.get("kind")?.as_str()?;
            let level = if kind == "safe-stop" { 4 } else { 2 };
            let log = json!({
                "name": format!("supervisor/{kind}"),
                "message": v.get("text").and_then(Value::as_str).unwrap_or(""),
                "level": level,
            });
            (processes::EVENTS_TOPIC.to_string(), log)
        }
    })
}

/// Subscribes to the run's streams.
pub fn subscribe(
    session: &zenoh::Session,
    robot: &str,
    run: &str,
) -> Result<
    zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    FleetError,
> {
    let key = format!("{}/{robot}/{run}/**", ipc_types::fleet::ROOT);
    session.declare_subscriber(key).wait().map_err(zerr)
}

/// One sample into the dashboard (what does not read is skipped; the fleet's table counts it).
pub fn feed(d: &mut Dashboard, s: &zenoh::sample::Sample) {
    let Some((_, _, stream)) = ipc_types::fleet::parse_stream_key(s.key_expr().as_str()) else {
        return;
    };
    if let Some((topic, v)) = as_recorded(stream, &s.payload().to_bytes()) {
        d.on_message(&topic, &v);
    }
}

/// The dashboard of `robot`'s `run` after `for_s` seconds of its streams.
pub fn snapshot(
    session: &zenoh::Session,
    robot: &str,
    run: &str,
    for_s: f64,
) -> Result<Dashboard, FleetError> {
    let sub = subscribe(session, robot, run)?;
    let mut d = Dashboard::new(&format!("zenoh {robot}/{run}"));
    let end = Instant::now() + Duration::from_secs_f64(for_s.clamp(0.0, 3600.0));
    while let Some(left) = end.checked_duration_since(Instant::now()) {
        if let Ok(Some(s)) = sub.recv_timeout(left.min(Duration::from_millis(100))) {
            feed(&mut d, &s);
        }
    }
    Ok(d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_stream_reads_as_its_recorded_channel() {
        let (t, _) = as_recorded(Stream::State, br#"{"seq":3}"#).unwrap();
        assert_eq!(t, "/plant/state");
        let (t, _) = as_recorded(Stream::Heartbeat(ipc_types::Process::Bridge), b"{}").unwrap();
        assert_eq!(t, "/heartbeats/bridge");
        let (t, v) = as_recorded(
            Stream::Event,
            br#"{"kind":"safe-stop","text":"SAFE STOP at 1 s: ControllerDied"}"#,
        )
        .unwrap();
        assert_eq!(t, processes::EVENTS_TOPIC);
        assert_eq!(v["name"], "supervisor/safe-stop");
        assert_eq!(v["message"], "SAFE STOP at 1 s: ControllerDied");
        assert!(as_recorded(Stream::Info, b"{}").is_none());
        assert!(as_recorded(Stream::Status, b"\xff").is_none());
        assert!(as_recorded(Stream::Command, b"[1]").is_none());
    }

    #[test]
    fn a_run_fed_over_zenoh_draws_as_top_draws_it() {
        let mut d = Dashboard::new("zenoh a/b");
        let (t, v) = as_recorded(
            Stream::State,
            br#"{"mode":"Running","missed_commands":17,"overruns":4}"#,
        )
        .unwrap();
        d.on_message(&t, &v);
        let s = stack_tools::top::render_text(&d, 120, 40);
        assert!(s.contains("missed commands 17"), "{s}");
    }
}
