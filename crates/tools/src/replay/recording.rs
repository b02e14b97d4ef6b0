//! What a replay reads from run.mcap: the run's config (its attachment), the program that recorded
//! it, and the controller's recorded inputs and outputs, with where the recording ends early.

use std::collections::BTreeMap;

use controller_proc::{ControllerInput, ControllerOutput};
use ipc_types::{ImpedanceProfile, Process};
use prost_reflect::{DynamicMessage, ReflectMessage, Value};
use robot_config::processes;

use robot_config::processes::{CONFIG_ATTACHMENT, EVENT_METADATA, RECORDING_METADATA};

/// One recorded plant state, as the controller and the estimator read it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RecordedState {
    pub seq: u64,
    pub input: ControllerInput,
    /// Whether the robot was running (the states the estimator integrates).
    pub running: bool,
    /// What the data triggers read besides: the joint torques, the plant's missed commands, its
    /// current miss streak and each motor's torque-limit streak.
    pub tau: [f64; 2],
    pub missed_commands: u64,
    pub miss_streak: u32,
    pub saturation_streak: [u32; 2],
}

/// A replayed channel's message, in recorded order: the index of the state (its seq), command or
/// profile, with its log time (the supervisor's receive time, as recorded), ns.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Recorded {
    State(u64, u64),
    Command(usize, u64),
    Profile(usize, u64),
}

impl Recorded {
    /// Its log time, ns.
    pub fn log_time(&self) -> u64 {
        match *self {
            Recorded::State(_, t) | Recorded::Command(_, t) | Recorded::Profile(_, t) => t,
        }
    }
}

/// The recorded safe stop (its event), or the end of the running phase.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct RecordedEnd {
    /// The first safe-stop event: its log time, reason, axis, exact value and simulated time.
    pub safe_stop: Option<RecordedStop>,
    /// When the run began shutting down (its phase event), ns.
    pub shutdown_ns: Option<u64>,
    /// The data triggers' warning events: log time and kind (`tde_error`, `adaptive_gain`, ...).
    pub warnings: Vec<(u64, String)>,
}

/// A recorded safe stop, as its event says it.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedStop {
    pub log_time: u64,
    pub reason: String,
    pub axis: Option<u64>,
    /// The value that crossed, exactly (Rust's shortest text), when the event carries it.
    pub value_exact: Option<String>,
    /// The simulated time of the data that tripped it, to the microsecond.
    pub sim_time_s: Option<f64>,
}

/// How far past a command's state a profile it used may have been made, s: a controller late for its
/// state may read a profile the estimator made from a state or two after it (5 periods at 1 kHz).
pub const PROFILE_AHEAD_S: f64 = 0.005;

/// One recorded profile, with the estimator process that sent it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RecordedProfile {
    /// 0 for the first estimator process, one more for each restart (its seq starts again at 0).
    pub epoch: u32,
    pub profile: ImpedanceProfile,
}

/// One recorded command: the state and the profile it answered, and what the controller computed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RecordedCommand {
    /// The seq of the state it answers.
    pub seq: u64,
    /// The profile in force (None: none yet, which the controller never answers with).
    pub impedance_seq: Option<u64>,
    /// Commands the controller had published, this one included.
    pub published: u64,
    /// The recorded control fields (the ones a command carries; the rest stay 0).
    pub output: ControllerOutput,
}

/// A recording, read for replay.
#[derive(Clone, Debug, Default)]
pub struct Recording {
    /// The run's config, as the children read it (None: the recording has none).
    pub config_toml: Option<String>,
    /// The program that recorded it (the supervisor's version and commit), from its metadata.
    pub program_version: Option<String>,
    pub states: BTreeMap<u64, RecordedState>,
    /// In recorded order.
    pub profiles: Vec<RecordedProfile>,
    /// The places in `profiles` of each profile seq, in recorded order.
    by_seq: BTreeMap<u64, Vec<usize>>,
    /// In recorded order.
    pub commands: Vec<RecordedCommand>,
    /// Every replayed channel's message, in recorded order.
    pub order: Vec<Recorded>,
    pub end: RecordedEnd,
    /// Messages of the replayed channels that do not decode as their schema says.
    pub unreadable: u64,
    /// Where the recording ends before its summary (a crash or a kill cut it), in words.
    pub cut: Option<String>,
}

