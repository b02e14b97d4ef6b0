//! The CPU shield of a run (`realtime.shield`): for the run's life, every task of the machine that may
//! move but the stack's own is moved off the control CPU into a cgroup v1 cpuset ([`cpuset`]), and
//! every IRQ that may be steered is steered away ([`irq`]). Each change is first written to a record
//! ([`record`]) under a lock the run holds; dropping the [`Shield`] restores the machine, and a run
//! that died with its shield up is restored by the next run's [`restore_stale`].
//!
//! Needs root and a cgroup v1 cpuset hierarchy (a cgroup v2 `isolated` partition is not built: this
//! machine's kernel mounts cpuset as v1). Without them [`raise`] says why, and the run goes on
//! unshielded.

pub mod cpuset;
pub mod irq;
pub mod record;

use std::path::{Path, PathBuf};

use record::{MovedTask, Record};

/// What a run's shield did, for its report.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ShieldReport {
    /// The CPUs shielded: only the stack's loops ran there (empty: no shield, `off` says why).
    pub cpus: Vec<usize>,
    /// Tasks moved off them.
    pub tasks_moved: usize,
    /// Tasks the kernel would not move (kernel threads bound to a CPU or marked unmovable).
    pub tasks_left: usize,
    /// IRQs steered off them.
    pub irqs_steered: usize,
    /// IRQs the kernel would not steer (per-CPU ones, such as the timer), by number.
    pub irqs_left: Vec<u32>,
    /// Why there was no shield (null: there was one).
    pub off: Option<String>,
}

impl ShieldReport {
    /// No shield, and why.
    pub fn off(why: impl Into<String>) -> ShieldReport {
        ShieldReport {
            off: Some(why.into()),
            ..ShieldReport::default()
        }
    }

    /// One line for the end-of-run table.
    pub fn line(&self) -> String {
        match &self.off {
            Some(why) => format!("no CPU shield ({why})"),
            None => format!(
                "CPU {} shielded ({} tasks and {} IRQs moved off; {} kernel threads and {} IRQs \
                 the kernel would not move)",
                crate::priority::cpu_list_text(&self.cpus),
                self.tasks_moved,
                self.irqs_steered,
                self.tasks_left,
                self.irqs_left.len()
            ),
        }
    }
}

/// A raised shield: dropped, it puts the machine back as the record says.
pub struct Shield {
    root: Option<PathBuf>,
    dir: PathBuf,
    record: Record,
    _lock: std::fs::File,
    pub report: ShieldReport,
}

/// Shields `cpus` from every other task and IRQ. Err: why not (no root, no cpuset hierarchy, one
/// CPU, another run's shield up, a refusal of the kernel), with nothing left changed.
pub fn raise(cpus: &[usize]) -> Result<Shield, String> {
    if crate::sys::euid() != 0 {
        return Err("moving other tasks and IRQs needs root".into());
    }
    let root = cpuset::v1_root().ok_or("no cgroup v1 cpuset hierarchy is mounted")?;
    let all = crate::priority::parse_cpu_list(
        &std::fs::read_to_string(root.join("cpuset.cpus")).map_err(|e| e.to_string())?,
    );
    let rest: Vec<usize> = all.iter().filter(|c| !cpus.contains(c)).copied().collect();
    if cpus.is_empty() || rest.is_empty() {
        return Err("no CPU is left for the other tasks".into());
    }
    let dir = record::state_dir(Path::new(record::STATE_DIR))?;
    let lock = record::take_lock(&dir)?.ok_or("another run holds the CPU shield")?;
    if let Some(stale) = record::read(&dir)? {
        restore(Some(&root), &dir, &stale);
    }
    let mut shield = Shield {
        root: Some(root.clone()),
        dir,
        record: Record {
            holder: std::process::id() as i32,
            irqs: irq::current(),
            default_irq_mask: irq::default_mask(),
            tasks: Vec::new(),
        },
        _lock: lock,
        report: ShieldReport {
            cpus: cpus.to_vec(),
            ..ShieldReport::default()
        },
    };
    shield.save()?;
    let set = cpuset::create_system_set(&root, &rest)?;
    shield.move_tasks(&root, &set)?;
    shield.steer_irqs(cpus, &rest);
    Ok(shield)
}

impl Shield {
    /// Writes the record as it is now, before the change it tells of.
    fn save(&self) -> Result<(), String> {
        record::write(&self.dir, &self.record).map_err(|e| format!("writing its record: {e}"))
    }

