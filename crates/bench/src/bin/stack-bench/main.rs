//! Benchmarks of the real stack that print percentiles (not timed tests):
//!
//! - `stack-bench latency`: a run of the stack beside cyclictest (rt-tests, 1 kHz, SCHED_FIFO 80) measured
//!   the same way in the same session, idle and with `stress-ng --cpu 2`; CPU use and resident memory of
//!   every process.
//! - `stack-bench faults`: a seeded random campaign of faults (SIGKILL / SIGSTOP of a process at a random
//!   time, NaN commands), with detection and stop latency per fault kind.
//! - `stack-bench faults --external`: a seeded campaign of external signals to every process and the
//!   supervisor, each followed by a relaunch: orphans, stale files, relaunch failures.
//! - `stack-bench soak`: the nominal scenario again and again for a given time; counts safe stops,
//!   warnings and host stalls (every stall accounted for by kind).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use hdrhistogram::Histogram;
use rand::Rng;
use tests::campaign_rng;

mod external;
mod latency;

#[derive(Parser)]
#[command(about = "Benchmarks of the real-time stack (latency beside cyclictest; fault campaign)")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// The stack's latency percentiles beside the machine's limit measured back to back (cyclictest,
    /// and ipc-ping: raw iceoryx2 between two processes on one CPU and across CPUs), idle and under
    /// stress-ng --cpu 2, with the ratios and one percentile plot per half.
    Latency {
        /// Seconds per measurement.
        #[arg(long, default_value_t = 60)]
        duration: u64,
        /// Output directory (reports of each run).
        #[arg(long, default_value = "bench-out/latency")]
        out: PathBuf,
        /// Only the idle half, or only the stress-ng half.
        #[arg(long, value_parser = ["idle", "stress"])]
        only: Option<String>,
        /// The stack's preset; its period sets cyclictest's interval and ipc-ping's (`paper-10k`:
        /// 100 us).
        #[arg(long, default_value = "default")]
        preset: robot_config::Preset,
    },
    /// The nominal scenario, run after run (each `--run-length` s, a fresh launch), for `--duration` s:
    /// safe stops, warnings and host stalls.
    Soak {
        /// Total seconds.
        #[arg(long, default_value_t = 1200)]
        duration: u64,
        /// Seconds per run (the paper's scenario is 40 s).
        #[arg(long, default_value_t = 40)]
        run_length: u64,
        #[arg(long, default_value = "bench-out/soak")]
        out: PathBuf,
    },
    /// A seeded random campaign of faults, with detection and stop latency per fault kind; with
    /// `--external`, of signals from outside (SIGKILL, SIGSTOP, SIGTERM, SIGINT to each process and
    /// the supervisor, each followed by a relaunch): orphans, stale files, relaunch failures.
    Faults {
        #[arg(long, default_value_t = 200)]
        count: u32,
        /// External signals instead of injected faults.
        #[arg(long)]
        external: bool,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long, default_value = "bench-out/faults")]
        out: PathBuf,
    },
}

fn bin_dir() -> PathBuf {
    std::env::current_exe()
        .unwrap()
        .parent()
        .unwrap()
        .to_path_buf()
}

fn have(tool: &str) -> bool {
    Command::new("sh")
        .arg("-c")
        .arg(format!("command -v {tool}"))
        .stdout(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

fn faults(count: u32, seed: u64, out: &Path) -> Result<()> {
    std::fs::create_dir_all(out)?;
    let mut rng = campaign_rng(seed);
    let mut det: BTreeMap<String, Histogram<u64>> = BTreeMap::new();
    let mut brk: BTreeMap<String, Histogram<u64>> = BTreeMap::new();
    let mut outcomes: BTreeMap<String, BTreeMap<String, u32>> = BTreeMap::new();
    let new_h = || Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3).unwrap();
    for i in 0..count {
        let kind = match rng.random_range(0..7) {
            0 | 1 => "kill:controller",
            2 => "kill:plant",
            3 => "kill:estimator",
            4 | 5 => "stop:controller",
            _ => "nan-command",
        };
        let at = 1.0 + rng.random_range(0..1000) as f64 / 1000.0;
        let prefix = format!("fc{}_{i}", std::process::id() % 100000);
        let dir = out.join(format!("run{i}"));
        let st = Command::new(bin_dir().join("supervisor"))
            .args([
                "run",
                "--prefix",
                &prefix,
                "--duration",
                "2.5",
                "--inject",
                &format!("{kind}@{at:.3}"),
                "--report-dir",
            ])
            .arg(&dir)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()?;
        let rep: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("report.json"))?)?;
        let reason = rep["safe_stop"]["reason"]
            .as_str()
            .unwrap_or("recovered")
            .to_string();
        *outcomes
            .entry(kind.into())
            .or_default()
            .entry(format!("{reason} (exit {})", st.code().unwrap_or(-1)))
            .or_default() += 1;
        if let Some(d) = rep["safe_stop"]["detection_latency_ms"].as_f64() {
            det.entry(kind.into())
                .or_insert_with(new_h)
                .record(((d * 1e6) as u64).max(1))?;
        }
        if let Some(b) = rep["safe_stop"]["stop_latency_braking_ms"].as_f64() {
            brk.entry(kind.into())
                .or_insert_with(new_h)
                .record(((b * 1e6) as u64).max(1))?;
        }
        let _ = std::fs::remove_dir_all(&dir);
        if (i + 1) % 20 == 0 {
            eprintln!("stack-bench: {} of {count} faults", i + 1);
        }
    }
    print_campaign(count, seed, &outcomes, &det, &brk);
    Ok(())
}

