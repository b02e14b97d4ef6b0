//! The recording read by the official Python readers (`mcap` and `mcap-protobuf-support`), as a
//! Foxglove user's script reads it: `tools/mcap_check.py` checks every state of a 5 s run against
//! report.json, the schemas' units, the enums by name, the chunks' start times, the time order, the
//! events as `foxglove.Log`, the robot in 3D as Foxglove's own messages, the metadata record, and the
//! config and report attachments.
//!
//! Ignored by the plain `cargo test`, which needs nothing but Rust: it needs those Python packages.
//! `.ci/run` installs pinned versions in a virtual environment under target/ and runs it with
//! `MCAP_CHECK_PYTHON` set to that environment's interpreter.

mod common;

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use common::*;

/// The checker's exit status and its output.
fn mcap_check(dir: &Path) -> (Option<i32>, String) {
    let python = std::env::var_os("MCAP_CHECK_PYTHON").unwrap_or_else(|| "python3".into());
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tools/mcap_check.py");
    let out = Command::new(&python)
        .arg(script)
        .arg(dir)
        .output()
        .unwrap_or_else(|e| panic!("{}: {e}", python.to_string_lossy()));
    let text = String::from_utf8_lossy(&out.stdout) + String::from_utf8_lossy(&out.stderr);
    (out.status.code(), text.into_owned())
}

#[test]
#[ignore = "needs Python with mcap and mcap-protobuf-support: .ci/run installs them and runs it"]
fn the_python_mcap_reader_reads_every_state_of_a_5_s_run_with_units_and_named_enums() {
    let _g = serial();
    let prefix = unique_prefix("pyread");
    let (code, rep, run) = run_to_end(&prefix, &["--duration", "5"]);
    assert_eq!(code, Some(0), "{}", run.stderr());
    let dir = run.report_dir();
    let (status, out) = mcap_check(&dir);
    assert_eq!(status, Some(0), "{out}");
    let states = rep.recording.as_ref().expect("a recording").messages["/plant/state"];
    assert!(states >= 4_000, "{states} states in 5 s");
    assert!(out.contains(" 0 failures"), "{out}");

    // The checker can fail: one state more in the report than in the file is found.
    let mut report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("report.json")).unwrap()).unwrap();
    let received = report["counts"]["states_received"].as_u64().unwrap();
    report["counts"]["states_received"] = (received + 1).into();
    std::fs::write(dir.join("report.json"), report.to_string()).unwrap();
    let (status, out) = mcap_check(&dir);
    assert_eq!(status, Some(1), "{out}");
    assert!(out.contains(&format!("expected {}", received + 1)), "{out}");
    // The report the recording carries is not that one any more.
    let differs = "the attached report.json differs from report.json in ['counts']";
    assert!(out.contains(differs), "{out}");
    // And a config.toml that is not the one the recording carries.
    let toml = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    let changed = toml.replacen("period_us = 1000", "period_us = 500", 1);
    assert_ne!(changed, toml);
    std::fs::write(dir.join("config.toml"), changed).unwrap();
    let (status, out) = mcap_check(&dir);
    assert_eq!(status, Some(1), "{out}");
    assert!(out.contains("the attached config.toml is not"), "{out}");
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
#[ignore = "needs Python with mcap and mcap-protobuf-support: .ci/run installs them and runs it"]
fn a_killed_runs_files_once_recovered_pass_the_python_reader() {
    let _g = serial();
    let prefix = unique_prefix("pykilled");
    let mut run = Run::start(&prefix, &["--duration", "30"]);
    wait_status_lines(&run, 2, Duration::from_secs(30));
    run.signal(rt::sys::SIGKILL);
    run.wait(Duration::from_secs(5));
    let dir = run.report_dir();
    let (status, out) = mcap_check(&dir);
    assert_eq!(status, Some(1), "{out}");
    assert!(out.contains("no report.json"), "{out}");
    let recovered = Command::new(bin_dir().join("stack-tools"))
        .arg("recover")
        .arg(&dir)
        .output()
        .unwrap();
    assert_eq!(recovered.status.code(), Some(0), "{recovered:?}");
    let (status, out) = mcap_check(&dir);
    assert_eq!(status, Some(0), "{out}");
    assert!(out.contains(" 0 failures"), "{out}");
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(5));
}

/// The Python example of docs/ZENOH.md ("Reading it from Python"), as written there.
fn documented_python_subscriber() -> String {
    let md =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/ZENOH.md"))
            .unwrap();
    let section = md.split("## Reading it from Python").nth(1).unwrap();
    let code = section.split("```python\n").nth(1).unwrap();
    code.split("```").next().unwrap().to_string()
}

#[test]
#[ignore = "needs Python with eclipse-zenoh: .ci/run installs it and runs it"]
fn a_python_subscriber_reads_a_runs_status_as_json_by_its_declared_encoding_using_only_the_docs() {
    let _g = serial();
    let prefix = unique_prefix("pyzenoh");
    let e = common::fleet::free_endpoint();
    let cfg = common::fleet::robot_config(&prefix, "py-rig");
    let run = Run::start(
        &prefix,
        &["--duration", "10", "--config", &cfg, "--zenoh", &e],
    );
    let run_id = common::fleet::bridged_run_id(&run);
    let script = documented_python_subscriber().replace("tcp/127.0.0.1:7447", &e);
    assert!(
        script.contains(&e),
        "the docs' example names no endpoint to point at the run"
    );
    let python = std::env::var_os("MCAP_CHECK_PYTHON").unwrap_or_else(|| "python3".into());
    let mut child = Command::new(&python)
        .arg("-c")
        .arg(&script)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{}: {e}", python.to_string_lossy()));
    // A status comes once a second: 30 s is the whole margin of a stalled machine.
    let end = std::time::Instant::now() + Duration::from_secs(30);
    while child.try_wait().unwrap().is_none() && std::time::Instant::now() < end {
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = child.kill();
    let out = child.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout) + String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{text}");
    // `key timestamp rate worst`: the run's own key, an HLC stamp (`<time>/<zid>`), its figures.
    let line = text
        .lines()
        .find(|l| l.starts_with("robot-stack/"))
        .unwrap_or_else(|| panic!("{text}"));
    let f: Vec<&str> = line.split_whitespace().collect();
    assert_eq!(
        f[0],
        format!("robot-stack/py-rig/{run_id}/status"),
        "{line}"
    );
    assert!(f[1].contains('/'), "not a Zenoh timestamp: {line}");
    let rate: f64 = f[2].parse().unwrap_or_else(|_| panic!("{line}"));
    assert!(rate > 0.0, "{line}");
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(30));
}
