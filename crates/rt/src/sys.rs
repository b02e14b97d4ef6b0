//! The one home of the stack's system calls, each behind a small safe function: through `rustix`
//! (safe, typed, allocation-free, the vDSO for the clock), and libc only where rustix has nothing
//! (glibc's mallopt; a signal's disposition and `_exit` between fork and exec). Nothing else in the
//! workspace says `unsafe` except the counting allocator, the termination handler and the one
//! `set_var` of verbosity (the workspace denies `unsafe_code`; those four modules allow it).

/// A `Timespec` of `ns` nanoseconds.
fn timespec(ns: u64) -> rustix::time::Timespec {
    rustix::time::Timespec {
        tv_sec: (ns / 1_000_000_000) as i64,
        tv_nsec: (ns % 1_000_000_000) as i64,
    }
}

/// CLOCK_MONOTONIC now, ns (through the vDSO: no system call).
pub fn monotonic_ns() -> u64 {
    let ts = rustix::time::clock_gettime(rustix::time::ClockId::Monotonic);
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The calling thread's CPU time (CLOCK_THREAD_CPUTIME_ID), ns.
pub fn thread_cpu_ns() -> u64 {
    let ts = rustix::time::clock_gettime(rustix::time::ClockId::ThreadCPUTime);
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// CLOCK_PROCESS_CPUTIME_ID, ns: every thread of the process.
pub fn process_cpu_ns() -> u64 {
    let ts = rustix::time::clock_gettime(rustix::time::ClockId::ProcessCPUTime);
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until the absolute CLOCK_MONOTONIC time `deadline_ns` (restarts after signals).
pub fn sleep_until_monotonic(deadline_ns: u64) {
    let ts = timespec(deadline_ns);
    while rustix::thread::clock_nanosleep_absolute(rustix::time::ClockId::Monotonic, &ts)
        == Err(rustix::io::Errno::INTR)
    {}
}

/// A CLOCK_MONOTONIC timer for an absolute deadline that can be polled beside other fds (a timerfd
/// armed with TFD_TIMER_ABSTIME: readable once the deadline has passed), so that a loop that also
/// waits for fds keeps absolute deadlines instead of a relative poll timeout.
pub struct DeadlineTimer(std::os::fd::OwnedFd);

impl DeadlineTimer {
    pub fn new() -> std::io::Result<DeadlineTimer> {
        use rustix::time::{TimerfdClockId, TimerfdFlags};
        let flags = TimerfdFlags::CLOEXEC | TimerfdFlags::NONBLOCK;
        Ok(DeadlineTimer(rustix::time::timerfd_create(
            TimerfdClockId::Monotonic,
            flags,
        )?))
    }

    /// Arms it for `deadline_ns` (one already passed: readable at once). Re-arming clears an
    /// expiry not yet read.
    fn arm(&self, deadline_ns: u64) -> rustix::io::Result<()> {
        let spec = rustix::time::Itimerspec {
            it_interval: timespec(0),
            // A zero value would disarm it: the earliest instant instead.
            it_value: timespec(deadline_ns.max(1)),
        };
        let abs = rustix::time::TimerfdTimerFlags::ABSTIME;
        rustix::time::timerfd_settime(&self.0, abs, &spec).map(drop)
    }
}

/// The most fds [`wait_readable_until`] watches beside its timer.
pub const MAX_WATCHED: usize = 15;

/// Waits until the absolute CLOCK_MONOTONIC time `deadline_ns` (through `timer`) or until one of
/// `fds` becomes readable, whichever comes first (negative fds are ignored); true when one of `fds`
/// is readable. Allocation-free. The caller keeps every non-negative fd open across the call.
pub fn wait_readable_until<const N: usize>(
    fds: &[std::cell::Cell<i32>; N],
    timer: &DeadlineTimer,
    deadline_ns: u64,
) -> bool {
    match timer.arm(deadline_ns) {
        Ok(()) => poll_readable(fds, Some(timer), None),
        // Cannot happen for a valid deadline; were it to, the deadline still holds, relatively.
        Err(_) => {
            let timeout = timespec(deadline_ns.saturating_sub(monotonic_ns()));
            poll_readable(fds, None, Some(&timeout))
        }
    }
}

/// One poll of `fds` (negative ones ignored) and of `timer`'s fd, if any, for at most `timeout`
/// (None: until one is readable); true when one of `fds` is readable.
fn poll_readable<const N: usize>(
    fds: &[std::cell::Cell<i32>; N],
    timer: Option<&DeadlineTimer>,
    timeout: Option<&rustix::time::Timespec>,
) -> bool {
    use rustix::event::{PollFd, PollFlags};
    use std::os::fd::AsRawFd;
    const { assert!(N <= MAX_WATCHED) };
    let first = timer.map(|t| t.0.as_raw_fd());
    let watched_from = usize::from(first.is_some());
    let mut open = [first.unwrap_or(-1); MAX_WATCHED + 1];
    let mut n = watched_from;
    for fd in fds.iter().map(|c| c.get()).filter(|fd| *fd >= 0) {
        open[n] = fd;
        n += 1;
    }
    if n == 0 {
        let _ = rustix::event::poll(&mut [], timeout);
        return false;
    }
    // SAFETY: every fd borrowed is the timer's (held by `timer`) or non-negative and open (the
    // caller's promise) for this call; the entries past `n` repeat the first and are not polled.
    let mut p: [PollFd; MAX_WATCHED + 1] = std::array::from_fn(|i| {
        let fd = unsafe { std::os::fd::BorrowedFd::borrow_raw(open[if i < n { i } else { 0 }]) };
        PollFd::from_borrowed_fd(fd, PollFlags::IN)
    });
    let ready = rustix::event::poll(&mut p[..n], timeout).unwrap_or(0);
    ready > 0 && p[watched_from..n].iter().any(|x| !x.revents().is_empty())
}

/// Locks every current and future page of the process in memory, where that can hold: as root, or
/// with an unlimited RLIMIT_MEMLOCK. Under a finite limit (8 MiB for every user here) mlockall
/// itself succeeds, and then every later mapping that would pass the limit fails: iceoryx2's data
/// segments (`UnableToCreateDataSegment`), even the stack's growth (SIGSEGV). So it is refused
/// instead, saying why.
pub fn lock_all_memory() -> std::io::Result<()> {
    use rustix::process::{Resource, getrlimit};
    if euid() != 0
        && let Some(limit) = getrlimit(Resource::Memlock).current
    {
        return Err(std::io::Error::other(format!(
            "RLIMIT_MEMLOCK is {} KiB, not unlimited: every later mapping past it would fail",
            limit / 1024
        )));
    }
    // With memory locked, glibc must neither hand memory back (trim) nor map large blocks of their
    // own: each such block would be mapped, faulted in and locked, then unmapped, on every
    // allocation (the recorder's chunk buffers cost 3.5 % of a core in system time that way). The
    // usual real-time set-up: no trimming, no mmap'ed blocks; freed memory is reused. mallopt is
    // glibc's, not a system call: neither rustix nor nix has it.
    // SAFETY: mallopt takes plain integers; unknown parameters are ignored by glibc.
    unsafe {
        libc::mallopt(libc::M_TRIM_THRESHOLD, -1);
        libc::mallopt(libc::M_MMAP_MAX, 0);
    }
    use rustix::mm::MlockAllFlags;
    Ok(rustix::mm::mlockall(
        MlockAllFlags::CURRENT | MlockAllFlags::FUTURE,
    )?)
}

/// The kernel's CPU set of `cpus` (numbers past its size are ignored).
fn cpu_set(cpus: &[usize]) -> rustix::thread::CpuSet {
    let mut set = rustix::thread::CpuSet::new();
    for c in cpus
        .iter()
        .filter(|c| **c < rustix::thread::CpuSet::MAX_CPU)
    {
        set.set(*c);
    }
    set
}

/// The CPUs of a kernel CPU set, ascending.
fn cpus_in(set: &rustix::thread::CpuSet) -> Vec<usize> {
    (0..rustix::thread::CpuSet::MAX_CPU)
        .filter(|c| set.is_set(*c))
        .collect()
}

/// Pins the calling thread to `cpus` (numbers past the kernel's set size are ignored).
pub fn set_affinity(cpus: &[usize]) -> std::io::Result<()> {
    Ok(rustix::thread::sched_setaffinity(None, &cpu_set(cpus))?)
}

/// The CPUs the calling thread may run on, ascending.
pub fn affinity() -> Vec<usize> {
    rustix::thread::sched_getaffinity(None).map_or(Vec::new(), |set| cpus_in(&set))
}

/// The CPUs task `tid` (a thread id) may run on, ascending; None when it is gone.
pub fn task_affinity(tid: i32) -> Option<Vec<usize>> {
    let pid = rustix::process::Pid::from_raw(tid)?;
    let set = rustix::thread::sched_getaffinity(Some(pid)).ok()?;
    Some(cpus_in(&set))
}

/// Pins task `tid` (a thread id) to `cpus` (numbers past the kernel's set size are ignored).
pub fn set_task_affinity(tid: i32, cpus: &[usize]) -> std::io::Result<()> {
    let pid = rustix::process::Pid::from_raw(tid).ok_or(std::io::ErrorKind::InvalidInput)?;
    Ok(rustix::thread::sched_setaffinity(
        Some(pid),
        &cpu_set(cpus),
    )?)
}

/// Sends `sig` to process `pid` (a negative pid: to its process group; signal 0: only checks);
/// whether it was delivered.
pub fn kill(pid: i32, sig: i32) -> bool {
    use rustix::process::{Pid, Signal};
    let Some(target) = Pid::from_raw(pid.saturating_abs()) else {
        return false;
    };
    let group = pid < 0;
    let sent = match (sig, Signal::from_named_raw(sig)) {
        (0, _) if group => rustix::process::test_kill_process_group(target),
        (0, _) => rustix::process::test_kill_process(target),
        (_, Some(s)) if group => rustix::process::kill_process_group(target, s),
        (_, Some(s)) => rustix::process::kill_process(target, s),
        (_, None) => Err(rustix::io::Errno::INVAL),
    };
    sent.is_ok()
}

/// Whether a process `pid` exists (signal 0).
pub fn process_exists(pid: i32) -> bool {
    kill(pid, 0)
}

/// A pidfd of process `pid` (readable when it exits), or None (an older kernel).
pub fn pidfd_open(pid: i32) -> Option<std::os::fd::OwnedFd> {
    let pid = rustix::process::Pid::from_raw(pid)?;
    rustix::process::pidfd_open(pid, rustix::process::PidfdFlags::empty()).ok()
}

/// The signals a terminal or a user sends to a whole process group that the supervisor handles
/// for the stack (an ordered stop, the plant braking first): a child ignores them.
pub const GROUP_SIGNALS: [i32; 5] = [SIGINT, SIGQUIT, SIGHUP, SIGUSR1, SIGUSR2];

/// Ignores the [`GROUP_SIGNALS`] for the whole process from now on. (rustix has no signal
/// dispositions, and nix's `signal` is as unsafe as libc's.)
pub fn ignore_group_signals() {
    for sig in GROUP_SIGNALS {
        // SAFETY: setting a signal's disposition to SIG_IGN is async-signal-safe and process-wide.
        unsafe { libc::signal(sig, libc::SIG_IGN) };
    }
}

/// Clock ticks per second of /proc's CPU times (USER_HZ).
pub fn clock_ticks_per_s() -> u64 {
    rustix::param::clock_ticks_per_second().max(1)
}

/// The parent process id of this process (it changes to a reaper when the parent dies).
pub fn parent_pid() -> i32 {
    rustix::process::Pid::as_raw(rustix::process::getppid())
}

/// Asks the kernel to send `sig` to this process when its parent (the thread that started it)
/// dies.
pub fn set_parent_death_signal(sig: i32) -> std::io::Result<()> {
    let sig = rustix::process::Signal::from_named_raw(sig).ok_or(rustix::io::Errno::INVAL)?;
    Ok(rustix::process::set_parent_process_death_signal(Some(sig))?)
}

/// Makes the child that `cmd` starts die (SIGKILL) with the thread that starts it: set between fork
/// and exec, and the child exits at once when its parent is already gone by then. It holds no
/// descriptor but 0, 1, 2 and those [`pass_fds`] (registered after this) gives it ([`cloexec_from_3`]). A child cannot
/// outlive its supervisor, not even during start-up. It also ignores SIGINT from its first
/// instruction on (the disposition survives exec): a terminal's Ctrl-C is the supervisor's.
pub fn die_with_parent(cmd: &mut std::process::Command) {
    use rustix::process::{Signal, getpid, getppid, set_parent_process_death_signal};
    use std::os::unix::process::CommandExt;
    let parent = getpid();
    // SAFETY: after the fork only async-signal-safe calls: rustix's raw prctl and getppid system
    // calls, libc's _exit and signal (rustix has neither).
    unsafe {
        cmd.pre_exec(move || {
            cloexec_from_3();
            set_parent_process_death_signal(Some(Signal::KILL))?;
            if getppid() != Some(parent) {
                libc::_exit(1);
            }
            libc::signal(libc::SIGINT, libc::SIG_IGN);
            Ok(())
        })
    };
}

/// Makes the child that `cmd` starts hold no descriptor but 0, 1 and 2 (and those [`pass_fds`],
/// registered after this, gives it on purpose): see [`cloexec_from_3`].
pub fn only_stdio_descriptors(cmd: &mut std::process::Command) {
    use std::os::unix::process::CommandExt;
    // SAFETY: after the fork only cloexec_from_3's async-signal-safe system calls.
    unsafe {
        cmd.pre_exec(|| {
            cloexec_from_3();
            Ok(())
        })
    };
}

/// Between fork and exec: every descriptor from 3 up (those this process inherited from its caller
/// included: a `flock` on a lock file, a pipe) marked close-on-exec, by
/// `close_range(3, ~0, CLOSE_RANGE_CLOEXEC)` (Linux 5.11), or on an older kernel by `fcntl` over the
/// descriptor table. Marked, not closed: std's own close-on-exec pipe still reports a failed exec.
/// Only async-signal-safe system calls.
fn cloexec_from_3() {
    const CLOSE_RANGE_CLOEXEC: libc::c_uint = 1 << 2;
    // SAFETY: raw system calls on descriptor numbers; none is dereferenced or freed.
    unsafe {
        let r = libc::syscall(libc::SYS_close_range, 3u32, u32::MAX, CLOSE_RANGE_CLOEXEC);
        if r != 0 {
            let max = libc::sysconf(libc::_SC_OPEN_MAX).clamp(3, 1 << 20) as i32;
            for fd in 3..max {
                let flags = libc::fcntl(fd, libc::F_GETFD);
                if flags >= 0 && flags & libc::FD_CLOEXEC == 0 {
                    libc::fcntl(fd, libc::F_SETFD, flags | libc::FD_CLOEXEC);
                }
            }
        }
    }
}

/// The variables of the supervisor's environment that only it may use (systemd's notification
/// socket and watchdog, socket activation): removed from every child's (see
/// [`without_supervisor_env`]).
pub const SUPERVISOR_ONLY_ENV: [&str; 6] = [
    "NOTIFY_SOCKET",
    "WATCHDOG_USEC",
    "WATCHDOG_PID",
    "LISTEN_FDS",
    "LISTEN_PID",
    "LISTEN_FDNAMES",
];

/// Removes [`SUPERVISOR_ONLY_ENV`] from the environment of the child `cmd` starts.
pub fn without_supervisor_env(cmd: &mut std::process::Command) {
    for v in SUPERVISOR_ONLY_ENV {
        cmd.env_remove(v);
    }
}

/// Blocks until the process of `pidfd` (from [`pidfd_open`]) has exited.
pub fn wait_pidfd_exit(pidfd: std::os::fd::BorrowedFd) -> std::io::Result<()> {
    use rustix::event::{PollFd, PollFlags};
    loop {
        let mut p = [PollFd::from_borrowed_fd(pidfd, PollFlags::IN)];
        match rustix::event::poll(&mut p, None) {
            Ok(n) if n > 0 => return Ok(()),
            Ok(_) | Err(rustix::io::Errno::INTR) => continue,
            Err(e) => return Err(e.into()),
        }
    }
}

/// 64 bits from the kernel's random number generator (the `getrandom` crate), for names nobody can
/// predict.
pub fn random_u64() -> std::io::Result<u64> {
    getrandom::u64().map_err(std::io::Error::other)
}

/// Waits for `pid`, a child of this process, and returns its raw wait status and its peak resident
/// set, KiB (`wait4`'s rusage: rustix has no rusage).
pub fn wait_with_peak_rss(pid: u32) -> std::io::Result<(i32, i64)> {
    let mut status = 0;
    // SAFETY: an all-zero rusage is a valid value of the plain C struct.
    let mut usage = unsafe { std::mem::zeroed::<libc::rusage>() };
    // SAFETY: wait4 writes into the two values this function owns.
    let r = unsafe { libc::wait4(pid as i32, &mut status, 0, &mut usage) };
    if r != pid as i32 {
        return Err(std::io::Error::last_os_error());
    }
    Ok((status, usage.ru_maxrss))
}

/// This process's effective user id (the owner of every file it creates).
pub fn euid() -> u32 {
    rustix::process::geteuid().as_raw()
}

/// Owner and mode of an open fd.
pub fn fd_owner_mode(fd: std::os::fd::BorrowedFd) -> std::io::Result<(u32, u32)> {
    let st = rustix::fs::fstat(fd)?;
    Ok((st.st_uid, st.st_mode))
}

/// `flags` with O_NOFOLLOW (no symlink at the last component) and O_CLOEXEC.
fn nofollow(flags: rustix::fs::OFlags) -> rustix::fs::OFlags {
    flags | rustix::fs::OFlags::NOFOLLOW | rustix::fs::OFlags::CLOEXEC
}

/// A directory's flags (read-only, a directory or nothing).
const DIR: rustix::fs::OFlags = rustix::fs::OFlags::RDONLY.union(rustix::fs::OFlags::DIRECTORY);

/// Opens `path` as a directory without following a symlink at its last component.
pub fn open_dir_nofollow(path: &std::path::Path) -> std::io::Result<std::os::fd::OwnedFd> {
    Ok(rustix::fs::open(
        path,
        nofollow(DIR),
        rustix::fs::Mode::empty(),
    )?)
}

/// `dir`, or the working directory.
fn dir_or_cwd(dir: Option<std::os::fd::BorrowedFd>) -> std::os::fd::BorrowedFd {
    dir.unwrap_or(rustix::fs::CWD)
}

/// Opens the directory entry `name` (one path component) of `dir` (None: the working directory) as a
/// directory, never following a symlink.
pub fn open_dir_at_nofollow(
    dir: Option<std::os::fd::BorrowedFd>,
    name: &std::ffi::OsStr,
) -> std::io::Result<std::os::fd::OwnedFd> {
    let d = dir_or_cwd(dir);
    Ok(rustix::fs::openat(
        d,
        name,
        nofollow(DIR),
        rustix::fs::Mode::empty(),
    )?)
}

/// Creates the directory `name` (one path component) in `dir` (None: the working directory), mode
/// `mode`; one that exists already is not an error.
pub fn mkdir_at(
    dir: Option<std::os::fd::BorrowedFd>,
    name: &std::ffi::OsStr,
    mode: u32,
) -> std::io::Result<()> {
    let mode = rustix::fs::Mode::from_raw_mode(mode);
    match rustix::fs::mkdirat(dir_or_cwd(dir), name, mode) {
        Ok(()) | Err(rustix::io::Errno::EXIST) => Ok(()),
        Err(e) => Err(e.into()),
    }
}

/// Opens (creating, mode 0600) the lock file at `path` for [`try_lock_exclusive`]: never follows a
/// symlink at its last component, never blocks on a FIFO put there.
pub fn open_lock_file(path: &std::path::Path) -> std::io::Result<std::fs::File> {
    use std::os::unix::fs::OpenOptionsExt as _;
    std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .mode(0o600)
        .custom_flags(O_NOFOLLOW | O_NONBLOCK)
        .open(path)
}

/// Tries to take an exclusive `flock` of the open file `fd` without waiting: Ok(true) taken (held
/// until every fd of this open file is closed, or the process dies), Ok(false) another holds it.
pub fn try_lock_exclusive(fd: std::os::fd::BorrowedFd) -> std::io::Result<bool> {
    match rustix::fs::flock(fd, rustix::fs::FlockOperation::NonBlockingLockExclusive) {
        Ok(()) => Ok(true),
        Err(rustix::io::Errno::WOULDBLOCK) => Ok(false),
        Err(e) => Err(e.into()),
    }
}

/// Creates `name` in the directory `dir` for writing: never follows a symlink, never opens a file
/// that exists (O_CREAT | O_EXCL | O_NOFOLLOW), mode `mode`.
pub fn create_new_at(
    dir: std::os::fd::BorrowedFd,
    name: &str,
    mode: u32,
) -> std::io::Result<std::fs::File> {
    use rustix::fs::OFlags;
    let flags = nofollow(OFlags::WRONLY | OFlags::CREATE | OFlags::EXCL);
    let fd = rustix::fs::openat(dir, name, flags, rustix::fs::Mode::from_raw_mode(mode))?;
    Ok(std::fs::File::from(fd))
}

/// Renames `from` to `to` inside the directory `dir` (atomic; replaces `to`, never follows it).
pub fn rename_at(dir: std::os::fd::BorrowedFd, from: &str, to: &str) -> std::io::Result<()> {
    Ok(rustix::fs::renameat(dir, from, dir, to)?)
}

/// A second name `to` for the file `from` inside the directory `dir` (a hard link: never follows
/// `from` if it is a symlink, never replaces `to`).
pub fn link_at(dir: std::os::fd::BorrowedFd, from: &str, to: &str) -> std::io::Result<()> {
    Ok(rustix::fs::linkat(
        dir,
        from,
        dir,
        to,
        rustix::fs::AtFlags::empty(),
    )?)
}

/// Removes the entry `name` of the directory `dir` (a symlink itself, never its target); a missing
/// entry is not an error.
pub fn unlink_at(dir: std::os::fd::BorrowedFd, name: &str) -> std::io::Result<()> {
    match rustix::fs::unlinkat(dir, name, rustix::fs::AtFlags::empty()) {
        Ok(()) | Err(rustix::io::Errno::NOENT) => Ok(()),
        Err(e) => Err(e.into()),
    }
}

/// An unnamed file in the directory `dir` (O_TMPFILE): it takes disk space on the directory's
/// filesystem and has no name, so it vanishes with its last fd, even when the process is killed.
pub fn create_unnamed_at(dir: std::os::fd::BorrowedFd) -> std::io::Result<std::fs::File> {
    use rustix::fs::OFlags;
    let flags = OFlags::TMPFILE | OFlags::RDWR | OFlags::CLOEXEC;
    let fd = rustix::fs::openat(dir, ".", flags, rustix::fs::Mode::from_raw_mode(0o600))?;
    Ok(std::fs::File::from(fd))
}

/// Allocates `len` bytes of disk for `file` (fallocate, mode 0): they are the file's until it is
/// removed, whatever else fills the disk.
pub fn allocate(file: &std::fs::File, len: u64) -> std::io::Result<()> {
    let mode = rustix::fs::FallocateFlags::empty();
    Ok(rustix::fs::fallocate(file, mode, 0, len)?)
}

/// Restricts the file at `path` to mode `mode`, without following a symlink, and only when this
/// process owns it; its owner and old mode otherwise.
pub fn restrict_mode_nofollow(path: &std::path::Path, mode: u32) -> std::io::Result<()> {
    use std::os::fd::AsFd;
    // O_PATH is not enough for fchmod; O_NONBLOCK: a FIFO planted here does not hang the open.
    let flags = nofollow(rustix::fs::OFlags::RDONLY | rustix::fs::OFlags::NONBLOCK);
    let fd = rustix::fs::open(path, flags, rustix::fs::Mode::empty())?;
    let (uid, _) = fd_owner_mode(fd.as_fd())?;
    if uid != euid() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::PermissionDenied,
            format!("owned by uid {uid}"),
        ));
    }
    Ok(rustix::fs::fchmod(
        &fd,
        rustix::fs::Mode::from_raw_mode(mode),
    )?)
}

