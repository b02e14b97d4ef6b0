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
