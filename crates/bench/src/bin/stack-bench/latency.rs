//! `stack-bench latency`: the stack's latency beside the machine's limit, measured back to back in
//! the same session (cyclictest; ipc-ping on one CPU and across CPUs), idle and under
//! `stress-ng --cpu 2`; every stack metric with its limit row and the ratio; CPU and RSS of every
//! process sampled during the run; one percentile plot per half.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use hdrhistogram::Histogram;
use ipc_types::Loop;
use latency_plot::{Curve, Panel, curve_of, parse_hgrm, render_png};
use report_format::Percentiles;
use robot_config::{Config, Preset};
use system_tests::processes_of;

use crate::{bin_dir, have};

/// cyclictest's histogram (1 us bins) as an HdrHistogram in ns.
fn cyclictest(duration: u64, interval_us: u32, cpu: Option<usize>) -> Result<Histogram<u64>> {
    let mut cmd = Command::new("cyclictest");
    cmd.args([
        "-m",
        "-p",
        "80",
        "--policy=fifo",
        "-t",
        "1",
        "-q",
        "-h",
        "20000",
    ])
    .arg(format!("-i{interval_us}"))
    .arg(format!("-D{duration}"));
    if let Some(c) = cpu {
        cmd.arg(format!("-a{c}"));
    }
    let out = cmd.output().context("running cyclictest")?;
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

/// (utime + stime in clock ticks, VmRSS in kB) of a process (procfs).
fn usage(pid: i32) -> Option<(u64, u64)> {
    let p = procfs::process::Process::new(pid).ok()?;
    let stat = p.stat().ok()?;
    Some((stat.utime + stat.stime, p.status().ok()?.vmrss?))
}

/// process -> (CPU % of one core, RSS MB)
type Usage = BTreeMap<String, (f64, f64)>;

struct StackRun {
    report: serde_json::Value,
    usage: Usage,
}

/// What the measured stack records.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum Recording {
    On,
    Off,
    Live,
}

/// How the measured stack runs.
#[derive(Clone, Copy, Debug)]
pub(crate) struct StackHow {
    pub preset: Preset,
    pub recording: Recording,
    /// Its CPU shield (`--no-shield` when false), and cyclictest's inside one.
    pub shield: bool,
    /// `--scene-hz` (None: the supervisor's default for the preset's rate).
    pub scene_hz: Option<u32>,
}

/// `supervisor run` of the measured stack, its stderr to `log`.
fn supervisor_command(
    prefix: &str,
    duration: u64,
    dir: &Path,
    how: StackHow,
    log: &Path,
) -> Result<Command> {
    let StackHow {
        preset, recording, ..
    } = how;
    let mut sup = Command::new(bin_dir().join("supervisor"));
    sup.args([
        "run",
        "--prefix",
        prefix,
        "--preset",
        &preset.to_string(),
        "--duration",
        &duration.to_string(),
        "--report-dir",
    ])
    .arg(dir)
    .stdout(Stdio::null())
    .stderr(std::fs::File::create(log)?);
    match recording {
        Recording::On => {}
        Recording::Off => {
            sup.arg("--no-record");
        }
        Recording::Live => {
            sup.args(["--live", "127.0.0.1:0"]);
        }
    }
    if !how.shield {
        sup.arg("--no-shield");
    }
    if let Some(hz) = how.scene_hz {
        sup.args(["--scene-hz", &hz.to_string()]);
    }
    Ok(sup)
}

/// (CPU % of one core, RSS MB) of a process from its CPU time (clock ticks at `hz`) at the start
/// and `dt_s` later, and its RSS then (kB).
fn cpu_and_rss((ticks0, ticks1): (u64, u64), rss_kb: u64, dt_s: f64, hz: f64) -> (f64, f64) {
    let cpu = ticks1.saturating_sub(ticks0) as f64 / hz / dt_s.max(1e-3) * 100.0;
    (cpu, rss_kb as f64 / 1024.0)
}