/// Moves this process into a mount namespace of its own whose `/dev/shm` is a fresh, empty tmpfs
/// (mode 0700, at most `size_bytes`), which every child started later shares and no other process
/// sees. Call while the process has one thread: a namespace is per thread, and threads started
/// afterwards inherit it. Needs CAP_SYS_ADMIN (root); when unsharing worked but mounting did not,
/// the process keeps the system's `/dev/shm`.
pub fn private_shm_namespace(size_bytes: u64) -> std::io::Result<()> {
    // SAFETY: only the mount namespace is unshared, not the fd table (rustix's reason for unsafe).
    unsafe { rustix::thread::unshare_unsafe(rustix::thread::UnshareFlags::NEWNS)? };
    mount_private_shm(size_bytes)
}

/// In a mount namespace of this process's own: a fresh tmpfs on `/dev/shm` (see
/// [`private_shm_namespace`]), mounted privately.
fn mount_private_shm(size_bytes: u64) -> std::io::Result<()> {
    use rustix::mount::{MountFlags, MountPropagationFlags};
    let opts = std::ffi::CString::new(format!("mode=0700,size={size_bytes}"))
        .map_err(|_| std::io::Error::from(std::io::ErrorKind::InvalidInput))?;
    // Nothing mounted here propagates back to the system's namespace.
    rustix::mount::mount_change(
        "/",
        MountPropagationFlags::REC | MountPropagationFlags::PRIVATE,
    )?;
    let flags = MountFlags::NOSUID | MountFlags::NODEV | MountFlags::NOEXEC;
    Ok(rustix::mount::mount(
        "robot-stack-shm",
        "/dev/shm",
        "tmpfs",
        flags,
        opts.as_c_str(),
    )?)
}

