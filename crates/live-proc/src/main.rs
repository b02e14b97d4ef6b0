//! `live-proc`: the live view of a run (`supervisor run --live`), a read-only Foxglove WebSocket
//! server in a process of its own, so that the real-time supervisor links no WebSocket server and no
//! async runtime. The supervisor binds the listening socket (a port in use fails before anything
//! starts) and starts this process with it and one end of the link (`ipc_types::live_link`), on which
//! the recorder hands over each message it wrote, already encoded and decimated. The server (a
//! one-thread tokio runtime, `server`) sends them to each client through a bounded backlog. It dies
//! with the supervisor (SIGKILL at its death), and ends when the supervisor says the run's last word.

mod backlog;
mod link;
mod protocol;
mod server;

use std::process::ExitCode;
use std::sync::Arc;

use clap::Parser;
use ipc_types::live_link::{LINK_FD, LISTEN_FD, ServerCounts};
use tokio::sync::{broadcast, watch};

/// Messages each client may have queued before the oldest are dropped: about a second of the
/// decimated streams.
const BACKLOG: usize = 1024;

/// The live view of a run: a read-only Foxglove WebSocket server that `supervisor run --live`
/// starts, with its listening socket as descriptor 3 and its link to the supervisor as 4. Not for
/// use by hand.
#[derive(Parser, Debug)]
#[command(version)]
struct Args {
    /// The prefix of the run it serves (what `ps` shows, and its messages name).
    #[arg(long, value_parser = parse_prefix)]
    prefix: ipc_types::RunPrefix,
    /// The CPUs it may run on (the supervisor's housekeeping CPUs), comma separated; none: any.
    #[arg(long, value_delimiter = ',', value_name = "CPUS")]
    cpus: Vec<usize>,
    /// At the housekeeping FIFO priority (1), as the supervisor's housekeeping threads are.
    #[arg(long)]
    fifo: bool,
}

fn parse_prefix(s: &str) -> Result<ipc_types::RunPrefix, String> {
    ipc_types::RunPrefix::new(s).map_err(|e| e.to_string())
}

/// Why the live view could not serve.
#[derive(Debug, thiserror::Error)]
enum LiveError {
    #[error(
        "descriptor {0} ({1}): {2}; live-proc is started by `supervisor run --live`, not by hand"
    )]
    Inherited(i32, &'static str, #[source] std::io::Error),
    #[error(transparent)]
    Link(#[from] link::LinkError),
    #[error("starting the server")]
    Start(#[source] std::io::Error),
}

fn main() -> ExitCode {
    let args = rt::docs::parse::<Args>();
    match serve(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let mut text = e.to_string();
            let mut cause = std::error::Error::source(&e);
            while let Some(c) = cause {
                text.push_str(&format!(": {c}"));
                cause = c.source();
            }
            rt::say_always!("live-proc: error: run {}: {text}", args.prefix);
            ExitCode::from(2)
        }
    }
}

/// How long this process outlives a TERM (its supervisor's death included): enough for the clients
/// to get the last word and a close frame (`server::CLOSE_GRACE`), never more.
const TERM_GRACE: std::time::Duration = std::time::Duration::from_secs(1);

/// A supervisor killed (SIGKILL) takes this process with it, but not at once: its death signal is
/// TERM, not the launcher's KILL, so that the link's end (the supervisor's side closed) reaches the
/// clients as a last status that says the supervisor was lost and a close frame that says so too
/// (1011), not as a dropped connection (1006). A TERM, from the death of the supervisor or from
/// anyone, ends this process within [`TERM_GRACE`] whatever it is doing.
fn outlive_a_killed_supervisor_briefly() -> std::io::Result<()> {
    let term = rt::termination::Termination::install(0)?;
    // Until this call the launcher's KILL is the death signal: a supervisor that died before it
    // has killed this process already.
    rt::sys::set_parent_death_signal(rt::sys::SIGTERM)?;
    std::thread::Builder::new()
        .name("term".into())
        .spawn(move || {
            while !term.received() {
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
            std::thread::sleep(TERM_GRACE);
            std::process::exit(3);
        })?;
    Ok(())
}

/// Serves the run's clients until the supervisor says its end, then answers what it did.
fn serve(args: &Args) -> Result<(), LiveError> {
    let take = |fd, what| rt::sys::inherited_fd(fd).map_err(|e| LiveError::Inherited(fd, what, e));
    let listener = std::net::TcpListener::from(take(LISTEN_FD, "the listening socket")?);
    let link_fd = take(LINK_FD, "the link to the supervisor")?;
    let not_listening = |e| LiveError::Inherited(LISTEN_FD, "the listening socket", e);
    listener.local_addr().map_err(not_listening)?;
    listener.set_nonblocking(true).map_err(not_listening)?;
    let (link, init) = link::Link::open(link_fd)?;
    outlive_a_killed_supervisor_briefly().map_err(LiveError::Start)?;
    rt::sys::raise_descriptor_limit();
    rt::priority::make_housekeeping_thread(&args.cpus, args.fifo);
    let session = format!("{:016x}", rt::sys::random_u64().map_err(LiveError::Start)?);
    let shared = Arc::new(server::Shared {
        server_info: protocol::server_info("robot-stack", &session, &init.metadata),
        advertise: protocol::advertise(&init.channels),
        channel_ids: init.channels.iter().map(|c| c.id).collect(),
        max_clients: init.max_clients.max(1),
        counters: server::Counters::default(),
        backlog: Arc::new(backlog::Backlog::new(
            init.kept_for_late.filter(|i| *i < init.channels.len()),
        )),
    });
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_io()
        .enable_time()
        .build()
        .map_err(LiveError::Start)?;
    let (frames, _) = broadcast::channel(BACKLOG);
    let (end, ended) = watch::channel(None);
    let listener = {
        let _in = runtime.enter();
        tokio::net::TcpListener::from_std(listener).map_err(LiveError::Start)?
    };
    let reader = link
        .forward(frames.clone(), shared.backlog.clone(), end)
        .map_err(LiveError::Start)?;
    link.answer(ServerCounts::default())?;
    runtime.block_on(server::serve(listener, shared.clone(), frames, ended));
    // Whatever a client task still holds is dropped, not waited for.
    runtime.shutdown_timeout(std::time::Duration::ZERO);
    let _ = reader.join();
    link.answer(shared.counters.snapshot())?;
    Ok(())
}
