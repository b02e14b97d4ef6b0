//! The report thread: prints the status line once a second and writes the interval histograms into the
//! `.hlog` buffers. It polls its channel, so the monitor's `try_send` never takes a lock it shares.

use std::sync::mpsc::{Receiver, SyncSender, TryRecvError};

use crate::metrics::HistogramSet;
use crate::report::IntervalLogs;

/// Messages to the report thread (it polls; the monitor never blocks on it).
pub(crate) enum ToReporter {
    Status(Status),
    Interval(Box<HistogramSet>),
}

#[derive(Clone, Copy, Debug)]
pub(crate) struct Status {
    pub(crate) armed_s: f64,
    pub(crate) states: u64,
    pub(crate) worst_wake_ns: u64,
    pub(crate) worst_wake_so_far_ns: u64,
    pub(crate) missed: u64,
    pub(crate) k_hat: [f64; 2],
    pub(crate) d_hat: [f64; 2],
    pub(crate) w: [f64; 2],
}

pub(crate) fn reporter(
    rx: Receiver<ToReporter>,
    empty: SyncSender<Box<HistogramSet>>,
    base_ns: u64,
) -> IntervalLogs {
    let mut logs = IntervalLogs::new(base_ns);
    loop {
        match rx.try_recv() {
            Ok(ToReporter::Status(s)) => eprintln!(
                "[{:6.1} s] rate {:4} Hz  missed {:3}  worst wake {:7.1} us (so far {:7.1} us)  k_hat [{:.3}, {:.3}]  d_hat [{:.3}, {:.3}]  W [{:.3}, {:.3}]",
                s.armed_s,
                s.states,
                s.missed,
                s.worst_wake_ns as f64 / 1e3,
                s.worst_wake_so_far_ns as f64 / 1e3,
                s.k_hat[0],
                s.k_hat[1],
                s.d_hat[0],
                s.d_hat[1],
                s.w[0],
                s.w[1]
            ),
            Ok(ToReporter::Interval(mut set)) => {
                logs.append(&set);
                set.reset();
                let _ = empty.try_send(set);
            }
            Err(TryRecvError::Empty) => std::thread::sleep(std::time::Duration::from_millis(20)),
            Err(TryRecvError::Disconnected) => return logs,
        }
    }
}
