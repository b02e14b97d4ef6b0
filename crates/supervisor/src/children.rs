//! The run's children: started children are always killed and reaped.

use std::cell::Cell;
use std::process::Child;
use std::rc::Rc;

use robot_config::Process;

/// The children; any still alive when this is dropped is killed and reaped (no orphans). Each has a
/// pidfd, readable when it exits, so the monitor wakes at once.
pub(crate) struct Children {
    pub(crate) procs: [Option<Child>; 3],
    pub(crate) pidfds: Rc<[Cell<i32>; 3]>,
}

impl Children {
    pub(crate) fn new() -> Self {
        Children {
            procs: [None, None, None],
            pidfds: Rc::new([Cell::new(-1), Cell::new(-1), Cell::new(-1)]),
        }
    }
    pub(crate) fn set(&mut self, p: Process, c: Child) {
        // No pidfd (an older kernel) only loses the early wake.
        let fd = rt::sys::pidfd_open(c.id() as i32).unwrap_or(-1);
        self.close_pidfd(p);
        self.pidfds[p as usize].set(fd);
        self.procs[p as usize] = Some(c);
    }
    pub(crate) fn close_pidfd(&self, p: Process) {
        let fd = self.pidfds[p as usize].replace(-1);
        if fd >= 0 {
            rt::sys::close(fd);
        }
    }
    pub(crate) fn pid(&self, p: Process) -> Option<i32> {
        self.procs[p as usize].as_ref().map(|c| c.id() as i32)
    }
    pub(crate) fn signal(&self, p: Process, sig: i32) {
        if let Some(pid) = self.pid(p) {
            rt::sys::kill(pid, sig);
        }
    }
    /// Reaps `p` if it may have exited: only when `woken` by a readable pidfd, or when `p` has no
    /// pidfd (then every call polls). Saves the monitor a waitpid per child and tick.
    pub(crate) fn reap_on_wake(
        &mut self,
        p: Process,
        woken: bool,
    ) -> Option<std::process::ExitStatus> {
        if !woken && self.pidfds[p as usize].get() >= 0 {
            return None;
        }
        self.reap(p)
    }

    /// Reaps `p` if it exited: its exit status.
    pub(crate) fn reap(&mut self, p: Process) -> Option<std::process::ExitStatus> {
        let c = self.procs[p as usize].as_mut()?;
        match c.try_wait() {
            Ok(Some(st)) => {
                self.procs[p as usize] = None;
                self.close_pidfd(p);
                Some(st)
            }
            _ => None,
        }
    }
    pub(crate) fn all_gone(&self) -> bool {
        self.procs.iter().all(Option::is_none)
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        for c in self.procs.iter_mut().flatten() {
            let _ = c.kill();
            let _ = c.wait();
        }
        for p in Process::ALL {
            self.close_pidfd(p);
        }
    }
}