/// Samples each of `pids` every second until `sup` ends: its exit status and, per process, the CPU
/// and RSS over the run (the newest sample of each is kept, so a run that ends early, a safe stop,
/// still has its figures).
fn sample_until_exit(
    sup: &mut std::process::Child,
    pids: &[(i32, String)],
) -> Result<(std::process::ExitStatus, Usage)> {
    let t0 = Instant::now();
    let u0: Vec<_> = pids.iter().map(|(p, _)| usage(*p)).collect();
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
            let dt = at.duration_since(t0).as_secs_f64();
            usage_map.insert(name.clone(), cpu_and_rss((a, b), rss, dt, hz));
        }
    }
    Ok((st, usage_map))
}

fn stack_run(prefix: &str, duration: u64, dir: &Path, how: StackHow) -> Result<StackRun> {
    std::fs::create_dir_all(dir)?;
    let log = dir.with_extension("stderr");
    let mut sup = supervisor_command(prefix, duration, dir, how, &log)?.spawn()?;
    let start = Instant::now();
    std::thread::sleep(Duration::from_secs(3));
    if how.recording == Recording::Live {
        crate::live_client::drain(&std::fs::read_to_string(&log).unwrap_or_default())?;
    }
    let mut pids = processes_of(prefix);
    pids.push((sup.id() as i32, "supervisor".into()));
    let (st, usage) = sample_until_exit(&mut sup, &pids)?;
    if !matches!(st.code(), Some(0) | Some(3)) {
        bail!(
            "supervisor run {prefix} exited with {st} after {:.1} s",
            start.elapsed().as_secs_f64()
        );
    }
    let report = serde_json::from_str(&std::fs::read_to_string(dir.join("report.json"))?)?;
    Ok(StackRun { report, usage })
}

/// The limit rows of one half: cyclictest, and ipc-ping's reaction on the plant's CPU and across
/// (none measured: `--stack-only`).
#[derive(Default)]
struct Limits {
    cyclictest: Option<Histogram<u64>>,
    /// cyclictest inside a CPU shield of its own (`rt::shield`), as the shielded stack runs.
    cyclictest_shielded: Option<Histogram<u64>>,
    ping_same: Option<Percentiles>,
    ping_cross: Option<Percentiles>,
    /// Where ipc-ping wrote its .hgrm files.
    ping_dirs: [Option<std::path::PathBuf>; 2],
}

/// ipc-ping between `cpus` (publisher, subscriber) at `period_us`: its reaction percentiles (its
/// .hgrm files go to `dir`).
fn ipc_ping(
    duration: u64,
    period_us: u32,
    cpus: (usize, usize),
    dir: &Path,
) -> Result<Percentiles> {
    let out = Command::new(bin_dir().join("ipc-ping"))
        .args([
            format!("--pub-cpu={}", cpus.0),
            format!("--sub-cpu={}", cpus.1),
            format!("--period-us={period_us}"),
            format!("--duration={duration}"),
        ])
        .arg("--out")
        .arg(dir)
        .output()
        .context("running ipc-ping (cargo build --release builds it)")?;
    if !out.status.success() {
        bail!("ipc-ping failed: {}", String::from_utf8_lossy(&out.stderr));
    }
    let text = std::fs::read_to_string(dir.join("percentiles.json"))?;
    Ok(serde_json::from_str::<BTreeMap<String, Percentiles>>(&text)?["reaction"].clone())
}

fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

/// A row of the percentile table: the name, p50 to max in us, and the count.
fn pct_row(name: &str, p: &Percentiles) -> [String; 7] {
    let us = |ns: u64| format!("{:.1}", us(ns));
    let [a, b, c, d, e] = [p.p50_ns, p.p90_ns, p.p99_ns, p.p99_9_ns, p.max_ns].map(us);
    [name.to_string(), a, b, c, d, e, p.count.to_string()]
}

/// `a / b`, or "-" without b.
fn ratio(a: u64, b: Option<u64>) -> String {
    match b {
        Some(b) if b > 0 => format!("{:.2}x", a as f64 / b as f64),
        _ => "-".to_string(),
    }
}

/// A ratio row: its name, the stack metric, the limit at p50 and at p99.
type RatioRow<'a> = (&'a str, Option<&'a Percentiles>, Option<u64>, Option<u64>);