impl Recording {
    /// Reads run.mcap's bytes: its attachments and metadata (top-level records), then its messages
    /// in recorded order, to its last complete chunk.
    pub fn read(bytes: &[u8]) -> Result<Recording, mcap::McapError> {
        let mut r = Recording::default();
        let mut top_level = 0u64;
        for record in mcap::read::LinearReader::new(bytes)? {
            match record {
                Ok(mcap::records::Record::Attachment { header, data, .. })
                    if header.name == CONFIG_ATTACHMENT =>
                {
                    r.config_toml = std::str::from_utf8(&data).ok().map(str::to_string);
                }
                Ok(mcap::records::Record::Metadata(m)) if m.name == RECORDING_METADATA => {
                    r.program_version = m.metadata.get("program_version").cloned();
                }
                Ok(mcap::records::Record::Metadata(m)) if m.name == EVENT_METADATA => {
                    r.end.take_event(&m.metadata);
                }
                Ok(_) => top_level += 1,
                Err(e) => {
                    r.cut = Some(format!("after {top_level} records: {e}"));
                    break;
                }
            }
        }
        let mut decoders = BTreeMap::new();
        for (messages, m) in mcap::MessageStream::new(bytes)?.enumerate() {
            let m = match m {
                Ok(m) => m,
                Err(e) => {
                    r.cut
                        .get_or_insert_with(|| format!("after {messages} messages: {e}"));
                    break;
                }
            };
            let Some((p, false)) = processes::of_topic(&m.channel.topic) else {
                continue;
            };
            let decoder = decoders
                .entry(m.channel.id)
                .or_insert_with(|| report_format::Decoder::for_channel(&m.channel).ok());
            let v = decoder.as_ref().and_then(|d| d.message(&m.data));
            let read = v.as_ref().and_then(|v| r.take(p, v, m.log_time));
            if read.is_none() {
                r.unreadable += 1;
            }
        }
        Ok(r)
    }

    /// Files one decoded message of process `p`'s data channel; None when it lacks a field.
    fn take(&mut self, p: Process, v: &DynamicMessage, log_time: u64) -> Option<()> {
        match p {
            Process::Plant => {
                let s = state(v)?;
                self.states.insert(s.seq, s);
                self.order.push(Recorded::State(s.seq, log_time));
            }
            Process::Controller => {
                self.commands.push(command(v)?);
                let i = self.commands.len() - 1;
                self.order.push(Recorded::Command(i, log_time));
            }
            Process::Estimator => {
                let profile = profile(v)?;
                let epoch = match self.profiles.last() {
                    // A new estimator process starts its seqs again.
                    Some(last) if profile.seq <= last.profile.seq => last.epoch + 1,
                    Some(last) => last.epoch,
                    None => 0,
                };
                let at = self.profiles.len();
                self.by_seq.entry(profile.seq).or_default().push(at);
                self.order.push(Recorded::Profile(at, log_time));
                self.profiles.push(RecordedProfile { epoch, profile });
            }
            // No data channel (its row has no topic).
            Process::Bridge => return None,
        }
        Some(())
    }

    /// The profile of seq `seq` that a command to the state of time `t` used, when the command
    /// before it used `then` (its estimator process and seq): the first of that seq that is not
    /// older and not from after the command. A controller never goes back to an older profile, so
    /// it is of the same process at a seq not below `then`'s, or of a later process (after a restart
    /// the seqs start again); and it was made from states before the command's (its `t` at most
    /// [`PROFILE_AHEAD_S`] past the command's). The recorded order of profiles and commands cannot
    /// tell: the supervisor may read a command before the profile it used. Without the time, a
    /// profile the recording lost would be taken for the restarted estimator's of the same seq,
    /// seconds later (found under steals at 7a7f433: a divergence instead of the gap it was).
    pub fn profile_used(
        &self,
        seq: u64,
        then: Option<(u32, u64)>,
        t: f64,
    ) -> Option<&RecordedProfile> {
        let not_older = |p: &&RecordedProfile| {
            then.is_none_or(|(e, s)| p.epoch > e || (p.epoch == e && seq >= s))
        };
        let not_after = |p: &&RecordedProfile| p.profile.t <= t + PROFILE_AHEAD_S;
        let at = self.by_seq.get(&seq)?;
        (at.iter().map(|&i| &self.profiles[i])).find(|p| not_older(p) && not_after(p))
    }
}

