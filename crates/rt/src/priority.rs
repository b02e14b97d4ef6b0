//! SCHED_FIFO, mlockall and CPU affinity. Without the privilege the process says so once, clearly,
//! and runs on at normal priority.

use thread_priority::{
    RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
    set_thread_priority_and_policy, thread_native_id,
};

/// What the process was granted.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct RtStatus {
    pub fifo: bool,
    pub mlocked: bool,
}

impl RtStatus {
    pub fn is_realtime(&self) -> bool {
        self.fifo && self.mlocked
    }
}

/// Makes the calling thread real-time: pinned to `cpu`, memory locked, SCHED_FIFO at `priority`.
/// `enabled = false` asks for neither priority nor locked memory, but the thread is still pinned: the
/// placement is what keeps the loops that judge each other on one CPU, real-time or not (and pinning
/// needs no privilege). Each refusal is reported once on stderr, naming `who`.
pub fn make_realtime(who: &str, enabled: bool, priority: u8, cpu: Option<usize>) -> RtStatus {
    if let Some(c) = cpu
        && let Err(e) = crate::sys::set_affinity(&[c])
    {
        crate::warn!("{who}: warning: cannot pin to CPU {c} ({e}); running unpinned");
    }
    if !enabled {
        return RtStatus::default();
    }
    let mut st = RtStatus::default();
    let locked = crate::sys::lock_all_memory();
    st.mlocked = locked.is_ok();
    let fifo = ThreadPriorityValue::try_from(priority)
        .map_err(|e| format!("{e:?}"))
        .and_then(|v| {
            set_thread_priority_and_policy(
                thread_native_id(),
                ThreadPriority::Crossplatform(v),
                ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
            )
            .map_err(|e| match e {
                thread_priority::Error::OS(code) => {
                    std::io::Error::from_raw_os_error(code).to_string()
                }
                other => format!("{other:?}"),
            })
        });
    st.fifo = fifo.is_ok();
    // Said once, in one line: what was refused, and why.
    match (fifo, locked) {
        (Ok(()), Ok(())) => {}
        (Ok(()), Err(e)) => crate::warn!(
            "{who}: warning: memory not locked (mlockall: {e}); SCHED_FIFO {priority} granted, but \
             page faults may add latency: this run is not real-time"
        ),
        (Err(e), Ok(())) => crate::warn!(
            "{who}: warning: SCHED_FIFO priority {priority} refused ({e}); running at normal \
             priority, this run is not real-time (run as root or grant CAP_SYS_NICE and an rtprio \
             limit)"
        ),
        (Err(f), Err(m)) => crate::warn!(
            "{who}: warning: not real-time: SCHED_FIFO priority {priority} refused ({f}) and \
             memory not locked (mlockall: {m}); running at normal priority (run as root, or grant \
             CAP_SYS_NICE with an rtprio limit and an unlimited memlock limit: LimitRTPRIO=, \
             LimitMEMLOCK=infinity)"
        ),
    }
    st
}

/// Why a thread could not be made SCHED_FIFO and pinned.
#[derive(Debug, thiserror::Error)]
pub enum FifoError {
    #[error("cannot pin to CPU {cpu}: {source}")]
    Pin {
        cpu: usize,
        #[source]
        source: std::io::Error,
    },
    #[error("SCHED_FIFO {priority} refused: {source} (needs root or CAP_SYS_NICE)")]
    Refused {
        priority: u8,
        #[source]
        source: std::io::Error,
    },
    #[error("SCHED_FIFO priority {priority} is outside 1-99")]
    OutOfRange { priority: u8 },
    #[error("SCHED_FIFO {priority} refused: {source}")]
    Priority {
        priority: u8,
        #[source]
        source: thread_priority::Error,
    },
}

/// Makes the calling thread SCHED_FIFO at `priority` pinned to `cpu`, or says why not (no privilege, a
/// CPU it may not use). For a thread that must not run otherwise (the steal injector).
pub fn make_fifo_pinned(priority: u8, cpu: usize) -> Result<(), FifoError> {
    crate::sys::set_affinity(&[cpu]).map_err(|source| FifoError::Pin { cpu, source })?;
    let v =
        ThreadPriorityValue::try_from(priority).map_err(|_| FifoError::OutOfRange { priority })?;
    set_thread_priority_and_policy(
        thread_native_id(),
        ThreadPriority::Crossplatform(v),
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    )
    .map_err(|e| match e {
        thread_priority::Error::OS(code) => FifoError::Refused {
            priority,
            source: std::io::Error::from_raw_os_error(code),
        },
        source => FifoError::Priority { priority, source },
    })
}

/// The CPUs this process may run on (its affinity mask), ascending.
pub fn allowed_cpus() -> Vec<usize> {
    crate::sys::affinity()
}

