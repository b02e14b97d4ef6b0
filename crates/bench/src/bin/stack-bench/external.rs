//! `stack-bench faults --external`: a seeded campaign of external signals (KILL, STOP, TERM, INT,
//! QUIT, HUP, USR1, USR2) sent to each child, to the supervisor and to the whole process group, in
//! start-up, steady state and shutdown, plus the double faults (controller stopped then supervisor
//! killed; estimator killed 4 times; plant stopped then continued; a twin stack of the same or of
//! another prefix started at the same instant). Each fault is followed at once by a relaunch with the
//! same prefix. Per fault kind: outcomes, orphans (a process of the faulted run alive 1 s after its
//! supervisor ended), shields left up (a CPU shield, its record or its cpuset, still there 1 s after
//! the faulted supervisor ended, before the relaunch could sweep it), stale files (any file of the
//! prefix after the relaunch ended), relaunch failures and hangs (a supervisor still running 60 s
//! after the fault).

use std::collections::BTreeMap;
use std::os::unix::process::CommandExt as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::Result;
use rand::RngExt as _;
use rand::rngs::StdRng;
use system_tests::{campaign_rng, files_of, processes_of};

const SIGNALS: [(&str, i32); 8] = [
    ("SIGKILL", rt::sys::SIGKILL),
    ("SIGSTOP", rt::sys::SIGSTOP),
    ("SIGTERM", rt::sys::SIGTERM),
    ("SIGINT", rt::sys::SIGINT),
    ("SIGQUIT", rt::sys::SIGQUIT),
    ("SIGHUP", rt::sys::SIGHUP),
    ("SIGUSR1", rt::sys::SIGUSR1),
    ("SIGUSR2", rt::sys::SIGUSR2),
];
/// "group": the whole process group, as a terminal's Ctrl-C or Ctrl-\ sends it.
const TARGETS: [&str; 5] = [
    "supervisor",
    "plant-proc",
    "controller-proc",
    "estimator-proc",
    "group",
];
const PHASES: [&str; 3] = ["start-up", "steady", "shutdown"];
const DOUBLES: [&str; 5] = [
    "controller stopped, then supervisor killed",
    "estimator killed 4 times",
    "plant stopped, then continued",
    "a twin of the same prefix started at once",
    "a twin of another prefix started at once",
];

/// What one fault did.
#[derive(Default)]
struct Tally {
    n: u32,
    outcomes: BTreeMap<String, u32>,
    orphans: u32,
    /// Faults after which a CPU shield was still up 1 s after the faulted supervisor ended.
    shields_left: u32,
    stale_files: u32,
    relaunch_failures: u32,
    /// Supervisors still running 60 s after the fault (killed then).
    hangs: u32,
}

fn spawn(prefix: &str, duration: &str, dir: &Path) -> Result<Child> {
    Ok(Command::new(crate::bin_dir().join("supervisor"))
        .process_group(0)
        .args([
            "run",
            "--prefix",
            prefix,
            "--duration",
            duration,
            "--report-dir",
        ])
        .arg(dir)
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(dir.with_extension("stderr"))?)
        .spawn()?)
}

fn pid_of(prefix: &str, who: &str, sup: &Child) -> Option<i32> {
    match who {
        "supervisor" => return Some(sup.id() as i32),
        // The supervisor leads its process group: a negative pid signals the group.
        "group" => return Some(-(sup.id() as i32)),
        _ => {}
    }
    processes_of(prefix)
        .into_iter()
        .find(|(_, c)| c == who)
        .map(|(p, _)| p)
}

