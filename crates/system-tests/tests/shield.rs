//! The CPU shield (`realtime.shield`, on by default as root): up for the run's life, with the stack's
//! control loops alone on their CPU, put back when the run ends; after a SIGKILL of the supervisor or
//! of its whole group, put back within a second by its keeper; with the keeper killed too, by
//! `supervisor shield --restore` or the next run's sweep: no task's and no IRQ's affinity differs
//! from before, and no `robot-stack*` cpuset is left. A record it cannot read and a cpuset it did
//! not make are left alone.
//! The shield moves every task of the machine, so it is raised only here, in a test binary of its
//! own, which cargo runs alone; every other test passes `--no-shield`.

mod common;

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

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

/// Every task's and every IRQ's CPUs.
type Snapshot = (
    BTreeMap<(i32, u64), Vec<usize>>,
    BTreeMap<String, Vec<usize>>,
);

/// The cpusets named `robot-stack*` under the hierarchy.
fn stack_sets() -> Vec<String> {
    let root = rt::shield::cpuset::v1_root().expect("a cgroup v1 cpuset hierarchy");
    (std::fs::read_dir(root).unwrap().flatten())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("robot-stack"))
        .collect()
}

/// The pid of the keeper of supervisor `sup` (`supervisor shield --keep SUP ...`), if it runs.
fn keeper_of(sup: i32) -> Option<i32> {
    let want = ["shield".to_string(), "--keep".into(), sup.to_string()];
    (procfs::process::all_processes().ok()?.flatten())
        .filter(|p| p.stat().is_ok_and(|s| s.state != 'Z'))
        .find(|p| p.cmdline().is_ok_and(|c| c.len() > 3 && c[1..4] == want))
        .map(|p| p.pid)
}

