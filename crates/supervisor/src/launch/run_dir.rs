//! A run's private directory, `<private root>/<nonce>` (mode 0700): the iceoryx2 root of the run,
//! the config its children read, and `processes`, the record of every process of the run (name, pid,
//! start time) and of the boot it ran in. A run is alive while its supervisor holds the exclusive
//! `flock` it took on the record before the record had its name (the kernel drops it when the
//! supervisor dies, however it dies): liveness is never judged from a half-written file. The
//! processes of a dead run are killed only when each is still the one recorded (the same boot, pid,
//! start time, owner, and a command line naming the run), and its files removed before a new run
//! starts. Removed with its shared memory when dropped, whatever happened.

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
    #[error(
        "a run with prefix '{prefix}' is active (it holds the lock {path}); choose another --prefix"
    )]
    PrefixLocked { prefix: String, path: String },
}

/// One live run per prefix, even for stacks started at the same instant: the run holds an exclusive
/// `flock` on `<root>/prefix.<prefix>.lock` from before its sweep to its end, and removes the file
/// while still holding it. A lock taken on a file that was removed meanwhile is dropped and taken
/// again on the file now at the path.
pub(crate) struct PrefixLock {
    path: PathBuf,
    file: std::fs::File,
}

impl PrefixLock {
    pub(crate) fn take(root: &Path, prefix: &RunPrefix) -> Result<PrefixLock> {
        use std::os::fd::AsFd as _;
        use std::os::unix::fs::MetadataExt as _;
        let path = root.join(format!("prefix.{prefix}.lock"));
        for _ in 0..8 {
            let file =
                rt::sys::open_lock_file(&path).map_err(io("opening the prefix lock", &path))?;
            let md = file.metadata().map_err(io("reading", &path))?;
            if !md.is_file() || md.uid() != rt::sys::euid() {
                return Err(io("using the prefix lock", &path)(
                    std::io::ErrorKind::PermissionDenied.into(),
                ));
            }
            if !rt::sys::try_lock_exclusive(file.as_fd()).map_err(io("locking", &path))? {
                return Err(RunDirError::PrefixLocked {
                    prefix: prefix.to_string(),
                    path: path.display().to_string(),
                });
            }
            if is_at(&file, &path) {
                return Ok(PrefixLock { path, file });
            }
        }
        Err(io("locking", &path)(std::io::ErrorKind::WouldBlock.into()))
    }
}