/// Waits up to `limit` for `who` of the run to exist; its pid.
fn wait_for(prefix: &str, who: &str, sup: &Child, limit: Duration) -> Option<i32> {
    let t = Instant::now();
    loop {
        if let Some(p) = pid_of(prefix, who, sup) {
            return Some(p);
        }
        if t.elapsed() > limit {
            return None;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Waits until the run armed (its first status line), at most 30 s.
fn wait_armed(dir: &Path) {
    let t = Instant::now();
    while t.elapsed() < Duration::from_secs(30) {
        let err = std::fs::read_to_string(dir.with_extension("stderr")).unwrap_or_default();
        if err.contains(" Hz ") {
            return;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn describe(st: Option<ExitStatus>) -> String {
    use std::os::unix::process::ExitStatusExt as _;
    match st {
        None => "supervisor still running after 60 s".into(),
        Some(s) => match (s.code(), s.signal()) {
            (Some(c), _) => format!("exit {c}"),
            (None, Some(9)) => "supervisor killed (SIGKILL)".into(),
            (None, Some(n)) => format!("supervisor ended by signal {n}"),
            _ => format!("{s}"),
        },
    }
}

fn wait_exit(sup: &mut Child, limit: Duration) -> Option<ExitStatus> {
    let t = Instant::now();
    while t.elapsed() < limit {
        if let Ok(Some(st)) = sup.try_wait() {
            return Some(st);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    None
}

/// Delivers one fault to a fresh run: the supervisor's end, and whether the target was gone (or not
/// there yet) so that no signal was sent.
fn deliver(
    kind: &str,
    prefix: &str,
    sup: &mut Child,
    dir: &Path,
    rng: &mut StdRng,
) -> (Option<ExitStatus>, Option<String>) {
    let sig = |pid: Option<i32>, s: i32| {
        if let Some(p) = pid {
            rt::sys::kill(p, s);
        }
    };
    let long = Duration::from_secs(10);
    let mut missed = None;
    match kind {
        k if k == DOUBLES[0] => {
            wait_armed(dir);
            sig(pid_of(prefix, "controller-proc", sup), rt::sys::SIGSTOP);
            std::thread::sleep(Duration::from_millis(rng.random_range(0..30)));
            sig(Some(sup.id() as i32), rt::sys::SIGKILL);
        }
        k if k == DOUBLES[1] => {
            wait_armed(dir);
            for _ in 0..4 {
                sig(
                    wait_for(prefix, "estimator-proc", sup, long),
                    rt::sys::SIGKILL,
                );
                std::thread::sleep(Duration::from_millis(400));
            }
        }
        k if k == DOUBLES[2] => {
            wait_armed(dir);
            let p = pid_of(prefix, "plant-proc", sup);
            sig(p, rt::sys::SIGSTOP);
            std::thread::sleep(Duration::from_millis(rng.random_range(20..300)));
            sig(p, rt::sys::SIGCONT);
        }
        k if k == DOUBLES[3] || k == DOUBLES[4] => {
            let same = k == DOUBLES[3];
            let note = twin(prefix, same, dir, sup);
            return (wait_exit(sup, Duration::from_secs(60)), Some(note));
        }
        _ => {
            let (phase, rest) = kind.split_once(' ').unwrap();
            let (signame, who) = rest.split_once(" to ").unwrap();
            let s = SIGNALS.iter().find(|(n, _)| *n == signame).unwrap().1;
            match phase {
                "start-up" => std::thread::sleep(Duration::from_millis(rng.random_range(0..600))),
                "steady" => {
                    wait_armed(dir);
                    std::thread::sleep(Duration::from_millis(rng.random_range(0..400)));
                }
                _ => {
                    // The run lasts 1.5 s: its ordered stop begins 0.5 s after the first status line.
                    wait_armed(dir);
                    std::thread::sleep(Duration::from_millis(rng.random_range(480..580)));
                }
            }
            // In start-up the target may not exist yet; in the shutdown it may be gone already.
            let within = match phase {
                "start-up" => long,
                "steady" => Duration::from_secs(1),
                _ => Duration::from_millis(100),
            };
            let pid = wait_for(prefix, who, sup, within);
            missed = pid.is_none().then(|| "target gone: no signal".to_string());
            sig(pid, s);
            if s == rt::sys::SIGSTOP {
                // A stopped process is continued after a while, as an operator would.
                std::thread::sleep(Duration::from_millis(rng.random_range(100..400)));
                sig(pid, rt::sys::SIGCONT);
            }
        }
    }
    (wait_exit(sup, Duration::from_secs(60)), missed)
}

/// A second stack started right after the faulted one (same `prefix`, or another): what it did, for
/// the outcome. Alone, each would complete; of two with one prefix, one is refused (exit 2). The
/// twin's processes and files are checked here, 1 s after its end.
fn twin(prefix: &str, same: bool, dir: &Path, sup: &mut Child) -> String {
    let p = if same {
        prefix.to_string()
    } else {
        format!("{prefix}t")
    };
    let twin_dir = dir.with_extension("twin");
    let Ok(mut t) = spawn(&p, "1.5", &twin_dir) else {
        return "twin not started".into();
    };
    let st = wait_exit(&mut t, Duration::from_secs(60));
    if st.is_none() {
        let _ = t.kill();
        let _ = t.wait();
    }
    let first = wait_exit(sup, Duration::from_secs(60));
    std::thread::sleep(Duration::from_secs(1));
    let left = processes_of(&p).len() + if same { 0 } else { files_of(&p).len() };
    let _ = std::fs::remove_dir_all(&twin_dir);
    let _ = std::fs::remove_file(twin_dir.with_extension("stderr"));
    let expected = match (first.and_then(|s| s.code()), st.and_then(|s| s.code())) {
        (Some(0), Some(0)) => !same,
        (Some(0), Some(2)) | (Some(2), Some(0)) => same,
        _ => false,
    };
    format!(
        "twin {}{}{}",
        describe(st),
        if expected { "" } else { ", NOT as alone" },
        if left > 0 { ", twin left traces" } else { "" }
    )
}

/// One fault and the relaunch after it.
fn trial(kind: &str, prefix: &str, out: &Path, rng: &mut StdRng, t: &mut Tally) -> Result<()> {
    let dir = out.join(prefix);
    let (st, missed, pids) = faulted_run(kind, prefix, &dir, rng)?;
    if shield_left_up(Duration::from_secs(1)) {
        t.shields_left += 1;
        rt::say!("stack-bench: a CPU shield left up 1 s after '{kind}'");
    }
    let re_dir = relaunch(kind, prefix, out, t)?;
    count_leftovers(kind, prefix, &pids, t);
    t.n += 1;
    t.hangs += st.is_none() as u32;
    let outcome = match missed {
        Some(note) => format!("{} ({note})", describe(st)),
        None => describe(st),
    };
    *t.outcomes.entry(outcome).or_default() += 1;
    for d in [&dir, &re_dir] {
        let _ = std::fs::remove_dir_all(d);
        for ext in ["stderr", "done"] {
            let _ = std::fs::remove_file(d.with_extension(ext));
        }
    }
    Ok(())
}

/// The faulted run: its exit status (None: it did not end and was killed), whether the target was
/// gone before the fault, and every process it ever had.
fn faulted_run(
    kind: &str,
    prefix: &str,
    dir: &Path,
    rng: &mut StdRng,
) -> Result<(Option<ExitStatus>, Option<String>, Vec<i32>)> {
    // The estimator's four deaths need 1.6 s of run; the others 1.5 s.
    let duration = if kind == DOUBLES[1] { "6" } else { "1.5" };
    let mut sup = spawn(prefix, duration, dir)?;
    let started = Instant::now();
    let mut pids: Vec<i32> = Vec::new();
    let (st, missed) = std::thread::scope(|s| {
        // Every process the faulted run ever had, sampled while it lives.
        let watch = s.spawn(|| {
            let mut seen = Vec::new();
            while started.elapsed() < Duration::from_secs(60) {
                for (p, _) in processes_of(prefix) {
                    if !seen.contains(&p) {
                        seen.push(p);
                    }
                }
                if std::fs::read_to_string(dir.with_extension("done")).is_ok() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(3));
            }
            seen
        });
        let r = deliver(kind, prefix, &mut sup, dir, rng);
        let _ = std::fs::write(dir.with_extension("done"), "");
        pids = watch.join().unwrap_or_default();
        r
    });
    if st.is_none() {
        let _ = sup.kill();
        let _ = sup.wait();
    }
    Ok((st, missed, pids))
}

/// A relaunch with the same prefix, at once; its directory. A failed one is counted and shown.
fn relaunch(kind: &str, prefix: &str, out: &Path, t: &mut Tally) -> Result<PathBuf> {
    let re_dir = out.join(format!("{prefix}-relaunch"));
    let mut re = spawn(prefix, "0.5", &re_dir)?;
    let re_st = wait_exit(&mut re, Duration::from_secs(60));
    let ok = re_st.is_some_and(|s| s.success());
    if !ok {
        t.relaunch_failures += 1;
        let _ = re.kill();
        let _ = re.wait();
        rt::say!(
            "stack-bench: relaunch after '{kind}' failed ({}):\n{}",
            describe(re_st),
            std::fs::read_to_string(re_dir.with_extension("stderr")).unwrap_or_default()
        );
    }
    Ok(re_dir)
}

/// Whether a CPU shield (its record, or the cpuset `robot-stack.system`) is still up after `within`.
fn shield_left_up(within: Duration) -> bool {
    let set = rt::shield::cpuset::v1_root().map(|r| r.join(rt::shield::cpuset::SYSTEM_SET));
    let record = Path::new(rt::shield::record::STATE_DIR).join("shield.record");
    let up = || record.exists() || set.as_ref().is_some_and(|s| s.exists());
    let t = Instant::now();
    while up() && t.elapsed() < within {
        std::thread::sleep(Duration::from_millis(5));
    }
    up()
}

/// Orphans and stale files of the faulted run, counted (and the orphans killed).
fn count_leftovers(kind: &str, prefix: &str, pids: &[i32], t: &mut Tally) {
    // Orphans: a process of the faulted run still alive now, 1 s and more after its supervisor ended.
    std::thread::sleep(Duration::from_millis(100));
    let orphans: Vec<i32> = pids
        .iter()
        .copied()
        .filter(|p| {
            procfs::process::Process::new(*p)
                .and_then(|p| p.stat())
                .is_ok_and(|s| s.state != 'Z')
        })
        .filter(|p| processes_of(prefix).iter().any(|(q, _)| q == p))
        .collect();
    if !orphans.is_empty() {
        t.orphans += 1;
        rt::say!("stack-bench: orphans after '{kind}': {orphans:?}");
        for p in orphans {
            rt::sys::kill(p, rt::sys::SIGKILL);
        }
    }
    let stale = files_of(prefix);
    if !stale.is_empty() {
        t.stale_files += 1;
        rt::say!("stack-bench: stale files after '{kind}': {stale:?}");
    }
}

/// Every fault kind of the campaign.
fn kinds() -> Vec<String> {
    let mut v = Vec::new();
    for phase in PHASES {
        for (s, _) in SIGNALS {
            for who in TARGETS {
                v.push(format!("{phase} {s} to {who}"));
            }
        }
    }
    v.extend(DOUBLES.iter().map(|d| d.to_string()));
    v
}

pub fn campaign(count: u32, seed: u64, out: &Path) -> Result<()> {
    std::fs::create_dir_all(out)?;
    let mut rng = campaign_rng(seed);
    let all = kinds();
    let mut tallies: BTreeMap<String, Tally> = BTreeMap::new();
    let t0 = Instant::now();
    let bar =
        progress::Progress::counted("stack-bench faults --external", u64::from(count), "faults");
    for i in 0..count {
        // Every kind once before any twice, then at random.
        let kind = if (i as usize) < all.len() {
            all[i as usize].clone()
        } else {
            all[rng.random_range(0..all.len())].clone()
        };
        let prefix = format!("fx{}_{i}", std::process::id() % 100_000);
        bar.say(kind.clone());
        trial(
            &kind,
            &prefix,
            out,
            &mut rng,
            tallies.entry(kind.clone()).or_default(),
        )?;
        bar.inc();
        if (i + 1) % 10 == 0 {
            rt::say!(
                "stack-bench: {} of {count} external faults ({:.0} s)",
                i + 1,
                t0.elapsed().as_secs_f64()
            );
        }
    }
    drop(bar);
    print(count, seed, &tallies);
    Ok(())
}

fn print(count: u32, seed: u64, tallies: &BTreeMap<String, Tally>) {
    rt::outln!("external fault campaign: {count} faults, seed {seed}");
    let header = [
        "fault",
        "n",
        "orphans",
        "shields",
        "stale",
        "relaunch",
        "hangs",
        "outcomes (the faulted supervisor's end)",
    ];
    let mut total = Tally::default();
    let mut rows = Vec::new();
    for (k, t) in tallies {
        let o: Vec<String> = t
            .outcomes
            .iter()
            .map(|(o, n)| format!("{n} x {o}"))
            .collect();
        let counts = [
            t.n,
            t.orphans,
            t.shields_left,
            t.stale_files,
            t.relaunch_failures,
            t.hangs,
        ];
        rows.push(
            std::iter::once(k.clone())
                .chain(counts.map(|c| c.to_string()))
                .chain([o.join(", ")])
                .collect::<Vec<_>>(),
        );
        total.hangs += t.hangs;
        total.n += t.n;
        total.orphans += t.orphans;
        total.shields_left += t.shields_left;
        total.stale_files += t.stale_files;
        total.relaunch_failures += t.relaunch_failures;
    }
    rt::out!("{}", rt::table::render_aligned(header, rows, &[0, 7]));
    rt::outln!(
        "total: {} faults, {} with orphans, {} with a shield left up, {} with stale files, {} \
         relaunch failures, {} hangs",
        total.n,
        total.orphans,
        total.shields_left,
        total.stale_files,
        total.relaunch_failures,
        total.hangs
    );
}
