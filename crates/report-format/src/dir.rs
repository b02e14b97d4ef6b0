//! The report directory, opened once before anything starts and written through its fd only: no
//! file the supervisor writes there follows a symlink or opens a file that exists. Each file is
//! created under a fresh name (O_CREAT | O_EXCL | O_NOFOLLOW) and renamed into place, so a planted
//! `report.json -> /etc/shadow` is replaced, never written through, and a directory swapped for a
//! symlink after the check is never entered.

use std::io::Write as _;
use std::os::fd::{AsFd, OwnedFd};
use std::path::{Path, PathBuf};

use crate::Metric;
use crate::error::ReportError;

type Result<T> = std::result::Result<T, ReportError>;

/// An open report directory of this user, writable by nobody else.
pub struct ReportDir {
    path: PathBuf,
    fd: OwnedFd,
}

impl ReportDir {
    /// Opens `path` component by component, never following a symlink anywhere in it (each directory
    /// is opened relative to the one before, O_NOFOLLOW), creating what is missing (mode 0755). A
    /// component that is a symlink, or that another user could write without the sticky bit (as
    /// OpenSSH's StrictModes), is refused, naming it: whoever can write a parent can swap what is
    /// below it. The directory itself must be this user's and writable by nobody else: anybody who can
    /// write there could replace what the run writes.
    pub fn open(path: &Path) -> Result<ReportDir> {
        let fd = open_components(path)?;
        let refused = |why: String| ReportError::Refused {
            path: path.display().to_string(),
            why,
        };
        let (uid, mode) = rt::sys::fd_owner_mode(fd.as_fd()).map_err(ReportError::io(
            "reading the owner of",
            path.display().to_string(),
        ))?;
        let me = rt::sys::euid();
        if uid != me {
            return Err(refused(format!(
                "is owned by uid {uid}, not by this user (uid {me}): refused"
            )));
        }
        if mode & 0o022 != 0 {
            return Err(refused(format!(
                "is writable by its group or by others (mode {:o}): refused",
                mode & 0o7777
            )));
        }
        Ok(ReportDir {
            path: path.to_path_buf(),
            fd,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// `what` on the file `name` of this directory.
    fn err(&self, what: &'static str, name: &str) -> impl FnOnce(std::io::Error) -> ReportError {
        ReportError::io(what, self.path.join(name).display().to_string())
    }

    /// Removes the files an earlier run wrote here (by name, never following a symlink), so no file
    /// of an earlier run is mistaken for one of this run.
    pub fn clear_run_files(&self) -> Result<()> {
        let mut names = vec![
            "report.json".to_string(),
            "config.toml".to_string(),
            "last_cycles.csv".to_string(),
            "run.mcap".to_string(),
            // `stack-tools recover`'s copy of a cut run.mcap.
            "run.mcap.cut".to_string(),
            "latency.png".to_string(),
            "events.jsonl".to_string(),
        ];
        for m in Metric::ALL {
            names.push(format!("{}.hlog", m.name()));
            names.push(format!("{}.hgrm", m.name()));
        }
        for n in self.temporaries_of(&names) {
            rt::sys::unlink_at(self.fd.as_fd(), &n).map_err(self.err("removing the old", &n))?;
        }
        for n in names {
            rt::sys::unlink_at(self.fd.as_fd(), &n).map_err(self.err("removing the old", &n))?;
        }
        Ok(())
    }

    /// The temporary files (`.<name>.<16 hex>.tmp`, see [`Self::create_temp`]) of the run files
    /// `names` that a supervisor which died left here (listed through this directory's fd, so the
    /// path swapped meanwhile changes nothing).
    fn temporaries_of(&self, names: &[String]) -> Vec<String> {
        use std::os::fd::AsRawFd;
        let listing = std::fs::read_dir(format!("/proc/self/fd/{}", self.fd.as_raw_fd()));
        let is_temporary = |entry: &str| {
            names.iter().any(|n| {
                entry
                    .strip_prefix('.')
                    .and_then(|e| e.strip_prefix(n.as_str()))
                    .and_then(|e| e.strip_prefix('.'))
                    .and_then(|e| e.strip_suffix(".tmp"))
                    .is_some_and(|hex| {
                        hex.len() == 16 && hex.bytes().all(|b| b.is_ascii_hexdigit())
                    })
            })
        };
        listing
            .into_iter()
            .flatten()
            .flatten()
            .filter_map(|e| e.file_name().into_string().ok())
            .filter(|e| is_temporary(e))
            .collect()
    }

    /// Writes `name` with `write` into a fresh file, then renames it over `name`.
    pub fn write_with(
        &self,
        name: &str,
        write: impl FnOnce(&mut std::io::BufWriter<std::fs::File>) -> std::io::Result<()>,
    ) -> Result<()> {
        let (file, tmp) = self.create_temp(name)?;
        let mut w = std::io::BufWriter::new(file);
        let written = write(&mut w)
            .and_then(|_| w.flush())
            .and_then(|_| w.get_ref().sync_all());
        if let Err(e) = written {
            let _ = rt::sys::unlink_at(self.fd.as_fd(), &tmp);
            return Err(self.err("writing", name)(e));
        }
        rt::sys::rename_at(self.fd.as_fd(), &tmp, name).map_err(self.err("writing", name))
    }

    /// A fresh file for `name` under a temporary name (O_CREAT | O_EXCL | O_NOFOLLOW): the file and that
    /// name; [`Self::write_with`] renames it into place.
    fn create_temp(&self, name: &str) -> Result<(std::fs::File, String)> {
        let nonce =
            rt::sys::random_u64().map_err(self.err("drawing a temporary name for", name))?;
        let tmp = format!(".{name}.{nonce:016x}.tmp");
        let f = rt::sys::create_new_at(self.fd.as_fd(), &tmp, 0o644)
            .map_err(self.err("creating", name))?;
        Ok((f, tmp))
    }

    /// A file written over the run under its final name (`events.jsonl` and `run.mcap`, so a supervisor
    /// that dies keeps them): created fresh (O_CREAT | O_EXCL | O_NOFOLLOW) after [`Self::clear_run_files`]
    /// removed an earlier run's.
    pub fn create_new(&self, name: &str) -> Result<std::fs::File> {
        rt::sys::create_new_at(self.fd.as_fd(), name, 0o644).map_err(self.err("creating", name))
    }

    /// Holds `bytes` of this directory's disk for the report's own files while the run lasts (an
    /// unnamed, allocated file: nothing to remove, even after a crash), so a recording that fills
    /// the disk cannot take the room the report needs. Dropping the [`Reserve`] gives it back.
    pub fn reserve(&self, bytes: u64) -> Result<Reserve> {
        let file = rt::sys::create_unnamed_at(self.fd.as_fd())
            .map_err(self.err("reserving space (O_TMPFILE) in", ""))?;
        rt::sys::allocate(&file, bytes).map_err(self.err("reserving space in", ""))?;
        Ok(Reserve { _file: file })
    }

    /// Keeps the file `name` under the second name `kept` as well (a hard link; never follows a
    /// symlink, never replaces an existing `kept`), so a file rewritten after it loses nothing.
    pub fn keep_as(&self, name: &str, kept: &str) -> Result<()> {
        rt::sys::link_at(self.fd.as_fd(), name, kept).map_err(self.err("keeping as", kept))
    }

    /// Writes `bytes` as `name`.
    pub fn write(&self, name: &str, bytes: &[u8]) -> Result<()> {
        self.write_with(name, |w| w.write_all(bytes))
    }
}

/// The fd of directory `path`, walked one component at a time (see [`ReportDir::open`]).
fn open_components(path: &Path) -> Result<OwnedFd> {
    use std::path::Component;
    let refused = |at: &Path, why: String| ReportError::Refused {
        path: at.display().to_string(),
        why: format!(
            "{why}: refused (a --report-dir whose every directory is owned by root or by this user, and writable by nobody else or sticky, is safe)"
        ),
    };
    // A relative path is walked from the root through the working directory (getcwd's path has no
    // symlink in it), so the working directory's own parents are checked too.
    let full = if path.is_relative() {
        std::env::current_dir()
            .map_err(ReportError::io(
                "reading the working directory for",
                path.display().to_string(),
            ))?
            .join(path)
    } else {
        path.to_path_buf()
    };
    let mut walked = PathBuf::new();
    let mut fd: Option<OwnedFd> = None;
    let comps: Vec<Component> = full.components().collect();
    if comps.is_empty() {
        return Err(refused(path, "is empty".into()));
    }
    let last = comps.len() - 1;
    for (i, c) in comps.into_iter().enumerate() {
        walked.push(c.as_os_str());
        let name = match c {
            Component::RootDir => std::ffi::OsStr::new("/"),
            Component::CurDir => std::ffi::OsStr::new("."),
            Component::ParentDir => std::ffi::OsStr::new(".."),
            Component::Normal(n) => n,
            Component::Prefix(_) => return Err(refused(&walked, "is not a Unix path".into())),
        };
        let dir = fd.as_ref().map(|f| f.as_fd());
        if matches!(c, Component::Normal(_)) {
            rt::sys::mkdir_at(dir, name, 0o755).map_err(ReportError::io(
                "creating report directory",
                walked.display().to_string(),
            ))?;
        }
        let next = rt::sys::open_dir_at_nofollow(dir, name).map_err(|e| {
            let link = e.raw_os_error() == Some(libc::ELOOP)
                || std::fs::symlink_metadata(&walked).is_ok_and(|m| m.file_type().is_symlink());
            refused(
                &walked,
                if link {
                    "is a symlink (never followed: it could send the report anywhere)".to_string()
                } else {
                    format!("cannot be opened as a directory: {e}")
                },
            )
        })?;
        let (uid, mode) = rt::sys::fd_owner_mode(next.as_fd()).map_err(ReportError::io(
            "reading the owner of",
            walked.display().to_string(),
        ))?;
        // The directory itself has the stricter check of `ReportDir::open`.
        // The one rule of who could write what is above (`robot_config::trust`): another user's
        // directory, even sticky (its owner removes anybody's entries), or one others may write
        // without the sticky bit.
        if let Some(why) =
            robot_config::trust::parent_writable_by_another(uid, mode).filter(|_| i < last)
        {
            return Err(refused(&walked, why.to_string()));
        }
        fd = Some(next);
    }
    fd.ok_or_else(|| refused(path, "is empty".into()))
}

/// Disk held for the report (see [`ReportDir::reserve`]); dropping it gives the room back.
pub struct Reserve {
    _file: std::fs::File,
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("report-dir-test-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_planted_symlink_is_replaced_never_written_through() {
        let d = scratch("plant");
        let victim = d.join("victim");
        std::fs::write(&victim, b"precious").unwrap();
        let rep = d.join("report");
        std::fs::create_dir(&rep).unwrap();
        std::os::unix::fs::symlink(&victim, rep.join("report.json")).unwrap();
        let r = ReportDir::open(&rep).unwrap();
        r.write("report.json", b"{}").unwrap();
        assert_eq!(std::fs::read(&victim).unwrap(), b"precious");
        let md = std::fs::symlink_metadata(rep.join("report.json")).unwrap();
        assert!(md.is_file());
        assert_eq!(std::fs::read(rep.join("report.json")).unwrap(), b"{}");
        // An old file of the run's is removed by name; the symlink's target stays.
        std::os::unix::fs::symlink(&victim, rep.join("last_cycles.csv")).unwrap();
        r.clear_run_files().unwrap();
        assert!(!rep.join("last_cycles.csv").exists());
        assert!(!rep.join("report.json").exists());
        assert_eq!(std::fs::read(&victim).unwrap(), b"precious");
        // What a supervisor that died left half-written is removed; anything else stays.
        for n in [
            ".run.mcap.0123456789abcdef.tmp",
            ".report.json.fedcba9876543210.tmp",
            ".mine.tmp",
        ] {
            std::fs::write(rep.join(n), b"x").unwrap();
        }
        r.clear_run_files().unwrap();
        assert!(!rep.join(".run.mcap.0123456789abcdef.tmp").exists());
        assert!(!rep.join(".report.json.fedcba9876543210.tmp").exists());
        assert!(rep.join(".mine.tmp").exists());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_symlinked_or_shared_directory_is_refused() {
        let d = scratch("refuse");
        let real = d.join("real");
        std::fs::create_dir(&real).unwrap();
        std::os::unix::fs::symlink(&real, d.join("link")).unwrap();
        let e = ReportDir::open(&d.join("link")).err().unwrap().to_string();
        assert!(e.contains("symlink"), "{e}");
        std::fs::set_permissions(&real, std::fs::Permissions::from_mode(0o777)).unwrap();
        let e = ReportDir::open(&real).err().unwrap().to_string();
        assert!(e.contains("writable by its group or by others"), "{e}");
        assert!(ReportDir::open(&d.join("new/nested")).is_ok());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_symlink_or_a_shared_directory_anywhere_in_the_path_is_refused_by_name() {
        let d = scratch("parents");
        let real = d.join("real");
        std::fs::create_dir(&real).unwrap();
        std::os::unix::fs::symlink(&real, d.join("linkparent")).unwrap();
        let e = ReportDir::open(&d.join("linkparent/report"))
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("linkparent") && e.contains("symlink"), "{e}");
        assert!(
            !real.join("report").exists(),
            "nothing was created through the symlink"
        );
        let shared = d.join("shared");
        std::fs::create_dir(&shared).unwrap();
        std::fs::set_permissions(&shared, std::fs::Permissions::from_mode(0o777)).unwrap();
        let e = ReportDir::open(&shared.join("a/report"))
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("shared") && e.contains("without the sticky bit"),
            "{e}"
        );
        assert!(!shared.join("a").exists());
        // A sticky shared directory (as /tmp) keeps each user to its own entries: accepted.
        std::fs::set_permissions(&shared, std::fs::Permissions::from_mode(0o1777)).unwrap();
        assert!(ReportDir::open(&shared.join("a/report")).is_ok());
        let _ = std::fs::remove_dir_all(&d);
    }
}