fn print_latency(label: &str, period_us: u32, limits: &Limits, run: &StackRun) {
    let (metrics, cyc) = print_percentiles(label, period_us, limits, run);
    print_ratios(limits, &metrics, cyc.as_ref());
    print_events_and_stalls(run);
    print_counts_and_usage(run);
}

/// The limit rows and every metric of the run, p50 to max: the run's metrics, and cyclictest's.
fn print_percentiles(
    label: &str,
    period_us: u32,
    limits: &Limits,
    run: &StackRun,
) -> (BTreeMap<String, Percentiles>, Option<Percentiles>) {
    rt::outln!("\n== {label}");
    let header = ["metric (us)", "p50", "p90", "p99", "p99.9", "max", "count"];
    let mut rows = Vec::new();
    let cyc = limits.cyclictest.as_ref().map(Percentiles::of);
    if let Some(p) = &cyc {
        rows.push(pct_row(
            &format!("limit: cyclictest ({period_us} us, FIFO 80)"),
            p,
        ));
    }
    let shielded = limits.cyclictest_shielded.as_ref().map(Percentiles::of);
    if let Some(p) = &shielded {
        rows.push(pct_row(
            &format!("limit: cyclictest, shielded ({period_us} us, FIFO 80)"),
            p,
        ));
    }
    if let Some(p) = &limits.ping_same {
        rows.push(pct_row("limit: ipc-ping, one CPU", p));
    }
    if let Some(p) = &limits.ping_cross {
        rows.push(pct_row("limit: ipc-ping, across CPUs", p));
    }
    let metrics: BTreeMap<String, Percentiles> =
        serde_json::from_value(run.report["metrics"].clone()).unwrap_or_default();
    rows.extend(metrics.iter().map(|(name, p)| pct_row(name, p)));
    rt::out!("{}", rt::table::render(header, rows));
    (metrics, shielded.or(cyc))
}

/// Each stack metric over its limit.
fn print_ratios(
    limits: &Limits,
    metrics: &BTreeMap<String, Percentiles>,
    cyc: Option<&Percentiles>,
) {
    // Each stack metric over its limit: the plant's wake-up over cyclictest; the controller's
    // reaction over ipc-ping on one CPU (the plan puts them on one); sense-to-command over ipc-ping
    // plus the controller's compute (percentile by percentile: an upper bound of the sum's).
    let same = limits.ping_same.as_ref();
    let compute = metrics.get("controller_compute");
    let sum = |f: fn(&Percentiles) -> u64| same.zip(compute).map(|(a, b)| f(a) + f(b));
    let bare = limits.cyclictest.as_ref().map(Percentiles::of);
    let bare = bare
        .as_ref()
        .filter(|_| limits.cyclictest_shielded.is_some());
    let rows: [RatioRow; 4] = [
        (
            match bare {
                Some(_) => "plant_wake_latency / cyclictest shielded",
                None => "plant_wake_latency / cyclictest",
            },
            metrics.get("plant_wake_latency"),
            cyc.map(|c| c.p50_ns),
            cyc.map(|c| c.p99_ns),
        ),
        (
            "plant_wake_latency / cyclictest unshielded",
            metrics.get("plant_wake_latency").filter(|_| bare.is_some()),
            bare.map(|c| c.p50_ns),
            bare.map(|c| c.p99_ns),
        ),
        (
            "controller_reaction / ipc-ping one CPU",
            metrics.get("controller_reaction"),
            same.map(|c| c.p50_ns),
            same.map(|c| c.p99_ns),
        ),
        (
            "sense_to_command / (ipc-ping + compute)",
            metrics.get("sense_to_command"),
            sum(|p| p.p50_ns),
            sum(|p| p.p99_ns),
        ),
    ];
    let rows = rows.into_iter().filter_map(|(name, m, l50, l99)| {
        m.map(|m| [name.to_string(), ratio(m.p50_ns, l50), ratio(m.p99_ns, l99)])
    });
    rt::out!(
        "{}",
        rt::table::render(["ratio to the limit", "p50", "p99"], rows)
    );
}

