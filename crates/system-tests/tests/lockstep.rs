//! Closed-loop tests of the pure cores in the deterministic lockstep simulation.

use robot_config::{Config, Preset, RobustLaw};
use sim::lockstep::{Lockstep, OnTrip};
use sim::summary::Summary;

/// A run for study: the triggers are watched, and the run goes on after one trips.
fn run(cfg: &Config, secs: f64) -> (Vec<sim::lockstep::Record>, Summary) {
    let r = Lockstep::run(cfg, secs, OnTrip::RunOn);
    let s = Summary::of(cfg, &r);
    (r.records, s)
}

#[test]
fn default_preset_tracks_within_theorem_2_and_does_not_chatter() {
    let cfg = Config::preset(Preset::Default);
    let (records, s) = run(&cfg, 40.0);
    assert!(s.all_finite && s.ended_running);
    let bound = cfg.controller.mu / cfg.controller.k[0];
    for r in records.iter().filter(|r| r.t >= 2.0) {
        assert!(
            r.e_r_x.abs() < bound && r.e_r_y.abs() < bound,
            "t {}: e_r outside mu/k",
            r.t
        );
    }
    for a in &s.axes {
        assert!(a.e_r_rms_mm < 0.2, "e_r RMS {} mm", a.e_r_rms_mm);
        assert!(a.e_r_max_mm < 0.5, "e_r max {} mm", a.e_r_max_mm);
        assert!(
            a.u_total_variation_n_per_s < 10.0,
            "TV(u) {}",
            a.u_total_variation_n_per_s
        );
        assert!(a.final_w < cfg.safety.gain_warning_ratio * cfg.controller.w_d);
        assert!(a.max_tde_error_mean_armed < cfg.safety.tde_error_warning);
    }
    // The sign() baseline chatters: at least 5 times the total variation on every axis.
    let mut sign = cfg.clone();
    sign.controller.robust_law = RobustLaw::Sign;
    let (_, b) = run(&sign, 40.0);
    for i in 0..2 {
        assert!(
            b.axes[i].u_total_variation_n_per_s >= 5.0 * s.axes[i].u_total_variation_n_per_s,
            "axis {i}: sign {} vs default {}",
            b.axes[i].u_total_variation_n_per_s,
            s.axes[i].u_total_variation_n_per_s
        );
    }
}

#[test]
fn every_estimate_is_within_5_percent_of_the_truth_by_10_s() {
    let cfg = Config::preset(Preset::Default);
    let (records, _) = run(&cfg, 12.0);
    for r in records.iter().filter(|r| r.t >= 10.0) {
        for (v, truth) in [
            (r.k_hat_x, 0.8),
            (r.k_hat_y, 0.8),
            (r.d_hat_x, 0.5),
            (r.d_hat_y, 0.5),
        ] {
            assert!(
                (v - truth).abs() <= 0.05 * truth,
                "t {}: {v} vs {truth}",
                r.t
            );
        }
    }
}

#[test]
fn rls_estimator_converges_in_well_under_a_second() {
    let mut cfg = Config::preset(Preset::Default);
    cfg.estimator.method = robot_config::EstimatorMethod::Rls;
    let (_, s) = run(&cfg, 5.0);
    for a in &s.axes {
        assert!(
            a.k_settling_5pct_s.unwrap() < 1.0 && a.d_settling_5pct_s.unwrap() < 1.0,
            "{a:?}"
        );
        assert!(a.e_r_max_after_2s_mm < 1.0);
    }
}

#[test]
fn paper_preset_runs_finite_and_shows_its_limit_cycle() {
    let cfg = Config::preset(Preset::Paper);
    let (_, s) = run(&cfg, 40.0);
    assert!(s.all_finite, "non-finite value in the paper preset");
    let (_, d) = run(&Config::preset(Preset::Default), 40.0);
    // M_bar = 0.02 is on the unstable side at 1 kHz: W runs to its bound on one axis at least, and u
    // varies far more than in the default preset.
    assert!(
        s.axes.iter().any(|a| a.final_w >= 0.95 * a.w_d),
        "{:?}",
        s.axes
    );
    assert!(s.axes[0].u_total_variation_n_per_s > 5.0 * d.axes[0].u_total_variation_n_per_s);
}

