//! The messages. Sizes and field offsets are asserted in the tests below: a change is a protocol change.
//! Each recorded field declares its protobuf number (`x-protobuf-field`, the recording's schema):
//! fixed once given, a new field takes the next free one and a removed field's is never reused.

use iceoryx2::prelude::*;

use crate::recorded::{by_name, flag, names, none_if_max};
use crate::{BrakeCause, ChildState, DriveMode, EndCause, PROTOCOL_VERSION, Process, Versioned};

macro_rules! versioned {
    ($t:ty, $name:expr) => {
        impl Versioned for $t {
            const NAME: &'static str = $name;
            fn protocol_version(&self) -> u32 {
                self.protocol_version
            }
        }
    };
}

/// The plant's state after one period, with the stamps of that period (plant -> all).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, serde::Serialize, schemars::JsonSchema)]
#[type_name("robot_stack::PlantState")]
#[repr(C)]
pub struct PlantState {
    /// The version of the message contract (`PROTOCOL_VERSION`).
    #[schemars(extend("x-protobuf-field" = 13))]
    pub protocol_version: u32,
    /// The drive's mode (`DriveMode` on the wire).
    #[serde(serialize_with = "by_name::<DriveMode, _>")]
    #[schemars(schema_with = "names::<DriveMode>")]
    #[schemars(extend("x-protobuf-field" = 10))]
    pub mode: u8,
    /// Why the drive brakes, `None` while it runs (`BrakeCause` on the wire).
    #[serde(serialize_with = "by_name::<BrakeCause, _>")]
    #[schemars(schema_with = "names::<BrakeCause>")]
    #[schemars(extend("x-protobuf-field" = 4))]
    pub brake_cause: u8,
    #[serde(skip)]
    pub _pad: [u8; 2],
    /// Tick number k, from 0 at arming.
    #[schemars(extend("x-protobuf-field" = 18))]
    pub seq: u64,
    /// Simulated time, s.
    #[schemars(extend("x-protobuf-field" = 20))]
    pub t: f64,
    /// Measured position of A0, m.
    #[schemars(extend("x-protobuf-field" = 26))]
    pub x: [f64; 2],
    /// Measured velocity of A0, m/s.
    #[schemars(extend("x-protobuf-field" = 24))]
    pub v: [f64; 2],
    /// Force-sensor reading f_h, N.
    #[schemars(extend("x-protobuf-field" = 6))]
    pub f_sensor: [f64; 2],
    /// Motor torques applied over the last period, N m.
    #[schemars(extend("x-protobuf-field" = 21))]
    pub tau: [f64; 2],
    /// Cartesian force the motors applied, N.
    #[schemars(extend("x-protobuf-field" = 23))]
    pub u_applied: [f64; 2],
    /// The absolute CLOCK_MONOTONIC deadline the plant slept for, ns (wake minus it is the honest wake
    /// latency, however late).
    #[schemars(extend("x-protobuf-field" = 22))]
    pub tick_ns: u64,
    /// Actual wake-up, ns (the state is sampled here).
    #[schemars(extend("x-protobuf-field" = 25))]
    pub wake_ns: u64,
    /// When this state was published, ns.
    #[schemars(extend("x-protobuf-field" = 14))]
    pub publish_ns: u64,
    /// Seq of the state that the command applied in this period answered (u64::MAX on the wire,
    /// null recorded: none).
    #[serde(serialize_with = "none_if_max")]
    #[schemars(with = "Option<u64>")]
    #[schemars(extend("x-protobuf-field" = 2))]
    pub applied_command_seq: u64,
    /// Publish stamp of that command, ns (0: none).
    #[schemars(extend("x-protobuf-field" = 1))]
    pub applied_command_publish_ns: u64,
    /// Commands missed so far (a period without a fresh answer), total.
    #[schemars(extend("x-protobuf-field" = 9))]
    pub missed_commands: u64,
    /// Current run of consecutive misses.
    #[schemars(extend("x-protobuf-field" = 8))]
    pub miss_streak: u32,
    /// Longest run of consecutive misses so far.
    #[schemars(extend("x-protobuf-field" = 7))]
    pub max_miss_streak: u32,
    /// Wake-ups more than one period late (what became of the missed periods is `timing.overrun`).
    #[schemars(extend("x-protobuf-field" = 12))]
    pub overruns: u64,
    /// States published so far, this one included (gaps seen by a reader are lost telemetry).
    #[schemars(extend("x-protobuf-field" = 15))]
    pub published: u64,
    /// The next deadline the plant sleeps for, ns: the tick a command answering this state must beat.
    #[schemars(extend("x-protobuf-field" = 11))]
    pub next_tick_ns: u64,
    /// Seq of the tick at which the drive began to brake (u64::MAX on the wire, null recorded:
    /// running).
    #[serde(serialize_with = "none_if_max")]
    #[schemars(with = "Option<u64>")]
    #[schemars(extend("x-protobuf-field" = 5))]
    pub brake_seq: u64,
    /// The count that tripped the plant's own brake, in executed ticks: ticks without a fresh command
    /// (CommandTimeout) or without a new supervisor heartbeat (HeartbeatLost); 0 for other causes.
    #[schemars(extend("x-protobuf-field" = 3))]
    pub brake_after_ticks: u32,
    /// Plant wake-ups two periods or more late so far (stalls).
    #[schemars(extend("x-protobuf-field" = 19))]
    pub stalls: u32,
    /// Ticks each motor spent at its torque limit (its torque clipped), total.
    #[schemars(extend("x-protobuf-field" = 16))]
    pub saturated_ticks: [u64; 2],
    /// Current run of consecutive ticks each motor is at its limit (0: not at it now).
    #[schemars(extend("x-protobuf-field" = 17))]
    pub saturation_streak: [u32; 2],
}
versioned!(PlantState, "PlantState");

