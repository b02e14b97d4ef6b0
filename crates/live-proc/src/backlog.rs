//! The run's events so far, for a client that joins late: the link's thread keeps every frame of the
//! events channel (at most [`EVENTS_KEPT`], the oldest dropped first), and a client that subscribes to
//! that channel gets them first. Each frame has its number on the link, so a frame both kept and
//! in the client's own backlog is sent once.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, PoisonError};

use crate::server::Frame;

/// The events kept for late clients (an event is a few hundred bytes).
pub const EVENTS_KEPT: usize = 2000;

/// The events channel's frames so far.
pub struct Backlog {
    /// The events channel's index, if the run has one.
    channel: Option<usize>,
    kept: Mutex<VecDeque<Arc<Frame>>>,
}

impl Backlog {
    pub fn new(channel: Option<usize>) -> Backlog {
        Backlog {
            channel,
            kept: Mutex::new(VecDeque::new()),
        }
    }

    /// The events channel's index.
    pub fn channel(&self) -> Option<usize> {
        self.channel
    }

    /// Keeps `f` if it is an event.
    pub fn keep(&self, f: &Arc<Frame>) {
        if Some(f.channel) != self.channel {
            return;
        }
        let mut kept = self.kept.lock().unwrap_or_else(PoisonError::into_inner);
        kept.push_back(f.clone());
        while kept.len() > EVENTS_KEPT {
            kept.pop_front();
        }
    }

    /// The events so far, oldest first.
    pub fn so_far(&self) -> Vec<Arc<Frame>> {
        let kept = self.kept.lock().unwrap_or_else(PoisonError::into_inner);
        kept.iter().cloned().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(channel: usize, seq: u64) -> Arc<Frame> {
        Arc::new(Frame {
            channel,
            seq,
            log_time: seq,
            data: Arc::from(&b"{}"[..]),
        })
    }

    #[test]
    fn only_events_are_kept_and_at_most_so_many() {
        let b = Backlog::new(Some(3));
        b.keep(&frame(1, 1));
        for k in 0..(EVENTS_KEPT as u64 + 5) {
            b.keep(&frame(3, 10 + k));
        }
        let so_far = b.so_far();
        assert_eq!(so_far.len(), EVENTS_KEPT);
        assert_eq!(so_far[0].seq, 15, "the oldest went first");
        assert!(so_far.iter().all(|f| f.channel == 3));
        let none = Backlog::new(None);
        none.keep(&frame(3, 1));
        assert!(none.so_far().is_empty());
    }
}
