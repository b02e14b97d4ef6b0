//! The cgroup v1 cpuset half of the shield, as `cset shield` does it: a set `robot-stack.system` of
//! every CPU but the shielded ones, and every task of the root set that may move (all but the
//! calling process's own and the per-CPU kernel threads) moved into it. The stack's processes stay
//! in the root set, so the children the supervisor starts later are free to pin to the shielded CPUs.

use std::path::{Path, PathBuf};

use super::record::MovedTask;

/// The name of the set of the unshielded CPUs, under the cpuset hierarchy's root.
pub const SYSTEM_SET: &str = "robot-stack.system";

/// The mount point of the cgroup v1 cpuset hierarchy (from /proc/mounts), if there is one.
pub fn v1_root() -> Option<PathBuf> {
    let mounts = std::fs::read_to_string("/proc/mounts").ok()?;
    mounts.lines().find_map(|l| {
        let f: Vec<&str> = l.split_whitespace().collect();
        let cpuset = f.len() > 3 && f[2] == "cgroup" && f[3].split(',').any(|o| o == "cpuset");
        cpuset.then(|| PathBuf::from(f[1]))
    })
}

/// The ids of the tasks (threads) in the set at `dir`.
pub fn tasks(dir: &Path) -> Vec<i32> {
    std::fs::read_to_string(dir.join("tasks"))
        .map(|t| t.lines().filter_map(|l| l.trim().parse().ok()).collect())
        .unwrap_or_default()
}

/// The thread ids of the calling process.
fn own_tasks() -> Vec<i32> {
    std::fs::read_dir("/proc/self/task")
        .map(|d| {
            d.filter_map(|e| e.ok()?.file_name().to_str()?.parse().ok())
                .collect()
        })
        .unwrap_or_default()
}

/// Field 22 of /proc/<tid>/stat (start time, clock ticks after boot): tells a task from a later
/// one that reuses its id.
pub fn start_ticks(tid: i32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{tid}/stat")).ok()?;
    let after = &stat[stat.rfind(')')? + 1..];
    after.split_whitespace().nth(19)?.parse().ok()
}

/// Moves the calling process back to the root set (every CPU), out of a shield's system set: for a
/// process that stands for what no shield confines (the steal generator stands for the hypervisor).
/// Nothing happens without a cpuset hierarchy or the privilege.
pub fn leave_any_set() {
    if let Some(root) = v1_root() {
        let _ = write(&root, "cgroup.procs", "0");
    }
}

/// Writes `value` to the control file `name` of the set at `dir`.
pub fn write(dir: &Path, name: &str, value: &str) -> std::io::Result<()> {
    std::fs::write(dir.join(name), value)
}

/// The inode of the set at `dir` (a directory, not a symlink), if it is there: tells the set a shield
/// made from one of the same name made by someone else.
pub fn inode(dir: &Path) -> Option<u64> {
    use std::os::unix::fs::MetadataExt as _;
    let md = std::fs::symlink_metadata(dir).ok()?;
    md.is_dir().then(|| md.ino())
}

/// Creates the system set under `root` with `cpus` and the root's memory nodes: its path and inode;
/// Err when a set of that name exists (someone's: a record of ours would have said so; never
/// touched) or the kernel refuses.
pub fn create_system_set(root: &Path, cpus: &[usize]) -> Result<(PathBuf, u64), String> {
    let dir = root.join(SYSTEM_SET);
    std::fs::create_dir(&dir).map_err(|e| match e.kind() {
        std::io::ErrorKind::AlreadyExists => format!(
            "a cpuset {} exists that this stack did not make: left as it is",
            dir.display()
        ),
        _ => format!("creating {}: {e}", dir.display()),
    })?;
    let ino = inode(&dir).ok_or_else(|| format!("{} is gone", dir.display()))?;
    let mems = std::fs::read_to_string(root.join("cpuset.mems")).unwrap_or_else(|_| "0".into());
    let set = write(&dir, "cpuset.cpus", &crate::priority::cpu_list_text(cpus))
        .and_then(|()| write(&dir, "cpuset.mems", mems.trim()));
    set.map_err(|e| format!("setting up {}: {e}", dir.display()))?;
    Ok((dir, ino))
}

/// The tasks of the root set that this process would move now (all but its own), each with its CPUs
/// and start time: what the record keeps before they move.
pub fn movable(root: &Path) -> Vec<MovedTask> {
    let own = own_tasks();
    (tasks(root).into_iter())
        .filter(|t| !own.contains(t))
        .filter_map(|tid| {
            Some(MovedTask {
                tid,
                start_ticks: start_ticks(tid)?,
                cpus: crate::sys::task_affinity(tid)?,
            })
        })
        .collect()
}

/// What became of a task asked to move.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Move {
    Moved,
    /// The kernel would not (a kernel thread bound to a CPU or marked unmovable).
    Refused,
    /// It ended meanwhile.
    Gone,
}

/// Moves task `tid` into the set at `dir`.
pub fn move_into(dir: &Path, tid: i32) -> Move {
    match write(dir, "tasks", &tid.to_string()) {
        Ok(()) => Move::Moved,
        Err(e) if e.raw_os_error() == Some(libc::ESRCH) => Move::Gone,
        Err(_) => Move::Refused,
    }
}

/// Moves every task of the set at `dir` back to the root set and removes the set (a few passes: a
/// task may fork meanwhile); how many moved back, or why the set would not go.
pub fn dissolve(root: &Path, dir: &Path) -> Result<usize, String> {
    let mut back = 0;
    for _ in 0..20 {
        for tid in tasks(dir) {
            back += write(root, "tasks", &tid.to_string()).is_ok() as usize;
        }
        match std::fs::remove_dir(dir) {
            Ok(()) => return Ok(back),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(back),
            Err(_) => std::thread::sleep(std::time::Duration::from_millis(5)),
        }
    }
    Err(format!(
        "{} still holds {} task(s) after 20 passes",
        dir.display(),
        tasks(dir).len()
    ))
}
