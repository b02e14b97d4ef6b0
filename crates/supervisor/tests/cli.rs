//! The supervisor's command line. (Its presence also makes `cargo test` build the supervisor binary,
//! which the system tests in `crates/tests` start.)

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_supervisor");

#[test]
fn help_lists_the_subcommands_and_exit_codes() {
    let out = Command::new(BIN).arg("--help").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for w in ["run", "print-config", "Exit codes"] {
        assert!(text.contains(w), "{w} missing:\n{text}");
    }
    let out = Command::new(BIN).args(["run", "--help"]).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    for w in [
        "--preset",
        "--config",
        "--duration",
        "--report-dir",
        "--prefix",
        "--no-rt",
        "--bin-dir",
        "--inject",
    ] {
        assert!(text.contains(w), "{w} missing from run --help:\n{text}");
    }
}

#[test]
fn print_config_is_the_full_preset_as_toml() {
    for preset in [robot_config::Preset::Default, robot_config::Preset::Paper] {
        let out = Command::new(BIN)
            .args(["print-config", "--preset", &preset.to_string()])
            .output()
            .unwrap();
        assert!(out.status.success());
        let text = String::from_utf8(out.stdout).unwrap();
        let back = robot_config::Config::from_preset_and_toml(preset, &text, "stdout").unwrap();
        assert_eq!(back, robot_config::Config::preset(preset));
    }
}

#[test]
fn bad_usage_exits_2() {
    let out = Command::new(BIN)
        .args(["run", "--preset", "nope"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let out = Command::new(BIN)
        .args(["run", "--inject", "explode@1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("explode"));
    let out = Command::new(BIN)
        .args(["run", "--prefix", "has/slash"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}