/// Makes the calling thread an ordinary one again (SCHED_OTHER, every allowed CPU): for helper
/// threads spawned by a real-time thread, which inherit its policy and pinning.
/// A housekeeping thread of a real-time process (report, recorder): SCHED_FIFO 1 when `fifo` and
/// permitted, else ordinary, on `allowed`. It shares the process's kernel locks (the address
/// space's mmap lock above all) with the real-time threads, so an ordinary thread preempted by
/// unrelated load while holding one would stall them (priority inversion seen under stress-ng):
/// at FIFO 1 it runs before every ordinary task and after every real-time loop.
pub fn make_housekeeping_thread(allowed: &[usize], fifo: bool) {
    make_normal_thread(allowed);
    if fifo {
        let _ = set_thread_priority_and_policy(
            thread_native_id(),
            ThreadPriority::Crossplatform(ThreadPriorityValue::try_from(1u8).expect("1 is valid")),
            ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
        );
    }
}

pub fn make_normal_thread(allowed: &[usize]) {
    let _ = set_thread_priority_and_policy(
        thread_native_id(),
        ThreadPriority::Crossplatform(ThreadPriorityValue::try_from(0u8).expect("0 is valid")),
        ThreadSchedulePolicy::Normal(thread_priority::NormalThreadSchedulePolicy::Other),
    );
    if !allowed.is_empty() {
        let _ = crate::sys::set_affinity(allowed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_process_may_run_somewhere() {
        let cpus = allowed_cpus();
        assert!(!cpus.is_empty());
        assert!(cpus.windows(2).all(|w| w[0] < w[1]));
    }
}

/// A CPU list as the kernel reads one ("0,1,5": `cpuset.cpus`, `smp_affinity_list`, `--cpus`).
pub fn cpu_list_text(cpus: &[usize]) -> String {
    let v: Vec<String> = cpus.iter().map(usize::to_string).collect();
    v.join(",")
}

/// A kernel CPU list ("0-2,5", as in /sys/devices/system/cpu/isolated), ascending; what does not
/// parse is left out. [`cpu_list_text`] writes one back.
pub fn parse_cpu_list(text: &str) -> Vec<usize> {
    let mut cpus = Vec::new();
    for part in text.trim().split(',').filter(|p| !p.is_empty()) {
        let mut ends = part.splitn(2, '-').map(|n| n.trim().parse::<usize>());
        match (ends.next(), ends.next()) {
            (Some(Ok(a)), None) => cpus.push(a),
            // At most 4096 CPUs in one range: a hostile range never allocates without bound.
            (Some(Ok(a)), Some(Ok(b))) if a <= b && b - a < 4096 => cpus.extend(a..=b),
            _ => {}
        }
    }
    cpus.sort_unstable();
    cpus.dedup();
    cpus
}

/// The CPUs the kernel isolates from the scheduler (`isolcpus`); empty when none or unreadable.
pub fn isolated_cpus() -> Vec<usize> {
    std::fs::read_to_string("/sys/devices/system/cpu/isolated")
        .map(|t| parse_cpu_list(&t))
        .unwrap_or_default()
}

#[cfg(test)]
mod cpu_list_tests {
    use super::parse_cpu_list;

    #[test]
    fn a_cpu_list_written_reads_back() {
        assert_eq!(super::cpu_list_text(&[0, 1, 5]), "0,1,5");
        assert_eq!(parse_cpu_list(&super::cpu_list_text(&[3, 7])), vec![3, 7]);
    }

    #[test]
    fn a_kernel_cpu_list_is_read_as_the_kernel_writes_it() {
        assert_eq!(parse_cpu_list("0-2,5\n"), vec![0, 1, 2, 5]);
        assert_eq!(parse_cpu_list("\n"), Vec::<usize>::new());
        assert_eq!(parse_cpu_list("3,1,3"), vec![1, 3]);
        assert_eq!(parse_cpu_list("x,2-1,0-99999999,7"), vec![7]);
    }
}

/// Holds the machine's idle-state exit latency at `us` microseconds while the returned file is open
/// (the kernel's PM QoS interface `/dev/cpu_dma_latency`, as cyclictest does: without it an idle
/// vCPU halts and each timer wake-up pays the way back, 50-70 us instead of about 20 here). None,
/// said once on stderr naming `who`, when it cannot be held.
pub fn hold_cpu_dma_latency(who: &str, us: u32) -> Option<std::fs::File> {
    use std::io::Write as _;
    use std::os::unix::fs::OpenOptionsExt as _;
    let held = std::fs::OpenOptions::new()
        .write(true)
        .custom_flags(crate::sys::O_NOFOLLOW)
        .open("/dev/cpu_dma_latency")
        .and_then(|mut f| f.write_all(&(us as i32).to_ne_bytes()).map(|_| f));
    match held {
        Ok(f) => Some(f),
        Err(e) => {
            crate::warn!(
                "{who}: warning: cannot hold /dev/cpu_dma_latency at {us} us ({e}); idle CPUs may \
                 add tens of microseconds to each wake-up"
            );
            None
        }
    }
}