/// [`private_shm_namespace`] without root: first a user namespace of this process's own, in which
/// it is root for the mount namespace only (its uid and gid mapped to themselves, so files and
/// signals are the user's as before; supplementary groups dropped, as the kernel requires of an
/// unprivileged map). Fails where the kernel forbids unprivileged user namespaces (a sysctl, or
/// an AppArmor or SELinux policy). Call while the process has one thread.
pub fn private_shm_user_namespace(size_bytes: u64) -> std::io::Result<()> {
    let (uid, gid) = (
        rustix::process::geteuid().as_raw(),
        rustix::process::getegid().as_raw(),
    );
    // SAFETY: only the user and mount namespaces are unshared, not the fd table.
    unsafe {
        rustix::thread::unshare_unsafe(
            rustix::thread::UnshareFlags::NEWUSER | rustix::thread::UnshareFlags::NEWNS,
        )?
    };
    std::fs::write("/proc/self/setgroups", b"deny")?;
    std::fs::write("/proc/self/uid_map", format!("{uid} {uid} 1"))?;
    std::fs::write("/proc/self/gid_map", format!("{gid} {gid} 1"))?;
    mount_private_shm(size_bytes)
}

/// Whether this process holds any effective capability (`CapEff` of `/proc/self/status`): a user
/// namespace would drop them in the system's namespace (CAP_SYS_NICE for SCHED_FIFO, say).
pub fn has_capabilities() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("CapEff:"))
                .map(|v| u64::from_str_radix(v.trim(), 16).unwrap_or(0) != 0)
        })
        .unwrap_or(false)
}

