//! Shared helpers of the system tests: the binaries, unique prefixes, a supervisor that is always
//! cleaned up, and the no-trace check.

#![allow(dead_code)]

pub mod fleet;
pub mod scene;

use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant};

pub use supervisor::report::{RunReport, SafeStopRecord};

/// One real-time system test at a time in a test binary (these machines have 2 cores).
static SERIAL: Mutex<()> = Mutex::new(());

pub fn serial() -> MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// `target/<profile>`: the directory of the binaries (cargo builds them before running the tests).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.parent().unwrap().parent().unwrap().to_path_buf()
}

pub fn supervisor_bin() -> PathBuf {
    let b = bin_dir().join("supervisor");
    assert!(
        b.is_file(),
        "{} missing: `cargo test --release --workspace` builds it",
        b.display()
    );
    b
}

/// A prefix no other test or run uses.
pub fn unique_prefix(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    let n = N.fetch_add(1, Ordering::SeqCst);
    let tag: String = tag.chars().take(8).collect();
    format!("t{}_{}_{}", std::process::id() % 100_000, n, tag)
}

/// A scratch directory for one test.
pub fn scratch(prefix: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("robot-stack-test-{prefix}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Pids of live processes whose command line names `--prefix <prefix>`.
pub fn processes_of(prefix: &str) -> Vec<i32> {
    system_tests::processes_of(prefix)
        .into_iter()
        .map(|(p, _)| p)
        .collect()
}

/// Waits up to `within` for every one of `pids` to be gone (a zombie counts as gone: its parent
/// reaps it); panics naming those still alive.
pub fn wait_gone(pids: &[i32], within: Duration) {
    let t = Instant::now();
    while pids.iter().any(|p| rt::sys::process_exists(*p)) {
        let alive: Vec<_> = pids
            .iter()
            // A zombie is gone for our purpose (reaped by whoever is its parent).
            .filter(|p| system_tests::proc_state(**p).is_some_and(|s| s != 'Z'))
            .collect();
        if alive.is_empty() {
            return;
        }
        assert!(
            t.elapsed() < within,
            "still alive after {within:?}: {alive:?}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Shared-memory files and run directories of `prefix`.
pub fn files_of(prefix: &str) -> Vec<String> {
    system_tests::files_of(prefix)
}

/// Waits up to `within` for every process and file of `prefix` to be gone; panics naming what is left.
pub fn assert_no_trace(prefix: &str, within: Duration) {
    let start = Instant::now();
    loop {
        let procs = processes_of(prefix);
        let files = files_of(prefix);
        if procs.is_empty() && files.is_empty() {
            return;
        }
        if start.elapsed() > within {
            panic!("left behind by run {prefix}: processes {procs:?}, files {files:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A supervisor run; killed (with its children) when dropped, whatever the test did.
pub struct Run {
    pub prefix: String,
    pub dir: PathBuf,
    pub child: Option<Child>,
}

impl Run {
    /// `supervisor run --prefix P --report-dir DIR/report <args>`, in a process group of its own (its
    /// children join it), so a test can signal the whole stack at once without signalling itself.
    pub fn start(prefix: &str, args: &[&str]) -> Run {
        Self::start_with_env(prefix, args, &[])
    }

    /// [`Run::start`] with environment variables set for the supervisor.
    pub fn start_with_env(prefix: &str, args: &[&str], env: &[(&str, &str)]) -> Run {
        Self::start_full(prefix, args, env, None)
    }

    /// [`Run::start`] with environment variables and, when given, another report directory.
    pub fn start_full(
        prefix: &str,
        args: &[&str],
        env: &[(&str, &str)],
        report: Option<&Path>,
    ) -> Run {
        Self::start_in(scratch(prefix), prefix, args, env, report)
    }

    /// A second run of the same prefix beside one started with [`Run::start`] (its own scratch
    /// directory and report).
    pub fn start_twin(prefix: &str, args: &[&str]) -> Run {
        Self::start_in(scratch(&format!("{prefix}-twin")), prefix, args, &[], None)
    }

    /// [`Run::start`] through `wrapper` (a command that execs the rest of its command line:
    /// `prlimit --nofile=1024:1024`, `setpriv --reuid=...`), with `env` and, when given, another
    /// report directory.
    pub fn start_wrapped(
        prefix: &str,
        wrapper: &[&str],
        args: &[&str],
        env: &[(&str, &str)],
        report: Option<&Path>,
    ) -> Run {
        Self::start_via(scratch(prefix), wrapper, prefix, args, env, report, false)
    }

    fn start_in(
        dir: PathBuf,
        prefix: &str,
        args: &[&str],
        env: &[(&str, &str)],
        report: Option<&Path>,
    ) -> Run {
        Self::start_via(dir, &[], prefix, args, env, report, false)
    }

    /// [`Run::start`] with the CPU shield as configured (on by default as root). Every other start
    /// passes `--no-shield`: the shield moves every task of the machine, so only a test binary of its
    /// own (tests/shield.rs, which cargo runs alone) may raise it.
    pub fn start_shielded(prefix: &str, args: &[&str]) -> Run {
        Self::start_via(scratch(prefix), &[], prefix, args, &[], None, true)
    }

    fn start_via(
        dir: PathBuf,
        wrapper: &[&str],
        prefix: &str,
        args: &[&str],
        env: &[(&str, &str)],
        report: Option<&Path>,
        shielded: bool,
    ) -> Run {
        let report = report.map_or_else(|| dir.join("report"), Path::to_path_buf);
        let shield: &[&str] = if shielded { &[] } else { &["--no-shield"] };
        let mut cmd = match wrapper.split_first() {
            Some((w, rest)) => {
                let mut c = Command::new(w);
                c.args(rest).arg(supervisor_bin());
                c
            }
            None => Command::new(supervisor_bin()),
        };
        let child = cmd
            .envs(env.iter().copied())
            .process_group(0)
            .arg("run")
            .args(["--prefix", prefix])
            .arg("--report-dir")
            .arg(report)
            .args(shield)
            .args(args)
            .stdin(Stdio::null())
            .stdout(std::fs::File::create(dir.join("stdout.txt")).unwrap())
            .stderr(std::fs::File::create(dir.join("stderr.txt")).unwrap())
            .spawn()
            .expect("starting the supervisor");
        Run {
            prefix: prefix.to_string(),
            dir,
            child: Some(child),
        }
    }

    pub fn pid(&self) -> i32 {
        self.child.as_ref().unwrap().id() as i32
    }

    pub fn signal(&self, sig: i32) {
        rt::sys::kill(self.pid(), sig);
    }

    /// Waits for the supervisor to exit, at most `limit`.
    pub fn wait(&mut self, limit: Duration) -> ExitStatus {
        let start = Instant::now();
        let c = self.child.as_mut().unwrap();
        loop {
            if let Some(st) = c.try_wait().unwrap() {
                return st;
            }
            if start.elapsed() > limit {
                let _ = c.kill();
                panic!(
                    "supervisor of {} did not exit within {limit:?}\n{}",
                    self.prefix,
                    self.stderr()
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Whether the supervisor has already exited (its status stays for [`Run::wait`]).
    pub fn has_exited(&mut self) -> bool {
        self.child.as_mut().unwrap().try_wait().unwrap().is_some()
    }

    /// Waits for the supervisor to exit (at most `limit`) and asserts its exit code, showing its
    /// stderr when it differs.
    pub fn expect_exit(&mut self, code: i32, limit: Duration) {
        let got = self.wait(limit).code();
        assert_eq!(got, Some(code), "{}", self.stderr());
    }

    pub fn stdout(&self) -> String {
        std::fs::read_to_string(self.dir.join("stdout.txt")).unwrap_or_default()
    }
    pub fn stderr(&self) -> String {
        std::fs::read_to_string(self.dir.join("stderr.txt")).unwrap_or_default()
    }
    pub fn report_dir(&self) -> PathBuf {
        self.dir.join("report")
    }
    /// The run's report.json, as the typed report the supervisor wrote.
    pub fn report(&self) -> RunReport {
        let p = self.report_dir().join("report.json");
        let text = std::fs::read_to_string(&p)
            .unwrap_or_else(|e| panic!("{}: {e}\nstderr:\n{}", p.display(), self.stderr()));
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}\n{text}", p.display()))
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
        for pid in processes_of(&self.prefix) {
            rt::sys::kill(pid, rt::sys::SIGKILL);
        }
        // Last resort for files of a run that died without cleaning up.
        for f in files_of(&self.prefix) {
            let p = Path::new(&f);
            if p.is_absolute() {
                let _ = std::fs::remove_dir_all(p);
            } else {
                let _ = std::fs::remove_file(Path::new("/dev/shm").join(p));
            }
        }
        // The scratch directory (stdout, stderr, report) goes with a passing test; a failing one
        // keeps it for whoever reads the failure: /tmp/robot-stack-test-<prefix>.
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

/// The safe-stop record of a report, or a panic naming how the run ended instead.
pub fn safe_stop(rep: &RunReport) -> &SafeStopRecord {
    rep.safe_stop
        .as_ref()
        .unwrap_or_else(|| panic!("no safe stop: the run ended {}", rep.outcome))
}

/// The reason of a report's safe stop, "none" without one.
pub fn safe_stop_reason(rep: &RunReport) -> &str {
    rep.safe_stop.as_ref().map_or("none", |s| s.reason.as_str())
}

/// The safe stops of a controller starved of its CPU: its commands late or too few, the plant's
/// simulated time behind, or the monitor itself starved.
pub const STARVATION_STOPS: [&str; 4] = [
    "CommandRateLow",
    "CommandDeadlineMissed",
    "RealTimeFactorLow",
    "MonitorStarved",
];

/// Whether the run ended in a starvation safe stop that a host stall of at least `min_ms`, measured
/// by the run itself and not injected, led to: the stack doing right on a machine that stalled.
pub fn starved_by_a_measured_stall(rep: &RunReport, min_ms: f64) -> bool {
    let starved = STARVATION_STOPS.contains(&safe_stop_reason(rep));
    let stalled = (rep.stalls.records.iter())
        .any(|r| r.injected.is_none() && r.safe_stop_followed && r.length_ms >= min_ms);
    starved && stalled
}

/// The time a run measured itself paused or late, s: its host stalls, the stalls injected into it,
/// and one period for each tick the plant overran.
pub fn measured_stall_s(r: &RunReport) -> f64 {
    (r.stalls.total_ms + r.stalls.injected_ms) / 1e3
        + r.counts.plant_overruns as f64 * r.timing.period_us / 1e6
}

/// The share of a 1 kHz run's armed periods whose command may be missed: [`assert_periods_counted`].
pub const MISS_BUDGET_1KHZ: f64 = 0.02;

/// A run's periods counted against what the run itself measured, never against wall time alone (a
/// stall of the machine or of the plant's CPU pauses the robot under `timing.overrun = "pause"`):
/// one state received per executed plant tick (its simulated time over the period, from before the
/// arming), less the states the supervisor counted lost; and a command for every tick from the arming
/// to the duration's end but those the stalls and overruns the run measured took, less at most
/// `miss_budget` of them (a command the controller was too late for is counted missed, not lost).
/// `min_s`: the simulated time the run must reach at least. The executed ticks, for the caller's own
/// checks.
///
/// The miss budget is the test's: 2 % ([`MISS_BUDGET_1KHZ`]) at 1 kHz, where a period is 1 ms and
/// only a stall misses one; more at 10 kHz, where the wake-up latency of this VM's timers alone is a
/// fifth of the period (docs/RESULTS.md, "The 10 kHz test in CI").
pub fn assert_periods_counted(r: &RunReport, min_s: f64, miss_budget: f64) -> f64 {
    let (c, t) = (&r.counts, &r.timing);
    let rate = 1e6 / t.period_us;
    let ticks = t.sim_time_s * rate;
    let states = (c.states_received + c.lost_states) as f64;
    assert!(
        (states - ticks).abs() <= 0.01 * ticks + 5.0,
        "{states} states (with the lost) for {ticks:.0} executed ticks: {c:?}"
    );
    let stalled_s = measured_stall_s(r);
    // Commands come from the arming to the duration's end (the shutdown's brake asks for none).
    let commanded_s = r.requested_duration_s.min(r.armed_duration_s);
    let armed_ticks = (commanded_s - stalled_s - 0.05) * rate;
    let commands = (c.commands_received + c.lost_commands) as f64;
    assert!(
        commands >= (1.0 - miss_budget) * armed_ticks - 5.0 && commands <= states + 5.0,
        "{commands} commands (with the lost) for {states} states, {commanded_s:.3} s commanded of \
         which the run measured {stalled_s:.3} s stalled, {:.0} % missed allowed: {c:?} {:?}",
        miss_budget * 100.0,
        r.stalls
    );
    assert!(
        t.sim_time_s >= min_s,
        "simulated {} s of {} s armed",
        t.sim_time_s,
        r.armed_duration_s
    );
    ticks
}

/// Runs `supervisor run <args>` under a fresh prefix to its end. Returns the run (for its report and
/// output) and its exit code. No retry: under `timing.overrun = "pause"` a stall of the machine trips
/// nothing, so a nominal run must pass through it.
pub fn run_nominal(tag: &str, args: &[&str], limit: Duration) -> (Run, Option<i32>) {
    let prefix = unique_prefix(tag);
    let mut run = Run::start(&prefix, args);
    let code = run.wait(limit).code();
    (run, code)
}

/// Runs the supervisor with `args` to its end and returns (exit code, report, run).
pub fn run_to_end(prefix: &str, args: &[&str]) -> (Option<i32>, RunReport, Run) {
    let mut run = Run::start(prefix, args);
    let st = run.wait(Duration::from_secs(90));
    let rep = run.report();
    (st.code(), rep, run)
}

/// Writes a config file `name` with `text` into a scratch directory of the test; its path.
pub fn write_config(prefix: &str, name: &str, text: &str) -> PathBuf {
    let p = scratch(&format!("{prefix}c")).join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// Waits until the run's stderr holds `n` times `text`, at most `limit`; panics with the stderr.
pub fn wait_stderr(run: &Run, text: &str, n: usize, limit: Duration) {
    let t0 = Instant::now();
    while run.stderr().matches(text).count() < n {
        assert!(
            t0.elapsed() < limit,
            "fewer than {n} times '{text}' in stderr within {limit:?}:\n{}",
            run.stderr()
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Waits until the run has printed `n` status lines (one per armed second), at most `limit`.
pub fn wait_status_lines(run: &Run, n: usize, limit: Duration) {
    wait_stderr(run, " Hz ", n, limit);
}

/// Waits until the run has printed `n` status lines or has ended, at most `limit`; true when it is
/// still running. For runs in which a stall of the machine itself may end the run early.
pub fn wait_status_lines_or_exit(run: &mut Run, n: usize, limit: Duration) -> bool {
    let t0 = Instant::now();
    while run.stderr().matches(" Hz ").count() < n {
        if run.has_exited() {
            return false;
        }
        assert!(
            t0.elapsed() < limit,
            "fewer than {n} status lines in stderr within {limit:?}:\n{}",
            run.stderr()
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    !run.has_exited()
}

/// Sends `sig` to the run's whole process group (the supervisor and its children).
pub fn signal_group(run: &Run, sig: i32) {
    // The run's supervisor leads its own process group (see `Run::start`).
    assert!(
        rt::sys::kill(-run.pid(), sig),
        "kill(-{}, {sig})",
        run.pid()
    );
}

/// The pid of one of the run's children, by binary name, if it runs.
fn find_child(prefix: &str, binary: &str) -> Option<i32> {
    system_tests::processes_of(prefix)
        .into_iter()
        .find(|(_, comm)| comm == binary)
        .map(|(pid, _)| pid)
}

/// The pid of one of the run's children, by binary name.
pub fn child_pid(prefix: &str, binary: &str) -> i32 {
    find_child(prefix, binary).unwrap_or_else(|| panic!("{binary} of {prefix} not running"))
}

/// The pid of one of the run's children once it runs, waiting at most `limit`.
pub fn wait_child_pid(prefix: &str, binary: &str, limit: Duration) -> i32 {
    let t0 = Instant::now();
    loop {
        if let Some(pid) = find_child(prefix, binary) {
            return pid;
        }
        assert!(
            t0.elapsed() < limit,
            "{binary} of {prefix} not running within {limit:?}"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A directory of stand-in binaries: the scripts given by name, the real binaries otherwise.
pub fn stand_in_bins(prefix: &str, scripts: &[(&str, String)]) -> PathBuf {
    let dir = scratch(&format!("{prefix}b"));
    for b in ["plant-proc", "controller-proc", "estimator-proc"] {
        match scripts.iter().find(|(n, _)| *n == b) {
            Some((_, s)) => {
                let p = dir.join(b);
                std::fs::write(&p, s).unwrap();
                std::fs::set_permissions(
                    &p,
                    <std::fs::Permissions as std::os::unix::fs::PermissionsExt>::from_mode(0o755),
                )
                .unwrap();
            }
            None => std::os::unix::fs::symlink(bin_dir().join(b), dir.join(b)).unwrap(),
        }
    }
    dir
}

/// The racer (`shm-racer`) copied where another user may run it, started as `uid` (and its gid) on
/// `dirs`; its stdin closed ends it. The racer and the directory it was copied to.
pub fn start_racer_as(
    uid: u32,
    tag: &str,
    prefix: &str,
    dirs: &[&str],
) -> (std::process::Child, PathBuf) {
    use std::os::unix::fs::PermissionsExt as _;
    let home = std::env::temp_dir().join(format!("robot-stack-test-racer-{tag}"));
    let _ = std::fs::remove_dir_all(&home);
    std::fs::create_dir(&home).unwrap();
    std::fs::set_permissions(&home, std::fs::Permissions::from_mode(0o755)).unwrap();
    let racer = home.join("shm-racer");
    std::fs::copy(env!("CARGO_BIN_EXE_shm-racer"), &racer).unwrap();
    std::fs::set_permissions(&racer, std::fs::Permissions::from_mode(0o755)).unwrap();
    let child = Command::new("setpriv")
        .args([
            format!("--reuid={uid}"),
            format!("--regid={uid}"),
            "--clear-groups".into(),
        ])
        .arg(&racer)
        .arg(prefix)
        .args(dirs)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("setpriv");
    (child, home)
}

/// The run-relative time a supervisor's line of stderr is about, with half its printed precision:
/// a status line (`[   2.0 s] ...`) or the first `at <seconds> s` of a `supervisor: ` line.
fn line_time(line: &str) -> Option<(f64, f64)> {
    let half = |digits: &str| {
        let decimals = digits.split_once('.').map_or(0, |(_, d)| d.len());
        0.5 * 10f64.powi(-(decimals as i32))
    };
    let body = line.split_once(' ').map_or(
        line,
        |(head, rest)| {
            if head.ends_with('Z') { rest } else { line }
        },
    );
    if let Some(s) = body.strip_prefix('[') {
        let t = s.split(" s]").next()?.trim();
        return Some((t.parse().ok()?, half(t)));
    }
    let rest = body.strip_prefix("supervisor: ")?;
    rest.match_indices(" at ").find_map(|(i, _)| {
        let t = rest[i + 4..].split(' ').next()?;
        rest[i + 4 + t.len()..].starts_with(" s").then_some(())?;
        Some((t.parse().ok()?, half(t)))
    })
}

/// Asserts that the supervisor's stderr lines that name a time come in the order of their times
/// (within the precision printed), and returns how many there were.
pub fn assert_in_event_order(stderr: &str) -> usize {
    let timed: Vec<(f64, f64, &str)> = (stderr.lines())
        .filter_map(|l| line_time(l).map(|(t, h)| (t, h, l)))
        .collect();
    for w in timed.windows(2) {
        let ((a, ha, la), (b, hb, lb)) = (w[0], w[1]);
        assert!(
            b + hb >= a - ha,
            "out of event order:\n  {la}\n  {lb}\nin:\n{stderr}"
        );
    }
    timed.len()
}
