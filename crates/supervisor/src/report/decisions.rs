//! The monitor's decisions in words and fields (`-v` says them; `events.jsonl` keeps them as
//! `decision` events): each with the inputs it was taken on.

use serde_json::{Value, json};

use crate::monitor::outbox::Decision;
use crate::monitor::phase::{Phase, PhaseAction, PhaseInputs, SAFE_STOP_WAIT_NS};

fn phase_name(p: Phase) -> &'static str {
    match p {
        Phase::Running => "running",
        Phase::SafeStopping { .. } => "safe-stopping",
        Phase::ShuttingDown { .. } => "shutting-down",
    }
}

fn action_name(a: PhaseAction) -> &'static str {
    match a {
        PhaseAction::Nothing => "nothing",
        PhaseAction::BeginSafeStop => "begin the safe stop",
        PhaseAction::BeginShutdown => "begin the shutdown",
        PhaseAction::KillChildren => "kill the children",
        PhaseAction::Done => "end the monitor",
    }
}

/// Why the machine acted, from its inputs.
fn phase_reason(from: Phase, action: PhaseAction, i: &PhaseInputs) -> String {
    match (from, action) {
        (_, PhaseAction::BeginSafeStop) => "a trigger tripped".into(),
        (Phase::SafeStopping { .. }, PhaseAction::BeginShutdown) if i.plant_held_or_gone => {
            "the plant holds the robot (or is gone)".into()
        }
        (Phase::SafeStopping { since_ns }, PhaseAction::BeginShutdown) => format!(
            "the plant did not report the robot held within {:.1} s (waited {:.3} s)",
            SAFE_STOP_WAIT_NS as f64 / 1e9,
            i.now_ns.saturating_sub(since_ns) as f64 / 1e9
        ),
        (_, PhaseAction::BeginShutdown) => "the end was asked".into(),
        (Phase::ShuttingDown { since_ns, .. }, PhaseAction::KillChildren) => format!(
            "children still running {:.3} s into the shutdown",
            i.now_ns.saturating_sub(since_ns) as f64 / 1e9
        ),
        (_, PhaseAction::Done) => "every child is gone".into(),
        _ => String::new(),
    }
}

impl Decision {
    /// The line (without the level word), at `at_s` into the run.
    pub(crate) fn describe(&self, at_s: f64) -> String {
        match *self {
            Decision::Phase {
                from,
                action,
                inputs: i,
            } => format!(
                "decision at {at_s:.3} s: {}, in phase {}, because {} (inputs: tripped {}, end \
                 asked {}, plant held or gone {}, children gone {})",
                action_name(action),
                phase_name(from),
                phase_reason(from, action, &i),
                i.tripped,
                i.end_requested,
                i.plant_held_or_gone,
                i.children_gone
            ),
            Decision::RestartDue {
                process,
                wait_ns,
                came_back,
            } => format!(
                "decision at {at_s:.3} s: start {} again in {:.0} ms, because {}",
                process.binary(),
                wait_ns as f64 / 1e6,
                if came_back {
                    "the restart before it came back (it ran): no back-off"
                } else {
                    "the restart before it did not come back: the back-off doubles"
                }
            ),
        }
    }

    /// Its figures, for tools.
    pub(crate) fn fields(&self) -> Value {
        match *self {
            Decision::Phase {
                from,
                action,
                inputs: i,
            } => json!({
                "decision": "phase", "from": phase_name(from), "action": action_name(action),
                "tripped": i.tripped, "end_requested": i.end_requested,
                "plant_held_or_gone": i.plant_held_or_gone, "children_gone": i.children_gone,
            }),
            Decision::RestartDue {
                process,
                wait_ns,
                came_back,
            } => json!({
                "decision": "restart", "process": process.name(),
                "wait_ms": wait_ns as f64 / 1e6, "came_back": came_back,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_decision_says_what_it_did_why_and_on_which_inputs() {
        let d = Decision::Phase {
            from: Phase::SafeStopping {
                since_ns: 1_000_000_000,
            },
            action: PhaseAction::BeginShutdown,
            inputs: PhaseInputs {
                now_ns: 3_100_000_000,
                tripped: false,
                end_requested: false,
                plant_held_or_gone: false,
                children_gone: false,
            },
        };
        let text = d.describe(2.1);
        assert!(
            text.starts_with("decision at 2.100 s: begin the shutdown"),
            "{text}"
        );
        assert!(text.contains("within 2.0 s (waited 2.100 s)"), "{text}");
        assert!(text.contains("plant held or gone false"), "{text}");
        assert_eq!(d.fields()["from"], "safe-stopping");
        let r = Decision::RestartDue {
            process: robot_config::Process::Estimator,
            wait_ns: 400_000_000,
            came_back: false,
        };
        assert!(r.describe(1.0).contains("estimator-proc again in 400 ms"));
        assert_eq!(r.fields()["wait_ms"], 400.0);
    }
}
