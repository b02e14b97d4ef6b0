//! The run report: the table printed at the end, `report.json`, one `.hlog` interval log per metric,
//! and the ring dump of the last cycles before a safe stop.

pub mod assemble;
pub(crate) mod decisions;
pub mod dump;
pub mod events;
pub mod hlog;
pub(crate) mod in_order;
pub mod metadata;
pub(crate) mod outlet;
pub(crate) mod service;
pub mod status_feed;
pub(crate) mod thread;
pub mod usage;

use ipc_types::{Loop, PerLoop};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use triggers::Warnings;

use crate::monitor::metrics::{HistogramSet, Metric, Percentiles};
use crate::monitor::observer::{ControlFigures, Counts};
use crate::monitor::stall::StallKind;
pub use crate::monitor::stall::record::{LateMs, StallRecord};
use crate::output::ReportError;
use crate::output::dir::ReportDir;

/// Real-time privileges granted to one process.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Privileges {
    pub sched_fifo: bool,
    pub memory_locked: bool,
}

#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct RealtimeReport {
    /// What each loop was granted (`plant`, `controller`, `estimator`, `monitor`).
    #[serde(flatten)]
    pub loops: PerLoop<Privileges>,
    /// Every process had SCHED_FIFO and locked memory.
    pub real_time: bool,
    /// The idle-state exit latency held through `/dev/cpu_dma_latency` during the run, us (null:
    /// not held, by configuration or for want of privilege).
    #[serde(default)]
    pub cpu_dma_latency_us: Option<u32>,
    /// What the CPU shield did (`realtime.shield`): the CPUs shielded, the tasks and IRQs moved off
    /// them and those that could not move, or why there was none.
    #[serde(default)]
    pub shield: rt::shield::ShieldReport,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct SafeStopRecord {
    pub reason: String,
    /// The process the trigger is about, if any.
    pub process: Option<String>,
    pub axis: Option<usize>,
    /// The value that crossed, and its limit. JSON has no NaN: a non-finite value is written as
    /// null and read back as NaN.
    #[serde(deserialize_with = "nan_if_null")]
    pub value: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub limit: f64,
    /// Time of the trigger after arming, s.
    pub at_s: f64,
    /// Simulated time of the data that tripped it (of the newest state, for a process trigger), s:
    /// what `simulate` reports as `would_trip.at_s` for the same scenario.
    #[serde(default)]
    pub sim_time_s: Option<f64>,
    /// Fault onset (or first missed deadline) to trigger, ms of wall-clock time (null when the onset
    /// is unknown). A stall of the machine in between adds to it; `detection_ticks` does not.
    pub detection_latency_ms: Option<f64>,
    /// Onset to trigger in executed ticks of the detecting loop: plant ticks without a fresh command
    /// for CommandDeadlineMissed, else monitor ticks since the newest fault fired (null: no fault).
    pub detection_ticks: Option<u64>,
    /// The plant's own brake: at which tick it began, and the count that tripped it (ticks without a
    /// fresh command or without the supervisor's heartbeat; 0 for other causes).
    pub plant_brake_seq: Option<u64>,
    pub plant_brake_after_ticks: u32,
    /// The newest host stall that ended within 1 s before the trigger, if any.
    pub stall_before: Option<StallRecord>,
    /// Trigger to the first state showing the plant braking, and held, ms (0: braking already).
    pub stop_latency_braking_ms: Option<f64>,
    pub stop_latency_held_ms: Option<f64>,
    pub plant_brake_cause: String,
    pub plant_final_mode: String,
    /// The CSV of the last cycles before the stop.
    pub dump: Option<String>,
}

