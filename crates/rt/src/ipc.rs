//! The run's iceoryx2 set-up, in one place: configuration (prefix, private root directory), node
//! creation, and the settings of every service (all openers must agree on them).

use std::fmt::Debug;
use std::os::fd::AsFd as _;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};
use ipc_types::RunId;

/// What failed in setting up the run's iceoryx2 resources, with iceoryx2's own cause.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    #[error("run id '{run}' cannot be iceoryx2's prefix: {cause}")]
    Prefix {
        run: String,
        #[source]
        cause: Cause,
    },
    #[error(
        "the run directory {root} with run id '{run}' makes unix socket paths of {len} bytes (at \
         most 107): use a shorter --prefix or a shorter TMPDIR"
    )]
    PathTooLong {
        root: String,
        run: String,
        len: usize,
    },
    #[error("'{root}' cannot be iceoryx2's root path: {cause}")]
    Root {
        root: String,
        #[source]
        cause: Cause,
    },
    #[error("cannot create iceoryx2 node '{name}': {cause}")]
    Node {
        name: String,
        #[source]
        cause: Cause,
    },
    #[error("cannot open service '{service}': {cause}")]
    Service {
        service: String,
        #[source]
        cause: Cause,
    },
    #[error("cannot create the {port} of service '{service}': {cause}")]
    Port {
        port: &'static str,
        service: String,
        #[source]
        cause: Cause,
    },
    #[error("{what} {path}: {cause}")]
    File {
        what: &'static str,
        path: String,
        cause: std::io::Error,
    },
    #[error("{path} exists before the run created it (owner uid {uid}); refusing to open it")]
    Planted { path: String, uid: u32 },
    #[error("{path} is owned by uid {uid}, not by this run; refusing to use it")]
    NotOurs { path: String, uid: u32 },
    #[error("cannot create a private directory under {0}")]
    NoPrivateDir(String),
}

type Result<T, E = IpcError> = std::result::Result<T, E>;

/// The run's ports, by what they carry.
pub type Pub<T> = Publisher<ipc::Service, T, ()>;
pub type Sub<T> = Subscriber<ipc::Service, T, ()>;
pub type EventNotifier = Notifier<ipc::Service>;
pub type EventListener = Listener<ipc::Service>;

/// What kind of port was opened (the process table's [`Port`](robot_config::processes::Port)
/// without its service).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PortKind {
    Publisher,
    Subscriber,
    Notifier,
    Listener,
}

/// The ports this process opened, with their service names: a child is held to its row of the
/// process table with them once it opened its ports ([`crate::task::run`]). Touched only when a port
/// is opened, never in a loop; at most [`OPENED_MAX`] are kept (the supervisor logs its own once
/// and never reads them).
static OPENED: std::sync::Mutex<Vec<(PortKind, String)>> = std::sync::Mutex::new(Vec::new());
const OPENED_MAX: usize = 64;

fn log_port(kind: PortKind, name: &str) {
    if let Ok(mut v) = OPENED.lock()
        && v.len() < OPENED_MAX
    {
        v.push((kind, name.to_string()));
    }
}

/// The ports opened so far by this process: (kind, service name).
pub fn opened_ports() -> Vec<(PortKind, String)> {
    OPENED.lock().map(|v| v.clone()).unwrap_or_default()
}

/// iceoryx2's own error, kept typed as the source of ours.
pub type Cause = Box<dyn std::error::Error + Send + Sync>;

fn cause(e: impl std::error::Error + Send + Sync + 'static) -> Cause {
    Box::new(e)
}

/// Largest subscriber buffer of the small services (heartbeats, the supervisor's word, profiles).
pub const MAX_SUBSCRIBER_BUFFER: usize = 256;

/// The most samples a subscriber of the supervisor's JSON services (status, events: 16 KiB each)
/// may buffer: the publisher's shared memory holds every subscriber's buffer, and the supervisor's
/// memory is locked.
pub const JSON_BUFFER: usize = 16;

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
    // iceoryx2's own warnings (e.g. "no config file loaded": we configure it here) are noise,
    // shown from -vv (trace) on.
    set_log_level(match crate::verbosity::level() {
        crate::verbosity::Level::Trace => LogLevel::Warn,
        _ => LogLevel::Error,
    });
    let mut c = Config::global_config().clone();
    c.global.prefix =
        FileName::new(run.file_prefix().as_bytes()).map_err(|e| IpcError::Prefix {
            run: run.to_string(),
            cause: cause(e),
        })?;
    let mut root_s = root.display().to_string();
    if !root_s.ends_with('/') {
        root_s.push('/');
    }
    // iceoryx2's event sockets: <root><prefix>.<30 digits>.event
    let socket_len = root_s.len() + run.file_prefix().len() + 36;
    if socket_len > 107 {
        return Err(IpcError::PathTooLong {
            root: root_s,
            run: run.to_string(),
            len: socket_len,
        });
    }
    let p = iceoryx2::prelude::Path::new(root_s.as_bytes()).map_err(|e| IpcError::Root {
        root: root_s.clone(),
        cause: cause(e),
    })?;
    c.global.set_root_path(&p);
    Ok(c)
}

