//! The CPU shield (`realtime.shield`, on by default as root): up for the run's life, with the stack's
//! control loops alone on their CPU, put back when the run ends, and, after a SIGKILL of the
//! supervisor, put back by the next run's sweep: no task's and no IRQ's affinity differs from before.
//! The shield moves every task of the machine, so it is raised only here, in a test binary of its
//! own, which cargo runs alone; every other test passes `--no-shield`.

mod common;

use std::collections::BTreeMap;
use std::time::Duration;

use common::*;

/// Every task's CPUs, by thread id and start time (a later task of a reused id is another task).
fn task_affinities() -> BTreeMap<(i32, u64), Vec<usize>> {
    let mut out = BTreeMap::new();
    for p in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(tasks) = std::fs::read_dir(p.path().join("task")) else {
            continue;
        };
        for t in tasks.flatten() {
            let Some(tid) = t.file_name().to_str().and_then(|s| s.parse().ok()) else {
                continue;
            };
            let start = rt::shield::cpuset::start_ticks(tid);
            if let (Some(start), Some(cpus)) = (start, rt::sys::task_affinity(tid)) {
                out.insert((tid, start), cpus);
            }
        }
    }
    out
}

/// Every IRQ's CPUs, and the default mask of new ones.
fn irq_affinities() -> BTreeMap<String, Vec<usize>> {
    let mut out: BTreeMap<String, Vec<usize>> = (rt::shield::irq::current().into_iter())
        .map(|(n, c)| (n.to_string(), c))
        .collect();
    let default = rt::shield::irq::default_mask().unwrap_or_default();
    out.insert("default".into(), rt::shield::irq::mask_cpus(&default));
    out
}

/// The tasks alive before and now whose CPUs differ, and the IRQs whose CPUs differ.
fn changed_since(
    tasks: &BTreeMap<(i32, u64), Vec<usize>>,
    irqs: &BTreeMap<String, Vec<usize>>,
) -> Vec<String> {
    let now = task_affinities();
    let mut diff: Vec<String> = (tasks.iter())
        .filter_map(|(k, was)| now.get(k).filter(|c| *c != was).map(|c| (k, was, c)))
        .map(|(k, was, c)| format!("task {} was {was:?}, is {c:?}", k.0))
        .collect();
    for (n, c) in irq_affinities() {
        if irqs.get(&n).is_some_and(|was| *was != c) {
            diff.push(format!("irq {n} was {:?}, is {c:?}", irqs[&n]));
        }
    }
    diff
}

/// The system set of the shield, under the cpuset hierarchy.
fn system_set() -> std::path::PathBuf {
    let root = rt::shield::cpuset::v1_root().expect("a cgroup v1 cpuset hierarchy");
    root.join(rt::shield::cpuset::SYSTEM_SET)
}

#[test]
fn the_shield_holds_for_the_run_and_after_a_sigkill_the_next_run_restores_every_affinity() {
    let _g = serial();
    if rt::sys::euid() != 0 {
        let (_, rep, _) = run_to_end(&unique_prefix("shield"), &["--duration", "0.5"]);
        assert!(
            rep.realtime.shield.off.is_some(),
            "{:?}",
            rep.realtime.shield
        );
        return;
    }
    let (tasks, irqs) = (task_affinities(), irq_affinities());

    // A run that ends by itself: shielded, then put back.
    let prefix = unique_prefix("shield");
    let mut run = Run::start_shielded(&prefix, &["--duration", "1.5"]);
    run.expect_exit(0, Duration::from_secs(60));
    let s = run.report().realtime.shield;
    assert_eq!(s.off, None, "{s:?}\n{}", run.stderr());
    assert_eq!(s.cpus.len(), 1, "{s:?}");
    assert!(s.tasks_moved > 0 && s.irqs_steered > 0, "{s:?}");
    assert!(run.stdout().contains("shielded ("), "{}", run.stdout());
    assert_eq!(changed_since(&tasks, &irqs), Vec::<String>::new());
    assert!(!system_set().exists());

    // A run whose supervisor is killed with its shield up.
    let prefix = unique_prefix("shieldk");
    let mut run = Run::start_shielded(&prefix, &["--duration", "60"]);
    wait_status_lines(&run, 1, Duration::from_secs(30));
    let plant = rt::sys::task_affinity(child_pid(&prefix, "plant-proc")).unwrap();
    let own = rt::sys::affinity();
    assert!(system_set().exists());
    assert_eq!(plant.len(), 1, "the plant's CPUs: {plant:?}");
    assert!(
        !own.contains(&plant[0]),
        "this test runs on {own:?}, the plant on {plant:?}"
    );
    let steered = irq_affinities();
    assert!(
        (steered.iter()).any(|(n, c)| irqs[n].contains(&plant[0]) && !c.contains(&plant[0])),
        "no IRQ steered off CPU {}: {steered:?}",
        plant[0]
    );
    let pids = processes_of(&prefix);
    run.signal(libc::SIGKILL);
    run.wait(Duration::from_secs(10));
    wait_gone(&pids, Duration::from_secs(10));
    assert!(
        system_set().exists(),
        "a killed supervisor cannot restore its shield"
    );
    assert!(!rt::sys::affinity().contains(&plant[0]));

    // The next run (unshielded) sweeps it.
    let (code, _, next) = run_to_end(&unique_prefix("shieldn"), &["--duration", "0.5"]);
    assert_eq!(code, Some(0), "{}", next.stderr());
    let said = format!("restored the CPU shield left up by run pid {}", run.pid());
    assert!(next.stderr().contains(&said), "{}", next.stderr());
    assert!(!system_set().exists());
    assert_eq!(changed_since(&tasks, &irqs), Vec::<String>::new());
    assert!(rt::sys::affinity().contains(&plant[0]));
}
