//! The figures of merit of a lockstep run (`summary.json`).

use robot_config::Config;
use serde::Serialize;

use crate::lockstep::{Record, Run};
use triggers::{Trip, Warnings, WindowedMean};

/// Per-axis figures.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct AxisSummary {
    /// e_r RMS and max over the second half of the run, mm.
    pub e_r_rms_mm: f64,
    pub e_r_max_mm: f64,
    /// max |e_r| after the first 2 s, mm, and Theorem 2's bound mu/k, mm.
    pub e_r_max_after_2s_mm: f64,
    pub theorem2_bound_mm: f64,
    /// Time after which the estimate stays within 5 % / 1 % of the truth (null: never).
    pub k_settling_5pct_s: Option<f64>,
    pub k_settling_1pct_s: Option<f64>,
    pub d_settling_5pct_s: Option<f64>,
    pub d_settling_1pct_s: Option<f64>,
    /// The same for the other estimator method, run open-loop on the same samples.
    pub alt_k_settling_5pct_s: Option<f64>,
    pub alt_d_settling_5pct_s: Option<f64>,
    /// Total variation of u over the second half, per second, N/s.
    pub u_total_variation_n_per_s: f64,
    /// Final adaptive gain W_ii, m/s^2, and its bound w_d.
    pub final_w: f64,
    pub w_d: f64,
    /// Largest |eps_i| of one period, and largest causal windowed mean of |eps_i| after the arm delay.
    pub max_tde_error: f64,
    pub max_tde_error_mean_armed: f64,
    /// Largest |u_i|, N.
    pub max_abs_u: f64,
    /// RMS of eps_i over the second half, m/s^2.
    pub tde_error_rms: f64,
    /// Impedance error e_im (Fig. 7) RMS and max over the second half, N.
    pub e_im_rms_n: f64,
    pub e_im_max_n: f64,
    /// Desired trajectory tracking error e_d = x_d - x (Fig. 8) RMS over the second half, mm.
    pub e_d_rms_mm: f64,
    /// Force tracking error f_e - f_d (Fig. 8) RMS over the second half, N.
    pub force_error_rms_n: f64,
}

/// The first trigger of the supervisor's that the run tripped: the real stack would have stopped here.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct WouldTrip {
    /// The stop reason as the supervisor's report names it (`TdeErrorSaturated`, ...).
    pub reason: String,
    /// Simulated time of the data that tripped it, s.
    pub at_s: f64,
    pub axis: Option<usize>,
    /// The value that crossed, and its limit.
    pub value: f64,
    pub limit: f64,
}

impl WouldTrip {
    fn of(t: &Trip) -> WouldTrip {
        WouldTrip {
            reason: t.reason_name(),
            at_s: t.sim_time_s.unwrap_or(f64::NAN),
            axis: t.axis,
            value: t.value,
            limit: t.limit,
        }
    }
}

/// The whole summary.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Summary {
    pub preset: String,
    pub estimator: String,
    pub duration_s: f64,
    pub periods: usize,
    /// Every recorded value was finite.
    pub all_finite: bool,
    /// The drive ended running (not braking or held).
    pub ended_running: bool,
    /// The first of the supervisor's triggers the run tripped (null: none). Unless the run was
    /// told to run on (`simulate --no-stop`), the plant braked there and the run ended once held.
    pub would_trip: Option<WouldTrip>,
    /// Whether the run went on after a trip (`--no-stop`).
    pub ran_on_after_trip: bool,
    /// The triggers' warnings (TDE error, adaptive gain, drive saturation), as the supervisor counts.
    pub warnings: Warnings,
    /// Time motor 1 / 2 spent at its torque limit, s.
    pub saturated_s: [f64; 2],
    pub axes: [AxisSummary; 2],
    /// Simulated seconds per wall-clock second (filled by the caller, who owns the clock).
    pub real_time_factor: Option<f64>,
}

fn settling(
    records: &[Record],
    value: impl Fn(&Record) -> f64,
    truth: f64,
    tol: f64,
) -> Option<f64> {
    let band = tol * truth.abs();
    let mut last_out = None;
    for (i, r) in records.iter().enumerate() {
        if (value(r) - truth).abs() > band {
            last_out = Some(i);
        }
    }
    match last_out {
        None => Some(records.first().map(|r| r.t).unwrap_or(0.0)),
        Some(i) if i + 1 < records.len() => Some(records[i + 1].t),
        Some(_) => None,
    }
}

