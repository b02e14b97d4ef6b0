//! `stack-fleet` as a user meets it, directly and through `stack-tools fleet` (its presence also makes
//! `cargo test` build the binary, which the fleet's system tests run through `stack-tools`).

use std::path::{Path, PathBuf};
use std::process::Command;

const FLEET: &str = env!("CARGO_BIN_EXE_stack-fleet");

/// The `stack-tools` binary beside this one (the workspace's build puts both in one directory).
fn stack_tools() -> PathBuf {
    Path::new(FLEET).with_file_name("stack-tools")
}

#[test]
fn nothing_at_the_endpoint_is_exit_2_naming_it() {
    let out = Command::new(FLEET)
        .args(["--print", "--reach", "0.5", "--connect", "tcp/127.0.0.1:1"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("no Zenoh node reached at tcp/127.0.0.1:1"),
        "{err}"
    );
}

#[test]
fn stack_tools_fleet_is_this_binary_and_says_how_to_build_it_when_it_is_missing() {
    let tools = stack_tools();
    // `cargo test -p stack-fleet` alone builds no stack-tools: the workspace's test command does.
    assert!(
        tools.is_file(),
        "{} is not built: run `cargo test --release --workspace`",
        tools.display()
    );
    // Through stack-tools: the same answer, options anywhere on the line, exit code passed through.
    let out = Command::new(&tools)
        .args([
            "fleet",
            "--reach",
            "0.5",
            "--print",
            "--connect",
            "tcp/127.0.0.1:1",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("no Zenoh node reached"), "{err}");
    let help = Command::new(&tools)
        .args(["fleet", "--help"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&help.stdout).contains("--zenoh-config"));
    // A stack-tools with no stack-fleet beside it (the first command's build): exit 2, and how.
    let dir = std::env::temp_dir().join(format!("stack-fleet-cli-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir(&dir).unwrap();
    let alone = dir.join("stack-tools");
    std::fs::copy(&tools, &alone).unwrap();
    let out = Command::new(&alone)
        .args(["fleet", "--print"])
        .output()
        .unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("cargo build --release -p stack-fleet"),
        "{err}"
    );
}
