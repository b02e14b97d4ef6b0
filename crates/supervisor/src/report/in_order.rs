//! The supervisor's stderr in event order. A stall is known only when it has ended and settled, and
//! its line is for its start; so the report thread holds each line it has to say until nothing can
//! still come that happened before it: until the monitor's horizon (`monitor::stall::StallTracker::
//! horizon`: the open stall's start, and the newest wake-up of every loop still seen) and the start
//! of every stall the book has yet to judge are past its time. A line is never held longer than
//! [`MAX_HOLD_NS`] (a monitor that stopped publishing its horizon must not silence the run), and the
//! end of the run says everything left, in order. The recording's events channel (and so the live
//! view) gets each event at the same turn, so it is in time order as it is written.

use std::collections::BTreeMap;

/// The longest a line waits for the horizon, ns.
pub const MAX_HOLD_NS: u64 = 2_000_000_000;

/// Lines (or anything said in event order) waiting for their turn: keyed by their event's instant
/// (ns), then by the order they came in (so two lines of one instant keep it).
pub(crate) struct InOrder<T> {
    held: BTreeMap<(u64, u64), T>,
    came: u64,
}

impl<T> Default for InOrder<T> {
    fn default() -> Self {
        InOrder {
            held: BTreeMap::new(),
            came: 0,
        }
    }
}

impl<T> InOrder<T> {
    /// A line about the instant `at_ns`, to say in its turn.
    pub(crate) fn push(&mut self, at_ns: u64, line: T) {
        self.came += 1;
        self.held.insert((at_ns, self.came), line);
    }

    /// Takes, in order, every line before `horizon_ns` and every line older than [`MAX_HOLD_NS`] at
    /// `now_ns` (with all the lines before it, so the order holds), each with its instant.
    pub(crate) fn due(&mut self, horizon_ns: u64, now_ns: u64) -> Vec<(u64, T)> {
        let oldest = now_ns.saturating_sub(MAX_HOLD_NS);
        let Some(last) = self
            .held
            .keys()
            .take_while(|(at, _)| *at < horizon_ns || *at <= oldest)
            .last()
            .copied()
        else {
            return Vec::new();
        };
        let rest = self.held.split_off(&(last.0, last.1 + 1));
        let due = std::mem::replace(&mut self.held, rest);
        due.into_iter().map(|((at, _), l)| (at, l)).collect()
    }

    /// Every line still held, in order, each with its instant (the run is over).
    pub(crate) fn all(&mut self) -> Vec<(u64, T)> {
        let all = std::mem::take(&mut self.held);
        all.into_iter().map(|((at, _), l)| (at, l)).collect()
    }

    /// How many lines are held.
    #[cfg(test)]
    pub(crate) fn len(&self) -> usize {
        self.held.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn lines(v: Vec<(u64, String)>) -> Vec<String> {
        v.into_iter().map(|(_, l)| l).collect()
    }

    #[test]
    fn lines_come_out_by_their_instant_once_the_horizon_is_past_them() {
        let mut o = InOrder::<String>::default();
        o.push(2_073 * MS, "safe stop".into());
        o.push(2_102 * MS, "continued".into());
        assert!(
            o.due(2_001 * MS, 2_110 * MS).is_empty(),
            "the plant is late"
        );
        // The stall of 2.002 s is judged: it goes before the lines that waited for it.
        o.push(2_002 * MS, "stall".into());
        o.push(2_073 * MS, "same instant, later".into());
        assert_eq!(
            lines(o.due(2_100 * MS, 2_190 * MS)),
            ["stall", "safe stop", "same instant, later"]
        );
        assert_eq!(o.len(), 1);
        assert!(
            o.due(2_102 * MS, 2_200 * MS).is_empty(),
            "not before itself"
        );
        assert_eq!(
            o.due(2_103 * MS, 2_200 * MS),
            [(2_102 * MS, "continued".into())]
        );
    }

    #[test]
    fn a_line_is_said_after_the_longest_hold_even_without_a_horizon() {
        let mut o = InOrder::<String>::default();
        o.push(1_000 * MS, "a".into());
        o.push(1_500 * MS, "b".into());
        o.push(3_400 * MS, "c".into());
        assert!(o.due(0, 2_999 * MS).is_empty());
        assert_eq!(lines(o.due(0, 3_000 * MS)), ["a"]);
        assert_eq!(lines(o.due(0, 3_600 * MS)), ["b"]);
        assert_eq!(lines(o.all()), ["c"]);
        assert_eq!(o.len(), 0);
    }
}
