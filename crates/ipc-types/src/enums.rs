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
        impl crate::recorded::Named for $name {
            const NAMES: &'static [&'static str] = &[$(stringify!($v)),+];
            fn from_wire(v: u8) -> Option<Self> { $name::from_wire(v) }
            fn name(self) -> &'static str { $name::name(self) }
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

/// The child processes: on the wire (the heartbeat's `process`), in service names, in the config
/// (`faults.inject[].target`) and on the command line. The one enum of them; [`PerProcess`] holds one
/// value of each, and the process table (`robot_config::processes`) every fact about them.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "kebab-case")]
#[repr(u8)]
pub enum Process {
    Plant = 0,
    Controller = 1,
    Estimator = 2,
    /// The fleet bridge: the stack's services to Zenoh (never critical; started only when the fleet
    /// is on).
    Bridge = 3,
}

/// Each process's short name (messages, service names, CLI options, report keys) and binary.
const PROCESS_NAMES: [(&str, &str); Process::COUNT] = [
    ("plant", "plant-proc"),
    ("controller", "controller-proc"),
    ("estimator", "estimator-proc"),
    ("bridge", "bridge-proc"),
];

impl Process {
    pub const COUNT: usize = 4;
    pub const ALL: [Process; Process::COUNT] = [
        Process::Plant,
        Process::Controller,
        Process::Estimator,
        Process::Bridge,
    ];
    /// The variant of a wire value, `None` for an unknown one.
    pub fn from_wire(v: u8) -> Option<Self> {
        Process::ALL.get(v as usize).copied()
    }
    pub fn wire(self) -> u8 {
        self as u8
    }
    /// Short name: messages, service names, CLI options.
    pub fn name(self) -> &'static str {
        PROCESS_NAMES[self as usize].0
    }
    /// The binary's name.
    pub fn binary(self) -> &'static str {
        PROCESS_NAMES[self as usize].1
    }
}

/// The short names, in wire order (from [`PROCESS_NAMES`]).
const SHORT_NAMES: [&str; Process::COUNT] = {
    let mut n = [""; Process::COUNT];
    let mut i = 0;
    while i < Process::COUNT {
        n[i] = PROCESS_NAMES[i].0;
        i += 1;
    }
    n
};

impl crate::recorded::Named for Process {
    const NAMES: &'static [&'static str] = &SHORT_NAMES;
    fn from_wire(v: u8) -> Option<Self> {
        Process::from_wire(v)
    }
    fn name(self) -> &'static str {
        Process::name(self)
    }
}

/// A name that is no process of the stack.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown process '{name}' (expected one of {expected})")]
pub struct UnknownProcess {
    pub name: String,
    pub expected: String,
}

impl std::str::FromStr for Process {
    type Err = UnknownProcess;
    fn from_str(s: &str) -> Result<Self, UnknownProcess> {
        Process::ALL
            .into_iter()
            .find(|p| s == p.name() || s == p.binary())
            .ok_or_else(|| {
                let names: Vec<&str> = Process::ALL.iter().map(|p| p.name()).collect();
                UnknownProcess {
                    name: s.to_string(),
                    expected: names.join(", "),
                }
            })
    }
}

/// The stack's periodic and paced loops: each child's, and the supervisor's monitor. CPU placement and
/// priorities are per loop ([`PerLoop`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Loop {
    Plant = 0,
    Controller = 1,
    Estimator = 2,
    Bridge = 3,
    /// The supervisor's 1 kHz monitor.
    Monitor = 4,
}

impl Loop {
    pub const COUNT: usize = 5;
    pub const ALL: [Loop; Loop::COUNT] = [
        Loop::Plant,
        Loop::Controller,
        Loop::Estimator,
        Loop::Bridge,
        Loop::Monitor,
    ];
    /// The loop of a child process.
    pub fn of(p: Process) -> Loop {
        Loop::ALL[p as usize]
    }
    /// The child process whose loop this is (None: the monitor).
    pub fn process(self) -> Option<Process> {
        Process::ALL.get(self as usize).copied()
    }
    /// Short name: the config's `realtime.<name>_priority`, `realtime.<name>_cpu`, and report keys.
    pub fn name(self) -> &'static str {
        self.process().map_or("monitor", Process::name)
    }
}

macro_rules! per {
    ($(#[$m:meta])* $per:ident, $key:ident, $n:expr, $($alias:literal => $canon:literal),*) => {
        $(#[$m])*
        #[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
        pub struct $per<T>(pub [T; $n]);

        impl<T> $per<T> {
            /// One value per key, from `f`.
            pub fn from_fn(mut f: impl FnMut($key) -> T) -> Self {
                $per(std::array::from_fn(|i| f($key::ALL[i])))
            }
            /// One value per key, from `f`, or its first error.
            pub fn try_from_fn<E>(mut f: impl FnMut($key) -> Result<T, E>) -> Result<Self, E> {
                let mut v = Vec::with_capacity($n);
                for k in $key::ALL {
                    v.push(f(k)?);
                }
                match v.try_into() {
                    Ok(a) => Ok($per(a)),
                    Err(_) => unreachable!("one value per key"),
                }
            }
            pub fn iter(&self) -> impl Iterator<Item = ($key, &T)> {
                $key::ALL.into_iter().zip(self.0.iter())
            }
            pub fn iter_mut(&mut self) -> impl Iterator<Item = ($key, &mut T)> {
                $key::ALL.into_iter().zip(self.0.iter_mut())
            }
            pub fn values(&self) -> impl Iterator<Item = &T> {
                self.0.iter()
            }
            pub fn map<U>(self, f: impl FnMut(T) -> U) -> $per<U> {
                $per(self.0.map(f))
            }
        }

        impl<T> std::ops::Index<$key> for $per<T> {
            type Output = T;
            fn index(&self, k: $key) -> &T {
                &self.0[k as usize]
            }
        }

        impl<T> std::ops::IndexMut<$key> for $per<T> {
            fn index_mut(&mut self, k: $key) -> &mut T {
                &mut self.0[k as usize]
            }
        }

        /// A map keyed by name (`{"plant": ..., ...}`).
        impl<T: serde::Serialize> serde::Serialize for $per<T> {
            fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                use serde::ser::SerializeMap as _;
                let mut m = s.serialize_map(Some($n))?;
                for (k, v) in self.iter() {
                    m.serialize_entry(k.name(), v)?;
                }
                m.end()
            }
        }

        /// A map keyed by name; a key that is missing takes its default, an unknown one is refused.
        impl<'de, T: serde::Deserialize<'de> + Default> serde::Deserialize<'de> for $per<T> {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                let m = std::collections::BTreeMap::<String, T>::deserialize(d)?;
                let mut out = $per::<T>::default();
                for (k, v) in m {
                    let k = match k.as_str() {
                        $($alias => $canon,)*
                        other => other,
                    };
                    let key = $key::ALL
                        .into_iter()
                        .find(|x| x.name() == k)
                        .ok_or_else(|| serde::de::Error::custom(format!("unknown key '{k}'")))?;
                    out[key] = v;
                }
                Ok(out)
            }
        }
    };
}

per!(
    /// One value per child process, indexed by [`Process`]: the one shape of every per-process array.
    PerProcess, Process, Process::COUNT,
);
per!(
    /// One value per loop, indexed by [`Loop`] (reports of schema 3 and older named the monitor
    /// `supervisor_monitor`: read as `monitor`).
    PerLoop, Loop, Loop::COUNT, "supervisor_monitor" => "monitor"
);
