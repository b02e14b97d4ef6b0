//! How much the stack's binaries say on stderr: `-q` (warnings and errors only), the default (also
//! what happens: starts, exits, faults, stops), `-v` (also debug details), `-vv` (also iceoryx2's own
//! warnings, which are otherwise held back). `RUST_LOG` sets the level when no flag does (`error`,
//! `warn`, `info`, `debug`, `trace`), and its per-target directives (`supervisor=debug`,
//! `rt::priority=warn`: a target is the module that says the line) refine it either way; the
//! supervisor hands the whole to its children through it. Each line has its level where it is said
//! (`rt::error!`, `rt::warn!`, `rt::info!`, `rt::debug!`); only `say!` takes it from the line's words
//! (`error:`, `warning:`, `debug:`, else news), for a line whose level word is a value. A line that
//! answers what was asked (`say_always!`: the address a port 0 was given) is said at every level.
//! The lines are written by `crate::log`.

use std::sync::atomic::{AtomicU8, Ordering};

/// Message levels, most severe first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
#[repr(u8)]
pub enum Level {
    Error = 0,
    Warn = 1,
    Info = 2,
    Debug = 3,
    Trace = 4,
}

impl Level {
    /// The level's `RUST_LOG` name.
    pub fn name(self) -> &'static str {
        ["error", "warn", "info", "debug", "trace"][self as usize]
    }

    fn parse(s: &str) -> Option<Level> {
        // A plain level, or the default of a `target=level,...` list.
        let s = s.split(',').find(|d| !d.contains('=')).unwrap_or(s).trim();
        Some(match s.to_ascii_lowercase().as_str() {
            "error" | "off" => Level::Error,
            "warn" | "warning" => Level::Warn,
            "info" => Level::Info,
            "debug" => Level::Debug,
            "trace" => Level::Trace,
            _ => return None,
        })
    }
}

static LEVEL: AtomicU8 = AtomicU8::new(Level::Info as u8);

/// The level in force.
pub fn level() -> Level {
    match LEVEL.load(Ordering::Relaxed) {
        0 => Level::Error,
        1 => Level::Warn,
        2 => Level::Info,
        3 => Level::Debug,
        _ => Level::Trace,
    }
}

/// Sets the level: `-q` and `-v` counts when given, else `RUST_LOG`, else info, with `RUST_LOG`'s
/// per-target directives over it; installs the subscriber that writes the lines (`crate::log`,
/// stamped as `time` says). Also in `RUST_LOG` of this process, so the children it starts say as
/// much.
pub fn apply(quiet: u8, verbose: u8, time: crate::log::LogTime) -> Level {
    let env = std::env::var("RUST_LOG").ok();
    let from_env = env.as_deref().and_then(Level::parse);
    let l = match (quiet, verbose, from_env) {
        (0, 0, Some(l)) => l,
        (0, 0, None) => Level::Info,
        (q, 0, _) if q > 0 => Level::Warn,
        (_, 1, _) => Level::Debug,
        _ => Level::Trace,
    };
    LEVEL.store(l as u8, Ordering::Relaxed);
    let targets = (env.as_deref().unwrap_or("").split(','))
        .map(str::trim)
        .filter(|d| d.contains('='));
    let targets: Vec<&str> = targets.collect();
    // Zenoh's own lines one level quieter than ours (its INFO is its start-up chatter), unless
    // RUST_LOG says otherwise for it.
    let zenoh = match l {
        Level::Error | Level::Warn => "zenoh=error",
        Level::Info => "zenoh=warn",
        Level::Debug => "zenoh=info",
        Level::Trace => "zenoh=debug",
    };
    let zenoh = (!targets.iter().any(|t| t.starts_with("zenoh"))).then_some(zenoh);
    let directives: Vec<&str> = std::iter::once(l.name())
        .chain(zenoh)
        .chain(targets)
        .collect();
    let directives = directives.join(",");
    // SAFETY: set_var races only with other threads reading the environment; this runs first in
    // main, before any thread starts.
    unsafe {
        std::env::set_var("RUST_LOG", &directives);
        if time == crate::log::LogTime::None {
            std::env::set_var(crate::log::LOG_TIME_ENV, "none");
        }
    }
    crate::log::install(&directives);
    l
}

/// The level of a line by its text (see the module's doc).
pub fn level_of(line: &[u8]) -> Level {
    let head = &line[..line.len().min(64)];
    let has = |w: &[u8]| head.windows(w.len()).any(|x| x == w);
    if has(b"error:") {
        Level::Error
    } else if has(b"warning:") {
        Level::Warn
    } else if has(b"debug:") {
        Level::Debug
    } else {
        Level::Info
    }
}

/// `-q`, `-v`, `-vv` of every binary.
#[derive(clap::Args, Debug, Clone, Copy, Default)]
pub struct Verbosity {
    /// Say less on stderr: warnings and errors only.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub quiet: u8,
    /// Say more on stderr: -v debug details, -vv trace details and, in a binary that speaks
    /// iceoryx2, its own warnings (RUST_LOG=debug, trace do the same).
    #[arg(short, long, action = clap::ArgAction::Count, global = true, conflicts_with = "quiet")]
    pub verbose: u8,
    /// Whether each stderr line starts with its UTC time stamp (`none`: for a journal that stamps
    /// lines itself). The children started follow it.
    #[arg(long, value_enum, default_value_t = crate::log::LogTime::Utc, global = true, value_name = "WHEN")]
    pub log_time: crate::log::LogTime,
}

impl Verbosity {
    /// Sets the process's level (see [`apply`]); call first in `main`.
    pub fn apply(&self) -> Level {
        apply(self.quiet, self.verbose, self.log_time)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_has_the_level_of_its_words_and_rust_log_names_parse() {
        assert_eq!(level_of(b"error: no such file"), Level::Error);
        assert_eq!(level_of(b"supervisor: warning: unpinned"), Level::Warn);
        assert_eq!(level_of(b"supervisor: debug: placement"), Level::Debug);
        assert_eq!(level_of(b"supervisor: shutting down"), Level::Info);
        assert_eq!(Level::parse("WARN"), Some(Level::Warn));
        assert_eq!(Level::parse("iceoryx2=trace,debug"), Some(Level::Debug));
        assert_eq!(Level::parse("loud"), None);
    }
}
