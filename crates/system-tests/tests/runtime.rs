//! System tests of the real binaries: nominal run, isolation of parallel runs, Ctrl-C, bad input,
//! and relaunch after a crash. Each: setup, action, expected outcome, and nothing left behind.

mod common;

use std::time::Duration;

use common::*;
use ipc_types::Loop;

const METRICS: [&str; 9] = [
    "plant_wake_latency",
    "plant_period",
    "plant_compute",
    "controller_reaction",
    "controller_compute",
    "sense_to_command",
    "command_slack",
    "estimator_wake_latency",
    "estimator_period",
];

/// The share of a 10 kHz run's periods whose command may be missed (besides the stalls it measured).
const MISS_BUDGET_10KHZ: f64 = 0.10;

/// Fewer missed commands than `fraction` of the states, besides one for each period of the stalls
/// the run measured, and e_r within 1 mm on both axes after 2 s.
fn assert_few_misses_and_tracks(r: &supervisor::report::RunReport, fraction: f64) {
    let states = r.counts.states_received as f64;
    let stalled_ticks = measured_stall_s(r) * 1e6 / r.timing.period_us;
    assert!(
        (r.counts.missed_commands as f64) < fraction * states + stalled_ticks,
        "{:?}, {stalled_ticks:.0} periods stalled",
        r.counts
    );
    for i in 0..2 {
        let e = r.control.e_r_max_after_2s_mm[i];
        assert!(e < 1.0, "e_r max after 2 s, axis {i}: {e} mm");
    }
}

/// The report's config.toml is print-config's: every field documented, and it is what ran.
fn assert_report_config_is_commented(dir: &std::path::Path) {
    let text = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    assert!(text.contains("# unit: us\nperiod_us = 1000"), "{text:.400}");
    let back =
        robot_config::Config::from_preset_and_toml(robot_config::Preset::Default, &text, "r")
            .unwrap();
    // What ran: the defaults (with the CPUs the placement chose).
    let defaults = robot_config::Config::default();
    assert_eq!(
        (&back.controller, &back.safety),
        (&defaults.controller, &defaults.safety)
    );
}

