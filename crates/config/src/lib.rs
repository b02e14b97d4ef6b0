//! The one configuration type of the stack.
//!
//! Every parameter of the plant, the controller, the estimator, the safety monitor and the real-time
//! set-up lives here, with its default. Defaults are the paper's (Sun et al., Appl. Sci. 2022, 12, 12222)
//! where the paper gives a value, and the `default` preset of docs/DESIGN.md section 7 where it does not or
//! where the paper's value is unstable at a 1 kHz loop (see [`Preset`]).
//!
//! A configuration is built from a preset, then a TOML file is merged over it (only the fields it names
//! change), then [`Config::validate`] names the first bad field and the reason.

mod commented;
mod fleet;
pub mod fleet_security;
mod merge;
mod params;
pub mod processes;
mod ranges;
pub mod silence;
mod strain;
pub mod trust;
pub mod units;
pub mod untrusted;
mod validate;
pub use strain::ONE_CPU_STALL_MS;
pub use validate::{MAX_STEAL_S, MAX_TIME_S};

pub use fleet::check_endpoint;
pub use merge::{ConfigError, LoadError};
pub use params::*;

use serde::{Deserialize, Serialize};

/// The parameter sets of docs/DESIGN.md section 7.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// Stable at 1 kHz: M_bar = 0.2 I, per-axis estimator gains, W frozen inside the boundary layer.
    #[default]
    Default,
    /// The paper's literal values: M_bar = 0.02 I, beta = 1, literal W law. Unstable at 1 kHz
    /// (a limit cycle of about 7 Hz in u with W at its bound); it is stable at 10 kHz.
    Paper,
    /// The paper's literal values at the rate they need: a 10 kHz plant and controller
    /// (`period_us = 100`, one RK4 step per period: the same 100 us integration step as at 1 kHz),
    /// the estimator at its own 100 Hz. At this rate M_bar = 0.02 is inside the stable range of the
    /// sampled TDE loop: no limit cycle.
    #[serde(rename = "paper-10k")]
    Paper10k,
    /// The `default` preset in the vertical plane: gravity along -y, and M_bar = 0.5 I (closer to the
    /// robot's inertia, still inside the range the sampled TDE loop holds), which keeps e_r RMS
    /// under 0.3 mm against the gravity load.
    Vertical,
}

/// A name that is no preset.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown preset '{0}' (expected 'default', 'paper', 'paper-10k' or 'vertical')")]
pub struct UnknownPreset(pub String);

impl std::str::FromStr for Preset {
    type Err = UnknownPreset;
    fn from_str(s: &str) -> Result<Self, UnknownPreset> {
        match s {
            "default" => Ok(Preset::Default),
            "paper" => Ok(Preset::Paper),
            "paper-10k" => Ok(Preset::Paper10k),
            "vertical" => Ok(Preset::Vertical),
            other => Err(UnknownPreset(other.to_string())),
        }
    }
}

impl std::fmt::Display for Preset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Preset::Default => "default",
            Preset::Paper => "paper",
            Preset::Paper10k => "paper-10k",
            Preset::Vertical => "vertical",
        })
    }
}

impl Config {
    /// The configuration of a preset, with every other parameter at its default.
    pub fn preset(preset: Preset) -> Config {
        let mut c = Config {
            preset,
            ..Config::default()
        };
        if matches!(preset, Preset::Paper | Preset::Paper10k) {
            c.controller.m_bar = [0.02, 0.02];
            c.controller.w_d = 10.0;
            c.controller.beta_w = 100.0;
            c.controller.robust_law = RobustLaw::Literal;
            c.controller.desired_force = DesiredForce::Model;
            c.estimator.gamma_stiffness = [1.0, 1.0];
            c.estimator.gamma_damping = [1.0, 1.0];
        }
        if preset == Preset::Paper10k {
            c.timing.period_us = 100;
            c.timing.rk4_substeps = 1;
            c.timing.estimator_period_us = 10_000;
        }
        if preset == Preset::Vertical {
            c.robot.gravity = true;
            c.controller.m_bar = [0.5, 0.5];
        }
        c
    }

    /// The adaptive-gain trigger's limit: W_ii at or above it stops, m/s^2 (`gain_limit_ratio` w_d).
    pub fn gain_limit(&self) -> f64 {
        self.safety.gain_limit_ratio * self.controller.w_d
    }

    /// The adaptive-gain warning's level, m/s^2 (`gain_warning_ratio` w_d).
    pub fn gain_warning(&self) -> f64 {
        self.safety.gain_warning_ratio * self.controller.w_d
    }

    /// The TOML text of this configuration (every field).
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a Config always serializes")
    }
}