/// A node of the run, named `name`, with iceoryx2's own signal handling off (we handle signals).
pub fn create_node(config: &Config, name: &str) -> Result<Node<ipc::Service>> {
    fn err(name: &str) -> impl FnOnce(Cause) -> IpcError {
        move |cause| IpcError::Node {
            name: name.to_string(),
            cause,
        }
    }
    let node_name = NodeName::new(name).map_err(|e| err(name)(cause(e)))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| err(name)(cause(e)))
}

fn service_name(name: &str) -> Result<ServiceName> {
    name.try_into().map_err(|e| IpcError::Service {
        service: name.to_string(),
        cause: cause(e),
    })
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
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<T>()
        .max_publishers(2)
        .max_subscribers(8)
        .history_size(1)
        .subscriber_max_buffer_size(max_buffer)
        .subscriber_max_borrowed_samples(2)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| IpcError::Service {
            service: name.to_string(),
            cause: cause(e),
        })
}

/// An event service of the run (the plant's state notification).
pub fn event_service(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<event::PortFactory<ipc::Service>> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_notifiers(2)
        .max_listeners(4)
        .open_or_create()
        .map_err(|e| IpcError::Service {
            service: name.to_string(),
            cause: cause(e),
        })
}

fn port_err(
    port: &'static str,
    service: &str,
    e: impl std::error::Error + Send + Sync + 'static,
) -> IpcError {
    IpcError::Port {
        port,
        service: service.to_string(),
        cause: cause(e),
    }
}

/// The publisher of `name`, whose subscribers may buffer up to `max_buffer` samples.
pub fn publisher<T: ZeroCopySend + Debug + Copy + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
    max_buffer: usize,
) -> Result<Pub<T>> {
    log_port(PortKind::Publisher, name);
    pubsub_sized::<T>(node, name, max_buffer)?
        .publisher_builder()
        .create()
        .map_err(|e| port_err("publisher", name, e))
}

/// A subscriber of `name` buffering `buffer` samples (`max_buffer`: see [`publisher`]).
pub fn subscriber<T: ZeroCopySend + Debug + Copy + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
    max_buffer: usize,
    buffer: usize,
) -> Result<Sub<T>> {
    log_port(PortKind::Subscriber, name);
    pubsub_sized::<T>(node, name, max_buffer)?
        .subscriber_builder()
        .buffer_size(buffer)
        .create()
        .map_err(|e| port_err("subscriber", name, e))
}

/// The notifier of the event service `name`.
pub fn notifier(node: &Node<ipc::Service>, name: &str) -> Result<EventNotifier> {
    log_port(PortKind::Notifier, name);
    event_service(node, name)?
        .notifier_builder()
        .create()
        .map_err(|e| port_err("notifier", name, e))
}

/// A listener of the event service `name`.
pub fn listener(node: &Node<ipc::Service>, name: &str) -> Result<EventListener> {
    log_port(PortKind::Listener, name);
    event_service(node, name)?
        .listener_builder()
        .create()
        .map_err(|e| port_err("listener", name, e))
}

/// The directory holding the private directories of this user's runs: `<tmp>/robot-stack-<uid>`,
/// mode 0700, owned by the user. When that path is taken by somebody else (or is not a private
/// directory), a fresh private directory with an unpredictable name is made instead, and removed
/// when the run ends (`PrivateRoot::fallback`): nobody can block a run by creating a path first.
pub struct PrivateRoot {
    pub path: PathBuf,
    /// A one-run directory of its own (remove it when the run ends).
    pub fallback: bool,
    /// A fallback root's exclusive `flock`, held while the run lives: a root whose lock can be
    /// taken belongs to a supervisor that died (see [`stale_fallback_roots`]).
    pub lock: Option<std::os::fd::OwnedFd>,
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
    let creating = |p: &Path| {
        let path = p.display().to_string();
        move |cause| IpcError::File {
            what: "creating",
            path,
            cause,
        }
    };
    match std::fs::DirBuilder::new().mode(0o700).create(&stable) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(creating(&stable)(e)),
    }
    if std::fs::symlink_metadata(&stable).is_ok_and(|md| is_private_dir(&md)) {
        return Ok(PrivateRoot {
            path: stable,
            fallback: false,
            lock: None,
        });
    }
    crate::warn!(
        "supervisor: warning: {} exists but is not a private directory of uid {uid}; using a fresh one",
        stable.display()
    );
    for _ in 0..16 {
        let nonce = crate::sys::random_u64().map_err(|cause| IpcError::File {
            what: "drawing a random name for a directory under",
            path: base.display().to_string(),
            cause,
        })?;
        let p = base.join(format!("{}{:08x}", fallback_prefix(), nonce as u32));
        match std::fs::DirBuilder::new().mode(0o700).create(&p) {
            Ok(()) => {
                let lock = lock_dir(&p).map(|(fd, _)| fd).map_err(creating(&p))?;
                return Ok(PrivateRoot {
                    path: p,
                    fallback: true,
                    lock: Some(lock),
                });
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(creating(&p)(e)),
        }
    }
    Err(IpcError::NoPrivateDir(base.display().to_string()))
}

