//! `stack-tools compare`: ratios, gates, the overlaid plot, outcomes that differ, and a report
//! that is hostile (huge, or with escape sequences in its strings). (Its presence also makes
//! `cargo test` build the stack-tools binary, which `supervisor compare` and `top` run.)

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_stack-tools");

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
        for m in report_format::Metric::ALL {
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

/// `stack-tools compare A B EXTRA...`: its exit code, stdout and stderr.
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
/// says how), and under `--fail-if` exits 3 naming the difference unless `--allow-different`; each
/// gate prints its line, passed or crossed; absolute limits and count gates cross and do not cross;
/// real-time against not and another kernel are cautions; `--json` says the same for CI.
#[test]
fn compare_refuses_runs_that_differ_and_gates_on_absolute_limits_and_counts() {
    let base = std::env::temp_dir().join(format!("compare-gates-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let write = |name: &str, edit: &dyn Fn(&mut serde_json::Value)| write_report(&base, name, edit);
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
    assert_eq!(code, Some(3), "not comparable is not a regression: {err}");
    assert!(
        err.contains("not comparable") && err.contains("outcome"),
        "{err}"
    );
    let allowed = [&gate[..], &["--allow-different"]].concat();
    let (code, _, err) = run(&done, &stopped, &allowed);
    assert_eq!(code, Some(0), "{err}");
    // Absolute limits: B's p99 is 150 us.
    assert_eq!(
        run(&done, &done, &["--fail-if", "plant_wake_latency:p99>200us"]).0,
        Some(0)
    );
    let (code, _, err) = run(&done, &done, &["--fail-if", "plant_wake_latency:p99>0.1ms"]);
    assert_eq!(code, Some(1));
    assert!(
        err.contains("gate crossed: plant_wake_latency p99: B = 150.0 us is above 100.0 us"),
        "{err}"
    );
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
    assert_eq!(code, Some(3));
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["exit_code"], 3);
    assert_eq!(v["b"]["outcome"], "safe-stop");
    assert!(v["differences"][0].as_str().unwrap().starts_with("outcome"));
    assert_eq!(v["metrics"]["plant_wake_latency"]["p99"]["b_ns"], 150_000);
    assert_eq!(v["crossed"].as_array().unwrap().len(), 0);
    let _ = std::fs::remove_dir_all(&base);
}

/// The fixture as a report directory `base/name` (a completed 10 s run, no missed command, a
/// plant_wake_latency p99 of 150 us), edited by `edit`.
fn write_report(
    base: &std::path::Path,
    name: &str,
    edit: &dyn Fn(&mut serde_json::Value),
) -> std::path::PathBuf {
    let fixture: serde_json::Value =
        serde_json::from_str(include_str!("report_fixture.json")).unwrap();
    let dir = base.join(name);
    std::fs::create_dir_all(&dir).unwrap();
    let mut r = fixture;
    r["armed_duration_s"] = 10.0.into();
    r["outcome"] = "completed".into();
    r["counts"]["missed_commands"] = 0.into();
    r["metrics"]["plant_wake_latency"]["p99_ns"] = 150_000.into();
    edit(&mut r);
    std::fs::write(dir.join("report.json"), r.to_string()).unwrap();
    dir
}

/// Every gate says its verdict, passed as well as crossed; a gate written with spaces is the same
/// gate; a real-time run against a --no-rt one, and another kernel, are cautions, not refusals.
#[test]
fn compare_says_each_gates_verdict_and_cautions_without_refusing() {
    let base = std::env::temp_dir().join(format!("compare-verdict-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let done = write_report(&base, "done", &|_| {});
    let missed = write_report(&base, "missed", &|r| {
        r["counts"]["missed_commands"] = 7.into()
    });
    let gate = ["--fail-if", "plant_wake_latency:p99>1.5"];
    let (code, _, err) = compare(&done, &done, &gate);
    assert_eq!(code, Some(0), "{err}");
    assert!(
        err.contains("gate passed: plant_wake_latency p99: B / A = 1.000 is not above 1.5"),
        "{err}"
    );
    let (code, _, err) = compare(&done, &missed, &["--fail-if", "missed_commands > 0"]);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("gate crossed: missed_commands: B = 7 is above 0"),
        "{err}"
    );
    // JSON: the same verdict, for CI, the gates as fields.
    let (code, out, _) = compare(
        &done,
        &missed,
        &["--fail-if", "missed_commands>0", "--json"],
    );
    assert_eq!(code, Some(1));
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let c = &v["crossed"][0];
    assert_eq!(
        (&c["kind"], &c["count"], &c["value"], &c["limit"]),
        (
            &"count".into(),
            &"missed_commands".into(),
            &7.0.into(),
            &0.0.into()
        ),
        "{out}"
    );
    assert!(
        v["metrics"]["plant_wake_latency"]["count"]["a"]
            .as_u64()
            .unwrap()
            > 0
    );
    let no_rt = write_report(&base, "nort", &|r| {
        r["realtime"]["real_time"] = false.into();
        r["metadata"]["kernel_release"] = "6.1.0-rt".into();
    });
    let (code, _, err) = compare(&done, &no_rt, &gate);
    assert_eq!(code, Some(0), "{err}");
    assert!(
        err.contains("caution: A is real-time, B is NOT real-time"),
        "{err}"
    );
    assert!(
        err.contains("caution: kernel: A 6.18.44-fc-v1607, B 6.1.0-rt"),
        "{err}"
    );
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
