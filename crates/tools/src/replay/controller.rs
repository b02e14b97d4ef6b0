//! The controller replayed: each recorded command's state and profile fed, in recorded order, to the
//! same `AdmittanceController` the controller process runs, and what it computes compared with what
//! was recorded, bit for bit.

use controller_proc::{AdmittanceController, ControllerInput, ControllerOutput};
use robot_config::Config;
use serde::Serialize;

use super::compare::{Field, first_difference};
use super::recording::{RecordedCommand, RecordedProfile, Recording};

/// A command's control fields, by name, as they are recorded.
pub const FIELDS: [Field<ControllerOutput>; 8] = [
    ("u", |o| o.u),
    ("tde_error", |o| o.tde_error),
    ("adaptive_gain", |o| o.adaptive_gain),
    ("admittance_error", |o| o.admittance_error),
    ("filtered_error", |o| o.filtered_error),
    ("admittance_trajectory", |o| o.admittance_trajectory),
    ("desired_trajectory", |o| o.desired_trajectory),
    ("desired_force", |o| o.desired_force),
];

/// The first command whose replay differs from its recording.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Divergence {
    /// The seq of the message: of the state a command answers (the plant's tick), of a profile.
    pub seq: u64,
    /// The simulated time of that state, s.
    pub t: f64,
    /// The first differing field, with its axis (`adaptive_gain[1]`).
    pub field: String,
    pub recorded: f64,
    pub replayed: f64,
    /// The inputs of that tick: the state as the controller read it, and the profile's seq (a
    /// command's); the states a profile drained.
    pub input: String,
    pub impedance_seq: Option<u64>,
}

/// Where the replay had to stop before the recording's end.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Gap {
    /// The message it stopped at: a command's count of published commands, a profile's seq.
    pub published: u64,
    pub why: String,
}

/// What the controller's replay found.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ControllerReplay {
    pub compared: u64,
    pub equal: u64,
    /// Commands whose `u` was NaN on the wire by an injected fault (`nan-command`): their other
    /// fields are compared, `u` is not.
    pub injected_nan: u64,
    pub first_divergence: Option<Divergence>,
    pub gap: Option<Gap>,
}

fn describe(i: &ControllerInput) -> String {
    format!(
        "t {:?} s, x {:?} m, v {:?} m/s, f_h {:?} N, u_applied {:?} N",
        i.t, i.x, i.v, i.f_h, i.u_applied
    )
}

/// Replays the controller of `rec` with `cfg`: every recorded command in recorded order (open loop:
/// the recorded states, whatever the replay commanded), up to the first command whose inputs are not
/// in the recording. After a divergence the replayed controller's state differs from the recorded
/// one's, so what follows is counted (`equal`), not named.
pub fn replay(rec: &Recording, cfg: &Config) -> ControllerReplay {
    replay_to(rec, cfg, u64::MAX, false).report
}

/// The controller replayed up to a state: what the replay found, the controller as it stood, the
/// last command replayed and the profile it used.
pub struct ReplayedTo {
    pub report: ControllerReplay,
    pub controller: AdmittanceController,
    pub last_command: Option<RecordedCommand>,
    pub last_profile: Option<RecordedProfile>,
    /// Each replayed command beside its recording (kept when asked for).
    pub rows: Vec<CommandRow>,
}

/// One command, recorded and replayed (None: the replayed controller sent none).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CommandRow {
    pub seq: u64,
    pub t: f64,
    pub recorded: ControllerOutput,
    pub replayed: Option<ControllerOutput>,
}

impl sim::plots::Timed for CommandRow {
    fn t(&self) -> f64 {
        self.t
    }
}

/// The controller as it stood when the state of seq `before` came: its commands to the states before
/// it replayed, as [`replay`] does them (`keep_rows`: each beside its recording).
pub fn replay_to(rec: &Recording, cfg: &Config, before: u64, keep_rows: bool) -> ReplayedTo {
    let mut controller = AdmittanceController::new(cfg);
    let mut r = ControllerReplay::default();
    let (mut last_published, mut then) = (0, None);
    let (mut last_command, mut last_profile, mut rows) = (None, None, Vec::new());
    for c in rec.commands.iter().take_while(|c| c.seq < before) {
        let at_t = rec.states.get(&c.seq).map(|s| s.input.t);
        let used = (c.impedance_seq.zip(at_t)).and_then(|(s, t)| rec.profile_used(s, then, t));
        (last_command, last_profile) = (Some(*c), used.copied());
        if let Some(why) = missing(rec, c, last_published, used.is_some()) {
            r.gap = Some(Gap {
                published: c.published,
                why,
            });
            break;
        }
        last_published = c.published;
        then = used.map(|p| (p.epoch, p.profile.seq));
        let state = rec.states[&c.seq];
        let replayed = used.and_then(|p| controller.step(&state.input, &p.profile));
        r.compared += 1;
        if keep_rows {
            rows.push(CommandRow {
                seq: c.seq,
                t: state.input.t,
                recorded: c.output,
                replayed,
            });
        }
        let injected = c.output.u.iter().all(|u| u.is_nan());
        let difference = match &replayed {
            Some(out) => first_difference(&FIELDS, &c.output, out, injected.then_some("u")),
            // The replayed controller refused the state or the profile that the recorded one answered.
            None => Some(("the command itself".into(), f64::NAN, f64::NAN)),
        };
        match difference {
            None => {
                r.equal += 1;
                r.injected_nan += u64::from(injected);
            }
            Some(_) if r.first_divergence.is_some() => {}
            Some((field, recorded, replayed)) => {
                r.first_divergence = Some(Divergence {
                    seq: c.seq,
                    t: state.input.t,
                    field,
                    recorded,
                    replayed,
                    input: describe(&state.input),
                    impedance_seq: c.impedance_seq,
                });
            }
        }
    }
    ReplayedTo {
        report: r,
        controller,
        last_command,
        last_profile,
        rows,
    }
}

/// Why command `c` cannot be replayed from `rec` (`after`: the previous command's count; `found`:
/// whether its profile is recorded), if it cannot: a command, its state or its profile that the
/// recording does not hold.
fn missing(rec: &Recording, c: &RecordedCommand, after: u64, found: bool) -> Option<String> {
    if c.published <= after {
        return Some(format!(
            "command {} is recorded after command {after}",
            c.published
        ));
    }
    if c.published != after + 1 {
        return Some(format!(
            "commands {}..={} are not in the recording (dropped, or cut)",
            after + 1,
            c.published - 1
        ));
    }
    if !rec.states.contains_key(&c.seq) {
        return Some(format!(
            "the state of seq {} that command {} answers is not in the recording",
            c.seq, c.published
        ));
    }
    match c.impedance_seq {
        Some(s) if !found => Some(format!(
            "the profile of seq {s} that command {} used is not in the recording",
            c.published
        )),
        None => Some(format!(
            "command {} names no profile (the controller answers with one only)",
            c.published
        )),
        Some(_) => None,
    }
}