impl Drop for PrefixLock {
    fn drop(&mut self) {
        if is_at(&self.file, &self.path) {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

/// Removes the prefix locks in `root` that no run holds (of runs that were killed: a run removes its
/// own at its end), each while holding it, so that a run taking it meanwhile sees the file gone and
/// takes the new one ([`PrefixLock::take`]); how many went.
pub(crate) fn sweep_prefix_locks(root: &Path) -> usize {
    use std::os::fd::AsFd as _;
    use std::os::unix::fs::MetadataExt as _;
    let Ok(rd) = std::fs::read_dir(root) else {
        return 0;
    };
    let mut removed = 0;
    for e in rd.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        let is_lock = name.starts_with("prefix.") && name.ends_with(".lock");
        if !is_lock || !e.file_type().is_ok_and(|t| t.is_file()) {
            continue;
        }
        let path = e.path();
        let Ok(file) = rt::sys::open_lock_file(&path) else {
            continue;
        };
        let ours = file.metadata().is_ok_and(|m| m.uid() == rt::sys::euid());
        if ours && rt::sys::try_lock_exclusive(file.as_fd()).unwrap_or(false) && is_at(&file, &path)
        {
            removed += std::fs::remove_file(&path).is_ok() as usize;
        }
    }
    removed
}

/// Whether the open `file` is the one at `path` now (the same device and inode).
fn is_at(file: &std::fs::File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt as _;
    (file.metadata().ok())
        .zip(std::fs::symlink_metadata(path).ok())
        .is_some_and(|(a, b)| a.ino() == b.ino() && a.dev() == b.dev())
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
    /// The record, opened and locked: the run is alive while this is open.
    _lock: std::fs::File,
    /// Dropped after the directory is removed, and before the root (see `Drop`).
    prefix_lock: Option<PrefixLock>,
    root: PrivateRoot,
}

impl RunDir {
    /// Creates the directory of `run` under `root` and records the supervisor in it: the record is
    /// written and locked under a temporary name, then renamed into place, so whoever finds it under
    /// its name finds it locked.
    pub(crate) fn create(root: PrivateRoot, run: RunId, prefix_lock: PrefixLock) -> Result<RunDir> {
        use std::os::fd::AsFd as _;
        let path = root.path.join(run.dir_name());
        std::fs::DirBuilder::new()
            .mode(0o700)
            .create(&path)
            .map_err(io("creating the run directory", &path))?;
        let tmp = path.join(".processes.tmp");
        let record = path.join(PROCESSES);
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .create_new(true)
            .mode(0o600)
            .custom_flags(rt::sys::O_NOFOLLOW)
            .open(&tmp)
            .map_err(io("creating the run's process record", &tmp))?;
        match rt::sys::try_lock_exclusive(f.as_fd()) {
            Ok(true) => {}
            Ok(false) => return Err(io("locking", &tmp)(std::io::ErrorKind::WouldBlock.into())),
            Err(e) => return Err(io("locking", &tmp)(e)),
        }
        let me = std::process::id() as i32;
        write!(
            f,
            "run {run}\nboot {}\nsupervisor {me} {}\n",
            boot_id(),
            start_time(me).unwrap_or(0)
        )
        .map_err(io("writing the run's record", &tmp))?;
        std::fs::rename(&tmp, &record).map_err(io("naming the run's record", &record))?;
        Ok(RunDir {
            run,
            path,
            _lock: f,
            prefix_lock: Some(prefix_lock),
            root,
        })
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
        drop(self.prefix_lock.take());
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

/// Process `pid` in /proc (procfs).
fn proc_of(pid: i32) -> Option<procfs::process::Process> {
    procfs::process::Process::new(pid).ok()
}

/// The start time of process `pid` (clock ticks since boot, field 22 of /proc/<pid>/stat); None
/// when there is no such process or it is a zombie.
fn start_time(pid: i32) -> Option<u64> {
    let stat = proc_of(pid)?.stat().ok()?;
    (stat.state != 'Z').then_some(stat.starttime)
}

/// This boot's id (`/proc/sys/kernel/random/boot_id`); empty when unknown.
fn boot_id() -> String {
    procfs::sys::kernel::random::boot_id()
        .map(|s| s.trim().to_string())
        .unwrap_or_default()
}

/// The effective uid of process `pid` (`Uid:` of /proc/<pid>/status).
fn owner(pid: i32) -> Option<u32> {
    Some(proc_of(pid)?.status().ok()?.euid)
}

/// Whether the command line of process `pid` names run `run` (`--run-id <run>`, as every child's).
fn names_run(pid: i32, run: &RunId) -> bool {
    let Some(cmd) = proc_of(pid).and_then(|p| p.cmdline().ok()) else {
        return false;
    };
    let mut args = cmd.iter();
    while let Some(a) = args.next() {
        if a == "--run-id" {
            return args.next().map(String::as_str) == Some(run.as_str());
        }
    }
    false
}

/// One process of a recorded run.
#[derive(Debug, Clone, PartialEq)]
struct Recorded {
    name: String,
    pid: i32,
    start: u64,
}

impl Recorded {
    /// The recorded process still runs: its pid with the recorded start time (a reused pid has
    /// another).
    fn alive(&self) -> bool {
        self.start != 0 && start_time(self.pid) == Some(self.start)
    }

    /// The recorded process still runs and is certainly the run's: the same boot, pid and start
    /// time, this user's, and its command line names the run. Only such a process is ever killed.
    fn is_of(&self, record: &Record) -> bool {
        !record.boot.is_empty()
            && record.boot == boot_id()
            && self.alive()
            && owner(self.pid) == Some(rt::sys::euid())
            && names_run(self.pid, &record.run)
    }
}

/// A parsed process record.
#[derive(Debug)]
struct Record {
    run: RunId,
    /// The boot it was written in (empty in a record without one: nothing of it is killed).
    boot: String,
    procs: Vec<Recorded>,
}

/// Parses a process record: the run id, its boot and its processes.
fn parse_record(text: &str) -> Option<Record> {
    let mut lines = text.lines().peekable();
    let run = RunId::parse(lines.next()?.strip_prefix("run ")?).ok()?;
    let boot = lines
        .next_if(|l| l.starts_with("boot "))
        .map(|l| l["boot ".len()..].trim().to_string())
        .unwrap_or_default();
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
    Some(Record { run, boot, procs })
}

/// A run directory's record, opened (never through a symlink), and whether its supervisor is gone
/// (its lock could be taken: it stays taken while the record is swept).
fn open_record(dir: &Path) -> Option<(Record, bool, std::fs::File)> {
    use std::io::Read as _;
    use std::os::fd::AsFd as _;
    let mut f = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(rt::sys::O_NOFOLLOW | rt::sys::O_NONBLOCK)
        .open(dir.join(PROCESSES))
        .ok()?;
    let gone = rt::sys::try_lock_exclusive(f.as_fd()).ok()?;
    let mut text = String::new();
    (&mut f).take(1 << 20).read_to_string(&mut text).ok()?;
    Some((parse_record(&text)?, gone, f))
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
        let Some((record, gone, _lock)) = open_record(&dir) else {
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
        if !gone {
            if record.run.prefix() == prefix {
                let pid = record.procs.first().map(|p| p.pid).unwrap_or(0);
                return Err(RunDirError::Active {
                    prefix: prefix.to_string(),
                    run: record.run.to_string(),
                    pid,
                });
            }
            continue;
        }
        out.killed += kill_survivors(&record);
        rt::ipc::remove_run_files(&record.run, &dir);
        out.stale_runs += 1;
    }
    Ok(out)
}

/// Processes of a dead run end by themselves (the plant brakes to held first): they get this long
/// before they are killed.
const GRACE: Duration = Duration::from_millis(1500);

/// Waits (up to [`GRACE`]) for every recorded process that is still certainly the run's to end,
/// then SIGKILLs the rest and waits (up to 2 s) until each is gone; how many were alive at first.
/// Its supervisor (dead: its lock was free) is never among them.
fn kill_survivors(record: &Record) -> usize {
    let alive: Vec<&Recorded> = (record.procs.iter())
        .filter(|p| p.name != "supervisor" && p.is_of(record))
        .collect();
    let t = std::time::Instant::now();
    while t.elapsed() < GRACE && alive.iter().any(|p| p.alive()) {
        std::thread::sleep(Duration::from_millis(10));
    }
    for p in alive.iter().filter(|p| p.is_of(record)) {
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
    use std::os::fd::AsFd as _;
    use std::os::unix::process::ExitStatusExt as _;

    #[test]
    fn a_record_parses_and_names_live_processes_only() {
        let me = std::process::id() as i32;
        let start = start_time(me).unwrap();
        let text =
            format!("run a_0000beef\nboot b-1\nsupervisor {me} {start}\nplant 999999999 5\n");
        let r = parse_record(&text).unwrap();
        assert_eq!(r.run.as_str(), "a_0000beef");
        assert_eq!(r.boot, "b-1");
        assert_eq!(r.procs.len(), 2);
        assert!(r.procs[0].alive());
        assert!(!r.procs[1].alive());
        // The same pid with another start time is another process.
        let reused = Recorded {
            start: start + 1,
            ..r.procs[0].clone()
        };
        assert!(!reused.alive());
        assert!(parse_record("garbage").is_none());
    }

    fn scratch(tag: &str) -> PathBuf {
        let root = std::env::temp_dir().join(format!("run-dir-test-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).unwrap();
        root
    }

    /// A record at `root/<dir>/processes`; locked (as a live supervisor holds it) when `locked`.
    fn plant_record(root: &Path, dir: &str, text: &str, locked: bool) -> Option<std::fs::File> {
        let d = root.join(dir);
        std::fs::create_dir(&d).unwrap();
        std::fs::write(d.join(PROCESSES), text).unwrap();
        locked.then(|| {
            let f = std::fs::File::open(d.join(PROCESSES)).unwrap();
            assert!(rt::sys::try_lock_exclusive(f.as_fd()).unwrap());
            f
        })
    }

    #[test]
    fn a_dead_run_is_swept_and_a_locked_one_of_the_same_prefix_refused() {
        let root = scratch("sweep");
        plant_record(
            &root,
            "0000dead",
            "run t_0000dead\nsupervisor 999999999 7\n",
            false,
        );
        let p = RunPrefix::new("t").unwrap();
        let s = sweep(&root, &p).unwrap();
        assert_eq!(s.stale_runs, 1);
        assert!(!root.join("0000dead").exists());
        // Live: its supervisor holds the record's lock (whatever the record says).
        let _held = plant_record(&root, "0000beef", "run t_0000beef\n", true);
        let e = sweep(&root, &p).unwrap_err().to_string();
        assert!(e.contains("is active"), "{e}");
        // Another prefix's live run is left alone.
        let other = sweep(&root, &RunPrefix::new("u").unwrap()).unwrap();
        assert_eq!(other.stale_runs, 0);
        assert!(root.join("0000beef").exists());
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn a_stale_record_kills_only_what_is_certainly_its_own() {
        let root = scratch("identity");
        let spawn = |run: &str| {
            std::process::Command::new("/bin/sh")
                .args(["-c", "sleep 30; :", "--run-id", run])
                .spawn()
                .unwrap()
        };
        let (mut ours, mut other_boot, mut unnamed) = (
            spawn("t_00000001"),
            spawn("t_00000002"),
            spawn("t_99999999"),
        );
        std::thread::sleep(Duration::from_millis(50));
        let line = |c: &std::process::Child| {
            let pid = c.id() as i32;
            format!("plant {pid} {}\n", start_time(pid).unwrap())
        };
        let boot = boot_id();
        // The run's own child, this boot: killed.
        plant_record(
            &root,
            "00000001",
            &format!("run t_00000001\nboot {boot}\n{}", line(&ours)),
            false,
        );
        // A record of another boot naming a live process: nothing killed.
        plant_record(
            &root,
            "00000002",
            &format!("run t_00000002\nboot another\n{}", line(&other_boot)),
            false,
        );
        // A live process whose command line names another run: nothing killed.
        plant_record(
            &root,
            "00000003",
            &format!("run t_00000003\nboot {boot}\n{}", line(&unnamed)),
            false,
        );
        // The test process itself, recorded as a supervisor: never killed.
        let me = std::process::id() as i32;
        plant_record(
            &root,
            "00000004",
            &format!(
                "run t_00000004\nboot {boot}\nsupervisor {me} {}\n",
                start_time(me).unwrap()
            ),
            false,
        );
        let s = sweep(&root, &RunPrefix::new("t").unwrap()).unwrap();
        assert_eq!((s.stale_runs, s.killed), (4, 1));
        assert!(ours.wait().unwrap().signal().is_some());
        for c in [&mut other_boot, &mut unnamed] {
            assert!(
                c.try_wait().unwrap().is_none(),
                "an unrelated process was killed"
            );
            let _ = c.kill();
            let _ = c.wait();
        }
        let _ = std::fs::remove_dir_all(&root);
    }
}
