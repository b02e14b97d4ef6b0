//! The `stack-plot` binary draws a report directory's percentile plot and refuses bad input. (Its
//! being an integration test also makes `cargo test` build the binary that `supervisor run` and
//! `supervisor compare --plot` run.)

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_stack-plot");

fn hgrm(p50: f64) -> String {
    format!(
        "       Value     Percentile TotalCount 1/(1-Percentile)\n\n\
         {:12.3} 0.000000000000          1           1.00\n\
         {:12.3} 0.500000000000         50           2.00\n\
         {:12.3} 1.000000000000        100\n",
        p50 / 2.0,
        p50,
        p50 * 8.0
    )
}

#[test]
fn stack_plot_draws_latency_png_and_refuses_bad_usage() {
    let dir = std::env::temp_dir().join(format!("robot-stack-test-plot-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    for m in report_format::Metric::ALL {
        std::fs::write(dir.join(format!("{}.hgrm", m.name())), hgrm(20.0)).unwrap();
    }
    let out = Command::new(BIN).arg("run").arg(&dir).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let png = std::fs::read(dir.join("latency.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");

    // No subcommand is bad usage (exit 2); a directory that is not there is an error (exit 1).
    assert_eq!(Command::new(BIN).output().unwrap().status.code(), Some(2));
    let out = Command::new(BIN)
        .args(["run", "/nonexistent/robot-stack-report"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("stack-plot: error"));
    let _ = std::fs::remove_dir_all(&dir);
}
