//! The process table is whole and consistent: every process has a row with a policy, ports, a hang
//! limit, a placement, a start and report entries; every service a process reads has one writer.

use ipc_types::{Loop, PerLoop, PerProcess, Process, Service};
use robot_config::processes::{
    self, OnDeath, OnHang, OnSupervisorSilence, PROCESSES, Port, spec, start_order,
};
use robot_config::{Config, Realtime};

/// Who publishes each service: one process, or the supervisor (None).
fn writers(s: Service) -> Vec<Option<Process>> {
    let mut w: Vec<Option<Process>> = (Process::ALL.into_iter())
        .filter(|p| spec(*p).ports.contains(&Port::Publishes(s)))
        .map(Some)
        .collect();
    if processes::SUPERVISOR_PUBLISHES.contains(&s) {
        w.push(None);
    }
    w
}

#[test]
fn every_process_has_a_row_with_a_policy_ports_and_a_hang_limit() {
    let cfg = Config::default();
    for p in Process::ALL {
        let row = spec(p);
        assert_eq!(row.process, p, "the row of {p:?} is in its place");
        // It heartbeats, hears the supervisor, and is judged hung within a configured limit.
        assert!(
            row.ports.contains(&Port::Publishes(Service::Heartbeat(p))),
            "{p:?}"
        );
        assert!(
            row.ports.contains(&Port::Reads(Service::SupervisorCommand)),
            "{p:?}"
        );
        let hang_ms = row.hang_limit.ms(&cfg.safety);
        assert!(hang_ms >= cfg.safety.child_heartbeat_timeout_ms, "{p:?}");
        // A process that is killed when hung must not be one whose death stops the robot (the kill
        // would be a safe stop by another name); only such a process runs on when its supervisor goes
        // silent.
        let critical = row.policy.on_death == OnDeath::SafeStop;
        if row.policy.on_hang == OnHang::Kill {
            assert!(!critical, "{p:?}");
        }
        if row.policy.on_supervisor_silence == OnSupervisorSilence::RunOn {
            assert!(!critical, "{p:?}");
        }
        // A data channel for what it publishes besides its heartbeats, and only then.
        assert_eq!(row.topic.is_some(), row.publishes_output(), "{p:?}");
        if let Some(topic) = row.topic {
            assert!(topic.starts_with('/'), "{p:?}");
            assert_eq!(processes::of_topic(topic), Some((p, false)));
        }
        assert_eq!(row.heartbeat_topic, format!("/heartbeats/{}", p.name()));
        assert_eq!(processes::of_topic(row.heartbeat_topic), Some((p, true)));
    }
    let mut topics: Vec<&str> = (PROCESSES.values())
        .flat_map(|r| r.topic.into_iter().chain([r.heartbeat_topic]))
        .collect();
    topics.extend([processes::STATUS_TOPIC, processes::EVENTS_TOPIC]);
    let mut unique = topics.clone();
    unique.sort_unstable();
    unique.dedup();
    assert_eq!(
        unique.len(),
        topics.len(),
        "recording topics are distinct: {topics:?}"
    );
}

#[test]
fn every_service_a_process_reads_or_listens_to_has_exactly_one_writer() {
    for p in Process::ALL {
        for port in spec(p).ports {
            let s = match port {
                Port::Reads(s) | Port::Listens(s) => *s,
                Port::Publishes(_) | Port::Notifies(_) => continue,
            };
            assert_eq!(writers(s).len(), 1, "{s:?}, read by {p:?}");
            if let Port::Listens(s) = port {
                let notified = (Process::ALL.into_iter())
                    .filter(|q| spec(*q).ports.contains(&Port::Notifies(*s)))
                    .count();
                assert_eq!(notified, 1, "the event {s:?} {p:?} waits on");
            }
        }
    }
}

#[test]
fn the_start_order_starts_each_process_once_after_those_it_needs() {
    let order = start_order();
    assert_eq!(order.len(), Process::COUNT);
    for p in Process::ALL {
        let at = order.iter().position(|x| *x == p).expect("started");
        for needed in spec(p).starts_after {
            assert!(
                order.iter().position(|x| x == needed).unwrap() < at,
                "{p:?} after {needed:?}"
            );
        }
    }
    assert_eq!(
        order,
        vec![
            Process::Plant,
            Process::Estimator,
            Process::Controller,
            Process::Bridge
        ]
    );
}

#[test]
fn every_loop_has_its_settings_a_placement_and_report_entries() {
    let r = Realtime::default();
    let plan = r.placement(&[0, 1], &[]);
    for l in Loop::ALL {
        // Its priority and CPU fields, by the names validation uses.
        // A real-time loop has a SCHED_FIFO priority; one that is not (the bridge) has none.
        let real_time = processes::asks_real_time(l);
        match r.priority(l) {
            Some(v) => assert!(real_time && (1..=99).contains(&v), "{l:?}"),
            None => assert!(!real_time, "{l:?}"),
        }
        let field = Realtime::field(l, "cpu");
        let toml = format!(
            "[realtime]\n{} = 5000\n",
            field.trim_start_matches("realtime.")
        );
        let e =
            Config::from_preset_and_toml(robot_config::Preset::Default, &toml, "t").unwrap_err();
        assert!(e.to_string().contains(&field), "{e}");
        // Placed on two CPUs, and in the report under its name.
        assert!(plan[l].is_some(), "{l:?}");
    }
    // The loops that judge each other within 75 ms share the control CPU; the others do not.
    for l in Loop::ALL {
        let control = robot_config::processes::on_control_cpu(l);
        assert_eq!(plan[l] == plan[Loop::Plant], control, "{l:?}");
    }
    let json = serde_json::to_value(PerLoop::from_fn(|l| l as u8)).unwrap();
    for l in Loop::ALL {
        assert_eq!(json[l.name()], l as u8, "{json}");
    }
    let json = serde_json::to_value(PerProcess::from_fn(|p| p.name())).unwrap();
    assert_eq!(json.as_object().unwrap().len(), Process::COUNT, "{json}");
}