impl RecordedEnd {
    /// Reads one event's metadata record: the first safe stop, the phase that begins the shutdown,
    /// the warnings.
    fn take_event(&mut self, e: &BTreeMap<String, String>) {
        let get = |k: &str| e.get(k).map(String::as_str);
        let Some(log_time) = get("log_time").and_then(|t| t.parse().ok()) else {
            return;
        };
        match get("kind") {
            Some("safe-stop") if self.safe_stop.is_none() => {
                self.safe_stop = Some(RecordedStop {
                    log_time,
                    reason: get("reason").unwrap_or_default().to_string(),
                    axis: get("axis").and_then(|a| a.parse().ok()),
                    value_exact: get("value_exact").map(str::to_string),
                    sim_time_s: get("sim_time_s").and_then(|t| t.parse().ok()),
                });
            }
            Some("phase") if get("text").is_some_and(|t| t.starts_with("shutting down")) => {
                self.shutdown_ns.get_or_insert(log_time);
            }
            Some("warning") => {
                if let Some(w) = get("warning") {
                    self.warnings.push((log_time, w.to_string()));
                }
            }
            _ => {}
        }
    }

    /// When the data triggers stopped counting: the safe stop, or else the shutdown.
    pub fn running_until(&self) -> Option<u64> {
        self.safe_stop
            .as_ref()
            .map(|s| s.log_time)
            .or(self.shutdown_ns)
    }
}

/// A recorded field: None when the message lacks it (an optional left out reads as absent).
fn field<'a>(v: &'a DynamicMessage, key: &str) -> Option<std::borrow::Cow<'a, Value>> {
    let f = v.descriptor().get_field_by_name(key)?;
    (!f.supports_presence() || v.has_field(&f)).then(|| v.get_field(&f))
}

fn u64_of(v: &DynamicMessage, key: &str) -> Option<u64> {
    match field(v, key)?.as_ref() {
        Value::U64(n) => Some(*n),
        Value::U32(n) => Some(u64::from(*n)),
        _ => None,
    }
}

fn f64_of(v: &DynamicMessage, key: &str) -> Option<f64> {
    field(v, key)?.as_f64()
}

fn pair(v: &DynamicMessage, key: &str) -> Option<[f64; 2]> {
    match field(v, key)?.as_list()? {
        [x, y] => Some([x.as_f64()?, y.as_f64()?]),
        _ => None,
    }
}

fn u32_pair(v: &DynamicMessage, key: &str) -> Option<[u32; 2]> {
    match field(v, key)?.as_list()? {
        [x, y] => Some([x.as_u32()?, y.as_u32()?]),
        _ => None,
    }
}

/// An enum field's value by name.
fn enum_name(v: &DynamicMessage, key: &str) -> Option<String> {
    let f = v.descriptor().get_field_by_name(key)?;
    let n = v.get_field(&f).as_enum_number()?;
    Some(f.kind().as_enum()?.get_value(n)?.name().to_string())
}

fn state(v: &DynamicMessage) -> Option<RecordedState> {
    Some(RecordedState {
        seq: u64_of(v, "seq")?,
        input: ControllerInput {
            t: f64_of(v, "t")?,
            x: pair(v, "x")?,
            v: pair(v, "v")?,
            f_h: pair(v, "f_sensor")?,
            u_applied: pair(v, "u_applied")?,
        },
        running: enum_name(v, "mode")? == ipc_types::DriveMode::Running.name(),
        tau: pair(v, "tau")?,
        missed_commands: u64_of(v, "missed_commands")?,
        miss_streak: u32::try_from(u64_of(v, "miss_streak")?).ok()?,
        saturation_streak: u32_pair(v, "saturation_streak")?,
    })
}

