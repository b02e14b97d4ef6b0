//! Where the run's shared memory lives. iceoryx2 0.10 creates its global management segment in
//! `/dev/shm` with mode 0666, hard-coded, and other users can open it before anyone restricts it.
//! So the whole stack gets a private `/dev/shm` instead: a tmpfs of its own in a mount namespace of
//! its own, which the children inherit and no other process can see or open, and which the kernel
//! frees when the stack's last process ends (a crash leaves no shared-memory file). As root the
//! supervisor makes it directly; as another user, inside an unprivileged user namespace of its own
//! (its uid mapped to itself), where the kernel allows one. Where neither is possible (or with
//! `--system-shm`) the system's `/dev/shm` is used, the supervisor says so once, and every file of
//! the run is restricted to its owner right after iceoryx2 creates it: the window between the two
//! remains.

/// The private tmpfs's bound: far above what a run uses (a few MiB), far below the machine's memory.
pub const PRIVATE_SHM_BYTES: u64 = 256 << 20;

/// Where the run's shared memory is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SharedMemory {
    /// A tmpfs of the stack's own, seen by no other process (made as root).
    Private,
    /// The same, made inside an unprivileged user namespace of the stack's own (not root).
    PrivateUser,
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
    if threads != 1 {
        return system_with_warning(&format!("the supervisor already has {threads} threads"));
    }
    if rt::sys::euid() == 0 {
        return match rt::sys::private_shm_namespace(PRIVATE_SHM_BYTES) {
            Ok(()) => SharedMemory::Private,
            Err(e) => system_with_warning(&e.to_string()),
        };
    }
    if rt::sys::has_capabilities() {
        // A user namespace would drop them (CAP_SYS_NICE, CAP_IPC_LOCK) in the system's namespace.
        return system_with_warning(
            "the supervisor holds capabilities that a user namespace would drop",
        );
    }
    match rt::sys::private_shm_user_namespace(PRIVATE_SHM_BYTES) {
        Ok(()) => SharedMemory::PrivateUser,
        Err(e) => system_with_warning(&format!(
            "no unprivileged user namespace: {e}; the kernel or its security policy forbids one"
        )),
    }
}

impl SharedMemory {
    /// Whether nobody else can see the run's shared memory.
    pub fn is_private(self) -> bool {
        self != SharedMemory::System
    }
}

/// The system's `/dev/shm`, said once with why and what still holds.
fn system_with_warning(why: &str) -> SharedMemory {
    rt::warn!(
        "supervisor: warning: no private /dev/shm for the run ({why}): the run's shared memory is \
         in the system's /dev/shm, where iceoryx2 creates its management file readable and \
         writable by everybody, and another local user who opens it first can disturb the run; \
         the supervisor restricts every file of the run to its owner right after it is created"
    );
    SharedMemory::System
}
