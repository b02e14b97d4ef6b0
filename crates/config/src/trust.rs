//! Whom a path the stack runs or reads as root belongs to: the one rule, for the report directory,
//! the child binaries and their directory, and a `--config` file. A file or directory is trusted
//! when nobody but root and the user running could have written it or anything above it: every
//! directory on the way owned by root or by this user, and writable by nobody else unless it is
//! sticky (as `/tmp`: each user keeps to their own entries there); the end of the path owned by
//! root or by this user and writable by nobody else at all. That is OpenSSH's StrictModes, with one
//! thing added: the owner of a sticky directory may remove anybody's entries, so a sticky directory
//! of another user is not trusted either. A symlink is followed only when it is trusted the same
//! way (root's or this user's, in a trusted directory: nobody else can point it elsewhere), and its
//! target is checked from its own root; the caller then uses the resolved path, so what was
//! checked is what is run or read.

use std::os::unix::fs::MetadataExt as _;
use std::path::{Component, Path, PathBuf};

/// Symlinks followed on one path at most (the kernel's own limit is 40).
const MAX_LINKS: u32 = 40;

/// What the end of the path must be.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Expect {
    /// A regular file (a binary, a config).
    File,
    /// A directory (the binaries' directory).
    Dir,
}

/// Why a path is not trusted, naming the component at fault.
#[derive(Debug, thiserror::Error)]
#[error("{}: {why}", at.display())]
pub struct Untrusted {
    /// The component at fault (the symlink, the directory or the file).
    pub at: PathBuf,
    pub why: Why,
}

