//! `stack-tools replay RUN_DIR|FILE.mcap`: a recording re-run through the same pure cores the
//! processes run, with the config it recorded, and what they compute compared with what was
//! recorded, bit for bit: the controller, the estimator and the supervisor's data triggers; a
//! what-if (`--with`) and a closed-loop resimulation from a time T (`resim`), each written beside the
//! recording with `--out` (`side_by_side`); and an incident cut into a small recording that replays on
//! its own (`export`).

pub mod compare;
pub mod controller;
pub mod estimator;
pub mod export;
pub mod recording;
pub mod resim;
pub mod side_by_side;
pub mod triggers;

use std::path::Path;

use robot_config::Config;
use serde::Serialize;

pub use controller::{ControllerReplay, Divergence, Gap};
pub use estimator::EstimatorReplay;
pub use recording::Recording;
pub use triggers::TriggerReplay;

/// Why a recording cannot be replayed.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error("{path}: {source}")]
    Read {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: not a readable recording: {source}")]
    NotARecording {
        path: String,
        #[source]
        source: mcap::McapError,
    },
    #[error(
        "{path} carries no run config (attachment {}; recorded before replay existed?): nothing to \
         run the cores with",
        robot_config::processes::CONFIG_ATTACHMENT
    )]
    NoConfig { path: String },
    #[error("{path}: {source}")]
    Write {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Resim {
        path: String,
        #[source]
        source: resim::ResimError,
    },
    #[error("{path}: {source}")]
    Config {
        path: String,
        #[source]
        source: robot_config::LoadError,
    },
}

/// Which cores a replay ran, and what each found.
#[derive(Clone, Debug, Serialize)]
pub struct ReplayReport {
    /// The recording replayed.
    pub source: String,
    /// The program that recorded it.
    pub recorded_by: Option<String>,
    /// The what-if file merged over the recorded config, if any.
    pub with: Option<String>,
    pub controller: ControllerReplay,
    pub estimator: EstimatorReplay,
    pub triggers: TriggerReplay,
    /// The cores and checks this replay does not run, each with why.
    pub not_replayed: Vec<(String, String)>,
    /// Where the recording ends before its summary (cut by a crash or a kill), if it does.
    pub cut: Option<String>,
    /// Messages of the replayed channels that did not decode.
    pub unreadable: u64,
}

impl ReplayReport {
    /// True when every compared message is equal.
    pub fn all_equal(&self) -> bool {
        self.controller.first_divergence.is_none()
            && self.estimator.first_divergence.is_none()
            && self.triggers.equal
    }

    /// The report in words, one line a core.
    pub fn text(&self) -> String {
        let mut s = format!("replay of {}", self.source);
        if let Some(v) = &self.recorded_by {
            s += &format!(" (recorded by {v})");
        }
        if let Some(w) = &self.with {
            s += &format!(", with {w} over its config");
        }
        s.push('\n');
        let c = &self.controller;
        s += &format!(
            "controller: {} commands compared, {} equal",
            c.compared, c.equal
        );
        if c.injected_nan > 0 {
            s += &format!(
                " ({} with an injected NaN command: u not compared)",
                c.injected_nan
            );
        }
        s.push('\n');
        s += &findings(
            "controller",
            "state",
            c.first_divergence.as_ref(),
            c.gap.as_ref(),
        );
        let e = &self.estimator;
        s += &format!(
            "estimator: {} profiles compared, {} equal ({} process{})\n",
            e.compared,
            e.equal,
            e.processes,
            if e.processes == 1 { "" } else { "es" }
        );
        s += &findings(
            "estimator",
            "profile",
            e.first_divergence.as_ref(),
            e.gap.as_ref(),
        );
        s += &self.triggers_text();
        for (what, why) in &self.not_replayed {
            s += &format!("{what}: not replayed: {why}\n");
        }
        if let Some(cut) = &self.cut {
            s += &format!("the recording is cut {cut}: replayed to its last complete chunk\n");
        }
        if self.unreadable > 0 {
            s += &format!("{} messages did not decode\n", self.unreadable);
        }
        s
    }
}

impl ReplayReport {
    /// The data triggers' lines.
    fn triggers_text(&self) -> String {
        let t = &self.triggers;
        let trip = |x: &Option<triggers::TripSeen>| match x {
            None => "none".to_string(),
            Some(x) => format!(
                "{}{} value {} at t {} s",
                x.reason,
                x.axis.map_or(String::new(), |a| format!(" (axis {a})")),
                x.value,
                x.sim_time_s.map_or("?".into(), |t| t.to_string())
            ),
        };
        let mut s = format!(
            "data triggers: {} messages, {}; trip recorded {}, replayed {}",
            t.messages,
            if t.equal { "the same" } else { "DIFFERENT" },
            match &t.recorded_other {
                Some(o) => format!("{o} (not a data trigger)"),
                None => trip(&t.recorded),
            },
            trip(&t.replayed)
        );
        let w: Vec<String> = (t.warnings.iter())
            .filter(|(_, a, b)| a + b > 0)
            .map(|(k, a, b)| format!("{k} {a}/{b}"))
            .collect();
        if !w.is_empty() {
            s += &format!("; warnings recorded/replayed: {}", w.join(", "));
        }
        if let Some(n) = &t.note {
            s += &format!(" ({n})");
        }
        s + "\n"
    }
}

