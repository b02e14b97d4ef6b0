//! The placement plan of `realtime.auto_placement`: the plant and the controller share one CPU (an
//! isolated one when the kernel isolates any), the monitor and the estimator share another; pinned
//! loops stay where they are pinned.

use robot_config::Realtime;

fn cpus(n: usize) -> Vec<usize> {
    (0..n).collect()
}

#[test]
fn one_cpu_pins_nothing() {
    let r = Realtime::default();
    assert_eq!(r.placement(&cpus(1), &[]), [None; 4]);
    assert_eq!(r.placement(&[], &[]), [None; 4]);
}

#[test]
fn two_four_and_sixteen_cpus_put_the_pair_on_the_last_and_the_rest_on_the_first() {
    let r = Realtime::default();
    assert_eq!(
        r.placement(&cpus(2), &[]),
        [Some(1), Some(1), Some(0), Some(0)]
    );
    assert_eq!(
        r.placement(&cpus(4), &[]),
        [Some(3), Some(3), Some(0), Some(0)]
    );
    assert_eq!(
        r.placement(&cpus(16), &[]),
        [Some(15), Some(15), Some(0), Some(0)]
    );
    // A cpuset that allows only some CPUs: placed within them.
    assert_eq!(
        r.placement(&[2, 5, 9], &[]),
        [Some(9), Some(9), Some(2), Some(2)]
    );
}

#[test]
fn an_isolated_cpu_takes_the_pair_and_the_rest_stays_off_it() {
    let r = Realtime::default();
    // isolcpus=2 on a 4-CPU machine: the plant and the controller on 2, the others on 0.
    assert_eq!(
        r.placement(&cpus(4), &[2]),
        [Some(2), Some(2), Some(0), Some(0)]
    );
    // isolcpus=0-1 on 16 CPUs: the last isolated one; the others on the first non-isolated.
    assert_eq!(
        r.placement(&cpus(16), &[0, 1]),
        [Some(1), Some(1), Some(2), Some(2)]
    );
    // Every allowed CPU isolated: still two different CPUs.
    assert_eq!(
        r.placement(&cpus(2), &[0, 1]),
        [Some(1), Some(1), Some(0), Some(0)]
    );
    // An isolated CPU the process may not use is not taken.
    assert_eq!(
        r.placement(&[0, 1], &[3]),
        [Some(1), Some(1), Some(0), Some(0)]
    );
}

#[test]
fn pinned_loops_stay_and_auto_placement_off_pins_only_them() {
    let r = Realtime {
        monitor_cpu: Some(1),
        ..Realtime::default()
    };
    assert_eq!(
        r.placement(&cpus(4), &[]),
        [Some(3), Some(3), Some(0), Some(1)]
    );
    let r = Realtime {
        auto_placement: false,
        plant_cpu: Some(2),
        ..Realtime::default()
    };
    assert_eq!(r.placement(&cpus(4), &[]), [Some(2), None, None, None]);
}
