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

/// Makes the calling thread real-time: memory locked, SCHED_FIFO at `priority`, pinned to `cpu`.
/// `enabled = false` asks for nothing. Each refusal is reported once on stderr, naming `who`.
pub fn make_realtime(who: &str, enabled: bool, priority: u8, cpu: Option<usize>) -> RtStatus {
    if !enabled {
        return RtStatus::default();
    }
    let mut st = RtStatus::default();
    // SAFETY: plain syscall.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
        st.mlocked = true;
    } else {
        eprintln!(
            "{who}: warning: mlockall refused ({}); memory is not locked, page faults may add latency",
            std::io::Error::last_os_error()
        );
    }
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
    match fifo {
        Ok(()) => st.fifo = true,
        Err(e) => eprintln!(
            "{who}: warning: SCHED_FIFO priority {priority} refused ({e}); running at normal priority, \
             this run is not real-time (run as root or grant CAP_SYS_NICE and an rtprio limit)"
        ),
    }
    if let Some(c) = cpu {
        // SAFETY: cpu_set_t is plain data; sched_setaffinity reads it.
        unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(c, &mut set);
            if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
                eprintln!(
                    "{who}: warning: cannot pin to CPU {c} ({}); running unpinned",
                    std::io::Error::last_os_error()
                );
            }
        }
    }
    st
}

/// The CPUs this process may run on (its affinity mask), ascending.
pub fn allowed_cpus() -> Vec<usize> {
    // SAFETY: cpu_set_t is plain data; sched_getaffinity writes it.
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

/// Makes the calling thread an ordinary one again (SCHED_OTHER, every allowed CPU): for helper
/// threads spawned by a real-time thread, which inherit its policy and pinning.
pub fn make_normal_thread(allowed: &[usize]) {
    let _ = set_thread_priority_and_policy(
        thread_native_id(),
        ThreadPriority::Crossplatform(ThreadPriorityValue::try_from(0u8).expect("0 is valid")),
        ThreadSchedulePolicy::Normal(thread_priority::NormalThreadSchedulePolicy::Other),
    );
    if allowed.is_empty() {
        return;
    }
    // SAFETY: cpu_set_t is plain data; sched_setaffinity reads it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for c in allowed {
            libc::CPU_SET(*c, &mut set);
        }
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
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
