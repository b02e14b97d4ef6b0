//! No neighbour, client or service manager can end a run badly: half-open live connections, binaries
//! and configs another user could have written, another user racing for a non-root run's shared
//! memory, systemd's stop (TERM to the whole group) and its notify protocol, a plant slowed to a
//! crawl, and a dependency stopped during the start-up. These tests act as other users (uid 65533,
//! 65534) with `setpriv` and set limits with `prlimit`: they run as root.

mod common;

use std::net::TcpStream;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use common::*;
use stack_tools::foxglove_client::{Client, Received, address_in};

fn chmod(p: &Path, mode: u32) {
    std::fs::set_permissions(p, std::fs::Permissions::from_mode(mode)).unwrap();
}

/// Waits for the live view's address in the run's stderr.
fn live_address(run: &Run) -> String {
    wait_stderr(run, "live view on ws://", 1, Duration::from_secs(30));
    address_in(&run.stderr()).expect("the live view's address")
}

/// `n` TCP connections to `addr` that never begin their WebSocket handshake (each accepted by the
/// kernel; the server may close any at once), held by the caller.
fn half_open(addr: &str, n: usize) -> Vec<TcpStream> {
    let at: std::net::SocketAddr = addr.parse().unwrap();
    (0..n)
        .filter_map(|_| TcpStream::connect_timeout(&at, Duration::from_secs(2)).ok())
        .collect()
}

