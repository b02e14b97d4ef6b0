//! ipc-ping: the machine's limit for one hop of the stack, with no stack running. A publisher
//! process wakes on absolute CLOCK_MONOTONIC deadlines (SCHED_FIFO 80, as the plant), publishes one
//! state-sized sample (`PlantState`) through iceoryx2 and notifies; a subscriber process (SCHED_FIFO
//! 79, as the controller) waits on the event, takes the sample and records its wake-up minus the
//! publish stamp: the stack's `controller_reaction` without the stack. The publisher also records its
//! own wake latency (the stack's `plant_wake_latency` without the plant's work). Like cyclictest
//! and the supervisor, it holds `/dev/cpu_dma_latency` at 0 while it measures.
//!
//! `ipc-ping --pub-cpu A --sub-cpu B --period-us P --duration S --out DIR` writes `reaction.hgrm`
//! and `wake.hgrm` (microseconds, as HdrHistogram's `outputPercentileDistribution` prints them) into
//! DIR and prints their percentiles. Used by `stack-bench latency` for its limit rows.

use std::io::{BufRead as _, Read as _, Write as _};
use std::ops::ControlFlow;
use std::path::PathBuf;
use std::process::{Command, Stdio};

use anyhow::{Context, Result, anyhow, bail};
use clap::Parser;
use hdrhistogram::Histogram;
use hdrhistogram::serialization::{Deserializer, Serializer, V2Serializer};
use ipc_types::{PlantState, RunId, RunPrefix};
use rt::clock::monotonic_ns;

#[derive(Parser)]
#[command(
    name = "ipc-ping",
    version = rt::VERSION,
    about = "Raw iceoryx2 publish + notify + wake-up of one state-sized sample between two processes"
)]
struct Args {
    #[command(flatten)]
    verbosity: rt::verbosity::Verbosity,
    /// CPU of the publisher (the plant's role).
    #[arg(long)]
    pub_cpu: Option<usize>,
    /// CPU of the subscriber (the controller's role).
    #[arg(long)]
    sub_cpu: Option<usize>,
    /// Publishing period, us.
    #[arg(long, default_value_t = 1000)]
    period_us: u64,
    /// Measured time, s.
    #[arg(long, default_value_t = 10)]
    duration: u64,
    /// Directory for reaction.hgrm and wake.hgrm.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Internal: run as the subscriber of this run id, under this iceoryx2 root.
    #[arg(long, hide = true)]
    subscriber_of: Option<String>,
    #[arg(long, hide = true)]
    root: Option<PathBuf>,
}

/// The sample that tells the subscriber the measurement is over.
const LAST_SEQ: u64 = u64::MAX;

fn histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("static bounds")
}

fn main() -> Result<()> {
    let args = rt::docs::parse::<Args>();
    args.verbosity.apply();
    match &args.subscriber_of {
        Some(run) => subscriber(&args, run),
        None => publisher(&args),
    }
}

fn node_of(
    run: &RunId,
    root: &std::path::Path,
    name: &str,
) -> Result<iceoryx2::prelude::Node<iceoryx2::prelude::ipc::Service>> {
    let cfg = rt::ipc::ipc_config(run, root)?;
    Ok(rt::ipc::create_node(&cfg, name)?)
}

/// The subscriber: waits on the event, records wake-up minus publish stamp, and at the end writes
/// its histogram (V2-serialized) to stdout.
fn subscriber(args: &Args, run: &str) -> Result<()> {
    let run = RunId::parse(run).map_err(|e| anyhow!("{e}"))?;
    let root = args.root.clone().context("--root")?;
    let node = node_of(&run, &root, "ping-sub")?;
    let sub = rt::ipc::pubsub::<PlantState>(&node, &run.plant_state())?
        .subscriber_builder()
        .buffer_size(4)
        .create()
        .map_err(|e| anyhow!("subscriber: {e:?}"))?;
    let listener = rt::ipc::event_service(&node, &run.plant_state())?
        .listener_builder()
        .create()
        .map_err(|e| anyhow!("listener: {e:?}"))?;
    let _rt = rt::priority::make_realtime("ipc-ping subscriber", true, 79, args.sub_cpu);
    let mut h = histogram();
    rt::outln!("ready");
    std::io::stdout().flush()?;
    'wait: loop {
        let _ = listener.timed_wait(|_| {}, std::time::Duration::from_millis(100));
        let wake = monotonic_ns();
        while let Some(s) = rt::ipc::receive(&sub) {
            if s.seq == LAST_SEQ {
                break 'wait;
            }
            if s.seq > 0 {
                let _ = h.record(wake.saturating_sub(s.publish_ns).max(1));
            }
        }
    }
    let mut bytes = Vec::new();
    V2Serializer::new()
        .serialize(&h, &mut bytes)
        .map_err(|e| anyhow!("{e:?}"))?;
    std::io::stdout().write_all(&bytes)?;
    Ok(())
}

