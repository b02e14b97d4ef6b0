//! The command-line pieces the stack's binaries share: where the parameters come from, and the usage
//! error (exit code 2, nothing started).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use robot_config::trust::{Expect, Why, trusted_path};
use robot_config::{Config, Preset};

/// Where the parameters come from.
#[derive(clap::Args, Debug, Clone)]
pub struct ConfigArgs {
    /// Parameter preset: `default` (stable at 1 kHz, horizontal plane), `paper` (the paper's literal
    /// values at 1 kHz, where they limit-cycle), `paper-10k` (the paper's values at the 10 kHz they
    /// need) or `vertical` (`default` in the vertical plane, with gravity).
    #[arg(long, default_value = "default")]
    pub preset: Preset,
    /// TOML file merged over the preset (see `supervisor print-config` for every field). It must
    /// be owned by root or by this user and writable by nobody else, as must every directory on the
    /// way (refused otherwise, exit 2; `--allow-foreign` makes that a warning).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Accept a `--config` file (and, for `supervisor run`, a `--bin-dir` or child binary) that
    /// another user owns or could have written, with a warning instead of a refusal. As root, that
    /// user's file then decides what runs next to the robot.
    #[arg(long)]
    pub allow_foreign: bool,
}

impl ConfigArgs {
    /// The validated configuration of a run of `duration` s (`Config::validate_run`); exit code 2 on
    /// any error.
    pub fn load(&self, duration: f64) -> Result<Config, ExitCode> {
        // Checked, then read as named: a symlink at its end is refused by the reader.
        if let Some(p) = &self.config {
            self.trusted("--config", p, Expect::File)?;
        }
        let cfg = Config::load(self.preset, self.config.as_deref()).map_err(usage_error)?;
        cfg.validate_run(duration).map_err(usage_error)?;
        Ok(cfg)
    }

    /// `path` resolved, once [`trusted_path`] trusts it; else exit 2 naming `option` and the
    /// component at fault, or with `--allow-foreign` a warning and the path as it is. A path that
    /// cannot be read, or is of the wrong kind, is left to its reader, which says so in its words.
    pub fn trusted(&self, option: &str, path: &Path, expect: Expect) -> Result<PathBuf, ExitCode> {
        trusted_or_refused(option, path, expect, self.allow_foreign)
    }
}

/// See [`ConfigArgs::trusted`]: `path` resolved when trusted; refused (exit 2) when another user
/// could have written it, unless `allow_foreign` (then a warning).
pub fn trusted_or_refused(
    option: &str,
    path: &Path,
    expect: Expect,
    allow_foreign: bool,
) -> Result<PathBuf, ExitCode> {
    let e = match trusted_path(path, expect) {
        Ok(p) => return Ok(p),
        Err(e) => e,
    };
    if matches!(e.why, Why::Io(_) | Why::NotAFile | Why::NotADirectory) {
        return Ok(path.to_path_buf());
    }
    if allow_foreign {
        crate::warn!(
            "warning: {option} {}: {e}: accepted (--allow-foreign)",
            path.display()
        );
        return Ok(path.to_path_buf());
    }
    Err(usage_error(format!(
        "{option} {}: {e}: refused (it must be owned by root or by this user and writable by \
         nobody else, and so must every directory above it unless sticky; --allow-foreign accepts \
         it with a warning)",
        path.display()
    )))
}

/// Prints `error: msg` and gives exit code 2 (invalid usage or config, nothing started).
pub fn usage_error(msg: impl std::fmt::Display) -> ExitCode {
    crate::error!("error: {msg}");
    ExitCode::from(2)
}
