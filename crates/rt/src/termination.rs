//! A child's SIGTERM, and who sent it. The supervisor never sends its children TERM: it says
//! Shutdown, and kills what did not end. A TERM from anyone else is most often one that every process
//! of the stack got at once: a service manager's stop (systemd's default `KillMode=control-group`
//! sends TERM to every process of the unit) or `kill -TERM -<group>`. The supervisor got it too, and
//! stops the run in order, the plant braking first. So a child gives its supervisor the time to say
//! Shutdown (the heartbeat timeout, counted in the child's own executed ticks), and only then, if no
//! word came, ends on the TERM itself (the plant brakes and holds first): a TERM to one child alone
//! still ends it.

use std::sync::Arc;
use std::sync::atomic::{AtomicI32, Ordering};

/// No TERM yet.
const NONE: i32 = 0;

/// SIGTERM as a child sees it.
pub struct Termination {
    /// The pid that sent the newest TERM (the handler writes it), [`NONE`] before one came.
    sender: Arc<AtomicI32>,
    /// The supervisor's pid (this process's parent at start).
    supervisor: i32,
    /// How long the supervisor gets to order the stop, ns of executed ticks.
    grace_ns: u64,
    /// Executed ticks since the TERM came, ns.
    waited_ns: u64,
    due: bool,
}

impl Termination {
    /// Installs the handler; `grace_ns` as above.
    pub fn install(grace_ns: u64) -> std::io::Result<Termination> {
        let sender = Arc::new(AtomicI32::new(NONE));
        let s = sender.clone();
        let action = move |info: &libc::siginfo_t| {
            // SAFETY: si_pid is set for a signal sent by kill(2) or sigqueue(3), as a TERM is.
            let pid = unsafe { info.si_pid() };
            // A TERM from the kernel itself (pid 0) counts as one from outside.
            s.store(if pid == NONE { -1 } else { pid }, Ordering::SeqCst);
        };
        // SAFETY: the action only stores an integer into an atomic: async-signal-safe.
        unsafe { signal_hook_registry::register_sigaction(crate::sys::SIGTERM, action)? };
        Ok(Termination {
            sender,
            supervisor: crate::sys::parent_pid(),
            grace_ns,
            waited_ns: 0,
            due: false,
        })
    }

    /// One pass of the loop that executed `executed_ns` of ticks: whether the process ends on TERM
    /// now (at once when its supervisor sent it; after the grace when another did).
    pub fn poll(&mut self, executed_ns: u64) -> bool {
        if self.due {
            return true;
        }
        match self.sender.load(Ordering::Relaxed) {
            NONE => {}
            from if from == self.supervisor => self.due = true,
            _ => {
                self.waited_ns = self.waited_ns.saturating_add(executed_ns);
                self.due = self.waited_ns >= self.grace_ns;
            }
        }
        self.due
    }

    /// Whether the process ends on TERM (as of the last [`Self::poll`]).
    pub fn due(&self) -> bool {
        self.due
    }

    /// Whether a TERM came, acted on yet or not.
    pub fn received(&self) -> bool {
        self.sender.load(Ordering::Relaxed) != NONE
    }
}