fn publisher(args: &Args) -> Result<()> {
    if !(10..=1_000_000).contains(&args.period_us) || !(1..=3600).contains(&args.duration) {
        bail!("--period-us must be within 10..=1000000 and --duration within 1..=3600");
    }
    let root = rt::ipc::private_root()?;
    let nonce = rt::sys::random_u64().context("random run id")? as u32;
    let prefix = RunPrefix::new(&format!("ping{}", std::process::id() % 100_000))
        .map_err(|e| anyhow!("{e}"))?;
    let run = RunId::new(prefix, nonce);
    let dir = root.path.join(run.dir_name());
    std::fs::create_dir(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let result = measure(args, &run, &dir);
    rt::ipc::remove_run_files(&run, &dir);
    let _ = std::fs::remove_dir_all(&dir);
    root.remove_if_fallback();
    let (reaction, wake) = result?;
    let period = args.period_us;
    rt::outln!(
        "ipc-ping {} us, publisher on {}, subscriber on {}: {} samples",
        period,
        cpu_text(args.pub_cpu),
        cpu_text(args.sub_cpu),
        reaction.len()
    );
    for (name, h) in [("reaction", &reaction), ("wake", &wake)] {
        rt::outln!(
            "{name:<9} p50 {:8.1}  p90 {:8.1}  p99 {:8.1}  p99.9 {:8.1}  max {:8.1} us",
            h.value_at_quantile(0.5) as f64 / 1e3,
            h.value_at_quantile(0.9) as f64 / 1e3,
            h.value_at_quantile(0.99) as f64 / 1e3,
            h.value_at_quantile(0.999) as f64 / 1e3,
            h.max() as f64 / 1e3
        );
    }
    if let Some(out) = &args.out {
        std::fs::create_dir_all(out)?;
        let json = serde_json::json!({
            "reaction": report_format::Percentiles::of(&reaction),
            "wake": report_format::Percentiles::of(&wake),
        });
        std::fs::write(out.join("percentiles.json"), json.to_string())?;
        for (name, h) in [("reaction", &reaction), ("wake", &wake)] {
            let p = out.join(format!("{name}.hgrm"));
            std::fs::write(&p, report_format::percentile_distribution(h))
                .with_context(|| format!("writing {}", p.display()))?;
        }
    }
    Ok(())
}

/// Publishes for the duration; the subscriber's histogram and the publisher's wake latencies.
fn measure(
    args: &Args,
    run: &RunId,
    dir: &std::path::Path,
) -> Result<(Histogram<u64>, Histogram<u64>)> {
    let node = node_of(run, dir, "ping-pub")?;
    let publisher = rt::ipc::pubsub::<PlantState>(&node, &run.plant_state())?
        .publisher_builder()
        .create()
        .map_err(|e| anyhow!("publisher: {e:?}"))?;
    let notifier = rt::ipc::event_service(&node, &run.plant_state())?
        .notifier_builder()
        .create()
        .map_err(|e| anyhow!("notifier: {e:?}"))?;
    let mut cmd = Command::new(std::env::current_exe()?);
    // The subscriber never outlives the publisher.
    rt::sys::die_with_parent(&mut cmd);
    let mut child = cmd
        .arg("--subscriber-of")
        .arg(run.to_string())
        .arg("--root")
        .arg(dir)
        .args(args.sub_cpu.map(|c| format!("--sub-cpu={c}")))
        .stdout(Stdio::piped())
        .spawn()
        .context("starting the subscriber")?;
    let mut out = std::io::BufReader::new(child.stdout.take().context("stdout")?);
    let mut line = String::new();
    out.read_line(&mut line)?;
    if line.trim() != "ready" {
        let _ = child.kill();
        bail!("the subscriber did not start: {line:?}");
    }
    let _rt = rt::priority::make_realtime("ipc-ping publisher", true, 80, args.pub_cpu);
    // As cyclictest and the supervisor do: idle CPUs poll instead of halting while it measures.
    let _dma = rt::priority::hold_cpu_dma_latency("ipc-ping", 0);
    let period = args.period_us * 1000;
    let end = monotonic_ns() + args.duration * 1_000_000_000;
    let mut wake = histogram();
    let mut msg = PlantState::new();
    rt::schedule::run_periodic(period, monotonic_ns() + period, |w, _| {
        let _ = wake.record(w.latency_ns.max(1));
        msg.seq += 1;
        msg.wake_ns = w.wake_ns();
        msg.publish_ns = monotonic_ns();
        if msg.wake_ns >= end {
            msg.seq = LAST_SEQ;
        }
        rt::ipc::send(&publisher, msg);
        let _ = notifier.notify();
        if msg.seq == LAST_SEQ {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    });
    rt::priority::make_normal_thread(&rt::priority::allowed_cpus());
    let mut bytes = Vec::new();
    out.read_to_end(&mut bytes)?;
    let st = child.wait()?;
    if !st.success() {
        bail!("the subscriber ended with {st}");
    }
    let reaction: Histogram<u64> = Deserializer::new()
        .deserialize(&mut std::io::Cursor::new(&bytes))
        .map_err(|e| anyhow!("the subscriber's histogram: {e:?}"))?;
    Ok((reaction, wake))
}

/// "CPU n", or "any CPU" when not pinned.
fn cpu_text(cpu: Option<usize>) -> String {
    cpu.map_or_else(|| "any CPU".to_string(), |c| format!("CPU {c}"))
}
