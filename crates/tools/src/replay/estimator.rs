//! The estimator replayed: each recorded profile's drained states (`first_state_seq..=
//! last_state_seq`, the running ones integrated) fed, in recorded order, to the same
//! `EnvironmentEstimator` and `ImpedanceSelector` the estimator process runs, and the profile they
//! give compared with the recorded one, bit for bit. A restarted estimator (its seq starts again)
//! is replayed as the supervisor started it: afresh, or resumed from the last recorded estimates.

use estimator_proc::{EnvironmentEstimator, ImpedanceSelector};
use ipc_types::{ImpedanceProfile, Process};
use robot_config::Config;
use robot_config::processes::{Resume, spec};
use serde::Serialize;

use super::compare::{Field, same};
use super::controller::{Divergence, Gap};
use super::recording::{RecordedProfile, Recording};

/// A profile's computed fields, by name.
pub const FIELDS: [Field<ImpedanceProfile>; 5] = [
    ("stiffness_estimate", |p| p.stiffness_estimate),
    ("damping_estimate", |p| p.damping_estimate),
    ("desired_stiffness", |p| p.desired_stiffness),
    ("desired_damping", |p| p.desired_damping),
    ("desired_mass", |p| p.desired_mass),
];

/// What the estimator's replay found.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct EstimatorReplay {
    pub compared: u64,
    pub equal: u64,
    /// Estimator processes replayed (1 + its restarts).
    pub processes: u32,
    pub first_divergence: Option<Divergence>,
    pub gap: Option<Gap>,
}

/// One estimator process's cores.
struct Cores {
    estimator: EnvironmentEstimator,
    selector: ImpedanceSelector,
    lost: u64,
    t: f64,
}

impl Cores {
    fn new(cfg: &Config) -> Cores {
        Cores {
            estimator: EnvironmentEstimator::new(&cfg.estimator, cfg.timing.period_s()),
            selector: ImpedanceSelector::new(&cfg.estimator),
            lost: 0,
            t: 0.0,
        }
    }
}

/// Replays the estimator of `rec` with `cfg`, up to the first profile whose inputs are not in the
/// recording.
pub fn replay(rec: &Recording, cfg: &Config) -> EstimatorReplay {
    replay_to(rec, cfg, u64::MAX).0
}

/// The estimator as it stood when the state of seq `before` came: its profiles whose states all came
/// before it replayed (as [`replay`] does them). What that replay found, the estimator (None before
/// its first profile) and the seq of the last state it drained.
pub fn replay_to(
    rec: &Recording,
    cfg: &Config,
    before: u64,
) -> (EstimatorReplay, Option<EnvironmentEstimator>, Option<u64>) {
    let mut r = EstimatorReplay::default();
    let mut cores: Option<Cores> = None;
    let mut previous: Option<&RecordedProfile> = None;
    let mut drained = None;
    let within = |p: &&RecordedProfile| {
        let last = p.profile.last_state_seq;
        last == u64::MAX || last < before
    };
    for p in rec.profiles.iter().take_while(within) {
        let c = match (cores.as_mut(), previous) {
            (Some(c), Some(prev)) if p.epoch == prev.epoch => c,
            _ => {
                let mut c = Cores::new(cfg);
                if let (Some(prev), Some(Resume::LastEstimate)) = (previous, resume()) {
                    let e = &prev.profile;
                    c.estimator
                        .resume_from(e.stiffness_estimate, e.damping_estimate);
                }
                r.processes += 1;
                cores.insert(c)
            }
        };
        if let Some(why) = missing(rec, p, previous, c.lost) {
            r.gap = Some(Gap {
                published: p.profile.seq,
                why,
            });
            break;
        }
        let samples = drain(rec, p, c);
        let e = &c.estimator;
        let mut replayed = c.selector.select(e.stiffness(), e.damping());
        (replayed.samples, replayed.t) = (samples, c.t);
        r.compared += 1;
        match first_difference(&p.profile, &replayed) {
            None => r.equal += 1,
            Some(_) if r.first_divergence.is_some() => {}
            Some((field, recorded, got)) => {
                r.first_divergence = Some(Divergence {
                    seq: p.profile.seq,
                    t: p.profile.t,
                    field,
                    recorded,
                    replayed: got,
                    input: format!(
                        "states {}..={} of estimator process {}",
                        p.profile.first_state_seq, p.profile.last_state_seq, p.epoch
                    ),
                    impedance_seq: None,
                })
            }
        }
        if p.profile.first_state_seq != u64::MAX {
            drained = Some(p.profile.last_state_seq);
        }
        previous = Some(p);
    }
    (r, cores.map(|c| c.estimator), drained)
}

