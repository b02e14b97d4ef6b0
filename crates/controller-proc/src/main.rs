//! controller-proc: the 1 kHz adaptive robust admittance controller (TDE) as a process. Paced by the
//! plant's state notification, it answers each state with one command, computed from the newest
//! impedance profile the estimator published. The loop, the supervisor's word and the heartbeat are
//! `rt::task`'s; `process` wires the pure `AdmittanceController` to them and to its ports.

mod process;

use rt::child::ChildArgs;

/// The adaptive robust admittance controller with time-delay estimation. Started by the supervisor.
#[derive(clap::Parser)]
#[command(version, about)]
struct Args {
    #[command(flatten)]
    child: ChildArgs,
}

impl AsRef<ChildArgs> for Args {
    fn as_ref(&self) -> &ChildArgs {
        &self.child
    }
}

rt::child_main!(process::ControllerProcess);
