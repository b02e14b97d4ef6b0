//! The safety triggers on the data, pure: TDE error saturated, adaptive gain saturated,
//! no fresh command, non-finite values, warnings at the lower levels. Process faults (exit, hang) are
//! decided in the monitor, which owns the children.

use ipc_types::{ControlCommand, PlantState};
use robot_config::Config;
use robot_config::units::ms_to_ticks;

use crate::{CommandRate, StopReason, WindowedMean};

/// A trigger that fired, with the values that tripped it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Trip {
    pub reason: StopReason,
    /// The axis (0 = x, 1 = y), when the trigger is per axis.
    pub axis: Option<usize>,
    /// The process, when the trigger is about one.
    pub process: Option<robot_config::Process>,
    /// The value that crossed, and its limit.
    pub value: f64,
    pub limit: f64,
    /// The simulated time of the data that tripped it, s (None: not a data trigger).
    pub sim_time_s: Option<f64>,
}

impl Trip {
    /// The reason's name in the report (`PlantDied`: see [`StopReason::name`]).
    pub fn reason_name(&self) -> String {
        self.reason.name(self.process)
    }

    /// `" (value V, limit L)"` for a trigger that measures (a limit crossed), to 4 significant
    /// digits; `" (value NaN)"` for a value that is not finite (it has no limit); empty for a
    /// trigger that measures nothing (a death, a hang: both are 0).
    pub fn value_text(value: f64, limit: f64) -> String {
        if value == 0.0 && limit == 0.0 {
            return String::new();
        }
        if !value.is_finite() && limit == 0.0 {
            return format!(" (value {value})");
        }
        let sig = |x: f64| {
            let digits = if x == 0.0 || !x.is_finite() {
                3
            } else {
                (3 - x.abs().log10().floor() as i32).clamp(0, 9) as usize
            };
            format!("{x:.digits$}")
        };
        format!(" (value {}, limit {})", sig(value), sig(limit))
    }
    pub fn new(reason: StopReason) -> Trip {
        Trip {
            reason,
            axis: None,
            process: None,
            value: 0.0,
            limit: 0.0,
            sim_time_s: None,
        }
    }
    pub fn of(reason: StopReason, process: robot_config::Process) -> Trip {
        Trip {
            process: Some(process),
            ..Trip::new(reason)
        }
    }
    pub fn values(self, value: f64, limit: f64) -> Trip {
        Trip {
            value,
            limit,
            ..self
        }
    }
    pub fn on_axis(self, axis: usize) -> Trip {
        Trip {
            axis: Some(axis),
            ..self
        }
    }
    pub fn at_sim_time(self, t: f64) -> Trip {
        Trip {
            sim_time_s: Some(t),
            ..self
        }
    }
}

/// The plant braked by itself (invalid command, lost heartbeat, command timeout, out of the
/// workspace) while the run was running: `brake_cause` is the state's `BrakeCause` on the wire.
pub fn plant_braked_on_its_own(brake_cause: u8, sim_time_s: f64) -> Option<Trip> {
    (brake_cause != ipc_types::BrakeCause::None.wire()).then(|| {
        Trip::of(
            StopReason::PlantBrakedOnItsOwn,
            robot_config::Process::Plant,
        )
        .values(f64::from(brake_cause), 0.0)
        .at_sim_time(sim_time_s)
    })
}

/// Warnings seen (counts, and the worst values).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Warnings {
    pub tde_error_warnings: u64,
    pub adaptive_gain_warnings: u64,
    pub worst_tde_error_mean: f64,
    pub worst_adaptive_gain: f64,
    /// Warnings and missed-command streaks not forwarded as events (the queue was full).
    #[serde(default)]
    pub notices_dropped: u64,
    /// Times a motor stayed at its torque limit longer than `safety.saturation_warning_ms`.
    #[serde(default)]
    pub drive_saturation_warnings: u64,
    /// Times the missed-command rate rose above `safety.missed_rate_warning`.
    #[serde(default)]
    pub missed_rate_warnings: u64,
    /// The highest missed-command rate of a full window (0 to 1).
    #[serde(default)]
    pub worst_missed_rate: f64,
}

