//! Finding and starting the child binaries, and the restart thread that starts an estimator again
//! off the 1 kHz monitor.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, sync_channel};

use ipc_types::PerProcess;
use robot_config::Process;
use rt::child::{ChildArgs, ResumePoint};

use super::LaunchError;

type Result<T> = std::result::Result<T, LaunchError>;

/// Where the children's binaries are: `--bin-dir`, else the supervisor's own directory.
pub fn binary_dir(explicit: Option<&Path>) -> Result<PathBuf> {
    match explicit {
        Some(p) => Ok(p.to_path_buf()),
        None => {
            let exe = std::env::current_exe().map_err(LaunchError::OwnExecutable)?;
            Ok(exe.parent().map(Path::to_path_buf).unwrap_or_default())
        }
    }
}

/// Every child binary a run of `cfg` starts exists in `dir` (the bridge's only with the fleet on),
/// or an error that says which is missing and how to build it.
pub fn check_binaries(dir: &Path, cfg: &robot_config::Config) -> Result<()> {
    for p in Process::ALL
        .into_iter()
        .filter(|p| robot_config::processes::is_started(cfg, *p))
    {
        let b = dir.join(p.binary());
        if !b.is_file() {
            return Err(LaunchError::MissingBinary {
                binary: p.binary(),
                path: b.display().to_string(),
            });
        }
    }
    Ok(())
}

/// The executables a run starts, each resolved (what was checked is what runs).
#[derive(Clone, Debug)]
pub struct Binaries {
    /// The directory they were found in, resolved.
    pub dir: PathBuf,
    /// Each child's executable.
    pub exe: PerProcess<PathBuf>,
    /// `stack-plot`, which draws latency.png after the run; None when it is not there.
    pub stack_plot: Option<PathBuf>,
}

impl Binaries {
    /// The binaries of `dir` a run of `cfg` starts, each through `trust` (which resolves a path, or
    /// refuses it); one the run does not start is its path as it is, never run.
    pub fn find<E>(
        dir: PathBuf,
        cfg: &robot_config::Config,
        mut trust: impl FnMut(&Path) -> std::result::Result<PathBuf, E>,
    ) -> std::result::Result<Binaries, E> {
        let exe = PerProcess::try_from_fn(|p| {
            let path = dir.join(p.binary());
            match robot_config::processes::is_started(cfg, p) {
                true => trust(&path),
                false => Ok(path),
            }
        })?;
        let plot = dir.join("stack-plot");
        let stack_plot = match plot.is_file() {
            true => Some(trust(&plot)?),
            false => None,
        };
        Ok(Binaries {
            dir,
            exe,
            stack_plot,
        })
    }
}

/// The arguments every child gets.
#[derive(Clone, Debug)]
pub struct ChildLaunch {
    /// Each child's executable, resolved and checked.
    pub exe: PerProcess<PathBuf>,
    pub run_id: String,
    /// In the run's private directory: nobody else can write or swap it.
    pub config_file: PathBuf,
    pub ipc_root: PathBuf,
    pub no_rt: bool,
    /// The run's process record, where every started child is added.
    pub record: PathBuf,
    /// The run's report directory (opened and checked by the supervisor).
    pub report_dir: Option<PathBuf>,
}

impl ChildLaunch {
    fn child_args(&self) -> ChildArgs {
        ChildArgs {
            run_id: self.run_id.clone(),
            config: Some(self.config_file.clone()),
            ipc_root: self.ipc_root.clone(),
            no_rt: self.no_rt,
            report_dir: self.report_dir.clone(),
        }
    }

    /// Starts one child; its stderr goes to the supervisor's. It dies with the thread that starts it.
    pub fn spawn(&self, p: Process) -> Result<Child> {
        self.spawn_with(p, self.child_args().to_args())
    }

    /// Restarts `p` from `point` (its row's `Resume`: the estimator from its last estimates, so the
    /// controller's impedance does not jump back to the initial one).
    pub fn spawn_resuming(&self, p: Process, point: ResumePoint) -> Result<Child> {
        self.spawn_with(p, point.args(self.child_args()))
    }

