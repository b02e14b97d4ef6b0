//! The supervisor's command line. (Its presence also makes `cargo test` build the supervisor binary,
//! which the system tests in `crates/system-tests` start.)

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_supervisor");

#[test]
fn help_lists_the_subcommands_and_exit_codes() {
    let out = Command::new(BIN).arg("--help").output().unwrap();
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for w in ["run", "compare", "print-config", "Exit codes"] {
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
    use robot_config::Preset;
    for preset in [
        Preset::Default,
        Preset::Paper,
        Preset::Paper10k,
        Preset::Vertical,
    ] {
        let out = Command::new(BIN)
            .args(["print-config", "--preset", &preset.to_string()])
            .output()
            .unwrap();
        assert!(out.status.success());
        let text = String::from_utf8(out.stdout).unwrap();
        let back = robot_config::Config::from_preset_and_toml(preset, &text, "stdout").unwrap();
        assert_eq!(back, robot_config::Config::preset(preset));
        // Every field with its words and its unit (or "none").
        let lines: Vec<&str> = text.lines().collect();
        for (i, l) in lines.iter().enumerate() {
            if !l.starts_with('#') && l.contains(" = ") {
                assert!(i >= 2 && lines[i - 1].starts_with("# unit: "), "{l}");
                assert!(lines[i - 2].starts_with('#'), "{l}: no documentation");
            }
        }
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
fn a_steal_is_refused_before_anything_starts_unless_it_can_run() {
    let dir = std::env::temp_dir().join(format!("steal-cli-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let report = dir.join("report");
    let refused = |extra: &[&str], words: &str| {
        let out = Command::new(BIN)
            .args([
                "run",
                "--duration",
                "2",
                "--prefix",
                "clisteal",
                "--report-dir",
            ])
            .arg(&report)
            .args(extra)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{extra:?}: {err}");
        assert!(err.contains(words), "{extra:?}: {err}");
    };
    refused(&["--inject", "steal:cpu0@1"], "a steal needs its duration");
    refused(&["--inject", "steal:0@1+0.1"], "expected steal:cpuN");
    refused(&["--inject", "steal:cpu0@1+1.5"], "at most 0.9 s");
    refused(&["--inject", "steal:cpu999@1+0.1"], "faults.inject[0].cpu");
    refused(
        &["--inject", "steal:cpu999@1+0.1"],
        "CPU 999 is not one this process may use",
    );
    refused(
        &["--no-rt", "--inject", "steal:cpu0@1+0.1"],
        "a steal needs a real-time run",
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `supervisor compare` and `top` are the tools' own (`stack-tools`), run in the supervisor's place:
/// the same table and exit codes as `stack-tools compare`, whose tests are in `crates/tools`.
#[test]
fn compare_is_forwarded_to_the_tools_binary() {
    let base = std::env::temp_dir().join(format!("compare-forward-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    std::fs::create_dir_all(&base).unwrap();
    std::fs::write(
        base.join("report.json"),
        include_str!("../../tools/tests/report_fixture.json"),
    )
    .unwrap();
    let run = |gate: &str| {
        Command::new(BIN)
            .arg("compare")
            .args([&base, &base])
            .args(["--fail-if", gate])
            .output()
            .unwrap()
    };
    let out = run("plant_wake_latency:p99>1.5");
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{text}");
    assert!(
        text.lines().any(|l| l.starts_with("plant_wake_latency")),
        "{text}"
    );
    assert_eq!(run("plant_wake_latency:p99>0.5").status.code(), Some(1));
    let _ = std::fs::remove_dir_all(&base);
}

/// A config or a report that another user could plant is read as hostile input: a symlink, a FIFO, a
/// device and a huge file are each refused at once (exit 2, naming the file and why), before anything
/// starts; nothing blocks and nothing large is read.
#[test]
fn hostile_config_and_report_files_are_refused_at_once() {
    use std::time::{Duration, Instant};
    let base = std::env::temp_dir().join(format!("hostile-files-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    std::fs::create_dir_all(base.join("fifo-report")).unwrap();
    let good = base.join("good.toml");
    std::fs::write(&good, "[safety]\ntde_error_limit = 3.0\n").unwrap();
    let link = base.join("link.toml");
    std::os::unix::fs::symlink(&good, &link).unwrap();
    let mkfifo = |p: &std::path::Path| {
        assert!(Command::new("mkfifo").arg(p).status().unwrap().success());
    };
    let fifo = base.join("fifo.toml");
    mkfifo(&fifo);
    mkfifo(&base.join("fifo-report").join("report.json"));
    let big = base.join("big.toml");
    std::fs::File::create(&big)
        .unwrap()
        .set_len(1 << 30)
        .unwrap();
    std::fs::create_dir_all(base.join("big-report")).unwrap();
    std::fs::hard_link(&big, base.join("big-report").join("report.json")).unwrap();
    let zero = std::path::PathBuf::from("/dev/zero");
    for (file, why) in [
        (&link, "symlink"),
        (&fifo, "not a regular file"),
        (&zero, "not a regular file"),
        (&big, "bytes, more than"),
    ] {
        let t0 = Instant::now();
        let (out, max_rss_kib) = run_measured(
            Command::new(BIN)
                .args([
                    "run",
                    "--duration",
                    "1",
                    "--prefix",
                    "hostilecfg",
                    "--config",
                ])
                .arg(file)
                .arg("--report-dir")
                .arg(base.join("report")),
        );
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{}: {err}", file.display());
        assert!(
            err.contains(file.to_str().unwrap()) && err.contains(why),
            "{err}"
        );
        assert!(t0.elapsed() < Duration::from_secs(1), "{}", file.display());
        assert!(
            max_rss_kib < 100 << 10,
            "{}: {max_rss_kib} KiB",
            file.display()
        );
    }
    for (dir, why) in [
        ("fifo-report", "not a regular file"),
        ("big-report", "more than"),
    ] {
        let t0 = Instant::now();
        let (out, max_rss_kib) = run_measured(
            Command::new(BIN)
                .arg("compare")
                .args([base.join(dir), base.join(dir)]),
        );
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(err.contains(why), "{err}");
        assert!(t0.elapsed() < Duration::from_secs(1));
        assert!(max_rss_kib < 100 << 10, "compare {dir}: {max_rss_kib} KiB");
    }
    let _ = std::fs::remove_dir_all(&base);
}

/// Runs `cmd` to its end (its output is small): the output, and the most memory the process held
/// (its maximum resident set, KiB, from wait4, which reaps it).
#[allow(clippy::zombie_processes)]
fn run_measured(cmd: &mut Command) -> (std::process::Output, i64) {
    use std::io::Read as _;
    use std::os::unix::process::ExitStatusExt as _;
    let mut child = cmd
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let (status, max_rss_kib) = rt::sys::wait_with_peak_rss(child.id()).unwrap();
    let (mut stdout, mut stderr) = (Vec::new(), Vec::new());
    child
        .stdout
        .take()
        .unwrap()
        .read_to_end(&mut stdout)
        .unwrap();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_end(&mut stderr)
        .unwrap();
    let status = std::process::ExitStatus::from_raw(status);
    (
        std::process::Output {
            status,
            stdout,
            stderr,
        },
        max_rss_kib,
    )
}

/// The shipped systemd unit: a notify service whose stop is the supervisor's ordered stop, with the
/// limits real time needs, and an ExecStart whose every option the supervisor has.
#[test]
fn the_shipped_systemd_unit_is_a_notify_service_with_real_time_limits() {
    let unit = include_str!("../../../deploy/robot-stack.service");
    let value = |key: &str| {
        unit.lines()
            .find_map(|l| l.strip_prefix(&format!("{key}=")))
            .unwrap_or_else(|| panic!("no {key}= in the unit"))
    };
    assert_eq!(value("Type"), "notify");
    assert_eq!(value("NotifyAccess"), "main");
    assert_eq!(value("KillMode"), "mixed");
    assert_eq!(value("LimitMEMLOCK"), "infinity");
    assert_eq!(value("LimitRTPRIO"), "99");
    assert!(value("WatchdogSec").ends_with('s'));
    assert!(!value("CPUAffinity").is_empty());
    let exec: Vec<&str> = value("ExecStart").split_whitespace().collect();
    assert!(
        exec[0].ends_with("/supervisor") && exec[1] == "run",
        "{exec:?}"
    );
    let out = Command::new(BIN).args(["run", "--help"]).output().unwrap();
    let help = String::from_utf8_lossy(&out.stdout);
    for opt in exec.iter().filter(|a| a.starts_with("--")) {
        assert!(
            help.contains(opt),
            "{opt} is not an option of `supervisor run`"
        );
    }
}
