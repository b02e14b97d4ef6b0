//! stderr through `tracing`: `-q` says no news, `-v` the debug lines of every process,
//! `RUST_LOG=supervisor=debug` the supervisor's debug lines alone (a filter by target), every line
//! starts with its UTC time stamp, and `--log-time none` leaves the stamps out, in the children too;
//! `-v` says the monitor's decisions with their inputs, in event order.

mod common;

use std::time::Duration;

use common::*;

/// Whether `line` starts with an RFC 3339 UTC time stamp and a space (`2026-12-24T05:17:11.946974Z `).
fn stamped(line: &str) -> bool {
    let Some((stamp, _)) = line.split_once(' ') else {
        return false;
    };
    let b = stamp.as_bytes();
    stamp.len() >= 20
        && stamp.ends_with('Z')
        && b[4] == b'-'
        && b[7] == b'-'
        && b[10] == b'T'
        && b[13] == b':'
        && b[16] == b':'
        && b[..4].iter().all(u8::is_ascii_digit)
}

/// stderr of a 1 s run with `args` and `env`, which must exit 0.
fn said(prefix: &str, args: &[&str], env: &[(&str, &str)]) -> String {
    let mut all = vec!["--duration", "1"];
    all.extend_from_slice(args);
    let mut run = Run::start_with_env(prefix, &all, env);
    run.expect_exit(0, Duration::from_secs(60));
    run.stderr()
}

#[test]
fn levels_targets_and_time_stamps_are_as_asked() {
    let _g = serial();
    let prefix = unique_prefix("logging");
    let news = "supervisor: armed: the run begins";

    let normal = said(&prefix, &[], &[]);
    assert!(normal.contains(news), "{normal}");
    assert!(!normal.contains(": debug: "), "{normal}");
    for line in normal.lines() {
        assert!(stamped(line), "not stamped: {line:?}");
    }

    let quiet = said(&prefix, &["-q"], &[]);
    assert!(!quiet.contains(news), "{quiet}");
    assert!(!quiet.contains("stopped after"), "{quiet}");

    let verbose = said(&prefix, &["-v"], &[]);
    // The monitor's decisions, with their inputs, and the inputs of each stall's judgement.
    assert!(
        verbose.contains("supervisor: debug: decision at ")
            && verbose.contains("because the end was asked (inputs: tripped false, end asked true"),
        "{verbose}"
    );
    assert!(!normal.contains("decision at"), "{normal}");
    assert_in_event_order(&verbose);
    for who in [
        "supervisor",
        "plant-proc",
        "controller-proc",
        "estimator-proc",
    ] {
        assert!(
            verbose.contains(&format!("{who}: debug: ")),
            "{who}: {verbose}"
        );
    }

    let targeted = said(&prefix, &[], &[("RUST_LOG", "supervisor=debug")]);
    assert!(
        targeted.contains("supervisor: debug: started plant-proc"),
        "{targeted}"
    );
    assert!(targeted.contains(news), "{targeted}");
    assert!(!targeted.contains("plant-proc: debug: "), "{targeted}");

    let bare = said(&prefix, &["--log-time", "none"], &[]);
    assert!(bare.contains(news), "{bare}");
    for line in bare.lines() {
        assert!(!stamped(line), "stamped: {line:?}");
    }
    assert_no_trace(&prefix, Duration::from_secs(2));
}