/// Raises this process's soft limit of open descriptors (RLIMIT_NOFILE) to its hard limit, and
/// says what it is then (None: unlimited).
pub fn raise_descriptor_limit() -> Option<u64> {
    use rustix::process::{Resource, getrlimit, setrlimit};
    let mut lim = getrlimit(Resource::Nofile);
    if lim.current != lim.maximum {
        lim.current = lim.maximum;
        // Refused only where the hard limit is above the kernel's nr_open: the soft one stays.
        let _ = setrlimit(Resource::Nofile, lim);
    }
    getrlimit(Resource::Nofile).current
}

/// How many descriptors this process has open (`/proc/self/fd`).
pub fn open_descriptors() -> u64 {
    std::fs::read_dir("/proc/self/fd").map_or(0, |d| d.count() as u64)
}

/// How many threads this process has (`/proc/self/task`).
pub fn thread_count() -> usize {
    std::fs::read_dir("/proc/self/task").map_or(0, |d| d.count())
}

/// open(2)'s flag that refuses a symlink at the last component.
pub const O_NOFOLLOW: i32 = rustix::fs::OFlags::NOFOLLOW.bits() as i32;
/// open(2)'s flag that never waits (a FIFO without a reader or writer).
pub const O_NONBLOCK: i32 = rustix::fs::OFlags::NONBLOCK.bits() as i32;