/// The controller's answer to one plant state (controller -> plant, supervisor).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, serde::Serialize, schemars::JsonSchema)]
#[type_name("robot_stack::ControlCommand")]
#[repr(C)]
pub struct ControlCommand {
    /// The version of the message contract (`PROTOCOL_VERSION`).
    #[schemars(extend("x-protobuf-field" = 8))]
    pub protocol_version: u32,
    #[serde(skip)]
    pub _pad: u32,
    /// Seq of the state this command answers.
    #[schemars(extend("x-protobuf-field" = 11))]
    pub seq: u64,
    /// Cartesian force command u (30), N.
    #[schemars(extend("x-protobuf-field" = 15))]
    pub u: [f64; 2],
    /// The answered state's sample stamp (the plant's wake-up), CLOCK_MONOTONIC, ns.
    #[schemars(extend("x-protobuf-field" = 13))]
    pub state_wake_ns: u64,
    /// The answered state's publish stamp, CLOCK_MONOTONIC, ns.
    #[schemars(extend("x-protobuf-field" = 12))]
    pub state_publish_ns: u64,
    /// The controller's wake-up, CLOCK_MONOTONIC, ns.
    #[schemars(extend("x-protobuf-field" = 16))]
    pub wake_ns: u64,
    /// This command's publish stamp, CLOCK_MONOTONIC, ns.
    #[schemars(extend("x-protobuf-field" = 9))]
    pub publish_ns: u64,
    /// TDE error (33) of the previous period, m/s^2.
    #[schemars(extend("x-protobuf-field" = 14))]
    pub tde_error: [f64; 2],
    /// Adaptive gains W_ii (36), m/s^2.
    #[schemars(extend("x-protobuf-field" = 1))]
    pub adaptive_gain: [f64; 2],
    /// Admittance-trajectory tracking error e_r (25), m.
    #[schemars(extend("x-protobuf-field" = 2))]
    pub admittance_error: [f64; 2],
    /// Admittance trajectory x_r (24), m.
    #[schemars(extend("x-protobuf-field" = 3))]
    pub admittance_trajectory: [f64; 2],
    /// Desired trajectory x_d, m.
    #[schemars(extend("x-protobuf-field" = 5))]
    pub desired_trajectory: [f64; 2],
    /// Desired force f_d (5), N.
    #[schemars(extend("x-protobuf-field" = 4))]
    pub desired_force: [f64; 2],
    /// Filtered error r (26), m/s.
    #[schemars(extend("x-protobuf-field" = 6))]
    pub filtered_error: [f64; 2],
    /// Seq of the impedance profile in use (u64::MAX on the wire, null recorded: none yet).
    #[serde(serialize_with = "none_if_max")]
    #[schemars(with = "Option<u64>")]
    #[schemars(extend("x-protobuf-field" = 7))]
    pub impedance_seq: u64,
    /// Commands published so far, this one included.
    #[schemars(extend("x-protobuf-field" = 10))]
    pub published: u64,
}
versioned!(ControlCommand, "ControlCommand");

