//! One stalled CPU trips nothing. These VMs' hypervisor takes one vCPU away for 100 ms slices while the
//! other runs on; the supervisor's `steal:cpuN@AT+FOR` fault rehearses it (a SCHED_FIFO 99 busy loop
//! pinned to that CPU). Every liveness judgment of the stack is made on the judged loop's own CPU, or
//! with a limit longer than any steal (the estimator's 1 s), so a steal of either CPU pauses the robot
//! and is recorded as a stall of that CPU, while a real hang or real deaths are still caught.
//! Each test: setup, fault, expected outcome, invariant (nothing left behind).

mod common;

use std::time::Duration;

use common::*;
use ipc_types::Loop;
use rand::RngExt as _;
use supervisor::monitor::stall::StallKind;

/// The CPUs of this machine's placement plan: the plant's (with the controller and the monitor) and
/// the estimator's. On one CPU, that CPU twice.
fn planned_cpus() -> (usize, usize) {
    let allowed = rt::priority::allowed_cpus();
    let plan =
        robot_config::Realtime::default().placement(&allowed, &rt::priority::isolated_cpus());
    let first = allowed[0];
    let at = |l| plan[l].unwrap_or(first);
    (at(ipc_types::Loop::Plant), at(ipc_types::Loop::Estimator))
}

/// The estimator restarts of a report, with their causes.
fn restarts(rep: &RunReport) -> Vec<(String, String)> {
    rep.estimator_restarts
        .iter()
        .map(|r| (r.cause.clone(), r.why.clone()))
        .collect()
}

/// The events of a run (events.jsonl), as JSON values.
fn events(run: &Run) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(run.report_dir().join("events.jsonl")).unwrap_or_default();
    text.lines()
        .map(|l| serde_json::from_str(l).expect("an event is one JSON line"))
        .collect()
}