/// The figures of merit one preset is guarded at, per axis: e_r RMS and max (mm), TV(u) (N/s),
/// final W (m/s^2), k_hat and d_hat settling to 5 % (s; None: never, not guarded), e_im RMS (N).
struct Figures {
    e_r_rms_mm: f64,
    e_r_max_mm: f64,
    tv: f64,
    final_w: f64,
    k5: Option<f64>,
    d5: Option<f64>,
    e_im_rms: f64,
}

/// Every guarded figure of `s` is within 0.8x-1.2x of the measured one (within a floor of it for
/// figures that are 0): a change of 20 % either way fails, a figure that collapses too.
fn assert_guarded(name: &str, s: &Summary, measured: [Figures; 2]) {
    for (i, m) in measured.iter().enumerate() {
        let a = &s.axes[i];
        let check = |what: &str, got: f64, was: f64, floor: f64| {
            assert!(
                got <= 1.2 * was + floor && got >= 0.8 * was - floor,
                "{name} axis {i}: {what} {got} is outside 0.8x-1.2x of the measured {was}"
            );
        };
        check("e_r RMS (mm)", a.e_r_rms_mm, m.e_r_rms_mm, 0.0);
        check("e_r max (mm)", a.e_r_max_mm, m.e_r_max_mm, 0.0);
        check("TV(u) (N/s)", a.u_total_variation_n_per_s, m.tv, 0.0);
        check("final W", a.final_w, m.final_w, 1e-3);
        check("e_im RMS (N)", a.e_im_rms_n, m.e_im_rms, 0.0);
        for (what, got, was) in [
            ("k_hat 5 % settling (s)", a.k_settling_5pct_s, m.k5),
            ("d_hat 5 % settling (s)", a.d_settling_5pct_s, m.d5),
        ] {
            match (got, was) {
                (Some(got), Some(was)) => check(what, got, was, 0.0),
                (None, None) => {}
                (got, was) => panic!("{name} axis {i}: {what} {got:?}, measured {was:?}"),
            }
        }
    }
}

/// Measured with `simulate --preset <p> --no-stop` (40 s) at the commit that set these guards.
#[test]
fn the_figures_of_every_preset_are_guarded_within_20_percent_either_way() {
    let f = |e_r_rms_mm, e_r_max_mm, tv, final_w, k5, d5, e_im_rms| Figures {
        e_r_rms_mm,
        e_r_max_mm,
        tv,
        final_w,
        k5,
        d5,
        e_im_rms,
    };
    let cases = [
        (
            Preset::Default,
            [
                f(
                    0.03664,
                    0.1336,
                    3.372,
                    0.7398,
                    Some(2.19),
                    Some(5.66),
                    0.01928,
                ),
                f(0.0919, 0.3019, 1.131, 0.0, Some(3.24), Some(6.85), 0.01492),
            ],
        ),
        (
            Preset::Paper,
            [
                f(0.1048, 0.5424, 68.7, 10.0, None, None, 0.209),
                f(0.04777, 0.2076, 24.36, 7.378, Some(10.19), None, 0.1332),
            ],
        ),
        (
            Preset::Vertical,
            [
                f(
                    0.0608,
                    0.1204,
                    6.847,
                    0.5285,
                    Some(2.19),
                    Some(5.65),
                    0.01222,
                ),
                f(0.1303, 0.2723, 3.379, 0.0, Some(3.24), Some(6.83), 0.00895),
            ],
        ),
        (
            Preset::Paper10k,
            [
                f(0.03329, 0.1249, 3.496, 0.8525, None, None, 0.01939),
                f(0.05523, 0.2215, 1.232, 0.1331, Some(10.19), None, 0.01487),
            ],
        ),
    ];
    for (preset, measured) in cases {
        let (_, s) = run(&Config::preset(preset), 40.0);
        assert!(s.all_finite, "{preset}");
        assert_guarded(&preset.to_string(), &s, measured);
    }
}