/// The signal numbers the stack sends.
mod signals {
    use rustix::process::Signal;
    pub const SIGCONT: i32 = Signal::CONT.as_raw();
    pub const SIGHUP: i32 = Signal::HUP.as_raw();
    pub const SIGINT: i32 = Signal::INT.as_raw();
    pub const SIGKILL: i32 = Signal::KILL.as_raw();
    pub const SIGPIPE: i32 = Signal::PIPE.as_raw();
    pub const SIGQUIT: i32 = Signal::QUIT.as_raw();
    pub const SIGSTOP: i32 = Signal::STOP.as_raw();
    pub const SIGTERM: i32 = Signal::TERM.as_raw();
    pub const SIGUSR1: i32 = Signal::USR1.as_raw();
    pub const SIGUSR2: i32 = Signal::USR2.as_raw();
}
pub use signals::*;

/// A connected pair of Unix `SOCK_SEQPACKET` sockets, close-on-exec: each send is one message, kept
/// whole, and a send that would wait can be refused whole.
pub fn seqpacket_pair() -> std::io::Result<(std::os::fd::OwnedFd, std::os::fd::OwnedFd)> {
    use rustix::net::{AddressFamily, SocketFlags, SocketType, socketpair};
    Ok(socketpair(
        AddressFamily::UNIX,
        SocketType::SEQPACKET,
        SocketFlags::CLOEXEC,
        None,
    )?)
}

