//! The real-time plumbing shared by every process, written once:
//!
//! - [`clock`]: CLOCK_MONOTONIC stamps and absolute-deadline sleeps (`clock_nanosleep(TIMER_ABSTIME)`);
//! - [`schedule`]: the period and overrun arithmetic, pure and tested without sleeping;
//! - [`priority`]: SCHED_FIFO, mlockall and CPU affinity, with one clear warning when not permitted;
//! - [`alloc_count`]: a counting global allocator that proves the hot loops allocate nothing;
//! - [`sys`]: the one home of the libc calls, behind small safe functions;
//! - [`ipc`]: the per-run iceoryx2 configuration (prefix, private root directory) and node creation;
//! - [`child`]: the command line, config loading, shutdown flag and heartbeat of a child process;
//! - [`task`]: the one child skeleton (open, stand by, loop, step, finish) every child runs;
//! - [`termination`]: a child's SIGTERM and who sent it (a stop from outside waits for the supervisor's);
//! - [`shield`]: the CPU shield of a run (other tasks and IRQs off the control CPU), and its restore;
//! - [`steal`]: the steal injector, a SCHED_FIFO 99 busy loop pinned to one CPU (a stolen vCPU);
//! - [`cli`]: the config arguments and usage error every binary shares.

#[allow(unsafe_code)] // the workspace denies it; this module's blocks each carry a SAFETY line
pub mod alloc_count;

/// The git commit the stack was built from (12 hex digits; empty outside a checkout).
pub const GIT_COMMIT: &str = env!("ROBOT_STACK_GIT_COMMIT");

/// Every binary's `--version`: the workspace's version and the commit.
pub const VERSION: &str = if GIT_COMMIT.is_empty() {
    env!("CARGO_PKG_VERSION")
} else {
    concat!(
        env!("CARGO_PKG_VERSION"),
        " (git ",
        env!("ROBOT_STACK_GIT_COMMIT"),
        ")"
    )
};

pub mod child;
pub mod cli;
pub mod clock;
pub mod docs;
pub mod ipc;
pub mod log;
pub mod priority;
pub mod schedule;
pub mod shield;
pub mod steal;
#[allow(unsafe_code)] // the workspace denies it; this module's blocks each carry a SAFETY line
pub mod sys;
pub mod table;
pub mod task;
#[allow(unsafe_code)] // the workspace denies it; this module's blocks each carry a SAFETY line
pub mod termination;
pub mod text;
#[allow(unsafe_code)] // the workspace denies it; this module's blocks each carry a SAFETY line
pub mod verbosity;

#[doc(hidden)]
pub use clap as __clap;

/// `eprintln!` that never panics: a closed or broken stderr (`2>&1 | head -c 10`) drops the line
/// instead of killing the process that writes it.
#[macro_export]
macro_rules! say {
    ($($t:tt)*) => {{
        let mut buf = [0u8; 4096];
        let line = $crate::format_line(&mut buf, format_args!($($t)*));
        match $crate::verbosity::level_of(line.as_bytes()) {
            $crate::verbosity::Level::Error => $crate::__tracing::error!("{}", line),
            $crate::verbosity::Level::Warn => $crate::__tracing::warn!("{}", line),
            $crate::verbosity::Level::Info => $crate::__tracing::info!("{}", line),
            $crate::verbosity::Level::Debug => $crate::__tracing::debug!("{}", line),
            $crate::verbosity::Level::Trace => $crate::__tracing::trace!("{}", line),
        }
    }};
}

/// A line at the error level (its text names the process and says `error:`), through `tracing`.
#[macro_export]
macro_rules! error {
    ($($t:tt)*) => {{ $crate::__tracing::error!($($t)*) }};
}

/// A line at the warning level (its text names the process and says `warning:`).
#[macro_export]
macro_rules! warn {
    ($($t:tt)*) => {{ $crate::__tracing::warn!($($t)*) }};
}

/// A line of news: what happens (starts, exits, faults, stops).
#[macro_export]
macro_rules! info {
    ($($t:tt)*) => {{ $crate::__tracing::info!($($t)*) }};
}

