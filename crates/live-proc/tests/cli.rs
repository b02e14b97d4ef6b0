//! `live-proc` is started by `supervisor run --live` with its listening socket and its link as
//! descriptors 3 and 4 (the live view itself is tested through the supervisor, in
//! `system-tests/tests/live.rs`). Started by hand, without them, it refuses with exit 2 and says
//! how it is meant to be started.

use std::process::{Command, Stdio};

fn live_proc() -> Command {
    Command::new(env!("CARGO_BIN_EXE_live-proc"))
}

#[test]
fn started_by_hand_it_refuses_and_says_who_starts_it() {
    let out = live_proc()
        .args(["--prefix", "byhand"])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("live-proc: error: run byhand: descriptor "),
        "{err}"
    );
    assert!(err.contains("`supervisor run --live`"), "{err}");
}

#[test]
fn a_prefix_is_required_and_checked() {
    let none = live_proc().output().unwrap();
    assert_eq!(none.status.code(), Some(2));
    let bad = live_proc().args(["--prefix", "../x"]).output().unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--prefix"));
}