/// Sends `msg` as one message on `fd` if the socket takes it now: false when its buffer is full (the
/// message not sent at all). Never waits, never raises SIGPIPE (a peer gone is an error).
pub fn send_now(fd: std::os::fd::BorrowedFd, msg: &[u8]) -> std::io::Result<bool> {
    use rustix::net::SendFlags;
    match rustix::net::send(fd, msg, SendFlags::DONTWAIT | SendFlags::NOSIGNAL) {
        Ok(_) => Ok(true),
        Err(rustix::io::Errno::AGAIN) => Ok(false),
        Err(e) => Err(e.into()),
    }
}

/// Sends `msg` as one message on `fd`, waiting at most `timeout_ns` for room: false when there was
/// none in time.
pub fn send_within(
    fd: std::os::fd::BorrowedFd,
    msg: &[u8],
    timeout_ns: u64,
) -> std::io::Result<bool> {
    use rustix::event::{PollFd, PollFlags};
    let deadline = monotonic_ns().saturating_add(timeout_ns);
    loop {
        if send_now(fd, msg)? {
            return Ok(true);
        }
        let left = deadline.saturating_sub(monotonic_ns());
        if left == 0 {
            return Ok(false);
        }
        let mut p = [PollFd::from_borrowed_fd(fd, PollFlags::OUT)];
        match rustix::event::poll(&mut p, Some(&timespec(left))) {
            Ok(_) | Err(rustix::io::Errno::INTR) => {}
            Err(e) => return Err(e.into()),
        }
    }
}

