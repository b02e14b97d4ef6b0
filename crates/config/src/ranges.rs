//! The physical range of every physical parameter: a value no robot, drive, environment or estimator
//! has (a torque limit of 1e308 N m, a 1e300 kg payload) is an error naming the field, not a run that
//! overflows. The ranges are generous (a large industrial arm fits in them); what they exclude is
//! nonsense, typos and hostile input.

use crate::{Config, ConfigError, Realtime};

/// One checked value: its field, its value, its closed range and its unit.
type Range = (String, f64, f64, f64, &'static str);

/// Named ranges, from a table of `(field, value, lo, hi, unit)`.
fn named<const N: usize>(table: [(&str, f64, f64, f64, &'static str); N]) -> Vec<Range> {
    table
        .into_iter()
        .map(|(f, v, lo, hi, u)| (f.to_string(), v, lo, hi, u))
        .collect()
}

/// The two axes of a per-axis field.
fn axes(field: &str, v: [f64; 2], lo: f64, hi: f64, unit: &'static str) -> [Range; 2] {
    [0, 1].map(|i| (format!("{field}[{i}]"), v[i], lo, hi, unit))
}

impl Config {
    /// The arm's reach from A1, m: no point of the task is farther.
    fn reach(&self) -> f64 {
        self.robot.link_length.iter().sum::<f64>() + self.robot.base_width
    }

    /// The robot, its drive and its brake.
    fn robot_ranges(&self) -> Vec<Range> {
        let r = &self.robot;
        let mut v = named([
            ("robot.base_width", r.base_width, 0.0, 10.0, "m"),
            ("robot.g", r.g, 0.0, 100.0, "m/s^2"),
            (
                "robot.viscous_friction",
                r.viscous_friction,
                0.0,
                1e4,
                "N m s/rad",
            ),
            (
                "robot.coulomb_friction",
                r.coulomb_friction,
                0.0,
                1e4,
                "N m",
            ),
            ("robot.torque_limit", r.torque_limit, 0.0, 1e5, "N m"),
            (
                "robot.brake_damping",
                r.brake_damping,
                0.0,
                1e5,
                "N m s/rad",
            ),
            ("robot.hold_speed", r.hold_speed, 0.0, 10.0, "rad/s"),
        ]);
        for i in 0..4 {
            v.extend([
                (
                    format!("robot.link_length[{i}]"),
                    r.link_length[i],
                    0.0,
                    10.0,
                    "m",
                ),
                (
                    format!("robot.link_mass[{i}]"),
                    r.link_mass[i],
                    0.0,
                    1e3,
                    "kg",
                ),
                (
                    format!("robot.link_inertia[{i}]"),
                    r.link_inertia[i],
                    0.0,
                    1e3,
                    "kg m^2",
                ),
            ]);
        }
        v
    }

    /// The environment, the reference, the controller and the estimator.
    fn task_ranges(&self) -> Vec<Range> {
        let (e, rf, c, est) = (
            &self.environment,
            &self.reference,
            &self.controller,
            &self.estimator,
        );
        let reach = self.reach();
        let mut v = named([
            ("reference.angular_rate", rf.angular_rate, 0.0, 1e3, "rad/s"),
            ("controller.mu", c.mu, 0.0, 10.0, "m/s"),
            ("controller.w_d", c.w_d, 0.0, 1e6, "m/s^2"),
            ("controller.beta_w", c.beta_w, 0.0, 1e9, "1/m^2"),
            ("controller.sign_gain", c.sign_gain, 0.0, 1e6, "m/s^2"),
            (
                "estimator.rls_initial_covariance",
                est.rls_initial_covariance,
                0.0,
                1e12,
                "",
            ),
            ("estimator.alpha1", est.alpha1, 0.0, 1e6, ""),
            (
                "safety.tde_error_limit",
                self.safety.tde_error_limit,
                0.0,
                1e6,
                "m/s^2",
            ),
            (
                "safety.max_command_force",
                self.safety.max_command_force,
                0.0,
                1e6,
                "N",
            ),
        ]);
        v.extend(axes("environment.stiffness", e.stiffness, 0.0, 1e8, "N/m"));
        v.extend(axes("environment.damping", e.damping, 0.0, 1e6, "N s/m"));
        v.extend(axes("reference.centre", rf.centre, -reach, reach, "m"));
        v.extend(axes("reference.amplitude", rf.amplitude, 0.0, reach, "m"));
        v.extend(axes("controller.m_bar", c.m_bar, 0.0, 1e3, "kg"));
        v.extend(axes("controller.k", c.k, 0.0, 1e6, "1/s"));
        v.extend(axes("controller.k1", c.k1, 0.0, 1e6, "1/s"));
        v.extend(axes(
            "estimator.gamma_stiffness",
            est.gamma_stiffness,
            0.0,
            1e12,
            "",
        ));
        v.extend(axes(
            "estimator.gamma_damping",
            est.gamma_damping,
            0.0,
            1e12,
            "",
        ));
        v.extend(axes(
            "estimator.stiffness_bounds",
            est.stiffness_bounds,
            0.0,
            1e9,
            "N/m",
        ));
        v.extend(axes(
            "estimator.damping_bounds",
            est.damping_bounds,
            0.0,
            1e7,
            "N s/m",
        ));
        v.extend(axes("estimator.zeta", est.zeta, 0.0, 100.0, ""));
        v.extend(axes("estimator.m_d", est.m_d, 0.0, 1e3, "kg"));
        v
    }

    /// The scenario's steps, wall and noise.
    fn scenario_ranges(&self) -> Vec<Range> {
        let sc = &self.scenario;
        let reach = self.reach();
        let mut v = Vec::new();
        if let Some(p) = &sc.payload {
            v.extend(named([(
                "scenario.payload.mass_kg",
                p.mass_kg,
                0.0,
                1e3,
                "kg",
            )]));
        }
        if let Some(f) = &sc.friction {
            v.extend(named([(
                "scenario.friction.factor",
                f.factor,
                0.0,
                1e3,
                "",
            )]));
        }
        if let Some(w) = &sc.wall {
            v.extend(named([
                (
                    "scenario.wall.y",
                    w.y,
                    -reach,
                    reach,
                    "m (within the arm's reach)",
                ),
                ("scenario.wall.stiffness", w.stiffness, 0.0, 1e8, "N/m"),
                ("scenario.wall.damping", w.damping, 0.0, 1e6, "N s/m"),
            ]));
        }
        if let Some(n) = &sc.noise {
            v.extend(named([
                ("scenario.noise.force_std", n.force_std, 0.0, 1e4, "N"),
                (
                    "scenario.noise.velocity_std",
                    n.velocity_std,
                    0.0,
                    100.0,
                    "m/s",
                ),
            ]));
        }
        v
    }

    /// Every physical parameter of this config: (field, value, lowest, highest, unit).
    pub(crate) fn physical_ranges(&self) -> Vec<Range> {
        [
            self.robot_ranges(),
            self.task_ranges(),
            self.scenario_ranges(),
        ]
        .into_iter()
        .flatten()
        .collect()
    }

    /// Every physical parameter within its physical range, and the loops' priorities in the order
    /// that keeps the robot safe.
    pub(crate) fn validate_ranges(&self) -> Result<(), ConfigError> {
        for (field, v, lo, hi, unit) in self.physical_ranges() {
            if !(lo..=hi).contains(&v) {
                return Err(ConfigError {
                    field,
                    reason: format!("must be within {lo:e}..={hi:e} {unit}, got {v:e}"),
                });
            }
        }
        self.validate_priority_order()
    }

    /// The plant (the hardware's clock) preempts the controller, the controller preempts the monitor
    /// and the estimator: a judge or a slow estimate must never delay a command (the process
    /// table's `preempted_by`).
    fn validate_priority_order(&self) -> Result<(), ConfigError> {
        let p = |l| self.realtime.priority(l);
        for (high, low) in crate::processes::priority_order() {
            // A loop with no priority (the bridge: normal scheduling) is below every one that has.
            let (Some(ph), Some(pl)) = (p(high), p(low)) else {
                continue;
            };
            if pl >= ph {
                return Err(ConfigError {
                    field: Realtime::field(low, "priority"),
                    reason: format!(
                        "must be below {} ({}), got {}: the {} must preempt the {}",
                        Realtime::field(high, "priority"),
                        ph,
                        pl,
                        high.name(),
                        low.name()
                    ),
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use crate::{Config, Preset};

    fn refused(toml: &str) -> String {
        Config::from_preset_and_toml(Preset::Default, toml, "t")
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn every_preset_is_within_the_physical_ranges() {
        for p in [
            Preset::Default,
            Preset::Paper,
            Preset::Paper10k,
            Preset::Vertical,
        ] {
            Config::preset(p).validate_ranges().unwrap();
        }
    }

    #[test]
    fn values_no_robot_has_are_refused_naming_the_field() {
        for (toml, field) in [
            ("[robot]\ntorque_limit = 1e308\n", "robot.torque_limit"),
            ("[robot]\nbrake_damping = 1e300\n", "robot.brake_damping"),
            (
                "[estimator]\nrls_initial_covariance = 1e300\n",
                "estimator.rls_initial_covariance",
            ),
            (
                "[scenario.payload]\nat_s = 1.0\nmass_kg = 1e300\n",
                "scenario.payload.mass_kg",
            ),
            (
                "[scenario.wall]\nat_s = 1.0\ny = 1e308\nstiffness = 1e4\ndamping = 0.0\nsensed = true\n",
                "scenario.wall.y",
            ),
            (
                "[environment]\nstiffness = [1e20, 100.0]\n",
                "environment.stiffness[0]",
            ),
        ] {
            let e = refused(toml);
            assert!(
                e.contains(field) && e.contains("must be within"),
                "{toml}: {e}"
            );
        }
    }

    #[test]
    fn a_monitor_above_the_plant_is_refused() {
        let e = refused("[realtime]\nmonitor_priority = 90\n");
        assert!(
            e.contains("realtime.monitor_priority") && e.contains("controller"),
            "{e}"
        );
        let e = refused("[realtime]\ncontroller_priority = 80\n");
        assert!(e.contains("realtime.controller_priority"), "{e}");
    }
}