/// The estimator's newest environment estimate and the impedance chosen from it (estimator -> all).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, serde::Serialize, schemars::JsonSchema)]
#[type_name("robot_stack::ImpedanceProfile")]
#[repr(C)]
pub struct ImpedanceProfile {
    /// The version of the message contract (`PROTOCOL_VERSION`).
    #[schemars(extend("x-protobuf-field" = 6))]
    pub protocol_version: u32,
    /// Plant states integrated since the last profile.
    #[schemars(extend("x-protobuf-field" = 7))]
    pub samples: u32,
    /// Profile number, from 0.
    #[schemars(extend("x-protobuf-field" = 8))]
    pub seq: u64,
    /// Simulated time of the newest sample used, s.
    #[schemars(extend("x-protobuf-field" = 10))]
    pub t: f64,
    /// Estimated environment stiffness k_hat_e (8)-(14), N/m.
    #[schemars(extend("x-protobuf-field" = 9))]
    pub stiffness_estimate: [f64; 2],
    /// Estimated environment damping d_hat_e (8)-(14), N s/m.
    #[schemars(extend("x-protobuf-field" = 1))]
    pub damping_estimate: [f64; 2],
    /// Desired robot stiffness k_d (21), N/m.
    #[schemars(extend("x-protobuf-field" = 4))]
    pub desired_stiffness: [f64; 2],
    /// Desired robot damping d_d (22), N s/m.
    #[schemars(extend("x-protobuf-field" = 2))]
    pub desired_damping: [f64; 2],
    /// Desired robot mass m_d, kg.
    #[schemars(extend("x-protobuf-field" = 3))]
    pub desired_mass: [f64; 2],
    /// Scheduled wake-up of this estimator period, CLOCK_MONOTONIC, ns.
    #[schemars(extend("x-protobuf-field" = 11))]
    pub tick_ns: u64,
    /// Actual wake-up of this estimator period, CLOCK_MONOTONIC, ns.
    #[schemars(extend("x-protobuf-field" = 12))]
    pub wake_ns: u64,
    /// Plant states lost (gaps in seq) so far.
    #[schemars(extend("x-protobuf-field" = 5))]
    pub lost_samples: u64,
    /// Plant states integrated since this estimator started, this period's `samples` included (a
    /// replay that begins at a later profile begins from the initial estimator when the states
    /// before it are 0).
    #[schemars(extend("x-protobuf-field" = 15))]
    pub integrated_samples: u64,
    /// Seq of the first plant state this period drained (u64::MAX on the wire, null recorded:
    /// none): from it to `last_state_seq`, the states it read, the running ones of which it
    /// integrated (what a replay feeds the estimator).
    #[serde(serialize_with = "none_if_max")]
    #[schemars(with = "Option<u64>")]
    #[schemars(extend("x-protobuf-field" = 14))]
    pub first_state_seq: u64,
    /// Seq of the newest plant state this period drained (u64::MAX on the wire, null recorded:
    /// none).
    #[serde(serialize_with = "none_if_max")]
    #[schemars(with = "Option<u64>")]
    #[schemars(extend("x-protobuf-field" = 13))]
    pub last_state_seq: u64,
}
versioned!(ImpedanceProfile, "ImpedanceProfile");

