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

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::{Arc, Mutex};

    /// The lines `f` says through this formatter, filtered by `directives`.
    fn said(directives: &str, f: impl FnOnce()) -> String {
        let buf = Arc::new(Mutex::new(Vec::<u8>::new()));
        let sink = buf.clone();
        let sub = tracing_subscriber::fmt()
            .with_env_filter(tracing_subscriber::EnvFilter::new(directives))
            .with_writer(move || Sink(sink.clone()))
            .event_format(Lines {
                time: LogTime::None,
            })
            .finish();
        tracing::subscriber::with_default(sub, f);
        let out = buf.lock().unwrap().clone();
        String::from_utf8(out).unwrap()
    }

    struct Sink(Arc<Mutex<Vec<u8>>>);
    impl std::io::Write for Sink {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_zenoh_line_says_its_process_level_target_and_fields_and_is_filtered_one_level_down() {
        let out = said("info,zenoh=warn", || {
            tracing::warn!(target: "zenoh::net::runtime", zid = 7, "link lost");
            tracing::warn!(target: "zenoh_transport::unicast", peer = "a");
            tracing::info!(target: "zenoh::net::runtime", "Zenoh can be reached at: tcp/x");
            tracing::info!(target: "supervisor::run", "supervisor: armed");
        });
        let lines: Vec<&str> = out.lines().collect();
        assert_eq!(lines.len(), 3, "{out}");
        assert!(
            lines[0].ends_with(": warning: zenoh::net::runtime: link lost zid=7"),
            "{out}"
        );
        assert!(
            lines[1].contains("warning: zenoh_transport::unicast:  peer=\"a\""),
            "{out}"
        );
        assert_eq!(lines[2], "supervisor: armed");
    }
}