/// A safe stop or a restart during the measurement (it is then not nominal), and the host stalls.
fn print_events_and_stalls(run: &StackRun) {
    let shield: rt::shield::ShieldReport =
        serde_json::from_value(run.report["realtime"]["shield"].clone()).unwrap_or_default();
    rt::outln!("the stack's run: {}", shield.line());
    if !run.report["safe_stop"].is_null() {
        let s = &run.report["safe_stop"];
        rt::outln!(
            "SAFE STOP during the measurement: {} at {:.3} s{}",
            s["reason"].as_str().unwrap_or("?"),
            s["at_s"].as_f64().unwrap_or(0.0),
            triggers::safety::Trip::value_text(
                s["value"].as_f64().unwrap_or(0.0),
                s["limit"].as_f64().unwrap_or(0.0)
            )
        );
    }
    for r in run.report["estimator_restarts"]
        .as_array()
        .into_iter()
        .flatten()
    {
        rt::outln!(
            "ESTIMATOR RESTART during the measurement at {} s: {}",
            r["died_at_s"],
            r["why"].as_str().unwrap_or("?")
        );
    }
    let st = &run.report["stalls"];
    rt::outln!(
        "host stalls {} (total {:.1} ms, longest {:.1} ms; whole machine {}, one CPU {}, plant only {}, supervisor only {}, estimator only {})  real-time factor {:.4}",
        st["count"],
        st["total_ms"].as_f64().unwrap_or(0.0),
        st["longest_ms"].as_f64().unwrap_or(0.0),
        st["whole_machine"],
        st["one_cpu"],
        st["plant_only"],
        st["supervisor_only"],
        st["estimator_only"],
        run.report["timing"]["real_time_factor"]
            .as_f64()
            .unwrap_or(0.0)
    );
}

/// A JSON object of numbers in words: `plant 1, controller 1` (with `unit` after each number).
fn in_words(v: &serde_json::Value, unit: &str) -> String {
    let Some(o) = v.as_object() else {
        return "-".to_string();
    };
    let each: Vec<String> = o.iter().map(|(k, n)| format!("{k} {n}{unit}")).collect();
    each.join(", ")
}

/// Misses, overruns, where the loops ran, CPU and memory of each process.
fn print_counts_and_usage(run: &StackRun) {
    let c = &run.report["counts"];
    let states = c["states_received"].as_f64().unwrap_or(0.0).max(1.0);
    let per_10k = |k: &str| c[k].as_f64().unwrap_or(0.0) / states * 1e4;
    rt::outln!(
        "missed commands {} ({:.1} per 10 000 periods)  longest streak {}  plant overruns {} ({:.1} per 10 000)  late commands {}  lost states {}  real-time {}",
        c["missed_commands"],
        per_10k("missed_commands"),
        c["max_miss_streak"],
        c["plant_overruns"],
        per_10k("plant_overruns"),
        c["late_commands"],
        c["lost_states"],
        run.report["realtime"]["real_time"]
    );
    let t = &run.report["timing"];
    rt::outln!(
        "loops: CPU {}; phase after the plant's tick: {}",
        in_words(&t["cpu"], ""),
        in_words(&t["phase_us"], " us")
    );
    let total: f64 = run.usage.values().map(|u| u.0).sum();
    let per: Vec<String> = run
        .usage
        .iter()
        .map(|(n, (c, r))| format!("{n} {c:.1} % / {r:.1} MB"))
        .collect();
    rt::outln!(
        "CPU (one core) / RSS: {}  | total CPU {total:.1} %",
        per.join(", ")
    );
    let rec = &run.report["recording"];
    if let (Some(cpu), Some(wall)) = (rec["cpu_s"].as_f64(), rec["wall_s"].as_f64()) {
        rt::outln!(
            "recording: {:.2} % of one core (the recorder thread's own CPU time, {cpu:.2} s in {wall:.1} s), run.mcap {:.1} MB",
            100.0 * cpu / wall.max(1e-9),
            rec["bytes"].as_f64().unwrap_or(0.0) / 1e6
        );
    }
}