    /// Moves the movable tasks of the root set into `set`, a few passes (tasks fork meanwhile), each
    /// written to the record before it moves.
    fn move_tasks(&mut self, root: &Path, set: &Path) -> Result<(), String> {
        let mut refused: Vec<i32> = Vec::new();
        for _ in 0..4 {
            let batch: Vec<MovedTask> = (cpuset::movable(root).into_iter())
                .filter(|t| !refused.contains(&t.tid))
                .collect();
            let new = batch.iter().filter(|t| {
                !(self.record.tasks.iter())
                    .any(|r| r.tid == t.tid && r.start_ticks == t.start_ticks)
            });
            self.record.tasks.extend(new.cloned().collect::<Vec<_>>());
            self.save()?;
            let before = self.report.tasks_moved;
            for t in &batch {
                match cpuset::move_into(set, t.tid) {
                    cpuset::Move::Moved => self.report.tasks_moved += 1,
                    cpuset::Move::Refused => refused.push(t.tid),
                    cpuset::Move::Gone => {}
                }
            }
            if self.report.tasks_moved == before {
                break;
            }
        }
        self.report.tasks_left = refused.len();
        Ok(())
    }

    /// Steers every IRQ (and the default of new ones) off `cpus`, onto `rest` when none is left.
    fn steer_irqs(&mut self, cpus: &[usize], rest: &[usize]) {
        for (n, was) in &self.record.irqs {
            let to = irq::steered(was, cpus, rest);
            if &to == was {
                continue;
            }
            match irq::set(*n, &to) {
                Ok(()) => self.report.irqs_steered += 1,
                Err(_) => self.report.irqs_left.push(*n),
            }
        }
        if let Some(m) = &self.record.default_irq_mask {
            let to = irq::steered(&irq::mask_cpus(m), cpus, rest);
            let _ = irq::set_default_mask(&irq::cpus_mask(&to));
        }
    }
}

impl Drop for Shield {
    fn drop(&mut self) {
        let r = restore(self.root.as_deref(), &self.dir, &self.record);
        if let Some(e) = r.error {
            crate::warn!("warning: restoring the CPU shield: {e}");
        }
    }
}

/// What a restore did.
#[derive(Debug, Default)]
struct Restored {
    tasks_back: usize,
    affinities_reset: usize,
    irqs_reset: usize,
    error: Option<String>,
}

/// Puts the machine back as `rec` says: the system set's tasks back in the root set and the set
/// removed, each recorded task still alive given its CPUs again (when the kernel did not), each IRQ
/// and the default mask as they were; then the record goes.
fn restore(root: Option<&Path>, dir: &Path, rec: &Record) -> Restored {
    let mut r = Restored::default();
    if let Some(root) = root {
        let set = root.join(cpuset::SYSTEM_SET);
        match cpuset::dissolve(root, &set) {
            Ok(n) => r.tasks_back = n,
            Err(e) => r.error = Some(e),
        }
    }
    for t in &rec.tasks {
        let same = cpuset::start_ticks(t.tid) == Some(t.start_ticks);
        if same && crate::sys::task_affinity(t.tid).is_some_and(|c| c != t.cpus) {
            r.affinities_reset += crate::sys::set_task_affinity(t.tid, &t.cpus).is_ok() as usize;
        }
    }
    for (n, cpus) in &rec.irqs {
        if irq::cpus_of(*n).is_some_and(|c| &c != cpus) {
            r.irqs_reset += irq::set(*n, cpus).is_ok() as usize;
        }
    }
    if let Some(m) = &rec.default_irq_mask
        && irq::default_mask().is_some_and(|now| irq::mask_cpus(&now) != irq::mask_cpus(m))
    {
        let _ = irq::set_default_mask(m);
    }
    if r.error.is_none()
        && let Err(e) = record::remove(dir)
    {
        r.error = Some(format!("removing the record: {e}"));
    }
    r
}

/// The sweep of a shield left up by a run that died (its record there, its lock free): restored, and
/// what was done said in one line. None when there is nothing to restore, or another run holds it.
pub fn restore_stale() -> Option<String> {
    if crate::sys::euid() != 0 {
        return None;
    }
    let dir = Path::new(record::STATE_DIR);
    std::fs::symlink_metadata(dir).ok()?;
    let dir = record::state_dir(dir).ok()?;
    let _lock = record::take_lock(&dir).ok()??;
    let rec = match record::read(&dir) {
        Ok(r) => r?,
        Err(e) => {
            return Some(format!(
                "a CPU shield record is unreadable, left as it is: {e}"
            ));
        }
    };
    let r = restore(cpuset::v1_root().as_deref(), &dir, &rec);
    Some(format!(
        "restored the CPU shield left up by run pid {} ({} tasks back, {} task affinities and {} IRQs \
         reset){}",
        rec.holder,
        r.tasks_back,
        r.affinities_reset,
        r.irqs_reset,
        r.error
            .map_or(String::new(), |e| format!("; not all of it: {e}"))
    ))
}
