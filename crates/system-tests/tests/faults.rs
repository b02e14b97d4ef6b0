//! Fault injection through real paths: signals to the real processes, a NaN command on the wire, a
//! stiff wall in the physics. Each test: setup, fault, expected outcome, invariant (nothing left
//! behind, and a new run with the same prefix starts at once).

mod common;

use std::time::{Duration, Instant};

use common::*;
use ipc_types::Loop;
use rand::RngExt as _;

/// A new run of the same prefix starts at once and completes.
fn assert_relaunch(prefix: &str) {
    let mut again = Run::start(prefix, &["--duration", "1"]);
    let st = again.wait(Duration::from_secs(30));
    assert_eq!(
        st.code(),
        Some(0),
        "relaunch after the fault failed:\n{}",
        again.stderr()
    );
    drop(again);
    assert_no_trace(prefix, Duration::from_secs(2));
}

/// The dump of the last cycles: every applied torque finite and within the motor limit, named modes,
/// times exact to their printed decimals (whole periods of simulated time), and the trigger's row
/// preceded by at least four fifths of the cycles however long the stop took. Returns the rows.
fn assert_dump_sound(run: &Run) -> usize {
    let dump =
        std::fs::read_to_string(run.report_dir().join("last_cycles.csv")).expect("dump written");
    let mut lines = dump.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("no column {name} in {header:?}"))
    };
    let (i1, i2, it, im, ie) = (
        col("tau_1_n_m"),
        col("tau_2_n_m"),
        col("t_sim_s"),
        col("mode"),
        col("event"),
    );
    let limit = robot_config::Robot::default().torque_limit;
    let (mut rows, mut before_trigger, mut trigger) = (0, 0, None);
    for l in lines {
        let c: Vec<&str> = l.split(',').collect();
        for i in [i1, i2] {
            let t: f64 = c[i].parse().unwrap();
            assert!(
                t.is_finite() && t.abs() <= limit + 1e-9,
                "applied torque {t} in {l}"
            );
        }
        assert!(
            ["Running", "Braking", "Held"].contains(&c[im]),
            "mode {} in {l}",
            c[im]
        );
        let (_, decimals) = c[it].split_once('.').unwrap();
        assert_eq!(decimals.len(), 6, "{l}");
        let micros: f64 = c[it].parse::<f64>().unwrap() * 1e6;
        assert!(
            (micros - micros.round()).abs() < 1e-3 && (micros.round() as u64).is_multiple_of(1000),
            "t {} is not a whole period",
            c[it]
        );
        if c[ie] == "trigger" {
            assert!(trigger.is_none(), "two trigger rows");
            trigger = Some(rows);
        } else if trigger.is_none() {
            before_trigger += 1;
        }
        rows += 1;
    }
    assert!(rows > 0 && rows <= 500, "{rows} rows in the dump");
    assert!(trigger.is_some(), "no trigger row");
    assert!(
        before_trigger >= 400,
        "only {before_trigger} cycles before the trigger"
    );
    rows
}

#[test]
fn sigkill_of_the_controller_is_a_safe_stop_with_the_plant_held() {
    let _g = serial();
    let prefix = unique_prefix("killctl");
    let (code, rep, run) = run_to_end(
        &prefix,
        &["--duration", "6", "--inject", "kill:controller@2"],
    );
    assert_eq!(code, Some(3), "{}", run.stderr());
    assert_eq!(safe_stop_reason(&rep), "ControllerDied");
    assert_eq!(safe_stop(&rep).plant_final_mode, "Held");
    // The monitor wakes on the controller's pidfd: detected within a few of its ticks.
    assert!(
        safe_stop(&rep).detection_ticks.is_some_and(|t| t <= 5),
        "{:?}",
        rep.safe_stop
    );
    assert_dump_sound(&run);
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
    assert_relaunch(&prefix);
}

#[test]
fn sigkill_of_the_plant_is_a_safe_stop_and_the_other_children_end() {
    let _g = serial();
    let prefix = unique_prefix("killplt");
    let (code, rep, run) = run_to_end(&prefix, &["--duration", "6", "--inject", "kill:plant@2"]);
    assert_eq!(code, Some(3), "{}", run.stderr());
    assert_eq!(safe_stop_reason(&rep), "PlantDied");
    let err = run.stderr();
    assert!(
        err.contains("controller-proc: stopped") && err.contains("estimator-proc: stopped"),
        "{err}"
    );
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
    assert_relaunch(&prefix);
}

