//! The report directory, opened once before anything starts and written through its fd only: no
//! file the supervisor writes there follows a symlink or opens a file that exists. Each file is
//! created under a fresh name (O_CREAT | O_EXCL | O_NOFOLLOW) and renamed into place, so a planted
//! `report.json -> /etc/shadow` is replaced, never written through, and a directory swapped for a
//! symlink after the check is never entered.

use std::io::Write as _;
use std::os::fd::{AsFd, OwnedFd};
use std::path::{Path, PathBuf};

use super::ReportError;
use crate::monitor::metrics::Metric;

type Result<T> = std::result::Result<T, ReportError>;

/// An open report directory of this user, writable by nobody else.
pub struct ReportDir {
    path: PathBuf,
    fd: OwnedFd,
}

impl ReportDir {
    /// Creates `path` (and its parents) if it is missing (mode 0755), then opens it without following
    /// a symlink. It is refused when it is a symlink, not a directory, owned by another user, or
    /// writable by its group or by others: anybody who can write there could replace what the run
    /// writes.
    pub fn open(path: &Path) -> Result<ReportDir> {
        use std::os::unix::fs::DirBuilderExt;
        let creating = || ReportError::io("creating report directory", path.display().to_string());
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(creating())?;
        }
        match std::fs::DirBuilder::new().mode(0o755).create(path) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
            Err(e) => return Err(creating()(e)),
        }
        let refused = |why: String| ReportError::Refused {
            path: path.display().to_string(),
            why,
        };
        let fd = rt::sys::open_dir_nofollow(path).map_err(|e| {
            refused(
                if std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_symlink()) {
                    "is a symlink (refused: it could send the report anywhere)".to_string()
                } else {
                    format!("cannot be opened as a directory: {e}")
                },
            )
        })?;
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
            "latency.png".to_string(),
            "events.jsonl".to_string(),
        ];
        for m in Metric::ALL {
            names.push(format!("{}.hlog", m.name()));
            names.push(format!("{}.hgrm", m.name()));
        }
        for n in names {
            rt::sys::unlink_at(self.fd.as_fd(), &n).map_err(self.err("removing the old", &n))?;
        }
        Ok(())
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
    /// name; [`Self::write_with`] renames it into place, or (for a file written over time, the
    /// recorder's) [`Self::committer`] renames it into place.
    pub fn create_temp(&self, name: &str) -> Result<(std::fs::File, String)> {
        let nonce =
            rt::sys::random_u64().map_err(self.err("drawing a temporary name for", name))?;
        let tmp = format!(".{name}.{nonce:016x}.tmp");
        let f = rt::sys::create_new_at(self.fd.as_fd(), &tmp, 0o644)
            .map_err(self.err("creating", name))?;
        Ok((f, tmp))
    }

    /// What renames the temporary file `tmp` to `name` in this directory, for another thread.
    pub fn committer(&self, name: &str, tmp: String) -> impl FnOnce() -> Result<()> + Send + use<> {
        let fd = self.fd.try_clone();
        let (name, path) = (name.to_string(), self.path.join(name));
        move || {
            let fd = fd.map_err(ReportError::io(
                "duplicating the fd of",
                path.display().to_string(),
            ))?;
            rt::sys::rename_at(fd.as_fd(), &tmp, &name)
                .map_err(ReportError::io("writing", path.display().to_string()))
        }
    }

    /// A file written over the run under its final name (`events.jsonl`, so a supervisor that dies
    /// keeps it): created fresh (O_CREAT | O_EXCL | O_NOFOLLOW) after [`Self::clear_run_files`]
    /// removed an earlier run's.
    pub fn create_new(&self, name: &str) -> Result<std::fs::File> {
        rt::sys::create_new_at(self.fd.as_fd(), name, 0o644).map_err(self.err("creating", name))
    }

    /// Writes `bytes` as `name`.
    pub fn write(&self, name: &str, bytes: &[u8]) -> Result<()> {
        self.write_with(name, |w| w.write_all(bytes))
    }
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
}
