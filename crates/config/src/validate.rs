//! Validation: the first field that is wrong, and why.

use crate::{Config, ConfigError, Loop, Realtime};

fn err(field: &str, reason: impl Into<String>) -> ConfigError {
    ConfigError {
        field: field.to_string(),
        reason: reason.into(),
    }
}

fn positive(field: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(err(
            field,
            format!("must be a positive finite number, got {v}"),
        ))
    }
}

/// The longest time any field may state, s (about 116 days): every time in ns then fits a u64 with
/// room to add, and a fault time or duration of 1e12 s is an error, not an overflow.
pub const MAX_TIME_S: f64 = 1e7;

/// The longest steal fault, s: below the kernel's real-time throttling (real-time tasks get 0.95 s of
/// every second of a CPU by default), with room for the stack's own loops on that CPU.
pub const MAX_STEAL_S: f64 = 0.9;

/// A time in seconds: finite, >= 0 and at most [`MAX_TIME_S`].
fn time_s(field: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && (0.0..=MAX_TIME_S).contains(&v) {
        Ok(())
    } else {
        Err(err(
            field,
            format!("must be a time within 0..={MAX_TIME_S:e} s, got {v}"),
        ))
    }
}

/// A u32 of milliseconds within `lo..=hi`.
fn ms_within(field: &str, v: u32, lo: u32, hi: u32) -> Result<(), ConfigError> {
    if (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(err(
            field,
            format!("must be within {lo}..={hi} ms, got {v}"),
        ))
    }
}

fn non_negative(field: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(err(field, format!("must be a finite number >= 0, got {v}")))
    }
}

fn positive_axes(field: &str, v: [f64; 2]) -> Result<(), ConfigError> {
    for (i, x) in v.iter().enumerate() {
        positive(&format!("{field}[{i}]"), *x)?;
    }
    Ok(())
}

fn bounds(field: &str, b: [f64; 2]) -> Result<(), ConfigError> {
    positive_axes(field, b)?;
    if b[0] >= b[1] {
        return Err(err(
            field,
            format!("lower bound {} must be below upper bound {}", b[0], b[1]),
        ));
    }
    Ok(())
}

impl Config {
    /// Checks a run of `duration_s` seconds of this config: the duration, and every fault within it.
    pub fn validate_run(&self, duration_s: f64) -> Result<(), ConfigError> {
        if !(duration_s.is_finite() && duration_s > 0.0 && duration_s <= MAX_TIME_S) {
            return Err(err(
                "--duration",
                format!("must be a number of seconds within (0, {MAX_TIME_S:e}], got {duration_s}"),
            ));
        }
        for (i, f) in self.faults.inject.iter().enumerate() {
            if f.at_s >= duration_s {
                return Err(err(
                    &format!("faults.inject[{i}].at_s"),
                    format!(
                        "{} s is not before the end of the run ({duration_s} s): it would never fire",
                        f.at_s
                    ),
                ));
            }
        }
        self.validate()
    }