/// How the process table restarts the estimator.
fn resume() -> Option<Resume> {
    spec(Process::Estimator)
        .policy
        .on_death
        .restart()
        .map(|r| r.resume)
}

/// Integrates the running states `p` drained; how many it integrated.
fn drain(rec: &Recording, p: &RecordedProfile, c: &mut Cores) -> u32 {
    let (first, last) = (p.profile.first_state_seq, p.profile.last_state_seq);
    c.lost = p.profile.lost_samples;
    if first == u64::MAX {
        return 0;
    }
    let mut samples = 0;
    for st in rec.states.range(first..=last).map(|(_, s)| s) {
        let i = &st.input;
        if st.running && c.estimator.update(i.x, i.v, i.f_h) {
            samples += 1;
            c.t = i.t;
        }
    }
    samples
}

/// Why profile `p` cannot be replayed (`lost`: the estimator's lost states before it), if it
/// cannot: a profile between it and the one before, or a state it drained, that the recording does
/// not hold, or states the estimator lost in its period (which of them is not recorded).
fn missing(
    rec: &Recording,
    p: &RecordedProfile,
    previous: Option<&RecordedProfile>,
    lost: u64,
) -> Option<String> {
    let seq = p.profile.seq;
    let same_process = previous.filter(|q| q.epoch == p.epoch);
    match same_process {
        Some(q) if seq != q.profile.seq + 1 => {
            return Some(format!(
                "profiles {}..={} of estimator process {} are not in the recording",
                q.profile.seq + 1,
                seq.saturating_sub(1),
                p.epoch
            ));
        }
        // The process's first recorded profile: the ones before it (the supervisor records from
        // its arming on) must have integrated nothing, so the cores start as the process did.
        None if p.profile.integrated_samples != u64::from(p.profile.samples) => {
            return Some(format!(
                "the recording begins estimator process {} at profile {seq}, after it had \
                 integrated {} states",
                p.epoch,
                p.profile.integrated_samples - u64::from(p.profile.samples)
            ));
        }
        _ => {}
    }
    // What a process lost before its first recorded profile's period is not known to be before it.
    let lost = same_process.map_or(p.profile.lost_samples, |_| lost);
    if p.profile.lost_samples != lost {
        return Some(format!(
            "the estimator lost {} states in the period of profile {seq} (which, it does not say)",
            p.profile.lost_samples.saturating_sub(lost)
        ));
    }
    let (first, last) = (p.profile.first_state_seq, p.profile.last_state_seq);
    if first == u64::MAX {
        return None;
    }
    let held = rec.states.range(first..=last).count() as u64;
    (held != last - first + 1).then(|| {
        format!(
            "{} of the states {first}..={last} that profile {seq} drained are not in the recording",
            last - first + 1 - held
        )
    })
}

/// The first field where `recorded` and `replayed` differ, with both values: the estimates and
/// the impedance, then the samples integrated and the time of the newest.
fn first_difference(
    recorded: &ImpedanceProfile,
    replayed: &ImpedanceProfile,
) -> Option<(String, f64, f64)> {
    if let Some(d) = super::compare::first_difference(&FIELDS, recorded, replayed, None) {
        return Some(d);
    }
    if recorded.samples != replayed.samples {
        let (r, p) = (recorded.samples, replayed.samples);
        return Some(("samples".into(), f64::from(r), f64::from(p)));
    }
    (!same(recorded.t, replayed.t)).then(|| ("t".into(), recorded.t, replayed.t))
}
