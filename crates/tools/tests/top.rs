//! `stack-tools top --from`: a file that is not a recording is refused with exit 2 and a reason,
//! never drawn as an empty dashboard.

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_stack-tools");

#[test]
fn top_from_a_file_that_is_not_a_recording_exits_2() {
    let fixture = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/report_fixture.json");
    let out = Command::new(BIN)
        .args(["top", "--from", fixture, "--print", "80x20"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("report_fixture.json: not an MCAP recording"),
        "{err}"
    );
    assert!(out.stdout.is_empty(), "drew a dashboard");
}
