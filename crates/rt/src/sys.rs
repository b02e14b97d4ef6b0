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
    // With memory locked, glibc must neither hand memory back (trim) nor map large blocks of their
    // own: each such block would be mapped, faulted in and locked, then unmapped, on every
    // allocation (the recorder's chunk buffers cost 3.5 % of a core in system time that way). The
    // usual real-time set-up: no trimming, no mmap'ed blocks; freed memory is reused.
    // SAFETY: mallopt takes plain integers; unknown parameters are ignored by glibc.
    unsafe {
        libc::mallopt(libc::M_TRIM_THRESHOLD, -1);
        libc::mallopt(libc::M_MMAP_MAX, 0);
    }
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

/// The signals a terminal or a user sends to a whole process group that the supervisor handles
/// for the stack (an ordered stop, the plant braking first): a child ignores them.
pub const GROUP_SIGNALS: [i32; 5] = [
    libc::SIGINT,
    libc::SIGQUIT,
    libc::SIGHUP,
    libc::SIGUSR1,
    libc::SIGUSR2,
];

/// Ignores the [`GROUP_SIGNALS`] for the whole process from now on.
pub fn ignore_group_signals() {
    for sig in GROUP_SIGNALS {
        // SAFETY: setting a signal's disposition to SIG_IGN is async-signal-safe and process-wide.
        unsafe { libc::signal(sig, libc::SIG_IGN) };
    }
}

/// Clock ticks per second of /proc's CPU times (USER_HZ).
pub fn clock_ticks_per_s() -> u64 {
    // SAFETY: sysconf is a plain query.
    (unsafe { libc::sysconf(libc::_SC_CLK_TCK) }).max(1) as u64
}

/// The parent process id of this process (it changes to a reaper when the parent dies).
pub fn parent_pid() -> i32 {
    // SAFETY: getppid cannot fail.
    unsafe { libc::getppid() }
}

/// Asks the kernel to send `sig` to this process when its parent (the thread that started it)
/// dies.
pub fn set_parent_death_signal(sig: i32) -> std::io::Result<()> {
    // SAFETY: plain prctl with integer arguments.
    if unsafe { libc::prctl(libc::PR_SET_PDEATHSIG, sig as libc::c_ulong, 0, 0, 0) } == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Makes the child that `cmd` starts die (SIGKILL) with the thread that starts it: set between fork
/// and exec, and the child exits at once when its parent is already gone by then. A child cannot
/// outlive its supervisor, not even during start-up. It also ignores SIGINT from its first
/// instruction on (the disposition survives exec): a terminal's Ctrl-C is the supervisor's.
pub fn die_with_parent(cmd: &mut std::process::Command) {
    use std::os::unix::process::CommandExt;
    // SAFETY: getpid before the fork; after it only async-signal-safe calls (prctl, getppid, _exit).
    let parent = unsafe { libc::getpid() };
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(
                libc::PR_SET_PDEATHSIG,
                libc::SIGKILL as libc::c_ulong,
                0,
                0,
                0,
            ) != 0
            {
                return Err(std::io::Error::last_os_error());
            }
            if libc::getppid() != parent {
                libc::_exit(1);
            }
            libc::signal(libc::SIGINT, libc::SIG_IGN);
            Ok(())
        })
    };
}

/// 64 bits from the kernel's random number generator (the `getrandom` crate), for names nobody can
/// predict.
pub fn random_u64() -> std::io::Result<u64> {
    getrandom::u64().map_err(std::io::Error::other)
}

/// This process's effective user id (the owner of every file it creates).
pub fn euid() -> u32 {
    // SAFETY: geteuid cannot fail.
    unsafe { libc::geteuid() }
}

/// Owner and mode of an open fd.
pub fn fd_owner_mode(fd: std::os::fd::BorrowedFd) -> std::io::Result<(u32, u32)> {
    use std::os::fd::AsRawFd;
    // SAFETY: fstat writes into the stat we own.
    let mut st: libc::stat = unsafe { std::mem::zeroed() };
    if unsafe { libc::fstat(fd.as_raw_fd(), &mut st) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok((st.st_uid, st.st_mode))
}

fn cstr(s: &str) -> std::io::Result<std::ffi::CString> {
    std::ffi::CString::new(s).map_err(|_| std::io::Error::from(std::io::ErrorKind::InvalidInput))
}

fn owned(fd: i32) -> std::io::Result<std::os::fd::OwnedFd> {
    use std::os::fd::FromRawFd;
    if fd < 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: a fresh fd that nothing else owns.
    Ok(unsafe { std::os::fd::OwnedFd::from_raw_fd(fd) })
}

/// Opens `path` as a directory without following a symlink at its last component.
pub fn open_dir_nofollow(path: &std::path::Path) -> std::io::Result<std::os::fd::OwnedFd> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(path.as_os_str().as_bytes())
        .map_err(|_| std::io::Error::from(std::io::ErrorKind::InvalidInput))?;
    // SAFETY: plain open of a NUL-terminated path.
    owned(unsafe {
        libc::open(
            c.as_ptr(),
            libc::O_RDONLY | libc::O_DIRECTORY | libc::O_NOFOLLOW | libc::O_CLOEXEC,
        )
    })
}