/// Receives one message from `fd` into `buf`, waiting at most `timeout_ns` (None: until one comes):
/// its length (0: the peer is gone), or None when none came in time. A message longer than `buf` is
/// an error (`InvalidData`), never a silently cut one.
pub fn recv_within(
    fd: std::os::fd::BorrowedFd,
    buf: &mut [u8],
    timeout_ns: Option<u64>,
) -> std::io::Result<Option<usize>> {
    use rustix::event::{PollFd, PollFlags};
    use rustix::net::RecvFlags;
    let deadline = timeout_ns.map(|t| monotonic_ns().saturating_add(t));
    loop {
        let flags = RecvFlags::DONTWAIT | RecvFlags::TRUNC;
        match rustix::net::recv(fd, &mut *buf, flags) {
            Ok((_, whole)) if whole > buf.len() => {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::InvalidData,
                    format!("a message of {whole} bytes, over {}", buf.len()),
                ));
            }
            Ok((n, _)) => return Ok(Some(n)),
            Err(rustix::io::Errno::AGAIN) | Err(rustix::io::Errno::INTR) => {}
            Err(e) => return Err(e.into()),
        }
        let left = deadline.map(|d| d.saturating_sub(monotonic_ns()));
        if left == Some(0) {
            return Ok(None);
        }
        let mut p = [PollFd::from_borrowed_fd(fd, PollFlags::IN)];
        let timeout = left.map(timespec);
        match rustix::event::poll(&mut p, timeout.as_ref()) {
            Ok(_) | Err(rustix::io::Errno::INTR) => {}
            Err(e) => return Err(e.into()),
        }
    }
}