/// The supervisor's word to every child, and its heartbeat (supervisor -> all).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, serde::Serialize, schemars::JsonSchema)]
#[type_name("robot_stack::SupervisorCommand")]
#[repr(C)]
pub struct SupervisorCommand {
    /// The version of the message contract (`PROTOCOL_VERSION`).
    pub protocol_version: u32,
    /// `SupervisorMode` on the wire.
    pub mode: u8,
    /// Fault injection: the controller publishes NaN commands while set.
    pub inject_nan_command: u8,
    pub _pad: [u8; 2],
    pub seq: u64,
    pub stamp_ns: u64,
    /// The arming instant (CLOCK_MONOTONIC, ns; 0 before): the origin of every loop's deadline grid,
    /// so each loop keeps its configured phase after the plant's tick.
    pub armed_ns: u64,
}
versioned!(SupervisorCommand, "SupervisorCommand");

/// A child's heartbeat (child -> supervisor), every [`crate::HEARTBEAT_PERIOD_NS`] while its loop runs.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, serde::Serialize, schemars::JsonSchema)]
#[type_name("robot_stack::Heartbeat")]
#[repr(C)]
pub struct Heartbeat {
    /// The version of the message contract (`PROTOCOL_VERSION`).
    #[schemars(extend("x-protobuf-field" = 10))]
    pub protocol_version: u32,
    /// The process that sends it (`Process` on the wire).
    #[serde(serialize_with = "by_name::<Process, _>")]
    #[schemars(schema_with = "names::<Process>")]
    #[schemars(extend("x-protobuf-field" = 9))]
    pub process: u8,
    /// Its life-cycle state (`ChildState` on the wire).
    #[serde(serialize_with = "by_name::<ChildState, _>")]
    #[schemars(schema_with = "names::<ChildState>")]
    #[schemars(extend("x-protobuf-field" = 13))]
    pub state: u8,
    /// SCHED_FIFO granted.
    #[serde(serialize_with = "flag")]
    #[schemars(with = "bool")]
    #[schemars(extend("x-protobuf-field" = 2))]
    pub fifo: u8,
    /// Memory locked (mlockall).
    #[serde(serialize_with = "flag")]
    #[schemars(with = "bool")]
    #[schemars(extend("x-protobuf-field" = 6))]
    pub mlocked: u8,
    /// Its process id.
    #[schemars(extend("x-protobuf-field" = 8))]
    pub pid: u32,
    /// Why the child ended (its last heartbeat; `Running` before; `EndCause` on the wire).
    #[serde(serialize_with = "by_name::<EndCause, _>")]
    #[schemars(schema_with = "names::<EndCause>")]
    #[schemars(extend("x-protobuf-field" = 1))]
    pub end_cause: u8,
    #[serde(skip)]
    pub _pad: [u8; 3],
    /// Heartbeat number, from 0.
    #[schemars(extend("x-protobuf-field" = 11))]
    pub seq: u64,
    /// When it was sent, CLOCK_MONOTONIC, ns.
    #[schemars(extend("x-protobuf-field" = 12))]
    pub stamp_ns: u64,
    /// Loop iterations so far.
    #[schemars(extend("x-protobuf-field" = 5))]
    pub iterations: u64,
    /// Overruns so far (deadline misses of the loop itself).
    #[schemars(extend("x-protobuf-field" = 7))]
    pub overruns: u64,
    /// Heap allocations made by our code inside the hot loop so far (must stay 0).
    #[schemars(extend("x-protobuf-field" = 3))]
    pub hot_loop_allocations: u64,
    /// Heap allocations made inside iceoryx2 calls of the hot loop so far (one per sample sent).
    #[schemars(extend("x-protobuf-field" = 4))]
    pub ipc_allocations: u64,
    /// The child's own loop time since the supervisor's newest message, ns (how long it had been
    /// silent when an `EndCause::SupervisorLost` child ended).
    #[schemars(extend("x-protobuf-field" = 14))]
    pub supervisor_silent_ns: u64,
}
versioned!(Heartbeat, "Heartbeat");

/// The most bytes of JSON a [`SupervisorJson`] carries.
pub const SUPERVISOR_JSON_CAPACITY: usize = 16 * 1024;

