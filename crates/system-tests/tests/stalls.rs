//! Host stalls and one stopped process: every deadline that protects the robot counts executed ticks,
//! so a stall of the whole stack trips nothing under `timing.overrun = "pause"` (and trips as on
//! hardware under `catch-up`), while one stopped process trips after the configured number of ticks.

mod common;

use ipc_types::Loop;
use std::time::Duration;

use common::*;
use supervisor::monitor::stall::StallKind;

/// A 10 s run whose whole process group is stopped at 3 s and continued 102 ms later: a loop's
/// lateness counts from the deadline it slept for, which may fall up to one period after the stop
/// began, so 102 ms of stop make every loop at least 100 ms late.
fn stall_the_whole_stack(prefix: &str, extra: &[&str]) -> (Option<i32>, RunReport, Run) {
    let mut args = vec!["--duration", "10"];
    args.extend_from_slice(extra);
    let mut run = Run::start(prefix, &args);
    wait_status_lines(&run, 3, Duration::from_secs(30));
    signal_group(&run, rt::sys::SIGSTOP);
    std::thread::sleep(Duration::from_millis(102));
    signal_group(&run, rt::sys::SIGCONT);
    let code = run.wait(Duration::from_secs(60)).code();
    let rep = run.report();
    (code, rep, run)
}