#[test]
fn nominal_5_s_run_tracks_reports_every_metric_and_leaves_nothing() {
    let _g = serial();
    let (run, code) = run_nominal("nominal", &["--duration", "5"], Duration::from_secs(60));
    let prefix = run.prefix.clone();
    assert_eq!(code, Some(0), "stderr:\n{}", run.stderr());
    let r = run.report();
    assert_eq!(r.outcome, "completed");
    assert!(r.safe_stop.is_none(), "{:?}", r.safe_stop);
    // Every executed period's state and command, judged against the stalls the run measured.
    assert_periods_counted(&r, 2.5, MISS_BUDGET_1KHZ);
    for m in METRICS {
        assert!(r.metrics[m].count > 0, "{m} empty");
    }
    // The loop answers (almost) every state: a loaded 2-core machine may miss a few. Tracking as in
    // the lockstep run.
    assert_few_misses_and_tracks(&r, MISS_BUDGET_1KHZ);
    // As root every real-time loop got SCHED_FIFO and locked memory, and the run says so: the bridge,
    // which never asks (and does not run here), does not make it "NOT real-time" (it did until
    // c59f066).
    if rt::sys::euid() == 0 {
        assert!(r.realtime.real_time, "{:?}", r.realtime);
        assert!(!run.stdout().contains("NOT real-time"), "{}", run.stdout());
    }
    // Our code in the 1 kHz loops allocates nothing.
    let a = &r.hot_loop_allocations;
    assert_eq!(
        (
            a[Loop::Plant],
            a[Loop::Controller],
            a[Loop::Estimator],
            a[Loop::Monitor]
        ),
        (0, 0, 0, 0),
        "allocations in the 1 kHz loops: {a:?}"
    );
    let out = run.stdout();
    assert!(
        out.contains("plant_wake_latency") && out.contains("p99.9"),
        "{out}"
    );
    for file in [
        "report.json",
        "config.toml",
        "plant_wake_latency.hlog",
        "command_slack.hlog",
    ] {
        assert!(run.report_dir().join(file).is_file(), "{file} missing");
    }
    assert_report_config_is_commented(&run.report_dir());
    let rep = run.report();
    assert_hlog_holds_every_period(&run.report_dir().join("plant_period.hlog"), &rep);
    let hgrm = std::fs::read_to_string(run.report_dir().join("plant_period.hgrm")).unwrap();
    // Its unit first (the .hlog files beside it are in ns), then HdrHistogram's own table.
    assert!(hgrm.starts_with("#[Unit    = us (microseconds)"), "{hgrm}");
    assert!(hgrm.contains("\n       Value     Percentile TotalCount 1/(1-Percentile)\n"));
    assert_eq!(
        rep.metadata.schema_version,
        supervisor::report::metadata::REPORT_SCHEMA_VERSION
    );
    // The report states each loop's CPU, as the placement plan of this machine says: on two CPUs
    // or more the plant, the controller and the monitor share one, the estimator runs on another.
    let plan = robot_config::Realtime::default().placement(
        &rt::priority::allowed_cpus(),
        &rt::priority::isolated_cpus(),
    );
    let cpu = &rep.timing.cpu;
    assert_eq!(*cpu, plan);
    if rt::priority::allowed_cpus().len() >= 2 {
        assert!(
            cpu[Loop::Plant].is_some() && cpu[Loop::Plant] == cpu[Loop::Controller],
            "{cpu:?}"
        );
        assert!(
            cpu[Loop::Monitor].is_some() && cpu[Loop::Monitor] == cpu[Loop::Plant],
            "{cpu:?}"
        );
        assert!(
            cpu[Loop::Estimator].is_some() && cpu[Loop::Estimator] != cpu[Loop::Plant],
            "{cpu:?}"
        );
    }
    // Every loop on the run's deadline grid: the plant's ticks on it, the monitor and the estimator
    // half a period after them.
    let ph = &rep.timing.phase_us;
    assert_eq!(ph[Loop::Plant], Some(0.0), "{ph:?}");
    assert_eq!(
        (ph[Loop::Monitor], ph[Loop::Estimator]),
        (Some(500.0), Some(500.0))
    );
    assert!(out.contains("estimator 500 us, monitor 500 us"), "{out}");
    assert_no_trace(&prefix, Duration::from_secs(2));
}

/// HdrHistogram's tools read the log at `path`: untagged intervals of compressed V2 histograms, which
/// hold every period the report counts.
fn assert_hlog_holds_every_period(path: &std::path::Path, rep: &supervisor::report::RunReport) {
    // HdrHistogram's tools read the logs: untagged intervals of compressed V2 histograms.
    let hlog = std::fs::read_to_string(path).unwrap();
    assert!(!hlog.contains("Tag="), "{hlog}");
    let mut intervals = 0;
    let mut recorded = 0;
    for line in hlog
        .lines()
        .filter(|l| l.starts_with(|c: char| c.is_ascii_digit()))
    {
        use base64::Engine as _;
        use hdrhistogram::serialization::Deserializer;
        let b64 = line.split(',').nth(3).unwrap();
        let bytes = base64::engine::general_purpose::STANDARD
            .decode(b64)
            .unwrap();
        assert_eq!(&bytes[..4], &0x1c84_9314u32.to_be_bytes(), "{line}");
        let h: hdrhistogram::Histogram<u64> = Deserializer::new()
            .deserialize(&mut std::io::Cursor::new(&bytes))
            .unwrap();
        intervals += 1;
        recorded += h.len();
    }
    assert!(intervals >= 4, "{hlog}");
    assert_eq!(
        recorded, rep.metrics["plant_period"].count,
        "intervals vs report"
    );
}

