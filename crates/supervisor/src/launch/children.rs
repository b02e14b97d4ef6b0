//! The run's children: started children are always killed and reaped.

use std::cell::Cell;
use std::os::fd::{AsRawFd, OwnedFd};
use std::process::Child;
use std::rc::Rc;

use ipc_types::PerProcess;
use robot_config::Process;
use robot_config::processes::spec;

/// The children; any still alive when this is dropped is killed and reaped (no orphans). Each has a
/// pidfd, readable when it exits, so the monitor wakes at once.
pub(crate) struct Children {
    pub(crate) procs: PerProcess<Option<Child>>,
    /// The pidfds' numbers, which the monitor's wait polls (-1: none).
    pub(crate) pidfds: Rc<PerProcess<Cell<i32>>>,
    /// The pidfds themselves: a number in `pidfds` stays open while its fd is here.
    owned_pidfds: PerProcess<Option<OwnedFd>>,
}

impl Children {
    pub(crate) fn new() -> Self {
        Children {
            procs: PerProcess::from_fn(|_| None),
            pidfds: Rc::new(PerProcess::from_fn(|_| Cell::new(-1))),
            owned_pidfds: PerProcess::from_fn(|_| None),
        }
    }
    pub(crate) fn set(&mut self, p: Process, c: Child) {
        // No pidfd (an older kernel) only loses the early wake.
        let fd = rt::sys::pidfd_open(c.id() as i32);
        self.close_pidfd(p);
        self.pidfds[p].set(fd.as_ref().map_or(-1, |f| f.as_raw_fd()));
        self.owned_pidfds[p] = fd;
        self.procs[p] = Some(c);
    }
    pub(crate) fn close_pidfd(&mut self, p: Process) {
        self.pidfds[p].set(-1);
        self.owned_pidfds[p] = None;
    }
    pub(crate) fn pid(&self, p: Process) -> Option<i32> {
        self.procs[p].as_ref().map(|c| c.id() as i32)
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
        if !woken && self.pidfds[p].get() >= 0 {
            return None;
        }
        self.reap(p)
    }

    /// Reaps `p` if it exited: its exit status.
    pub(crate) fn reap(&mut self, p: Process) -> Option<std::process::ExitStatus> {
        let c = self.procs[p].as_mut()?;
        match c.try_wait() {
            Ok(Some(st)) => {
                self.procs[p] = None;
                self.close_pidfd(p);
                Some(st)
            }
            _ => None,
        }
    }
    /// Whether every child that ends with the run is gone (one whose row says it outlasts the run,
    /// the bridge, is waited for only after the report: [`Self::take_outlasting`]).
    pub(crate) fn all_gone(&self) -> bool {
        (self.procs.iter()).all(|(p, c)| c.is_none() || spec(p).outlasts_run)
    }

    /// The children that outlast the run, taken out (their pidfds closed): the caller ends them.
    pub(crate) fn take_outlasting(&mut self) -> Vec<(Process, Child)> {
        let mut out = Vec::new();
        for p in Process::ALL {
            if spec(p).outlasts_run
                && let Some(c) = self.procs[p].take()
            {
                self.close_pidfd(p);
                out.push((p, c));
            }
        }
        out
    }
}

/// Ends the children that outlasted the run: after `linger_s` (they answer for the report
/// meanwhile), a TERM, and a KILL 2 s later for one still there; each reaped.
pub(crate) fn end_outlasting(children: Vec<(Process, Child)>, linger_s: f64) {
    if children.is_empty() {
        return;
    }
    if linger_s > 0.0 {
        rt::say!(
            "supervisor: {} answers for the report over Zenoh for {linger_s} s more \
             (fleet.linger_s)",
            children
                .iter()
                .map(|(p, _)| p.binary())
                .collect::<Vec<_>>()
                .join(", ")
        );
        std::thread::sleep(std::time::Duration::from_secs_f64(linger_s));
    }
    for (_, c) in &children {
        rt::sys::kill(c.id() as i32, rt::sys::SIGTERM);
    }
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(2);
    for (p, mut c) in children {
        loop {
            match c.try_wait() {
                Ok(Some(_)) | Err(_) => break,
                Ok(None) if std::time::Instant::now() >= deadline => {
                    rt::say!(
                        "supervisor: {} did not end on TERM within 2 s: killed",
                        p.binary()
                    );
                    let _ = c.kill();
                    let _ = c.wait();
                    break;
                }
                Ok(None) => std::thread::sleep(std::time::Duration::from_millis(10)),
            }
        }
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        for (_, c) in self.procs.iter_mut() {
            if let Some(c) = c {
                let _ = c.kill();
                let _ = c.wait();
            }
        }
        for p in Process::ALL {
            self.close_pidfd(p);
        }
    }
}
