//! Reading a file a user named (a config, a report, a histogram) as hostile input: never through a
//! symlink, never blocking on a FIFO or a device, never more than a size limit. The stack runs as
//! root, so whatever path reaches it may have been planted by another local user.

use std::io::Read as _;
use std::os::unix::fs::OpenOptionsExt as _;
use std::path::Path;

/// The largest config file read, bytes (every field of a config is a few kB).
pub const CONFIG_LIMIT: u64 = 1 << 20;
/// The largest report or histogram file read, bytes (a 40 s run's report.json is under 1 MB).
pub const REPORT_LIMIT: u64 = 64 << 20;

fn refused(why: String) -> std::io::Error {
    std::io::Error::new(std::io::ErrorKind::InvalidInput, why)
}

/// The largest recording read (`supervisor top --from`), bytes: a 40 s run at 10 kHz.
pub const RECORDING_LIMIT: u64 = 1 << 30;

/// The text of the regular file at `path`, at most `limit` bytes. A symlink at the last component, a
/// FIFO, a device, a directory, a larger file and text that is not UTF-8 are errors that say so.
pub fn read_text(path: &Path, limit: u64) -> std::io::Result<String> {
    String::from_utf8(read_bytes(path, limit)?)
        .map_err(|_| std::io::Error::new(std::io::ErrorKind::InvalidData, "is not UTF-8 text"))
}

/// The bytes of the regular file at `path`, at most `limit`, refused as [`read_text`] refuses.
pub fn read_bytes(path: &Path, limit: u64) -> std::io::Result<Vec<u8>> {
    let file = open_file(path, limit)?;
    let mut bytes = Vec::new();
    file.take(limit + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(refused(format!("grew past the {limit} bytes read at most")));
    }
    Ok(bytes)
}

/// The regular file at `path`, opened to be read (streamed) by its caller, refused as
/// [`read_text`] refuses: a symlink at its end, a FIFO, a device, a directory, more than `limit`
/// bytes. The caller reads at most `limit` of it.
pub fn open_file(path: &Path, limit: u64) -> std::io::Result<std::fs::File> {
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK | libc::O_CLOEXEC)
        .open(path)
        .map_err(|e| match e.raw_os_error() {
            Some(libc::ELOOP) => refused("is a symlink (refused: it is not followed)".into()),
            _ => e,
        })?;
    let meta = file.metadata()?;
    if !meta.is_file() {
        return Err(refused(
            "is not a regular file (a FIFO, a device or a directory is refused)".into(),
        ));
    }
    if meta.len() > limit {
        return Err(refused(format!(
            "is {} bytes, more than the {limit} read at most",
            meta.len()
        )));
    }
    Ok(file)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    fn scratch(tag: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!(
            "robot-stack-untrusted-{tag}-{}",
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_regular_file_is_read_and_everything_else_is_refused_at_once() {
        let d = scratch("kinds");
        let ok = d.join("ok.toml");
        std::fs::write(&ok, "preset = \"paper\"\n").unwrap();
        assert_eq!(
            read_text(&ok, CONFIG_LIMIT).unwrap(),
            "preset = \"paper\"\n"
        );

        let link = d.join("link.toml");
        std::os::unix::fs::symlink(&ok, &link).unwrap();
        let fifo = d.join("fifo.toml");
        let made = std::process::Command::new("mkfifo").arg(&fifo).status();
        assert!(made.unwrap().success());
        let big = d.join("big.toml");
        std::fs::File::create(&big)
            .unwrap()
            .set_len(1 << 30)
            .unwrap();
        let cases: [(&Path, &str); 5] = [
            (&link, "symlink"),
            (&fifo, "not a regular file"),
            (Path::new("/dev/zero"), "not a regular file"),
            (&d, "not a regular file"),
            (&big, "more than the 1048576"),
        ];
        for (path, why) in cases {
            let t0 = Instant::now();
            let e = read_text(path, CONFIG_LIMIT).unwrap_err().to_string();
            assert!(e.contains(why), "{}: {e}", path.display());
            assert!(t0.elapsed() < Duration::from_secs(1), "{}", path.display());
        }
        let _ = std::fs::remove_dir_all(&d);
    }
}
