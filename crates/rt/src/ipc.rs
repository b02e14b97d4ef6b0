//! The run's iceoryx2 set-up, in one place: configuration (prefix, private root directory), node
//! creation, and the settings of every service (all openers must agree on them).

use std::fmt::Debug;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};
use ipc_types::RunId;

/// Largest subscriber buffer of the small services (heartbeats, the supervisor's word, profiles).
pub const MAX_SUBSCRIBER_BUFFER: usize = 256;

/// How much of the plant's telemetry (states, commands) a reader may fall behind by before it loses
/// any, ns: the supervisor's slack for a stalled monitor, whatever the period.
pub const TELEMETRY_SLACK_NS: u64 = 256_000_000;

/// The subscriber buffer of the states and commands services at plant period `period_ns`:
/// [`TELEMETRY_SLACK_NS`] of periods (256 at 1 kHz, 2560 at 10 kHz), at most 4096. Every opener of
/// those services passes the same value (iceoryx2 requires them to agree); it follows from the config.
pub fn telemetry_buffer(period_ns: u64) -> usize {
    ((TELEMETRY_SLACK_NS / period_ns.max(1)) as usize).clamp(MAX_SUBSCRIBER_BUFFER, 4096)
}

/// Where POSIX shared memory lives (iceoryx2's data segments and management files).
pub const SHM_DIR: &str = "/dev/shm";

/// iceoryx2 configuration of one run: its prefix, its root directory.
pub fn ipc_config(run: &RunId, root: &Path) -> Result<Config> {
    // iceoryx2's own warnings (e.g. "no config file loaded": we configure it here) are noise.
    set_log_level(LogLevel::Error);
    let mut c = Config::global_config().clone();
    c.global.prefix = FileName::new(run.file_prefix().as_bytes())
        .map_err(|e| anyhow!("run id '{run}' is not a valid iceoryx2 file name: {e:?}"))?;
    let mut root_s = root.display().to_string();
    if !root_s.ends_with('/') {
        root_s.push('/');
    }
    // iceoryx2's event sockets: <root><prefix>.<30 digits>.event
    let socket_len = root_s.len() + run.file_prefix().len() + 36;
    if socket_len > 107 {
        bail!(
            "the run directory {root_s} with run id '{run}' makes unix socket paths of {socket_len} bytes \
             (at most 107): use a shorter --prefix or a shorter TMPDIR"
        );
    }
    let p = iceoryx2::prelude::Path::new(root_s.as_bytes())
        .map_err(|e| anyhow!("root '{root_s}' is not a valid iceoryx2 path: {e:?}"))?;
    c.global.set_root_path(&p);
    Ok(c)
}

/// A node of the run, named `name`, with iceoryx2's own signal handling off (we handle signals).
pub fn create_node(config: &Config, name: &str) -> Result<Node<ipc::Service>> {
    let node_name = NodeName::new(name).map_err(|e| anyhow!("node name '{name}': {e:?}"))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| anyhow!("cannot create iceoryx2 node '{name}': {e:?}"))
}

/// A publish-subscribe service of the run. Safe overflow stays on: newest wins, and a dead reader
/// never stalls a writer.
pub fn pubsub<T: ZeroCopySend + Debug + Copy + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<publish_subscribe::PortFactory<ipc::Service, T, ()>> {
    pubsub_sized(node, name, MAX_SUBSCRIBER_BUFFER)
}

/// [`pubsub`] whose subscribers may buffer up to `max_buffer` samples (the telemetry services:
/// [`telemetry_buffer`]).
pub fn pubsub_sized<T: ZeroCopySend + Debug + Copy + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
    max_buffer: usize,
) -> Result<publish_subscribe::PortFactory<ipc::Service, T, ()>> {
    node.service_builder(
        &name
            .try_into()
            .map_err(|e| anyhow!("service name '{name}': {e:?}"))?,
    )
    .publish_subscribe::<T>()
    .max_publishers(2)
    .max_subscribers(8)
    .history_size(1)
    .subscriber_max_buffer_size(max_buffer)
    .subscriber_max_borrowed_samples(2)
    .enable_safe_overflow(true)
    .open_or_create()
    .map_err(|e| anyhow!("cannot open service '{name}': {e:?}"))
}