/// Stacks started at the same instant never sweep each other (a run is alive while its supervisor
/// holds the lock on its record, taken before the record has its name): with different prefixes
/// every run completes, and with the same prefix each run either completes or is refused as the
/// other's twin before anything starts (exit 2, "is active"), never anything else.
#[test]
fn stacks_started_at_the_same_instant_never_remove_each_other() {
    let _g = serial();
    // 30 pairs, every other one of the same prefix: of those, exactly one runs (the prefix's lock)
    // and the other is refused at once; of two prefixes, both complete, as each would alone.
    for pair in 0..30 {
        let same = pair % 2 == 1;
        let a = unique_prefix("twin");
        let b = if same {
            a.clone()
        } else {
            unique_prefix("twin")
        };
        let mut ra = Run::start(&a, &["--duration", "0.3"]);
        let mut rb = Run::start_twin(&b, &["--duration", "0.3"]);
        let mut codes = Vec::new();
        for r in [&mut ra, &mut rb] {
            let mut code = r.wait(Duration::from_secs(60)).code();
            // Two stacks share the two CPUs: a stall the run measured may rightly starve it into
            // a safe stop (found once, idle, at c82a527: a 119 ms stall of its monitor and
            // controller, a CommandDeadlineMissed stop). It ran and ended on its own terms, not
            // removed by the other, which is what this test is about: it counts as a run that ran.
            if code == Some(3) && starved_by_a_measured_stall(&r.report(), 20.0) {
                code = Some(0);
            } else if code == Some(0) {
                assert_eq!(r.report().outcome, "completed", "{}", r.stderr());
            } else {
                assert!(
                    same && code == Some(2) && r.stderr().contains("is active"),
                    "pair {pair} (same prefix: {same}): exit {code:?}\n{}",
                    r.stderr()
                );
            }
            codes.push(code);
        }
        let expected = if same {
            codes.contains(&Some(0)) && codes.contains(&Some(2))
        } else {
            codes == [Some(0), Some(0)]
        };
        assert!(expected, "pair {pair} (same prefix: {same}): {codes:?}");
        drop((ra, rb));
        assert_no_trace(&a, Duration::from_secs(2));
        assert_no_trace(&b, Duration::from_secs(2));
    }
}

#[test]
fn two_runs_with_different_prefixes_do_not_see_each_other() {
    let _g = serial();
    let (a, b) = (unique_prefix("para"), unique_prefix("parb"));
    let mut ra = Run::start(&a, &["--duration", "3"]);
    std::thread::sleep(Duration::from_millis(300));
    let mut rb = Run::start(&b, &["--duration", "3"]);
    assert_eq!(
        ra.wait(Duration::from_secs(60)).code(),
        Some(0),
        "{}",
        ra.stderr()
    );
    assert_eq!(
        rb.wait(Duration::from_secs(60)).code(),
        Some(0),
        "{}",
        rb.stderr()
    );
    for r in [&ra, &rb] {
        let rep = r.report();
        // One plant's states only: a run that saw the other's plant would count about twice as many
        // as its own plant's executed ticks.
        assert_periods_counted(&rep, 1.5, MISS_BUDGET_1KHZ);
        assert_eq!(rep.counts.version_mismatches, 0);
        assert!(rep.safe_stop.is_none());
    }
    assert_no_trace(&a, Duration::from_secs(2));
    assert_no_trace(&b, Duration::from_secs(2));
}

#[test]
fn sigint_stops_in_order_exits_0_and_writes_the_report() {
    let _g = serial();
    let prefix = unique_prefix("sigint");
    let mut run = Run::start(&prefix, &["--duration", "60"]);
    std::thread::sleep(Duration::from_secs(3));
    run.signal(rt::sys::SIGINT);
    let st = run.wait(Duration::from_secs(20));
    assert_eq!(st.code(), Some(0), "{}", run.stderr());
    let r = run.report();
    assert_eq!(r.outcome, "interrupted");
    assert!(r.armed_duration_s < 30.0);
    assert!(
        run.stderr().contains("mode Held, brake cause Commanded"),
        "{}",
        run.stderr()
    );
    assert_no_trace(&prefix, Duration::from_secs(2));
}