/// A missed-command streak at least this long, ns of plant ticks, is a notice when it ends (shorter
/// ones happen on any late wake-up of the controller and are only counted): 3 ticks at 1 kHz, 30 at
/// 10 kHz.
pub const MISS_STREAK_NOTICE_NS: u64 = 3_000_000;

/// Something the triggers saw that is worth a line as it happens, not a stop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Notice {
    /// The causal 10 ms mean of |eps| on `axis` rose above its warning `level`.
    TdeErrorWarning { axis: usize, value: f64, level: f64 },
    /// The adaptive gain W on `axis` rose above its warning `level`.
    AdaptiveGainWarning { axis: usize, value: f64, level: f64 },
    /// The plant ran `ticks` ticks in a row on a stale command, then got a fresh one at its
    /// simulated time `ended_sim_s`, s (the state that says so; the monitor may read it later).
    MissedCommandStreak { ticks: u32, ended_sim_s: f64 },
    /// Motor `motor` (0 = motor 1) has been at its torque limit for `ticks` plant ticks
    /// (`safety.saturation_warning_ms` or more): the drive cannot give what the controller asks.
    DriveSaturated { motor: usize, ticks: u32 },
    /// The share of periods the plant ran on a stale command over `safety.missed_rate_window_ms`
    /// rose above its warning `level`.
    MissedRateWarning { rate: f64, level: f64 },
}

/// Notices not yet taken, at most this many (the monitor takes them every tick; more are counted).
const NOTICES_KEPT: usize = 8;

/// The data triggers.
#[derive(Clone, Debug)]
pub struct SafetyMonitor {
    tde_limit: f64,
    tde_warning: f64,
    arm_after_s: f64,
    gain_limit: f64,
    gain_warning: f64,
    timeout_ticks: u32,
    tde_mean: [WindowedMean; 2],
    tde_warned: [bool; 2],
    gain_warned: [bool; 2],
    saturation_ticks: u32,
    saturation_warned: [bool; 2],
    command_rate: CommandRate,
    missed_rate_limit: f64,
    missed_rate_warning: f64,
    missed_rate_warned: bool,
    /// The miss streak of the newest state, and the one worth a notice, plant ticks.
    miss_streak: u32,
    notice_streak: u32,
    notices: [Option<Notice>; NOTICES_KEPT],
    pub warnings: Warnings,
}

impl SafetyMonitor {
    pub fn new(cfg: &Config) -> Self {
        let s = &cfg.safety;
        let period = cfg.timing.period_ns();
        let window = ms_to_ticks(s.tde_window_ms, period) as usize;
        SafetyMonitor {
            tde_limit: s.tde_error_limit,
            tde_warning: s.tde_error_warning,
            arm_after_s: s.tde_arm_delay_s,
            gain_limit: cfg.gain_limit(),
            gain_warning: cfg.gain_warning(),
            timeout_ticks: ms_to_ticks(s.command_timeout_ms, period) as u32,
            tde_mean: [WindowedMean::new(window), WindowedMean::new(window)],
            tde_warned: [false; 2],
            gain_warned: [false; 2],
            saturation_ticks: ms_to_ticks(s.saturation_warning_ms, period).max(1) as u32,
            saturation_warned: [false; 2],
            command_rate: CommandRate::new(ms_to_ticks(s.missed_rate_window_ms, period)),
            missed_rate_limit: s.missed_rate_limit,
            missed_rate_warning: s.missed_rate_warning,
            missed_rate_warned: false,
            miss_streak: 0,
            notice_streak: (MISS_STREAK_NOTICE_NS / period).max(1) as u32,
            notices: [None; NOTICES_KEPT],
            warnings: Warnings::default(),
        }
    }

    fn notice(&mut self, n: Notice) {
        match self.notices.iter_mut().find(|s| s.is_none()) {
            Some(slot) => *slot = Some(n),
            None => self.warnings.notices_dropped += 1,
        }
    }

