//! The `simulate` binary writes its outputs and refuses bad input.

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_simulate");

#[test]
fn simulate_writes_its_outputs() {
    let dir = std::env::temp_dir().join(format!("robot-stack-test-sim-{}", std::process::id()));
    let out = Command::new(BIN)
        .args(["--duration", "3", "--out"])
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
        "fig7_admittance_tracking.png",
        "fig7b_tde_error.png",
        "fig8_desired_tracking_force.png",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["preset"], "default");
    assert_eq!(s["periods"], 3000);
    assert!(
        s["axes"][0]["e_im_rms_n"]
            .as_f64()
            .is_some_and(f64::is_finite)
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_bad_duration_or_config_is_a_usage_error() {
    let out = Command::new(BIN).arg("--duration=-1").output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--duration"));
    let out = Command::new(BIN)
        .args(["--config", "/nonexistent/x.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/x.toml"));
}
