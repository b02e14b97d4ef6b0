//! A counting global allocator: each binary installs it, arms it when its hot loop starts, and
//! reports the counts (heartbeat and exit line), so the system tests prove the loops allocate nothing.
//!
//! Allocations are counted in two classes. `hot` is everything our loop code does: it must stay 0.
//! `ipc` is what happens inside iceoryx2 calls made through [`crate::ipc`]: iceoryx2 0.10 allocates
//! one small reference-counted block per loaned sample (`ChunkMutSharedState`), and a few when a new
//! peer connects. They are reported apart, bounded by the number of messages sent, and not hidden.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

static HOT_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static IPC_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static IN_IPC: Cell<bool> = const { Cell::new(false) };
}

/// The allocator: the system allocator, counting the allocations of armed threads.
pub struct CountingAllocator;

unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: forwarded unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded unchanged.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: forwarded unchanged.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: forwarded unchanged.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

fn count() {
    // try_with: the thread-locals may be gone while a thread exits.
    if !ARMED.try_with(|a| a.get()).unwrap_or(false) {
        return;
    }
    if IN_IPC.try_with(|a| a.get()).unwrap_or(false) {
        IPC_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        return;
    }
    let n = HOT_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    if n < 3 && std::env::var_os("RT_ALLOC_TRACE").is_some() {
        ARMED.with(|a| a.set(false));
        crate::say!(
            "hot-loop allocation {n}:\n{}",
            std::backtrace::Backtrace::force_capture()
        );
        ARMED.with(|a| a.set(true));
    }
}

/// Counts this thread's allocations from now on (call when the hot loop starts).
pub fn arm_this_thread() {
    ARMED.with(|a| a.set(true));
}

/// Stops counting this thread (call when the hot loop ends, before any reporting).
pub fn disarm_this_thread() {
    ARMED.with(|a| a.set(false));
}

/// Runs `f` (an iceoryx2 call) with its allocations counted as `ipc`.
pub fn ipc_scope<R>(f: impl FnOnce() -> R) -> R {
    IN_IPC.with(|a| a.set(true));
    let r = f();
    IN_IPC.with(|a| a.set(false));
    r
}

/// Allocations made by our own code in armed threads so far (must be 0).
pub fn hot_allocations() -> u64 {
    HOT_ALLOCATIONS.load(Ordering::Relaxed)
}

/// Allocations made inside iceoryx2 calls in armed threads so far.
pub fn ipc_allocations() -> u64 {
    IPC_ALLOCATIONS.load(Ordering::Relaxed)
}