    /// The oldest notice not yet taken.
    pub fn take_notice(&mut self) -> Option<Notice> {
        let n = self.notices[0].take()?;
        self.notices.rotate_left(1);
        Some(n)
    }

    /// Checks one plant state.
    pub fn on_state(&mut self, s: &PlantState) -> Option<Trip> {
        if !s.is_finite() {
            return Some(
                Trip::of(StopReason::NonFiniteValue, robot_config::Process::Plant)
                    .values(f64::NAN, 0.0),
            );
        }
        self.check_saturation(s);
        if s.miss_streak < self.miss_streak && self.miss_streak >= self.notice_streak {
            self.notice(Notice::MissedCommandStreak {
                ticks: self.miss_streak,
                ended_sim_s: s.t,
            });
        }
        self.miss_streak = s.miss_streak;
        if s.miss_streak >= self.timeout_ticks {
            return Some(
                Trip::of(
                    StopReason::CommandDeadlineMissed,
                    robot_config::Process::Controller,
                )
                .values(s.miss_streak as f64, self.timeout_ticks as f64)
                .at_sim_time(s.t),
            );
        }
        self.check_missed_rate(s)
    }

    /// The missed-command rate over a window: a warning above `missed_rate_warning` (one notice per
    /// rise), a stop above `missed_rate_limit`.
    fn check_missed_rate(&mut self, s: &PlantState) -> Option<Trip> {
        let rate = self.command_rate.push(s.seq, s.missed_commands)?;
        let w = &mut self.warnings;
        w.worst_missed_rate = w.worst_missed_rate.max(rate);
        if rate > self.missed_rate_limit {
            return Some(
                Trip::of(
                    StopReason::CommandRateLow,
                    robot_config::Process::Controller,
                )
                .values(rate, self.missed_rate_limit)
                .at_sim_time(s.t),
            );
        }
        // Re-armed below half the level: a rate that hovers at the level (the window's span moves
        // by a bucket) is one warning, not one per bucket.
        if rate <= self.missed_rate_warning / 2.0 {
            self.missed_rate_warned = false;
        } else if rate > self.missed_rate_warning && !self.missed_rate_warned {
            self.missed_rate_warned = true;
            w.missed_rate_warnings += 1;
            self.notice(Notice::MissedRateWarning {
                rate,
                level: self.missed_rate_warning,
            });
        }
        None
    }

    /// A motor at its torque limit for `saturation_warning_ms` is one warning, until it leaves it.
    fn check_saturation(&mut self, s: &PlantState) {
        for motor in 0..2 {
            let streak = s.saturation_streak[motor];
            if streak >= self.saturation_ticks && !self.saturation_warned[motor] {
                self.saturation_warned[motor] = true;
                self.warnings.drive_saturation_warnings += 1;
                self.notice(Notice::DriveSaturated {
                    motor,
                    ticks: streak,
                });
            } else if streak == 0 {
                self.saturation_warned[motor] = false;
            }
        }
    }