/// The directory fd and NUL-terminated name of an `*at` call on `name` in `dir` (None: the working
/// directory).
fn at(
    dir: Option<std::os::fd::BorrowedFd>,
    name: &std::ffi::OsStr,
) -> std::io::Result<(i32, std::ffi::CString)> {
    use std::os::fd::AsRawFd;
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(name.as_bytes())
        .map_err(|_| std::io::Error::from(std::io::ErrorKind::InvalidInput))?;
    Ok((dir.map_or(libc::AT_FDCWD, |d| d.as_raw_fd()), c))
}

/// Opens the directory entry `name` (one path component) of `dir` (None: the working directory) as a
/// directory, never following a symlink.
pub fn open_dir_at_nofollow(
    dir: Option<std::os::fd::BorrowedFd>,
    name: &std::ffi::OsStr,
) -> std::io::Result<std::os::fd::OwnedFd> {
    let (d, c) = at(dir, name)?;
    // SAFETY: openat on a directory fd we borrow (or the working directory), NUL-terminated name.
    owned(unsafe {
        libc::openat(
            d,
            c.as_ptr(),
            libc::O_RDONLY | libc::O_DIRECTORY | libc::O_NOFOLLOW | libc::O_CLOEXEC,
        )
    })
}

/// Creates the directory `name` (one path component) in `dir` (None: the working directory), mode
/// `mode`; one that exists already is not an error.
pub fn mkdir_at(
    dir: Option<std::os::fd::BorrowedFd>,
    name: &std::ffi::OsStr,
    mode: u32,
) -> std::io::Result<()> {
    let (d, c) = at(dir, name)?;
    // SAFETY: mkdirat in a directory fd we borrow (or the working directory), NUL-terminated name.
    if unsafe { libc::mkdirat(d, c.as_ptr(), mode as libc::mode_t) } == 0 {
        return Ok(());
    }
    let e = std::io::Error::last_os_error();
    if e.kind() == std::io::ErrorKind::AlreadyExists {
        Ok(())
    } else {
        Err(e)
    }
}