#[test]
fn the_vertical_plane_holds_the_robot_against_gravity_within_theorem_2() {
    let cfg = Config::preset(Preset::Vertical);
    assert!(cfg.robot.gravity);
    let (records, s) = run(&cfg, 40.0);
    let bound = cfg.controller.mu / cfg.controller.k[0];
    let limit = cfg.robot.torque_limit;
    for r in &records {
        assert_eq!(r.mode, 0, "t {}: the drive braked", r.t);
        // The torque limit is never reached (the commanded torque is never clipped).
        assert!(
            r.tau_1.abs() < 0.9 * limit && r.tau_2.abs() < 0.9 * limit,
            "t {}: torques {} {}",
            r.t,
            r.tau_1,
            r.tau_2
        );
        if r.t >= 2.0 {
            assert!(
                r.e_r_x.abs() < bound && r.e_r_y.abs() < bound,
                "t {}: e_r [{}, {}] outside mu/k",
                r.t,
                r.e_r_x,
                r.e_r_y
            );
        }
    }
    for a in &s.axes {
        assert!(
            a.e_r_rms_mm < 0.3,
            "e_r RMS over 20-40 s {} mm",
            a.e_r_rms_mm
        );
        // No trigger: the TDE error and the adaptive gain stay below their limits.
        assert!(a.max_tde_error_mean_armed < cfg.safety.tde_error_limit);
        assert!(a.final_w < cfg.safety.gain_limit_ratio * cfg.controller.w_d);
    }
    // Gravity is really there: the y axis carries the robot's weight.
    assert!(
        s.axes[1].max_abs_u > 30.0,
        "max |u_y| {}",
        s.axes[1].max_abs_u
    );
}

/// The set-valued Coulomb friction is integrated faithfully in `default` and in `paper` (where the
/// joints reverse at the 7 Hz limit cycle): ten times more integration steps change TV(u), the TDE
/// error and e_d over 20-40 s by under 2 % (measured: under 0.2 %).
#[test]
fn the_friction_is_integrated_faithfully_in_default_and_paper() {
    for preset in [Preset::Default, Preset::Paper] {
        let cfg = Config::preset(preset);
        let mut finer = cfg.clone();
        finer.timing.rk4_substeps = cfg.timing.rk4_substeps * 10;
        let (_, a) = run(&cfg, 40.0);
        let (_, b) = run(&finer, 40.0);
        for i in 0..2 {
            let rel = |x: f64, y: f64| (x - y).abs() / y.abs().max(1e-12);
            let (p, q) = (&a.axes[i], &b.axes[i]);
            for (what, change) in [
                (
                    "TV(u)",
                    rel(p.u_total_variation_n_per_s, q.u_total_variation_n_per_s),
                ),
                ("eps RMS", rel(p.tde_error_rms, q.tde_error_rms)),
                ("e_d RMS", rel(p.e_d_rms_mm, q.e_d_rms_mm)),
            ] {
                assert!(
                    change < 0.02,
                    "{preset} axis {i}: {what} changes by {:.2} % with 10x the steps",
                    change * 100.0
                );
            }
        }
    }
}

/// The frequency of the largest spectral peak of `u` above 2 Hz over t in [20, 40] s, Hz.
fn dominant_frequency(
    records: &[sim::lockstep::Record],
    u: impl Fn(&sim::lockstep::Record) -> f64,
) -> f64 {
    let w: Vec<(f64, f64)> = records
        .iter()
        .filter(|r| r.t >= 20.0)
        .map(|r| (r.t, u(r)))
        .collect();
    let mean = w.iter().map(|p| p.1).sum::<f64>() / w.len() as f64;
    let power = |f: f64| {
        let (mut c, mut s) = (0.0, 0.0);
        for (t, v) in &w {
            let ph = 2.0 * std::f64::consts::PI * f * t;
            c += (v - mean) * ph.cos();
            s += (v - mean) * ph.sin();
        }
        c * c + s * s
    };
    (40..=600)
        .map(|k| k as f64 * 0.05)
        .max_by(|a, b| power(*a).total_cmp(&power(*b)))
        .unwrap()
}