impl Summary {
    pub fn of(cfg: &Config, run: &Run) -> Summary {
        let records = &run.records[..];
        let n = records.len();
        let dt = cfg.timing.period_s();
        let saturated =
            |f: fn(&Record) -> u8| records.iter().map(|r| f64::from(f(r))).sum::<f64>() * dt;
        let dur = records.last().map(|r| r.t).unwrap_or(0.0)
            - records.first().map(|r| r.t).unwrap_or(0.0);
        Summary {
            preset: cfg.preset.to_string(),
            estimator: format!("{:?}", cfg.estimator.method).to_lowercase(),
            duration_s: dur,
            periods: n,
            all_finite: all_finite(records),
            ended_running: records.last().map(|r| r.mode == 0).unwrap_or(false),
            would_trip: run.trip.as_ref().map(WouldTrip::of),
            ran_on_after_trip: run.trip.is_some() && records.last().is_some_and(|r| r.mode == 0),
            warnings: run.warnings,
            saturated_s: [saturated(|r| r.saturated_1), saturated(|r| r.saturated_2)],
            axes: [
                AxisSummary::of(cfg, records, 0),
                AxisSummary::of(cfg, records, 1),
            ],
            real_time_factor: None,
        }
    }

    /// A short table for the terminal.
    pub fn table(&self) -> String {
        let mut s = format!(
            "lockstep run: preset {}, estimator {}, {:.1} s, {} periods{}\n",
            self.preset,
            self.estimator,
            self.duration_s,
            self.periods,
            self.real_time_factor
                .map(|r| format!(", real-time factor {r:.0}x"))
                .unwrap_or_default()
        );
        s += &rt::table::render(
            ["", "x", "y"],
            ROWS.iter()
                .map(|(name, g)| [name.to_string(), g(&self.axes[0]), g(&self.axes[1])]),
        );
        s += &format!(
            "time at the torque limit: motor 1 {:.3} s, motor 2 {:.3} s; warnings: TDE error {}, \
             adaptive gain {}, drive saturated {}\n",
            self.saturated_s[0],
            self.saturated_s[1],
            self.warnings.tde_error_warnings,
            self.warnings.adaptive_gain_warnings,
            self.warnings.drive_saturation_warnings
        );
        s += &match &self.would_trip {
            None => "the supervisor's triggers: none tripped\n".to_string(),
            Some(t) => format!(
                "the supervisor's triggers: {} at {:.3} s{}{}{}\n",
                t.reason,
                t.at_s,
                t.axis
                    .map_or(String::new(), |a| format!(" on {}", ["x", "y"][a])),
                triggers::safety::Trip::value_text(t.value, t.limit),
                if self.ran_on_after_trip {
                    "; run on (--no-stop)"
                } else {
                    "; the plant braked there, as in the real stack"
                }
            ),
        };
        s += &format!(
            "all values finite: {}; drive ended running: {}\n",
            self.all_finite, self.ended_running
        );
        s
    }
}
/// A settling time in words.
fn settled(o: Option<f64>) -> String {
    o.map(|v| format!("{v:.2}"))
        .unwrap_or_else(|| "never".into())
}

