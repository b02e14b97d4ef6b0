//! What the supervisor learns from the telemetry, pure: every histogram, the counts, the closed-loop
//! figures, the data triggers, the plant's braking times, and the ring of the last cycles.
//! Allocation-free after construction.

use ipc_types::{ControlCommand, DriveMode, ImpedanceProfile, PlantState, Process};
use robot_config::Config;
use serde::{Deserialize, Serialize};

use crate::monitor::metrics::{HistogramSet, Metric};
use triggers::{SafetyMonitor, Trip};

pub use report_format::Counts;

/// Closed-loop figures from the commands and profiles.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct ControlFigures {
    /// max |e_r| per axis after 2 s of simulated time, mm.
    pub e_r_max_after_2s_mm: [f64; 2],
    pub adaptive_gain_max: [f64; 2],
    pub stiffness_estimate: [f64; 2],
    pub damping_estimate: [f64; 2],
    /// Simulated time of the newest state, s.
    pub sim_time_s: f64,
    /// Largest |tau| applied, N m.
    pub max_abs_torque: f64,
    /// Time each motor spent at its torque limit (the plant's count), s.
    #[serde(default)]
    pub saturated_s: [f64; 2],
}

/// One cycle of the ring dump.
#[derive(Clone, Copy, Debug)]
pub struct Cycle {
    pub state: PlantState,
    pub command: Option<ControlCommand>,
}

/// Fixed-size ring of the last cycles.
pub struct Ring {
    buf: Vec<Cycle>,
    next: usize,
    len: usize,
    /// States still taken before the ring freezes (None: never freezes).
    remaining: Option<u32>,
    /// The newest state's seq when the ring was told to freeze (the trigger's cycle).
    trigger_seq: Option<u64>,
}

impl Ring {
    pub fn new(n: usize) -> Self {
        Ring {
            buf: vec![
                Cycle {
                    state: PlantState::new(),
                    command: None
                };
                n.max(1)
            ],
            next: 0,
            len: 0,
            remaining: None,
            trigger_seq: None,
        }
    }
    /// Marks the newest cycle as the trigger's, keeps `n` more states, then stops recording: however
    /// long the stop takes, the cycles before the trigger stay in the ring.
    pub fn freeze_after(&mut self, n: u32) {
        if self.remaining.is_none() {
            self.trigger_seq = self.last().map(|c| c.state.seq);
        }
        self.remaining.get_or_insert(n);
    }
    /// The seq of the trigger's cycle, once frozen.
    pub fn trigger_seq(&self) -> Option<u64> {
        self.trigger_seq
    }
    fn push_state(&mut self, s: PlantState) {
        match &mut self.remaining {
            Some(0) => return,
            Some(n) => *n -= 1,
            None => {}
        }
        self.buf[self.next] = Cycle {
            state: s,
            command: None,
        };
        self.next = (self.next + 1) % self.buf.len();
        self.len = (self.len + 1).min(self.buf.len());
    }
    fn attach_command(&mut self, c: ControlCommand) {
        // Commands answer one of the newest states: search back a few entries.
        for back in 1..=self.len.min(8) {
            let i = (self.next + self.buf.len() - back) % self.buf.len();
            if self.buf[i].state.seq == c.seq {
                self.buf[i].command = Some(c);
                return;
            }
        }
    }
    /// The newest cycle.
    pub fn last(&self) -> Option<&Cycle> {
        (self.len > 0).then(|| &self.buf[(self.next + self.buf.len() - 1) % self.buf.len()])
    }
    /// Oldest first.
    pub fn iter(&self) -> impl Iterator<Item = &Cycle> {
        let start = (self.next + self.buf.len() - self.len) % self.buf.len();
        (0..self.len).map(move |k| &self.buf[(start + k) % self.buf.len()])
    }
}

/// The telemetry observer.
pub struct Observer {
    pub total: HistogramSet,
    pub interval: Box<HistogramSet>,
    pub counts: Counts,
    pub control: ControlFigures,
    pub safety: SafetyMonitor,
    pub ring: Ring,
    /// (seq, next deadline, simulated time) of recent states, by seq modulo the length (to compute
    /// command slack).
    ticks: [(u64, u64, f64); 64],
    pub last_state: Option<PlantState>,
    last_command_published: Option<u64>,
    last_profile: Option<ImpedanceProfile>,
    /// First state showing the drive braking / held, monotonic ns of its wake.
    pub braking_ns: Option<u64>,
    pub held_ns: Option<u64>,
    pub plant_mode: u8,
    pub plant_brake_cause: u8,
    /// Worst wake latency in the current status window, ns.
    pub window_worst_wake_ns: u64,
    pub window_states: u64,
    period_s: f64,
}

impl Observer {
    pub fn new(cfg: &Config) -> Self {
        Observer {
            total: HistogramSet::new(),
            interval: Box::new(HistogramSet::new()),
            counts: Counts::default(),
            control: ControlFigures::default(),
            safety: SafetyMonitor::new(cfg),
            ring: Ring::new(cfg.safety.dump_cycles as usize),
            ticks: [(u64::MAX, 0, 0.0); 64],
            last_state: None,
            last_command_published: None,
            last_profile: None,
            braking_ns: None,
            held_ns: None,
            plant_mode: DriveMode::Running.wire(),
            plant_brake_cause: 0,
            window_worst_wake_ns: 0,
            window_states: 0,
            period_s: cfg.timing.period_s(),
        }
    }

