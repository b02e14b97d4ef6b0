//! Hardening: no other local user, crash or bad input can redirect, hang or corrupt a run. One test
//! per finding of the hardening issue, each reproducing it. The other user is uid 65534 (`nobody`),
//! acted as with `setpriv`; these tests need root to do that (they run as root here).

mod common;

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::*;
use system_tests::proc_state;

const NOBODY: u32 = 65534;

/// Runs `script` with `sh -c` as uid/gid 65534; whether it succeeded.
fn as_nobody(script: &str) -> bool {
    assert_eq!(
        rt::sys::euid(),
        0,
        "these tests act as another user: run them as root"
    );
    Command::new("setpriv")
        .args([
            "--reuid=65534",
            "--regid=65534",
            "--clear-groups",
            "sh",
            "-c",
            script,
        ])
        .stderr(Stdio::null())
        .status()
        .expect("setpriv")
        .success()
}

fn chown_nobody(p: &Path) {
    std::os::unix::fs::lchown(p, Some(NOBODY), Some(NOBODY)).unwrap();
}

/// The config path on a running child's command line.
fn child_config_path(prefix: &str, binary: &str) -> PathBuf {
    let pid = child_pid(prefix, binary);
    let args = system_tests::cmdline(pid);
    let i = args.iter().position(|a| a == "--config").unwrap();
    PathBuf::from(&args[i + 1])
}

// Finding 1: symlinks in the report directory, and the children's config.

