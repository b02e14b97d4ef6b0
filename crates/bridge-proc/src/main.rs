//! bridge-proc: the fleet bridge. It reads the stack's iceoryx2 services (the states, commands,
//! profiles and heartbeats, the supervisor's status and events) in a loop of its own, which hands
//! what it read to a Zenoh thread over a bounded queue (never waiting on it), and that thread
//! publishes them under `robot-stack/<robot>/<run id>/...` and answers the queries for the run's
//! config, its report.json and its runs. Never critical: it runs at normal priority off the
//! control CPU, and its death, hang or silence never touch the robot (the process table).
mod gate;
mod link;
mod process;

rt::child_binary!(
    process::BridgeProcess,
    "The fleet bridge: the run's iceoryx2 services to Zenoh. Started by the supervisor when the fleet is on."
);
