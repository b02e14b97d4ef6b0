//! The command-line pieces the stack's binaries share: where the parameters come from, and the usage
//! error (exit code 2, nothing started).

use std::path::PathBuf;
use std::process::ExitCode;

use robot_config::{Config, Preset};

/// Where the parameters come from.
#[derive(clap::Args, Debug, Clone)]
pub struct ConfigArgs {
    /// Parameter preset: `default` (stable at 1 kHz, horizontal plane), `paper` (the paper's literal
    /// values at 1 kHz, where they limit-cycle), `paper-10k` (the paper's values at the 10 kHz they
    /// need) or `vertical` (`default` in the vertical plane, with gravity).
    #[arg(long, default_value = "default")]
    pub preset: Preset,
    /// TOML file merged over the preset (see `supervisor print-config` for every field).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

impl ConfigArgs {
    /// The validated configuration of a run of `duration` s (`Config::validate_run`); exit code 2 on
    /// any error.
    pub fn load(&self, duration: f64) -> Result<Config, ExitCode> {
        let cfg = Config::load(self.preset, self.config.as_deref()).map_err(usage_error)?;
        cfg.validate_run(duration).map_err(usage_error)?;
        Ok(cfg)
    }
}

/// Prints `error: msg` and gives exit code 2 (invalid usage or config, nothing started).
pub fn usage_error(msg: impl std::fmt::Display) -> ExitCode {
    crate::say!("error: {msg}");
    ExitCode::from(2)
}