/// One of the supervisor's JSON texts (supervisor -> bridge): a status message
/// (`Service::SupervisorStatus`, once a second) or an event (`Service::SupervisorEvents`, as the
/// recording's events channel has it). Sent whole or not at all: a text longer than the capacity is
/// counted by the supervisor, never cut.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[type_name("robot_stack::SupervisorJson")]
#[repr(C)]
pub struct SupervisorJson {
    /// The version of the message contract (`PROTOCOL_VERSION`).
    pub protocol_version: u32,
    /// The bytes of `text` that are the JSON (the rest is zero).
    pub len: u32,
    /// Message number on its service, from 0 (a gap is a text the bridge missed).
    pub seq: u64,
    /// When the supervisor sent it, CLOCK_MONOTONIC, ns.
    pub stamp_ns: u64,
    pub text: [u8; SUPERVISOR_JSON_CAPACITY],
}
versioned!(SupervisorJson, "SupervisorJson");

impl SupervisorJson {
    /// `json` as message `seq`, or None when it is longer than the capacity.
    pub fn new(seq: u64, stamp_ns: u64, json: &str) -> Option<Self> {
        let b = json.as_bytes();
        if b.len() > SUPERVISOR_JSON_CAPACITY {
            return None;
        }
        let mut m = SupervisorJson {
            protocol_version: PROTOCOL_VERSION,
            len: b.len() as u32,
            seq,
            stamp_ns,
            text: [0; SUPERVISOR_JSON_CAPACITY],
        };
        m.text[..b.len()].copy_from_slice(b);
        Some(m)
    }

    /// An empty message (no text), to fill with [`Self::fill`].
    pub fn empty() -> Self {
        SupervisorJson {
            protocol_version: PROTOCOL_VERSION,
            len: 0,
            seq: 0,
            stamp_ns: 0,
            text: [0; SUPERVISOR_JSON_CAPACITY],
        }
    }

    /// Makes this message `json` as message `seq` in place (no copy of the whole on the stack);
    /// false, and unchanged, when it is longer than the capacity.
    pub fn fill(&mut self, seq: u64, stamp_ns: u64, json: &str) -> bool {
        let b = json.as_bytes();
        if b.len() > SUPERVISOR_JSON_CAPACITY {
            return false;
        }
        self.text[..b.len()].copy_from_slice(b);
        self.text[b.len()..].fill(0);
        (self.len, self.seq, self.stamp_ns) = (b.len() as u32, seq, stamp_ns);
        true
    }

    /// Its JSON: None when `len` is out of range or the bytes are not UTF-8 (a foreign writer).
    pub fn json(&self) -> Option<&str> {
        let b = self.text.get(..self.len as usize)?;
        std::str::from_utf8(b).ok()
    }
}

impl PlantState {
    pub fn new() -> Self {
        PlantState {
            protocol_version: PROTOCOL_VERSION,
            mode: 0,
            brake_cause: 0,
            _pad: [0; 2],
            seq: 0,
            t: 0.0,
            x: [0.0; 2],
            v: [0.0; 2],
            f_sensor: [0.0; 2],
            tau: [0.0; 2],
            u_applied: [0.0; 2],
            tick_ns: 0,
            wake_ns: 0,
            publish_ns: 0,
            applied_command_seq: u64::MAX,
            applied_command_publish_ns: 0,
            missed_commands: 0,
            miss_streak: 0,
            max_miss_streak: 0,
            overruns: 0,
            published: 0,
            next_tick_ns: 0,
            brake_seq: u64::MAX,
            brake_after_ticks: 0,
            stalls: 0,
            saturated_ticks: [0; 2],
            saturation_streak: [0; 2],
        }
    }
    /// Every physical value is finite.
    pub fn is_finite(&self) -> bool {
        [self.t]
            .iter()
            .chain(&self.x)
            .chain(&self.v)
            .chain(&self.f_sensor)
            .chain(&self.tau)
            .chain(&self.u_applied)
            .all(|v| v.is_finite())
    }
}

impl Default for PlantState {
    fn default() -> Self {
        Self::new()
    }
}