/// Every catchable signal that would end the stack brakes first: QUIT, HUP and USR2 to the whole
/// process group (a terminal's Ctrl-\, a hang-up, a user) and USR1 to the supervisor alone each end
/// in the same ordered stop as Ctrl-C: the plant held by a commanded brake, the report written, exit
/// 0, nothing left behind.
#[test]
fn every_catchable_signal_brakes_first_and_writes_the_report() {
    let _g = serial();
    for (sig, group) in [
        (rt::sys::SIGQUIT, true),
        (rt::sys::SIGHUP, true),
        (rt::sys::SIGUSR2, true),
        (rt::sys::SIGUSR1, false),
    ] {
        let prefix = unique_prefix("signals");
        let mut run = Run::start(&prefix, &["--duration", "60"]);
        wait_status_lines(&run, 1, Duration::from_secs(20));
        if group {
            signal_group(&run, sig);
        } else {
            run.signal(sig);
        }
        let st = run.wait(Duration::from_secs(20));
        assert_eq!(st.code(), Some(0), "signal {sig}: {}", run.stderr());
        assert_eq!(run.report().outcome, "interrupted", "signal {sig}");
        assert!(
            run.stderr().contains("mode Held, brake cause Commanded"),
            "signal {sig}: {}",
            run.stderr()
        );
        drop(run);
        assert_no_trace(&prefix, Duration::from_secs(2));
    }
}

#[test]
fn invalid_config_exits_2_naming_the_field_before_anything_starts() {
    let prefix = unique_prefix("badcfg");
    let cfg = write_config(&prefix, "bad.toml", "[controller]\nmu = -0.5\n");
    let mut run = Run::start(&prefix, &["--config", cfg.to_str().unwrap()]);
    let st = run.wait(Duration::from_secs(20));
    assert_eq!(st.code(), Some(2));
    let err = run.stderr();
    assert!(
        err.contains("controller.mu") && err.contains("positive"),
        "{err}"
    );
    assert!(!run.report_dir().exists(), "nothing may start");
    assert_no_trace(&prefix, Duration::from_millis(100));

    let mut unknown = Run::start(&unique_prefix("badcfg2"), &["--duration", "0"]);
    assert_eq!(unknown.wait(Duration::from_secs(20)).code(), Some(2));
    assert!(unknown.stderr().contains("--duration"));
}

#[test]
fn missing_binary_is_named_with_how_to_build_it() {
    let prefix = unique_prefix("nobin");
    let empty = scratch(&prefix).join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let mut run = Run::start(&prefix, &["--bin-dir", empty.to_str().unwrap()]);
    assert_eq!(run.wait(Duration::from_secs(20)).code(), Some(2));
    let err = run.stderr();
    assert!(
        err.contains("plant-proc") && err.contains("cargo build --release"),
        "{err}"
    );
    assert_no_trace(&prefix, Duration::from_millis(100));
}