fn command(v: &DynamicMessage) -> Option<RecordedCommand> {
    let output = ControllerOutput {
        u: pair(v, "u")?,
        tde_error: pair(v, "tde_error")?,
        adaptive_gain: pair(v, "adaptive_gain")?,
        admittance_error: pair(v, "admittance_error")?,
        filtered_error: pair(v, "filtered_error")?,
        admittance_trajectory: pair(v, "admittance_trajectory")?,
        desired_trajectory: pair(v, "desired_trajectory")?,
        desired_force: pair(v, "desired_force")?,
        ..ControllerOutput::default()
    };
    Some(RecordedCommand {
        seq: u64_of(v, "seq")?,
        impedance_seq: u64_of(v, "impedance_seq"),
        published: u64_of(v, "published")?,
        output,
    })
}

fn profile(v: &DynamicMessage) -> Option<ImpedanceProfile> {
    let mut p = ImpedanceProfile::new();
    p.seq = u64_of(v, "seq")?;
    p.t = f64_of(v, "t")?;
    p.samples = u32::try_from(u64_of(v, "samples")?).ok()?;
    p.stiffness_estimate = pair(v, "stiffness_estimate")?;
    p.damping_estimate = pair(v, "damping_estimate")?;
    p.desired_stiffness = pair(v, "desired_stiffness")?;
    p.desired_damping = pair(v, "desired_damping")?;
    p.desired_mass = pair(v, "desired_mass")?;
    p.lost_samples = u64_of(v, "lost_samples")?;
    p.integrated_samples = u64_of(v, "integrated_samples")?;
    p.first_state_seq = u64_of(v, "first_state_seq").unwrap_or(u64::MAX);
    p.last_state_seq = u64_of(v, "last_state_seq").unwrap_or(u64::MAX);
    Some(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A recording of profiles only: `(epoch, seq, t)` each, in recorded order.
    fn with_profiles(list: &[(u32, u64, f64)]) -> Recording {
        let mut r = Recording::default();
        for &(epoch, seq, t) in list {
            let mut profile = ImpedanceProfile::new();
            (profile.seq, profile.t) = (seq, t);
            r.by_seq.entry(seq).or_default().push(r.profiles.len());
            r.profiles.push(RecordedProfile { epoch, profile });
        }
        r
    }

    #[test]
    fn a_lost_profile_is_not_taken_for_the_restarted_estimators_of_the_same_seq() {
        // Estimator 0 made seqs 0..=5 every 10 ms; seq 3 was lost. Restarted at 1 s, estimator 1
        // made its own seqs 0..=5.
        let mut list: Vec<(u32, u64, f64)> = (0..6u64)
            .filter(|&s| s != 3)
            .map(|s| (0, s, s as f64 * 0.01))
            .collect();
        list.extend((0..6u64).map(|s| (1, s, 1.0 + s as f64 * 0.01)));
        let r = with_profiles(&list);
        // A command at 0.035 s that used seq 3 after seq 2: not in the recording.
        assert_eq!(r.profile_used(3, Some((0, 2)), 0.035), None);
        // The same seq, used after the restart, is the restarted estimator's.
        let p = r.profile_used(3, Some((1, 2)), 1.035).unwrap();
        assert_eq!((p.epoch, p.profile.seq), (1, 3));
        // Seq 4 after seq 2 of the same process: its own (a command may skip a profile).
        let p = r.profile_used(4, Some((0, 2)), 0.045).unwrap();
        assert_eq!((p.epoch, p.profile.seq), (0, 4));
        // A late controller may read a profile made a few ms after its state; not a second after.
        assert!(r.profile_used(4, Some((0, 2)), 0.04 - 0.004).is_some());
        assert_eq!(r.profile_used(0, Some((0, 5)), 0.5), None);
    }
}
