//! `stack-tools replay`: its arguments and its four forms (replay, what-if, resim, export), each
//! with its exit code.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use rt::cli::usage_error;
use stack_tools::replay;

/// Re-run a recording through the same pure cores the processes run, with the config it carries,
/// and compare what they compute with what was recorded, bit for bit: the controller (each recorded
/// state and the profile in force, then the command), the estimator (the states each period
/// drained, then the profile) and the supervisor's data triggers (the same safe stop). Prints per
/// core the messages compared, equal, and the first divergence (tick, field, recorded and replayed
/// values, the tick's inputs). Exit 0 when all are equal, 1 on a divergence (or a resim that departs
/// past --tolerance), 2 on a recording that cannot be replayed (saying what is missing).
#[derive(clap::Args)]
pub struct ReplayArgs {
    /// A report directory (its run.mcap) or a recording.
    recording: PathBuf,
    /// A what-if: this TOML merged over the recorded config (tables merge, values replace), open
    /// loop on the recorded states; the first divergence is where the command stream departs. With
    /// --resim, the config the resim runs with.
    #[arg(long = "with", value_name = "FILE.toml")]
    with: Option<PathBuf>,
    /// Closed loop: start the lockstep simulation at the first recorded state at or after T (s of
    /// simulated time), the plant resumed there and the controller and estimator replayed up to
    /// it, run on, and compare each state with the recorded one.
    #[arg(long, value_name = "T", value_parser = seconds, conflicts_with = "export")]
    resim: Option<f64>,
    /// With --resim: simulate at most this long, s (default: to the recording's last state).
    #[arg(long = "for", value_name = "SECONDS", value_parser = seconds, requires = "resim")]
    for_s: Option<f64>,
    /// With --resim: the distance from the recorded position past which the resim departs, m.
    #[arg(long, value_name = "METRES", default_value_t = 1e-6, value_parser = seconds, requires = "resim")]
    tolerance: f64,
    /// Write what was computed beside what was recorded into the new directory DIR (it must not
    /// exist): commands.csv and commands.png (recorded and replayed u, TDE error, adaptive gain per
    /// command), or with --resim resim.csv and resim.png (recorded and resimulated position and
    /// command per tick).
    #[arg(long, value_name = "DIR", conflicts_with = "export")]
    out: Option<PathBuf>,
    /// Print the result as JSON on stdout instead of the text.
    #[arg(long)]
    json: bool,
    /// Cut the window T0..T1 (or ..T1; seconds from the recording's first message) into a new
    /// recording FILE that replays on its own (what the cores read from the start, every channel
    /// within the window), then replay that: an incident kept as a test (drop it into
    /// crates/system-tests/incidents/). FILE must not exist.
    #[arg(long, num_args = 2, value_names = ["T0..T1", "FILE"], conflicts_with = "with")]
    export: Vec<String>,
}

/// A finite, non-negative number (seconds, metres).
fn seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("{s:?} is not a finite number >= 0")),
    }
}

/// Runs the form `a` asks for.
pub fn run(a: &ReplayArgs) -> ExitCode {
    if let [window, file] = a.export.as_slice() {
        return export_command(&a.recording, window, Path::new(file), a.json);
    }
    let what_if = match &a.with {
        None => None,
        Some(p) => {
            match robot_config::untrusted::read_text(p, robot_config::untrusted::CONFIG_LIMIT) {
                Ok(text) => Some((text, p.display().to_string())),
                Err(e) => return usage_error(format!("--with {}: {e}", p.display())),
            }
        }
    };
    let (source, bytes) = match replay::read(&a.recording) {
        Ok(r) => r,
        Err(e) => return usage_error(e),
    };
    let w = what_if.as_ref().map(|(t, n)| (t.as_str(), n.as_str()));
    match a.resim {
        Some(at_s) => {
            let opt = replay::resim::ResimOptions {
                at_s,
                for_s: a.for_s,
                tolerance_m: a.tolerance,
            };
            resim_command(&bytes, &source, w, opt, a)
        }
        None => replay_command(&bytes, &source, w, a),
    }
}

/// Prints `r` (as JSON with --json, else `text`).
fn print<T: serde::Serialize>(r: &T, json: bool, text: impl FnOnce(&T) -> String) {
    if json {
        rt::out!(
            "{}",
            serde_json::to_string_pretty(r).expect("a report serializes")
        );
    } else {
        rt::out!("{}", text(r));
    }
}

/// Says where `--out` wrote.
fn wrote(files: &[PathBuf]) {
    for f in files {
        rt::say!("stack-tools: wrote {}", f.display());
    }
}

/// The replay (a what-if with --with): 0 all equal, 1 a divergence, 2 a recording (or a what-if)
/// it cannot use.
fn replay_command(bytes: &[u8], source: &str, w: Option<(&str, &str)>, a: &ReplayArgs) -> ExitCode {
    let r = match replay::replay(bytes, source, w) {
        Ok(r) => r,
        Err(e) => return usage_error(e),
    };
    if let Some(dir) = &a.out {
        let rows = replay::command_rows(bytes, source, w);
        match rows.and_then(|rows| replay::side_by_side::write_what_if(dir, &rows)) {
            Ok(files) => wrote(&files),
            Err(e) => return usage_error(e),
        }
    }
    print(&r, a.json, replay::ReplayReport::text);
    ExitCode::from(u8::from(!r.all_equal()))
}

/// The resim: 0 within the tolerance, 1 departed past it, 2 a recording it cannot resume.
fn resim_command(
    bytes: &[u8],
    source: &str,
    w: Option<(&str, &str)>,
    opt: replay::resim::ResimOptions,
    a: &ReplayArgs,
) -> ExitCode {
    let (r, rows) = match replay::resim(bytes, source, w, opt) {
        Ok(r) => r,
        Err(e) => return usage_error(e),
    };
    if let Some(dir) = &a.out {
        match replay::side_by_side::write_resim(dir, &rows) {
            Ok(files) => wrote(&files),
            Err(e) => return usage_error(e),
        }
    }
    print(&r, a.json, replay::resim::ResimReport::text);
    ExitCode::from(u8::from(r.departs.is_some()))
}

/// `--export`: the cut written, then replayed (its exit code is the replay's).
fn export_command(path: &Path, window: &str, out: &Path, json: bool) -> ExitCode {
    let w: replay::export::Window = match window.parse() {
        Ok(w) => w,
        Err(e) => return usage_error(format!("--export {window}: {e}")),
    };
    let done = replay::read(path)
        .and_then(|(source, bytes)| replay::export::export(&bytes, &source, w, out));
    match done {
        Ok(e) => rt::say!(
            "stack-tools: {} messages, {} bytes written to {}",
            e.messages,
            e.bytes,
            out.display()
        ),
        Err(e) => return usage_error(e),
    }
    let (source, bytes) = match replay::read(out) {
        Ok(r) => r,
        Err(e) => return usage_error(e),
    };
    match replay::replay(&bytes, &source, None) {
        Ok(r) => {
            print(&r, json, replay::ReplayReport::text);
            ExitCode::from(u8::from(!r.all_equal()))
        }
        Err(e) => usage_error(e),
    }
}