    fn spawn_with(&self, p: Process, args: Vec<std::ffi::OsString>) -> Result<Child> {
        let shown: Vec<_> = args.iter().map(|a| a.to_string_lossy()).collect();
        let shown = shown.join(" ");
        let mut c = Command::new(&self.exe[p]);
        // Only the supervisor speaks to a service manager (systemd's NotifyAccess=main).
        rt::sys::without_supervisor_env(&mut c);
        c.args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit());
        // A child never outlives the thread that starts it (PR_SET_PDEATHSIG, checked against a
        // parent that died before the child got there).
        rt::sys::die_with_parent(&mut c);
        // The children stay in the supervisor's process group, so one signal to the group reaches the
        // whole stack (a stall test stops and continues it at once). A terminal's Ctrl-C reaches them
        // too, and they ignore SIGINT: the supervisor handles it and stops the robot in order.
        let child = c.spawn().map_err(|cause| LaunchError::Spawn {
            binary: p.binary(),
            cause,
        })?;
        rt::debug!(
            "supervisor: debug: started {} (pid {}) as {} {shown}",
            p.binary(),
            child.id(),
            self.exe[p].display()
        );
        if let Err(e) = super::run_dir::append_record(&self.record, p.name(), child.id() as i32) {
            rt::warn!(
                "supervisor: warning: cannot record {} in the run's record: {e}",
                p.name()
            );
        }
        Ok(child)
    }
}

/// The thread that restarts the processes the table marks Restart: forking and exec'ing allocate, so the 1 kHz monitor only
/// asks (a bounded, preallocated channel) and takes the started child when it is there. The thread
/// lives as long as the run: its children die with it.
pub struct Restarter {
    ask: Option<SyncSender<(Process, ResumePoint)>>,
    started: Option<Receiver<Result<Child>>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Restarter {
    pub fn spawn(launch: ChildLaunch) -> Result<Restarter> {
        let (ask, asked) = sync_channel::<(Process, ResumePoint)>(4);
        let (give, started) = sync_channel::<Result<Child>>(4);
        let thread = std::thread::Builder::new()
            .name("restart".into())
            .spawn(move || {
                while let Ok((p, point)) = asked.recv() {
                    if let Err(std::sync::mpsc::SendError(Ok(mut c))) =
                        give.send(launch.spawn_resuming(p, point))
                    {
                        // Nobody takes it any more: it does not outlive the run.
                        let _ = c.kill();
                        let _ = c.wait();
                        return;
                    }
                }
            })
            .map_err(|e| LaunchError::Thread("restart", e))?;
        Ok(Restarter {
            ask: Some(ask),
            started: Some(started),
            thread: Some(thread),
        })
    }

    /// Asks for `p` started from `point`; false when the thread is busy or gone. Allocation-free.
    pub fn ask(&self, p: Process, point: ResumePoint) -> bool {
        self.ask
            .as_ref()
            .is_some_and(|a| a.try_send((p, point)).is_ok())
    }

    /// The restarted process, once it is there. Allocation-free.
    pub fn take(&self) -> Option<Result<Child>> {
        match self.started.as_ref()?.try_recv() {
            Ok(r) => Some(r),
            Err(TryRecvError::Empty) => None,
            Err(TryRecvError::Disconnected) => Some(Err(LaunchError::RestartThreadGone)),
        }
    }
}

impl Drop for Restarter {
    /// Ends the thread, and kills and reaps every estimator it started that the monitor did not take
    /// (a restart still under way when the run ended): none outlives the run. (Its death signal
    /// alone is not enough: a child that sets it after the thread ended never gets it.)
    fn drop(&mut self) {
        self.ask = None;
        let kill_handed_over = |started: &Option<Receiver<Result<Child>>>| {
            if let Some(rx) = started {
                while let Ok(r) = rx.try_recv() {
                    if let Ok(mut c) = r {
                        let _ = c.kill();
                        let _ = c.wait();
                    }
                }
            }
        };
        if let Some(t) = self.thread.take() {
            // The thread ends once it has handed over what it was asked for.
            while !t.is_finished() {
                kill_handed_over(&self.started);
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
            let _ = t.join();
        }
        kill_handed_over(&self.started);
        self.started = None;
    }
}