/// A well-behaved Foxglove client is served: connects (retrying while the server refuses it at its
/// limit, for at most `within`) and gets a plant state.
fn served_within(addr: &str, within: Duration) -> bool {
    let t0 = Instant::now();
    while t0.elapsed() < within {
        if let Ok(mut c) = Client::connect(addr, Duration::from_millis(500)) {
            let t1 = Instant::now();
            while t1.elapsed() < Duration::from_secs(3) {
                match c.read() {
                    Received::Message(topic, _, _) if topic == "/plant/state" => return true,
                    Received::Closed => break,
                    _ => {}
                }
            }
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    false
}

/// Polls the run until it exits; how long after `text` first showed in its stderr it did.
fn exit_after(run: &mut Run, text: &str, limit: Duration) -> (Option<i32>, Duration) {
    let t0 = Instant::now();
    let mut seen: Option<Instant> = None;
    loop {
        if seen.is_none() && run.stderr().contains(text) {
            seen = Some(Instant::now());
        }
        if run.has_exited() {
            let code = run.wait(Duration::from_secs(1)).code();
            let since = seen.map_or(Duration::MAX, |s| s.elapsed());
            return (code, since);
        }
        assert!(
            t0.elapsed() < limit,
            "no exit within {limit:?}\n{}",
            run.stderr()
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// The report thread ends the run's last line of the children with this (the plant's exit).
const LAST_CHILD: &str = "plant-proc exited at";

#[test]
fn half_open_connections_neither_starve_a_restart_nor_delay_the_end() {
    let _g = serial();
    let prefix = unique_prefix("halfopen");
    // The usual soft limit, as the hard one too: the supervisor cannot raise it.
    let mut run = Run::start_wrapped(
        &prefix,
        &["prlimit", "--nofile=1024:1024", "--"],
        &["--duration", "9", "--live", "127.0.0.1:0"],
        &[],
        None,
    );
    let addr = live_address(&run);
    wait_status_lines(&run, 1, Duration::from_secs(30));
    let held = half_open(&addr, 2000);
    assert!(held.len() >= 1500, "only {} connections", held.len());
    // Descriptors to spare for a restart: the estimator, killed now, is started again.
    let estimator = child_pid(&prefix, "estimator-proc");
    rt::sys::kill(estimator, rt::sys::SIGKILL);
    wait_stderr(
        &run,
        "restarting estimator-proc",
        1,
        Duration::from_secs(10),
    );
    let t0 = Instant::now();
    let restarted = loop {
        let new = system_tests::processes_of(&prefix)
            .into_iter()
            .any(|(p, c)| c == "estimator-proc" && p != estimator);
        if new || t0.elapsed() > Duration::from_secs(10) {
            break new;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(restarted, "no new estimator\n{}", run.stderr());
    // The half-open ones time out (2 s); a well-behaved client is then served.
    assert!(
        served_within(&addr, Duration::from_secs(6)),
        "a well-behaved client was not served\n{}",
        run.stderr()
    );
    // The run ends on time, the connections still held: the supervisor exits soon after its last
    // child (the report, latency.png and the recording's end are written in between).
    let (code, after) = exit_after(&mut run, LAST_CHILD, Duration::from_secs(60));
    let err = run.stderr();
    assert_eq!(code, Some(0), "{err}");
    assert!(
        after < Duration::from_secs(2),
        "exited {after:?} after its last child\n{err}"
    );
    assert!(!err.contains("Too many open files"), "{err}");
    let rep = run.report();
    assert_eq!(rep.outcome, "completed");
    assert_eq!(
        rep.estimator_restarts.len(),
        1,
        "{:?}",
        rep.estimator_restarts
    );
    let live = rep
        .recording
        .as_ref()
        .and_then(|r| r.live.clone())
        .expect("live");
    assert!(live.refused > 0, "{live:?}");
    assert!(live.handshake_timeouts > 0, "{live:?}");
    assert!(live.clients_served >= 1, "{live:?}");
    assert_eq!(live.accept_errors, 0, "{live:?}");
    drop(held);
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn one_half_open_connection_does_not_keep_a_finished_run_alive() {
    let _g = serial();
    let prefix = unique_prefix("oneopen");
    let mut run = Run::start(&prefix, &["--duration", "3", "--live", "127.0.0.1:0"]);
    let addr = live_address(&run);
    let held = half_open(&addr, 1);
    assert_eq!(held.len(), 1);
    let (code, after) = exit_after(&mut run, LAST_CHILD, Duration::from_secs(60));
    assert_eq!(code, Some(0), "{}", run.stderr());
    assert!(
        after < Duration::from_secs(2),
        "exited {after:?} after its last child"
    );
    drop(held);
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

/// A directory of stand-in binaries whose plant-proc, if it ever runs, leaves `marker`.
fn bins_with_a_marking_plant(prefix: &str, marker: &Path) -> PathBuf {
    let script = format!("#!/bin/sh\ntouch {}\nexit 1\n", marker.display());
    stand_in_bins(prefix, &[("plant-proc", script)])
}

#[test]
fn a_plant_proc_another_user_could_have_written_is_refused_and_never_run() {
    let _g = serial();
    let prefix = unique_prefix("foreignbin");
    let marker = scratch(&format!("{prefix}m")).join("ran");
    let bins = bins_with_a_marking_plant(&prefix, &marker);
    let refused = |args: &[&str], why: &str| {
        let mut run = Run::start(&prefix, args);
        run.expect_exit(2, Duration::from_secs(30));
        assert!(run.stderr().contains(why), "{why}: {}", run.stderr());
        assert!(!marker.exists(), "the foreign plant-proc ran");
    };
    let dir = bins.to_str().unwrap();
    // A bin dir that another user can write.
    chmod(&bins, 0o777);
    refused(&["--bin-dir", dir], "writable by its group or by others");
    // A plant-proc that another user owns, in a directory of ours.
    chmod(&bins, 0o755);
    std::os::unix::fs::lchown(bins.join("plant-proc"), Some(65534), Some(65534)).unwrap();
    refused(&["--bin-dir", dir], "owned by uid 65534");
    // Or that its group may write.
    std::os::unix::fs::lchown(bins.join("plant-proc"), Some(0), Some(0)).unwrap();
    chmod(&bins.join("plant-proc"), 0o775);
    refused(&["--bin-dir", dir], "plant-proc");
    // --allow-foreign downgrades the refusal to a warning: it then runs (and fails its start-up).
    let mut run = Run::start(&prefix, &["--bin-dir", dir, "--allow-foreign"]);
    run.expect_exit(1, Duration::from_secs(30));
    assert!(
        run.stderr().contains("accepted (--allow-foreign)"),
        "{}",
        run.stderr()
    );
    assert!(marker.exists(), "with --allow-foreign the binary runs");
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn a_config_or_report_directory_of_another_user_is_refused_before_anything_starts() {
    let _g = serial();
    let prefix = unique_prefix("foreigncfg");
    let base = scratch(&format!("{prefix}d"));
    let cfg = base.join("cfg.toml");
    std::fs::write(&cfg, "[safety]\ncommand_timeout_ms = 20\n").unwrap();
    let c = cfg.to_str().unwrap();
    let refused = |args: &[&str], why: &str| {
        let mut run = Run::start(&prefix, args);
        run.expect_exit(2, Duration::from_secs(30));
        let err = run.stderr();
        assert!(err.contains(why), "{why}: {err}");
        assert!(!err.contains("armed"), "{err}");
    };
    // Writable by everybody.
    chmod(&cfg, 0o666);
    refused(
        &["--config", c, "--duration", "1"],
        "writable by its group or by others",
    );
    chmod(&cfg, 0o644);
    // Owned by another user.
    std::os::unix::fs::lchown(&cfg, Some(65534), Some(65534)).unwrap();
    refused(&["--config", c, "--duration", "1"], "owned by uid 65534");
    std::os::unix::fs::lchown(&cfg, Some(0), Some(0)).unwrap();
    // Reached through a parent that is another user's symlink.
    let link = base.join("theirs");
    std::os::unix::fs::symlink(&base, &link).unwrap();
    std::os::unix::fs::lchown(&link, Some(65534), Some(65534)).unwrap();
    let through = link.join("cfg.toml");
    refused(
        &["--config", through.to_str().unwrap(), "--duration", "1"],
        "a symlink owned by uid 65534",
    );
    // A report directory inside another user's sticky directory (its owner may remove our files).
    let sticky = base.join("sticky");
    std::fs::create_dir(&sticky).unwrap();
    chmod(&sticky, 0o1777);
    std::os::unix::fs::lchown(&sticky, Some(65534), Some(65534)).unwrap();
    let rep = sticky.join("report");
    let mut run = Run::start_full(&prefix, &["--duration", "1"], &[], Some(&rep));
    run.expect_exit(2, Duration::from_secs(30));
    assert!(
        run.stderr().contains("owned by uid 65534"),
        "{}",
        run.stderr()
    );
    assert!(!rep.exists(), "the report directory was made there");
    assert_no_trace(&prefix, Duration::from_secs(2));
}

/// A run as a user other than root (65534), raced by a third (65533) who watches /dev/shm and the
/// run's root with inotify: the run's shared memory is a private tmpfs in a user namespace of its
/// own, and the racer opens no file of it in 20 runs. Where the kernel forbids an unprivileged user
/// namespace, the run says so, and that is what is checked instead.
#[test]
fn as_another_user_a_runs_shared_memory_is_private_to_it() {
    let _g = serial();
    let prefix = unique_prefix("nonroot");
    let home = scratch(&format!("{prefix}h"));
    std::os::unix::fs::lchown(&home, Some(65534), Some(65534)).unwrap();
    let report = home.join("report");
    let root = std::env::temp_dir().join("robot-stack-65534");
    let root = root.display().to_string();
    let (mut racer, racer_home) = start_racer_as(65533, &prefix, &prefix, &["/dev/shm", &root]);
    std::thread::sleep(Duration::from_millis(200));
    let as_nobody = [
        "setpriv",
        "--reuid=65534",
        "--regid=65534",
        "--clear-groups",
    ];
    let mut private = 0;
    let runs = 20;
    for _ in 0..runs {
        let args = ["--duration", "0.3"];
        let mut run = Run::start_wrapped(&prefix, &as_nobody, &args, &[], Some(&report));
        run.expect_exit(0, Duration::from_secs(30));
        let text = std::fs::read_to_string(report.join("report.json")).unwrap();
        let rep: RunReport = serde_json::from_str(&text).unwrap();
        if rep.metadata.private_shared_memory {
            private += 1;
        } else {
            assert!(
                run.stderr().contains("no private /dev/shm for the run"),
                "{}",
                run.stderr()
            );
        }
    }
    drop(racer.stdin.take());
    let out = racer.wait_with_output().unwrap();
    let _ = std::fs::remove_dir_all(&racer_home);
    let out = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(out.contains("watching /dev/shm"), "{out}");
    if private == runs {
        let opened: Vec<&str> = (out.lines())
            .filter(|l| l.starts_with("opened ") || l.starts_with("reached "))
            .collect();
        assert!(
            opened.is_empty(),
            "the other user reached the run: {opened:?}\n{out}"
        );
    } else {
        // No user namespace here: every run said so (checked above).
        assert_eq!(private, 0, "some runs had a private /dev/shm and some not");
    }
    assert_no_trace(&prefix, Duration::from_secs(2));
}

/// The datagrams a notify socket at `path` receives, with when each came, until `stop` is set.
fn notify_listener(
    path: &Path,
) -> (
    std::sync::Arc<std::sync::atomic::AtomicBool>,
    std::thread::JoinHandle<Vec<(Instant, String)>>,
) {
    let sock = std::os::unix::net::UnixDatagram::bind(path).unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let s = stop.clone();
    let t = std::thread::spawn(move || {
        let mut got = Vec::new();
        let mut buf = [0u8; 4096];
        while !s.load(std::sync::atomic::Ordering::SeqCst) {
            if let Ok(n) = sock.recv(&mut buf) {
                got.push((
                    Instant::now(),
                    String::from_utf8_lossy(&buf[..n]).into_owned(),
                ));
            }
        }
        got
    });
    (stop, t)
}

/// What systemd does: a notify socket and a 200 ms watchdog, then `systemctl stop` with the default
/// `KillMode=control-group`, TERM to every process of the stack at once.
#[test]
fn term_to_the_whole_group_is_an_ordered_stop_and_sd_notify_says_each_step() {
    let _g = serial();
    let prefix = unique_prefix("sdnotify");
    let sock = scratch(&format!("{prefix}s")).join("notify");
    let (stop, listener) = notify_listener(&sock);
    let env = [
        ("NOTIFY_SOCKET", sock.to_str().unwrap()),
        ("WATCHDOG_USEC", "200000"),
    ];
    let mut run = Run::start_with_env(&prefix, &["--duration", "30"], &env);
    wait_status_lines(&run, 2, Duration::from_secs(30));
    let termed = Instant::now();
    signal_group(&run, rt::sys::SIGTERM);
    run.expect_exit(0, Duration::from_secs(30));
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    let got = listener.join().unwrap();
    let err = run.stderr();
    let rep = run.report();
    assert_eq!(rep.outcome, "interrupted", "{err}");
    assert!(rep.safe_stop.is_none(), "{:?}", rep.safe_stop);
    // Each child ended on the supervisor's word, the plant braking and holding first.
    for child in ["plant-proc", "controller-proc", "estimator-proc"] {
        let line = format!("{child} exited at");
        let said = err.lines().find(|l| l.contains(&line)).unwrap_or_default();
        assert!(
            said.contains("on the supervisor's word"),
            "{child}: {said}\n{err}"
        );
    }
    let at = |what: &str| got.iter().position(|(_, m)| m.lines().any(|l| l == what));
    let ready = at("READY=1").expect("READY=1");
    let stopping = at("STOPPING=1").expect("STOPPING=1");
    assert!(ready < stopping);
    assert!(got[ready].1.contains("STATUS=armed"), "{:?}", got[ready]);
    assert!(got[stopping].0 >= termed, "STOPPING=1 before the TERM");
    let pings: Vec<Instant> = (got.iter())
        .filter(|(_, m)| m.lines().any(|l| l == "WATCHDOG=1"))
        .map(|(t, _)| *t)
        .collect();
    assert!(
        at("WATCHDOG=1").is_some_and(|w| w > ready),
        "a ping before READY"
    );
    // At half the watchdog's 200 ms: the median gap, robust to a stall of the machine.
    let mut gaps: Vec<Duration> = pings.windows(2).map(|w| w[1] - w[0]).collect();
    gaps.sort();
    assert!(gaps.len() >= 5, "{} pings", pings.len());
    let median = gaps[gaps.len() / 2];
    assert!(
        (Duration::from_millis(80)..Duration::from_millis(200)).contains(&median),
        "median ping gap {median:?}"
    );
    assert!(
        got.iter().any(|(_, m)| m.contains("STATUS=running")),
        "{got:?}"
    );
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

/// A plant stopped 50 of every 60 ms for 4 s (each stop below the 75 ms hang limit) runs at a
/// fifth of real time, which no deadline counted in ticks notices: the real-time factor does. On a
/// noisy machine one of the test's stops may itself run long; a stop of 75 ms is then a hang, and
/// that is what the run must say instead.
#[test]
fn a_plant_stopped_50_of_every_60_ms_is_stopped_on_its_real_time_factor() {
    let _g = serial();
    let prefix = unique_prefix("slowplant");
    let mut run = Run::start(&prefix, &["--duration", "20"]);
    wait_status_lines(&run, 2, Duration::from_secs(30));
    let plant = child_pid(&prefix, "plant-proc");
    let longest = stop_50_of_every_60_ms(&run, plant);
    run.expect_exit(3, Duration::from_secs(60));
    let rep = run.report();
    let s = safe_stop(&rep);
    if longest >= Duration::from_millis(74) && s.reason == "ChildHung" {
        return;
    }
    assert_eq!(
        s.reason, "RealTimeFactorLow",
        "longest stop {longest:?}: {s:?}"
    );
    assert!(s.value < 0.5 && s.limit == 0.5, "{s:?}");
    assert!(rep.timing.worst_real_time_factor < 0.5, "{:?}", rep.timing);
    assert!(
        run.stderr().contains("real-time factor"),
        "{}",
        run.stderr()
    );
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

/// Stops `pid` 50 of every 60 ms for 4 s or until the run says SAFE STOP or `pid` is gone; the
/// longest stop it measured (a noisy machine may make one run long).
fn stop_50_of_every_60_ms(run: &Run, pid: i32) -> Duration {
    let (t0, mut longest) = (Instant::now(), Duration::ZERO);
    let stopping = |run: &Run| run.stderr().contains("SAFE STOP") || !rt::sys::process_exists(pid);
    while t0.elapsed() < Duration::from_secs(4) && !stopping(run) {
        let stopped = Instant::now();
        rt::sys::kill(pid, rt::sys::SIGSTOP);
        std::thread::sleep(Duration::from_millis(50));
        rt::sys::kill(pid, rt::sys::SIGCONT);
        longest = longest.max(stopped.elapsed());
        std::thread::sleep(Duration::from_millis(10));
    }
    if rt::sys::process_exists(pid) {
        rt::sys::kill(pid, rt::sys::SIGCONT);
    }
    longest
}

/// The supervisor stopped 50 of every 60 ms (each stop below the children's 75 ms limit on its
/// heartbeat) watches a sixth of the plant's time: its own real-time factor, against the plant's,
/// stops the run. A stop that ran 75 ms is a lost supervisor to the plant, which brakes on its own:
/// what the run must say instead.
#[test]
fn a_supervisor_stopped_50_of_every_60_ms_stops_the_run_as_a_starved_monitor() {
    let _g = serial();
    let prefix = unique_prefix("slowsup");
    let mut run = Run::start(&prefix, &["--duration", "20"]);
    wait_status_lines(&run, 2, Duration::from_secs(30));
    let longest = stop_50_of_every_60_ms(&run, run.pid());
    run.expect_exit(3, Duration::from_secs(60));
    let rep = run.report();
    let s = safe_stop(&rep);
    if longest >= Duration::from_millis(74) && s.reason == "PlantBrakedOnItsOwn" {
        eprintln!("a stop ran {longest:?}: the plant braked on its own, as it must");
        return;
    }
    assert_eq!(
        s.reason, "MonitorStarved",
        "longest stop {longest:?}: {s:?}"
    );
    assert!(s.value < 0.5 && s.limit == 0.5, "{s:?}");
    assert!(
        rep.timing.worst_monitor_real_time_factor < 0.5,
        "{:?}",
        rep.timing
    );
    // The plant ran on, ahead of its watcher: its own factor is not the one that fell.
    assert!(rep.timing.worst_real_time_factor > 0.9, "{:?}", rep.timing);
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

/// The estimator stopped while the controller starts (the controller waits for its first profile):
/// the start-up, or the monitor if the start-up was done, names the estimator within its hang limit
/// (1 s, counted in ticks: never before it), kills it and starts it again; the controller is not
/// blamed.
#[test]
fn a_stopped_estimator_during_the_controllers_start_up_is_named_within_its_hang_limit() {
    let _g = serial();
    let prefix = unique_prefix("stopdep");
    let mut run = Run::start(&prefix, &["--duration", "6"]);
    wait_child_pid(&prefix, "controller-proc", Duration::from_secs(30));
    let estimator = child_pid(&prefix, "estimator-proc");
    rt::sys::kill(estimator, rt::sys::SIGSTOP);
    let stopped = Instant::now();
    wait_stderr(&run, "killed as hung", 1, Duration::from_secs(10));
    let named = stopped.elapsed();
    run.expect_exit(0, Duration::from_secs(60));
    let err = run.stderr();
    let line = err.lines().find(|l| l.contains("killed as hung")).unwrap();
    assert!(line.contains("estimator-proc"), "{line}");
    assert!(!err.contains("did not report ready"), "{err}");
    assert!(
        named >= Duration::from_millis(990),
        "named after {named:?}: {line}"
    );
    // Within the limit, and what the run's own stalls held back (the limit counts ticks).
    let stalled = Duration::from_secs_f64(run.report().stalls.total_ms / 1e3);
    assert!(
        named < Duration::from_secs(3) + stalled,
        "named after {named:?} (stalls {stalled:?}): {line}"
    );
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}