/// Each child is held to its row's ports at start-up (`rt::task::run`, through
/// `processes::check_ports`): a port it opens that the row does not declare, or one the row declares
/// that it does not open, is refused by name; its row's ports, in any order, pass.
#[test]
fn a_child_is_held_to_exactly_its_rows_ports() {
    use robot_config::processes::check_ports;
    for p in Process::ALL {
        let mut row: Vec<Port> = spec(p).ports.to_vec();
        assert_eq!(check_ports(p, &row), Ok(()), "{p:?}");
        row.reverse();
        assert_eq!(check_ports(p, &row), Ok(()), "{p:?}");
        // One it does not declare: the controller's command, opened by anybody else.
        let extra = if p == Process::Controller {
            Port::Publishes(Service::ImpedanceProfile)
        } else {
            Port::Publishes(Service::ControlCommand)
        };
        let mut more = row.clone();
        more.push(extra);
        let e = check_ports(p, &more).unwrap_err();
        assert_eq!((e.undeclared, e.unopened.len()), (vec![extra], 0), "{p:?}");
        // One it leaves out.
        let missing = row.pop().unwrap();
        let e = check_ports(p, &row).unwrap_err();
        assert!(e.to_string().contains(p.binary()), "{e}");
        assert_eq!(
            (e.undeclared.len(), e.unopened),
            (0, vec![missing]),
            "{p:?}"
        );
    }
}

/// A restart is data: a row marks a process Restart with a budget (fields of the config) and what it
/// resumes from, and its task must support that resume (`Task::RESUMES`, checked when each child is
/// compiled by `supports_restart`): a row marked Restart for a task with no resume support fails.
#[test]
fn a_row_marked_restart_needs_its_tasks_resume_support_and_a_budget() {
    use robot_config::processes::{Resume, supports_restart};
    let cfg = Config::default();
    for p in Process::ALL {
        let row = spec(p);
        let Some(r) = row.policy.on_death.restart() else {
            // No restart asks for nothing, whatever the task supports.
            assert!(supports_restart(row, &[]), "{p:?}");
            continue;
        };
        assert!(r.budget.max(&cfg.safety) > 0, "{p:?}");
        assert!(r.budget.window_s(&cfg.safety) > 0.0, "{p:?}");
        // A process that is restarted is not one whose death stops the robot.
        assert_ne!(row.policy.on_hang, OnHang::SafeStop, "{p:?}");
        assert!(!supports_restart(row, &[]), "{p:?}: no resume support");
        assert!(supports_restart(row, &[r.resume]), "{p:?}");
    }
    // The estimator resumes from its last estimates; the plant, marked Restart, would not build: its
    // task supports no resume.
    let est = spec(Process::Estimator).policy.on_death.restart().unwrap();
    assert_eq!(est.resume, Resume::LastEstimate);
    let mut plant = *spec(Process::Plant);
    plant.policy.on_death = OnDeath::Restart(est);
    assert!(!supports_restart(&plant, &[]));
    assert!(!supports_restart(&plant, &[Resume::Afresh]));
    assert!(supports_restart(
        &plant,
        &[Resume::Afresh, Resume::LastEstimate]
    ));
}

/// The priority order, the stall classifier's sources and the loops with a configured phase are the
/// table's: the plant preempts the controller, the controller the monitor and every slower loop; the
/// loops on their own clocks (not the controller, woken by the plant's states) are the ones whose
/// lateness the supervisor sees.
#[test]
fn the_priority_order_and_the_stall_sources_come_from_the_table() {
    let mut order = processes::priority_order();
    order.sort_unstable();
    assert_eq!(
        order,
        vec![
            (Loop::Plant, Loop::Controller),
            (Loop::Controller, Loop::Estimator),
            (Loop::Controller, Loop::Monitor),
        ]
    );
    assert_eq!(
        processes::STALL_SOURCES,
        [Loop::Plant, Loop::Estimator, Loop::Monitor]
    );
    for l in Loop::ALL {
        assert_eq!(
            processes::on_its_own_clock(l),
            processes::STALL_SOURCES.contains(&l),
            "{l:?}"
        );
        // Every real-time loop but the plant (the clock itself) is preempted by another; one that is
        // not real-time (the bridge, SCHED_OTHER) is below them all by its scheduling class.
        let preempted = order.iter().any(|(_, low)| *low == l);
        let real_time = processes::asks_real_time(l);
        assert_eq!(preempted, l != Loop::Plant && real_time, "{l:?}");
    }
}

/// `cargo test --workspace` builds a package's binary only for that package's integration tests, and the
/// system tests start every process's binary: a process crate without a `tests/` test that names its
/// binary would pass here (where the binaries are built) and fail on a clean clone.
#[test]
fn every_processs_crate_has_an_integration_test_that_builds_its_binary() {
    let crates = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    for p in Process::ALL {
        let tests = crates.join(p.binary()).join("tests");
        let named = std::fs::read_dir(&tests)
            .unwrap_or_else(|e| panic!("{}: {e}", tests.display()))
            .filter_map(|f| std::fs::read_to_string(f.ok()?.path()).ok())
            .any(|text| text.contains(&format!("CARGO_BIN_EXE_{}", p.binary())));
        assert!(named, "no test in {} names its binary", tests.display());
    }
}