/// `latency-<half>.png`: the stack's metrics and the limit rows on one nines axis.
fn plot(out: &Path, half: &str, label: &str, limits: &Limits, run_dir: &Path) -> Result<()> {
    let mut curves: Vec<Curve> = Vec::new();
    for m in [
        "plant_wake_latency",
        "controller_reaction",
        "sense_to_command",
    ] {
        if let Ok(text) = std::fs::read_to_string(run_dir.join(format!("{m}.hgrm")))
            && let Ok(c) = parse_hgrm(&format!("stack: {m}"), &text)
        {
            curves.push(c);
        }
    }
    if let Some(c) = limits
        .cyclictest
        .as_ref()
        .and_then(|h| curve_of("limit: cyclictest", h))
    {
        curves.push(c);
    }
    for (dir, name) in limits.ping_dirs.iter().zip(["one CPU", "across CPUs"]) {
        if let Some(d) = dir
            && let Ok(text) = std::fs::read_to_string(d.join("reaction.hgrm"))
            && let Ok(c) = parse_hgrm(&format!("limit: ipc-ping reaction, {name}"), &text)
        {
            curves.push(c);
        }
    }
    let png = render_png(
        &format!("stack-bench latency, {label}"),
        &[Panel {
            title: "the stack beside the machine's limit".into(),
            curves,
        }],
        1,
    )?;
    let p = out.join(format!("latency-{half}.png"));
    std::fs::write(&p, png).with_context(|| format!("writing {}", p.display()))?;
    rt::outln!("plot: {}", p.display());
    Ok(())
}

/// The limit rows, measured now: cyclictest on the plant's CPU, ipc-ping on it and across.
fn measure_limits(
    duration: u64,
    period_us: u32,
    (cfg, shield): (&Config, bool),
    dir: &Path,
) -> Result<Limits> {
    let allowed = rt::priority::allowed_cpus();
    let plan = cfg
        .realtime
        .placement(&allowed, &rt::priority::isolated_cpus());
    let cyclictest = if have("cyclictest") {
        Some(cyclictest(duration, period_us, plan[Loop::Plant])?)
    } else {
        None
    };
    let cyclictest_shielded = match (shield && have("cyclictest"), plan[Loop::Plant]) {
        (true, Some(cpu)) => shielded_cyclictest(duration, period_us, cpu)?,
        _ => None,
    };
    let (mut same, mut cross, mut dirs) = (None, None, [None, None]);
    if let (Some(fast), Some(slow)) = (plan[Loop::Plant], plan[Loop::Estimator]) {
        let d = dir.join("ipc-ping-one-cpu");
        same = Some(ipc_ping(duration, period_us, (fast, fast), &d)?);
        dirs[0] = Some(d);
        let d = dir.join("ipc-ping-across");
        cross = Some(ipc_ping(duration, period_us, (fast, slow), &d)?);
        dirs[1] = Some(d);
    } else {
        rt::say!("stack-bench: one CPU: no ipc-ping rows (they need two CPUs to compare)");
    }
    Ok(Limits {
        cyclictest,
        cyclictest_shielded,
        ping_same: same,
        ping_cross: cross,
        ping_dirs: dirs,
    })
}

/// cyclictest on `cpu` inside a CPU shield of this process's own (None, said, when it cannot be
/// raised: no root, no cpuset hierarchy).
fn shielded_cyclictest(
    duration: u64,
    period_us: u32,
    cpu: usize,
) -> Result<Option<Histogram<u64>>> {
    // Its keeper (the supervisor's `shield --keep`) undoes it should this process be killed.
    if rt::sys::euid() == 0
        && let Err(e) = rt::shield::keeper::spawn(&crate::bin_dir().join("supervisor"))
    {
        rt::say!("stack-bench: warning: the shield's keeper did not start ({e})");
    }
    match rt::shield::raise(&[cpu], "stack-bench") {
        Ok(shield) => {
            let h = cyclictest(duration, period_us, Some(cpu));
            drop(shield);
            Ok(Some(h?))
        }
        Err(why) => {
            rt::say!("stack-bench: no shielded cyclictest row: {why}");
            Ok(None)
        }
    }
}

