//! The keeper of a run's shield: a small process the supervisor starts (`supervisor shield --keep`)
//! in a process group and session of its own, so that neither a signal to the run's group nor a
//! terminal's hang-up reaches it, and with no death signal, so that it outlives the supervisor. It
//! waits on the supervisor's pidfd; when the supervisor ends without having cleared its record (a
//! SIGKILL, an abort, the OOM killer, a panic in a destructor), it restores the shield at once. A
//! supervisor that ends in order has removed the record first, and the keeper just exits.
//!
//! A keeper that is itself killed leaves nothing worse: the record stays, and the next run's sweep
//! or `supervisor shield --restore` (the unit's `ExecStopPost=`) restores from it.

use std::os::fd::AsFd as _;
use std::time::{Duration, Instant};

use super::{RestoreRefused, cpuset, restore_if_stale};

/// Waits for the end of the supervisor `holder` (pid and start time, field 22 of its stat), then
/// restores its shield if it left one up: what it did, and how long after the end; Ok(None) when it
/// left none (it ended in order).
pub fn keep(holder: i32, start_ticks: u64) -> Result<Option<String>, RestoreRefused> {
    wait_gone(holder, start_ticks);
    let t0 = Instant::now();
    let said = restore_if_stale(Some((holder, start_ticks)))?;
    let ms = t0.elapsed().as_secs_f64() * 1e3;
    Ok(said.map(|s| format!("{s} ({ms:.1} ms after its supervisor ended)")))
}

/// Returns once process `pid` of start time `start_ticks` is gone (a later process of that pid is
/// another): on its pidfd, or on a kernel without pidfds, by looking every 10 ms.
fn wait_gone(pid: i32, start_ticks: u64) {
    let same = || cpuset::start_ticks(pid) == Some(start_ticks);
    match crate::sys::pidfd_open(pid) {
        // The pidfd first, then the start time: the pidfd is of the process that was checked.
        Some(fd) if same() => {
            if crate::sys::wait_pidfd_exit(fd.as_fd()).is_ok() {
                return;
            }
            while same() {
                std::thread::sleep(Duration::from_millis(10));
            }
        }
        Some(_) => {}
        None => {
            while same() {
                std::thread::sleep(Duration::from_millis(10));
            }
        }
    }
}

/// Starts the keeper of this process's shield, before the shield is raised: `supervisor` (at
/// `supervisor`: `/proc/self/exe` for the supervisor itself, whatever has become of its path) as
/// `supervisor shield --keep PID --start TICKS`, in a process group of its own (a signal to the run's
/// group does not reach it), with no death signal (it outlives this process: that is its job), no
/// descriptor but 0, 1 and 2, and none of the supervisor's own variables. Not waited for: it exits
/// by itself once this process has ended, and this process's reaper reaps it.
pub fn spawn(supervisor: &std::path::Path) -> std::io::Result<()> {
    use std::os::unix::process::CommandExt as _;
    let pid = std::process::id() as i32;
    let start = cpuset::start_ticks(pid).ok_or(std::io::ErrorKind::NotFound)?;
    let mut c = std::process::Command::new(supervisor);
    c.args(["shield", "--keep", &pid.to_string()])
        .args(["--start", &start.to_string()])
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .process_group(0);
    crate::sys::without_supervisor_env(&mut c);
    crate::sys::only_stdio_descriptors(&mut c);
    let child = c.spawn()?;
    crate::debug!("debug: the CPU shield's keeper is pid {}", child.id());
    // Dropped, not reaped here: the keeper ends after this process.
    drop(child);
    Ok(())
}