impl ControlCommand {
    pub fn new() -> Self {
        ControlCommand {
            protocol_version: PROTOCOL_VERSION,
            _pad: 0,
            seq: 0,
            u: [0.0; 2],
            state_wake_ns: 0,
            state_publish_ns: 0,
            wake_ns: 0,
            publish_ns: 0,
            tde_error: [0.0; 2],
            adaptive_gain: [0.0; 2],
            admittance_error: [0.0; 2],
            admittance_trajectory: [0.0; 2],
            desired_trajectory: [0.0; 2],
            desired_force: [0.0; 2],
            filtered_error: [0.0; 2],
            impedance_seq: u64::MAX,
            published: 0,
        }
    }
    /// Every value is finite.
    pub fn is_finite(&self) -> bool {
        self.u
            .iter()
            .chain(&self.tde_error)
            .chain(&self.adaptive_gain)
            .chain(&self.admittance_error)
            .chain(&self.admittance_trajectory)
            .chain(&self.desired_trajectory)
            .chain(&self.desired_force)
            .chain(&self.filtered_error)
            .all(|v| v.is_finite())
    }
}

impl Default for ControlCommand {
    fn default() -> Self {
        Self::new()
    }
}

impl ImpedanceProfile {
    pub fn new() -> Self {
        ImpedanceProfile {
            protocol_version: PROTOCOL_VERSION,
            samples: 0,
            seq: 0,
            t: 0.0,
            stiffness_estimate: [0.0; 2],
            damping_estimate: [0.0; 2],
            desired_stiffness: [0.0; 2],
            desired_damping: [0.0; 2],
            desired_mass: [0.0; 2],
            tick_ns: 0,
            wake_ns: 0,
            lost_samples: 0,
            integrated_samples: 0,
            first_state_seq: u64::MAX,
            last_state_seq: u64::MAX,
        }
    }
    /// Every value is finite, and the desired mass and stiffness positive (usable by the admittance).
    pub fn is_usable(&self) -> bool {
        let all_finite = self
            .stiffness_estimate
            .iter()
            .chain(&self.damping_estimate)
            .chain(&self.desired_stiffness)
            .chain(&self.desired_damping)
            .chain(&self.desired_mass)
            .all(|v| v.is_finite());
        all_finite
            && self.desired_mass.iter().all(|m| *m > 0.0)
            && self.desired_stiffness.iter().all(|k| *k >= 0.0)
            && self.desired_damping.iter().all(|d| *d >= 0.0)
    }
}

impl Default for ImpedanceProfile {
    fn default() -> Self {
        Self::new()
    }
}

impl SupervisorCommand {
    pub fn new(mode: crate::SupervisorMode, seq: u64, stamp_ns: u64) -> Self {
        SupervisorCommand {
            protocol_version: PROTOCOL_VERSION,
            mode: mode.wire(),
            inject_nan_command: 0,
            _pad: [0; 2],
            seq,
            stamp_ns,
            armed_ns: 0,
        }
    }
}