/// `stress-ng --cpu 2`, for longer than the loaded half's four measurements, given 2 s to start.
fn start_stress(duration: u64) -> Result<Child> {
    let child = Command::new("stress-ng")
        .args(["--cpu", "2", "--timeout", &format!("{}", 4 * duration + 60)])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()?;
    std::thread::sleep(Duration::from_secs(2));
    Ok(child)
}

/// The title of one half's tables and plot.
fn half_label(stressed: bool, how: StackHow, duration: u64) -> String {
    format!(
        "{}, preset {}, {duration} s, shield {}",
        if stressed {
            "with stress-ng --cpu 2"
        } else {
            "idle"
        },
        how.preset,
        if how.shield { "on" } else { "off" }
    )
}

pub(crate) fn latency(
    duration: u64,
    out: &Path,
    only: Option<&str>,
    how: StackHow,
    stack_only: bool,
) -> Result<()> {
    let shield = how.shield;
    std::fs::create_dir_all(out)?;
    let cfg = Config::preset(how.preset);
    let period_us = cfg.timing.period_us;
    if !have("cyclictest") {
        rt::say!("stack-bench: cyclictest not found (apt-get install rt-tests); no cyclictest row");
    }
    let stress_ok = have("stress-ng");
    let halves = if only.is_some() { 1 } else { 2 };
    let steps = if stack_only { 1 } else { 4 };
    let bar = progress::Progress::counted("stack-bench latency", halves * steps, "measurements");
    let mut done = 0;
    for stressed in [false, true] {
        if only.is_some_and(|o| (o == "stress") != stressed) {
            continue;
        }
        if stressed && !stress_ok {
            rt::say!(
                "stack-bench: stress-ng not found (apt-get install stress-ng); skipping the loaded half"
            );
            continue;
        }
        let stress: Option<Child> = match stressed {
            true => Some(start_stress(duration)?),
            false => None,
        };
        let half = if stressed { "stress" } else { "idle" };
        let label = half_label(stressed, how, duration);
        let dir = out.join(half);
        bar.say(format!(
            "{half}: the limits (cyclictest, ipc-ping), {duration} s each"
        ));
        let limits = match stack_only {
            true => Ok(Limits::default()),
            false => measure_limits(duration, period_us, (&cfg, shield), &dir),
        };
        done += steps - 1;
        bar.set(done);
        bar.say(format!("{half}: the stack, {duration} s"));
        let measured = limits.and_then(|limits| {
            let run_dir = dir.join("stack");
            let run = stack_run(
                &format!("bench{}", std::process::id() % 100000),
                duration,
                &run_dir,
                how,
            )?;
            Ok((limits, run, run_dir))
        });
        if let Some(mut s) = stress {
            let _ = s.kill();
            let _ = s.wait();
        }
        let (limits, run, run_dir) = measured?;
        done += 1;
        bar.set(done);
        bar.suspend(|| print_latency(&label, period_us, &limits, &run));
        plot(out, half, &label, &limits, &run_dir)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_half_is_titled_by_its_load_preset_length_and_shield() {
        let how = StackHow {
            preset: Preset::Paper10k,
            recording: Recording::On,
            shield: false,
            scene_hz: None,
        };
        assert_eq!(
            half_label(true, how, 20),
            "with stress-ng --cpu 2, preset paper-10k, 20 s, shield off"
        );
        let how = StackHow {
            shield: true,
            ..how
        };
        assert_eq!(
            half_label(false, how, 5),
            "idle, preset paper-10k, 5 s, shield on"
        );
    }

    #[test]
    fn cpu_is_ticks_over_time_and_rss_is_in_mb() {
        // 50 ticks at 100 Hz over 2 s: 0.5 s of CPU in 2 s, 25 % of one core.
        let (cpu, rss) = cpu_and_rss((100, 150), 2048, 2.0, 100.0);
        assert!((cpu - 25.0).abs() < 1e-9, "{cpu}");
        assert!((rss - 2.0).abs() < 1e-9, "{rss}");
        // A counter that went back (another process under the pid) is no negative CPU.
        assert_eq!(cpu_and_rss((150, 100), 0, 1.0, 100.0).0, 0.0);
    }
}
