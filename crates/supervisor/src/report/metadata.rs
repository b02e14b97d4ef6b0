//! What a report says about the run and the machine it ran on: schema and program version, when and
//! how it was started, the kernel and the CPUs. Read once before the run starts (never in a loop).

use serde::{Deserialize, Serialize};

/// The version of report.json's layout; raised when a field changes meaning or goes away. 3: the
/// monitor's entries of `realtime` and of the allocations are `monitor` (was `supervisor_monitor`),
/// stalls have `one_cpu` (was `one_vcpu`) with their CPU, restarts their cause.
pub const REPORT_SCHEMA_VERSION: u32 = 4;

/// The run and its machine.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RunMetadata {
    pub schema_version: u32,
    /// The program's version, with the git commit when built from a checkout.
    pub program_version: String,
    /// When the supervisor started, UTC, RFC 3339.
    pub started_utc: String,
    pub command_line: Vec<String>,
    /// `uname -r`, and whether the kernel is PREEMPT_RT.
    pub kernel_release: String,
    pub preempt_rt: bool,
    pub cpu_count: usize,
    pub cpu_model: String,
    /// cpufreq's governor of CPU 0 (None: no cpufreq, as in most VMs).
    pub cpu_governor: Option<String>,
    /// The kernel's isolated CPUs (`isolcpus`), as the kernel lists them ("" for none).
    pub isolated_cpus: String,
    /// Whether the run's shared memory was a private tmpfs that no other process could see (see
    /// `launch::isolate`); false: the system's `/dev/shm`.
    #[serde(default)]
    pub private_shared_memory: bool,
}

fn read(path: &str) -> Option<String> {
    std::fs::read_to_string(path)
        .ok()
        .map(|s| s.trim().to_string())
}

impl RunMetadata {
    /// This run, now.
    pub fn now(private_shared_memory: bool) -> RunMetadata {
        use procfs::Current;
        let build = procfs::sys::kernel::BuildInfo::current();
        RunMetadata {
            schema_version: REPORT_SCHEMA_VERSION,
            program_version: rt::VERSION.to_string(),
            started_utc: humantime::format_rfc3339_seconds(std::time::SystemTime::now())
                .to_string(),
            command_line: std::env::args().collect(),
            kernel_release: read("/proc/sys/kernel/osrelease").unwrap_or_default(),
            preempt_rt: read("/sys/kernel/realtime").as_deref() == Some("1")
                || build.is_ok_and(|b| b.preemptrt()),
            cpu_count: std::thread::available_parallelism().map_or(0, |n| n.get()),
            cpu_model: procfs::CpuInfo::current()
                .ok()
                .and_then(|c| c.model_name(0).map(|m| m.trim().to_string()))
                .unwrap_or_default(),
            cpu_governor: read("/sys/devices/system/cpu/cpu0/cpufreq/scaling_governor"),
            isolated_cpus: read("/sys/devices/system/cpu/isolated").unwrap_or_default(),
            private_shared_memory,
        }
    }

    /// What the live view's `serverInfo` says of the run: its prefix and preset, the program and the
    /// machine.
    pub fn live_info(
        &self,
        prefix: &ipc_types::RunPrefix,
        preset: robot_config::Preset,
    ) -> serde_json::Map<String, serde_json::Value> {
        let pairs = [
            ("prefix", prefix.to_string()),
            ("preset", preset.to_string()),
            ("program_version", self.program_version.clone()),
            ("started_utc", self.started_utc.clone()),
            ("kernel_release", self.kernel_release.clone()),
            ("preempt_rt", self.preempt_rt.to_string()),
            ("cpu_model", self.cpu_model.clone()),
        ];
        pairs
            .into_iter()
            .map(|(k, v)| (k.to_string(), serde_json::Value::String(v)))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_metadata_of_this_machine_is_filled() {
        let m = RunMetadata::now(false);
        assert_eq!(m.schema_version, REPORT_SCHEMA_VERSION);
        assert!(m.program_version.starts_with(env!("CARGO_PKG_VERSION")));
        assert!(
            m.started_utc.ends_with('Z') && m.started_utc.len() == 20,
            "{}",
            m.started_utc
        );
        assert!(!m.kernel_release.is_empty());
        assert!(m.cpu_count >= 1);
        assert!(!m.command_line.is_empty());
    }
}
