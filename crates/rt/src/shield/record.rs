//! The shield's write-ahead record: what the machine looked like before the shield changed it (each
//! IRQ's CPUs, each moved task's CPUs), written before each change, in a directory only root can
//! write (`/run/robot-stack`, mode 0700), beside the lock the shielding run holds for its life. A
//! record with its lock free is a shield whose run died: the next run restores from it.

use std::io::Write as _;
use std::os::unix::fs::{
    DirBuilderExt as _, MetadataExt as _, OpenOptionsExt as _, PermissionsExt as _,
};
use std::path::{Path, PathBuf};

use crate::priority::cpu_list_text as list;

/// Where the record and its lock live: `/run` is root's alone, so no other user made this name.
pub const STATE_DIR: &str = "/run/robot-stack";
const LOCK: &str = "shield.lock";
const RECORD: &str = "shield.record";
const HEADER: &str = "robot-stack cpu shield v1";

/// The most a record may hold: a longer one is not ours (a shield moves each task of the machine
/// once, and the kernel's own limit of tasks is far above any machine's count), so the time a restore
/// takes is bounded whatever the file says.
pub const MAX_RECORD_BYTES: u64 = 8 << 20;
/// The most tasks and IRQs a record may name.
pub const MAX_TASKS: usize = 1 << 17;
pub const MAX_IRQS: usize = 1 << 13;

/// One task moved off the shielded CPUs, told from a later task of the same id by its start time.
#[derive(Clone, Debug, PartialEq)]
pub struct MovedTask {
    pub tid: i32,
    /// Field 22 of /proc/<tid>/stat: clock ticks after boot.
    pub start_ticks: u64,
    pub cpus: Vec<usize>,
}

/// Whether the shield's cpuset (`robot-stack.system`) is its own to dissolve.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SetState {
    /// Not made by this shield (none yet, or one that existed before: never touched).
    #[default]
    NotMade,
    /// About to be made: if a set of that name is there and empty, it is this shield's.
    Making,
    /// Made by this shield, with this inode: a set of that name with another inode is not ours.
    Made(u64),
}

/// What the shield changed, and what each thing was before.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Record {
    /// The pid of the run that raised the shield (said when another restores it).
    pub holder: i32,
    /// The holder's start time (field 22 of /proc/<pid>/stat): a later process of the same pid is
    /// not the holder.
    pub holder_start: u64,
    /// The run's id, as its report names it (letters, digits, `-`, `_`, `.`).
    pub run: String,
    /// The CPUs shielded.
    pub cpus: Vec<usize>,
    pub set: SetState,
    /// Each IRQ and its CPUs (`/proc/irq/<n>/smp_affinity_list`) before.
    pub irqs: Vec<(u32, Vec<usize>)>,
    /// `/proc/irq/default_smp_affinity` before (its hex mask, as the kernel wrote it).
    pub default_irq_mask: Option<String>,
    pub tasks: Vec<MovedTask>,
}

impl Record {
    /// The record as text: a header, then one line per fact.
    pub fn to_text(&self) -> String {
        let mut s = format!("{HEADER}\nholder {} {}\n", self.holder, self.holder_start);
        if !self.run.is_empty() {
            s += &format!("run {}\n", self.run);
        }
        if !self.cpus.is_empty() {
            s += &format!("cpus {}\n", list(&self.cpus));
        }
        match self.set {
            SetState::NotMade => {}
            SetState::Making => s += "set making\n",
            SetState::Made(ino) => s += &format!("set {ino}\n"),
        }
        for (n, cpus) in &self.irqs {
            s += &format!("irq {n} {}\n", list(cpus));
        }
        if let Some(m) = &self.default_irq_mask {
            s += &format!("default {m}\n");
        }
        for t in &self.tasks {
            s += &format!("task {} {} {}\n", t.tid, t.start_ticks, list(&t.cpus));
        }
        s
    }

    /// Reads [`Record::to_text`] back; a line it does not know, a number out of its range, a CPU
    /// list that is not one, or more than [`MAX_TASKS`] tasks or [`MAX_IRQS`] IRQs is an error (the
    /// record is ours alone).
    pub fn parse(text: &str) -> Result<Record, String> {
        let mut lines = text.lines();
        if lines.next() != Some(HEADER) {
            return Err("not a shield record (its header)".into());
        }
        let mut r = Record::default();
        for line in lines {
            r.parse_line(line)
                .ok_or_else(|| format!("a line it cannot read: {:?}", crate::text::field(line)))?;
            if r.tasks.len() > MAX_TASKS || r.irqs.len() > MAX_IRQS {
                return Err("more tasks or IRQs than any machine has".into());
            }
        }
        Ok(r)
    }

