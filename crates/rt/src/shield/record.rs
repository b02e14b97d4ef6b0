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

/// One task moved off the shielded CPUs, told from a later task of the same id by its start time.
#[derive(Clone, Debug, PartialEq)]
pub struct MovedTask {
    pub tid: i32,
    /// Field 22 of /proc/<tid>/stat: clock ticks after boot.
    pub start_ticks: u64,
    pub cpus: Vec<usize>,
}

/// What the shield changed, and what each thing was before.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Record {
    /// The pid of the run that raised the shield (said when another restores it).
    pub holder: i32,
    /// Each IRQ and its CPUs (`/proc/irq/<n>/smp_affinity_list`) before.
    pub irqs: Vec<(u32, Vec<usize>)>,
    /// `/proc/irq/default_smp_affinity` before (its hex mask, as the kernel wrote it).
    pub default_irq_mask: Option<String>,
    pub tasks: Vec<MovedTask>,
}

impl Record {
    /// The record as text: a header, then one line per fact.
    pub fn to_text(&self) -> String {
        let mut s = format!("{HEADER}\nholder {}\n", self.holder);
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

    /// Reads [`Record::to_text`] back; a line it does not know is an error (the record is ours alone).
    pub fn parse(text: &str) -> Result<Record, String> {
        let mut lines = text.lines();
        if lines.next() != Some(HEADER) {
            return Err("not a shield record (its header)".into());
        }
        let mut r = Record::default();
        for line in lines {
            let f: Vec<&str> = line.split(' ').collect();
            let num = |i: usize| f.get(i).and_then(|v| v.parse::<u64>().ok());
            let cpus = |i: usize| {
                f.get(i)
                    .map_or(Vec::new(), |v| crate::priority::parse_cpu_list(v))
            };
            match (f[0], f.len()) {
                ("holder", 2) => r.holder = num(1).ok_or(line)? as i32,
                ("irq", 3) => r.irqs.push((num(1).ok_or(line)? as u32, cpus(2))),
                ("default", 2) => r.default_irq_mask = Some(f[1].to_string()),
                ("task", 4) => r.tasks.push(MovedTask {
                    tid: num(1).ok_or(line)? as i32,
                    start_ticks: num(2).ok_or(line)?,
                    cpus: cpus(3),
                }),
                _ => return Err(format!("an unknown line: {line:?}")),
            }
        }
        Ok(r)
    }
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

/// The record in `dir`, if there is one.
pub fn read(dir: &Path) -> Result<Option<Record>, String> {
    let path = dir.join(RECORD);
    let text = match std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(crate::sys::O_NOFOLLOW)
        .open(&path)
    {
        Ok(f) => std::io::read_to_string(f).map_err(|e| format!("{}: {e}", path.display()))?,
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
            irqs: vec![(24, vec![0, 1]), (25, vec![1])],
            default_irq_mask: Some("3".into()),
            tasks: vec![MovedTask {
                tid: 7,
                start_ticks: 123,
                cpus: vec![1],
            }],
        };
        assert_eq!(Record::parse(&r.to_text()).unwrap(), r);
        assert!(Record::parse("robot-stack cpu shield v1\nrm -rf /\n").is_err());
        assert!(Record::parse("something else\n").is_err());
        assert!(Record::parse("robot-stack cpu shield v1\ntask x 1 0\n").is_err());
    }
}
