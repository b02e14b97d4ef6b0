//! plant-proc: the simulated robot as a process, the stand-in for the hardware and the clock master.
//! Every period, on an absolute CLOCK_MONOTONIC deadline, it applies the command that answers the
//! previous state, integrates one period, publishes the state and wakes the controller; it brakes by
//! itself on command timeout, invalid command, the supervisor's word, or its silence. The loop, the
//! supervisor's word and the heartbeat are `rt::task`'s; `process` wires the pure `PlantDriver` to
//! them and to its `ports`.
mod ports;
mod process;

rt::child_binary!(
    process::PlantProcess,
    "The simulated five-bar robot (Table 1), its friction and environment, at 1 kHz. Started by the supervisor."
);
