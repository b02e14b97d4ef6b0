//! The steal injector: what a hypervisor that takes one vCPU away does to the processes on it,
//! rehearsed on purpose. A SCHED_FIFO 99 busy loop pinned to one CPU for a while: nothing of lower
//! priority runs on that CPU meanwhile (every loop of the stack), the other CPUs run on. Written once,
//! for the supervisor's `steal:cpuN@AT+FOR` fault ([`Stealer`]) and for the background generator of
//! `stack-bench steal` ([`steal_once`]).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;

use crate::clock::monotonic_ns;

/// The priority of a steal: above every loop of the stack (and of most of the kernel's threads).
pub const STEAL_PRIORITY: u8 = 99;

/// The longest steal, ns (`robot_config::MAX_STEAL_S`): below the kernel's real-time throttling (by
/// default real-time tasks get 950 ms of every 1 s of a CPU, `sched_rt_runtime_us`), so a steal ends
/// by itself and is not cut short by the throttle, with room for the stack's own loops on that CPU.
pub const MAX_STEAL_NS: u64 = (robot_config::MAX_STEAL_S * 1e9) as u64;

/// Spins on the calling thread until `until_ns` (CLOCK_MONOTONIC; the vDSO clock, no system call).
pub fn spin_until(until_ns: u64) {
    while monotonic_ns() < until_ns {
        std::hint::spin_loop();
    }
}

/// Steals `cpu` for `for_ns` (at most [`MAX_STEAL_NS`]) from a thread of its own, and returns when
/// the steal is over. Refused (nothing stolen) without the privilege of SCHED_FIFO, or for a CPU this
/// process may not use.
pub fn steal_once(cpu: usize, for_ns: u64) -> Result<(), StealError> {
    let for_ns = for_ns.min(MAX_STEAL_NS);
    std::thread::Builder::new()
        .name(format!("steal-cpu{cpu}"))
        .spawn(move || {
            crate::priority::make_fifo_pinned(STEAL_PRIORITY, cpu)
                .map_err(|source| StealError::Fifo { cpu, source })?;
            spin_until(monotonic_ns() + for_ns);
            Ok(())
        })
        .map_err(|source| StealError::Spawn { cpu, source })?
        .join()
        .map_err(|_| StealError::Ended { cpu })?
}

/// Why a CPU could not be stolen.
#[derive(Debug, thiserror::Error)]
pub enum StealError {
    #[error("starting the steal thread of CPU {cpu}: {source}")]
    Spawn {
        cpu: usize,
        #[source]
        source: std::io::Error,
    },
    #[error("the steal thread of CPU {cpu} ended before it was ready")]
    Ended { cpu: usize },
    #[error("CPU {cpu}: {source}")]
    Fifo {
        cpu: usize,
        #[source]
        source: crate::priority::FifoError,
    },
}

struct Shared {
    /// The duration of the steal asked for, ns (0: none pending).
    pending_ns: AtomicU64,
    quit: AtomicBool,
    /// Steals done.
    done: AtomicU64,
}

/// A thread at SCHED_FIFO 99 pinned to one CPU, parked until [`Stealer::fire`]d; then it steals that
/// CPU for the time asked. Started before the run, so firing it from a real-time loop allocates
/// nothing and never blocks (a store and an unpark).
pub struct Stealer {
    cpu: usize,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl Stealer {
    /// The stealer of `cpu`, ready; refused without the privilege of SCHED_FIFO 99, or for a CPU this
    /// process may not use (the error says which).
    pub fn spawn(cpu: usize) -> Result<Stealer, StealError> {
        let shared = Arc::new(Shared {
            pending_ns: AtomicU64::new(0),
            quit: AtomicBool::new(false),
            done: AtomicU64::new(0),
        });
        let (ready_tx, ready_rx) =
            std::sync::mpsc::sync_channel::<Result<(), crate::priority::FifoError>>(1);
        let sh = shared.clone();
        let thread = std::thread::Builder::new()
            .name(format!("steal-cpu{cpu}"))
            // Memory is locked in a real-time process: keep the stack small.
            .stack_size(64 * 1024)
            .spawn(move || {
                let set = crate::priority::make_fifo_pinned(STEAL_PRIORITY, cpu);
                let ok = set.is_ok();
                let _ = ready_tx.send(set);
                if !ok {
                    return;
                }
                while !sh.quit.load(Ordering::Acquire) {
                    std::thread::park();
                    let d = sh.pending_ns.swap(0, Ordering::AcqRel);
                    if d > 0 && !sh.quit.load(Ordering::Acquire) {
                        spin_until(monotonic_ns() + d.min(MAX_STEAL_NS));
                        sh.done.fetch_add(1, Ordering::AcqRel);
                    }
                }
            })
            .map_err(|source| StealError::Spawn { cpu, source })?;
        let ready = ready_rx.recv().map_err(|_| StealError::Ended { cpu })?;
        let s = Stealer {
            cpu,
            shared,
            thread: Some(thread),
        };
        ready
            .map(|()| s)
            .map_err(|source| StealError::Fifo { cpu, source })
    }

    pub fn cpu(&self) -> usize {
        self.cpu
    }

    /// Steals the CPU for `for_ns` (at most [`MAX_STEAL_NS`]) from now. Allocation-free, never blocks.
    pub fn fire(&self, for_ns: u64) {
        self.shared
            .pending_ns
            .store(for_ns.max(1), Ordering::Release);
        if let Some(t) = &self.thread {
            t.thread().unpark();
        }
    }

    /// Steals done so far.
    pub fn done(&self) -> u64 {
        self.shared.done.load(Ordering::Acquire)
    }
}

impl Drop for Stealer {
    fn drop(&mut self) {
        self.shared.quit.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            t.thread().unpark();
            let _ = t.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// As root the stealer takes its CPU for the time asked; without the privilege it is refused with
    /// the reason (both are what a user may see, so both are checked, whichever this machine is).
    #[test]
    fn a_stealer_takes_its_cpu_for_the_time_asked_or_says_why_not() {
        let cpu = *crate::priority::allowed_cpus().last().unwrap();
        match Stealer::spawn(cpu) {
            Ok(s) => {
                assert_eq!(s.cpu(), cpu);
                let t0 = monotonic_ns();
                s.fire(20_000_000);
                while s.done() == 0 {
                    assert!(monotonic_ns() - t0 < 5_000_000_000, "the steal never ended");
                    std::thread::sleep(std::time::Duration::from_millis(1));
                }
                assert!(monotonic_ns() - t0 >= 20_000_000);
            }
            Err(e) => assert!(e.to_string().contains("SCHED_FIFO 99 refused"), "{e}"),
        }
        let e = Stealer::spawn(100_000).err().expect("no such CPU");
        assert!(e.to_string().contains("CPU 100000"), "{e}");
    }
}
