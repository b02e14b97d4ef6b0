//! Closed-loop tests of the pure cores in the deterministic lockstep simulation.

use robot_config::{Config, Preset, RobustLaw};
use sim::lockstep::Lockstep;
use sim::summary::Summary;

fn run(cfg: &Config, secs: f64) -> (Vec<sim::lockstep::Record>, Summary) {
    let r = Lockstep::run(cfg, secs);
    let s = Summary::of(cfg, &r);
    (r, s)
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
    let records = Lockstep::run(&cfg, 12.0);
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
    let d = Summary::of(
        &Config::preset(Preset::Default),
        &Lockstep::run(&Config::preset(Preset::Default), 40.0),
    );
    // M_bar = 0.02 is on the unstable side at 1 kHz: W runs to its bound on one axis at least, and u
    // varies far more than in the default preset.
    assert!(
        s.axes.iter().any(|a| a.final_w >= 0.95 * a.w_d),
        "{:?}",
        s.axes
    );
    assert!(s.axes[0].u_total_variation_n_per_s > 5.0 * d.axes[0].u_total_variation_n_per_s);
}