/// An event service of the run (the plant's state notification).
pub fn event_service(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<event::PortFactory<ipc::Service>> {
    node.service_builder(
        &name
            .try_into()
            .map_err(|e| anyhow!("service name '{name}': {e:?}"))?,
    )
    .event()
    .max_notifiers(2)
    .max_listeners(4)
    .open_or_create()
    .map_err(|e| anyhow!("cannot open event service '{name}': {e:?}"))
}

/// The directory holding the private directories of this user's runs: `<tmp>/robot-stack-<uid>`,
/// mode 0700, owned by the user. When that path is taken by somebody else (or is not a private
/// directory), a fresh private directory with an unpredictable name is made instead, and removed
/// when the run ends (`PrivateRoot::fallback`): nobody can block a run by creating a path first.
pub struct PrivateRoot {
    pub path: PathBuf,
    /// A one-run directory of its own (remove it when the run ends).
    pub fallback: bool,
}

impl PrivateRoot {
    /// Removes a fallback root (and whatever is left in it); the shared one stays.
    pub fn remove_if_fallback(&self) {
        if self.fallback {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}

/// [`PrivateRoot`] under the system's temporary directory.
pub fn private_root() -> Result<PrivateRoot> {
    private_root_in(&std::env::temp_dir())
}

/// Whether `md` is a private directory of this user (not a symlink, mode 0700 or narrower).
fn is_private_dir(md: &std::fs::Metadata) -> bool {
    md.is_dir() && md.uid() == crate::sys::euid() && md.permissions().mode() & 0o077 == 0
}

/// [`private_root`] under `base`.
pub fn private_root_in(base: &Path) -> Result<PrivateRoot> {
    let uid = crate::sys::euid();
    let stable = base.join(format!("robot-stack-{uid}"));
    match std::fs::DirBuilder::new().mode(0o700).create(&stable) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(e).with_context(|| format!("creating {}", stable.display())),
    }
    if std::fs::symlink_metadata(&stable).is_ok_and(|md| is_private_dir(&md)) {
        return Ok(PrivateRoot {
            path: stable,
            fallback: false,
        });
    }
    crate::say!(
        "supervisor: warning: {} exists but is not a private directory of uid {uid}; using a fresh one",
        stable.display()
    );
    for _ in 0..16 {
        let p = base.join(format!(
            "robot-stack-{uid}-{:08x}",
            crate::sys::random_u64().context("random name")? as u32
        ));
        match std::fs::DirBuilder::new().mode(0o700).create(&p) {
            Ok(()) => {
                return Ok(PrivateRoot {
                    path: p,
                    fallback: true,
                });
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e).with_context(|| format!("creating {}", p.display())),
        }
    }
    bail!("cannot create a private directory under {}", base.display())
}

/// The shared-memory files of `run`: (path, owner uid).
pub fn run_files(run: &RunId) -> Vec<(PathBuf, u32)> {
    let Ok(rd) = std::fs::read_dir(SHM_DIR) else {
        return Vec::new();
    };
    rd.flatten()
        .filter(|e| run.owns_file(&e.file_name().to_string_lossy()))
        .filter_map(|e| Some((e.path(), std::fs::symlink_metadata(e.path()).ok()?.uid())))
        .collect()
}

/// Before a run's first node: no shared-memory file of `run` exists. A run id is fresh and random,
/// so any file there was planted; it is never opened, and the error names it and its owner.
pub fn check_fresh(run: &RunId) -> Result<()> {
    if let Some((path, uid)) = run_files(run).into_iter().next() {
        bail!(
            "{} exists before the run created it (owner uid {uid}); refusing to open it",
            path.display()
        );
    }
    Ok(())
}

/// iceoryx2 0.10 creates its global management segment (`<prefix>.<hash>_node.<version>.global_mgmt`)
/// readable and writable by everybody (mode 0666, hard-coded). Right after the run's first node
/// exists, every file of the run is restricted to its owner (0600): the processes of a run share one
/// user. Returns how many files were changed.
pub fn restrict_run_files(run: &RunId) -> Result<usize> {
    let mut n = 0;
    for (path, uid) in run_files(run) {
        if uid != crate::sys::euid() {
            bail!(
                "{} is owned by uid {uid}, not by this run; refusing to use it",
                path.display()
            );
        }
        let mode = std::fs::symlink_metadata(&path)?.permissions().mode();
        if mode & 0o077 != 0 {
            crate::sys::restrict_mode_nofollow(&path, 0o600)
                .with_context(|| format!("restricting {}", path.display()))?;
            n += 1;
        }
    }
    Ok(n)
}

/// Removes every shared-memory file of `run` owned by this user and the run's directory.
/// Only call with nothing of the run running.
pub fn remove_run_files(run: &RunId, root: &Path) -> usize {
    let uid = crate::sys::euid();
    let mut n = 0;
    for (path, owner) in run_files(run) {
        if owner == uid && std::fs::remove_file(path).is_ok() {
            n += 1;
        }
    }
    if std::fs::symlink_metadata(root).is_ok_and(|m| m.is_dir())
        && std::fs::remove_dir_all(root).is_ok()
    {
        n += 1;
    }
    n
}

/// Publishes a copy of `msg` (newest wins on overflow); false when it could not be sent.
/// Allocations inside iceoryx2 are counted apart (see [`crate::alloc_count`]).
pub fn send<T: ZeroCopySend + Debug + Copy + 'static>(
    publisher: &iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>,
    msg: T,
) -> bool {
    crate::alloc_count::ipc_scope(|| publisher.send_copy(msg).is_ok())
}

/// The next message of a subscriber, copied out; `None` when there is none (or on a receive error).
pub fn receive<T: ZeroCopySend + Debug + Copy + 'static>(
    subscriber: &iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>,
) -> Option<T> {
    crate::alloc_count::ipc_scope(|| match subscriber.receive() {
        Ok(Some(s)) => Some(*s.payload()),
        _ => None,
    })
}