/// The safe stop's line of the run's table: only what was measured (a detection time only where
/// the onset is known, a stop latency only where the plant was seen to brake or hold).
fn safe_stop_line(st: &SafeStopRecord) -> String {
    use rt::text::count;
    let ms = |x: f64| format!("{x:.3} ms");
    let mut parts = vec![format!(
        "SAFE STOP: {}{} at {:.3} s{}{}",
        st.reason,
        st.process
            .as_ref()
            .map(|p| format!(" ({p})"))
            .unwrap_or_default(),
        st.at_s,
        triggers::safety::Trip::value_text(st.value, st.limit),
        st.axis
            .map(|a| format!(" on axis {}", ["x", "y"][a]))
            .unwrap_or_default(),
    )];
    if let Some(d) = st.detection_latency_ms {
        let ticks = st
            .detection_ticks
            .map(|t| format!(" ({})", count(t, "tick")));
        parts.push(format!("detection {}{}", ms(d), ticks.unwrap_or_default()));
    }
    if let Some(b) = st.stop_latency_braking_ms {
        parts.push(format!("to braking {}", ms(b)));
    }
    if let Some(h) = st.stop_latency_held_ms {
        parts.push(format!("to held {}", ms(h)));
    }
    let after = (st.plant_brake_after_ticks > 0).then(|| {
        format!(
            " after {}",
            count(u64::from(st.plant_brake_after_ticks), "tick")
        )
    });
    parts.push(format!(
        "plant: {} ({}{})",
        st.plant_final_mode,
        st.plant_brake_cause,
        after.unwrap_or_default()
    ));
    parts.join("  ") + "\n"
}

/// Reads a number that serde_json wrote as null because it was not finite.
fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// Every host stall of the run.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct StallSummary {
    pub count: u64,
    pub total_ms: f64,
    pub longest_ms: f64,
    pub whole_machine: u64,
    /// Stalls of one CPU (`one_vcpu` in reports of schema 1 and 2, which counted the hypervisor's only).
    #[serde(alias = "one_vcpu")]
    pub one_cpu: u64,
    pub plant_only: u64,
    pub supervisor_only: u64,
    #[serde(default)]
    pub estimator_only: u64,
    /// Stalls an injected fault made (`stop:P@T+D`), apart from the host's above, and their total
    /// length, ms.
    #[serde(default)]
    pub injected: u64,
    #[serde(default)]
    pub injected_ms: f64,
    /// The first [`MAX_STALL_RECORDS`] stalls (the injected ones among them, marked).
    pub records: Vec<StallRecord>,
}

/// Stall records kept in the report (the counts cover them all).
pub const MAX_STALL_RECORDS: usize = 1000;

impl StallSummary {
    pub fn of(all: &[StallRecord]) -> StallSummary {
        let host: Vec<&StallRecord> = all.iter().filter(|r| r.injected.is_none()).collect();
        let n = |k: StallKind| host.iter().filter(|r| r.kind == k).count() as u64;
        // From +0.0: `Sum` of no f64 is -0.0, which printed "total -0.0 ms".
        let total = |rs: &mut dyn Iterator<Item = &StallRecord>| {
            rs.map(|r| r.length_ms).fold(0.0, |a, b| a + b)
        };
        StallSummary {
            count: host.len() as u64,
            total_ms: total(&mut host.iter().copied()),
            longest_ms: host.iter().map(|r| r.length_ms).fold(0.0, f64::max),
            injected: (all.len() - host.len()) as u64,
            injected_ms: total(&mut all.iter().filter(|r| r.injected.is_some())),
            whole_machine: n(StallKind::WholeMachine),
            one_cpu: n(StallKind::OneCpu),
            plant_only: n(StallKind::PlantOnly),
            supervisor_only: n(StallKind::SupervisorOnly),
            estimator_only: n(StallKind::EstimatorOnly),
            records: all.iter().take(MAX_STALL_RECORDS).cloned().collect(),
        }
    }
}