#[test]
fn a_250_ms_steal_of_each_cpu_trips_nothing_and_is_a_stall_of_that_cpu() {
    let _g = serial();
    let (plant_cpu, estimator_cpu) = planned_cpus();
    let prefix = unique_prefix("steal250");
    let (e, p) = (
        format!("steal:cpu{estimator_cpu}@3+0.25"),
        format!("steal:cpu{plant_cpu}@6+0.25"),
    );
    let (code, rep, run) = run_to_end(
        &prefix,
        &["--duration", "9", "--inject", &e, "--inject", &p],
    );
    let err = run.stderr();
    assert_eq!(code, Some(0), "{err}");
    assert!(rep.safe_stop.is_none(), "{:?}", rep.safe_stop);
    assert_eq!(restarts(&rep), Vec::<(String, String)>::new(), "{err}");
    assert!(
        rep.faults_injected.iter().all(|f| f.fired),
        "{:?}",
        rep.faults_injected
    );
    let two_cpus = plant_cpu != estimator_cpu;
    // Each steal fired when the monitor's executed ticks reached its time (its event says when: a
    // stall of the machine before it delays it), and is one stall of at least 200 ms that covers
    // at least 200 ms of the steal's 250 ms. It starts at the steal, or earlier when the host took
    // that CPU just before on its own (seen: a random steal from 2.91 s, merged with ours from
    // 3.005 s into one 539 ms stall of CPU 0).
    let ev = events(&run);
    for cpu in [estimator_cpu, plant_cpu] {
        let fired = ev
            .iter()
            .find(|e| e["kind"] == "fault" && e["fault"] == "steal" && e["cpu"] == cpu)
            .and_then(|e| e["at_s"].as_f64())
            .unwrap_or_else(|| panic!("no steal of CPU {cpu} fired\n{err}"));
        let covered = |r: &&supervisor::report::StallRecord| {
            let (start, end) = (r.at_s, r.at_s + r.length_ms / 1e3);
            end.min(fired + 0.25) - start.max(fired - 0.05) >= 0.2
        };
        let long: Vec<_> = (rep.stalls.records.iter())
            .filter(|r| r.length_ms >= 200.0)
            .filter(covered)
            .collect();
        assert_eq!(
            long.len(),
            1,
            "steal of CPU {cpu} at {fired} s: {:?}\n{err}",
            rep.stalls
        );
        let stall = long[0];
        assert!(
            stall.while_running && !stall.safe_stop_followed,
            "{stall:?}"
        );
        if !two_cpus {
            assert_eq!(stall.kind, StallKind::WholeMachine, "{stall:?}");
            continue;
        }
        // The stall of that CPU; or, when the other CPU stalled in the same moment too (a host that
        // steals on its own), the whole machine, with the other CPU's loops late in the record.
        let other_late = match cpu == plant_cpu {
            true => stall.late_ms[Loop::Estimator] > 0.0,
            false => stall.late_ms[Loop::Plant] > 0.0 || stall.late_ms[Loop::Monitor] > 0.0,
        };
        match stall.kind {
            StallKind::OneCpu => {
                assert_eq!(stall.cpu, Some(cpu), "{stall:?}");
                // Its event says so, and so does stderr: a stall of 100 ms or more is never held
                // back with the short ones past five a second (in CI at 77b122c, a host stealing
                // on its own made 17 stall lines in that second, and this one went unsaid).
                let said = format!("CPU {cpu} stalled");
                let told = ev.iter().any(|e| {
                    e["kind"] == "stall" && e["text"].as_str().is_some_and(|t| t.contains(&said))
                });
                assert!(told, "no stall event says '{said}'\n{err}");
                assert!(err.contains(&said), "{err}");
            }
            StallKind::WholeMachine => assert!(other_late, "{stall:?}"),
            other => panic!("steal of CPU {cpu} recorded as {other:?}: {stall:?}"),
        }
    }
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

/// The time after the arming (from the first status: its log time less its `armed_s`) of the last
/// heartbeat of `process` the supervisor got before `before_s`, read from the recording `mcap`.
fn last_heartbeat_before(mcap: &std::path::Path, process: &str, before_s: f64) -> f64 {
    let bytes = std::fs::read(mcap).unwrap();
    let topic = format!("/heartbeats/{process}");
    let (mut armed_ns, mut beats) = (None, Vec::new());
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let Ok(m) = m else { break };
        if m.channel.topic == "/supervisor/status" && armed_ns.is_none() {
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            armed_ns = Some(m.log_time as f64 - v["armed_s"].as_f64().unwrap() * 1e9);
        }
        if m.channel.topic == topic {
            beats.push(m.log_time as f64);
        }
    }
    let armed_ns = armed_ns.expect("a status in the recording");
    (beats.iter().map(|t| (t - armed_ns) * 1e-9))
        .filter(|t| *t < before_s)
        .fold(f64::NAN, f64::max)
}