#[test]
fn a_run_starts_at_once_after_the_previous_supervisor_was_sigkilled() {
    let _g = serial();
    let prefix = unique_prefix("relaunch");
    let mut first = Run::start(&prefix, &["--duration", "60"]);
    std::thread::sleep(Duration::from_secs(3));
    first.signal(rt::sys::SIGKILL);
    first.wait(Duration::from_secs(5));
    // Every child notices the missing heartbeat and exits within a second; the plant brakes first.
    let t = std::time::Instant::now();
    while !processes_of(&prefix).is_empty() {
        assert!(
            t.elapsed() < Duration::from_millis(1500),
            "children still alive: {:?}",
            processes_of(&prefix)
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    // The plant brakes on the lost heartbeat, or on the commands that stopped first: the
    // controller ends on the same silence (75 of its own iterations), and when its count runs 20
    // ahead of the plant's the plant's command timeout comes first (found idle at 7eb0d1b, after a
    // 46 ms steal of their CPU just before the kill). Either is the plant's own brake.
    let err = first.stderr();
    assert!(
        err.contains("brake cause HeartbeatLost")
            || err.contains("brake cause CommandTimeout (after 20 ticks)"),
        "the plant did not brake on its own:\n{err}"
    );
    // Same prefix, at once: the stale resources of the killed run do not block it.
    let mut second = Run::start(&prefix, &["--duration", "2"]);
    let st = second.wait(Duration::from_secs(30));
    assert_eq!(st.code(), Some(0), "{}", second.stderr());
    assert_periods_counted(&second.report(), 1.0, MISS_BUDGET_1KHZ);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn without_real_time_privileges_the_run_works_and_says_it_was_not_real_time() {
    let _g = serial();
    let prefix = unique_prefix("nort");
    let mut run = Run::start(&prefix, &["--duration", "2", "--no-rt"]);
    assert_eq!(
        run.wait(Duration::from_secs(60)).code(),
        Some(0),
        "{}",
        run.stderr()
    );
    let r = run.report();
    assert!(!r.realtime.real_time);
    assert!(!r.realtime.loops[Loop::Plant].sched_fifo);
    assert_periods_counted(&r, 1.0, MISS_BUDGET_1KHZ);
    assert!(run.stdout().contains("NOT real-time"), "{}", run.stdout());
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn the_paper_preset_warns_at_start_about_its_m_bar() {
    let _g = serial();
    let prefix = unique_prefix("paper");
    let mut run = Run::start(&prefix, &["--duration", "1", "--preset", "paper"]);
    let code = run.wait(Duration::from_secs(60)).code();
    // It may trip a safe stop (its limit cycle saturates W), but it runs and it says why it is fragile.
    assert!(matches!(code, Some(0) | Some(3)), "{}", run.stderr());
    assert!(
        run.stderr()
            .contains("controller.m_bar[0] = 0.02 is below K L lambda_max"),
        "{}",
        run.stderr()
    );
    assert_no_trace(&prefix, Duration::from_secs(2));
}

/// A directory of stand-in child binaries: `plant` is the given shell script, the others are real.
fn fake_bin_dir(prefix: &str, plant_script: &str) -> std::path::PathBuf {
    stand_in_bins(prefix, &[("plant-proc", plant_script.to_string())])
}

#[test]
fn a_child_that_dies_at_start_up_is_named_and_nothing_is_left() {
    let _g = serial();
    let prefix = unique_prefix("diestart");
    let bins = fake_bin_dir(
        &prefix,
        "#!/bin/sh\necho 'plant-proc: error: simulated start-up failure' >&2\nexit 1\n",
    );
    let mut run = Run::start(&prefix, &["--bin-dir", bins.to_str().unwrap()]);
    assert_eq!(run.wait(Duration::from_secs(30)).code(), Some(1));
    let err = run.stderr();
    assert!(
        err.contains("startup failed: plant-proc exited during start-up"),
        "{err}"
    );
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn a_child_that_never_gets_ready_is_named_after_the_startup_deadline() {
    let _g = serial();
    let prefix = unique_prefix("hangstart");
    let bins = fake_bin_dir(&prefix, "#!/bin/sh\nwhile :; do sleep 1; done\n");
    let cfg = write_config(&prefix, "fast.toml", "[safety]\nstartup_timeout_ms = 400\n");
    let mut run = Run::start(
        &prefix,
        &[
            "--bin-dir",
            bins.to_str().unwrap(),
            "--config",
            cfg.to_str().unwrap(),
        ],
    );
    assert_eq!(run.wait(Duration::from_secs(30)).code(), Some(1));
    let err = run.stderr();
    assert!(
        err.contains("plant-proc did not report ready within 400 ms"),
        "{err}"
    );
    // The hung stand-in was killed and reaped by the supervisor.
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn the_vertical_preset_holds_the_robot_against_gravity_in_real_time() {
    let _g = serial();
    let prefix = unique_prefix("vertical");
    let (code, rep, run) = run_to_end(&prefix, &["--duration", "5", "--preset", "vertical"]);
    assert_eq!(code, Some(0), "{}", run.stderr());
    assert_eq!(rep.preset, "vertical");
    assert!(rep.safe_stop.is_none());
    // Theorem 2's bound mu/k = 3.3 mm after the start-up, with gravity pulling on the y axis.
    assert!(
        rep.control.e_r_max_after_2s_mm.iter().all(|e| *e < 3.3),
        "{:?}",
        rep.control
    );
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

/// The paper's own values at the 10 kHz they need (`paper-10k`), in real time: no safe stop, every
/// period counted, misses counted and few, tracking as in the lockstep run.
#[test]
fn the_paper_preset_runs_in_real_time_at_10_khz() {
    let _g = serial();
    let (run, code) = run_nominal(
        "p10k",
        &["--preset", "paper-10k", "--duration", "5"],
        Duration::from_secs(60),
    );
    let prefix = run.prefix.clone();
    let r = run.report();
    // A stall of the control CPU that the run measured may rightly starve a 100 us controller into a
    // safe stop (under steals at 0d3876b: CommandRateLow 70 ms into a 100 ms steal of CPU 1). The
    // stack did right, and said why; what follows is what a run that was not starved must show.
    if code == Some(3) && starved_by_a_measured_stall(&r, 20.0) {
        eprintln!(
            "10 kHz run starved by a stall it measured: {:?}",
            r.safe_stop
        );
        assert_no_trace(&prefix, Duration::from_secs(2));
        return;
    }
    assert_eq!(code, Some(0), "stderr:\n{}", run.stderr());
    assert!(r.safe_stop.is_none(), "{:?}", r.safe_stop);
    assert_eq!(r.timing.period_us, 100.0);
    assert_eq!(r.timing.phase_us[Loop::Monitor], Some(50.0));
    // One state per executed 100 us tick (a stall of the machine pauses the robot: fewer ticks, and
    // simulated time behind by as much), and none lost on the way. Misses are counted, and few:
    // measured 0.03-0.5 % on a quiet VM, up to 8 % when the host took the control CPU away for tens
    // of microseconds at a time, below what the run can tell a stall (docs/RESULTS.md, "The 10 kHz
    // test in CI").
    assert_periods_counted(&r, 2.5, MISS_BUDGET_10KHZ);
    assert_eq!(r.counts.lost_states, 0);
    assert_few_misses_and_tracks(&r, MISS_BUDGET_10KHZ);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

/// `-q` keeps only warnings and errors on stderr (the children too, through RUST_LOG), `-v` adds
/// the debug details, `-vv` iceoryx2's own warnings as well.
#[test]
fn quiet_and_verbose_set_what_every_process_says() {
    let _g = serial();
    let prefix = unique_prefix("levels");
    // Whatever the caller's RUST_LOG, the flags win over it; without a flag it is the default.
    let env = [("RUST_LOG", "info")];
    let mut quiet = Run::start_with_env(&prefix, &["-q", "--duration", "0.3"], &env);
    quiet.expect_exit(0, Duration::from_secs(30));
    let err = quiet.stderr();
    assert!(
        !err.contains("shutting down") && !err.contains("stopped after"),
        "{err}"
    );
    assert!(!err.contains("debug:"), "{err}");
    let mut normal = Run::start_with_env(&prefix, &["--duration", "0.3"], &env);
    normal.expect_exit(0, Duration::from_secs(30));
    let err = normal.stderr();
    assert!(
        err.contains("supervisor: shutting down") && err.contains("plant-proc: stopped after"),
        "{err}"
    );
    assert!(
        !err.contains("debug:") && !err.contains("No config file was loaded"),
        "{err}"
    );
    let mut loud = Run::start_with_env(&prefix, &["-vv", "--duration", "0.3"], &env);
    loud.expect_exit(0, Duration::from_secs(30));
    let err = loud.stderr();
    assert!(err.contains("supervisor: debug: prefix"), "{err}");
    assert!(err.contains("No config file was loaded"), "{err}");
    drop((quiet, normal, loud));
    assert_no_trace(&prefix, Duration::from_secs(2));
}
