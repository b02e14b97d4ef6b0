//! The one home of the stack's libc calls, each behind a small safe function. Nothing else in the
//! workspace says `unsafe` except the counting allocator.

/// A `timespec` of `ns` nanoseconds.
fn timespec(ns: u64) -> libc::timespec {
    libc::timespec {
        tv_sec: (ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (ns % 1_000_000_000) as libc::c_long,
    }
}

/// CLOCK_MONOTONIC now, ns.
pub fn monotonic_ns() -> u64 {
    let mut ts = timespec(0);
    // SAFETY: clock_gettime writes into the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until the absolute CLOCK_MONOTONIC time `deadline_ns` (restarts after signals).
pub fn sleep_until_monotonic(deadline_ns: u64) {
    let ts = timespec(deadline_ns);
    loop {
        // SAFETY: plain syscall on a timespec we own; a null remainder is allowed with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

/// Waits at most `timeout_ns` for one of `fds` to become readable (negative fds are ignored); true
/// when one did. Allocation-free.
pub fn wait_readable<const N: usize>(fds: &[std::cell::Cell<i32>; N], timeout_ns: u64) -> bool {
    let mut p: [libc::pollfd; N] = std::array::from_fn(|i| libc::pollfd {
        fd: fds[i].get(),
        events: libc::POLLIN,
        revents: 0,
    });
    let ts = timespec(timeout_ns);
    // SAFETY: the pollfd array and timespec are ours and live across the call.
    let n = unsafe { libc::ppoll(p.as_mut_ptr(), N as libc::nfds_t, &ts, std::ptr::null()) };
    n > 0 && p.iter().any(|x| x.revents != 0)
}

/// Locks every current and future page of the process in memory.
pub fn lock_all_memory() -> std::io::Result<()> {
    // SAFETY: plain syscall.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Pins the calling thread to `cpus`.
pub fn set_affinity(cpus: &[usize]) -> std::io::Result<()> {
    // SAFETY: cpu_set_t is plain data; CPU_SET only writes inside it (indices are bounded by
    // CPU_SETSIZE below); sched_setaffinity reads it.
    let rc = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for c in cpus.iter().filter(|c| **c < libc::CPU_SETSIZE as usize) {
            libc::CPU_SET(*c, &mut set);
        }
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// The CPUs the calling thread may run on, ascending.
pub fn affinity() -> Vec<usize> {
    // SAFETY: cpu_set_t is plain data; sched_getaffinity writes it; CPU_ISSET reads it in bounds.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Vec::new();
        }
        (0..libc::CPU_SETSIZE as usize)
            .filter(|c| libc::CPU_ISSET(*c, &set))
            .collect()
    }
}

/// This process's real user id.
pub fn uid() -> u32 {
    // SAFETY: getuid cannot fail.
    unsafe { libc::getuid() }
}

/// Sends `sig` to process `pid` (a negative pid: to its process group); whether it was delivered.
pub fn kill(pid: i32, sig: i32) -> bool {
    // SAFETY: plain syscall; no memory is shared.
    unsafe { libc::kill(pid, sig) == 0 }
}

/// Whether a process `pid` exists (signal 0).
pub fn process_exists(pid: i32) -> bool {
    kill(pid, 0)
}

/// A pidfd of process `pid` (readable when it exits), or None (an older kernel).
pub fn pidfd_open(pid: i32) -> Option<i32> {
    // SAFETY: plain syscall returning a new fd or -1.
    let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, pid as libc::pid_t, 0) } as i32;
    (fd >= 0).then_some(fd)
}

/// Closes an fd this process owns.
pub fn close(fd: i32) {
    // SAFETY: the caller owns `fd` and never uses it again.
    unsafe { libc::close(fd) };
}

/// Ignores SIGINT for the whole process from now on.
pub fn ignore_sigint() {
    // SAFETY: setting a signal's disposition to SIG_IGN is async-signal-safe and process-wide.
    unsafe { libc::signal(libc::SIGINT, libc::SIG_IGN) };
}

/// Clock ticks per second of /proc's CPU times (USER_HZ).
pub fn clock_ticks_per_s() -> u64 {
    // SAFETY: sysconf is a plain query.
    (unsafe { libc::sysconf(libc::_SC_CLK_TCK) }).max(1) as u64
}

/// The signal numbers the stack sends.
pub use libc::{SIGCONT, SIGINT, SIGKILL, SIGSTOP, SIGTERM};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_process_exists_and_may_run_somewhere() {
        assert!(process_exists(std::process::id() as i32));
        let cpus = affinity();
        assert!(!cpus.is_empty() && cpus.windows(2).all(|w| w[0] < w[1]));
        assert!(clock_ticks_per_s() >= 1);
    }
}