/// Measured at 7.2 Hz with the set-valued Coulomb friction (6.85 Hz with the 1e-4 rad/s smoothing before it,
/// 8-9 Hz with the 0.01 rad/s smoothing before that).
#[test]
fn the_paper_preset_limit_cycles_near_7_hz() {
    let cfg = Config::preset(Preset::Paper);
    let (records, _) = run(&cfg, 40.0);
    let f = dominant_frequency(&records, |r| r.u_x);
    assert!((6.0..=8.0).contains(&f), "u_x peaks at {f} Hz");
}

/// The paper's own parameters at the rate they need (`paper-10k`): no limit cycle, and over 20-40 s
/// e_r RMS under 0.2 mm and TV(u) under 10 N/s per axis, W below its bound. (Measured: e_r RMS
/// about 0.03 / 0.05 mm, TV(u) 3.5 / 1.2 N/s, W at most 0.85 of w_d = 10.)
#[test]
fn the_paper_preset_at_10_khz_tracks_without_a_limit_cycle() {
    let cfg = Config::preset(Preset::Paper10k);
    assert_eq!((cfg.timing.period_us, cfg.timing.rk4_substeps), (100, 1));
    assert_eq!(cfg.controller.m_bar, [0.02, 0.02]);
    let (records, s) = run(&cfg, 40.0);
    assert!(s.all_finite && s.ended_running, "{s:?}");
    let late: Vec<&sim::lockstep::Record> = records.iter().filter(|r| r.t >= 20.0).collect();
    for (axis, e, u, w) in [
        (
            "x",
            &(|r: &sim::lockstep::Record| r.e_r_x) as &dyn Fn(&sim::lockstep::Record) -> f64,
            &(|r: &sim::lockstep::Record| r.u_x) as &dyn Fn(&sim::lockstep::Record) -> f64,
            &(|r: &sim::lockstep::Record| r.w_x) as &dyn Fn(&sim::lockstep::Record) -> f64,
        ),
        ("y", &|r| r.e_r_y, &|r| r.u_y, &|r| r.w_y),
    ] {
        let rms_mm =
            1e3 * (late.iter().map(|r| e(r).powi(2)).sum::<f64>() / late.len() as f64).sqrt();
        let span = late.last().unwrap().t - late[0].t;
        let tv = late
            .windows(2)
            .map(|p| (u(p[1]) - u(p[0])).abs())
            .sum::<f64>()
            / span;
        let w_max = records.iter().map(w).fold(0.0, f64::max);
        assert!(rms_mm < 0.2, "{axis}: e_r RMS {rms_mm} mm over 20-40 s");
        assert!(tv < 10.0, "{axis}: TV(u) {tv} N/s over 20-40 s");
        assert!(
            w_max < 0.95 * cfg.controller.w_d,
            "{axis}: W reached {w_max}"
        );
    }
    // The 1 kHz paper preset's 7 Hz limit cycle is gone: u varies at least 5x less than there.
    let (records_1k, _) = run(&Config::preset(Preset::Paper), 40.0);
    let tv_of = |rs: &[sim::lockstep::Record]| {
        rs.windows(2)
            .filter(|p| p[0].t >= 20.0)
            .map(|p| (p[1].u_x - p[0].u_x).abs())
            .sum::<f64>()
            / 20.0
    };
    assert!(
        tv_of(&records) * 5.0 < tv_of(&records_1k),
        "10 kHz TV(u) {} against 1 kHz {}",
        tv_of(&records),
        tv_of(&records_1k)
    );
}
