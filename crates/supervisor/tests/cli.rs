//! The supervisor's command line. (Its presence also makes `cargo test` build the supervisor binary,
//! which the system tests in `crates/tests` start.)

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_supervisor");

#[test]
fn help_lists_the_subcommands_and_exit_codes() {
    let out = Command::new(BIN).arg("--help").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for w in ["run", "simulate", "print-config", "Exit codes"] {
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

#[test]
fn simulate_writes_its_outputs() {
    let dir = std::env::temp_dir().join(format!("robot-stack-test-sim-{}", std::process::id()));
    let out = Command::new(BIN)
        .args(["simulate", "--duration", "3", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in [
        "timeseries.csv",
        "summary.json",
        "fig3_estimation.png",
        "fig8_desired_tracking_force.png",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["preset"], "default");
    assert_eq!(s["periods"], 3000);
    let _ = std::fs::remove_dir_all(&dir);
}