/// The campaign's table: outcomes per fault kind, detection and brake latencies.
fn print_campaign(
    count: u32,
    seed: u64,
    outcomes: &BTreeMap<String, BTreeMap<String, u32>>,
    det: &BTreeMap<String, Histogram<u64>>,
    brk: &BTreeMap<String, Histogram<u64>>,
) {
    println!("fault campaign: {count} faults, seed {seed}");
    println!(
        "{:<18} {:>6} {:>10} {:>10} {:>10}   {:>10} {:>10} {:>10}",
        "fault", "n", "det p50", "det p99", "det max", "brake p50", "brake p99", "brake max"
    );
    let ms = |h: Option<&Histogram<u64>>, q: f64| {
        h.map(|h| {
            format!(
                "{:.3}",
                if q >= 1.0 {
                    h.max()
                } else {
                    h.value_at_quantile(q)
                } as f64
                    / 1e6
            )
        })
        .unwrap_or_else(|| "-".into())
    };
    for (kind, o) in outcomes {
        let n: u32 = o.values().sum();
        let (d, b) = (det.get(kind), brk.get(kind));
        println!(
            "{:<18} {:>6} {:>10} {:>10} {:>10}   {:>10} {:>10} {:>10}",
            kind,
            n,
            ms(d, 0.5),
            ms(d, 0.99),
            ms(d, 1.0),
            ms(b, 0.5),
            ms(b, 0.99),
            ms(b, 1.0)
        );
        for (r, c) in o {
            println!("    {c:>4} x {r}");
        }
    }
    println!(
        "(latencies in ms: detection = fault onset to trigger; brake = trigger to the first state showing the plant braking)"
    );
}

/// What a soak counts.
#[derive(Default)]
struct SoakCounts {
    runs: u32,
    safe_stops: BTreeMap<String, u32>,
    tde_warnings: f64,
    gain_warnings: f64,
    missed_commands: f64,
    stalls: f64,
    stall_ms: f64,
    longest_ms: f64,
    by_kind: BTreeMap<String, f64>,
    armed_s: f64,
}

fn soak(duration: u64, run_length: u64, out: &Path) -> Result<()> {
    std::fs::create_dir_all(out)?;
    let start = Instant::now();
    let mut c = SoakCounts::default();
    while start.elapsed().as_secs() < duration {
        let left = duration - start.elapsed().as_secs();
        let len = run_length.min(left).max(1);
        let prefix = format!("soak{}_{}", std::process::id() % 100000, c.runs);
        let dir = out.join(format!("run{}", c.runs));
        let st = Command::new(bin_dir().join("supervisor"))
            .args(["run", "--prefix", &prefix, "--duration", &len.to_string()])
            .arg("--report-dir")
            .arg(&dir)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()?;
        let rep: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("report.json"))?)
                .with_context(|| format!("run {} ended with {st} and no report", c.runs))?;
        c.runs += 1;
        if let Some(r) = rep["safe_stop"]["reason"].as_str() {
            *c.safe_stops.entry(r.to_string()).or_default() += 1;
            eprintln!(
                "stack-bench: run {} ended in a safe stop: {}",
                c.runs, rep["safe_stop"]
            );
        }
        let g = |v: &serde_json::Value| v.as_f64().unwrap_or(0.0);
        c.tde_warnings += g(&rep["warnings"]["tde_error_warnings"]);
        c.gain_warnings += g(&rep["warnings"]["adaptive_gain_warnings"]);
        c.missed_commands += g(&rep["counts"]["missed_commands"]);
        c.armed_s += g(&rep["armed_duration_s"]);
        let s = &rep["stalls"];
        c.stalls += g(&s["count"]);
        c.stall_ms += g(&s["total_ms"]);
        c.longest_ms = c.longest_ms.max(g(&s["longest_ms"]));
        for k in ["whole_machine", "one_vcpu", "plant_only", "supervisor_only"] {
            *c.by_kind.entry(k.to_string()).or_default() += g(&s[k]);
        }
        eprintln!(
            "stack-bench: run {} done ({:.0} of {duration} s)",
            c.runs,
            start.elapsed().as_secs_f64()
        );
    }
    let stops: u32 = c.safe_stops.values().sum();
    println!(
        "soak: {} runs, {:.0} s armed; safe stops {stops} {:?}; warnings: TDE error {}, adaptive gain {}; missed commands {}",
        c.runs, c.armed_s, c.safe_stops, c.tde_warnings, c.gain_warnings, c.missed_commands
    );
    let kinds: Vec<String> = c.by_kind.iter().map(|(k, n)| format!("{k} {n}")).collect();
    let accounted: f64 = c.by_kind.values().sum();
    println!(
        "host stalls {} (total {:.1} ms, longest {:.1} ms): {}; accounted for by kind: {accounted}",
        c.stalls,
        c.stall_ms,
        c.longest_ms,
        kinds.join(", ")
    );
    Ok(())
}

fn main() -> Result<()> {
    match Cli::parse().cmd {
        Cmd::Soak {
            duration,
            run_length,
            out,
        } => soak(duration, run_length, &out),
        Cmd::Latency {
            duration,
            out,
            only,
            preset,
        } => latency::latency(duration, &out, only.as_deref(), &preset),
        Cmd::Faults {
            count,
            seed,
            out,
            external: false,
        } => faults(count, seed, &out),
        Cmd::Faults {
            count,
            seed,
            out,
            external: true,
        } => external::campaign(count, seed, &out),
    }
}
