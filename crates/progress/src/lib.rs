//! Progress on stderr for work that takes more than a few seconds (`stack-bench latency`, `soak`,
//! `faults`, `steal`, a long `simulate`), through `indicatif`: drawn only when stderr is a terminal
//! and the level lets info lines through (not under `-q`); nothing at all otherwise, so a log or a
//! pipe gets no control characters. Cleared when done (dropped).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// How often a timed bar follows the clock.
const CLOCK_TICK: Duration = Duration::from_millis(250);

/// One bar.
pub struct Progress {
    bar: ProgressBar,
    clock: Option<(Arc<AtomicBool>, std::thread::JoinHandle<()>)>,
}

fn target() -> ProgressDrawTarget {
    if rt::verbosity::level() < rt::verbosity::Level::Info {
        return ProgressDrawTarget::hidden();
    }
    // Hidden by itself when stderr is not a terminal.
    ProgressDrawTarget::stderr()
}

fn styled(what: &str, template: &str) -> ProgressStyle {
    let template = format!("{what} {template}");
    ProgressStyle::with_template(&template)
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ")
}

impl Progress {
    /// `what` in `total` steps of `unit`, advanced by [`Progress::inc`] or [`Progress::set`].
    pub fn counted(what: &str, total: u64, unit: &str) -> Progress {
        let bar = ProgressBar::with_draw_target(Some(total), target());
        let template =
            format!("[{{bar:30}}] {{pos}}/{{len}} {unit}, {{elapsed}} (~{{eta}} left) {{msg}}");
        bar.set_style(styled(what, &template));
        Progress { bar, clock: None }
    }

    /// `what` for `total_s` seconds, advanced by the clock (the message says what runs now).
    pub fn timed(what: &str, total_s: u64) -> Progress {
        let bar = ProgressBar::with_draw_target(Some(total_s.max(1)), target());
        bar.set_style(styled(what, "[{bar:30}] {pos}/{len} s {msg}"));
        let stop = Arc::new(AtomicBool::new(false));
        let (b, s) = (bar.clone(), stop.clone());
        let t0 = Instant::now();
        let clock = std::thread::Builder::new()
            .name("progress".into())
            .spawn(move || {
                while !s.load(Ordering::Relaxed) {
                    b.set_position(t0.elapsed().as_secs());
                    std::thread::sleep(CLOCK_TICK);
                }
            })
            .ok()
            .map(|h| (stop, h));
        Progress { bar, clock }
    }

    /// One step more.
    pub fn inc(&self) {
        self.bar.inc(1);
    }

    /// `done` steps done.
    pub fn set(&self, done: u64) {
        self.bar.set_position(done);
    }

    /// What runs now, beside the bar.
    pub fn say(&self, what: impl Into<String>) {
        self.bar.set_message(what.into());
    }

    /// Runs `f` (which prints) with the bar out of the way, and draws it again after.
    pub fn suspend<R>(&self, f: impl FnOnce() -> R) -> R {
        self.bar.suspend(f)
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        if let Some((stop, h)) = self.clock.take() {
            stop.store(true, Ordering::Relaxed);
            let _ = h.join();
        }
        self.bar.finish_and_clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn off_a_terminal_nothing_is_drawn_and_the_counts_still_hold() {
        // The test harness's stderr is captured (not a terminal).
        let p = Progress::counted("faults", 3, "faults");
        assert!(p.bar.is_hidden());
        p.inc();
        p.set(2);
        p.say("kill:plant@2");
        assert_eq!(p.bar.position(), 2);
        let t = Progress::timed("soak", 5);
        assert!(t.bar.is_hidden());
        drop(t);
    }
}