#[test]
fn a_killed_estimator_is_restarted_and_four_kills_in_10_s_stop_the_robot() {
    let _g = serial();
    let prefix = unique_prefix("killest");
    let (code, rep, run) = run_to_end(
        &prefix,
        &["--duration", "5", "--inject", "kill:estimator@2"],
    );
    assert_eq!(
        code,
        Some(0),
        "one restart is the documented recovery:\n{}",
        run.stderr()
    );
    let restarts = &rep.estimator_restarts;
    assert_eq!(restarts.len(), 1, "{restarts:?}");
    assert_eq!(restarts[0].cause, "killed-by-fault", "{restarts:?}");
    let degraded = restarts[0].degraded_s.expect("the new estimator published");
    assert!(
        degraded > 0.0 && degraded < 2.0,
        "degraded window {degraded} s"
    );
    assert!(
        rep.control.e_r_max_after_2s_mm.iter().all(|e| *e < 1.0),
        "{:?}",
        rep.control
    );
    // The restart is started off the 1 kHz monitor: the monitor allocated nothing.
    assert_eq!(
        rep.hot_loop_allocations[Loop::Monitor],
        0,
        "{:?}",
        rep.hot_loop_allocations
    );
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));

    let mut args = vec!["--duration", "8"];
    for t in ["1", "2", "3", "4"] {
        args.push("--inject");
        args.push(Box::leak(format!("kill:estimator@{t}").into_boxed_str()));
    }
    let (code, rep, run) = run_to_end(&prefix, &args);
    assert_eq!(code, Some(3), "{}", run.stderr());
    assert_eq!(safe_stop_reason(&rep), "EstimatorRestartsExhausted");
    assert_eq!(rep.estimator_restarts.len(), 4);
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
    assert_relaunch(&prefix);
}

#[test]
fn sigstop_of_the_controller_trips_the_deadline_after_the_command_timeout() {
    let _g = serial();
    let prefix = unique_prefix("stopctl");
    let (code, rep, run) = run_to_end(
        &prefix,
        &["--duration", "6", "--inject", "stop:controller@2"],
    );
    assert_eq!(code, Some(3), "{}", run.stderr());
    assert_eq!(safe_stop_reason(&rep), "CommandDeadlineMissed");
    let det = safe_stop(&rep).detection_ticks.expect("counted");
    assert!(
        (20..=21).contains(&det),
        "detection after {det} plant ticks (command timeout 20 ms = 20 ticks)"
    );
    assert_eq!(safe_stop(&rep).plant_brake_cause, "CommandTimeout");
    assert_eq!(safe_stop(&rep).plant_final_mode, "Held");
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
    assert_relaunch(&prefix);
}

#[test]
fn the_plant_brakes_by_itself_when_controller_and_supervisor_are_both_stopped() {
    let _g = serial();
    let prefix = unique_prefix("stopboth");
    let mut run = Run::start(&prefix, &["--duration", "30"]);
    // Wait for the run to be armed (the first status line).
    wait_status_lines(&run, 1, Duration::from_secs(20));
    let ctl = system_tests::processes_of(&prefix)
        .into_iter()
        .find(|(_, comm)| comm == "controller-proc")
        .map(|(pid, _)| pid)
        .expect("controller running");
    // Fault: the supervisor and the controller hang at once.
    run.signal(rt::sys::SIGSTOP);
    rt::sys::kill(ctl, rt::sys::SIGSTOP);
    std::thread::sleep(Duration::from_millis(300));
    // The controller comes back; the brake stays latched.
    rt::sys::kill(ctl, rt::sys::SIGCONT);
    wait_stderr(&run, "plant-proc: stopped", 1, Duration::from_secs(3));
    let err = run.stderr();
    assert!(
        err.contains("mode Held, brake cause CommandTimeout"),
        "{err}"
    );
    run.signal(rt::sys::SIGCONT);
    let st = run.wait(Duration::from_secs(20));
    assert_eq!(st.code(), Some(3), "{}", run.stderr());
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
    assert_relaunch(&prefix);
}

#[test]
fn a_nan_command_never_reaches_the_motors_and_stops_the_robot() {
    let _g = serial();
    let prefix = unique_prefix("nan");
    let (code, rep, run) = run_to_end(&prefix, &["--duration", "6", "--inject", "nan-command@2"]);
    assert_eq!(code, Some(3), "{}", run.stderr());
    assert_eq!(safe_stop_reason(&rep), "NonFiniteValue");
    assert_eq!(safe_stop(&rep).plant_final_mode, "Held");
    assert!(rep.control.max_abs_torque.is_finite());
    assert_dump_sound(&run);
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
    assert_relaunch(&prefix);
}

