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
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use hdrhistogram::Histogram;
use rand::Rng;
use tests::{campaign_rng, processes_of};

mod external;

#[derive(Parser)]
#[command(about = "Benchmarks of the real-time stack (latency beside cyclictest; fault campaign)")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// The stack's latency percentiles beside cyclictest, idle and under stress-ng --cpu 2.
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

/// cyclictest's histogram (1 us bins) as an HdrHistogram in ns.
fn cyclictest(duration: u64) -> Result<Histogram<u64>> {
    let out = Command::new("cyclictest")
        .args([
            "-m",
            "-p",
            "80",
            "--policy=fifo",
            "-i",
            "1000",
            "-t",
            "1",
            "-q",
            "-h",
            "20000",
        ])
        .arg(format!("-D{duration}"))
        .output()
        .context("running cyclictest")?;
    let text = String::from_utf8_lossy(&out.stdout);
    let mut h = Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3)?;
    for l in text.lines().filter(|l| !l.starts_with('#')) {
        let mut it = l.split_whitespace();
        if let (Some(us), Some(n)) = (
            it.next().and_then(|v| v.parse::<u64>().ok()),
            it.next().and_then(|v| v.parse::<u64>().ok()),
        ) && n > 0
        {
            h.record_n((us * 1000).max(1), n)?;
        }
    }
    // Overflows (beyond the histogram) are reported as a count; record them at the max seen.
    for l in text.lines() {
        if let Some(rest) = l.strip_prefix("# Histogram Overflows:") {
            let n: u64 = rest
                .split_whitespace()
                .next()
                .and_then(|v| v.parse().ok())
                .unwrap_or(0);
            let max: u64 = text
                .lines()
                .find_map(|l| l.strip_prefix("# Max Latencies:"))
                .and_then(|r| r.split_whitespace().next()?.parse().ok())
                .unwrap_or(20000);
            if n > 0 {
                h.record_n(max * 1000, n)?;
            }
        }
    }
    if h.is_empty() {
        bail!(
            "cyclictest printed no histogram:\n{text}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    Ok(h)
}

/// (utime + stime in clock ticks, VmRSS in kB) of a process.
fn usage(pid: i32) -> Option<(u64, u64)> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let after = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = after.split_whitespace().collect();
    let ticks = f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?;
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let rss = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))?
        .split_whitespace()
        .next()?
        .parse()
        .ok()?;
    Some((ticks, rss))
}

struct StackRun {
    report: serde_json::Value,
    /// process -> (CPU % of one core, RSS MB)
    usage: BTreeMap<String, (f64, f64)>,
}