/// A detail, shown with `-v`: a decision and its inputs (its text says `debug:`).
#[macro_export]
macro_rules! debug {
    ($($t:tt)*) => {{ $crate::__tracing::debug!($($t)*) }};
}

#[doc(hidden)]
pub use tracing as __tracing;

/// `args` formatted into `buf` (nothing allocated), cut at a character boundary when longer.
#[doc(hidden)]
pub fn format_line<'a>(buf: &'a mut [u8], args: std::fmt::Arguments) -> std::borrow::Cow<'a, str> {
    use std::io::Write as _;
    let mut cur = std::io::Cursor::new(&mut buf[..]);
    match write!(cur, "{args}") {
        Ok(()) => {
            let n = cur.position() as usize;
            String::from_utf8_lossy(&buf[..n])
        }
        Err(_) => std::borrow::Cow::Owned(args.to_string()),
    }
}

/// [`say!`] at every level, `-q` included: for a line that is the answer to what was asked (the
/// address a port 0 was given), not news.
#[macro_export]
macro_rules! say_always {
    ($($t:tt)*) => {{
        $crate::write_line(format_args!($($t)*));
    }};
}

/// One line on stderr in one write, whatever the level, stamped as the subscriber's lines are (see
/// `log`). A character that would act on the terminal (an escape sequence in a path or a report's
/// field: see [`text`]) is written escaped.
pub fn write_line(args: std::fmt::Arguments) {
    use std::io::Write as _;
    let mut buf = [0u8; 4096];
    let line = format_line(&mut buf, args);
    let text = format!("{}{}\n", log::stamp(), text::lines(&line));
    let _ = std::io::stderr().write_all(text.as_bytes());
}

/// `println!` that never panics: a closed stdout (`stack-bench ... | head`) drops the line.
#[macro_export]
macro_rules! outln {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($t)*);
    }};
}

/// `print!` that never panics: a closed stdout (`supervisor run | true`) drops the text.
#[macro_export]
macro_rules! out {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = write!(std::io::stdout(), $($t)*).and_then(|_| std::io::stdout().flush());
    }};
}

/// The `main` of a child binary, written once: installs the counting allocator, parses the task's
/// command line (`Task::Args`), and runs the task with [`task::run`]; prints the error chain and
/// exits 1 on failure.
#[macro_export]
macro_rules! child_main {
    ($task:ty) => {
        #[global_allocator]
        static ALLOC: $crate::alloc_count::CountingAllocator =
            $crate::alloc_count::CountingAllocator;

        fn main() -> std::process::ExitCode {
            use $crate::task::Task as _;
            let args = $crate::docs::parse::<<$task as $crate::task::Task>::Args>();
            AsRef::<$crate::verbosity::Verbosity>::as_ref(&args).apply();
            let who = <$task>::PROCESS.binary();
            $crate::child::exit_on_error(who, $crate::task::run::<$task>(&args))
        }
    };
}

/// A child binary, written once: its command line (every child's options, or `$args`, which holds
/// them), `--help`'s text `$about`, and [`child_main!`] running the task `$task`.
#[macro_export]
macro_rules! child_binary {
    ($task:ty, $about:literal) => {
        $crate::child_binary!($task, $about, $crate::child::ChildArgs);
    };
    ($task:ty, $about:literal, $args:ty) => {
        #[derive($crate::__clap::Parser)]
        #[command(version = $crate::VERSION, about = $about)]
        pub(crate) struct Args {
            #[command(flatten)]
            pub(crate) args: $args,
            #[command(flatten)]
            pub(crate) verbosity: $crate::verbosity::Verbosity,
        }

        impl AsRef<$crate::child::ChildArgs> for Args {
            fn as_ref(&self) -> &$crate::child::ChildArgs {
                self.args.as_ref()
            }
        }

        impl AsRef<$crate::verbosity::Verbosity> for Args {
            fn as_ref(&self) -> &$crate::verbosity::Verbosity {
                &self.verbosity
            }
        }

        $crate::child_main!($task);

        /// Every restart its task supports (`Task::RESUMES`) parses as the supervisor writes it.
        #[cfg(test)]
        #[test]
        fn its_command_line_parses_every_restart_its_task_supports() {
            $crate::task::assert_parses_its_restarts::<$task>();
        }
    };
}
