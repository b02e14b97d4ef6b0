//! `stack-bench pauses`: the machine's own pauses, with the stack off. One thread pinned to each CPU
//! reads CLOCK_MONOTONIC in a tight loop at SCHED_FIFO 1 (above every ordinary task, below every
//! loop of the stack and the kernel's real-time threads), 900 ms of every second (the rest sleeps, so
//! the kernel's threads on that CPU still run). A gap between two reads is time the CPU did not give
//! the thread: an interrupt, a kernel thread above it, or the hypervisor that took the vCPU. Beside
//! it, each CPU's steal as the kernel counts it (/proc/stat): a pause the hypervisor does not report
//! is a gap without steal. This is the floor every stall of the stack is judged against
//! (docs/RESULTS.md, "The machine's own pauses").

use std::time::Duration;

use anyhow::{Context as _, Result};
use hdrhistogram::Histogram;

/// Gaps at least this long are recorded, ns (a read of the vDSO clock takes about 20 ns).
const GAP_MIN_NS: u64 = 10_000;
/// The buckets printed, ms: a gap of at least each.
const BUCKETS_MS: [f64; 7] = [0.1, 0.5, 1.0, 2.0, 5.0, 10.0, 50.0];
/// Busy share of each second (the rest sleeps).
const BUSY_NS: u64 = 900_000_000;

/// What one CPU's probe saw.
struct Probe {
    cpu: usize,
    gaps: Histogram<u64>,
    /// Time spent reading the clock (the gaps included), ns.
    busy_ns: u64,
    /// Sum of the recorded gaps, ns.
    lost_ns: u64,
}

/// Probes `cpu` for `seconds`, at SCHED_FIFO 1 where permitted (else at normal priority, said).
fn probe(cpu: usize, seconds: u64) -> Result<Probe> {
    if let Err(e) = rt::priority::make_fifo_pinned(1, cpu) {
        rt::say!(
            "stack-bench pauses: CPU {cpu} at normal priority ({e}): ordinary tasks count too"
        );
    }
    let mut p = Probe {
        cpu,
        gaps: Histogram::new_with_bounds(1, 60_000_000_000, 3)?,
        busy_ns: 0,
        lost_ns: 0,
    };
    let end = rt::clock::monotonic_ns() + seconds * 1_000_000_000;
    loop {
        let start = rt::clock::monotonic_ns();
        if start >= end {
            return Ok(p);
        }
        let (until, mut last) = ((start + BUSY_NS).min(end), start);
        while last < until {
            let now = rt::clock::monotonic_ns();
            let gap = now - last;
            if gap >= GAP_MIN_NS {
                p.gaps.saturating_record(gap);
                p.lost_ns += gap;
            }
            last = now;
        }
        p.busy_ns += last - start;
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Each CPU's steal since boot, ns, in CPU order: the stall classifier's own reading of /proc/stat.
fn steal_ns() -> Result<Vec<u64>> {
    let stats =
        <procfs::KernelStats as procfs::CurrentSI>::current().context("reading /proc/stat")?;
    Ok(supervisor::monitor::stall::steal_per_cpu(&stats))
}

/// `stack-bench pauses --duration S`: every CPU probed at once; a table of gaps per CPU.
pub fn run(seconds: u64) -> Result<()> {
    let before = steal_ns()?;
    let cpus = rt::priority::allowed_cpus();
    let bar = progress::Progress::timed("stack-bench pauses", seconds);
    let probes: Vec<Result<Probe>> = std::thread::scope(|s| {
        let handles: Vec<_> = (cpus.iter())
            .map(|&cpu| s.spawn(move || probe(cpu, seconds)))
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    drop(bar);
    let after = steal_ns()?;
    let stolen = |cpu: usize| {
        let of = |v: &[u64]| v.get(cpu).copied().unwrap_or(0);
        of(&after).saturating_sub(of(&before))
    };
    let mut header = vec!["CPU".to_string(), "busy s".into()];
    header.extend(BUCKETS_MS.map(|b| format!(">= {b} ms")));
    header.extend(["per s >= 2 ms", "lost %", "worst ms", "steal ms"].map(String::from));
    let mut rows = Vec::new();
    for p in probes {
        let p = p?;
        let busy_s = p.busy_ns as f64 / 1e9;
        let at_least = |ms: f64| p.gaps.count_between((ms * 1e6) as u64, u64::MAX);
        let mut row = vec![p.cpu.to_string(), format!("{busy_s:.1}")];
        row.extend(BUCKETS_MS.map(|b| at_least(b).to_string()));
        row.push(format!("{:.1}", at_least(2.0) as f64 / busy_s.max(1e-9)));
        row.push(format!(
            "{:.1}",
            100.0 * p.lost_ns as f64 / p.busy_ns.max(1) as f64
        ));
        row.push(format!("{:.2}", p.gaps.max() as f64 / 1e6));
        row.push(format!("{:.0}", stolen(p.cpu) as f64 / 1e6));
        rows.push(row);
    }
    rt::outln!("the machine's own pauses: {seconds} s, one SCHED_FIFO 1 reader per CPU");
    rt::out!("{}", rt::table::render_aligned(header, rows, &[]));
    rt::outln!(
        "(a gap: two reads of CLOCK_MONOTONIC at least {} us apart; steal: /proc/stat over the probe)",
        GAP_MIN_NS / 1000
    );
    Ok(())
}