/// How the run kept time.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct TimingReport {
    /// `timing.overrun`: "pause" or "catch-up".
    pub overrun: String,
    /// Simulated time of the newest state, s, over the armed wall-clock time, s: below 1 by the
    /// stalls under `pause`.
    pub sim_time_s: f64,
    pub real_time_factor: f64,
    /// The supervisor monitor's executed ticks times its period against the plant's (the share of
    /// the plant's time the watcher of every deadline ran; a stall of their CPU or of the machine
    /// pauses both).
    #[serde(default = "one", alias = "monitor_duty_cycle")]
    pub monitor_real_time_factor: f64,
    /// The lowest real-time factor of the plant (its executed ticks against the monitor's, on the same
    /// CPU: a stall of that CPU or of the machine pauses both), and of the monitor (against the
    /// plant's), over one window of `safety.real_time_window_ms` (1: no full window).
    #[serde(default = "one")]
    pub worst_real_time_factor: f64,
    #[serde(default = "one", alias = "worst_monitor_duty_cycle")]
    pub worst_monitor_real_time_factor: f64,
    /// The CPU each loop was pinned to (null: not pinned).
    pub cpu: PerLoop<Option<usize>>,
    /// The plant period, us.
    #[serde(default)]
    pub period_us: f64,
    /// Where each loop wakes after the plant's tick, us.
    #[serde(default)]
    pub phase_us: LoopPhases,
}

/// Each periodic loop's offset after the plant's tick on the run's deadline grid, us: the plant's
/// measured (its newest tick's distance from the grid, 0 when on it), the others as configured
/// (`timing.monitor_phase`, `timing.estimator_phase`).
fn one() -> f64 {
    1.0
}

/// Each periodic loop's phase, us (null: not one of the periodic loops, or not measured).
pub type LoopPhases = PerLoop<Option<f64>>;

