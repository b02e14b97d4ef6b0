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

#[test]
fn compare_gives_the_ratios_of_two_reports_and_fails_on_a_crossed_threshold() {
    let base = std::env::temp_dir().join(format!("compare-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let fixture: serde_json::Value =
        serde_json::from_str(include_str!("report_fixture.json")).unwrap();
    let (a, b) = (base.join("a"), base.join("b"));
    for (dir, p99) in [(&a, 100_000u64), (&b, 150_000)] {
        std::fs::create_dir_all(dir).unwrap();
        let mut r = fixture.clone();
        r["metrics"]["plant_wake_latency"]["p99_ns"] = p99.into();
        std::fs::write(dir.join("report.json"), r.to_string()).unwrap();
    }
    let run = |extra: &[&str]| {
        Command::new(BIN)
            .arg("compare")
            .arg(&a)
            .arg(&b)
            .args(extra)
            .output()
            .unwrap()
    };
    let out = run(&[]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    let row = text
        .lines()
        .find(|l| l.starts_with("plant_wake_latency") && l.split_whitespace().nth(1) == Some("p99"))
        .unwrap_or_else(|| panic!("{text}"));
    assert!(row.ends_with("1.500"), "{row}");
    assert_eq!(
        run(&["--fail-if", "plant_wake_latency:p99>1.4"])
            .status
            .code(),
        Some(1)
    );
    assert_eq!(
        run(&["--fail-if", "plant_wake_latency:p99>1.6"])
            .status
            .code(),
        Some(0)
    );
    // The overlaid plot, from each report's .hgrm distributions; never through a symlink.
    for (dir, scale) in [(&a, 1.0), (&b, 1.5)] {
        for m in supervisor::monitor::metrics::Metric::ALL {
            let text = format!(
                "       Value     Percentile TotalCount 1/(1-Percentile)\n\n\
                 {:12.3} 0.000000000000          1           1.00\n\
                 {:12.3} 0.990000000000         99         100.00\n\
                 {:12.3} 1.000000000000        100\n",
                10.0 * scale,
                50.0 * scale,
                400.0 * scale
            );
            std::fs::write(dir.join(format!("{}.hgrm", m.name())), text).unwrap();
        }
    }
    let png = base.join("cmp.png");
    let out = run(&["--plot", png.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(&std::fs::read(&png).unwrap()[..8], b"\x89PNG\r\n\x1a\n");
    let victim = base.join("victim");
    std::fs::write(&victim, "precious").unwrap();
    let link = base.join("link.png");
    std::os::unix::fs::symlink(&victim, &link).unwrap();
    let out = run(&["--plot", link.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious");
    let out = Command::new(BIN)
        .args(["compare", "/nonexistent/a"])
        .arg(&b)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/a/report.json"));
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

/// `supervisor compare A B EXTRA...`: its exit code, stdout and stderr.
fn compare(
    a: &std::path::Path,
    b: &std::path::Path,
    extra: &[&str],
) -> (Option<i32>, String, String) {
    let out = Command::new(BIN)
        .arg("compare")
        .args([a, b])
        .args(extra)
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// `compare` respects outcomes: a completed run against one that safe-stopped at 2.2 s differs (and
/// says how), and under `--fail-if` exits 1 naming the difference unless `--allow-different`;
/// absolute limits and count gates cross and do not cross; `--json` says the same for CI.
#[test]
fn compare_refuses_runs_that_differ_and_gates_on_absolute_limits_and_counts() {
    let base = std::env::temp_dir().join(format!("compare-gates-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let fixture: serde_json::Value =
        serde_json::from_str(include_str!("report_fixture.json")).unwrap();
    let write = |name: &str, edit: &dyn Fn(&mut serde_json::Value)| {
        let dir = base.join(name);
        std::fs::create_dir_all(&dir).unwrap();
        let mut r = fixture.clone();
        r["armed_duration_s"] = 10.0.into();
        r["outcome"] = "completed".into();
        r["counts"]["missed_commands"] = 0.into();
        r["metrics"]["plant_wake_latency"]["p99_ns"] = 150_000.into();
        edit(&mut r);
        std::fs::write(dir.join("report.json"), r.to_string()).unwrap();
        dir
    };
    let done = write("done", &|_| {});
    let stopped = write("stopped", &|r| {
        r["outcome"] = "safe-stop".into();
        r["armed_duration_s"] = 2.2.into();
        r["exit_code"] = 3.into();
    });
    let missed = write("missed", &|r| r["counts"]["missed_commands"] = 7.into());
    let run = compare;
    // Without gates: the table, and the differences as warnings.
    let (code, _, err) = run(&done, &stopped, &[]);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("outcome: A completed, B safe-stop"), "{err}");
    assert!(
        err.contains("armed duration: A 10.000 s, B 2.200 s"),
        "{err}"
    );
    // Under a gate that holds: refused for the difference, unless allowed.
    let gate = ["--fail-if", "plant_wake_latency:p99>1.5"];
    let (code, _, err) = run(&done, &stopped, &gate);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("not comparable") && err.contains("outcome"),
        "{err}"
    );
    let allowed = [&gate[..], &["--allow-different"]].concat();
    assert_eq!(run(&done, &stopped, &allowed).0, Some(0));
    // Absolute limits: B's p99 is 150 us.
    assert_eq!(
        run(&done, &done, &["--fail-if", "plant_wake_latency:p99>200us"]).0,
        Some(0)
    );
    let (code, _, err) = run(&done, &done, &["--fail-if", "plant_wake_latency:p99>0.1ms"]);
    assert_eq!(code, Some(1));
    assert!(err.contains("B = 150.0 us is above 100.0 us"), "{err}");
    // Count gates.
    assert_eq!(
        run(&done, &done, &["--fail-if", "missed_commands>0"]).0,
        Some(0)
    );
    let (code, _, err) = run(&done, &missed, &["--fail-if", "missed_commands>0"]);
    assert_eq!(code, Some(1));
    assert!(err.contains("missed_commands: B = 7 is above 0"), "{err}");
    assert_eq!(
        run(&done, &missed, &["--fail-if", "missed_commands>7"]).0,
        Some(0)
    );
    let (code, _, err) = run(&done, &missed, &["--fail-if", "missed_comands>0"]);
    assert_eq!(code, Some(2));
    assert!(err.contains("no count 'missed_comands'"), "{err}");
    // JSON: the same verdict, for CI.
    let (code, out, _) = run(&done, &stopped, &[&gate[..], &["--json"]].concat());
    assert_eq!(code, Some(1));
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["exit_code"], 1);
    assert_eq!(v["b"]["outcome"], "safe-stop");
    assert!(v["differences"][0].as_str().unwrap().starts_with("outcome"));
    assert_eq!(v["metrics"]["plant_wake_latency"]["p99"]["b_ns"], 150_000);
    assert_eq!(v["crossed"].as_array().unwrap().len(), 0);
    let _ = std::fs::remove_dir_all(&base);
}

/// A report of 300 000 metrics (about 47 MB) compared under a 512 MiB address-space limit: what
/// `compare` keeps follows what it prints (this version's metrics), so it succeeds and says what it
/// left out, never aborts. And a report's strings (a preset that sets the terminal's title and
/// clears its screen) reach the terminal escaped.
#[test]
fn compare_is_bounded_by_what_it_prints_and_prints_a_reports_strings_escaped() {
    let base = std::env::temp_dir().join(format!("compare-bounded-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let fixture: serde_json::Value =
        serde_json::from_str(include_str!("report_fixture.json")).unwrap();
    let (a, b) = (base.join("a"), base.join("b"));
    std::fs::create_dir_all(&a).unwrap();
    std::fs::create_dir_all(&b).unwrap();
    std::fs::write(a.join("report.json"), fixture.to_string()).unwrap();
    let mut big = fixture.clone();
    let hostile = "default\u{1b}]0;PWNED\u{7}\u{1b}[2J";
    big["preset"] = hostile.into();
    big["run_id"] = format!("x{hostile}").into();
    let metrics = big["metrics"].as_object_mut().unwrap();
    let one = metrics.values().next().unwrap().clone();
    for i in 0..300_000 {
        metrics.insert(
            format!("metric_{i:06}_of_a_report_that_never_ends"),
            one.clone(),
        );
    }
    let text = big.to_string();
    assert!(text.len() > 40 << 20, "{} bytes", text.len());
    std::fs::write(b.join("report.json"), text).unwrap();
    let out = Command::new("prlimit")
        .arg(format!("--as={}", 512u64 << 20))
        .arg("--")
        .arg(BIN)
        .arg("compare")
        .arg(&a)
        .arg(&b)
        .output()
        .unwrap();
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(
        matches!(out.status.code(), Some(0..=2)),
        "{:?}\n{stderr}",
        out.status
    );
    assert!(
        stderr.contains("B has 300000 metrics this version does not define"),
        "{stderr}"
    );
    for (name, s) in [("stdout", &stdout), ("stderr", &stderr)] {
        assert!(
            !s.contains('\u{1b}') && !s.contains('\u{7}'),
            "{name}: {s:?}"
        );
    }
    assert!(
        stderr.contains("default\\u{1b}]0;PWNED\\u{7}\\u{1b}[2J"),
        "{stderr}"
    );
    assert!(stdout.contains("xdefault\\u{1b}]0;PWNED"), "{stdout}");
    let _ = std::fs::remove_dir_all(&base);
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
