//! controller-proc: the 1 kHz adaptive robust admittance controller (TDE) as a process. Paced by the
//! plant's state notification, it answers each state with one command, computed from the newest
//! impedance profile the estimator published. The loop, the supervisor's word and the heartbeat are
//! `rt::task`'s; `process` wires the pure `AdmittanceController` to them and to its ports.
mod process;

rt::child_binary!(
    process::ControllerProcess,
    "The adaptive robust admittance controller with time-delay estimation. Started by the supervisor."
);
