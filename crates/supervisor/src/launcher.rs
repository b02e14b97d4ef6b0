//! Finding and starting the child binaries.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use anyhow::{Context, Result, bail};
use robot_config::Process;

/// Where the children's binaries are: `--bin-dir`, else the supervisor's own directory.
pub fn binary_dir(explicit: Option<&Path>) -> Result<PathBuf> {
    match explicit {
        Some(p) => Ok(p.to_path_buf()),
        None => {
            let exe =
                std::env::current_exe().context("locating the supervisor's own executable")?;
            Ok(exe.parent().map(Path::to_path_buf).unwrap_or_default())
        }
    }
}

/// Every child binary exists in `dir`, or an error that says which is missing and how to build it.
pub fn check_binaries(dir: &Path) -> Result<()> {
    for p in Process::ALL {
        let b = dir.join(p.binary());
        if !b.is_file() {
            bail!(
                "cannot find the {} binary at {} (build every binary with `cargo build --release`, \
                 or point --bin-dir at the directory that holds them)",
                p.binary(),
                b.display()
            );
        }
    }
    Ok(())
}

/// The arguments every child gets.
pub struct ChildLaunch<'a> {
    pub bin_dir: &'a Path,
    pub prefix: &'a str,
    pub config_file: &'a Path,
    pub ipc_root: &'a Path,
    pub no_rt: bool,
}

impl ChildLaunch<'_> {
    /// Starts one child; its stderr goes to the supervisor's.
    pub fn spawn(&self, p: Process) -> Result<Child> {
        self.spawn_with(p, &[])
    }

    /// Restarts the estimator from the last estimates (k_x, k_y) and (d_x, d_y), so the controller's
    /// impedance does not jump back to the initial one.
    pub fn spawn_estimator_resuming(&self, estimate: [[f64; 2]; 2]) -> Result<Child> {
        let v = format!(
            "{},{},{},{}",
            estimate[0][0], estimate[0][1], estimate[1][0], estimate[1][1]
        );
        self.spawn_with(Process::Estimator, &["--resume-estimate", &v])
    }

    fn spawn_with(&self, p: Process, extra: &[&str]) -> Result<Child> {
        let args = rt::child::ChildArgs {
            prefix: self.prefix.to_string(),
            config: Some(self.config_file.to_path_buf()),
            ipc_root: self.ipc_root.to_path_buf(),
            no_rt: self.no_rt,
        };
        let mut c = Command::new(self.bin_dir.join(p.binary()));
        c.args(args.to_args())
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit());
        // The children stay in the supervisor's process group, so one signal to the group reaches the
        // whole stack (a stall test stops and continues it at once). A terminal's Ctrl-C reaches them
        // too, and they ignore SIGINT: the supervisor handles it and stops the robot in order.
        c.spawn()
            .with_context(|| format!("starting {}", p.binary()))
    }
}
