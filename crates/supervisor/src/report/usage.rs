//! What each process of the run costs the machine, once a second, for the status message and
//! `top`: its CPU time over the last second (`/proc/<pid>/stat`, user and system time of every
//! thread) and its resident memory (`/proc/<pid>/statm`), read with the procfs crate by the report
//! thread, never on a loop.
//! A pid is the monitor's own child (not yet reaped, so not reused by another process) or the
//! supervisor itself; a file that does not read or parse leaves that process out.

use std::collections::BTreeMap;

use ipc_types::{PerProcess, Process};
use report_format::ProcessUsage;

/// A process's CPU time (utime + stime, clock ticks) and resident pages, from /proc.
fn read(pid: i32) -> Option<(u64, u64)> {
    let p = procfs::process::Process::new(pid).ok()?;
    let stat = p.stat().ok()?;
    Some((stat.utime + stat.stime, p.statm().ok()?.resident))
}

/// The samples of the processes, one per status second.
pub(crate) struct Usage {
    /// Per process name: its pid, CPU ticks and the instant they were read, ns.
    last: BTreeMap<&'static str, (i32, u64, u64)>,
    ticks_per_s: f64,
    page_mib: f64,
}

impl Usage {
    pub(crate) fn new() -> Usage {
        Usage {
            last: BTreeMap::new(),
            ticks_per_s: procfs::ticks_per_second().max(1) as f64,
            page_mib: procfs::page_size() as f64 / (1024.0 * 1024.0),
        }
    }

    /// The usage at `now_ns` of the children of `pids` (0: not running) and of the supervisor. A
    /// process first seen (or with a new pid) shows 0 % until its next second.
    pub(crate) fn sample(
        &mut self,
        now_ns: u64,
        pids: &PerProcess<i32>,
    ) -> BTreeMap<String, ProcessUsage> {
        let own = std::process::id() as i32;
        let running = (Process::ALL.into_iter())
            .map(|p| (p.name(), pids[p]))
            .chain([("supervisor", own)])
            .filter(|(_, pid)| *pid > 0);
        let mut out = BTreeMap::new();
        let mut seen = BTreeMap::new();
        for (name, pid) in running {
            let Some((ticks, pages)) = read(pid) else {
                continue;
            };
            let cpu_percent = match self.last.get(name) {
                Some((p, t0, at0)) if *p == pid && now_ns > *at0 => {
                    let cpu_s = ticks.saturating_sub(*t0) as f64 / self.ticks_per_s;
                    (cpu_s / ((now_ns - at0) as f64 * 1e-9) * 1e3).round() / 10.0
                }
                _ => 0.0,
            };
            seen.insert(name, (pid, ticks, now_ns));
            let rss_mib = (pages as f64 * self.page_mib * 10.0).round() / 10.0;
            let usage = ProcessUsage {
                pid,
                cpu_percent,
                rss_mib,
            };
            out.insert(name.to_string(), usage);
        }
        self.last = seen;
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_supervisor_itself_is_sampled_and_its_cpu_counted_from_its_second_sample() {
        let mut u = Usage::new();
        let none = PerProcess::from_fn(|_| 0);
        let first = u.sample(rt::clock::monotonic_ns(), &none);
        assert_eq!(first.len(), 1, "{first:?}");
        let me = &first["supervisor"];
        assert_eq!(me.pid, std::process::id() as i32);
        assert_eq!(me.cpu_percent, 0.0);
        assert!(me.rss_mib > 0.0, "{me:?}");
        // Spin for 200 ms of CPU time: the next sample sees it.
        let t0 = std::time::Instant::now();
        while t0.elapsed() < std::time::Duration::from_millis(200) {
            std::hint::black_box(0u64);
        }
        let next = u.sample(rt::clock::monotonic_ns(), &none);
        let cpu = next["supervisor"].cpu_percent;
        assert!(cpu > 10.0 && cpu <= 100.0 * 64.0, "{cpu} %");
        // A pid that is not a process is left out.
        let gone = PerProcess::from_fn(|p| if p == Process::Plant { i32::MAX } else { 0 });
        assert!(
            !u.sample(rt::clock::monotonic_ns(), &gone)
                .contains_key("plant")
        );
    }
}