/// A core's first divergence and where its replay stopped, in words; `what`: what a seq counts.
fn findings(core: &str, what: &str, d: Option<&Divergence>, g: Option<&Gap>) -> String {
    let mut s = String::new();
    if let Some(d) = d {
        s += &format!(
            "{core}: first divergence at {what} seq {} (t {} s): {} recorded {:?}, replayed {:?}; \
             inputs: {}",
            d.seq, d.t, d.field, d.recorded, d.replayed, d.input
        );
        if let Some(p) = d.impedance_seq {
            s += &format!(", profile {p}");
        }
        s.push('\n');
    }
    if let Some(g) = g {
        s += &format!("{core}: replayed up to {}, where {}\n", g.published, g.why);
    }
    s
}

/// What is not replayed yet, and why.
fn not_replayed() -> Vec<(String, String)> {
    [
        (
            "the plant-braked-on-its-own trigger",
            "it is judged once a monitor tick, whose batches are not recorded",
        ),
        (
            "timing triggers (heartbeats, deadlines)",
            "they judge wall-clock time, which a replay does not have",
        ),
    ]
    .map(|(a, b)| (a.to_string(), b.to_string()))
    .to_vec()
}

/// The recording at `path`: run.mcap inside a report directory, or the file itself.
pub fn read(path: &Path) -> Result<(String, Vec<u8>), ReplayError> {
    let file = if path.is_dir() {
        path.join("run.mcap")
    } else {
        path.to_path_buf()
    };
    let source = file.display().to_string();
    let bytes =
        robot_config::untrusted::read_bytes(&file, robot_config::untrusted::RECORDING_LIMIT)
            .map_err(|source| ReplayError::Read {
                path: file.display().to_string(),
                source,
            })?;
    Ok((source, bytes))
}

/// Replays the recording `bytes` (named `source`), with `with` (a what-if file's text and its name)
/// merged over its recorded config.
pub fn replay(
    bytes: &[u8],
    source: &str,
    with: Option<(&str, &str)>,
) -> Result<ReplayReport, ReplayError> {
    let (rec, cfg) = recording_and_config(bytes, source, with)?;
    Ok(ReplayReport {
        source: source.to_string(),
        recorded_by: rec.program_version.clone(),
        with: with.map(|(_, name)| name.to_string()),
        controller: controller::replay(&rec, &cfg),
        estimator: estimator::replay(&rec, &cfg),
        triggers: triggers::replay(&rec, &cfg),
        not_replayed: not_replayed(),
        cut: rec.cut.clone(),
        unreadable: rec.unreadable,
    })
}

/// The recording `bytes` (named `source`) and the config its cores run with (`with` over it).
fn recording_and_config(
    bytes: &[u8],
    source: &str,
    with: Option<(&str, &str)>,
) -> Result<(Recording, Config), ReplayError> {
    let rec = Recording::read(bytes).map_err(|e| ReplayError::NotARecording {
        path: source.to_string(),
        source: e,
    })?;
    let cfg = config_of(&rec, source, with)?;
    Ok((rec, cfg))
}

/// The controller's commands of the recording `bytes`, replayed with `with` over its config, each
/// beside its recording (what `--with --out` writes).
pub fn command_rows(
    bytes: &[u8],
    source: &str,
    with: Option<(&str, &str)>,
) -> Result<Vec<controller::CommandRow>, ReplayError> {
    let (rec, cfg) = recording_and_config(bytes, source, with)?;
    Ok(controller::replay_to(&rec, &cfg, u64::MAX, true).rows)
}

/// The recording `bytes` resimulated from `opt.at_s` with `with` over its config.
pub fn resim(
    bytes: &[u8],
    source: &str,
    with: Option<(&str, &str)>,
    opt: resim::ResimOptions,
) -> Result<(resim::ResimReport, Vec<resim::ResimRow>), ReplayError> {
    let (rec, cfg) = recording_and_config(bytes, source, with)?;
    resim::resim(&rec, &cfg, opt).map_err(|e| ReplayError::Resim {
        path: source.to_string(),
        source: e,
    })
}

/// The config the cores run with: the recorded one, parsed as the children parsed it, with the
/// what-if over it.
pub fn config_of(
    rec: &Recording,
    source: &str,
    with: Option<(&str, &str)>,
) -> Result<Config, ReplayError> {
    let text = rec.config_toml.as_deref().ok_or(ReplayError::NoConfig {
        path: source.to_string(),
    })?;
    let origin = format!("{source}: {}", robot_config::processes::CONFIG_ATTACHMENT);
    let cfg = Config::from_preset_and_toml(robot_config::Preset::Default, text, &origin).map_err(
        |e| ReplayError::Config {
            path: origin,
            source: e,
        },
    )?;
    match with {
        None => Ok(cfg),
        Some((text, name)) => cfg
            .with_overrides(text, name)
            .map_err(|e| ReplayError::Config {
                path: name.to_string(),
                source: e,
            }),
    }
}