    pub fn record(&mut self, m: Metric, ns: u64) {
        self.total.record(m, ns);
        self.interval.record(m, ns);
    }

    pub fn on_state(&mut self, s: &PlantState) -> Option<Trip> {
        self.counts.states_received += 1;
        if let Some(prev) = self.last_state {
            self.counts.lost_states += s.published.saturating_sub(prev.published + 1);
            if s.published == prev.published + 1 {
                self.record(Metric::PlantPeriod, s.wake_ns.saturating_sub(prev.wake_ns));
            }
        }
        // The state of seq 0 is published at arming, not at a tick.
        if s.seq > 0 {
            let lat = s.wake_ns.saturating_sub(s.tick_ns);
            self.record(Metric::PlantWakeLatency, lat);
            self.record(Metric::PlantCompute, s.publish_ns.saturating_sub(s.wake_ns));
            self.window_worst_wake_ns = self.window_worst_wake_ns.max(lat);
        }
        self.window_states += 1;
        self.ticks[(s.seq % 64) as usize] = (s.seq, s.next_tick_ns, s.t);
        self.counts.missed_commands = s.missed_commands;
        self.counts.max_miss_streak = s.max_miss_streak;
        self.counts.plant_overruns = s.overruns;
        self.counts.plant_stalls = s.stalls as u64;
        self.plant_mode = s.mode;
        self.plant_brake_cause = s.brake_cause;
        if s.mode != DriveMode::Running.wire() {
            self.braking_ns.get_or_insert(s.wake_ns);
        }
        if s.mode == DriveMode::Held.wire() {
            self.held_ns.get_or_insert(s.wake_ns);
        }
        self.control.sim_time_s = s.t;
        self.control.saturated_s = s.saturated_ticks.map(|n| n as f64 * self.period_s);
        for t in s.tau {
            if t.is_finite() {
                self.control.max_abs_torque = self.control.max_abs_torque.max(t.abs());
            }
        }
        self.last_state = Some(*s);
        self.ring.push_state(*s);
        self.safety.on_state(s)
    }

    pub fn on_command(&mut self, c: &ControlCommand) -> Option<Trip> {
        self.counts.commands_received += 1;
        if let Some(prev) = self.last_command_published {
            self.counts.lost_commands += c.published.saturating_sub(prev + 1);
        }
        self.last_command_published = Some(c.published);
        self.record(
            Metric::ControllerReaction,
            c.wake_ns.saturating_sub(c.state_publish_ns),
        );
        self.record(
            Metric::ControllerCompute,
            c.publish_ns.saturating_sub(c.wake_ns),
        );
        self.record(
            Metric::SenseToCommand,
            c.publish_ns.saturating_sub(c.state_wake_ns),
        );
        let (seq, next_tick, answered_t) = self.ticks[(c.seq % 64) as usize];
        let known = seq == c.seq;
        if known {
            if c.publish_ns <= next_tick {
                self.record(Metric::CommandSlack, next_tick - c.publish_ns);
            } else {
                self.counts.late_commands += 1;
            }
        }
        self.ring.attach_command(*c);
        let t = self.last_state.map(|s| s.t).unwrap_or(0.0);
        if t >= 2.0 {
            for i in 0..2 {
                let e = c.admittance_error[i].abs() * 1e3;
                if e.is_finite() {
                    self.control.e_r_max_after_2s_mm[i] =
                        self.control.e_r_max_after_2s_mm[i].max(e);
                }
            }
        }
        for i in 0..2 {
            if c.adaptive_gain[i].is_finite() {
                self.control.adaptive_gain_max[i] =
                    self.control.adaptive_gain_max[i].max(c.adaptive_gain[i]);
            }
        }
        // The answered state's simulated time arms the TDE trigger.
        self.safety
            .on_command(c, if known { answered_t } else { t })
    }

    pub fn on_profile(&mut self, p: &ImpedanceProfile) -> Option<Trip> {
        self.counts.profiles_received += 1;
        if let Some(prev) = self.last_profile
            && p.seq > prev.seq
        {
            self.counts.lost_profiles += p.seq - prev.seq - 1;
            // Profiles of the estimator's stand-by (before its clock runs) carry no tick.
            if prev.tick_ns != 0 && p.tick_ns != 0 {
                self.record(
                    Metric::EstimatorPeriod,
                    p.wake_ns.saturating_sub(prev.wake_ns),
                );
            }
        }
        if p.tick_ns != 0 {
            self.record(
                Metric::EstimatorWakeLatency,
                p.wake_ns.saturating_sub(p.tick_ns),
            );
        }
        self.counts.estimator_lost_samples = p.lost_samples;
        self.control.stiffness_estimate = p.stiffness_estimate;
        self.control.damping_estimate = p.damping_estimate;
        self.last_profile = Some(*p);
        if !p.is_usable() {
            return Some(
                Trip::of(
                    triggers::StopReason::NonFiniteValue,
                    robot_config::Process::Estimator,
                )
                .values(f64::NAN, 0.0),
            );
        }
        None
    }

    /// `p` was restarted: a restarted estimator counts its profiles from 0 again.
    pub fn restarted(&mut self, p: Process) {
        if p == Process::Estimator {
            self.last_profile = None;
        }
    }

    /// Starts a new status window (once a second).
    pub fn take_window(&mut self) -> (u64, u64) {
        let w = (self.window_states, self.window_worst_wake_ns);
        self.window_states = 0;
        self.window_worst_wake_ns = 0;
        w
    }
}