    /// One line of the record into `self`; None when it is not one.
    fn parse_line(&mut self, line: &str) -> Option<()> {
        let f: Vec<&str> = line.split(' ').collect();
        let pid = |i: usize| f.get(i)?.parse::<i32>().ok().filter(|p| *p > 0);
        let num = |i: usize| f.get(i)?.parse::<u64>().ok();
        let cpus = |i: usize| strict_cpu_list(f.get(i)?);
        match (f[0], f.len()) {
            ("holder", 3) => (self.holder, self.holder_start) = (pid(1)?, num(2)?),
            ("run", 2) if is_run_id(f[1]) => self.run = f[1].to_string(),
            ("cpus", 2) => self.cpus = cpus(1)?,
            ("set", 2) if f[1] == "making" => self.set = SetState::Making,
            ("set", 2) => self.set = SetState::Made(num(1)?),
            ("irq", 3) => self.irqs.push((u32::try_from(num(1)?).ok()?, cpus(2)?)),
            ("default", 2) => {
                strict_mask(f[1])?;
                self.default_irq_mask = Some(f[1].to_string());
            }
            ("task", 4) => self.tasks.push(MovedTask {
                tid: pid(1)?,
                start_ticks: num(2)?,
                cpus: cpus(3)?,
            }),
            _ => return None,
        }
        Some(())
    }
}

/// Whether `s` may be a run's id in the record: 1 to 64 letters, digits, `-`, `_` or `.`.
pub fn is_run_id(s: &str) -> bool {
    (1..=64).contains(&s.len())
        && (s.bytes()).all(|b| b.is_ascii_alphanumeric() || b"-_.".contains(&b))
}

/// A CPU list as the kernel writes one ("0-3,5"), with no CPU past 4095; None when it is not one
/// or is empty.
pub fn strict_cpu_list(s: &str) -> Option<Vec<usize>> {
    let mut cpus = Vec::new();
    for part in s.split(',') {
        let (a, b) = part.split_once('-').unwrap_or((part, part));
        let (a, b): (usize, usize) = (a.parse().ok()?, b.parse().ok()?);
        if a > b || b >= 4096 {
            return None;
        }
        cpus.extend(a..=b);
    }
    Some(cpus)
}

/// A kernel hex CPU mask ("3", "00000001,00000003"); None when it is not one.
pub fn strict_mask(s: &str) -> Option<Vec<usize>> {
    let groups: Vec<&str> = s.split(',').collect();
    let ok = groups.len() <= 128
        && (groups.iter())
            .all(|g| (1..=8).contains(&g.len()) && u32::from_str_radix(g, 16).is_ok());
    ok.then(|| super::irq::mask_cpus(s))
}

/// The state directory, created when missing and refused unless it is root's alone (a directory,
/// not a symlink, owned by uid 0, mode 0700 or narrower).
pub fn state_dir(dir: &Path) -> Result<PathBuf, String> {
    match std::fs::DirBuilder::new().mode(0o700).create(dir) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(format!("creating {}: {e}", dir.display())),
    }
    let md = std::fs::symlink_metadata(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let private = md.is_dir() && md.uid() == 0 && md.permissions().mode() & 0o077 == 0;
    match private {
        true => Ok(dir.to_path_buf()),
        false => Err(format!(
            "{} is not a directory of root's alone (mode 0700): refused",
            dir.display()
        )),
    }
}

/// The lock of the shield, taken without waiting: None when another run holds it.
pub fn take_lock(dir: &Path) -> Result<Option<std::fs::File>, String> {
    use std::os::fd::AsFd as _;
    let path = dir.join(LOCK);
    let shown = |e: std::io::Error| format!("{}: {e}", path.display());
    let file = crate::sys::open_lock_file(&path).map_err(shown)?;
    let taken = crate::sys::try_lock_exclusive(file.as_fd()).map_err(shown)?;
    Ok(taken.then_some(file))
}

/// [`take_lock`], waiting at most `within` for another holder to let it go.
pub fn take_lock_within(
    dir: &Path,
    within: std::time::Duration,
) -> Result<Option<std::fs::File>, String> {
    let until = std::time::Instant::now() + within;
    loop {
        match take_lock(dir)? {
            Some(f) => return Ok(Some(f)),
            None if std::time::Instant::now() >= until => return Ok(None),
            None => std::thread::sleep(std::time::Duration::from_millis(10)),
        }
    }
}

