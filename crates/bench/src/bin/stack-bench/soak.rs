//! `stack-bench soak`: the nominal scenario, run after run (each a fresh launch), for a given time,
//! idle or (`--steal`) while a random CPU is stolen for 50-300 ms every 2-10 s. Counts safe stops,
//! estimator restarts by cause, warnings, missed commands, and host stalls by kind (every stall
//! accounted for).

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, anyhow};
use serde_json::Value;

use crate::steal::{StealArgs, Stolen, generate};

/// The stall kinds of a report's stall summary.
const STALL_KINDS: [&str; 5] = [
    "whole_machine",
    "one_cpu",
    "plant_only",
    "supervisor_only",
    "estimator_only",
];

/// What a soak counts.
#[derive(Default)]
struct SoakCounts {
    runs: u32,
    safe_stops: BTreeMap<String, u32>,
    /// Estimator restarts by cause (`exits::ExitCause::kind`).
    restarts: BTreeMap<String, u32>,
    tde_warnings: f64,
    gain_warnings: f64,
    missed_commands: f64,
    stalls: f64,
    stall_ms: f64,
    longest_ms: f64,
    by_kind: BTreeMap<String, f64>,
    /// One-CPU stalls by CPU, from the records.
    by_cpu: BTreeMap<String, u32>,
    armed_s: f64,
}

impl SoakCounts {
    fn add(&mut self, rep: &Value) {
        if let Some(r) = rep["safe_stop"]["reason"].as_str() {
            *self.safe_stops.entry(r.to_string()).or_default() += 1;
            rt::say!(
                "stack-bench: run {} ended in a safe stop: {}",
                self.runs,
                rep["safe_stop"]
            );
        }
        for r in rep["estimator_restarts"].as_array().into_iter().flatten() {
            let cause = r["cause"].as_str().unwrap_or("unknown").to_string();
            rt::say!(
                "stack-bench: run {}: estimator restarted: {}",
                self.runs,
                r["why"]
            );
            *self.restarts.entry(cause).or_default() += 1;
        }
        let g = |v: &Value| v.as_f64().unwrap_or(0.0);
        self.tde_warnings += g(&rep["warnings"]["tde_error_warnings"]);
        self.gain_warnings += g(&rep["warnings"]["adaptive_gain_warnings"]);
        self.missed_commands += g(&rep["counts"]["missed_commands"]);
        self.armed_s += g(&rep["armed_duration_s"]);
        let s = &rep["stalls"];
        self.stalls += g(&s["count"]);
        self.stall_ms += g(&s["total_ms"]);
        self.longest_ms = self.longest_ms.max(g(&s["longest_ms"]));
        for k in STALL_KINDS {
            *self.by_kind.entry(k.to_string()).or_default() += g(&s[k]);
        }
        for r in s["records"].as_array().into_iter().flatten() {
            if let Some(c) = r["cpu"].as_u64() {
                *self.by_cpu.entry(format!("cpu{c}")).or_default() += 1;
            }
        }
    }

    fn print(&self, stolen: Option<Stolen>) {
        let stops: u32 = self.safe_stops.values().sum();
        let restarts: u32 = self.restarts.values().sum();
        rt::outln!(
            "soak: {} runs, {:.0} s armed; safe stops {stops}{}; estimator restarts {restarts}{}; \
             warnings: TDE error {}, adaptive gain {}; missed commands {}",
            self.runs,
            self.armed_s,
            by_name(&self.safe_stops),
            by_name(&self.restarts),
            self.tde_warnings,
            self.gain_warnings,
            self.missed_commands
        );
        if let Some(s) = stolen {
            rt::outln!(
                "steals injected: {} ({} ms in all; a random CPU, 50-300 ms, every 2-10 s)",
                s.steals,
                s.total_ms
            );
        }
        let accounted: f64 = self.by_kind.values().sum();
        rt::outln!(
            "host stalls {} (total {:.1} ms, longest {:.1} ms): {}; one CPU by CPU{} (of the \
             records kept); accounted for by kind: {accounted:.0}",
            self.stalls,
            self.stall_ms,
            self.longest_ms,
            pairs(&self.by_kind),
            by_name(&self.by_cpu)
        );
    }
}

/// One run of the nominal scenario, `len` s (with `config` over the defaults); its report.
fn one_run(prefix: &str, len: u64, dir: &Path, config: Option<&Path>) -> Result<Value> {
    let mut cmd = Command::new(crate::bin_dir().join("supervisor"));
    cmd.args(["run", "--prefix", prefix, "--duration", &len.to_string()]);
    if let Some(c) = config {
        cmd.arg("--config").arg(c);
    }
    let st = cmd
        .arg("--report-dir")
        .arg(dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()?;
    let text = std::fs::read_to_string(dir.join("report.json"))
        .with_context(|| format!("{prefix} ended with {st} and no report"))?;
    Ok(serde_json::from_str(&text)?)
}

/// `stack-bench soak`: runs of `run_length` s for `duration` s (with `config` over the defaults); with
/// `steal`, the steal generator runs beside them the whole time.
pub fn soak(
    (duration, run_length): (u64, u64),
    out: &Path,
    config: Option<&Path>,
    steal: Option<&StealArgs>,
) -> Result<()> {
    std::fs::create_dir_all(out)?;
    if let Some(a) = steal {
        a.check()?;
    }
    let stop = Arc::new(AtomicBool::new(false));
    let generator = steal.cloned().map(|a| {
        let stop = stop.clone();
        std::thread::spawn(move || generate(&a, None, &stop, false))
    });
    let start = Instant::now();
    let mut c = SoakCounts::default();
    let mut failed = None;
    let bar = progress::Progress::timed("stack-bench soak", duration);
    while start.elapsed().as_secs() < duration {
        let left = duration - start.elapsed().as_secs();
        let len = run_length.min(left).max(1);
        let prefix = format!("soak{}_{}", std::process::id() % 100000, c.runs);
        let stops: u32 = c.safe_stops.values().sum();
        bar.say(format!("run {}, {stops} safe stops so far", c.runs + 1));
        match one_run(&prefix, len, &out.join(format!("run{}", c.runs)), config) {
            Ok(rep) => c.add(&rep),
            Err(e) => {
                failed = Some(e);
                break;
            }
        }
        c.runs += 1;
        rt::say!(
            "stack-bench: run {} done ({:.0} of {duration} s)",
            c.runs,
            start.elapsed().as_secs_f64()
        );
    }
    drop(bar);
    stop.store(true, Ordering::SeqCst);
    let stolen = match generator {
        Some(g) => Some(
            g.join()
                .map_err(|_| anyhow!("the steal generator panicked"))??,
        ),
        None => None,
    };
    if let Some(e) = failed {
        return Err(e);
    }
    c.print(stolen);
    Ok(())
}

/// `"a 2, b 1"` of a count per name.
fn pairs<K: std::fmt::Display, V: std::fmt::Display>(
    m: &std::collections::BTreeMap<K, V>,
) -> String {
    let parts: Vec<String> = m.iter().map(|(k, v)| format!("{k} {v}")).collect();
    parts.join(", ")
}

/// `" (a 2, b 1)"` of a count per name, empty when there is none.
fn by_name<K: std::fmt::Display, V: std::fmt::Display>(
    m: &std::collections::BTreeMap<K, V>,
) -> String {
    if m.is_empty() {
        return String::new();
    }
    format!(" ({})", pairs(m))
}
