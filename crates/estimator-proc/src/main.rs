//! estimator-proc: the environment-impedance estimator and duality-principle impedance selector as a
//! process, on its own absolute-deadline clock (100 Hz default). Each period it integrates every plant
//! state buffered since the last one, then publishes the newest impedance profile. The loop, the
//! supervisor's word and the heartbeat are `rt::task`'s; `process` wires the pure estimator and
//! selector to them and to its ports.
mod process;

rt::child_binary!(
    process::EstimatorProcess,
    "The environment-impedance estimator (projection gradient or RLS) and impedance selector. Started by the supervisor.",
    rt::child::EstimatorArgs
);