#[test]
fn a_hung_estimator_is_killed_as_hung_after_1_s_and_restarted() {
    let _g = serial();
    let prefix = unique_prefix("hungest");
    let (code, rep, run) = run_to_end(
        &prefix,
        &["--duration", "6", "--inject", "stop:estimator@2+2"],
    );
    let err = run.stderr();
    assert_eq!(code, Some(0), "{err}");
    let r = restarts(&rep);
    assert_eq!(r.len(), 1, "{r:?}\n{err}");
    assert_eq!(r[0].0, "killed-as-hung", "{r:?}");
    // safety.estimator_hang_timeout_ms = 1000: killed after 1000 of the monitor's ticks without a
    // heartbeat from the stop on, so at least 1 s of wall-clock time after it (a stall of the machine
    // in between only delays it, never brings it forward).
    let ev = events(&run);
    let stopped = ev
        .iter()
        .find(|e| e["kind"] == "fault" && e["signal"] == rt::sys::SIGSTOP)
        .and_then(|e| e["at_s"].as_f64())
        .expect("the stop's event");
    let died = rep.estimator_restarts[0].died_at_s;
    // Killed 1000 ms of the monitor's ticks after the estimator's last heartbeat: at least 1 s after
    // the stop, unless the host had already starved the estimator before it (found under steals at
    // 3c5fd28: a 204 ms steal of the estimator's CPU ended 0.3 s before the stop, and the kill came
    // 0.82 s after the stop, 1.0 s after the last heartbeat); never more than 2.5 s after the stop.
    let last_beat = last_heartbeat_before(&run.report_dir().join("run.mcap"), "estimator", stopped);
    assert!(
        died - stopped < 2.5 && died - last_beat.min(stopped) >= 0.97,
        "stopped at {stopped} s (last heartbeat at {last_beat} s), killed at {died} s\n{err}"
    );
    assert!(
        rep.estimator_restarts[0].degraded_s.is_some(),
        "{:?}",
        rep.estimator_restarts
    );
    assert!(
        err.contains("estimator-proc silent for 1000 ms (limit 1000 ms)")
            && err.contains("killed as hung"),
        "{err}"
    );
    let hung = ev
        .iter()
        .find(|e| e["kind"] == "hung")
        .expect("a hung event");
    assert_eq!(hung["process"], "estimator");
    assert_eq!(hung["limit_ms"], 1000.0);
    let exited = ev
        .iter()
        .find(|e| e["kind"] == "child-exited" && e["process"] == "estimator")
        .expect("the estimator's exit event");
    assert_eq!(exited["cause"], "killed-as-hung", "{exited}");
    // The stopped estimator was killed: the stop's SIGCONT is not sent to its successor.
    assert!(!err.contains("SIGCONT sent"), "{err}");
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn four_real_kills_of_the_estimator_stop_the_robot_while_cpus_are_stolen() {
    let _g = serial();
    let prefix = unique_prefix("killsteal");
    let cpus = rt::priority::allowed_cpus();
    let mut rng = system_tests::campaign_rng(20261215);
    let mut args: Vec<String> = ["--duration", "9"].map(String::from).to_vec();
    for t in [1, 2, 3, 4] {
        args.extend(["--inject".into(), format!("kill:estimator@{t}")]);
    }
    // 150 ms steals of a random CPU every 3 s, from 0.5 s on.
    for at in [0.5, 3.5, 6.5] {
        let cpu = cpus[rng.random_range(0..cpus.len())];
        args.extend(["--inject".into(), format!("steal:cpu{cpu}@{at}+0.15")]);
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (code, rep, run) = run_to_end(&prefix, &args);
    let err = run.stderr();
    assert_eq!(code, Some(3), "{err}");
    assert_eq!(
        safe_stop_reason(&rep),
        "EstimatorRestartsExhausted",
        "{err}"
    );
    let r = restarts(&rep);
    assert_eq!(r.len(), 4, "{r:?}\n{err}");
    assert!(r.iter().all(|(c, _)| c == "killed-by-fault"), "{r:?}");
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn a_kill_from_outside_the_run_is_named_so() {
    let _g = serial();
    let prefix = unique_prefix("outside");
    let mut run = Run::start(&prefix, &["--duration", "5"]);
    wait_status_lines(&run, 2, Duration::from_secs(30));
    rt::sys::kill(child_pid(&prefix, "estimator-proc"), rt::sys::SIGKILL);
    let code = run.wait(Duration::from_secs(30)).code();
    let err = run.stderr();
    assert_eq!(code, Some(0), "{err}");
    let rep = run.report();
    let r = restarts(&rep);
    assert_eq!(r.len(), 1, "{r:?}");
    assert_eq!(r[0].0, "signal-from-outside", "{r:?}");
    assert!(
        err.contains("killed by signal 9 (SIGKILL) from outside the run"),
        "{err}"
    );
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}
