//! How much the stack's binaries say on stderr: `-q` (warnings and errors only), the default (also
//! what happens: starts, exits, faults, stops), `-v` (also debug details), `-vv` (also iceoryx2's own
//! warnings, which are otherwise held back). `RUST_LOG` (`error`, `warn`, `info`, `debug`, `trace`)
//! sets the level when no flag does; the supervisor hands its level to its children through it.
//! A line's level comes from its text: `error:` an error, `warning:` a warning, `debug:` a detail,
//! anything else news. A line that answers what was asked (`say_always!`: the address a port 0 was
//! given) is said at every level. The level is one atomic, read without a lock on every line.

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

/// Sets the level: `-q` and `-v` counts when given, else `RUST_LOG`, else info. Also in `RUST_LOG`
/// of this process, so the children it starts say as much.
pub fn apply(quiet: u8, verbose: u8) -> Level {
    let from_env = std::env::var("RUST_LOG")
        .ok()
        .and_then(|v| Level::parse(&v));
    let l = match (quiet, verbose, from_env) {
        (0, 0, Some(l)) => l,
        (0, 0, None) => Level::Info,
        (q, 0, _) if q > 0 => Level::Warn,
        (_, 1, _) => Level::Debug,
        _ => Level::Trace,
    };
    LEVEL.store(l as u8, Ordering::Relaxed);
    // SAFETY: set_var races only with other threads reading the environment; this runs first in
    // main, before any thread starts.
    unsafe { std::env::set_var("RUST_LOG", l.name()) };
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
}

impl Verbosity {
    /// Sets the process's level (see [`apply`]); call first in `main`.
    pub fn apply(&self) -> Level {
        apply(self.quiet, self.verbose)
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