#[cfg(test)]
mod tests {

    #[test]
    fn the_telemetry_buffer_holds_256_ms_of_periods() {
        assert_eq!(telemetry_buffer(1_000_000), 256);
        assert_eq!(telemetry_buffer(100_000), 2560);
        assert_eq!(telemetry_buffer(10_000), 4096);
        assert_eq!(telemetry_buffer(100_000_000), MAX_SUBSCRIBER_BUFFER);
    }
    use super::*;

    fn base(tag: &str) -> PathBuf {
        let b = std::env::temp_dir().join(format!("rt-root-test-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&b);
        std::fs::create_dir_all(&b).unwrap();
        b
    }

    #[test]
    fn the_root_is_a_private_directory_of_this_user() {
        let b = base("plain");
        let r = private_root_in(&b).unwrap();
        assert!(!r.fallback);
        let md = std::fs::symlink_metadata(&r.path).unwrap();
        assert!(md.is_dir());
        assert_eq!(md.permissions().mode() & 0o777, 0o700);
        // Asking again gives the same directory.
        assert_eq!(private_root_in(&b).unwrap().path, r.path);
        let _ = std::fs::remove_dir_all(&b);
    }

    #[test]
    fn a_file_at_a_fresh_runs_names_is_refused_naming_it_and_its_owner() {
        let run = RunId::new(
            ipc_types::RunPrefix::new("rt_fresh").unwrap(),
            std::process::id(),
        );
        check_fresh(&run).unwrap();
        let planted = Path::new(SHM_DIR).join(format!("{}planted", run.file_prefix()));
        std::fs::write(&planted, b"").unwrap();
        let e = check_fresh(&run).unwrap_err().to_string();
        let _ = std::fs::remove_file(&planted);
        assert!(e.contains(&planted.display().to_string()), "{e}");
        assert!(
            e.contains(&format!("owner uid {}", crate::sys::euid())),
            "{e}"
        );
    }

    #[test]
    fn a_path_taken_first_by_somebody_else_never_blocks_a_run() {
        let uid = crate::sys::euid();
        for how in ["world-writable", "symlink", "file"] {
            let b = base(how);
            let stable = b.join(format!("robot-stack-{uid}"));
            match how {
                "world-writable" => {
                    std::fs::create_dir(&stable).unwrap();
                    std::fs::set_permissions(&stable, std::fs::Permissions::from_mode(0o777))
                        .unwrap();
                }
                "symlink" => std::os::unix::fs::symlink("/", &stable).unwrap(),
                _ => std::fs::write(&stable, b"x").unwrap(),
            }
            let r = private_root_in(&b).unwrap();
            assert_ne!(r.path, stable, "{how}");
            assert!(r.fallback, "{how}");
            let md = std::fs::symlink_metadata(&r.path).unwrap();
            assert!(
                md.is_dir() && md.permissions().mode() & 0o777 == 0o700,
                "{how}"
            );
            // Two runs never get the same fallback, and it can be removed.
            let r2 = private_root_in(&b).unwrap();
            assert_ne!(r2.path, r.path, "{how}");
            r.remove_if_fallback();
            assert!(!r.path.exists(), "{how}");
            let _ = std::fs::remove_dir_all(&b);
        }
    }
}
