//! The real-time plumbing shared by every process, written once:
//!
//! - [`clock`]: CLOCK_MONOTONIC stamps and absolute-deadline sleeps (`clock_nanosleep(TIMER_ABSTIME)`);
//! - [`schedule`]: the period and overrun arithmetic, pure and tested without sleeping;
//! - [`priority`]: SCHED_FIFO, mlockall and CPU affinity, with one clear warning when not permitted;
//! - [`alloc_count`]: a counting global allocator that proves the hot loops allocate nothing;
//! - [`ipc`]: the per-run iceoryx2 configuration (prefix, private root directory) and node creation;
//! - [`child`]: the command line, config loading, shutdown flag and heartbeat of a child process.

pub mod alloc_count;
pub mod child;
pub mod clock;
pub mod ipc;
pub mod priority;
pub mod schedule;
