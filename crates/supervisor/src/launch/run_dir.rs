//! A run's private directory, `<private root>/<nonce>` (mode 0700): the iceoryx2 root of the run,
//! the config its children read, and `processes`, the record of every process of the run (name, pid,
//! start time). A run is alive while its supervisor is; the processes of a dead run are killed
//! (pid and start time both match, so a reused pid is never touched) and its files removed before
//! a new run starts. Removed with its shared memory when dropped, whatever happened.

use std::io::Write as _;
use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt};
use std::path::{Path, PathBuf};
use std::time::Duration;

use ipc_types::{RunId, RunPrefix};
use rt::ipc::PrivateRoot;

const PROCESSES: &str = "processes";

/// What failed with a run's private directory.
#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    #[error("{what} {path}: {cause}")]
    Io {
        what: &'static str,
        path: String,
        cause: std::io::Error,
    },
    #[error(
        "a run with prefix '{prefix}' is active (run {run}, supervisor pid {pid}); choose another \
         --prefix"
    )]
    Active {
        prefix: String,
        run: String,
        pid: i32,
    },
}

type Result<T> = std::result::Result<T, RunDirError>;

/// The error of `what` on `path`.
fn io(what: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> RunDirError {
    let path = path.display().to_string();
    move |cause| RunDirError::Io { what, path, cause }
}

/// The private directory of one run.
pub(crate) struct RunDir {
    pub(crate) run: RunId,
    pub(crate) path: PathBuf,
    root: PrivateRoot,
}

impl RunDir {
    /// Creates the directory of `run` under `root` and records the supervisor in it.
    pub(crate) fn create(root: PrivateRoot, run: RunId) -> Result<RunDir> {
        let path = root.path.join(run.dir_name());
        std::fs::DirBuilder::new()
            .mode(0o700)
            .create(&path)
            .map_err(io("creating the run directory", &path))?;
        let d = RunDir { run, path, root };
        let mut f = d.open_processes(true)?;
        writeln!(f, "run {}", d.run)
            .map_err(io("writing the run's record", &d.processes_path()))?;
        drop(f);
        d.record("supervisor", std::process::id() as i32)?;
        Ok(d)
    }

    fn open_processes(&self, create: bool) -> Result<std::fs::File> {
        std::fs::OpenOptions::new()
            .append(true)
            .create_new(create)
            .mode(0o600)
            .custom_flags(rt::sys::O_NOFOLLOW)
            .open(self.path.join(PROCESSES))
            .map_err(io(
                "opening the run's process record",
                &self.processes_path(),
            ))
    }

    /// Records a started process of the run.
    pub(crate) fn record(&self, name: &str, pid: i32) -> Result<()> {
        append_record(&self.processes_path(), name, pid).map_err(io(
            "writing the run's process record",
            &self.processes_path(),
        ))
    }

    /// Where the run's config is written for its children (nobody else can write there).
    pub(crate) fn write_config(&self, toml: &str) -> Result<PathBuf> {
        let p = self.path.join("config.toml");
        std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .custom_flags(rt::sys::O_NOFOLLOW)
            .open(&p)
            .and_then(|mut f| f.write_all(toml.as_bytes()))
            .map_err(io("writing the run's config", &p))?;
        Ok(p)
    }

    /// The file of the process record (the restart thread appends to it).
    pub(crate) fn processes_path(&self) -> PathBuf {
        self.path.join(PROCESSES)
    }
}

impl Drop for RunDir {
    fn drop(&mut self) {
        rt::ipc::remove_run_files(&self.run, &self.path);
        self.root.remove_if_fallback();
    }
}

/// Appends `name pid start` to a run's process record at `path`.
pub(crate) fn append_record(path: &Path, name: &str, pid: i32) -> std::io::Result<()> {
    let start = start_time(pid).unwrap_or(0);
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .custom_flags(rt::sys::O_NOFOLLOW)
        .open(path)?;
    writeln!(f, "{name} {pid} {start}")
}

/// The start time of process `pid` (clock ticks since boot, field 22 of /proc/<pid>/stat); None
/// when there is no such process or it is a zombie.
fn start_time(pid: i32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest = &s[s.rfind(')')? + 1..];
    let mut f = rest.split_whitespace();
    if f.next()? == "Z" {
        return None;
    }
    f.nth(18)?.parse().ok()
}

/// One process of a recorded run.
#[derive(Debug, Clone, PartialEq)]
struct Recorded {
    name: String,
    pid: i32,
    start: u64,
}

impl Recorded {
    fn alive(&self) -> bool {
        self.start != 0 && start_time(self.pid) == Some(self.start)
    }
}

/// Parses a process record: the run id and its processes.
fn parse_record(text: &str) -> Option<(RunId, Vec<Recorded>)> {
    let mut lines = text.lines();
    let run = RunId::parse(lines.next()?.strip_prefix("run ")?).ok()?;
    let procs = lines
        .filter_map(|l| {
            let mut f = l.split_whitespace();
            Some(Recorded {
                name: f.next()?.to_string(),
                pid: f.next()?.parse().ok()?,
                start: f.next()?.parse().ok()?,
            })
        })
        .collect();
    Some((run, procs))
}

/// What [`sweep`] found.
#[derive(Debug, Default)]
pub(crate) struct Sweep {
    /// Runs whose supervisor was gone, cleaned.
    pub(crate) stale_runs: usize,
    /// Their processes still alive (given [`GRACE`] to end, then killed).
    pub(crate) killed: usize,
}

/// Cleans the runs under `root` whose supervisor is gone: kills their surviving processes, removes
/// their files. Refuses (an error) when a live run of `prefix` exists.
pub(crate) fn sweep(root: &Path, prefix: &RunPrefix) -> Result<Sweep> {
    let mut out = Sweep::default();
    let Ok(rd) = std::fs::read_dir(root) else {
        return Ok(out);
    };
    for e in rd.flatten() {
        let dir = e.path();
        let name = e.file_name().to_string_lossy().to_string();
        let is_run_dir = name.len() == 8 && name.bytes().all(|b| b.is_ascii_hexdigit());
        if !is_run_dir || !e.file_type().is_ok_and(|t| t.is_dir()) {
            continue;
        }
        let Some((run, procs)) = std::fs::read_to_string(dir.join(PROCESSES))
            .ok()
            .and_then(|t| parse_record(&t))
        else {
            // A run between its mkdir and its record, or a wreck: wreck once it is old.
            let old = e
                .metadata()
                .and_then(|m| m.modified())
                .is_ok_and(|t| t.elapsed().unwrap_or_default() > Duration::from_secs(10));
            if old {
                let _ = std::fs::remove_dir_all(&dir);
            }
            continue;
        };
        let supervisor_alive = procs.iter().any(|p| p.name == "supervisor" && p.alive());
        if supervisor_alive {
            if run.prefix() == prefix {
                let pid = procs.first().map(|p| p.pid).unwrap_or(0);
                return Err(RunDirError::Active {
                    prefix: prefix.to_string(),
                    run: run.to_string(),
                    pid,
                });
            }
            continue;
        }
        out.killed += kill_survivors(&procs);
        rt::ipc::remove_run_files(&run, &dir);
        out.stale_runs += 1;
    }
    Ok(out)
}

/// Processes of a dead run end by themselves (the plant brakes to held first): they get this long
/// before they are killed.
const GRACE: Duration = Duration::from_millis(1500);

/// Waits (up to [`GRACE`]) for every recorded process that is still the one recorded to end, then
/// SIGKILLs the rest and waits (up to 2 s) until each is gone; how many were alive at first.
fn kill_survivors(procs: &[Recorded]) -> usize {
    let alive: Vec<&Recorded> = procs.iter().filter(|p| p.alive()).collect();
    let t = std::time::Instant::now();
    while t.elapsed() < GRACE && alive.iter().any(|p| p.alive()) {
        std::thread::sleep(Duration::from_millis(10));
    }
    for p in alive.iter().filter(|p| p.alive()) {
        rt::sys::kill(p.pid, rt::sys::SIGKILL);
    }
    for _ in 0..200 {
        if alive.iter().all(|p| !p.alive()) {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    alive.len()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_record_parses_and_names_live_processes_only() {
        let me = std::process::id() as i32;
        let start = start_time(me).unwrap();
        let text = format!("run a_0000beef\nsupervisor {me} {start}\nplant 999999999 5\n");
        let (run, procs) = parse_record(&text).unwrap();
        assert_eq!(run.as_str(), "a_0000beef");
        assert_eq!(procs.len(), 2);
        assert!(procs[0].alive());
        assert!(!procs[1].alive());
        // The same pid with another start time is another process.
        let reused = Recorded {
            start: start + 1,
            ..procs[0].clone()
        };
        assert!(!reused.alive());
        assert!(parse_record("garbage").is_none());
    }

    #[test]
    fn a_dead_run_is_swept_and_a_live_one_of_the_same_prefix_refused() {
        let root = std::env::temp_dir().join(format!("run-dir-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).unwrap();
        let dead = root.join("0000dead");
        std::fs::create_dir(&dead).unwrap();
        std::fs::write(
            dead.join(PROCESSES),
            "run t_0000dead\nsupervisor 999999999 7\n",
        )
        .unwrap();
        let p = RunPrefix::new("t").unwrap();
        let s = sweep(&root, &p).unwrap();
        assert_eq!(s.stale_runs, 1);
        assert!(!dead.exists());
        let live = root.join("0000beef");
        std::fs::create_dir(&live).unwrap();
        let me = std::process::id() as i32;
        let start = start_time(me).unwrap();
        std::fs::write(
            live.join(PROCESSES),
            format!("run t_0000beef\nsupervisor {me} {start}\n"),
        )
        .unwrap();
        let e = sweep(&root, &p).unwrap_err().to_string();
        assert!(e.contains("is active"), "{e}");
        // Another prefix's live run is left alone.
        assert_eq!(
            sweep(&root, &RunPrefix::new("u").unwrap())
                .unwrap()
                .stale_runs,
            0
        );
        assert!(live.exists());
        let _ = std::fs::remove_dir_all(&root);
    }
}
