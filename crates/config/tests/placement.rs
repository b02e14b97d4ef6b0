//! The placement plan of `realtime.auto_placement`: the plant, the controller and the monitor share
//! one CPU (an isolated one when the kernel isolates any), the estimator and the bridge run on
//! another (the arrays are in loop order: plant, controller, estimator, bridge, monitor); pinned
//! loops stay where they are pinned.

use robot_config::Realtime;

fn cpus(n: usize) -> Vec<usize> {
    (0..n).collect()
}

#[test]
fn one_cpu_pins_nothing() {
    let r = Realtime::default();
    assert_eq!(r.placement(&cpus(1), &[]).0, [None; 5]);
    assert_eq!(r.placement(&[], &[]).0, [None; 5]);
}

#[test]
fn two_four_and_sixteen_cpus_put_the_loops_on_the_last_and_the_estimator_on_the_first() {
    let r = Realtime::default();
    assert_eq!(
        r.placement(&cpus(2), &[]).0,
        [Some(1), Some(1), Some(0), Some(0), Some(1)]
    );
    assert_eq!(
        r.placement(&cpus(4), &[]).0,
        [Some(3), Some(3), Some(0), Some(0), Some(3)]
    );
    assert_eq!(
        r.placement(&cpus(16), &[]).0,
        [Some(15), Some(15), Some(0), Some(0), Some(15)]
    );
    // A cpuset that allows only some CPUs: placed within them.
    assert_eq!(
        r.placement(&[2, 5, 9], &[]).0,
        [Some(9), Some(9), Some(2), Some(2), Some(9)]
    );
}

#[test]
fn an_isolated_cpu_takes_the_loops_and_the_estimator_stays_off_it() {
    let r = Realtime::default();
    // isolcpus=2 on a 4-CPU machine: the plant, the controller and the monitor on 2, the estimator on 0.
    assert_eq!(
        r.placement(&cpus(4), &[2]).0,
        [Some(2), Some(2), Some(0), Some(0), Some(2)]
    );
    // isolcpus=0-1 on 16 CPUs: the last isolated one; the estimator on the first non-isolated.
    assert_eq!(
        r.placement(&cpus(16), &[0, 1]).0,
        [Some(1), Some(1), Some(2), Some(2), Some(1)]
    );
    // Every allowed CPU isolated: still two different CPUs.
    assert_eq!(
        r.placement(&cpus(2), &[0, 1]).0,
        [Some(1), Some(1), Some(0), Some(0), Some(1)]
    );
    // An isolated CPU the process may not use is not taken.
    assert_eq!(
        r.placement(&[0, 1], &[3]).0,
        [Some(1), Some(1), Some(0), Some(0), Some(1)]
    );
}

#[test]
fn pinned_loops_stay_and_auto_placement_off_pins_only_them() {
    let r = Realtime {
        monitor_cpu: Some(1),
        ..Realtime::default()
    };
    assert_eq!(
        r.placement(&cpus(4), &[]).0,
        [Some(3), Some(3), Some(0), Some(0), Some(1)]
    );
    let r = Realtime {
        auto_placement: false,
        plant_cpu: Some(2),
        ..Realtime::default()
    };
    assert_eq!(
        r.placement(&cpus(4), &[]).0,
        [Some(2), None, None, None, None]
    );
}

#[test]
fn the_control_cpus_are_those_of_the_plant_the_controller_and_the_monitor() {
    let r = Realtime {
        plant_cpu: Some(3),
        controller_cpu: Some(3),
        monitor_cpu: Some(1),
        estimator_cpu: Some(0),
        bridge_cpu: Some(2),
        ..Realtime::default()
    };
    assert_eq!(r.control_cpus(), vec![1, 3]);
    assert_eq!(Realtime::default().control_cpus(), Vec::<usize>::new());
}