    /// Checks every field; the error names the first one that is wrong.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.validate_timing()?;
        self.validate_robot()?;
        self.validate_environment()?;
        self.validate_reference()?;
        self.validate_controller()?;
        self.validate_estimator()?;
        self.validate_safety()?;
        self.validate_realtime()?;
        self.validate_scenario()?;
        self.validate_faults()?;
        self.fleet.validate()?;
        self.validate_ranges()
    }

    fn validate_timing(&self) -> Result<(), ConfigError> {
        let t = &self.timing;
        if !(100..=100_000).contains(&t.period_us) {
            return Err(err(
                "timing.period_us",
                format!("must be within 100..=100000 us, got {}", t.period_us),
            ));
        }
        for (field, v) in [
            ("timing.monitor_phase", t.monitor_phase),
            ("timing.estimator_phase", t.estimator_phase),
        ] {
            if !(0.0..1.0).contains(&v) {
                return Err(err(
                    field,
                    format!("must be a fraction of the period in [0, 1), got {v}"),
                ));
            }
        }
        if !(1..=1000).contains(&t.rk4_substeps) {
            return Err(err("timing.rk4_substeps", "must be within 1..=1000"));
        }
        if t.estimator_period_us > 1_000_000 {
            return Err(err(
                "timing.estimator_period_us",
                format!("must be at most 1000000 us, got {}", t.estimator_period_us),
            ));
        }
        if t.estimator_period_us < t.period_us || !t.estimator_period_us.is_multiple_of(t.period_us)
        {
            return Err(err(
                "timing.estimator_period_us",
                format!(
                    "must be a whole multiple of timing.period_us ({}), got {}",
                    t.period_us, t.estimator_period_us
                ),
            ));
        }
        Ok(())
    }

    fn validate_robot(&self) -> Result<(), ConfigError> {
        let r = &self.robot;
        positive("robot.base_width", r.base_width)?;
        for i in 0..4 {
            positive(&format!("robot.link_length[{i}]"), r.link_length[i])?;
            positive(&format!("robot.link_mass[{i}]"), r.link_mass[i])?;
            positive(&format!("robot.link_inertia[{i}]"), r.link_inertia[i])?;
        }
        non_negative("robot.g", r.g)?;
        non_negative("robot.viscous_friction", r.viscous_friction)?;
        non_negative("robot.coulomb_friction", r.coulomb_friction)?;
        positive("robot.torque_limit", r.torque_limit)?;
        positive("robot.brake_damping", r.brake_damping)?;
        positive("robot.hold_speed", r.hold_speed)?;
        Ok(())
    }

    fn validate_environment(&self) -> Result<(), ConfigError> {
        for i in 0..2 {
            non_negative(
                &format!("environment.stiffness[{i}]"),
                self.environment.stiffness[i],
            )?;
            non_negative(
                &format!("environment.damping[{i}]"),
                self.environment.damping[i],
            )?;
        }
        Ok(())
    }

    fn validate_reference(&self) -> Result<(), ConfigError> {
        let r = &self.robot;
        let rf = &self.reference;
        for i in 0..2 {
            if !rf.centre[i].is_finite() {
                return Err(err(&format!("reference.centre[{i}]"), "must be finite"));
            }
            non_negative(&format!("reference.amplitude[{i}]"), rf.amplitude[i])?;
        }
        non_negative("reference.angular_rate", rf.angular_rate)?;
        let reach = r.link_length[0].min(r.link_length[2]) + r.link_length[0].max(r.link_length[2]);
        let far =
            (rf.centre[0].abs() + rf.amplitude[0]).hypot(rf.centre[1].abs() + rf.amplitude[1]);
        if far >= reach * 0.98 {
            return Err(err(
                "reference.amplitude",
                format!(
                    "the trajectory reaches {far:.3} m from A1, beyond the arm's reach {reach:.3} m"
                ),
            ));
        }
        Ok(())
    }

    fn validate_controller(&self) -> Result<(), ConfigError> {
        let c = &self.controller;
        positive_axes("controller.m_bar", c.m_bar)?;
        positive_axes("controller.k", c.k)?;
        positive_axes("controller.k1", c.k1)?;
        positive("controller.mu", c.mu)?;
        positive("controller.w_d", c.w_d)?;
        non_negative("controller.beta_w", c.beta_w)?;
        non_negative("controller.sign_gain", c.sign_gain)?;
        Ok(())
    }

    fn validate_estimator(&self) -> Result<(), ConfigError> {
        let e = &self.estimator;
        positive_axes("estimator.gamma_stiffness", e.gamma_stiffness)?;
        positive_axes("estimator.gamma_damping", e.gamma_damping)?;
        bounds("estimator.stiffness_bounds", e.stiffness_bounds)?;
        bounds("estimator.damping_bounds", e.damping_bounds)?;
        if !(e.rls_forgetting > 0.9 && e.rls_forgetting <= 1.0) {
            return Err(err(
                "estimator.rls_forgetting",
                format!("must be within (0.9, 1], got {}", e.rls_forgetting),
            ));
        }
        positive("estimator.rls_initial_covariance", e.rls_initial_covariance)?;
        positive("estimator.alpha1", e.alpha1)?;
        positive_axes("estimator.zeta", e.zeta)?;
        positive_axes("estimator.m_d", e.m_d)?;
        Ok(())
    }

    /// The timeouts, and the estimator's period against its hang limit.
    fn validate_safety(&self) -> Result<(), ConfigError> {
        let t = &self.timing;
        let s = &self.safety;
        if s.command_timeout_ms == 0 || s.command_timeout_ms as u64 * 1000 < 2 * t.period_us as u64
        {
            return Err(err(
                "safety.command_timeout_ms",
                "must be at least two periods (the controller's deadline is 2T)",
            ));
        }
        ms_within("safety.command_timeout_ms", s.command_timeout_ms, 1, 10_000)?;
        ms_within(
            "safety.heartbeat_timeout_ms",
            s.heartbeat_timeout_ms,
            5,
            10_000,
        )?;
        ms_within(
            "safety.child_heartbeat_timeout_ms",
            s.child_heartbeat_timeout_ms,
            5,
            10_000,
        )?;
        ms_within(
            "safety.startup_timeout_ms",
            s.startup_timeout_ms,
            100,
            600_000,
        )?;
        ms_within(
            "safety.estimator_hang_timeout_ms",
            s.estimator_hang_timeout_ms,
            5,
            60_000,
        )?;
        // The estimator heartbeats once per period: a period near the hang limit is a hang.
        let est_ms = t.estimator_period_us as f64 / 1000.0;
        if est_ms * 2.0 > s.estimator_hang_timeout_ms as f64 {
            return Err(err(
                "timing.estimator_period_us",
                format!(
                    "{} us is more than half of safety.estimator_hang_timeout_ms ({} ms): the \
                     estimator would be judged hung between two of its periods",
                    t.estimator_period_us, s.estimator_hang_timeout_ms
                ),
            ));
        }
        self.validate_triggers()
    }

    /// Each restart budget (the estimator's, the bridge's): a positive window, at most 1000 restarts.
    fn validate_restart_budgets(&self) -> Result<(), ConfigError> {
        let s = &self.safety;
        for (field, window) in [
            (
                "safety.estimator_restart_window_s",
                s.estimator_restart_window_s,
            ),
            ("safety.bridge_restart_window_s", s.bridge_restart_window_s),
        ] {
            positive(field, window)?;
            time_s(field, window)?;
        }
        for (field, max) in [
            ("safety.estimator_max_restarts", s.estimator_max_restarts),
            ("safety.bridge_max_restarts", s.bridge_max_restarts),
        ] {
            if max > 1000 {
                return Err(err(field, format!("must be at most 1000, got {max}")));
            }
        }
        Ok(())
    }

    /// The data triggers, their warning levels, and the sizes their buffers take.
    fn validate_triggers(&self) -> Result<(), ConfigError> {
        let s = &self.safety;
        positive("safety.tde_error_limit", s.tde_error_limit)?;
        positive("safety.tde_error_warning", s.tde_error_warning)?;
        if s.tde_error_warning > s.tde_error_limit {
            return Err(err(
                "safety.tde_error_warning",
                "must not exceed safety.tde_error_limit",
            ));
        }
        ms_within("safety.tde_window_ms", s.tde_window_ms, 1, 1_000)?;
        ms_within(
            "safety.saturation_warning_ms",
            s.saturation_warning_ms,
            1,
            60_000,
        )?;
        ms_within(
            "safety.missed_rate_window_ms",
            s.missed_rate_window_ms,
            100,
            60_000,
        )?;
        if !(s.missed_rate_limit > 0.0 && s.missed_rate_limit <= 1.0) {
            return Err(err("safety.missed_rate_limit", "must be within (0, 1]"));
        }
        if !(s.missed_rate_warning > 0.0 && s.missed_rate_warning <= s.missed_rate_limit) {
            return Err(err(
                "safety.missed_rate_warning",
                "must be within (0, safety.missed_rate_limit]",
            ));
        }
        time_s("safety.tde_arm_delay_s", s.tde_arm_delay_s)?;
        if !(s.gain_limit_ratio > 0.0 && s.gain_limit_ratio <= 1.0) {
            return Err(err("safety.gain_limit_ratio", "must be within (0, 1]"));
        }
        if !(s.gain_warning_ratio > 0.0 && s.gain_warning_ratio <= s.gain_limit_ratio) {
            return Err(err(
                "safety.gain_warning_ratio",
                "must be within (0, safety.gain_limit_ratio]",
            ));
        }
        positive("safety.max_command_force", s.max_command_force)?;
        self.validate_restart_budgets()?;
        if s.dump_cycles == 0 || s.dump_cycles > 100_000 {
            return Err(err("safety.dump_cycles", "must be within 1..=100000"));
        }
        ms_within(
            "safety.real_time_window_ms",
            s.real_time_window_ms,
            100,
            60_000,
        )?;
        if !(s.real_time_warning > 0.0 && s.real_time_warning <= 1.0) {
            return Err(err("safety.real_time_warning", "must be within (0, 1]"));
        }
        if !(s.real_time_stop >= 0.0 && s.real_time_stop <= s.real_time_warning) {
            return Err(err(
                "safety.real_time_stop",
                "must be within [0, safety.real_time_warning]",
            ));
        }
        Ok(())
    }

    fn validate_realtime(&self) -> Result<(), ConfigError> {
        let p = &self.realtime;
        if !(-1..=1_000_000).contains(&p.cpu_dma_latency_us) {
            return Err(err(
                "realtime.cpu_dma_latency_us",
                format!(
                    "must be -1 (leave the machine's setting) or within 0..=1000000 us, got {}",
                    p.cpu_dma_latency_us
                ),
            ));
        }
        for l in Loop::ALL {
            if let Some(v) = p.priority(l)
                && !(1..=99).contains(&v)
            {
                return Err(err(
                    &Realtime::field(l, "priority"),
                    format!("SCHED_FIFO priorities are 1..=99, got {v}"),
                ));
            }
            if let Some(c) = p.cpu(l)
                && c >= 1024
            {
                return Err(err(
                    &Realtime::field(l, "cpu"),
                    format!("CPU index {c} is beyond 1023"),
                ));
            }
        }
        Ok(())
    }

    /// Checks every CPU the run will pin something to (each loop's, each steal's) against the CPUs this
    /// process may use (`allowed`, ascending; empty when unknown: nothing is checked).
    pub fn validate_cpus(&self, allowed: &[usize]) -> Result<(), ConfigError> {
        let loops = Loop::ALL
            .into_iter()
            .map(|l| (Realtime::field(l, "cpu"), self.realtime.cpu(l)));
        let steals = self
            .faults
            .inject
            .iter()
            .enumerate()
            .map(|(i, f)| (format!("faults.inject[{i}].cpu"), f.cpu));
        for (field, cpu) in loops.chain(steals) {
            if let Some(c) = cpu
                && !allowed.is_empty()
                && !allowed.contains(&c)
            {
                return Err(err(
                    &field,
                    format!("CPU {c} is not one this process may use (allowed: {allowed:?})"),
                ));
            }
        }
        Ok(())
    }

    fn validate_scenario(&self) -> Result<(), ConfigError> {
        let sc = &self.scenario;
        if let Some(pl) = &sc.payload {
            time_s("scenario.payload.at_s", pl.at_s)?;
            non_negative("scenario.payload.mass_kg", pl.mass_kg)?;
        }
        if let Some(fr) = &sc.friction {
            time_s("scenario.friction.at_s", fr.at_s)?;
            non_negative("scenario.friction.factor", fr.factor)?;
        }
        if let Some(w) = &sc.wall {
            time_s("scenario.wall.at_s", w.at_s)?;
            positive("scenario.wall.stiffness", w.stiffness)?;
            non_negative("scenario.wall.damping", w.damping)?;
            if !w.y.is_finite() {
                return Err(err("scenario.wall.y", "must be finite"));
            }
        }
        if let Some(n) = &sc.noise {
            non_negative("scenario.noise.force_std", n.force_std)?;
            non_negative("scenario.noise.velocity_std", n.velocity_std)?;
        }
        Ok(())
    }

    fn validate_faults(&self) -> Result<(), ConfigError> {
        for (i, f) in self.faults.inject.iter().enumerate() {
            let field = |name: &str| format!("faults.inject[{i}].{name}");
            time_s(&field("at_s"), f.at_s)?;
            use crate::FaultKind::*;
            match f.kind {
                Kill | Stop if f.target.is_none() => {
                    return Err(err(&field("target"), "kill and stop need a target process"));
                }
                NanCommand | Steal if f.target.is_some() => {
                    return Err(err(
                        &field("target"),
                        "only kill and stop have a target process (nan-command is always the \
                         controller's command; a steal takes a cpu)",
                    ));
                }
                Steal if f.cpu.is_none() => {
                    return Err(err(&field("cpu"), "a steal needs the CPU it takes"));
                }
                Steal if f.for_s.is_none() => {
                    return Err(err(&field("for_s"), "a steal needs its duration"));
                }
                Kill | Stop | NanCommand if f.cpu.is_some() => {
                    return Err(err(&field("cpu"), "only a steal takes a cpu"));
                }
                _ => {}
            }
            if let Some(p) = f.target
                && !crate::processes::is_started(self, p)
            {
                return Err(err(
                    &field("target"),
                    format!(
                        "{} is not started in this run (the bridge runs only with [fleet] enabled \
                         or --zenoh)",
                        p.binary()
                    ),
                ));
            }
            if let Some(c) = f.cpu
                && c >= 1024
            {
                return Err(err(&field("cpu"), format!("CPU index {c} is beyond 1023")));
            }
            if let Some(d) = f.for_s {
                positive(&field("for_s"), d)?;
                time_s(&field("for_s"), d)?;
                if !matches!(f.kind, Stop | Steal) {
                    return Err(err(
                        &field("for_s"),
                        "only a stop and a steal have a duration",
                    ));
                }
                if f.kind == Steal && d > MAX_STEAL_S {
                    return Err(err(
                        &field("for_s"),
                        format!(
                            "a steal lasts at most {MAX_STEAL_S} s (the kernel throttles real-time \
                             tasks after 0.95 s of every second), got {d}"
                        ),
                    ));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Preset;

    #[test]
    fn presets_are_valid() {
        Config::preset(Preset::Default).validate().unwrap();
        Config::preset(Preset::Paper).validate().unwrap();
    }

    #[test]
    fn bad_field_is_named() {
        let e = Config::from_preset_and_toml(Preset::Default, "[controller]\nmu = -1.0\n", "t")
            .unwrap_err();
        assert!(e.to_string().contains("controller.mu"), "{e}");
        let e = Config::from_preset_and_toml(
            Preset::Default,
            "[estimator]\nstiffness_bounds = [1.0, 0.1]\n",
            "t",
        )
        .unwrap_err();
        assert!(e.to_string().contains("estimator.stiffness_bounds"), "{e}");
    }

    #[test]
    fn a_steal_needs_a_cpu_and_a_duration_of_at_most_0_9_s() {
        let steal = |extra: &str| {
            let text = format!("[[faults.inject]]\nat_s = 1.0\nkind = \"steal\"\n{extra}");
            Config::from_preset_and_toml(Preset::Default, &text, "t")
        };
        let ok = steal("cpu = 1\nfor_s = 0.25\n").unwrap();
        assert_eq!(ok.faults.inject[0].cpu, Some(1));
        for (extra, field, words) in [
            ("for_s = 0.25\n", "faults.inject[0].cpu", "needs the CPU"),
            ("cpu = 1\n", "faults.inject[0].for_s", "needs its duration"),
            (
                "cpu = 1\nfor_s = 1.5\n",
                "faults.inject[0].for_s",
                "at most 0.9 s",
            ),
            (
                "cpu = 5000\nfor_s = 0.1\n",
                "faults.inject[0].cpu",
                "beyond 1023",
            ),
            (
                "cpu = 1\nfor_s = 0.1\ntarget = \"plant\"\n",
                "faults.inject[0].target",
                "a steal takes a cpu",
            ),
        ] {
            let e = steal(extra).unwrap_err().to_string();
            assert!(e.contains(field) && e.contains(words), "{extra}: {e}");
        }
        let text = "[[faults.inject]]\nat_s = 1.0\nkind = \"kill\"\ntarget = \"plant\"\ncpu = 0\n";
        let e = Config::from_preset_and_toml(Preset::Default, text, "t").unwrap_err();
        assert!(e.to_string().contains("only a steal takes a cpu"), "{e}");
    }

    #[test]
    fn the_estimators_period_is_checked_against_its_own_hang_limit() {
        let text = "[safety]\nestimator_hang_timeout_ms = 15\n";
        let e = Config::from_preset_and_toml(Preset::Default, text, "t").unwrap_err();
        assert!(e.to_string().contains("timing.estimator_period_us"), "{e}");
        // The plant's and the controller's 75 ms do not bound the estimator's period any more.
        let text = "[timing]\nestimator_period_us = 100000\n";
        Config::from_preset_and_toml(Preset::Default, text, "t").unwrap();
    }

    #[test]
    fn unknown_field_is_refused() {
        let e = Config::from_preset_and_toml(Preset::Default, "[controller]\nmuu = 1.0\n", "t")
            .unwrap_err();
        assert!(e.to_string().contains("muu"), "{e}");
    }

    #[test]
    fn merge_keeps_other_fields_and_round_trips() {
        let c =
            Config::from_preset_and_toml(Preset::Paper, "[controller]\nmu = 0.02\n", "t").unwrap();
        assert_eq!(c.controller.mu, 0.02);
        assert_eq!(c.controller.m_bar, [0.02, 0.02]);
        let back: Config = toml::from_str(&c.to_toml()).unwrap();
        assert_eq!(back, c);
    }
}