/// One row of the table: its name, and an axis's figure in words.
type Row = (&'static str, fn(&AxisSummary) -> String);

/// The rows of the table, in order.
const ROWS: [Row; 14] = [
    ("e_r RMS, second half (mm)", |a| {
        format!("{:.4}", a.e_r_rms_mm)
    }),
    ("e_r max, second half (mm)", |a| {
        format!("{:.4}", a.e_r_max_mm)
    }),
    ("e_r max after 2 s / bound mu/k (mm)", |a| {
        format!("{:.2}/{:.2}", a.e_r_max_after_2s_mm, a.theorem2_bound_mm)
    }),
    ("k_hat settles to 5 % / 1 % (s)", |a| {
        format!(
            "{}/{}",
            settled(a.k_settling_5pct_s),
            settled(a.k_settling_1pct_s)
        )
    }),
    ("d_hat settles to 5 % / 1 % (s)", |a| {
        format!(
            "{}/{}",
            settled(a.d_settling_5pct_s),
            settled(a.d_settling_1pct_s)
        )
    }),
    ("other estimator k/d to 5 % (s)", |a| {
        format!(
            "{}/{}",
            settled(a.alt_k_settling_5pct_s),
            settled(a.alt_d_settling_5pct_s)
        )
    }),
    ("total variation of u (N/s)", |a| {
        format!("{:.2}", a.u_total_variation_n_per_s)
    }),
    ("max |u| (N)", |a| format!("{:.2}", a.max_abs_u)),
    ("final W / w_d (m/s^2)", |a| {
        format!("{:.3}/{:.1}", a.final_w, a.w_d)
    }),
    ("max |eps| (m/s^2)", |a| format!("{:.3}", a.max_tde_error)),
    ("max 10 ms mean |eps|, armed (m/s^2)", |a| {
        format!("{:.3}", a.max_tde_error_mean_armed)
    }),
    ("eps RMS, second half (m/s^2)", |a| {
        format!("{:.4}", a.tde_error_rms)
    }),
    ("e_im RMS / max, second half (N)", |a| {
        format!("{:.4}/{:.3}", a.e_im_rms_n, a.e_im_max_n)
    }),
    ("e_d (mm) / f_e - f_d (N), RMS 2nd half", |a| {
        format!("{:.4}/{:.4}", a.e_d_rms_mm, a.force_error_rms_n)
    }),
];

impl AxisSummary {
    /// The figures of axis `i` (0 = x, 1 = y): over the second half of the run unless said.
    fn of(cfg: &Config, records: &[Record], i: usize) -> AxisSummary {
        let n = records.len();
        let half = &records[n / 2..];
        let after2 = records.iter().filter(|r| r.t >= 2.0);
        let half_dur = (half.len().max(1)) as f64 * cfg.timing.period_s();
        let window = (cfg.safety.tde_window_ms as f64 * 1e-3 / cfg.timing.period_s())
            .round()
            .max(1.0) as usize;
        let pick = |a: [f64; 2]| a[i];
        let e_r = |r: &Record| pick([r.e_r_x, r.e_r_y]);
        let u = |r: &Record| pick([r.u_x, r.u_y]);
        let eps = |r: &Record| pick([r.tde_error_x, r.tde_error_y]);
        let rms_of = |f: &dyn Fn(&Record) -> f64| {
            (half.iter().map(|r| f(r).powi(2)).sum::<f64>() / half.len().max(1) as f64).sqrt()
        };
        let e_im = |r: &Record| pick([r.e_im_x, r.e_im_y]);
        let e_d = |r: &Record| pick([r.e_d_x, r.e_d_y]);
        let force_error = |r: &Record| pick([r.f_e_x - r.f_d_x, r.f_e_y - r.f_d_y]);
        let rms = rms_of(&e_r);
        let tv: f64 = half.windows(2).map(|w| (u(&w[1]) - u(&w[0])).abs()).sum();
        let mut mean = WindowedMean::new(window);
        let mut max_mean: f64 = 0.0;
        for r in records {
            let m = mean.push(eps(r).abs());
            if r.t >= cfg.safety.tde_arm_delay_s {
                max_mean = max_mean.max(m);
            }
        }
        let (k_true, d_true) = (cfg.environment.stiffness[i], cfg.environment.damping[i]);
        let k_hat = |r: &Record| [r.k_hat_x, r.k_hat_y][i];
        let d_hat = |r: &Record| [r.d_hat_x, r.d_hat_y][i];
        let k_alt = |r: &Record| [r.k_hat_alt_x, r.k_hat_alt_y][i];
        let d_alt = |r: &Record| [r.d_hat_alt_x, r.d_hat_alt_y][i];
        AxisSummary {
            e_r_rms_mm: rms * 1e3,
            e_r_max_mm: half.iter().map(|r| e_r(r).abs()).fold(0.0, f64::max) * 1e3,
            e_r_max_after_2s_mm: after2.clone().map(|r| e_r(r).abs()).fold(0.0, f64::max) * 1e3,
            theorem2_bound_mm: cfg.controller.mu / cfg.controller.k[i] * 1e3,
            k_settling_5pct_s: settling(records, k_hat, k_true, 0.05),
            k_settling_1pct_s: settling(records, k_hat, k_true, 0.01),
            d_settling_5pct_s: settling(records, d_hat, d_true, 0.05),
            d_settling_1pct_s: settling(records, d_hat, d_true, 0.01),
            alt_k_settling_5pct_s: settling(records, k_alt, k_true, 0.05),
            alt_d_settling_5pct_s: settling(records, d_alt, d_true, 0.05),
            u_total_variation_n_per_s: tv / half_dur,
            final_w: records.last().map(|r| pick([r.w_x, r.w_y])).unwrap_or(0.0),
            w_d: cfg.controller.w_d,
            max_tde_error: records.iter().map(|r| eps(r).abs()).fold(0.0, f64::max),
            max_tde_error_mean_armed: max_mean,
            max_abs_u: records.iter().map(|r| u(r).abs()).fold(0.0, f64::max),
            tde_error_rms: rms_of(&eps),
            e_im_rms_n: rms_of(&e_im),
            e_im_max_n: half.iter().map(|r| e_im(r).abs()).fold(0.0, f64::max),
            e_d_rms_mm: rms_of(&e_d) * 1e3,
            force_error_rms_n: rms_of(&force_error),
        }
    }
}

/// Every value of every record is finite.
fn all_finite(records: &[Record]) -> bool {
    records.iter().all(|r| {
        [
            r.x_x,
            r.x_y,
            r.u_x,
            r.u_y,
            r.e_r_x,
            r.e_r_y,
            r.w_x,
            r.w_y,
            r.tde_error_x,
            r.tde_error_y,
            r.k_hat_x,
            r.k_hat_y,
            r.d_hat_x,
            r.d_hat_y,
            r.tau_1,
            r.tau_2,
        ]
        .iter()
        .all(|v| v.is_finite())
    })
}