/// Gives the child that `cmd` starts each of `fds` as the descriptor number paired with it (below
/// 64; the child's only way to have them: every other descriptor of ours is close-on-exec).
pub fn pass_fds(
    cmd: &mut std::process::Command,
    fds: Vec<(std::os::fd::OwnedFd, i32)>,
) -> std::io::Result<()> {
    use std::os::fd::AsRawFd;
    use std::os::unix::process::CommandExt;
    // Each moved above every target first, so that no dup2 overwrites a descriptor still to be given.
    let high = fds
        .into_iter()
        .map(|(fd, to)| Ok((rustix::io::fcntl_dupfd_cloexec(&fd, 64)?, to)))
        .collect::<std::io::Result<Vec<_>>>()?;
    // SAFETY: after the fork only dup2, async-signal-safe; the descriptors it copies are held by the
    // closure (so by `cmd`) until the exec. dup2 clears close-on-exec on the copy.
    unsafe {
        cmd.pre_exec(move || {
            for (fd, to) in &high {
                if libc::dup2(fd.as_raw_fd(), *to) < 0 {
                    return Err(std::io::Error::last_os_error());
                }
            }
            Ok(())
        })
    };
    Ok(())
}

/// Descriptor `raw`, as this process inherited it at exec ([`pass_fds`]), owned from now on and
/// close-on-exec. Each number can be taken once; one not open is an error.
pub fn inherited_fd(raw: i32) -> std::io::Result<std::os::fd::OwnedFd> {
    use std::os::fd::FromRawFd;
    use std::sync::atomic::{AtomicU64, Ordering};
    static TAKEN: AtomicU64 = AtomicU64::new(0);
    let bit = u32::try_from(raw)
        .ok()
        .filter(|r| *r < 64)
        .map(|r| 1u64 << r)
        .ok_or_else(|| std::io::Error::from(std::io::ErrorKind::InvalidInput))?;
    // SAFETY: fcntl(F_GETFD) on any number is sound; one not open fails with EBADF.
    if unsafe { libc::fcntl(raw, libc::F_GETFD) } < 0 {
        return Err(std::io::Error::last_os_error());
    }
    if TAKEN.fetch_or(bit, Ordering::SeqCst) & bit != 0 {
        return Err(std::io::Error::from(std::io::ErrorKind::AlreadyExists));
    }
    // SAFETY: open (checked above), given to this process at its exec under this number, and taken
    // once (the bit above): nothing else in the process owns it.
    let fd = unsafe { std::os::fd::OwnedFd::from_raw_fd(raw) };
    rustix::io::fcntl_setfd(&fd, rustix::io::FdFlags::CLOEXEC)?;
    Ok(fd)
}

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

    /// The deadline is absolute: never left before it, however the wait began; a readable fd wakes
    /// at once, long before it; a deadline passed wakes at once; a closed slot (-1) is ignored.
    #[test]
    fn a_deadline_timer_wakes_at_its_deadline_or_at_once_for_a_readable_fd() {
        use std::cell::Cell;
        use std::os::fd::AsRawFd;
        let timer = DeadlineTimer::new().unwrap();
        let quiet = rustix::event::eventfd(0, rustix::event::EventfdFlags::CLOEXEC).unwrap();
        let fds = [Cell::new(quiet.as_raw_fd()), Cell::new(-1)];
        for _ in 0..3 {
            let deadline = monotonic_ns() + 20_000_000;
            assert!(!wait_readable_until(&fds, &timer, deadline));
            assert!(monotonic_ns() >= deadline);
        }
        let start = monotonic_ns();
        assert!(!wait_readable_until(&fds, &timer, start - 1_000_000));
        // Generous: a noisy machine may take this thread away for a while.
        assert!(monotonic_ns() - start < 5_000_000_000);
        rustix::io::write(&quiet, &1u64.to_ne_bytes()).unwrap();
        let start = monotonic_ns();
        assert!(wait_readable_until(&fds, &timer, start + 60_000_000_000));
        assert!(monotonic_ns() - start < 5_000_000_000);
    }
}