/// A fallback root is judged only once it is this old: its creator locks it right after `mkdir`.
const FALLBACK_SETTLE: std::time::Duration = std::time::Duration::from_secs(2);

/// The fallback roots under `base` (`robot-stack-<uid>-<8 hex>`, private directories of this user)
/// whose supervisor died: their lock could be taken, and is held (the fd returned) while the caller
/// sweeps them.
pub fn stale_fallback_roots(base: &Path) -> Vec<(PathBuf, std::os::fd::OwnedFd)> {
    let name_start = fallback_prefix();
    let Ok(rd) = std::fs::read_dir(base) else {
        return Vec::new();
    };
    rd.flatten()
        .filter(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            name.strip_prefix(&name_start)
                .is_some_and(|h| h.len() == 8 && h.bytes().all(|b| b.is_ascii_hexdigit()))
        })
        .filter(|e| {
            std::fs::symlink_metadata(e.path()).is_ok_and(|md| {
                is_private_dir(&md)
                    && md
                        .modified()
                        .is_ok_and(|t| t.elapsed().unwrap_or_default() > FALLBACK_SETTLE)
            })
        })
        .filter_map(|e| {
            let (fd, taken) = lock_dir(&e.path()).ok()?;
            taken.then_some((e.path(), fd))
        })
        .collect()
}

/// How this user's fallback roots are named: this, then 8 hex digits.
fn fallback_prefix() -> String {
    format!("robot-stack-{}-", crate::sys::euid())
}

/// The directory at `path` opened (no symlink followed) and whether its exclusive `flock` was
/// taken (held while the fd is open).
fn lock_dir(path: &Path) -> std::io::Result<(std::os::fd::OwnedFd, bool)> {
    let fd = crate::sys::open_dir_nofollow(path)?;
    let taken = crate::sys::try_lock_exclusive(fd.as_fd())?;
    Ok((fd, taken))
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
        return Err(IpcError::Planted {
            path: path.display().to_string(),
            uid,
        });
    }
    Ok(())
}

/// iceoryx2 0.10 creates its global management segment (`<prefix>.<hash>_node.<version>.global_mgmt`)
/// readable and writable by everybody (mode 0666, hard-coded). Right after the run's first node
/// exists, every file of the run is restricted to its owner (0600): the processes of a run share one
/// user. A file that is gone by the time it is looked at is skipped. Returns how many files were
/// changed.
pub fn restrict_run_files(run: &RunId) -> Result<usize> {
    let mut n = 0;
    for (path, uid) in run_files(run) {
        let file = |what| {
            let path = path.display().to_string();
            move |cause| IpcError::File { what, path, cause }
        };
        if uid != crate::sys::euid() {
            return Err(IpcError::NotOurs {
                path: path.display().to_string(),
                uid,
            });
        }
        // A file gone between the listing and here (iceoryx2 removes a dead or restarted
        // process's connections) has nothing left to restrict.
        let gone = |e: &std::io::Error| e.kind() == std::io::ErrorKind::NotFound;
        let mode = match std::fs::symlink_metadata(&path) {
            Ok(md) => md.permissions().mode(),
            Err(e) if gone(&e) => continue,
            Err(e) => return Err(file("reading")(e)),
        };
        if mode & 0o077 != 0 {
            match crate::sys::restrict_mode_nofollow(&path, 0o600) {
                Ok(()) => n += 1,
                Err(e) if gone(&e) => {}
                Err(e) => return Err(file("restricting")(e)),
            }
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
pub fn send<T: ZeroCopySend + Debug + Copy + 'static>(publisher: &Pub<T>, msg: T) -> bool {
    crate::alloc_count::ipc_scope(|| publisher.send_copy(msg).is_ok())
}

/// [`send`] of a message held elsewhere (a large one, boxed: one copy on the stack, not several).
pub fn send_ref<T: ZeroCopySend + Debug + Copy + 'static>(publisher: &Pub<T>, msg: &T) -> bool {
    crate::alloc_count::ipc_scope(|| publisher.send_copy(*msg).is_ok())
}

/// The next message of a subscriber, copied out; `None` when there is none (or on a receive error).
pub fn receive<T: ZeroCopySend + Debug + Copy + 'static>(subscriber: &Sub<T>) -> Option<T> {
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