/// What is wrong with the component.
#[derive(Debug, thiserror::Error)]
pub enum Why {
    #[error("is owned by uid {uid}, another user (neither root nor this user, uid {me})")]
    OwnedByAnother { uid: u32, me: u32 },
    #[error("is writable by its group or by others (mode {mode:o})")]
    WritableByOthers { mode: u32 },
    #[error("is writable by its group or by others without the sticky bit (mode {mode:o})")]
    SharedNotSticky { mode: u32 },
    #[error("is a symlink owned by uid {uid}, another user: not followed")]
    ForeignSymlink { uid: u32 },
    #[error("goes through more than {MAX_LINKS} symlinks")]
    TooManyLinks,
    #[error("is not a regular file")]
    NotAFile,
    #[error("is not a directory")]
    NotADirectory,
    #[error("is not a Unix path")]
    NotUnix,
    #[error("{0}")]
    Io(#[source] std::io::Error),
}

/// The user the process runs as (its effective uid).
pub fn euid() -> u32 {
    rustix::process::geteuid().as_raw()
}

/// Why another user than this one (root is trusted) could change what is in a directory of `uid`
/// and `mode` on the way to a path, if one could: owned by another user (who can always chmod it),
/// or writable by its group or others without the sticky bit.
pub fn parent_writable_by_another(uid: u32, mode: u32) -> Option<Why> {
    let me = euid();
    if uid != me && uid != 0 {
        return Some(Why::OwnedByAnother { uid, me });
    }
    let sticky = mode & 0o1000 != 0;
    (!sticky && mode & 0o022 != 0).then_some(Why::SharedNotSticky {
        mode: mode & 0o7777,
    })
}

/// Why another user could change the file or directory at the end of a path of `uid` and `mode`, if
/// one could: owned by another user, or writable by its group or others (sticky or not).
pub fn end_writable_by_another(uid: u32, mode: u32) -> Option<Why> {
    let me = euid();
    if uid != me && uid != 0 {
        return Some(Why::OwnedByAnother { uid, me });
    }
    (mode & 0o022 != 0).then_some(Why::WritableByOthers {
        mode: mode & 0o7777,
    })
}

/// `path` resolved (every symlink followed, each one checked), once nobody but root and this user
/// could have written it or any directory above it; else the component at fault and why. A relative
/// path is taken from the working directory, whose own parents are checked too.
pub fn trusted_path(path: &Path, expect: Expect) -> Result<PathBuf, Untrusted> {
    let full = if path.is_relative() {
        let cwd = std::env::current_dir().map_err(|e| Untrusted {
            at: path.to_path_buf(),
            why: Why::Io(e),
        })?;
        cwd.join(path)
    } else {
        path.to_path_buf()
    };
    let mut links = 0;
    let resolved = walk(&full, &mut links)?;
    let md = lstat(&resolved)?;
    let fail = |why| {
        Err(Untrusted {
            at: resolved.clone(),
            why,
        })
    };
    match expect {
        Expect::File if !md.is_file() => return fail(Why::NotAFile),
        Expect::Dir if !md.is_dir() => return fail(Why::NotADirectory),
        _ => {}
    }
    match end_writable_by_another(md.uid(), md.mode()) {
        Some(why) => fail(why),
        None => Ok(resolved),
    }
}

fn lstat(p: &Path) -> Result<std::fs::Metadata, Untrusted> {
    std::fs::symlink_metadata(p).map_err(|e| Untrusted {
        at: p.to_path_buf(),
        why: Why::Io(e),
    })
}

/// The absolute `path` with every symlink resolved, each directory on the way checked as a parent
/// (the end is the caller's to check); `links` counts the symlinks followed.
fn walk(path: &Path, links: &mut u32) -> Result<PathBuf, Untrusted> {
    let mut at = PathBuf::from("/");
    check_parent(&at)?;
    let comps: Vec<Component> = path.components().collect();
    for c in comps {
        match c {
            Component::RootDir | Component::CurDir => {}
            Component::ParentDir => {
                at.pop();
            }
            Component::Prefix(_) => {
                return Err(Untrusted {
                    at: path.to_path_buf(),
                    why: Why::NotUnix,
                });
            }
            Component::Normal(name) => {
                // What is below `at` (already resolved) is changed only by those who can write `at`.
                check_parent(&at)?;
                let next = at.join(name);
                let md = lstat(&next)?;
                if md.file_type().is_symlink() {
                    let uid = md.uid();
                    if uid != euid() && uid != 0 {
                        return Err(Untrusted {
                            at: next,
                            why: Why::ForeignSymlink { uid },
                        });
                    }
                    *links += 1;
                    if *links > MAX_LINKS {
                        return Err(Untrusted {
                            at: next,
                            why: Why::TooManyLinks,
                        });
                    }
                    let target = std::fs::read_link(&next).map_err(|e| Untrusted {
                        at: next.clone(),
                        why: Why::Io(e),
                    })?;
                    at = walk(&at.join(target), links)?;
                } else {
                    at = next;
                }
            }
        }
    }
    Ok(at)
}

/// The directory `dir` (resolved, no symlink in it) as a parent: see [`parent_writable_by_another`].
fn check_parent(dir: &Path) -> Result<(), Untrusted> {
    let md = lstat(dir)?;
    if !md.is_dir() {
        return Err(Untrusted {
            at: dir.to_path_buf(),
            why: Why::NotADirectory,
        });
    }
    match parent_writable_by_another(md.uid(), md.mode()) {
        Some(why) => Err(Untrusted {
            at: dir.to_path_buf(),
            why,
        }),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt as _;

    fn scratch(tag: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("robot-stack-trust-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn chmod(p: &Path, mode: u32) {
        std::fs::set_permissions(p, std::fs::Permissions::from_mode(mode)).unwrap();
    }

    #[test]
    fn the_users_own_file_in_its_own_directories_is_trusted_and_resolved() {
        let d = scratch("own");
        let f = d.join("plant-proc");
        std::fs::write(&f, b"x").unwrap();
        chmod(&f, 0o755);
        assert_eq!(trusted_path(&f, Expect::File).unwrap(), f);
        // A symlink of this user, in a directory of this user, is followed: the target is returned.
        std::os::unix::fs::symlink(&f, d.join("link")).unwrap();
        assert_eq!(trusted_path(&d.join("link"), Expect::File).unwrap(), f);
        assert_eq!(trusted_path(&d, Expect::Dir).unwrap(), d);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_file_or_directory_others_can_write_is_refused_naming_it() {
        let d = scratch("shared");
        let f = d.join("config.toml");
        std::fs::write(&f, b"x").unwrap();
        chmod(&f, 0o666);
        let e = trusted_path(&f, Expect::File).unwrap_err();
        assert_eq!(e.at, f);
        assert!(
            matches!(e.why, Why::WritableByOthers { mode: 0o666 }),
            "{e}"
        );
        chmod(&f, 0o644);
        // A directory others can write, on the way: whoever can write it can swap the file.
        let open = d.join("open");
        std::fs::create_dir(&open).unwrap();
        std::fs::write(open.join("c.toml"), b"x").unwrap();
        chmod(&open, 0o777);
        let e = trusted_path(&open.join("c.toml"), Expect::File).unwrap_err();
        assert_eq!(e.at, open);
        assert!(e.to_string().contains("without the sticky bit"), "{e}");
        // Sticky (as /tmp), and this user's: each user keeps to their own entries there.
        chmod(&open, 0o1777);
        assert!(trusted_path(&open.join("c.toml"), Expect::File).is_ok());
        // The end of the path may not be shared at all, sticky or not.
        let e = trusted_path(&open, Expect::Dir).unwrap_err();
        assert!(matches!(e.why, Why::WritableByOthers { .. }), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn the_wrong_kind_and_a_missing_file_are_errors() {
        let d = scratch("kind");
        assert!(matches!(
            trusted_path(&d, Expect::File).unwrap_err().why,
            Why::NotAFile
        ));
        let e = trusted_path(&d.join("missing"), Expect::File).unwrap_err();
        assert!(matches!(e.why, Why::Io(_)), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_symlink_loop_ends() {
        let d = scratch("loop");
        std::os::unix::fs::symlink(d.join("b"), d.join("a")).unwrap();
        std::os::unix::fs::symlink(d.join("a"), d.join("b")).unwrap();
        let e = trusted_path(&d.join("a"), Expect::File).unwrap_err();
        assert!(matches!(e.why, Why::TooManyLinks), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn only_root_and_this_user_own_what_is_trusted() {
        let me = euid();
        assert!(parent_writable_by_another(me, 0o755).is_none());
        assert!(parent_writable_by_another(0, 0o1777).is_none());
        let other = if me == 4242 { 4243 } else { 4242 };
        // Another user's directory, even read-only or sticky: its owner can chmod it, and the owner
        // of a sticky directory removes anybody's entries.
        for mode in [0o555, 0o755, 0o1777] {
            assert!(matches!(
                parent_writable_by_another(other, mode),
                Some(Why::OwnedByAnother { .. })
            ));
            assert!(end_writable_by_another(other, mode).is_some());
        }
        assert!(end_writable_by_another(me, 0o620).is_some());
        assert!(end_writable_by_another(me, 0o755).is_none());
    }
}
