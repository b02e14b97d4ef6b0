//! The binary's command line: `--help` tells the truth, and a missing run prefix is a usage error.

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_plant-proc");

#[test]
fn help_names_every_option() {
    let out = Command::new(BIN).arg("--help").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for opt in ["--prefix", "--config", "--ipc-root", "--no-rt"] {
        assert!(text.contains(opt), "{opt} missing from --help:\n{text}");
    }
}

#[test]
fn missing_prefix_is_a_usage_error() {
    let out = Command::new(BIN).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--prefix"));
}

#[test]
fn unreadable_config_is_refused_with_its_path() {
    let out = Command::new(BIN)
        .args([
            "--prefix",
            "cli_test",
            "--ipc-root",
            "/nonexistent",
            "--config",
            "/nonexistent/x.toml",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/x.toml"));
}
