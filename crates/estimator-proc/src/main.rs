//! estimator-proc: the environment-impedance estimator and duality-principle impedance selector as a
//! process, on its own absolute-deadline clock (100 Hz default). Each period it integrates every plant
//! state buffered since the last one, then publishes the newest impedance profile. The loop, the
//! supervisor's word and the heartbeat are `rt::task`'s; `process` wires the pure estimator and
//! selector to them and to its ports.

mod process;

use rt::child::{ChildArgs, EstimatorArgs};

/// The environment-impedance estimator (projection gradient or RLS) and impedance selector.
/// Started by the supervisor.
#[derive(clap::Parser)]
#[command(version, about)]
struct Args {
    #[command(flatten)]
    est: EstimatorArgs,
}

impl AsRef<ChildArgs> for Args {
    fn as_ref(&self) -> &ChildArgs {
        &self.est.child
    }
}

rt::child_main!(process::EstimatorProcess);