#[test]
fn a_planted_report_symlink_is_replaced_and_its_target_never_written() {
    let _g = serial();
    let prefix = unique_prefix("symlink");
    let base = scratch(&format!("{prefix}s"));
    let victim = base.join("victim");
    std::fs::write(&victim, "precious").unwrap();
    let rep = base.join("report");
    std::fs::create_dir(&rep).unwrap();
    for name in [
        "report.json",
        "last_cycles.csv",
        "plant_period.hlog",
        "config.toml",
        "events.jsonl",
        "latency.png",
    ] {
        std::os::unix::fs::symlink(&victim, rep.join(name)).unwrap();
    }
    let mut run = Run::start_full(
        &prefix,
        &["--duration", "3", "--inject", "kill:controller@1"],
        &[],
        Some(&rep),
    );
    run.expect_exit(3, Duration::from_secs(60));
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious");
    for name in [
        "report.json",
        "last_cycles.csv",
        "plant_period.hlog",
        "config.toml",
        "events.jsonl",
        "latency.png",
    ] {
        let md = std::fs::symlink_metadata(rep.join(name)).unwrap();
        assert!(md.is_file(), "{name} is not a regular file");
    }
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn a_report_directory_that_is_a_symlink_foreign_or_shared_is_refused_with_exit_2() {
    let _g = serial();
    let prefix = unique_prefix("repdir");
    let base = scratch(&format!("{prefix}s"));
    let real = base.join("real");
    std::fs::create_dir(&real).unwrap();
    let link = base.join("link");
    std::os::unix::fs::symlink(&real, &link).unwrap();
    let foreign = base.join("foreign");
    std::fs::create_dir(&foreign).unwrap();
    chown_nobody(&foreign);
    let shared = base.join("shared");
    std::fs::create_dir(&shared).unwrap();
    std::fs::set_permissions(&shared, std::fs::Permissions::from_mode(0o1777)).unwrap();
    let file = base.join("file");
    std::fs::write(&file, "x").unwrap();
    for (dir, says) in [
        (&link, "is a symlink"),
        (&foreign, "owned by uid 65534"),
        (&shared, "writable by its group or by others"),
        (&file, "cannot be opened as a directory"),
    ] {
        let mut run = Run::start_full(&prefix, &["--duration", "1"], &[], Some(dir));
        run.expect_exit(2, Duration::from_secs(20));
        let err = run.stderr();
        assert!(
            err.contains("--report-dir") && err.contains(says),
            "{says}: {err}"
        );
        assert_no_trace(&prefix, Duration::from_millis(200));
    }
    assert!(std::fs::read_dir(&real).unwrap().next().is_none());
}

#[test]
fn children_read_their_config_from_the_private_run_directory_and_die_with_the_supervisor() {
    let _g = serial();
    let prefix = unique_prefix("privcfg");
    let mut run = Run::start(&prefix, &["--duration", "30"]);
    wait_status_lines(&run, 1, Duration::from_secs(30));
    for b in ["plant-proc", "controller-proc", "estimator-proc"] {
        let cfg = child_config_path(&prefix, b);
        assert!(!cfg.starts_with(run.report_dir()), "{}", cfg.display());
        let dir = std::fs::symlink_metadata(cfg.parent().unwrap()).unwrap();
        assert!(
            dir.is_dir() && dir.uid() == rt::sys::euid(),
            "{}",
            cfg.display()
        );
        assert_eq!(dir.mode() & 0o077, 0, "{} is not private", cfg.display());
        let f = std::fs::symlink_metadata(&cfg).unwrap();
        assert!(f.is_file() && f.mode() & 0o077 == 0, "{}", cfg.display());
    }
    // Swapping the report directory's copy changes nothing the children read.
    let hostile = run.report_dir().join("hostile.toml");
    std::fs::write(&hostile, "[safety]\nheartbeat_timeout_ms = 600000\n").unwrap();
    std::fs::rename(&hostile, run.report_dir().join("config.toml")).unwrap();
    let pids = processes_of(&prefix);
    assert_eq!(pids.len(), 4, "{pids:?}");
    run.signal(rt::sys::SIGKILL);
    run.wait(Duration::from_secs(5));
    // Without their supervisor the children end at once (the plant brakes first).
    wait_gone(&pids, Duration::from_secs(1));
    assert!(
        run.stderr().contains("brake cause HeartbeatLost"),
        "{}",
        run.stderr()
    );
    // The killed supervisor's files are the next run's to clean.
    let mut next = Run::start(&prefix, &["--duration", "1"]);
    next.expect_exit(0, Duration::from_secs(30));
    assert_no_trace(&prefix, Duration::from_secs(3));
}

// Finding 2: iceoryx2's 0666 management file and predictable names.

/// Mode and owner of every shared-memory file of the runs of `prefix`.
fn shm_modes(prefix: &str) -> Vec<(String, u32, u32)> {
    files_of(prefix)
        .into_iter()
        .filter(|f| !f.starts_with('/'))
        .filter_map(|f| {
            let md = std::fs::symlink_metadata(Path::new("/dev/shm").join(&f)).ok()?;
            Some((f, md.mode() & 0o777, md.uid()))
        })
        .collect()
}

#[test]
fn a_runs_shared_memory_is_private_unpredictable_and_squatting_blocks_nothing() {
    let _g = serial();
    let prefix = unique_prefix("squat");
    // Another user plants what used to block a run: a 0-byte management file under the prefix's
    // old, predictable name, and files under the new naming scheme with a guessed nonce.
    let planted = [
        format!(
            "/dev/shm/{prefix}.9204dd183d1c4d8e1ff592a30766ffa6765aa8b5_node.0_10_0.global_mgmt"
        ),
        format!(
            "/dev/shm/{prefix}_00000000.9204dd183d1c4d8e1ff592a30766ffa6765aa8b5_node.0_10_0.global_mgmt"
        ),
    ];
    for p in &planted {
        assert!(as_nobody(&format!("umask 0; : > {p}")), "planting {p}");
    }
    // In the system's /dev/shm (as without root), where the planted files are.
    let mut run = Run::start(&prefix, &["--duration", "3", "--system-shm"]);
    wait_status_lines(&run, 1, Duration::from_secs(30));
    let mine: Vec<_> = shm_modes(&prefix)
        .into_iter()
        .filter(|(_, _, uid)| *uid == rt::sys::euid())
        .collect();
    assert!(
        mine.iter().any(|(f, _, _)| f.ends_with(".global_mgmt")),
        "{mine:?}"
    );
    for (f, mode, _) in &mine {
        assert_eq!(mode & 0o077, 0, "{f} has mode {mode:o}");
        // The other user cannot write garbage into it.
        assert!(
            !as_nobody(&format!("printf garbage >> /dev/shm/{f}")),
            "uid 65534 wrote into {f}"
        );
    }
    run.expect_exit(0, Duration::from_secs(30));
    let first = run.report().run_id;
    // The same prefix again: another run id.
    let mut again = Run::start(&prefix, &["--duration", "1"]);
    again.expect_exit(0, Duration::from_secs(30));
    let second = again.report().run_id;
    assert_ne!(first, second);
    assert!(first.starts_with(&format!("{prefix}_")), "{first}");
    for p in &planted {
        assert!(
            Path::new(p).exists(),
            "the other user's file was removed: {p}"
        );
        std::fs::remove_file(p).unwrap();
    }
    assert_no_trace(&prefix, Duration::from_secs(2));
}

/// Another user who watches /dev/shm and the private root with inotify, rescans them every
/// millisecond and scans the stack's processes for their /dev/shm, opens no file of 20 runs: the
/// stack's shared memory is a private tmpfs nobody else sees. The racer does open a file of the
/// prefix left readable in the system's /dev/shm (it can win).
#[test]
fn another_user_racing_for_the_runs_shared_memory_never_opens_a_file_of_it() {
    let _g = serial();
    let prefix = unique_prefix("racer");
    let root = std::env::temp_dir().join(format!("robot-stack-{}", rt::sys::euid()));
    let root = root.display().to_string();
    let (mut racer, home) = start_racer_as(NOBODY, &prefix, &prefix, &["/dev/shm", &root]);
    std::thread::sleep(Duration::from_millis(200));
    // The control: what the racer can reach, it opens.
    let control = format!("/dev/shm/{prefix}.control");
    std::fs::write(&control, b"").unwrap();
    std::fs::set_permissions(
        &control,
        std::os::unix::fs::PermissionsExt::from_mode(0o666),
    )
    .unwrap();
    let mut private = 0;
    for _ in 0..20 {
        let mut run = Run::start(&prefix, &["--duration", "0.2"]);
        run.expect_exit(0, Duration::from_secs(30));
        private += run.report().metadata.private_shared_memory as usize;
    }
    drop(racer.stdin.take());
    let out = racer.wait_with_output().unwrap();
    let _ = std::fs::remove_file(&control);
    let _ = std::fs::remove_dir_all(&home);
    let out = String::from_utf8_lossy(&out.stdout).into_owned();
    assert_eq!(private, 20, "every run had a private /dev/shm");
    assert!(out.contains("watching /dev/shm"), "{out}");
    assert!(out.contains(&format!("opened {prefix}.control")), "{out}");
    let opened: Vec<&str> = (out.lines())
        .filter(|l| l.starts_with("opened ") || l.starts_with("reached "))
        .filter(|l| !l.ends_with(".control"))
        .collect();
    assert!(
        opened.is_empty(),
        "the other user reached the run: {opened:?}\n{out}"
    );
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn a_squatted_private_root_falls_back_to_an_unpredictable_directory_that_is_removed() {
    let _g = serial();
    // A short prefix and base: iceoryx2's socket paths hold both (at most 107 bytes).
    let prefix = format!("fb{}", std::process::id() % 10_000);
    let base = PathBuf::from(format!("/tmp/fb{}", std::process::id() % 10_000));
    let _ = std::fs::remove_dir_all(&base);
    std::fs::create_dir(&base).unwrap();
    let stable = base.join(format!("robot-stack-{}", rt::sys::euid()));
    std::fs::create_dir(&stable).unwrap();
    chown_nobody(&stable);
    let mut run = Run::start_with_env(
        &prefix,
        &["--duration", "1"],
        &[("TMPDIR", base.to_str().unwrap())],
    );
    run.expect_exit(0, Duration::from_secs(30));
    assert!(
        run.stderr().contains("is not a private directory"),
        "{}",
        run.stderr()
    );
    let left: Vec<_> = std::fs::read_dir(&base)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        left,
        vec![format!("robot-stack-{}", rt::sys::euid())],
        "fallback left behind"
    );
    // A supervisor that dies leaves its fallback root; the next run removes it.
    let env = [("TMPDIR", base.to_str().unwrap())];
    let mut crashed = Run::start_with_env(&prefix, &["--duration", "30"], &env);
    wait_status_lines(&crashed, 1, Duration::from_secs(30));
    crashed.signal(rt::sys::SIGKILL);
    crashed.wait(Duration::from_secs(5));
    let fallbacks = || {
        (std::fs::read_dir(&base).unwrap().flatten())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with(&format!("robot-stack-{}-", rt::sys::euid())))
            .collect::<Vec<_>>()
    };
    assert_eq!(fallbacks().len(), 1, "the crashed run's root");
    std::thread::sleep(Duration::from_millis(2500));
    let mut next = Run::start_with_env(&prefix, &["--duration", "1"], &env);
    // Armed, not a status line: a 1 s run whose monitor stalls skips the ticks it missed and may
    // end before its 1000th, so it prints none (seen beside a 256 ms steal of the monitor's CPU).
    wait_stderr(&next, "armed: the run begins", 1, Duration::from_secs(30));
    assert_eq!(fallbacks().len(), 1, "only the live run's root");
    next.expect_exit(0, Duration::from_secs(30));
    assert!(
        next.stderr().contains("1 fallback director(ies) removed"),
        "{}",
        next.stderr()
    );
    assert!(fallbacks().is_empty(), "{:?}", fallbacks());
    let _ = std::fs::remove_dir_all(&base);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

// Finding 3: relaunching after a supervisor crash.

#[test]
fn a_relaunch_right_after_a_supervisor_crash_with_a_stopped_controller_always_works() {
    let _g = serial();
    let prefix = unique_prefix("crash");
    for i in 0..3 {
        let mut old = Run::start(&prefix, &["--duration", "60"]);
        wait_status_lines(&old, 1, Duration::from_secs(30));
        let pids = processes_of(&prefix);
        rt::sys::kill(child_pid(&prefix, "controller-proc"), rt::sys::SIGSTOP);
        old.signal(rt::sys::SIGKILL);
        old.wait(Duration::from_secs(5));
        // At once, the same prefix.
        let mut new = Run::start(&prefix, &["--duration", "1.5"]);
        let code = new.wait(Duration::from_secs(60)).code();
        assert_eq!(code, Some(0), "relaunch {i}: {}", new.stderr());
        assert_periods_counted(&new.report(), 0.75, MISS_BUDGET_1KHZ);
        // Nothing of the old run survived it, the stopped controller included.
        wait_gone(&pids, Duration::from_secs(1));
    }
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn a_supervisor_killed_during_start_up_leaves_no_child_behind() {
    let _g = serial();
    let prefix = unique_prefix("killstart");
    for delay_ms in [30, 150, 400] {
        let mut run = Run::start(&prefix, &["--duration", "30"]);
        std::thread::sleep(Duration::from_millis(delay_ms));
        let pids = processes_of(&prefix);
        run.signal(rt::sys::SIGKILL);
        run.wait(Duration::from_secs(5));
        let t = Instant::now();
        wait_gone(&pids, Duration::from_secs(1));
        // And none was being started at that moment either.
        std::thread::sleep(Duration::from_millis(100));
        assert!(
            processes_of(&prefix).is_empty(),
            "killed after {delay_ms} ms: {:?} alive {:?} later",
            processes_of(&prefix),
            t.elapsed()
        );
    }
    // A new run cleans what the killed ones left.
    let mut run = Run::start(&prefix, &["--duration", "1"]);
    run.expect_exit(0, Duration::from_secs(30));
    assert_no_trace(&prefix, Duration::from_secs(2));
}

// Finding 4: numbers.

#[test]
fn numbers_the_code_cannot_hold_are_refused_before_anything_starts() {
    let _g = serial();
    let prefix = unique_prefix("numbers");
    let cases: &[(&str, &[&str], &str)] = &[
        ("", &["--duration", "1e12"], "--duration"),
        (
            "",
            &["--duration", "5", "--inject", "kill:controller@1e12"],
            "faults.inject[0].at_s",
        ),
        (
            "",
            &["--duration", "5", "--inject", "kill:controller@6"],
            "faults.inject[0].at_s",
        ),
        (
            "[safety]\ncommand_timeout_ms = 4294967295\n",
            &[],
            "safety.command_timeout_ms",
        ),
        (
            "[safety]\ntde_window_ms = 4294967295\n",
            &[],
            "safety.tde_window_ms",
        ),
        ("[realtime]\nplant_cpu = 5000\n", &[], "realtime.plant_cpu"),
        (
            "[realtime]\ncontroller_cpu = 64\n",
            &[],
            "realtime.controller_cpu",
        ),
        (
            "[realtime]\ncpu_dma_latency_us = -2\n",
            &[],
            "realtime.cpu_dma_latency_us",
        ),
        (
            "[timing]\nmonitor_phase = 1.0\n",
            &[],
            "timing.monitor_phase",
        ),
        (
            "[timing]\nestimator_phase = nan\n",
            &[],
            "timing.estimator_phase",
        ),
        (
            "[timing]\nestimator_period_us = 600000\n",
            &[],
            "timing.estimator_period_us",
        ),
        (
            "[safety]\nestimator_max_restarts = 4294967295\n",
            &[],
            "safety.estimator_max_restarts",
        ),
        (
            "[[faults.inject]]\nat_s = 1.0\nkind = \"nan-command\"\ntarget = \"plant\"\n",
            &[],
            "faults.inject[0].target",
        ),
        ("", &["--inject", "nan-command:plant@1"], "nan-command"),
    ];
    for (toml, args, field) in cases {
        let mut a: Vec<&str> = args.to_vec();
        let cfg;
        if !toml.is_empty() {
            cfg = write_config(&prefix, "bad.toml", toml);
            a.extend(["--config", cfg.to_str().unwrap()]);
        }
        let mut run = Run::start(&prefix, &a);
        let code = run.wait(Duration::from_secs(20)).code();
        let err = run.stderr();
        assert_eq!(code, Some(2), "{field}: {err}");
        assert!(err.contains(field), "{field} not named: {err}");
        assert!(!err.contains("panicked"), "{err}");
        assert_no_trace(&prefix, Duration::from_millis(200));
    }
}

// Finding 5: exit codes and lost reports.

#[test]
fn ctrl_c_during_start_up_exits_0_and_leaves_nothing() {
    let _g = serial();
    let prefix = unique_prefix("intstart");
    // A plant that never gets ready keeps the supervisor in its start-up for sure.
    let bins = stand_in_bins(
        &prefix,
        &[(
            "plant-proc",
            "#!/bin/sh\nwhile :; do sleep 1; done\n".into(),
        )],
    );
    let mut run = Run::start(&prefix, &["--bin-dir", bins.to_str().unwrap()]);
    std::thread::sleep(Duration::from_millis(500));
    run.signal(rt::sys::SIGINT);
    run.expect_exit(0, Duration::from_secs(10));
    assert!(
        run.stderr().contains("interrupted during start-up"),
        "{}",
        run.stderr()
    );
    assert_no_trace(&prefix, Duration::from_secs(2));
    // With the real children, at an arbitrary moment of their start-up.
    let mut run = Run::start(&prefix, &[]);
    std::thread::sleep(Duration::from_millis(150));
    run.signal(rt::sys::SIGINT);
    run.expect_exit(0, Duration::from_secs(10));
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn a_quit_during_start_up_exits_0_with_a_report_that_says_the_run_never_armed() {
    let _g = serial();
    let prefix = unique_prefix("quitstart");
    // A plant that never gets ready: the QUIT at 0.15 s comes during the start-up for sure.
    let bins = stand_in_bins(
        &prefix,
        &[(
            "plant-proc",
            "#!/bin/sh\nwhile :; do sleep 1; done\n".into(),
        )],
    );
    let t0 = std::time::Instant::now();
    let mut run = Run::start(&prefix, &["--bin-dir", bins.to_str().unwrap()]);
    // At 0.15 s, or once the plant runs (the handlers are in place) if a stall made that later.
    wait_child_pid(&prefix, "plant-proc", Duration::from_secs(10));
    std::thread::sleep(Duration::from_millis(150).saturating_sub(t0.elapsed()));
    run.signal(rt::sys::SIGQUIT);
    run.expect_exit(0, Duration::from_secs(10));
    let rep = run.report();
    assert_eq!(rep.outcome, "never-armed", "{}", run.stderr());
    assert_eq!(rep.exit_code, 0);
    assert_eq!(rep.armed_duration_s, 0.0);
    assert_eq!(rep.prefix, prefix);
    assert!(rep.files.contains(&"report.json".to_string()));
    assert!(run.report_dir().join("config.toml").is_file());
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn an_estimator_that_dies_during_start_up_is_started_again() {
    let _g = serial();
    let prefix = unique_prefix("eststart");
    let marker = scratch(&format!("{prefix}m")).join("once");
    let real = bin_dir().join("estimator-proc");
    let script = format!(
        "#!/bin/sh\nif [ ! -e {m} ]; then : > {m}; echo 'estimator-proc: error: simulated' >&2; exit 1; fi\nexec {r} \"$@\"\n",
        m = marker.display(),
        r = real.display()
    );
    let bins = stand_in_bins(&prefix, &[("estimator-proc", script)]);
    let mut run = Run::start(
        &prefix,
        &["--duration", "2", "--bin-dir", bins.to_str().unwrap()],
    );
    run.expect_exit(0, Duration::from_secs(60));
    assert!(
        run.stderr()
            .contains("estimator-proc exited during start-up")
            && run.stderr().contains("starting it again"),
        "{}",
        run.stderr()
    );
    assert!(run.report().counts.profiles_received > 100);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

/// Start-up watches every child already started, not only the one starting: an estimator SIGKILLed
/// while the controller starts (a stand-in that waits 3 s, then runs the real controller) is started
/// again, and the run completes.
#[test]
fn an_estimator_killed_while_the_controller_starts_is_started_again() {
    let _g = serial();
    let prefix = unique_prefix("estctl");
    let real = bin_dir().join("controller-proc");
    let script = format!("#!/bin/sh\nsleep 3\nexec {} \"$@\"\n", real.display());
    let bins = stand_in_bins(&prefix, &[("controller-proc", script)]);
    let mut run = Run::start(
        &prefix,
        &["--duration", "2", "--bin-dir", bins.to_str().unwrap()],
    );
    let est = wait_child_pid(&prefix, "estimator-proc", Duration::from_secs(10));
    // The estimator is up; the controller's stand-in sleeps until 3 s after its start.
    std::thread::sleep(Duration::from_millis(1000));
    rt::sys::kill(est, rt::sys::SIGKILL);
    run.expect_exit(0, Duration::from_secs(60));
    assert!(
        run.stderr()
            .contains("estimator-proc exited during start-up")
            && run.stderr().contains("starting it again"),
        "{}",
        run.stderr()
    );
    assert_eq!(run.report().outcome, "completed");
    assert!(run.report().counts.profiles_received > 100);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn a_safe_stop_whose_report_cannot_be_written_exits_3_and_prints_the_record() {
    let _g = serial();
    let prefix = unique_prefix("noreport");
    let mut run = Run::start(
        &prefix,
        &["--duration", "10", "--inject", "kill:controller@2"],
    );
    wait_status_lines(&run, 1, Duration::from_secs(30));
    // The report directory disappears under the run (as a full or failed disk would refuse it).
    std::fs::remove_dir_all(run.report_dir()).unwrap();
    run.expect_exit(3, Duration::from_secs(30));
    let err = run.stderr();
    assert!(err.contains("the report is incomplete"), "{err}");
    assert!(err.contains("\"reason\": \"ControllerDied\""), "{err}");
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn a_closed_stdout_and_stderr_never_panic_and_never_lose_the_report() {
    use std::os::unix::process::CommandExt as _;
    let _g = serial();
    let prefix = unique_prefix("pipes");
    let dir = scratch(&prefix);
    // `supervisor run 2>&1 | head -c 0`: both ends closed before the first line.
    let mut child = Command::new(supervisor_bin())
        .process_group(0)
        .args([
            "run",
            "--no-shield",
            "--duration",
            "2",
            "--prefix",
            &prefix,
            "--report-dir",
        ])
        .arg(dir.join("report"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    drop(child.stderr.take());
    let guard = Run {
        prefix: prefix.clone(),
        dir: dir.clone(),
        child: None,
    };
    let t = Instant::now();
    let st = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        assert!(t.elapsed() < Duration::from_secs(60), "no exit");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(st.code(), Some(0), "exit {st:?} (101 is a panic)");
    let rep = guard.report();
    assert_eq!(rep.outcome, "completed");
    drop(guard);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

// An estimator restart still under way when the run ends.

#[test]
fn an_estimator_restart_under_way_when_the_run_ends_leaves_no_process() {
    let _g = serial();
    let prefix = unique_prefix("latere");
    let bins = stand_in_bins(
        &prefix,
        &[(
            "estimator-proc",
            // Perl (Debian's perl-base is essential) sleeps without forking: a shell loop forks
            // `sleep`, and that fork, a copy with the run id on its command line until it execs,
            // outlives the killed shell for a moment (seen once under stress-ng).
            "#!/usr/bin/perl\nsleep 1000;\n".into(),
        )],
    );
    let dir = scratch(&format!("{prefix}r"));
    let record = dir.join("processes");
    std::fs::write(&record, "").unwrap();
    for delay_ms in [0, 5, 50] {
        let r = supervisor::launch::launcher::Restarter::spawn(
            supervisor::launch::launcher::ChildLaunch {
                exe: ipc_types::PerProcess::from_fn(|p| bins.join(p.binary())),
                run_id: format!("{prefix}_0000abcd"),
                config_file: dir.join("config.toml"),
                ipc_root: dir.clone(),
                no_rt: true,
                record: record.clone(),
                report_dir: None,
            },
        )
        .unwrap();
        let point = rt::child::ResumePoint::Estimate(rt::child::ResumeEstimate {
            stiffness: [0.8, 0.8],
            damping: [0.5, 0.5],
        });
        assert!(r.ask(ipc_types::Process::Estimator, point));
        std::thread::sleep(Duration::from_millis(delay_ms));
        drop(r);
        assert!(
            processes_of(&prefix).is_empty(),
            "after {delay_ms} ms: {:?}",
            processes_of(&prefix)
        );
    }
}

/// A plant stopped again right after the shutdown continued it: the shutdown's wait runs out, the
/// plant is killed, and the run says so: a forced stop named in the report, the table and exit 4.
#[test]
fn a_plant_stopped_during_the_shutdown_is_killed_and_the_forced_stop_named() {
    let _g = serial();
    let prefix = unique_prefix("forced");
    let mut run = Run::start(&prefix, &["--duration", "30"]);
    wait_status_lines(&run, 1, Duration::from_secs(30));
    let plant = child_pid(&prefix, "plant-proc");
    rt::sys::kill(plant, rt::sys::SIGSTOP);
    let t = Instant::now();
    while proc_state(plant) != Some('T') {
        assert!(
            t.elapsed() < Duration::from_secs(2),
            "the plant did not stop"
        );
        std::thread::sleep(Duration::from_micros(200));
    }
    // The shutdown continues stopped children once; stop the plant again at once (it brakes for
    // about 100 ms before it ends).
    run.signal(rt::sys::SIGINT);
    while proc_state(plant) == Some('T') {
        assert!(
            t.elapsed() < Duration::from_secs(5),
            "the shutdown never continued the plant"
        );
        std::thread::sleep(Duration::from_micros(100));
    }
    let stopped_again = rt::sys::kill(plant, rt::sys::SIGSTOP);
    std::thread::sleep(Duration::from_millis(20));
    let held_stopped = proc_state(plant) == Some('T');
    let code = run.wait(Duration::from_secs(30)).code();
    let rep = run.report();
    if stopped_again && held_stopped {
        assert_eq!(code, Some(4), "{}", run.stderr());
        assert_eq!(rep.outcome, "interrupted");
        assert_eq!(rep.forced_stop, vec!["plant-proc".to_string()]);
        assert!(
            run.stdout().contains("FORCED STOP: plant-proc"),
            "{}",
            run.stdout()
        );
        assert!(
            run.stderr().contains("plant-proc exited at",)
                && run
                    .stderr()
                    .contains("killed by the supervisor: still running 3.0 s into the shutdown"),
            "{}",
            run.stderr()
        );
    } else {
        // The plant ended before the second stop (a host stall held this test back): an orderly end.
        assert_eq!(code, Some(0), "{}", run.stderr());
        assert!(rep.forced_stop.is_empty());
    }
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}
