//! The run's iceoryx2 set-up, in one place: configuration (prefix, private root directory), node
//! creation, and the settings of every service (all openers must agree on them).

use std::fmt::Debug;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};
use ipc_types::RunPrefix;

/// Largest subscriber buffer of any service (the estimator drains 10 states per period; the
/// supervisor drains every state and command at 1 kHz with slack for a stalled monitor).
pub const MAX_SUBSCRIBER_BUFFER: usize = 256;

/// The iceoryx2 file-name prefix of a run: the run's prefix and a dot, so that run `a` never matches
/// the files of run `ab`.
pub fn shm_prefix(prefix: &RunPrefix) -> String {
    format!("{prefix}.")
}

/// iceoryx2 configuration of one run: its prefix, its root directory.
pub fn ipc_config(prefix: &RunPrefix, root: &Path) -> Result<Config> {
    // iceoryx2's own warnings (e.g. "no config file loaded": we configure it here) are noise.
    set_log_level(LogLevel::Error);
    let mut c = Config::global_config().clone();
    c.global.prefix = FileName::new(shm_prefix(prefix).as_bytes())
        .map_err(|e| anyhow!("prefix '{prefix}' is not a valid iceoryx2 file name: {e:?}"))?;
    let mut root_s = root.display().to_string();
    if !root_s.ends_with('/') {
        root_s.push('/');
    }
    // iceoryx2's event sockets: <root><prefix>.<30 digits>.event
    let socket_len = root_s.len() + shm_prefix(prefix).len() + 36;
    if socket_len > 107 {
        bail!(
            "the run directory {root_s} with prefix '{prefix}' makes unix socket paths of {socket_len} bytes \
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
    node.service_builder(
        &name
            .try_into()
            .map_err(|e| anyhow!("service name '{name}': {e:?}"))?,
    )
    .publish_subscribe::<T>()
    .max_publishers(2)
    .max_subscribers(8)
    .history_size(1)
    .subscriber_max_buffer_size(MAX_SUBSCRIBER_BUFFER)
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

/// The directory holding every run's iceoryx2 files for this user: `<tmp>/robot-stack-<uid>`,
/// mode 0700, owned by the user. When that path is taken by somebody else (or is not a private
/// directory), a fresh private directory is made instead: nobody can block a run by creating it first.
pub fn private_root() -> Result<PathBuf> {
    private_root_in(&std::env::temp_dir())
}

/// [`private_root`] under `base`.
pub fn private_root_in(base: &Path) -> Result<PathBuf> {
    let uid = crate::sys::uid();
    let stable = base.join(format!("robot-stack-{uid}"));
    match std::fs::DirBuilder::new().mode(0o700).create(&stable) {
        Ok(()) => return Ok(stable),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(e).with_context(|| format!("creating {}", stable.display())),
    }
    let md = std::fs::symlink_metadata(&stable)?;
    if md.is_dir() && md.uid() == uid && md.permissions().mode() & 0o077 == 0 {
        return Ok(stable);
    }
    eprintln!(
        "supervisor: warning: {} exists but is not a private directory of uid {uid}; using a fresh one",
        stable.display()
    );
    for i in 0..100u32 {
        let p = base.join(format!("robot-stack-{uid}-{}-{i}", std::process::id()));
        match std::fs::DirBuilder::new().mode(0o700).create(&p) {
            Ok(()) => return Ok(p),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e).with_context(|| format!("creating {}", p.display())),
        }
    }
    bail!("cannot create a private directory under {}", base.display())
}

/// Removes every shared-memory file of `prefix` owned by this user and the run's root entries.
/// Only call with nothing of that prefix running.
pub fn remove_run_files(prefix: &RunPrefix, root: &Path) -> usize {
    let uid = crate::sys::uid();
    let mut n = 0;
    if let Ok(rd) = std::fs::read_dir("/dev/shm") {
        for e in rd.flatten() {
            let name = e.file_name();
            let name = name.to_string_lossy();
            if name.starts_with(&shm_prefix(prefix))
                && e.metadata().map(|m| m.uid() == uid).unwrap_or(false)
                && std::fs::remove_file(e.path()).is_ok()
            {
                n += 1;
            }
        }
    }
    if root.exists() && std::fs::remove_dir_all(root).is_ok() {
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
        let md = std::fs::symlink_metadata(&r).unwrap();
        assert!(md.is_dir());
        assert_eq!(md.permissions().mode() & 0o777, 0o700);
        // Asking again gives the same directory.
        assert_eq!(private_root_in(&b).unwrap(), r);
        let _ = std::fs::remove_dir_all(&b);
    }

    #[test]
    fn a_path_taken_first_by_somebody_else_never_blocks_a_run() {
        let uid = crate::sys::uid();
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
            assert_ne!(r, stable, "{how}");
            let md = std::fs::symlink_metadata(&r).unwrap();
            assert!(
                md.is_dir() && md.permissions().mode() & 0o777 == 0o700,
                "{how}"
            );
            let _ = std::fs::remove_dir_all(&b);
        }
    }
}