    /// Checks one command; `t` is the simulated time of the state it answers (also the time of a
    /// non-finite command's trip: its tick).
    pub fn on_command(&mut self, c: &ControlCommand, t: f64) -> Option<Trip> {
        if !c.is_finite() {
            return Some(
                Trip::of(
                    StopReason::NonFiniteValue,
                    robot_config::Process::Controller,
                )
                .values(f64::NAN, 0.0)
                .at_sim_time(t),
            );
        }
        for i in 0..2 {
            // Causal 10 ms mean of |eps_i|, armed after the start-up transient.
            let m = self.tde_mean[i].push(c.tde_error[i].abs());
            let w = c.adaptive_gain[i];
            self.warnings.worst_adaptive_gain = self.warnings.worst_adaptive_gain.max(w);
            if w >= self.gain_warning {
                if !self.gain_warned[i] {
                    self.warnings.adaptive_gain_warnings += 1;
                    self.notice(Notice::AdaptiveGainWarning {
                        axis: i,
                        value: w,
                        level: self.gain_warning,
                    });
                }
                self.gain_warned[i] = true;
            } else {
                self.gain_warned[i] = false;
            }
            if w >= self.gain_limit {
                return Some(
                    Trip::new(StopReason::AdaptiveGainSaturated)
                        .on_axis(i)
                        .values(w, self.gain_limit)
                        .at_sim_time(t),
                );
            }
            if t < self.arm_after_s {
                continue;
            }
            self.warnings.worst_tde_error_mean = self.warnings.worst_tde_error_mean.max(m);
            if m > self.tde_warning {
                if !self.tde_warned[i] {
                    self.warnings.tde_error_warnings += 1;
                    self.notice(Notice::TdeErrorWarning {
                        axis: i,
                        value: m,
                        level: self.tde_warning,
                    });
                }
                self.tde_warned[i] = true;
            } else {
                self.tde_warned[i] = false;
            }
            if m > self.tde_limit {
                return Some(
                    Trip::new(StopReason::TdeErrorSaturated)
                        .on_axis(i)
                        .values(m, self.tde_limit)
                        .at_sim_time(t),
                );
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_trip_reads_with_its_value_to_4_digits_and_a_death_without_one() {
        assert_eq!(Trip::value_text(0.0, 0.0), "");
        assert_eq!(
            Trip::value_text(3.029990837306619, 2.5),
            " (value 3.030, limit 2.500)"
        );
        assert_eq!(
            Trip::value_text(0.253, 0.25),
            " (value 0.2530, limit 0.2500)"
        );
        assert_eq!(
            Trip::value_text(568.04, 400.0),
            " (value 568.0, limit 400.0)"
        );
        // A non-finite value crossed no limit: none is printed.
        assert_eq!(Trip::value_text(f64::NAN, 0.0), " (value NaN)");
    }

    fn cmd(eps: f64, w: f64) -> ControlCommand {
        let mut c = ControlCommand::new();
        c.tde_error = [eps, 0.0];
        c.adaptive_gain = [w, 0.0];
        c
    }

    #[test]
    fn tde_trigger_is_a_windowed_mean_armed_after_the_delay() {
        let cfg = Config::default();
        let mut m = SafetyMonitor::new(&cfg);
        // Before 2 s, even a huge error does not trip.
        for _ in 0..20 {
            assert!(m.on_command(&cmd(100.0, 0.0), 1.0).is_none());
        }
        let mut m = SafetyMonitor::new(&cfg);
        for _ in 0..10 {
            m.on_command(&cmd(0.0, 0.0), 3.0);
        }
        // One spike of 20 in a 10 ms window of zeros: mean 2.0 < 2.5.
        for k in 0..10 {
            assert!(
                m.on_command(&cmd(if k == 5 { 20.0 } else { 0.0 }, 0.0), 3.0)
                    .is_none()
            );
        }
        assert_eq!(m.warnings.tde_error_warnings, 1);
        let mut tripped = None;
        for _ in 0..10 {
            tripped = tripped.or(m.on_command(&cmd(3.0, 0.0), 3.0));
        }
        let t = tripped.expect("sustained 3.0 trips");
        assert_eq!(t.reason, StopReason::TdeErrorSaturated);
        assert!(t.value > 2.5);
    }

    #[test]
    fn gain_trigger_at_95_percent_of_w_d() {
        let cfg = Config::default();
        let mut m = SafetyMonitor::new(&cfg);
        assert!(m.on_command(&cmd(0.0, 4.7), 0.5).is_none());
        assert_eq!(m.warnings.adaptive_gain_warnings, 1);
        let t = m.on_command(&cmd(0.0, 4.75), 0.5).unwrap();
        assert_eq!(t.reason, StopReason::AdaptiveGainSaturated);
    }

    #[test]
    fn deadline_and_non_finite_triggers() {
        let cfg = Config::default();
        let mut m = SafetyMonitor::new(&cfg);
        let mut s = PlantState::new();
        s.miss_streak = 19;
        assert!(m.on_state(&s).is_none());
        s.miss_streak = 20;
        assert_eq!(
            m.on_state(&s).unwrap().reason,
            StopReason::CommandDeadlineMissed
        );
        s.miss_streak = 0;
        s.x[1] = f64::INFINITY;
        assert_eq!(m.on_state(&s).unwrap().reason, StopReason::NonFiniteValue);
        let mut c = cmd(0.0, 0.0);
        c.u[0] = f64::NAN;
        assert_eq!(
            m.on_command(&c, 5.0).unwrap().reason,
            StopReason::NonFiniteValue
        );
    }

    #[test]
    fn a_starved_controller_is_a_warning_then_a_stop_without_any_long_streak() {
        let cfg = Config::default();
        let mut m = SafetyMonitor::new(&cfg);
        let mut s = PlantState::new();
        // One period in 7 missed, never two in a row: a warning, once, no stop.
        for k in 1..=3000u64 {
            s.seq = k;
            s.missed_commands += u64::from(k % 7 == 0);
            s.miss_streak = u32::from(k % 7 == 0);
            assert!(m.on_state(&s).is_none(), "tick {k}");
        }
        assert_eq!(m.warnings.missed_rate_warnings, 1);
        assert!(matches!(
            std::iter::from_fn(|| m.take_notice()).last(),
            Some(Notice::MissedRateWarning { level: 0.1, .. })
        ));
        // One in 11, hovering under the level: no new warning (re-armed only below half of it).
        for k in 3001..=4000u64 {
            s.seq = k;
            s.missed_commands += u64::from(k % 11 == 0);
            s.miss_streak = u32::from(k % 11 == 0);
            assert!(m.on_state(&s).is_none(), "tick {k}");
        }
        assert_eq!(m.warnings.missed_rate_warnings, 1);
        // Five of each ten missed, a streak of 5 at most: the rate trips within a window.
        let mut trip = None;
        for k in 4001..=6000u64 {
            s.seq = k;
            let missed = k % 10 < 5;
            s.missed_commands += u64::from(missed);
            s.miss_streak = if missed { s.miss_streak + 1 } else { 0 };
            trip = trip.or(m.on_state(&s));
        }
        let t = trip.expect("a 50 % miss rate stops the robot");
        assert_eq!(t.reason, StopReason::CommandRateLow);
        assert!(t.value > 0.25 && t.value < 0.5, "{t:?}");
    }

    #[test]
    fn a_warning_is_one_notice_per_rise_and_a_long_miss_streak_one_when_it_ends() {
        let cfg = Config::default();
        let mut m = SafetyMonitor::new(&cfg);
        for w in [4.7, 4.71, 0.0, 4.72] {
            assert!(m.on_command(&cmd(0.0, w), 0.5).is_none());
        }
        let gain = |n| matches!(n, Some(Notice::AdaptiveGainWarning { axis: 0, .. }));
        assert!(gain(m.take_notice()));
        assert!(gain(m.take_notice()));
        assert_eq!(m.take_notice(), None);
        let mut s = PlantState::new();
        for (tick, streak) in [1, 2, 0, 1, 2, 3, 4, 0, 0].into_iter().enumerate() {
            s.miss_streak = streak;
            s.t = tick as f64 * 1e-3;
            assert!(m.on_state(&s).is_none());
        }
        assert_eq!(
            m.take_notice(),
            Some(Notice::MissedCommandStreak {
                ticks: 4,
                ended_sim_s: 7e-3
            })
        );
        assert_eq!(m.take_notice(), None);
        // A full queue counts what it cannot keep (the gain falls first: the last rise is over).
        m.on_command(&cmd(0.0, 0.0), 0.5);
        for _ in 0..(NOTICES_KEPT + 2) {
            m.on_command(&cmd(0.0, 4.7), 0.5);
            m.on_command(&cmd(0.0, 0.0), 0.5);
        }
        assert_eq!(m.warnings.notices_dropped, 2);
    }
}
