//! Where the run's shared memory lives. iceoryx2 0.10 creates its global management segment in
//! `/dev/shm` with mode 0666, hard-coded, and other users can open it before anyone restricts it.
//! When the supervisor may (root), the whole stack gets a private `/dev/shm` instead: a tmpfs of
//! its own in a mount namespace of its own, which the children inherit and no other process can
//! see or open, and which the kernel frees when the stack's last process ends (a crash leaves no
//! shared-memory file). Otherwise the system's `/dev/shm` is used, and every file of the run is
//! restricted to its owner right after iceoryx2 creates it.

/// The private tmpfs's bound: far above what a run uses (a few MiB), far below the machine's memory.
pub const PRIVATE_SHM_BYTES: u64 = 256 << 20;

/// Where the run's shared memory is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SharedMemory {
    /// A tmpfs of the stack's own, seen by no other process.
    Private,
    /// The system's `/dev/shm` (asked for, or no privilege for a private one).
    System,
}

/// Gives the stack its private `/dev/shm` unless `system` asks for the system's one, or the
/// supervisor may not (then it says so once, with what still holds). Call first in `main`, while
/// the supervisor has one thread.
pub fn place_shared_memory(system: bool) -> SharedMemory {
    if system {
        return SharedMemory::System;
    }
    let threads = rt::sys::thread_count();
    let made = if threads == 1 {
        rt::sys::private_shm_namespace(PRIVATE_SHM_BYTES)
    } else {
        Err(std::io::Error::other(format!(
            "the supervisor already has {threads} threads"
        )))
    };
    match made {
        Ok(()) => SharedMemory::Private,
        Err(e) => {
            rt::say!(
                "supervisor: warning: no private /dev/shm for the run ({e}; it needs root): the \
                 run's shared memory is in the system's /dev/shm, where iceoryx2 creates its \
                 management file readable and writable by everybody; the supervisor restricts \
                 every file of the run to its owner right after it is created"
            );
            SharedMemory::System
        }
    }
}