fn stack_run(prefix: &str, duration: u64, dir: &Path) -> Result<StackRun> {
    let mut sup = Command::new(bin_dir().join("supervisor"))
        .args([
            "run",
            "--prefix",
            prefix,
            "--duration",
            &duration.to_string(),
            "--report-dir",
        ])
        .arg(dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()?;
    let start = Instant::now();
    std::thread::sleep(Duration::from_secs(3));
    let mut pids = processes_of(prefix);
    pids.push((sup.id() as i32, "supervisor".into()));
    let t0 = Instant::now();
    let u0: Vec<_> = pids.iter().map(|(p, _)| usage(*p)).collect();
    // Sampled every second while the run lasts, so a run that ends early (a safe stop) still has
    // its figures: the newest sample of each process is kept.
    let mut newest: Vec<Option<(Instant, (u64, u64))>> = vec![None; pids.len()];
    let st = loop {
        if let Some(st) = sup.try_wait()? {
            break st;
        }
        for (i, (pid, _)) in pids.iter().enumerate() {
            if let Some(u) = usage(*pid) {
                newest[i] = Some((Instant::now(), u));
            }
        }
        std::thread::sleep(Duration::from_secs(1));
    };
    let hz = rt::sys::clock_ticks_per_s() as f64;
    let mut usage_map = BTreeMap::new();
    for (((_, name), u0), last) in pids.iter().zip(u0).zip(newest) {
        if let (Some((a, _)), Some((at, (b, rss)))) = (u0, last) {
            let dt = at.duration_since(t0).as_secs_f64().max(1e-3);
            usage_map.insert(
                name.clone(),
                (
                    b.saturating_sub(a) as f64 / hz / dt * 100.0,
                    rss as f64 / 1024.0,
                ),
            );
        }
    }
    if !matches!(st.code(), Some(0) | Some(3)) {
        bail!(
            "supervisor run {prefix} exited with {st} after {:?}",
            start.elapsed()
        );
    }
    let report = serde_json::from_str(&std::fs::read_to_string(dir.join("report.json"))?)?;
    Ok(StackRun {
        report,
        usage: usage_map,
    })
}

fn pct(h: &Histogram<u64>, q: f64) -> f64 {
    h.value_at_quantile(q) as f64 / 1000.0
}

fn print_latency(label: &str, cyc: Option<&Histogram<u64>>, run: &StackRun) {
    println!("\n== {label}");
    println!(
        "{:<26} {:>9} {:>9} {:>9} {:>9} {:>9} {:>10}",
        "metric (us)", "p50", "p90", "p99", "p99.9", "max", "count"
    );
    if let Some(h) = cyc {
        println!(
            "{:<26} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>10}",
            "cyclictest (1 kHz, FIFO 80)",
            pct(h, 0.5),
            pct(h, 0.9),
            pct(h, 0.99),
            pct(h, 0.999),
            h.max() as f64 / 1000.0,
            h.len()
        );
    }
    if let Some(m) = run.report["metrics"].as_object() {
        for (name, p) in m {
            let g = |k: &str| p[k].as_f64().unwrap_or(0.0) / 1000.0;
            println!(
                "{:<26} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>10}",
                name,
                g("p50_ns"),
                g("p90_ns"),
                g("p99_ns"),
                g("p99_9_ns"),
                g("max_ns"),
                p["count"]
            );
        }
    }
    if !run.report["safe_stop"].is_null() {
        let s = &run.report["safe_stop"];
        println!(
            "SAFE STOP during the measurement: {} at {} s (value {}, limit {})",
            s["reason"], s["at_s"], s["value"], s["limit"]
        );
    }
    let st = &run.report["stalls"];
    println!(
        "host stalls {} (total {:.1} ms, longest {:.1} ms; whole machine {}, one vCPU {}, plant only {}, supervisor only {})  real-time factor {:.4}",
        st["count"],
        st["total_ms"].as_f64().unwrap_or(0.0),
        st["longest_ms"].as_f64().unwrap_or(0.0),
        st["whole_machine"],
        st["one_vcpu"],
        st["plant_only"],
        st["supervisor_only"],
        run.report["timing"]["real_time_factor"]
            .as_f64()
            .unwrap_or(0.0)
    );
    let c = &run.report["counts"];
    println!(
        "missed commands {}  longest streak {}  plant overruns {}  late commands {}  lost states {}  real-time {}",
        c["missed_commands"],
        c["max_miss_streak"],
        c["plant_overruns"],
        c["late_commands"],
        c["lost_states"],
        run.report["realtime"]["real_time"]
    );
    let total: f64 = run.usage.values().map(|u| u.0).sum();
    let per: Vec<String> = run
        .usage
        .iter()
        .map(|(n, (c, r))| format!("{n} {c:.1} % / {r:.1} MB"))
        .collect();
    println!(
        "CPU (one core) / RSS: {}  | total CPU {total:.1} %",
        per.join(", ")
    );
}

fn latency(duration: u64, out: &Path, only: Option<&str>) -> Result<()> {
    std::fs::create_dir_all(out)?;
    let cyc_ok = have("cyclictest");
    if !cyc_ok {
        eprintln!(
            "stack-bench: cyclictest not found (apt-get install rt-tests); reporting the stack alone"
        );
    }
    let stress_ok = have("stress-ng");
    for stressed in [false, true] {
        if only.is_some_and(|o| (o == "stress") != stressed) {
            continue;
        }
        if stressed && !stress_ok {
            eprintln!(
                "stack-bench: stress-ng not found (apt-get install stress-ng); skipping the loaded half"
            );
            continue;
        }
        let mut stress: Option<Child> = None;
        if stressed {
            stress = Some(
                Command::new("stress-ng")
                    .args(["--cpu", "2", "--timeout", &format!("{}", 2 * duration + 30)])
                    .stdout(Stdio::null())
                    .stderr(Stdio::null())
                    .spawn()?,
            );
            std::thread::sleep(Duration::from_secs(2));
        }
        let label = if stressed {
            "with stress-ng --cpu 2"
        } else {
            "idle"
        };
        let cyc = if cyc_ok {
            Some(cyclictest(duration)?)
        } else {
            None
        };
        let dir = out.join(if stressed { "stress" } else { "idle" });
        let run = stack_run(
            &format!("bench{}", std::process::id() % 100000),
            duration,
            &dir,
        );
        if let Some(mut s) = stress {
            let _ = s.kill();
            let _ = s.wait();
        }
        print_latency(&format!("{label}, {duration} s"), cyc.as_ref(), &run?);
    }
    Ok(())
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
        } => latency(duration, &out, only.as_deref()),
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
