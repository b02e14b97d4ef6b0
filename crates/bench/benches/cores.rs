//! Criterion benches of the real-time steps: controller step, estimator step (one sample and one 100 Hz
//! period of 10 samples), one plant period (10 RK4 sub-steps), and the whole lockstep period.

use std::hint::black_box;

use controller_proc::{AdmittanceController, ControllerInput};
use criterion::{Criterion, criterion_group, criterion_main};
use estimator_proc::{EnvironmentEstimator, ImpedanceSelector};
use plant_proc::{Plant, V2};
use robot_config::Config;

fn benches(c: &mut Criterion) {
    let cfg = Config::default();
    let sel = ImpedanceSelector::new(&cfg.estimator);
    let profile = sel.select([0.8; 2], [0.5; 2]);

    let mut ctrl = AdmittanceController::new(&cfg);
    let mut k = 0u64;
    c.bench_function("controller step", |b| {
        b.iter(|| {
            k += 1;
            let t = k as f64 * 1e-3;
            let input = ControllerInput {
                t,
                x: [0.075 + 1e-4 * (t * 7.0).sin(), 0.65],
                v: [0.1, 1e-4 * t.cos()],
                f_h: [-0.1, -0.52],
                u_applied: [0.1, 0.52],
            };
            black_box(ctrl.step(black_box(&input), &profile))
        })
    });

    let mut est = EnvironmentEstimator::new(&cfg.estimator, 1e-3);
    c.bench_function("estimator update (one sample)", |b| {
        b.iter(|| black_box(est.update(black_box([0.1, 0.6]), [0.05, -0.02], [-0.105, -0.47])))
    });
    c.bench_function("estimator period (10 samples + selection)", |b| {
        b.iter(|| {
            for _ in 0..10 {
                est.update(black_box([0.1, 0.6]), [0.05, -0.02], [-0.105, -0.47]);
            }
            black_box(sel.select(est.stiffness(), est.damping()))
        })
    });

    let mut plant = Plant::new(&cfg, V2::new(0.075, 0.65));
    c.bench_function("plant period (10 RK4 sub-steps)", |b| {
        b.iter(|| {
            if (plant.position() - V2::new(0.075, 0.65)).norm() > 0.05 {
                plant.set_state(V2::new(0.075, 0.65), V2::zeros());
            }
            black_box(plant.step(black_box([0.5, -0.3])))
        })
    });

    let mut sim = sim::lockstep::Lockstep::new(&cfg, sim::lockstep::OnTrip::RunOn);
    c.bench_function("lockstep period (all three cores)", |b| {
        b.iter(|| black_box(sim.step()))
    });
}

criterion_group!(cores, benches);
criterion_main!(cores);
