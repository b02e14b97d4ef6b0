//! Every binary's stderr, through `tracing`: one subscriber per process (`tracing-subscriber`, its
//! `EnvFilter` fed by `-q`/`-v` and `RUST_LOG`'s per-target directives, see `verbosity`), whose
//! formatter writes each event as one line in one write: the UTC time stamp (to the microsecond;
//! `--log-time none` leaves it out), then the line as it was said (`plant-proc: warning: ...`: the
//! process and the level are the line's own words), escaped for the terminal. Lines come out in the
//! order they were said, and the real-time loops never say one (they hand their records to the
//! supervisor's report thread, which says them).

use std::fmt::Write as _;

use tracing::{Event, Subscriber};
use tracing_subscriber::fmt::format::Writer;
use tracing_subscriber::fmt::time::{FormatTime as _, SystemTime};
use tracing_subscriber::fmt::{FmtContext, FormatEvent, FormatFields};
use tracing_subscriber::registry::LookupSpan;

/// Whether stderr lines carry their time stamp.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum LogTime {
    /// UTC, RFC 3339, to the microsecond.
    #[default]
    Utc,
    /// None (for a journal that stamps lines itself).
    None,
}

/// The environment variable that hands `--log-time none` to the children.
pub const LOG_TIME_ENV: &str = "ROBOT_STACK_LOG_TIME";

/// The line format (see the module's doc).
struct Lines {
    time: LogTime,
}

/// The `message` field of an event.
struct Message<'a>(&'a mut String);

impl tracing::field::Visit for Message<'_> {
    fn record_str(&mut self, field: &tracing::field::Field, value: &str) {
        if field.name() == "message" {
            self.0.push_str(value);
        }
    }

    fn record_debug(&mut self, field: &tracing::field::Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            let _ = write!(self.0, "{value:?}");
        }
    }
}

/// Every field of an event: its message, then `name=value` for each other one.
struct Fields<'a>(&'a mut String);

impl tracing::field::Visit for Fields<'_> {
    fn record_debug(&mut self, field: &tracing::field::Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            let _ = write!(self.0, "{value:?}");
        } else {
            let _ = write!(self.0, " {}={value:?}", field.name());
        }
    }
}

/// Whether a target is a library's: one that says its lines through `tracing` itself (Zenoh's),
/// not through this crate's `say!` (whose lines name their process and level in their words).
fn is_foreign(target: &str) -> bool {
    target.starts_with("zenoh")
}

/// The level as this stack's lines say it (`verbosity::level_of` reads it back).
fn level_word(l: tracing::Level) -> &'static str {
    match l {
        tracing::Level::ERROR => "error: ",
        tracing::Level::WARN => "warning: ",
        tracing::Level::INFO => "info: ",
        tracing::Level::DEBUG => "debug: ",
        tracing::Level::TRACE => "trace: ",
    }
}

/// This program's name (`bridge-proc`), from its executable.
fn program() -> &'static str {
    static NAME: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    NAME.get_or_init(|| {
        std::env::args_os()
            .next()
            .and_then(|a| {
                std::path::Path::new(&a)
                    .file_name()
                    .map(|f| f.to_string_lossy().into_owned())
            })
            .unwrap_or_else(|| "robot-stack".into())
    })
}

impl<S, N> FormatEvent<S, N> for Lines
where
    S: Subscriber + for<'a> LookupSpan<'a>,
    N: for<'a> FormatFields<'a> + 'static,
{
    fn format_event(
        &self,
        _ctx: &FmtContext<'_, S, N>,
        mut w: Writer<'_>,
        event: &Event<'_>,
    ) -> std::fmt::Result {
        if self.time == LogTime::Utc {
            SystemTime.format_time(&mut w)?;
            w.write_char(' ')?;
        }
        let mut text = String::new();
        let meta = event.metadata();
        if is_foreign(meta.target()) {
            // A library's line (Zenoh's): said as ours are, with the process, the level and its
            // target, then its message and its other fields.
            let _ = write!(
                text,
                "{}: {}{}: ",
                program(),
                level_word(*meta.level()),
                meta.target()
            );
            event.record(&mut Fields(&mut text));
        } else {
            event.record(&mut Message(&mut text));
        }
        writeln!(w, "{}", crate::text::lines(&text))
    }
}

/// The time stamp a line said outside the subscriber (`say_always!`) starts with, space included.
pub fn stamp() -> String {
    let mut s = String::new();
    if time() == LogTime::Utc {
        let _ = SystemTime.format_time(&mut Writer::new(&mut s));
        s.push(' ');
    }
    s
}

/// Whether lines are stamped: `--log-time`, or what the parent handed down.
fn time() -> LogTime {
    match std::env::var(LOG_TIME_ENV).as_deref() {
        Ok("none") => LogTime::None,
        _ => LogTime::Utc,
    }
}

/// Installs the process's subscriber with `directives` (an `EnvFilter` text: `info,supervisor=debug`).
/// Once; a second call changes nothing.
pub(crate) fn install(directives: &str) {
    let filter = tracing_subscriber::EnvFilter::builder().parse_lossy(directives);
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        // A closed stderr drops the line; the subscriber's own report of it would panic there.
        .log_internal_errors(false)
        .event_format(Lines { time: time() })
        .try_init();
}