#[test]
fn a_stall_of_the_whole_stack_trips_nothing_and_is_measured() {
    let _g = serial();
    let prefix = unique_prefix("stallall");
    let (code, rep, run) = stall_the_whole_stack(&prefix, &[]);
    assert_eq!(code, Some(0), "{}", run.stderr());
    assert!(rep.safe_stop.is_none(), "{:?}", rep.safe_stop);
    assert_eq!(rep.timing.overrun, "pause");
    // The stall is counted, named, and in the honest wake latency (not folded into the newest tick).
    assert!(rep.stalls.longest_ms >= 100.0, "{:?}", rep.stalls);
    let records = &rep.stalls.records;
    let whole = (records.iter()).any(|r| r.kind == StallKind::WholeMachine && r.length_ms >= 100.0);
    // On a VM that steals, a steal of the plant's CPU may overlap the stop (one seen here lasted
    // 374 ms around it): the classifier then names the one longer stall, of that CPU, which holds
    // the stop. Only a stall clearly longer than the 102 ms stop passes as that: a group stop alone
    // named one CPU's stall still fails.
    let stolen = (records.iter()).any(|r| {
        r.kind == StallKind::OneCpu && r.length_ms >= 150.0 && r.late_ms[Loop::Plant] >= 150.0
    });
    assert!(
        whole || stolen,
        "no stall of 100 ms holding the stop: {:?}",
        rep.stalls
    );
    assert!(rep.metrics["plant_wake_latency"].max_ns >= 100_000_000);
    assert!(rep.metrics["host_stall"].max_ns >= 100_000_000);
    let named = if whole {
        "every process late"
    } else {
        "stalled"
    };
    assert!(run.stderr().contains(named), "{}", run.stderr());
    // Simulated time fell behind wall-clock time by at least the stall.
    assert!(rep.timing.real_time_factor < 1.0 - 0.09 / 10.0);
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

/// Under `catch-up` any stall of the controller for the command timeout (20 ms) trips, so a natural
/// whole-machine stall of this VM may end the run before the test stops the group. Either way the
/// contract checked is the same: the stall is recorded and the run ends in a CommandDeadlineMissed
/// safe stop with the plant held.
#[test]
fn under_catch_up_a_stall_of_the_whole_stack_misses_the_command_deadline() {
    let _g = serial();
    let prefix = unique_prefix("stallcu");
    let cfg = write_config(&prefix, "cfg.toml", "[timing]\noverrun = \"catch-up\"\n");
    let mut run = Run::start(
        &prefix,
        &["--duration", "10", "--config", cfg.to_str().unwrap()],
    );
    let injected = wait_status_lines_or_exit(&mut run, 3, Duration::from_secs(30));
    if injected {
        signal_group(&run, rt::sys::SIGSTOP);
        std::thread::sleep(Duration::from_millis(102));
        signal_group(&run, rt::sys::SIGCONT);
    }
    let code = run.wait(Duration::from_secs(60)).code();
    assert_eq!(code, Some(3), "{}", run.stderr());
    let rep = run.report();
    let s = safe_stop(&rep);
    assert_eq!(s.reason, "CommandDeadlineMissed", "{s:?}");
    assert_eq!(s.plant_final_mode, "Held");
    let longest = if injected { 100.0 } else { 10.0 };
    assert!(
        rep.stalls.longest_ms >= longest,
        "injected {injected}: {:?}\n{}",
        rep.stalls,
        run.stderr()
    );
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn the_controller_stopped_for_30_ms_misses_the_deadline_after_20_plant_ticks() {
    let _g = serial();
    let prefix = unique_prefix("stopc30");
    let (code, rep, run) = run_to_end(
        &prefix,
        &["--duration", "6", "--inject", "stop:controller@2+0.03"],
    );
    assert_eq!(code, Some(3), "{}", run.stderr());
    let s = safe_stop(&rep);
    assert_eq!(s.reason, "CommandDeadlineMissed", "{s:?}");
    // safety.command_timeout_ms = 20 at 1 kHz: detected at 20 plant ticks, within one tick.
    let ticks = s.detection_ticks.expect("counted");
    assert!(
        (20..=21).contains(&ticks),
        "detected after {ticks} ticks: {s:?}"
    );
    assert_eq!(s.plant_brake_cause, "CommandTimeout", "{s:?}");
    assert_eq!(s.plant_brake_after_ticks, 20, "{s:?}");
    assert_eq!(s.plant_final_mode, "Held");
    let fault = &rep.faults_injected[0];
    assert!(fault.fired, "{fault:?}");
    assert_eq!(fault.for_s, Some(0.03), "{fault:?}");
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn the_supervisor_stopped_for_100_ms_makes_the_plant_brake_after_75_ticks() {
    let _g = serial();
    let prefix = unique_prefix("stopsup");
    let mut run = Run::start(&prefix, &["--duration", "30"]);
    wait_status_lines(&run, 2, Duration::from_secs(30));
    let estimator = child_pid(&prefix, "estimator-proc");
    run.signal(rt::sys::SIGSTOP);
    // At least 100 ms, and until the plant has braked and ended on its own (its message).
    std::thread::sleep(Duration::from_millis(100));
    wait_stderr(&run, "plant-proc: stopped", 1, Duration::from_secs(5));
    // The estimator does not end on the supervisor's silence: a supervisor that comes back finds it.
    std::thread::sleep(Duration::from_millis(200));
    assert!(
        processes_of(&prefix).contains(&estimator),
        "the estimator ended while its supervisor was stopped:\n{}",
        run.stderr()
    );
    run.signal(rt::sys::SIGCONT);
    let code = run.wait(Duration::from_secs(30)).code();
    let err = run.stderr();
    // safety.heartbeat_timeout_ms = 75: braked after 75 executed plant ticks without a heartbeat.
    assert!(
        err.contains("brake cause HeartbeatLost (after 75 ticks)"),
        "{err}"
    );
    assert_eq!(code, Some(3), "{err}");
    let rep = run.report();
    let s = safe_stop(&rep);
    assert_eq!(s.plant_brake_cause, "HeartbeatLost");
    assert_eq!(s.plant_brake_after_ticks, 75);
    assert_eq!(s.plant_final_mode, "Held");
    // Each child's end says why: the plant and the controller lost the supervisor; the estimator ran
    // on until the shutdown that followed.
    assert!(
        err.contains("plant-proc exited at") && err.contains("it lost the supervisor"),
        "{err}"
    );
    assert!(
        err.contains("estimator-proc exited at") && err.contains("ended on the supervisor's word"),
        "{err}"
    );
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn the_plant_stopped_for_100_ms_is_hung_after_75_monitor_ticks() {
    let _g = serial();
    let prefix = unique_prefix("stopplt");
    let (code, rep, run) = run_to_end(
        &prefix,
        &["--duration", "6", "--inject", "stop:plant@2+0.1"],
    );
    assert_eq!(code, Some(3), "{}", run.stderr());
    let s = safe_stop(&rep);
    assert_eq!(s.reason, "ChildHung", "{s:?}");
    assert_eq!(s.process.as_deref(), Some("plant"), "{s:?}");
    // safety.child_heartbeat_timeout_ms = 75: hung at exactly 75 monitor ticks without a state. From
    // the stop that is at most one tick more (the last state may arrive a tick after it), and may be
    // fewer: the plant's states stop when it stops, the monitor's count of ticks since the fault
    // fired can lag behind it after a late wake-up of the monitor (it counts executed ticks).
    assert_eq!(s.value, 75.0, "{s:?}");
    let ticks = s.detection_ticks.expect("counted");
    assert!(ticks <= 76, "detected {ticks} ticks after the stop: {s:?}");
    // Continued at 100 ms, the plant hears the safe stop and holds the robot.
    assert_eq!(s.plant_final_mode, "Held", "{s:?}");
    // The stop is the injected fault's, not the host's: named so, out of the host stalls and of the
    // host_stall metric.
    let injected: Vec<_> = (rep.stalls.records.iter())
        .filter(|r| r.injected.as_deref() == Some("plant"))
        .collect();
    assert_eq!(injected.len(), 1, "{:?}", rep.stalls);
    assert!(injected[0].length_ms >= 90.0, "{:?}", injected[0]);
    assert_eq!(rep.stalls.injected, 1, "{:?}", rep.stalls);
    assert_eq!(
        rep.stalls.count, rep.metrics["host_stall"].count,
        "{:?}",
        rep.stalls
    );
    // Not counted twice: no host stall over it has the plant late (the stop said once more as the
    // host's). A steal of another loop's CPU at the same time is the host's and may overlap it.
    let (from, to) = (
        injected[0].at_s,
        injected[0].at_s + injected[0].length_ms / 1e3,
    );
    assert!(
        (rep.stalls.records.iter())
            .filter(|r| r.injected.is_none())
            .filter(|r| r.at_s < to && r.at_s + r.length_ms / 1e3 > from)
            .all(|r| r.late_ms[Loop::Plant] == 0.0 && r.kind != StallKind::PlantOnly),
        "{:?}",
        rep.stalls
    );
    let err = run.stderr();
    assert!(
        err.contains("plant stopped") && err.contains("by the injected fault (SIGSTOP)"),
        "{err}"
    );
    // Said in event order: the stop (known when it ended, judged later still) before the safe
    // stop it caused, though that came first.
    let (stop, trip) = (err.find("plant stopped"), err.find("SAFE STOP at"));
    assert!(stop < trip && trip.is_some(), "{err}");
    assert!(assert_in_event_order(&err) >= 6, "{err}");
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}
