//! The step functions of the cores allocate nothing after construction (a counting global allocator).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);
static ARMED: AtomicBool = AtomicBool::new(false);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        if ARMED.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        if ARMED.load(Ordering::Relaxed) {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

use controller_proc::{AdmittanceController, ControllerInput};
use estimator_proc::{EnvironmentEstimator, ImpedanceSelector};
use plant_proc::{Plant, V2};
use robot_config::Config;

#[test]
fn core_steps_allocate_nothing() {
    let mut cfg = Config::default();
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

    ARMED.store(true, Ordering::SeqCst);
    for k in 0..3000 {
        let input = ControllerInput {
            t: s.t,
            x: [s.x.x, s.x.y],
            v: [s.v.x, s.v.y],
            f_h: [s.f_sensor.x, s.f_sensor.y],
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
    ARMED.store(false, Ordering::SeqCst);
    assert_eq!(
        ALLOCS.load(Ordering::SeqCst),
        0,
        "allocations in the step functions"
    );
    assert!(s.x.x.is_finite());
}