#[test]
fn a_stiff_wall_trips_the_tde_error_and_the_adaptive_gain_triggers() {
    let _g = serial();
    let prefix = unique_prefix("wall");
    let (code, rep, run) = run_to_end(&prefix, &["--duration", "9", "--inject", "wall@2"]);
    assert_eq!(code, Some(3), "{}", run.stderr());
    assert_eq!(safe_stop_reason(&rep), "TdeErrorSaturated");
    assert!(
        safe_stop(&rep).value > 2.5 && safe_stop(&rep).limit == 2.5,
        "{:?}",
        rep.safe_stop
    );
    // Contact begins when x_d,y passes 0.62 m, at about 5.24 s.
    assert!(safe_stop(&rep).at_s > 5.0, "{:?}", rep.safe_stop);
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));

    // With the TDE trigger out of the way, a deeper wall drives W to its bound.
    let cfg = write_config(
        &prefix,
        "wall.toml",
        "[safety]\ntde_error_limit = 1000.0\ntde_error_warning = 1000.0\n\
         [scenario.wall]\nat_s = 2.0\ny = 0.56\nstiffness = 20000.0\nsensed = true\n",
    );
    let (code, rep, run) = run_to_end(
        &prefix,
        &["--duration", "12", "--config", cfg.to_str().unwrap()],
    );
    assert_eq!(code, Some(3), "{}", run.stderr());
    assert_eq!(safe_stop_reason(&rep), "AdaptiveGainSaturated");
    assert!(safe_stop(&rep).value >= 0.95 * 5.0, "{:?}", rep.safe_stop);
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
    assert_relaunch(&prefix);
}

