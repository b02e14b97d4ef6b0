//! The live view's end of the link to the supervisor's recorder (`ipc_types::live_link`): its init,
//! then each frame handed to the server's clients and the run's last word, read on a thread of its
//! own (blocking reads; the server's runtime never waits on the link).

use std::os::fd::{AsFd as _, OwnedFd};
use std::sync::Arc;

use ipc_types::live_link::{self, Init, Level, MAX_MESSAGE, Message, ServerCounts};
use tokio::sync::{broadcast, watch};

use crate::backlog::Backlog;
use crate::server::{End, Frame};

/// How long the supervisor has to send the init once the live view runs, ns.
const INIT_TIMEOUT_NS: u64 = 10_000_000_000;
/// How long the answer to the end may wait for room on the link, ns.
const ANSWER_TIMEOUT_NS: u64 = 1_000_000_000;

/// Why the link failed.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("reading the link to the supervisor")]
    Read(#[source] std::io::Error),
    #[error("writing to the supervisor")]
    Write(#[source] std::io::Error),
    #[error("no init from the supervisor within 10 s")]
    NoInit,
    #[error("the supervisor's first message is not an init")]
    NotInit,
    #[error("the supervisor's link had room for no answer within 1 s")]
    Full,
    #[error("the supervisor's message")]
    Message(#[source] live_link::LinkError),
}

/// The link, its init read.
pub struct Link {
    fd: Arc<OwnedFd>,
}

impl Link {
    /// Reads the init from `fd`.
    pub fn open(fd: OwnedFd) -> Result<(Link, Init), LinkError> {
        let mut buf = vec![0u8; MAX_MESSAGE];
        let n = rt::sys::recv_within(fd.as_fd(), &mut buf, Some(INIT_TIMEOUT_NS))
            .map_err(LinkError::Read)?
            .ok_or(LinkError::NoInit)?;
        match live_link::decode(&buf[..n]).map_err(LinkError::Message)? {
            Message::Init(init) => Ok((Link { fd: Arc::new(fd) }, init)),
            _ => Err(LinkError::NotInit),
        }
    }

    /// Sends `counts` to the supervisor: at start, to say the server is serving; at the end, what it
    /// did.
    pub fn answer(&self, counts: ServerCounts) -> Result<(), LinkError> {
        let mut buf = Vec::new();
        live_link::encode(&Message::Counts(counts), &mut buf);
        match rt::sys::send_within(self.fd.as_fd(), &buf, ANSWER_TIMEOUT_NS) {
            Ok(true) => Ok(()),
            Ok(false) => Err(LinkError::Full),
            Err(e) => Err(LinkError::Write(e)),
        }
    }

    /// Reads the link on a thread of its own until the run's end: each frame to `frames`, the last
    /// word (or, when the supervisor is gone or speaks nonsense, a word that says so) to `end`.
    /// Each event is kept in `backlog` too, for the clients that join late.
    pub fn forward(
        &self,
        frames: broadcast::Sender<Arc<Frame>>,
        backlog: Arc<Backlog>,
        end: watch::Sender<Option<End>>,
    ) -> std::io::Result<std::thread::JoinHandle<()>> {
        let fd = self.fd.clone();
        std::thread::Builder::new()
            .name("link".into())
            .spawn(move || {
                let last = read_until_end(&fd, &frames, &backlog);
                end.send_replace(Some(last));
            })
    }
}

/// Hands each frame on `fd` to `frames` until the end, which it returns.
fn read_until_end(fd: &OwnedFd, frames: &broadcast::Sender<Arc<Frame>>, backlog: &Backlog) -> End {
    let mut buf = vec![0u8; MAX_MESSAGE];
    let mut seq = 0u64;
    let gone = |why: String| End {
        level: Level::Error,
        text: format!("the live view lost the supervisor ({why})"),
        lost: true,
    };
    loop {
        let n = match rt::sys::recv_within(fd.as_fd(), &mut buf, None) {
            Ok(Some(0)) => return gone("it is gone".into()),
            Ok(Some(n)) => n,
            Ok(None) => continue,
            Err(e) => return gone(e.to_string()),
        };
        match live_link::decode(&buf[..n]) {
            Ok(Message::Frame {
                channel,
                log_time,
                data,
            }) => {
                seq += 1;
                let frame = Arc::new(Frame {
                    channel: usize::from(channel),
                    seq,
                    log_time,
                    data: data.into(),
                });
                // Kept before it is sent: a client that subscribes meanwhile finds it in one of
                // the two, or in both (and is sent it once).
                backlog.keep(&frame);
                // No client connected is no error.
                let _ = frames.send(frame);
            }
            Ok(Message::End { level, text }) => {
                return End {
                    level,
                    text: text.into(),
                    lost: false,
                };
            }
            Ok(Message::Init(_) | Message::Counts(_)) => return gone("a second init".into()),
            Err(e) => return gone(e.to_string()),
        }
    }
}
