//! The CPU shield of a run (`realtime.shield`): for the run's life, every task of the machine that may
//! move but the stack's own is moved off the control CPU into a cgroup v1 cpuset ([`cpuset`]), and
//! every IRQ that may be steered is steered away ([`irq`]). Each change is first written to a record
//! ([`record`]) under a lock the run holds; dropping the [`Shield`] restores the machine. A run that
//! dies with its shield up (SIGKILL, an abort, the OOM killer) is restored within a second by its
//! [`keeper`], a process outside the run's group that waits for the run's end; should the keeper be
//! killed too, by the next run's [`restore_stale`] or by `supervisor shield --restore`.
//!
//! Needs root and a cgroup v1 cpuset hierarchy (a cgroup v2 `isolated` partition is not built: this
//! machine's kernel mounts cpuset as v1). Without them [`raise`] says why, and the run goes on
//! unshielded.

pub mod cpuset;
pub mod irq;
pub mod keeper;
pub mod record;

use std::path::{Path, PathBuf};

use record::{MovedTask, Record, SetState};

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
pub fn raise(cpus: &[usize], run: &str) -> Result<Shield, String> {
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
    let lock =
        record::take_lock_within(&dir, LOCK_WAIT)?.ok_or("another run holds the CPU shield")?;
    if let Some(stale) = read_or_put_aside(&dir)? {
        restore(Some(&root), &dir, &stale);
    }
    let holder = std::process::id() as i32;
    let mut shield = Shield {
        root: Some(root.clone()),
        dir,
        record: Record {
            holder,
            holder_start: cpuset::start_ticks(holder).unwrap_or(0),
            run: Some(run)
                .filter(|r| record::is_run_id(r))
                .unwrap_or_default()
                .to_string(),
            cpus: cpus.to_vec(),
            set: SetState::Making,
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
    let set = match cpuset::create_system_set(&root, &rest) {
        Ok((set, ino)) => {
            shield.record.set = SetState::Made(ino);
            set
        }
        Err(e) => {
            // Not made by this shield (one there before is someone's): never dissolved.
            shield.record.set = SetState::NotMade;
            return Err(e);
        }
    };
    shield.save()?;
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

/// How long a run or a restore waits for the shield's lock: a keeper restoring a dead run's shield
/// holds it for a few milliseconds.
const LOCK_WAIT: std::time::Duration = std::time::Duration::from_secs(2);

/// What a restore did.
#[derive(Debug, Default)]
pub struct Restored {
    pub tasks_back: usize,
    pub affinities_reset: usize,
    pub irqs_reset: usize,
    /// Entries of the record that no longer fit this machine (a CPU it has not, an IRQ gone):
    /// left alone.
    pub refused: usize,
    /// The cpuset `robot-stack.system` was there but not this shield's: left alone.
    pub foreign_set: bool,
    pub error: Option<String>,
}

impl Restored {
    /// What it did, in words.
    pub fn text(&self) -> String {
        let mut s = format!(
            "{} tasks back, {} task affinities and {} IRQs reset",
            self.tasks_back, self.affinities_reset, self.irqs_reset
        );
        if self.refused > 0 {
            s += &format!(
                "; {} entries of the record refused (not of this machine)",
                self.refused
            );
        }
        if self.foreign_set {
            s += &format!(
                "; a {} cpuset not made by the shield left alone",
                cpuset::SYSTEM_SET
            );
        }
        if let Some(e) = &self.error {
            s += &format!("; not all of it: {e}");
        }
        s
    }
}

/// The CPUs this machine has (`/sys/devices/system/cpu/possible`).
fn machine_cpus() -> Vec<usize> {
    std::fs::read_to_string("/sys/devices/system/cpu/possible")
        .map(|t| crate::priority::parse_cpu_list(&t))
        .unwrap_or_default()
}

/// Whether `cpus` is a CPU set of this machine (not empty, none it lacks).
fn of_machine(cpus: &[usize], machine: &[usize]) -> bool {
    !cpus.is_empty() && cpus.iter().all(|c| machine.contains(c))
}

/// Puts the machine back as `rec` says: the system set's tasks back in the root set and the set
/// removed (only if the shield made it: its inode), each recorded task still alive given its CPUs
/// again (when the kernel did not), each IRQ and the default mask as they were, each value first
/// held to this machine; then the record goes.
fn restore(root: Option<&Path>, dir: &Path, rec: &Record) -> Restored {
    let mut r = Restored::default();
    if let Some(root) = root {
        let set = root.join(cpuset::SYSTEM_SET);
        match (rec.set, cpuset::inode(&set)) {
            (_, None) | (SetState::NotMade, _) => {}
            (SetState::Made(ino), Some(now)) if ino == now => match cpuset::dissolve(root, &set) {
                Ok(n) => r.tasks_back = n,
                Err(e) => r.error = Some(e),
            },
            // Made between the record's two writes: ours only while nothing was moved into it.
            (SetState::Making, Some(_)) if cpuset::tasks(&set).is_empty() => {
                let _ = std::fs::remove_dir(&set);
            }
            _ => r.foreign_set = true,
        }
    }
    let machine = machine_cpus();
    for t in &rec.tasks {
        if !of_machine(&t.cpus, &machine) {
            r.refused += 1;
            continue;
        }
        let same = cpuset::start_ticks(t.tid) == Some(t.start_ticks);
        if same && crate::sys::task_affinity(t.tid).is_some_and(|c| c != t.cpus) {
            r.affinities_reset += crate::sys::set_task_affinity(t.tid, &t.cpus).is_ok() as usize;
        }
    }
    for (n, cpus) in &rec.irqs {
        match irq::cpus_of(*n) {
            Some(_) if !of_machine(cpus, &machine) => r.refused += 1,
            Some(c) if &c != cpus => r.irqs_reset += irq::set(*n, cpus).is_ok() as usize,
            Some(_) => {}
            None => r.refused += 1,
        }
    }
    if let Some(m) = &rec.default_irq_mask {
        let was = irq::mask_cpus(m);
        if !of_machine(&was, &machine) {
            r.refused += 1;
        } else if irq::default_mask().is_some_and(|now| irq::mask_cpus(&now) != was) {
            let _ = irq::set_default_mask(m);
        }
    }
    if r.error.is_none()
        && let Err(e) = record::remove(dir)
    {
        r.error = Some(format!("removing the record: {e}"));
    }
    r
}

/// The record in `dir`; one it cannot read is put aside (renamed, said once) and taken as none, so
/// it blocks no later shield.
fn read_or_put_aside(dir: &Path) -> Result<Option<Record>, String> {
    match record::read(dir) {
        Ok(r) => Ok(r),
        Err(e) => {
            let aside =
                record::put_aside(dir).map_err(|e2| format!("{e}; putting it aside: {e2}"))?;
            crate::warn!(
                "warning: the CPU shield's record is unreadable ({e}): kept aside as {aside} in {}, \
                 not restored from",
                dir.display()
            );
            Ok(None)
        }
    }
}

/// The shield's state directory, if it exists and is root's alone.
fn existing_state_dir() -> Option<std::path::PathBuf> {
    let dir = Path::new(record::STATE_DIR);
    std::fs::symlink_metadata(dir).ok()?;
    record::state_dir(dir).ok()
}

/// Why a standalone restore did nothing.
#[derive(Debug, thiserror::Error)]
pub enum RestoreRefused {
    #[error("restoring the CPU shield needs root")]
    NotRoot,
    #[error("the CPU shield is held by a live run (supervisor pid {0}): it restores it at its end")]
    Held(i32),
    #[error("the CPU shield's state: {0}")]
    State(String),
}

/// Restores a shield whose run is gone (its lock free), if there is one: what it did, in words;
/// Ok(None) when no shield is up. `holder`: only the shield of that run (pid and start time), the
/// keeper's case; another's is left to its own keeper or run.
pub fn restore_if_stale(holder: Option<(i32, u64)>) -> Result<Option<String>, RestoreRefused> {
    if crate::sys::euid() != 0 {
        return Err(RestoreRefused::NotRoot);
    }
    let Some(dir) = existing_state_dir() else {
        return Ok(None);
    };
    let Some(_lock) = record::take_lock_within(&dir, LOCK_WAIT).map_err(RestoreRefused::State)?
    else {
        let rec = record::read(&dir).ok().flatten();
        return Err(RestoreRefused::Held(rec.map_or(0, |r| r.holder)));
    };
    let Some(rec) = read_or_put_aside(&dir).map_err(RestoreRefused::State)? else {
        return Ok(None);
    };
    if holder.is_some_and(|h| h != (rec.holder, rec.holder_start)) {
        return Ok(None);
    }
    let r = restore(cpuset::v1_root().as_deref(), &dir, &rec);
    let run = match rec.run.is_empty() {
        true => String::new(),
        false => format!(" {}", rec.run),
    };
    Ok(Some(format!(
        "restored the CPU shield left up by run{run} (supervisor pid {}): {}",
        rec.holder,
        r.text()
    )))
}

/// The sweep of a shield left up by a run that died (its record there, its lock free), at the start
/// of the next run: restored, and what was done said in one line. None when there is nothing to
/// restore, no privilege, or another run holds it.
pub fn restore_stale() -> Option<String> {
    if crate::sys::euid() != 0 {
        return None;
    }
    match restore_if_stale(None) {
        Ok(said) => said,
        Err(RestoreRefused::Held(_)) | Err(RestoreRefused::NotRoot) => None,
        Err(e) => Some(format!("a CPU shield left up could not be restored: {e}")),
    }
}

/// Whether a shield is up, and whose (`supervisor shield --status`).
#[derive(Debug, Default)]
pub struct ShieldStatus {
    /// The record of the shield up, if one is.
    pub record: Option<Record>,
    /// Its run's lock is held: its supervisor (or its keeper, restoring) is alive.
    pub held: bool,
    /// The tasks in the cpuset `robot-stack.system`, if it exists.
    pub set_tasks: Option<usize>,
    /// Why the record could not be read, if it could not.
    pub unreadable: Option<String>,
}

impl ShieldStatus {
    /// A shield whose run is gone is up: `--restore` undoes it.
    pub fn stale(&self) -> bool {
        !self.held && (self.record.is_some() || self.unreadable.is_some())
    }

    /// What it is, in words.
    pub fn text(&self) -> String {
        let set = match self.set_tasks {
            Some(n) => format!("the cpuset {} holds {n} tasks", cpuset::SYSTEM_SET),
            None => format!("no cpuset {}", cpuset::SYSTEM_SET),
        };
        if let Some(e) = &self.unreadable {
            return format!("a CPU shield record is there but unreadable ({e}); {set}");
        }
        let Some(r) = &self.record else {
            return format!("no CPU shield is up; {set}");
        };
        let whose = format!(
            "run {} (supervisor pid {})",
            if r.run.is_empty() { "?" } else { &r.run },
            r.holder
        );
        let what = format!(
            "CPU {} shielded, {} tasks moved off it and {} IRQs recorded; {set}",
            crate::priority::cpu_list_text(&r.cpus),
            r.tasks.len(),
            r.irqs.len()
        );
        match self.held {
            true => format!("a CPU shield is up, held by {whose}, which is alive: {what}"),
            false => format!(
                "a CPU shield is left up by {whose}, which is gone: {what}; `supervisor shield \
                 --restore` undoes it"
            ),
        }
    }
}

/// Whether a shield is up, and whose. Err: no privilege to look.
pub fn status() -> Result<ShieldStatus, RestoreRefused> {
    if crate::sys::euid() != 0 {
        return Err(RestoreRefused::NotRoot);
    }
    let mut st = ShieldStatus {
        set_tasks: (cpuset::v1_root().map(|r| r.join(cpuset::SYSTEM_SET)))
            .filter(|s| cpuset::inode(s).is_some())
            .map(|s| cpuset::tasks(&s).len()),
        ..ShieldStatus::default()
    };
    let Some(dir) = existing_state_dir() else {
        return Ok(st);
    };
    st.held = record::take_lock(&dir)
        .map_err(RestoreRefused::State)?
        .is_none();
    match record::read(&dir) {
        Ok(r) => st.record = r,
        Err(e) => st.unreadable = Some(e),
    }
    Ok(st)
}