/// The lockstep runs the supervisor's own triggers: on a wall the force sensor does not see, the real
/// stack stops on the trigger `simulate` names, at the same simulated time within 50 ms.
#[test]
fn the_unsensed_wall_stops_the_real_stack_where_the_lockstep_says() {
    let _g = serial();
    let cfg = system_tests::scenario("wall-unsensed");
    let lockstep = sim::lockstep::Lockstep::run(&cfg, 9.0, sim::lockstep::OnTrip::Stop);
    let expected = lockstep.trip.expect("the lockstep trips");
    let at = expected.sim_time_s.unwrap();
    let prefix = unique_prefix("unsensed");
    let path = system_tests::scenario_path("wall-unsensed");
    let (code, rep, run) = run_to_end(
        &prefix,
        &["--duration", "9", "--config", path.to_str().unwrap()],
    );
    assert_eq!(code, Some(3), "{}", run.stderr());
    let stop = safe_stop(&rep);
    assert_eq!(stop.reason, expected.reason_name(), "{stop:?}");
    assert_eq!(stop.axis, expected.axis);
    let sim_time = stop.sim_time_s.expect("the trigger's simulated time");
    assert!(
        (sim_time - at).abs() <= 0.05,
        "the real stack tripped at {sim_time} s of simulated time, the lockstep at {at} s"
    );
    assert_eq!(stop.plant_final_mode, "Held");
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

/// A motor held at its torque limit is a warning event, and the report says how long each motor
/// spent there: the unsensed wall with the TDE-error trigger out of the way drives motor 1 into its
/// limit before the adaptive gain saturates (lockstep: 0.26 s and 0.10 s by 5.76 s).
#[test]
fn a_motor_at_its_torque_limit_is_a_warning_event_and_its_time_is_reported() {
    let _g = serial();
    let prefix = unique_prefix("saturated");
    let wall = std::fs::read_to_string(system_tests::scenario_path("wall-unsensed")).unwrap();
    let cfg = write_config(
        &prefix,
        "saturated.toml",
        &format!("{wall}\n[safety]\ntde_error_limit = 1000.0\ntde_error_warning = 1000.0\n"),
    );
    let (code, rep, run) = run_to_end(
        &prefix,
        &["--duration", "12", "--config", cfg.to_str().unwrap()],
    );
    assert_eq!(code, Some(3), "{}", run.stderr());
    assert_eq!(safe_stop_reason(&rep), "AdaptiveGainSaturated");
    assert!(
        rep.warnings.drive_saturation_warnings >= 1,
        "{:?}",
        rep.warnings
    );
    assert!(
        rep.control.saturated_s[0] >= 0.1,
        "{:?}",
        rep.control.saturated_s
    );
    let events = std::fs::read_to_string(run.report_dir().join("events.jsonl")).unwrap();
    let saturated: Vec<serde_json::Value> = (events.lines())
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|e| e["warning"] == "drive_saturated")
        .collect();
    assert!(!saturated.is_empty(), "no drive_saturated event:\n{events}");
    // At least the configured 100 ms at the limit, in plant ticks (1 kHz).
    assert!(saturated[0]["plant_ticks"].as_u64().unwrap() >= 100);
    assert!(
        run.stderr().contains("at its torque limit"),
        "{}",
        run.stderr()
    );
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

/// A controller stopped 5 ms of every 10 ms never misses 20 periods in a row (the command deadline),
/// but it misses about half of them: the missed-command rate stops the robot (issue 18).
#[test]
fn a_controller_starved_half_the_time_trips_the_missed_command_rate() {
    let _g = serial();
    let prefix = unique_prefix("starve");
    let mut run = Run::start(&prefix, &["--duration", "12"]);
    wait_status_lines(&run, 1, Duration::from_secs(20));
    let ctl = child_pid(&prefix, "controller-proc");
    let t0 = Instant::now();
    // The longest the controller was really held stopped: a stall of this test's own CPU (these VMs
    // take a vCPU away for 100 ms) can stretch one 5 ms stop past the 20 ms command deadline.
    let mut longest_stop = Duration::ZERO;
    while t0.elapsed() < Duration::from_secs(4) && !run.has_exited() {
        let stopped = Instant::now();
        rt::sys::kill(ctl, rt::sys::SIGSTOP);
        std::thread::sleep(Duration::from_millis(5));
        rt::sys::kill(ctl, rt::sys::SIGCONT);
        longest_stop = longest_stop.max(stopped.elapsed());
        std::thread::sleep(Duration::from_millis(5));
    }
    rt::sys::kill(ctl, rt::sys::SIGCONT);
    run.expect_exit(3, Duration::from_secs(30));
    let rep = run.report();
    let stop = safe_stop(&rep);
    assert_eq!(stop.plant_final_mode, "Held");
    if stop.reason == "CommandDeadlineMissed" {
        // Only when a stop really lasted past the deadline (the plant counts ticks, so 20 of them).
        assert!(
            longest_stop >= Duration::from_millis(19),
            "the deadline tripped though no stop lasted over {longest_stop:?}: {}",
            run.stderr()
        );
    } else {
        assert_eq!(stop.reason, "CommandRateLow", "{}", run.stderr());
        assert!(stop.value > 0.25 && stop.value <= 1.0, "{stop:?}");
        // The rate rises through the warning level as the window fills with the starvation.
        assert!(rep.warnings.missed_rate_warnings >= 1, "{:?}", rep.warnings);
    }
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn a_30_s_nominal_run_trips_nothing_and_warns_nothing() {
    let _g = serial();
    let (run, code) = run_nominal("nofalse", &["--duration", "30"], Duration::from_secs(90));
    let (prefix, rep) = (run.prefix.clone(), run.report());
    assert_eq!(code, Some(0), "{}", run.stderr());
    assert!(rep.safe_stop.is_none(), "{:?}", rep.safe_stop);
    assert_eq!(rep.warnings.tde_error_warnings, 0, "{:?}", rep.warnings);
    assert_eq!(rep.warnings.adaptive_gain_warnings, 0, "{:?}", rep.warnings);
    assert_eq!(rep.warnings.missed_rate_warnings, 0, "{:?}", rep.warnings);
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn a_seeded_random_campaign_of_faults_always_ends_safe() {
    let _g = serial();
    let seed = 20261213u64;
    let mut rng = system_tests::campaign_rng(seed);
    for k in 0..10 {
        let target = ["plant", "controller", "estimator"][rng.random_range(0..3)];
        let kind = ["kill", "stop"][rng.random_range(0..2)];
        let at = 1.0 + rng.random_range(0..2000) as f64 / 1000.0;
        let fault = format!("{kind}:{target}@{at:.3}");
        let prefix = unique_prefix(&format!("camp{k}"));
        let (code, rep, run) = run_to_end(&prefix, &["--duration", "4", "--inject", &fault]);
        let ctx = format!("seed {seed}, fault {k}: {fault}\n{}", run.stderr());
        if target == "estimator" {
            // The documented recovery: restarted, the run goes on.
            assert_eq!(code, Some(0), "{ctx}");
            assert_eq!(rep.estimator_restarts.len(), 1, "{ctx}");
        } else {
            assert_eq!(code, Some(3), "{ctx}");
            let reason = safe_stop_reason(&rep);
            let expected: &[&str] = match (kind, target) {
                ("kill", "plant") => &["PlantDied"],
                ("kill", _) => &["ControllerDied"],
                ("stop", "plant") => &["ChildHung"],
                _ => &["CommandDeadlineMissed"],
            };
            assert!(expected.contains(&reason), "{ctx}\nreason {reason}");
            if target == "controller" {
                assert_eq!(safe_stop(&rep).plant_final_mode, "Held", "{ctx}");
            }
        }
        drop(run);
        assert_no_trace(&prefix, Duration::from_secs(2));
    }
}