/// Tries to take an exclusive `flock` of the open file `fd` without waiting: Ok(true) taken (held
/// until every fd of this open file is closed, or the process dies), Ok(false) another holds it.
pub fn try_lock_exclusive(fd: std::os::fd::BorrowedFd) -> std::io::Result<bool> {
    use std::os::fd::AsRawFd;
    // SAFETY: flock on an fd we borrow.
    if unsafe { libc::flock(fd.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } == 0 {
        return Ok(true);
    }
    let e = std::io::Error::last_os_error();
    if e.raw_os_error() == Some(libc::EWOULDBLOCK) {
        Ok(false)
    } else {
        Err(e)
    }
}

/// Creates `name` in the directory `dir` for writing: never follows a symlink, never opens a file
/// that exists (O_CREAT | O_EXCL | O_NOFOLLOW), mode `mode`.
pub fn create_new_at(
    dir: std::os::fd::BorrowedFd,
    name: &str,
    mode: u32,
) -> std::io::Result<std::fs::File> {
    use std::os::fd::AsRawFd;
    let c = cstr(name)?;
    // SAFETY: openat on a directory fd we borrow and a NUL-terminated name.
    let fd = owned(unsafe {
        libc::openat(
            dir.as_raw_fd(),
            c.as_ptr(),
            libc::O_WRONLY | libc::O_CREAT | libc::O_EXCL | libc::O_NOFOLLOW | libc::O_CLOEXEC,
            mode as libc::c_uint,
        )
    })?;
    Ok(std::fs::File::from(fd))
}

/// Renames `from` to `to` inside the directory `dir` (atomic; replaces `to`, never follows it).
pub fn rename_at(dir: std::os::fd::BorrowedFd, from: &str, to: &str) -> std::io::Result<()> {
    use std::os::fd::AsRawFd;
    let (f, t) = (cstr(from)?, cstr(to)?);
    // SAFETY: renameat inside one directory fd we borrow, NUL-terminated names.
    if unsafe { libc::renameat(dir.as_raw_fd(), f.as_ptr(), dir.as_raw_fd(), t.as_ptr()) } == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Removes the entry `name` of the directory `dir` (a symlink itself, never its target); a missing
/// entry is not an error.
pub fn unlink_at(dir: std::os::fd::BorrowedFd, name: &str) -> std::io::Result<()> {
    use std::os::fd::AsRawFd;
    let c = cstr(name)?;
    // SAFETY: unlinkat inside a directory fd we borrow.
    if unsafe { libc::unlinkat(dir.as_raw_fd(), c.as_ptr(), 0) } == 0 {
        return Ok(());
    }
    let e = std::io::Error::last_os_error();
    if e.kind() == std::io::ErrorKind::NotFound {
        Ok(())
    } else {
        Err(e)
    }
}

/// An unnamed file in the directory `dir` (O_TMPFILE): it takes disk space on the directory's
/// filesystem and has no name, so it vanishes with its last fd, even when the process is killed.
pub fn create_unnamed_at(dir: std::os::fd::BorrowedFd) -> std::io::Result<std::fs::File> {
    use std::os::fd::{AsRawFd, FromRawFd};
    // SAFETY: openat of "." inside a directory fd we borrow; the fd returned is ours alone.
    let fd = unsafe {
        libc::openat(
            dir.as_raw_fd(),
            c".".as_ptr(),
            libc::O_TMPFILE | libc::O_RDWR | libc::O_CLOEXEC,
            0o600,
        )
    };
    if fd < 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: a fresh fd that nothing else owns.
    Ok(unsafe { std::fs::File::from_raw_fd(fd) })
}

/// Allocates `len` bytes of disk for `file` (posix_fallocate): they are the file's until it is
/// removed, whatever else fills the disk.
pub fn allocate(file: &std::fs::File, len: u64) -> std::io::Result<()> {
    use std::os::fd::AsRawFd;
    // SAFETY: posix_fallocate on an fd we borrow; it returns the error number itself.
    match unsafe { libc::posix_fallocate(file.as_raw_fd(), 0, len as libc::off_t) } {
        0 => Ok(()),
        e => Err(std::io::Error::from_raw_os_error(e)),
    }
}

/// Restricts the file at `path` to mode `mode`, without following a symlink, and only when this
/// process owns it; its owner and old mode otherwise.
pub fn restrict_mode_nofollow(path: &std::path::Path, mode: u32) -> std::io::Result<()> {
    use std::os::fd::{AsFd, AsRawFd};
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(path.as_os_str().as_bytes())
        .map_err(|_| std::io::Error::from(std::io::ErrorKind::InvalidInput))?;
    // SAFETY: plain open of a NUL-terminated path (O_PATH is not enough for fchmod).
    let fd = owned(unsafe {
        libc::open(
            c.as_ptr(),
            libc::O_RDONLY | libc::O_NOFOLLOW | libc::O_NONBLOCK | libc::O_CLOEXEC,
        )
    })?;
    let (uid, _) = fd_owner_mode(fd.as_fd())?;
    if uid != euid() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::PermissionDenied,
            format!("owned by uid {uid}"),
        ));
    }
    // SAFETY: fchmod on an fd we own.
    if unsafe { libc::fchmod(fd.as_raw_fd(), mode as libc::mode_t) } == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Moves this process into a mount namespace of its own whose `/dev/shm` is a fresh, empty tmpfs
/// (mode 0700, at most `size_bytes`), which every child started later shares and no other process
/// sees. Call while the process has one thread: a namespace is per thread, and threads started
/// afterwards inherit it. Needs CAP_SYS_ADMIN (root); when unsharing worked but mounting did not,
/// the process keeps the system's `/dev/shm`.
pub fn private_shm_namespace(size_bytes: u64) -> std::io::Result<()> {
    let opts = std::ffi::CString::new(format!("mode=0700,size={size_bytes}"))
        .map_err(|_| std::io::Error::from(std::io::ErrorKind::InvalidInput))?;
    let check = |r: libc::c_int| {
        if r == 0 {
            Ok(())
        } else {
            Err(std::io::Error::last_os_error())
        }
    };
    // SAFETY: unshare and mount with NUL-terminated strings that outlive the calls.
    unsafe {
        check(libc::unshare(libc::CLONE_NEWNS))?;
        // Nothing mounted here propagates back to the system's namespace.
        check(libc::mount(
            std::ptr::null(),
            c"/".as_ptr(),
            std::ptr::null(),
            libc::MS_REC | libc::MS_PRIVATE,
            std::ptr::null(),
        ))?;
        check(libc::mount(
            c"robot-stack-shm".as_ptr(),
            c"/dev/shm".as_ptr(),
            c"tmpfs".as_ptr(),
            libc::MS_NOSUID | libc::MS_NODEV | libc::MS_NOEXEC,
            opts.as_ptr().cast(),
        ))
    }
}

/// How many threads this process has (`/proc/self/task`).
pub fn thread_count() -> usize {
    std::fs::read_dir("/proc/self/task").map_or(0, |d| d.count())
}

/// open(2)'s flag that refuses a symlink at the last component.
pub const O_NOFOLLOW: i32 = libc::O_NOFOLLOW;
/// open(2)'s flag that never waits (a FIFO without a reader or writer).
pub const O_NONBLOCK: i32 = libc::O_NONBLOCK;

/// The signal numbers the stack sends.
pub use libc::{
    SIGCONT, SIGHUP, SIGINT, SIGKILL, SIGPIPE, SIGQUIT, SIGSTOP, SIGTERM, SIGUSR1, SIGUSR2,
};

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
