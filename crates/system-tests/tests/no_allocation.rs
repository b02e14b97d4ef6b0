//! The step functions of the cores allocate nothing after construction (a counting global allocator).

// The one counting allocator of the project (`rt::alloc_count`): armed per thread, so the test
// harness's own allocations on other threads are never counted.
#[global_allocator]
static GLOBAL: rt::alloc_count::CountingAllocator = rt::alloc_count::CountingAllocator;

/// The count is global: the tests of this file take turns.
static TURN: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Allocations made by this thread while `f` runs.
fn allocations_in(f: impl FnOnce()) -> u64 {
    let before = rt::alloc_count::hot_allocations();
    rt::alloc_count::arm_this_thread();
    f();
    rt::alloc_count::disarm_this_thread();
    rt::alloc_count::hot_allocations() - before
}

use controller_proc::{AdmittanceController, ControllerInput};
use estimator_proc::{EnvironmentEstimator, ImpedanceSelector};
use plant_proc::{Plant, V2};
use robot_config::Config;

#[test]
fn core_steps_allocate_nothing() {
    use robot_config::{EstimatorMethod, RobustLaw};
    // Every law and estimator the cores hold: the default, the literal W law, sign(), and RLS.
    for (law, method) in [
        (RobustLaw::FrozenInBoundaryLayer, EstimatorMethod::Gradient),
        (RobustLaw::Literal, EstimatorMethod::Rls),
        (RobustLaw::Sign, EstimatorMethod::Gradient),
    ] {
        core_steps_allocate_nothing_with(law, method);
    }
}

fn core_steps_allocate_nothing_with(
    law: robot_config::RobustLaw,
    method: robot_config::EstimatorMethod,
) {
    let _turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
    let mut cfg = Config::default();
    cfg.controller.robust_law = law;
    cfg.estimator.method = method;
    cfg.scenario.noise = Some(robot_config::SensorNoise {
        force_std: 0.01,
        velocity_std: 1e-4,
        seed: 7,
    });
    cfg.scenario.wall = Some(robot_config::Wall {
        at_s: 0.5,
        y: 0.62,
        stiffness: 2e4,
        damping: 0.0,
        sensed: true,
    });
    let mut plant = Plant::new(&cfg, V2::new(0.075, 0.65));
    let mut ctrl = AdmittanceController::new(&cfg);
    let mut est = EnvironmentEstimator::new(&cfg.estimator, 1e-3);
    let sel = ImpedanceSelector::new(&cfg.estimator);
    let mut profile = sel.select(est.stiffness(), est.damping());
    let mut s = plant.sample_now();

    let n = allocations_in(|| {
        for k in 0..3000 {
            let input = ControllerInput {
                t: s.t,
                x: [s.x.x, s.x.y],
                v: [s.v.x, s.v.y],
                f_h: [s.f_sensor.x, s.f_sensor.y],
                u_applied: [s.u_applied.x, s.u_applied.y],
            };
            let u = ctrl.step(&input, &profile).map(|o| o.u).unwrap_or([0.0; 2]);
            est.update(input.x, input.v, input.f_h);
            if k % 10 == 0 {
                profile = sel.select(est.stiffness(), est.damping());
            }
            s = plant.step(u);
            if k == 2000 {
                plant.brake(plant_proc::BrakeCause::Commanded);
            }
        }
    });
    assert_eq!(
        n, 0,
        "allocations in the step functions ({law:?}, {method:?})"
    );
    assert!(s.x.x.is_finite());
}

#[test]
fn a_whole_lockstep_run_allocates_nothing_after_construction() {
    let _turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
    for preset in [
        robot_config::Preset::Default,
        robot_config::Preset::Paper,
        robot_config::Preset::Vertical,
    ] {
        let cfg = Config::preset(preset);
        let mut sim = sim::lockstep::Lockstep::new(&cfg, sim::lockstep::OnTrip::RunOn);
        let mut last = 0.0;
        let n = allocations_in(|| {
            for _ in 0..5000 {
                last = sim.step().0.x_y;
            }
        });
        assert_eq!(n, 0, "allocations in a lockstep run of {preset}");
        assert!(last.is_finite());
    }
}

#[test]
fn the_plant_driver_and_the_monitor_parts_allocate_nothing() {
    let _turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
    use ipc_types::Loop;
    use ipc_types::{Heartbeat, Process};
    use plant_proc::driver::{CommandIn, PlantDriver, TickIn};
    use supervisor::monitor::fault_schedule::FaultSchedule;
    use supervisor::monitor::observer::Observer;
    use supervisor::monitor::phase::{Phase, PhaseInputs};
    use supervisor::monitor::restart::RestartBudget;
    use supervisor::monitor::stall::StallTracker;
    use supervisor::stack::health::{ChildHealth, HangLimits};

    let cfg = Config::default();
    let mut driver = PlantDriver::new(&cfg, V2::new(0.075, 0.65));
    let faults = [robot_config::Fault {
        at_s: 0.5,
        kind: robot_config::FaultKind::NanCommand,
        target: None,
        cpu: None,
        for_s: None,
    }];
    let mut schedule = FaultSchedule::new(&faults, 1_000_000, 1_000_000);
    let limits = HangLimits {
        startup_ticks: 5000,
        hung_ticks: 75,
    };
    let mut health = ChildHealth::started(limits);
    let mut obs = Observer::new(&cfg);
    let mut tracker = StallTracker::new(50);
    let mut budget = RestartBudget::new(3, 10_000_000_000);
    let mut phase = Phase::Running;
    let hb = Heartbeat::new(Process::Plant);

    let n = allocations_in(|| {
        for k in 0..2000u64 {
            let seq = driver.state().seq;
            let mut st = *driver.tick(TickIn {
                command: Some(CommandIn {
                    seq,
                    u: [0.1, 0.0],
                    publish_ns: k,
                }),
                brake: None,
                supervisor: robot_config::silence::Silence::never(),
                ticks: if k == 700 { 40 } else { 1 },
            });
            st.tick_ns = k * 1_000_000;
            st.wake_ns = st.tick_ns + if k == 900 { 60_000_000 } else { 20_000 };
            st.next_tick_ns = st.tick_ns + 1_000_000;
            obs.on_state(&st);
            let mut c = ipc_types::ControlCommand::new();
            c.seq = st.seq;
            obs.on_command(&c);
            health.tick();
            health.on_heartbeat(hb);
            health.on_output();
            let _ = health.hung(true);
            schedule.poll(k, k, |_| {});
            let late = supervisor::monitor::stall::of_plant_state(&st, 1_000_000).is_some();
            tracker.observe(Loop::Plant, st.tick_ns, st.wake_ns, late, true);
            if k % 10 == 0 {
                let d = st.tick_ns + 500_000;
                tracker.observe(Loop::Estimator, d, d + 30_000, false, true);
            }
            let d = st.tick_ns + 500_000;
            let own = (k == 900).then_some(rt::schedule::Stall {
                deadline_ns: d,
                wake_ns: d + 60_000_000,
            });
            tracker.on_monitor_tick(d, d + 20_000, own, true);
            if k % 500 == 0 {
                let _ = budget.take(k * 1_000_000);
            }
            phase.step(PhaseInputs {
                now_ns: k,
                ..Default::default()
            });
        }
    });
    assert_eq!(n, 0, "allocations in the driver or the monitor's parts");
}
