//! Shared enums, sent on the wire as `u8` with checked conversions.

macro_rules! wire_enum {
    ($(#[$m:meta])* $name:ident { $($(#[$vm:meta])* $v:ident = $n:expr),+ $(,)? }) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[repr(u8)]
        pub enum $name { $($(#[$vm])* $v = $n),+ }
        impl $name {
            /// The variant of a wire value, `None` for an unknown one.
            pub fn from_wire(v: u8) -> Option<Self> {
                match v { $($n => Some($name::$v),)+ _ => None }
            }
            pub fn wire(self) -> u8 { self as u8 }
            pub fn name(self) -> &'static str {
                match self { $($name::$v => stringify!($v)),+ }
            }
        }
    };
}

wire_enum!(
    /// The plant drive's mode, reported in every state.
    DriveMode {
        Running = 0,
        /// Controlled stop in progress.
        Braking = 1,
        /// Joints still and held.
        Held = 2,
    }
);

wire_enum!(
    /// Why the plant brakes.
    BrakeCause {
        None = 0,
        Commanded = 1,
        CommandTimeout = 2,
        InvalidCommand = 3,
        HeartbeatLost = 4,
        OutOfWorkspace = 5,
    }
);

wire_enum!(
    /// What the supervisor tells every child.
    SupervisorMode {
        /// Children are up; the plant holds the robot and waits.
        Standby = 0,
        /// Run the control loop.
        Run = 1,
        /// Brake now (latched).
        SafeStop = 2,
        /// The run is over: stop in order and exit.
        Shutdown = 3,
    }
);

wire_enum!(
    /// Why a child ended its run, in its last heartbeat (`Heartbeat::end_cause`), so the supervisor can
    /// say who ended it and why.
    EndCause {
        /// Still running (every heartbeat but the last).
        Running = 0,
        /// The supervisor said Shutdown.
        Shutdown = 1,
        /// SIGTERM.
        Terminated = 2,
        /// The supervisor's heartbeat was silent for the heartbeat timeout of this child's own loop
        /// ticks (`Heartbeat::supervisor_silent_ns` says how long).
        SupervisorLost = 3,
        /// The supervisor process is gone (this child was handed to another parent).
        Orphaned = 4,
        /// The supervisor speaks another protocol version.
        ProtocolMismatch = 5,
        /// The plant braked and held the robot (for the cause in its state), and ended.
        Braked = 6,
    }
);

wire_enum!(
    /// A child's life-cycle state, in its heartbeat.
    ChildState {
        Starting = 0,
        /// Services open, waiting for `Run`.
        Ready = 1,
        Running = 2,
        Stopping = 3,
    }
);

/// The three child processes: on the wire (the heartbeat's `process`), in service names, in the config
/// (`faults.inject[].target`) and on the command line. The one enum of them; it indexes every
/// per-process array (`process as usize`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
#[repr(u8)]
pub enum Process {
    Plant = 0,
    Controller = 1,
    Estimator = 2,
}

impl Process {
    pub const ALL: [Process; 3] = [Process::Plant, Process::Controller, Process::Estimator];
    /// The variant of a wire value, `None` for an unknown one.
    pub fn from_wire(v: u8) -> Option<Self> {
        Process::ALL.get(v as usize).copied()
    }
    pub fn wire(self) -> u8 {
        self as u8
    }
    /// Short name: messages, service names, CLI options.
    pub fn name(self) -> &'static str {
        match self {
            Process::Plant => "plant",
            Process::Controller => "controller",
            Process::Estimator => "estimator",
        }
    }
    /// The binary's name.
    pub fn binary(self) -> &'static str {
        match self {
            Process::Plant => "plant-proc",
            Process::Controller => "controller-proc",
            Process::Estimator => "estimator-proc",
        }
    }
}

impl std::str::FromStr for Process {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Process::ALL
            .into_iter()
            .find(|p| s == p.name() || s == p.binary())
            .ok_or_else(|| {
                format!("unknown process '{s}' (expected plant, controller or estimator)")
            })
    }
}

wire_enum!(
    /// Why a safe stop was triggered.
    StopReason {
        None = 0,
        TdeErrorSaturated = 1,
        AdaptiveGainSaturated = 2,
        CommandDeadlineMissed = 3,
        PlantDied = 4,
        ControllerDied = 5,
        EstimatorRestartsExhausted = 6,
        ChildHung = 7,
        NonFiniteValue = 8,
        PlantBrakedOnItsOwn = 9,
        ProtocolMismatch = 11,
    }
);