/// Waits until no task's and no IRQ's affinity differs from the snapshot and no `robot-stack*`
/// cpuset is left, at most `limit` from `from`: how long it took.
fn wait_restored((tasks, irqs): &Snapshot, from: Instant, limit: Duration, what: &str) -> Duration {
    loop {
        let diff = changed_since(tasks, irqs);
        let sets = stack_sets();
        if diff.is_empty() && sets.is_empty() {
            return from.elapsed();
        }
        assert!(
            from.elapsed() < limit,
            "{what}: not restored within {limit:?}: {diff:?}, cpusets {sets:?}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// `supervisor shield ARGS`: its exit code and stdout.
fn shield_command(args: &[&str]) -> (Option<i32>, String) {
    let out = std::process::Command::new(supervisor_bin())
        .arg("shield")
        .args(args)
        .output()
        .unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    (out.status.code(), text)
}

/// A shielded run of `tag`, up (its first status line) with its keeper running: the run, and the
/// keeper's pid.
fn shielded_run(tag: &str) -> (Run, i32) {
    let run = Run::start_shielded(&unique_prefix(tag), &["--duration", "60"]);
    wait_status_lines(&run, 1, Duration::from_secs(30));
    assert!(system_set().exists(), "{}", run.stderr());
    let keeper = keeper_of(run.pid()).unwrap_or_else(|| panic!("no keeper\n{}", run.stderr()));
    (run, keeper)
}

/// Whether this test may raise the shield (root, a cpuset hierarchy); otherwise it checks that the
/// run says why it has none.
fn may_shield() -> bool {
    if rt::sys::euid() == 0 {
        return true;
    }
    let (_, rep, _) = run_to_end(&unique_prefix("shield"), &["--duration", "0.5"]);
    assert!(
        rep.realtime.shield.off.is_some(),
        "{:?}",
        rep.realtime.shield
    );
    false
}

#[test]
fn the_shield_holds_for_the_run_and_is_put_back_at_its_end() {
    let _g = serial();
    if !may_shield() {
        return;
    }
    let before = (task_affinities(), irq_affinities());
    let prefix = unique_prefix("shield");
    let mut run = Run::start_shielded(&prefix, &["--duration", "1.5"]);
    run.expect_exit(0, Duration::from_secs(60));
    let s = run.report().realtime.shield;
    assert_eq!(s.off, None, "{s:?}\n{}", run.stderr());
    assert_eq!(s.cpus.len(), 1, "{s:?}");
    assert!(s.tasks_moved > 0 && s.irqs_steered > 0, "{s:?}");
    assert!(run.stdout().contains("shielded ("), "{}", run.stdout());
    assert_eq!(changed_since(&before.0, &before.1), Vec::<String>::new());
    assert!(stack_sets().is_empty(), "{:?}", stack_sets());
    // Its keeper found the record gone, and ended.
    let t0 = Instant::now();
    while keeper_of(run.pid()).is_some() {
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "the keeper outlived its run"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(!run.stderr().contains("shield keeper"), "{}", run.stderr());

    // While up: the plant alone on its CPU, this test off it, an IRQ steered away.
    let (mut run, _) = shielded_run("shieldup");
    let plant = rt::sys::task_affinity(child_pid(&run.prefix, "plant-proc")).unwrap();
    let own = rt::sys::affinity();
    assert_eq!(plant.len(), 1, "the plant's CPUs: {plant:?}");
    assert!(
        !own.contains(&plant[0]),
        "this test runs on {own:?}, the plant on {plant:?}"
    );
    let steered = irq_affinities();
    assert!(
        (steered.iter()).any(|(n, c)| before.1[n].contains(&plant[0]) && !c.contains(&plant[0])),
        "no IRQ steered off CPU {}: {steered:?}",
        plant[0]
    );
    let (code, said) = shield_command(&["--status"]);
    assert_eq!(code, Some(0), "{said}");
    assert!(
        said.contains("held by run") && said.contains("which is alive"),
        "{said}"
    );
    let (code, said) = shield_command(&["--restore"]);
    assert_eq!(
        code,
        Some(1),
        "a live run's shield was not left alone: {said}"
    );
    assert!(system_set().exists());
    run.signal(rt::sys::SIGTERM);
    run.expect_exit(0, Duration::from_secs(30));
    wait_restored(
        &before,
        Instant::now(),
        Duration::from_secs(1),
        "after TERM",
    );
}

#[test]
fn a_sigkilled_supervisor_or_group_leaves_no_shield_for_more_than_a_second() {
    let _g = serial();
    if !may_shield() {
        return;
    }
    let before = (task_affinities(), irq_affinities());
    for group in [false, true] {
        let (mut run, keeper) = shielded_run(if group { "shieldg" } else { "shieldk" });
        let killed = Instant::now();
        match group {
            true => signal_group(&run, rt::sys::SIGKILL),
            false => run.signal(rt::sys::SIGKILL),
        }
        let what = if group {
            "the group SIGKILLed"
        } else {
            "the supervisor SIGKILLed"
        };
        let took = wait_restored(&before, killed, Duration::from_secs(1), what);
        eprintln!(
            "{what}: every affinity back {:.1} ms after the kill",
            took.as_secs_f64() * 1e3
        );
        run.wait(Duration::from_secs(10));
        let said = format!("restored the CPU shield left up by run {}", run.prefix);
        wait_stderr(&run, &said, 1, Duration::from_secs(5));
        let t0 = Instant::now();
        while rt::sys::process_exists(keeper) && keeper_of(run.pid()).is_some() {
            assert!(
                t0.elapsed() < Duration::from_secs(5),
                "the keeper outlived its work"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        let (code, said) = shield_command(&["--status"]);
        assert_eq!(code, Some(0), "{said}");
        assert!(said.contains("no CPU shield is up"), "{said}");
    }
}

#[test]
fn with_its_keeper_killed_too_shield_restore_or_the_next_run_puts_it_back() {
    let _g = serial();
    if !may_shield() {
        return;
    }
    let before = (task_affinities(), irq_affinities());
    // `supervisor shield --restore`.
    let (mut run, keeper) = shielded_run("shieldr");
    assert!(rt::sys::kill(keeper, rt::sys::SIGKILL));
    run.signal(rt::sys::SIGKILL);
    run.wait(Duration::from_secs(10));
    wait_gone(&processes_of(&run.prefix), Duration::from_secs(10));
    assert!(system_set().exists(), "nothing was left to restore");
    let (code, said) = shield_command(&["--status"]);
    assert_eq!(code, Some(1), "{said}");
    assert!(
        said.contains(&format!("left up by run {}", run.prefix)),
        "{said}"
    );
    assert!(said.contains("which is gone"), "{said}");
    let (code, said) = shield_command(&["--restore"]);
    assert_eq!(code, Some(0), "{said}");
    assert!(said.contains("restored the CPU shield"), "{said}");
    wait_restored(
        &before,
        Instant::now(),
        Duration::from_millis(100),
        "after --restore",
    );
    let (code, said) = shield_command(&["--restore"]);
    assert_eq!(
        (code, said.trim()),
        (Some(0), "no CPU shield is up: nothing to restore")
    );

    // The next run's sweep.
    let (mut run, keeper) = shielded_run("shieldn");
    assert!(rt::sys::kill(keeper, rt::sys::SIGKILL));
    run.signal(rt::sys::SIGKILL);
    run.wait(Duration::from_secs(10));
    wait_gone(&processes_of(&run.prefix), Duration::from_secs(10));
    assert!(system_set().exists());
    let (code, _, next) = run_to_end(&unique_prefix("shieldn2"), &["--duration", "0.5"]);
    assert_eq!(code, Some(0), "{}", next.stderr());
    let said = format!("restored the CPU shield left up by run {}", run.prefix);
    assert!(next.stderr().contains(&said), "{}", next.stderr());
    wait_restored(
        &before,
        Instant::now(),
        Duration::from_millis(100),
        "after the next run",
    );
}

#[test]
fn an_unreadable_record_is_put_aside_and_a_cpuset_not_made_by_the_shield_is_left_alone() {
    let _g = serial();
    if !may_shield() {
        return;
    }
    let before = (task_affinities(), irq_affinities());
    let dir = std::path::Path::new(rt::shield::record::STATE_DIR);
    rt::shield::record::state_dir(dir).unwrap();
    let record = dir.join("shield.record");
    std::fs::write(&record, "robot-stack cpu shield v1\ntask 1 1 0-99999\n").unwrap();
    let prefix = unique_prefix("shieldbad");
    let mut run = Run::start_shielded(&prefix, &["--duration", "1"]);
    run.expect_exit(0, Duration::from_secs(60));
    assert!(
        run.stderr().contains("record is unreadable"),
        "{}",
        run.stderr()
    );
    assert_eq!(run.report().realtime.shield.off, None, "{}", run.stderr());
    let aside: Vec<std::path::PathBuf> = (std::fs::read_dir(dir).unwrap().flatten())
        .map(|e| e.path())
        .filter(|p| p.to_string_lossy().contains("shield.record.bad-"))
        .collect();
    assert_eq!(aside.len(), 1, "{aside:?}");
    std::fs::remove_file(&aside[0]).unwrap();
    assert_eq!(changed_since(&before.0, &before.1), Vec::<String>::new());

    // Somebody's robot-stack.system, with a task in it: the run goes unshielded, and the set stays.
    let set = system_set();
    std::fs::create_dir(&set).unwrap();
    let root = rt::shield::cpuset::v1_root().unwrap();
    for f in ["cpuset.cpus", "cpuset.mems"] {
        let v = std::fs::read_to_string(root.join(f)).unwrap();
        std::fs::write(set.join(f), v.trim()).unwrap();
    }
    let mut sleeper = std::process::Command::new("sleep")
        .arg("30")
        .spawn()
        .unwrap();
    std::fs::write(set.join("tasks"), sleeper.id().to_string()).unwrap();
    let mut run = Run::start_shielded(&unique_prefix("shieldfor"), &["--duration", "0.5"]);
    run.expect_exit(0, Duration::from_secs(60));
    let off = run.report().realtime.shield.off.unwrap_or_default();
    let kept = set.exists() && rt::shield::cpuset::tasks(&set).contains(&(sleeper.id() as i32));
    let _ = sleeper.kill();
    let _ = sleeper.wait();
    let _ = rt::shield::cpuset::dissolve(&root, &set);
    assert!(off.contains("did not make"), "{off}\n{}", run.stderr());
    assert!(kept, "a cpuset the shield did not make was dissolved");
    assert_eq!(changed_since(&before.0, &before.1), Vec::<String>::new());
}