impl Heartbeat {
    pub fn new(process: crate::Process) -> Self {
        Heartbeat {
            protocol_version: PROTOCOL_VERSION,
            process: process.wire(),
            state: crate::ChildState::Starting.wire(),
            fifo: 0,
            mlocked: 0,
            pid: std::process::id(),
            end_cause: crate::EndCause::Running.wire(),
            _pad: [0; 3],
            seq: 0,
            stamp_ns: 0,
            iterations: 0,
            overruns: 0,
            hot_loop_allocations: 0,
            ipc_allocations: 0,
            supervisor_silent_ns: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Process, SupervisorMode};
    use std::mem::{align_of, offset_of, size_of};

    #[test]
    fn layouts_are_fixed() {
        assert_eq!(size_of::<PlantState>(), 224);
        assert_eq!(offset_of!(PlantState, next_tick_ns), 176);
        assert_eq!(offset_of!(PlantState, stalls), 196);
        assert_eq!(offset_of!(PlantState, saturated_ticks), 200);
        assert_eq!(offset_of!(PlantState, saturation_streak), 216);
        assert_eq!(offset_of!(PlantState, seq), 8);
        assert_eq!(offset_of!(PlantState, tick_ns), 104);
        assert_eq!(offset_of!(PlantState, overruns), 160);
        assert_eq!(size_of::<ControlCommand>(), 192);
        assert_eq!(offset_of!(ControlCommand, u), 16);
        assert_eq!(offset_of!(ControlCommand, impedance_seq), 176);
        assert_eq!(size_of::<ImpedanceProfile>(), 152);
        assert_eq!(offset_of!(ImpedanceProfile, integrated_samples), 128);
        assert_eq!(offset_of!(ImpedanceProfile, last_state_seq), 144);
        assert_eq!(size_of::<SupervisorCommand>(), 32);
        assert_eq!(offset_of!(SupervisorCommand, armed_ns), 24);
        assert_eq!(size_of::<Heartbeat>(), 72);
        assert_eq!(offset_of!(Heartbeat, end_cause), 12);
        assert_eq!(offset_of!(Heartbeat, supervisor_silent_ns), 64);
        assert_eq!(size_of::<SupervisorJson>(), 24 + SUPERVISOR_JSON_CAPACITY);
        assert_eq!(offset_of!(SupervisorJson, text), 24);
        for a in [
            align_of::<PlantState>(),
            align_of::<ControlCommand>(),
            align_of::<ImpedanceProfile>(),
            align_of::<SupervisorCommand>(),
            align_of::<Heartbeat>(),
        ] {
            assert_eq!(a, 8);
        }
    }

    #[test]
    fn a_json_text_goes_whole_or_not_at_all() {
        let m = SupervisorJson::new(3, 7, "{\"a\":1}").unwrap();
        assert_eq!((m.json(), m.seq, m.stamp_ns), (Some("{\"a\":1}"), 3, 7));
        let long = "x".repeat(SUPERVISOR_JSON_CAPACITY + 1);
        assert!(SupervisorJson::new(0, 0, &long).is_none());
        let mut bad = m;
        bad.len = u32::MAX;
        assert_eq!(bad.json(), None);
        bad.len = 2;
        bad.text[0] = 0xff;
        assert_eq!(bad.json(), None);
    }

    #[test]
    fn version_mismatch_is_refused_with_a_clear_error() {
        let mut s = PlantState::new();
        assert!(s.check_version().is_ok());
        s.protocol_version = PROTOCOL_VERSION + 1;
        let e = s.check_version().unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("PlantState") && msg.contains("mismatch"),
            "{msg}"
        );
        let mut c = SupervisorCommand::new(SupervisorMode::Run, 0, 0);
        c.protocol_version = 0;
        assert!(c.check_version().is_err());
        assert!(Heartbeat::new(Process::Plant).check_version().is_ok());
    }

    #[test]
    fn non_finite_values_are_seen() {
        let mut c = ControlCommand::new();
        assert!(c.is_finite());
        c.u[1] = f64::INFINITY;
        assert!(!c.is_finite());
        let mut s = PlantState::new();
        s.v[0] = f64::NAN;
        assert!(!s.is_finite());
        let mut p = ImpedanceProfile::new();
        p.desired_mass = [1.0, 1.0];
        assert!(p.is_usable());
        p.desired_damping[0] = f64::NAN;
        assert!(!p.is_usable());
    }

    #[test]
    fn prefixes_are_checked_and_names_distinct() {
        assert!(crate::RunPrefix::new("a/b").is_err());
        assert!(crate::RunPrefix::new("").is_err());
        let p = crate::RunId::new(crate::RunPrefix::new("run_1").unwrap(), 7);
        assert!(p.plant_state().starts_with("run_1_00000007/"));
        assert_ne!(
            p.heartbeat(Process::Plant),
            p.heartbeat(Process::Controller)
        );
    }

    #[test]
    fn wire_enums_round_trip() {
        for m in 0..=3u8 {
            assert_eq!(SupervisorMode::from_wire(m).unwrap().wire(), m);
        }
        assert!(SupervisorMode::from_wire(9).is_none());
    }
}