fn estimator_name() -> String {
    ipc_types::Process::Estimator.name().to_string()
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct RestartRecord {
    /// The process restarted (its row of the process table marks it Restart; reports before it was
    /// named knew only the estimator's).
    #[serde(default = "estimator_name")]
    pub process: String,
    /// When it was seen dead, s after arming, and how long it was degraded: until the new process's
    /// first output (the estimator's: how long the controller ran on its last profile; null: never
    /// came).
    pub died_at_s: f64,
    pub degraded_s: Option<f64>,
    /// Who ended it (`killed-as-hung`, `killed-by-fault`, `signal-from-outside`, `ended-...`,
    /// `failed`, `exited`: `exits::ExitCause::kind`), and in words.
    #[serde(default)]
    pub cause: String,
    #[serde(default)]
    pub why: String,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct FaultRecord {
    pub at_s: f64,
    pub kind: String,
    pub target: Option<String>,
    /// For a steal: the CPU taken.
    #[serde(default)]
    pub cpu: Option<usize>,
    /// For a stop: continued after this long, s; for a steal: how long the CPU was taken.
    pub for_s: Option<f64>,
    /// Whether it fired before the run ended.
    pub fired: bool,
}

/// Everything the run reports.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct RunReport {
    /// What run.mcap holds (None: `--no-record`, or the recording failed).
    #[serde(default)]
    pub recording: Option<crate::record::RecordingReport>,
    /// The run and its machine (schema version first: see `metadata::REPORT_SCHEMA_VERSION`; absent,
    /// so defaulted, in reports of schema 1).
    #[serde(default)]
    pub metadata: crate::report::metadata::RunMetadata,
    pub prefix: String,
    /// The run's id: the prefix and the run's random nonce (its iceoryx2 names).
    #[serde(default)]
    pub run_id: String,
    pub preset: String,
    pub requested_duration_s: f64,
    /// From arming to the end of monitoring, s.
    pub armed_duration_s: f64,
    /// "completed", "interrupted" (Ctrl-C, an ordered stop), "safe-stop", "internal-error" (an
    /// error of the supervisor's own ended the run after arming: exit 1), or "never-armed" (an
    /// ordered stop during start-up: every process stopped before the run armed, nothing ran).
    pub outcome: String,
    pub exit_code: u8,
    /// The error that ended the run after arming, with `internal-error`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub internal_error: Option<String>,
    pub realtime: RealtimeReport,
    pub timing: TimingReport,
    pub metrics: BTreeMap<String, Percentiles>,
    pub stalls: StallSummary,
    pub counts: Counts,
    pub control: ControlFigures,
    pub warnings: Warnings,
    /// Heap allocations by our code in the 1 kHz loops, per loop (must be 0).
    pub hot_loop_allocations: PerLoop<u64>,
    /// Heap allocations inside iceoryx2 0.10 calls in those loops (one per sample sent).
    pub ipc_allocations: PerLoop<u64>,
    pub safe_stop: Option<SafeStopRecord>,
    /// The processes that were still running when the shutdown's wait (3 s) ran out, and were
    /// killed (SIGKILL): the run ended, but not in order. Exit code 4 unless a safe stop (3).
    #[serde(default)]
    pub forced_stop: Vec<String>,
    /// The restarts of every process its row marks Restart (the estimator's and the bridge's: the key
    /// keeps the name it had when the estimator was the only one).
    pub estimator_restarts: Vec<RestartRecord>,
    /// Restarts that could not be started (fork or exec failed: no descriptor left, say); each was
    /// tried again after a back-off, within the restart budget.
    #[serde(default)]
    pub restart_failures: u32,
    /// The processes whose restart budget was spent and that the run went on without (their row
    /// says so: the bridge).
    #[serde(default)]
    pub given_up: Vec<String>,
    pub faults_injected: Vec<FaultRecord>,
    pub files: Vec<String>,
}

/// Percentiles of every metric of a set.
pub fn percentiles(set: &HistogramSet) -> BTreeMap<String, Percentiles> {
    Metric::ALL
        .iter()
        .map(|m| (m.name().to_string(), Percentiles::of(set.get(*m))))
        .collect()
}

fn us(ns: u64) -> String {
    format!("{:.1}", ns as f64 / 1000.0)
}

impl RunReport {
    /// The table printed at the end of a run.
    pub fn table(&self) -> String {
        let mut s = self.table_metrics();
        s += &self.table_counts();
        s += &self.table_events();
        s
    }

    /// The run's first line and the latency/jitter table.
    fn table_metrics(&self) -> String {
        let mut s = String::new();
        s += &format!(
            "\nrun {} (preset {}): {} after {:.2} s armed (real-time factor {:.3}, lowest {:.2} over a \
             window; monitor's {:.3}, lowest {:.2}), exit {}; {}; {}\n",
            self.prefix,
            self.preset,
            self.outcome,
            self.armed_duration_s,
            self.timing.real_time_factor,
            self.timing.worst_real_time_factor,
            self.timing.monitor_real_time_factor,
            self.timing.worst_monitor_real_time_factor,
            self.exit_code,
            if self.realtime.real_time {
                "real-time (SCHED_FIFO and locked memory in every process)"
            } else {
                "NOT real-time (SCHED_FIFO or mlockall refused somewhere; figures are best effort)"
            },
            match self.realtime.cpu_dma_latency_us {
                Some(us) => format!("cpu_dma_latency held at {us} us"),
                None => "cpu_dma_latency not held".to_string(),
            }
        );
        s += &format!("{}\n", self.realtime.shield.line());
        let header = [
            "metric (us)",
            "count",
            "min",
            "p50",
            "p90",
            "p99",
            "p99.9",
            "p99.99",
            "max",
        ];
        s += &rt::table::render(
            header,
            self.metrics.iter().map(|(name, p)| {
                let ns = [
                    p.min_ns,
                    p.p50_ns,
                    p.p90_ns,
                    p.p99_ns,
                    p.p99_9_ns,
                    p.p99_99_ns,
                    p.max_ns,
                ];
                [name.clone(), p.count.to_string()]
                    .into_iter()
                    .chain(ns.map(us))
            }),
        );
        s
    }

    /// Counts, stalls, closed-loop figures, warnings and allocations.
    fn table_counts(&self) -> String {
        self.table_telemetry() + &self.table_stalls_and_loops() + &self.table_control()
    }

    /// The counts of the telemetry: messages, misses, overruns, losses.
    fn table_telemetry(&self) -> String {
        let mut s = String::new();
        let c = &self.counts;
        s += &format!(
            "states {}  commands {}  profiles {}  missed commands {} (longest streak {})  plant overruns {}  late commands {}\n",
            c.states_received,
            c.commands_received,
            c.profiles_received,
            c.missed_commands,
            c.max_miss_streak,
            c.plant_overruns,
            c.late_commands
        );
        s += &format!(
            "lost telemetry: states {}  commands {}  profiles {}  estimator samples {}  version mismatches {}\n",
            c.lost_states,
            c.lost_commands,
            c.lost_profiles,
            c.estimator_lost_samples,
            c.version_mismatches
        );
        s
    }

    /// Host stalls by kind, and where and when each loop ran.
    fn table_stalls_and_loops(&self) -> String {
        let mut s = String::new();
        let st = &self.stalls;
        s += &format!(
            "host stalls: {} (total {:.1} ms, longest {:.1} ms; whole machine {}, one CPU {}, plant only {}, supervisor only {}, estimator only {})  overrun policy {}, real-time factor {:.4}\n",
            st.count,
            st.total_ms.max(0.0),
            st.longest_ms.max(0.0),
            st.whole_machine,
            st.one_cpu,
            st.plant_only,
            st.supervisor_only,
            st.estimator_only,
            self.timing.overrun,
            self.timing.real_time_factor
        );
        let t = &self.timing;
        let cpus: Vec<String> = t
            .cpu
            .iter()
            .map(|(l, c)| format!("{} {}", l.name(), c.map_or("any".into(), |c| c.to_string())))
            .collect();
        let phases: Vec<String> = (Loop::ALL.into_iter())
            .filter(|l| robot_config::processes::on_its_own_clock(*l))
            .map(|l| {
                let p = t.phase_us[l].map_or("-".to_string(), |p| format!("{p:.0}"));
                format!("{} {p} us", l.name())
            })
            .collect();
        s += &format!(
            "loops: period {} us; CPU {}; phase after the plant's tick: {}\n",
            t.period_us,
            cpus.join(" "),
            phases.join(", ")
        );
        s
    }

    /// The closed-loop figures, warnings and allocations.
    fn table_control(&self) -> String {
        let mut s = String::new();
        let k = &self.control;
        s += &format!(
            "control: e_r max after 2 s [{:.3}, {:.3}] mm  W max [{:.3}, {:.3}]  k_hat [{:.3}, {:.3}]  d_hat [{:.3}, {:.3}]  sim time {:.2} s\n",
            k.e_r_max_after_2s_mm[0],
            k.e_r_max_after_2s_mm[1],
            k.adaptive_gain_max[0],
            k.adaptive_gain_max[1],
            k.stiffness_estimate[0],
            k.stiffness_estimate[1],
            k.damping_estimate[0],
            k.damping_estimate[1],
            k.sim_time_s
        );
        s += &format!(
            "drive: max |tau| {:.2} N m; at the torque limit: motor 1 {:.3} s, motor 2 {:.3} s\n",
            k.max_abs_torque, k.saturated_s[0], k.saturated_s[1]
        );
        let w = &self.warnings;
        s += &format!(
            "warnings: TDE error {} (worst 10 ms mean {:.3} m/s^2)  adaptive gain {} (worst W {:.3})  drive saturated {}  missed-command rate {} (worst {:.1} %)\n",
            w.tde_error_warnings,
            w.worst_tde_error_mean,
            w.adaptive_gain_warnings,
            w.worst_adaptive_gain,
            w.drive_saturation_warnings,
            w.missed_rate_warnings,
            w.worst_missed_rate * 100.0
        );
        let ours: Vec<String> = (self.hot_loop_allocations.iter())
            .map(|(l, n)| format!("{} {n}", l.name()))
            .collect();
        let ipc: Vec<String> = self.ipc_allocations.values().map(u64::to_string).collect();
        s += &format!(
            "hot-loop allocations (ours): {}; inside iceoryx2: {}\n",
            ours.join("  "),
            ipc.join(" ")
        );
        s
    }

    /// Restarts and the safe stop.
    fn table_events(&self) -> String {
        let mut s = String::new();
        for r in &self.estimator_restarts {
            s += &format!(
                "{} restarted: died at {:.3} s ({}), degraded for {}\n",
                r.process,
                r.died_at_s,
                r.why,
                r.degraded_s
                    .map(|d| format!("{d:.3} s"))
                    .unwrap_or_else(|| "the rest of the run".into())
            );
        }
        if !self.forced_stop.is_empty() {
            s += &format!(
                "FORCED STOP: {} did not end within {:.0} s of the shutdown and {} killed (SIGKILL)\n",
                self.forced_stop.join(", "),
                crate::monitor::phase::SHUTDOWN_KILL_AFTER_NS as f64 / 1e9,
                if self.forced_stop.len() == 1 {
                    "was"
                } else {
                    "were"
                }
            );
        }
        if let Some(st) = &self.safe_stop {
            s += &safe_stop_line(st);
            if let Some(r) = &st.stall_before {
                s += &format!(
                    "  a host stall preceded it: {:.1} ms at {:.3} s, {}\n",
                    r.length_ms,
                    r.at_s,
                    r.kind.describe()
                );
            }
        }
        s
    }

    pub fn write_json(&self, dir: &ReportDir) -> Result<(), ReportError> {
        let text =
            serde_json::to_string_pretty(self).map_err(ReportError::encode("report.json"))?;
        dir.write("report.json", text.as_bytes())
    }
}

#[cfg(test)]
mod schema_tests {
    use super::*;

    #[test]
    fn a_non_finite_trigger_value_round_trips_through_json() {
        let r = SafeStopRecord {
            reason: "NonFiniteValue".into(),
            process: Some("controller".into()),
            axis: None,
            value: f64::NAN,
            limit: 0.0,
            at_s: 2.0,
            sim_time_s: Some(2.5),
            detection_latency_ms: None,
            detection_ticks: None,
            plant_brake_seq: None,
            plant_brake_after_ticks: 0,
            stall_before: None,
            stop_latency_braking_ms: None,
            stop_latency_held_ms: None,
            plant_brake_cause: "InvalidCommand".into(),
            plant_final_mode: "Held".into(),
            dump: None,
        };
        let text = serde_json::to_string(&r).unwrap();
        assert!(text.contains("\"value\":null"), "{text}");
        let back: SafeStopRecord = serde_json::from_str(&text).unwrap();
        assert!(back.value.is_nan());
        assert_eq!(back.limit, 0.0);
    }
}

#[cfg(test)]
mod line_tests {
    use super::*;

    fn stop(reason: &str, value: f64, limit: f64) -> SafeStopRecord {
        SafeStopRecord {
            reason: reason.into(),
            process: None,
            axis: None,
            value,
            limit,
            at_s: 2.154,
            sim_time_s: None,
            detection_latency_ms: None,
            detection_ticks: None,
            plant_brake_seq: None,
            plant_brake_after_ticks: 0,
            stall_before: None,
            stop_latency_braking_ms: Some(1.0),
            stop_latency_held_ms: None,
            plant_brake_cause: "Commanded".into(),
            plant_final_mode: "Held".into(),
            dump: None,
        }
    }

    /// The safe stop's line says only what was measured: no "value 0, limit 0" for a death, no
    /// limit for a NaN, no detection without an onset, and "1 tick", not "1 ticks".
    #[test]
    fn a_safe_stop_line_says_only_what_was_measured() {
        let died = safe_stop_line(&stop("ControllerDied", 0.0, 0.0));
        assert!(!died.contains("value") && !died.contains("n/a"), "{died}");
        assert!(
            !died.contains("detection") && !died.contains("to held"),
            "{died}"
        );
        assert!(died.contains("to braking 1.000 ms"), "{died}");
        let nan = safe_stop_line(&stop("NonFiniteValue", f64::NAN, 0.0));
        assert!(
            nan.contains("(value NaN)") && !nan.contains("limit"),
            "{nan}"
        );
        let mut late = stop("CommandDeadlineMissed", 0.0, 0.0);
        (late.detection_latency_ms, late.detection_ticks) = (Some(1.0), Some(1));
        late.plant_brake_after_ticks = 1;
        let late = safe_stop_line(&late);
        assert!(late.contains("detection 1.000 ms (1 tick)"), "{late}");
        assert!(late.contains("(Commanded after 1 tick)"), "{late}");
    }

    #[test]
    fn no_stalls_total_zero_not_minus_zero() {
        let s = StallSummary::of(&[]);
        assert!(s.total_ms == 0.0 && s.total_ms.is_sign_positive());
    }
}