/// The record in `dir`, if there is one.
pub fn read(dir: &Path) -> Result<Option<Record>, String> {
    let path = dir.join(RECORD);
    let text = match std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(crate::sys::O_NOFOLLOW)
        .open(&path)
    {
        Ok(f) => {
            use std::io::Read as _;
            let mut text = String::new();
            let read = f.take(MAX_RECORD_BYTES + 1).read_to_string(&mut text);
            read.map_err(|e| format!("{}: {e}", path.display()))?;
            if text.len() as u64 > MAX_RECORD_BYTES {
                return Err(format!("{}: over {MAX_RECORD_BYTES} bytes", path.display()));
            }
            text
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(format!("{}: {e}", path.display())),
    };
    Record::parse(&text)
        .map(Some)
        .map_err(|e| format!("{}: {e}", path.display()))
}

/// Writes the record to `dir` whole or not at all (a new file, synced, renamed over the old one).
pub fn write(dir: &Path, r: &Record) -> std::io::Result<()> {
    use std::os::fd::AsFd as _;
    let d = crate::sys::open_dir_nofollow(dir)?;
    let tmp = format!("{RECORD}.new");
    crate::sys::unlink_at(d.as_fd(), &tmp)?;
    let mut f = crate::sys::create_new_at(d.as_fd(), &tmp, 0o600)?;
    f.write_all(r.to_text().as_bytes())?;
    f.sync_all()?;
    crate::sys::rename_at(d.as_fd(), &tmp, RECORD)
}

/// Puts an unreadable record aside as `shield.record.bad-<unix seconds>` (kept for whoever looks
/// into it), so that it blocks no later shield; the name it got.
pub fn put_aside(dir: &Path) -> std::io::Result<String> {
    use std::os::fd::AsFd as _;
    let d = crate::sys::open_dir_nofollow(dir)?;
    let secs = (std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH))
        .map_or(0, |t| t.as_secs());
    let name = format!("{RECORD}.bad-{secs}");
    crate::sys::rename_at(d.as_fd(), RECORD, &name)?;
    Ok(name)
}

/// Removes the record: the machine is as it was.
pub fn remove(dir: &Path) -> std::io::Result<()> {
    use std::os::fd::AsFd as _;
    let d = crate::sys::open_dir_nofollow(dir)?;
    crate::sys::unlink_at(d.as_fd(), RECORD)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_record_reads_back_as_written_and_a_foreign_line_is_refused() {
        let r = Record {
            holder: 42,
            holder_start: 9000,
            run: "nominal-1a2b3c4d".into(),
            cpus: vec![1],
            set: SetState::Made(77),
            irqs: vec![(24, vec![0, 1]), (25, vec![1])],
            default_irq_mask: Some("3".into()),
            tasks: vec![MovedTask {
                tid: 7,
                start_ticks: 123,
                cpus: vec![1],
            }],
        };
        assert_eq!(Record::parse(&r.to_text()).unwrap(), r);
        let making = Record {
            set: SetState::Making,
            ..r.clone()
        };
        assert_eq!(Record::parse(&making.to_text()).unwrap(), making);
        assert!(Record::parse("robot-stack cpu shield v1\nrm -rf /\n").is_err());
        assert!(Record::parse("something else\n").is_err());
        assert!(Record::parse("robot-stack cpu shield v1\ntask x 1 0\n").is_err());
    }

    #[test]
    fn every_value_is_held_to_what_it_may_be() {
        let bad = [
            "holder -1 0",
            "holder 0 0",
            "holder 99999999999 0",
            "task 7 1 ",
            "task 7 1 3-1",
            "task 7 1 0-99999",
            "task -7 1 0",
            "irq 4294967296 0",
            "irq 3 zz",
            "default 1,zz",
            "default 123456789",
            "run a/b",
            "run ../../x",
            "set -4",
            "cpus ",
        ];
        for line in bad {
            let text = format!("{HEADER}\n{line}\n");
            assert!(Record::parse(&text).is_err(), "{line:?} was taken");
        }
        assert_eq!(strict_cpu_list("0-2,5"), Some(vec![0, 1, 2, 5]));
        assert_eq!(strict_mask("00000001,00000003"), Some(vec![0, 1, 32]));
    }

    #[test]
    fn a_record_with_more_tasks_than_a_machine_is_refused() {
        let mut text = format!("{HEADER}\nholder 1 1\n");
        for i in 0..=MAX_TASKS {
            text += &format!("task {} 1 0\n", i + 1);
        }
        assert!(Record::parse(&text).is_err());
    }

    proptest::proptest! {
        #[test]
        fn no_text_makes_the_reader_panic(text in "(robot-stack cpu shield v1\n)?[ -~\n]{0,200}") {
            let _ = Record::parse(&text);
        }
    }
}
