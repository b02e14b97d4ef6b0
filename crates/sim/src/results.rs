//! `simulate results`: every lockstep figure that docs/RESULTS.md publishes, computed by this binary.
//! The lockstep is deterministic, so the published block is exact, and a test holds the file to it.

use robot_config::{Config, DriveHold, Preset};

use crate::lockstep::{Lockstep, OnTrip};
use crate::summary::{AxisSummary, Summary};

/// The line that opens the generated block in a Markdown file.
pub const BEGIN: &str = "<!-- simulate results: begin. Written by `simulate results --write docs/RESULTS.md`; \
                         edit the generator (crates/sim/src/results.rs), not this block. -->";
/// The line that closes it.
pub const END: &str = "<!-- simulate results: end -->";

/// Simulated duration of every case, s; the figures are over its second half unless said.
pub const DURATION_S: f64 = 40.0;

/// The stress scenarios, compiled in so the figures do not depend on the working directory.
const WALL_SENSED: &str = include_str!("../../../configs/wall-sensed.toml");
const WALL_UNSENSED: &str = include_str!("../../../configs/wall-unsensed.toml");
const VERTICAL_PAYLOAD: &str = include_str!("../../../configs/vertical-payload.toml");

/// Why the block could not be put into a file.
#[derive(Debug, thiserror::Error)]
pub enum BlockError {
    #[error("it has no line `{0}`: put the two marker lines where the block goes")]
    NoMarker(&'static str),
}

/// One lockstep case: its name in the tables and its configuration.
struct Case {
    cfg: Config,
}

fn preset(p: Preset) -> Config {
    Config::preset(p)
}

fn scenario(text: &str, edit: impl FnOnce(&mut Config)) -> Config {
    let mut cfg = Config::from_preset_and_toml(Preset::Default, text, "configs")
        .expect("the shipped scenario configs are valid (tested in scenarios.rs)");
    edit(&mut cfg);
    cfg
}

/// An unlimited drive, and a force limit the unsensed wall's 568 N stays under.
fn unlimited(cfg: &mut Config) {
    cfg.robot.torque_limited = false;
    cfg.safety.max_command_force = 10_000.0;
}

/// The perturbations of the chaotic case: viscous friction 0.2 + k 1e-5 N m s/rad, k = -5..=5.
const PERTURBATIONS: std::ops::RangeInclusive<i32> = -5..=5;

/// `paper` in the vertical plane with the viscous friction moved by `k` 1e-5 and the drive's hold.
fn vertical_paper(k: i32, hold: DriveHold) -> Config {
    let mut cfg = preset(Preset::Paper);
    cfg.robot.gravity = true;
    cfg.robot.viscous_friction += f64::from(k) * 1e-5;
    cfg.robot.drive_hold = hold;
    cfg
}

/// Runs every case on the machine's cores; the figures do not depend on the order or the threads.
fn run_all(cases: Vec<Case>) -> Vec<Summary> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let next = std::sync::atomic::AtomicUsize::new(0);
    let slots: Vec<std::sync::OnceLock<Summary>> =
        cases.iter().map(|_| std::sync::OnceLock::new()).collect();
    std::thread::scope(|s| {
        for _ in 0..threads.min(cases.len()) {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(case) = cases.get(i) else { break };
                    let run = Lockstep::run(&case.cfg, DURATION_S, OnTrip::RunOn);
                    let _ = slots[i].set(Summary::of(&case.cfg, &run));
                }
            });
        }
    });
    slots
        .into_iter()
        .map(|s| s.into_inner().expect("every case ran"))
        .collect()
}

/// A settling time in words.
fn settled(o: Option<f64>) -> String {
    o.map_or_else(|| "never".into(), |v| format!("{v:.2}"))
}

/// The first trip of a run that ran on, in words.
fn trip(s: &Summary) -> String {
    match &s.would_trip {
        None => "none".into(),
        Some(t) => format!(
            "{} {:.3} s ({}, {:.2})",
            t.reason,
            t.at_s,
            t.axis.map_or("-", |a| ["x", "y"][a]),
            t.value
        ),
    }
}

fn row(cells: impl IntoIterator<Item = String>) -> String {
    let cells: Vec<String> = cells.into_iter().collect();
    format!("| {} |\n", cells.join(" | "))
}

fn header(cells: &[&str]) -> String {
    row(cells.iter().map(|c| c.to_string())) + &row(cells.iter().map(|_| "---".to_string()))
}

/// The per-axis rows of the presets' table.
type AxisRow = (&'static str, fn(&AxisSummary) -> String);
const PRESET_ROWS: [AxisRow; 10] = [
    ("e_r RMS (mm)", |a| format!("{:.4}", a.e_r_rms_mm)),
    ("e_r max (mm)", |a| format!("{:.3}", a.e_r_max_mm)),
    ("e_d RMS (mm)", |a| format!("{:.4}", a.e_d_rms_mm)),
    ("e_im RMS / max (N)", |a| {
        format!("{:.3} / {:.3}", a.e_im_rms_n, a.e_im_max_n)
    }),
    ("k_hat to 5 % / 1 % (s)", |a| {
        format!(
            "{} / {}",
            settled(a.k_settling_5pct_s),
            settled(a.k_settling_1pct_s)
        )
    }),
    ("d_hat to 5 % / 1 % (s)", |a| {
        format!(
            "{} / {}",
            settled(a.d_settling_5pct_s),
            settled(a.d_settling_1pct_s)
        )
    }),
    ("total variation of u (N/s)", |a| {
        format!("{:.2}", a.u_total_variation_n_per_s)
    }),
    ("final W / w_d (m/s^2)", |a| {
        format!("{:.3} / {}", a.final_w, a.w_d)
    }),
    ("max 10 ms mean of abs(eps), armed (m/s^2)", |a| {
        format!("{:.3}", a.max_tde_error_mean_armed)
    }),
    ("max abs(u) (N)", |a| format!("{:.2}", a.max_abs_u)),
];

const PRESETS: [(&str, Preset); 4] = [
    ("default", Preset::Default),
    ("paper", Preset::Paper),
    ("vertical", Preset::Vertical),
    ("paper-10k", Preset::Paper10k),
];

fn presets_table(s: &[Summary]) -> String {
    let mut cols = vec![""];
    let names: Vec<String> = PRESETS
        .iter()
        .flat_map(|(n, _)| [format!("{n} x"), format!("{n} y")])
        .collect();
    cols.extend(names.iter().map(String::as_str));
    let mut t = header(&cols);
    for (name, f) in PRESET_ROWS {
        t += &row(std::iter::once(name.to_string())
            .chain(s.iter().flat_map(|s| [f(&s.axes[0]), f(&s.axes[1])])));
    }
    t += &row(
        std::iter::once("time at the torque limit, motor 1 / 2 (s)".to_string()).chain(
            s.iter()
                .flat_map(|s| s.saturated_s.map(|v| format!("{v:.3}"))),
        ),
    );
    t += &row(std::iter::once("first trip (run on)".to_string())
        .chain(s.iter().flat_map(|s| [trip(s), String::new()])));
    t
}

fn desired_force_table(s: &[Summary], names: &[&str]) -> String {
    let mut t = header(&[
        "",
        "e_d RMS x / y (mm)",
        "f_e - f_d RMS x / y (N)",
        "e_r RMS x / y (mm)",
    ]);
    for (name, s) in names.iter().zip(s) {
        let [x, y] = &s.axes;
        t += &row([
            name.to_string(),
            format!("{:.4} / {:.4}", x.e_d_rms_mm, y.e_d_rms_mm),
            format!("{:.4} / {:.4}", x.force_error_rms_n, y.force_error_rms_n),
            format!("{:.4} / {:.4}", x.e_r_rms_mm, y.e_r_rms_mm),
        ]);
    }
    t
}

fn scenarios_table(s: &[Summary], names: &[&str]) -> String {
    let mut t = header(&[
        "scenario",
        "first trip (sim time, axis, value)",
        "time at the limit, motor 1 / 2 (s)",
        "saturation warnings",
        "e_r max x / y (mm)",
        "max abs(u) x / y (N)",
    ]);
    for (name, s) in names.iter().zip(s) {
        let [x, y] = &s.axes;
        t += &row([
            name.to_string(),
            trip(s),
            format!("{:.3} / {:.3}", s.saturated_s[0], s.saturated_s[1]),
            s.warnings.drive_saturation_warnings.to_string(),
            format!("{:.3} / {:.3}", x.e_r_max_mm, y.e_r_max_mm),
            format!("{:.0} / {:.0}", x.max_abs_u, y.max_abs_u),
        ]);
    }
    t
}

fn substeps_table(s: &[Summary], names: &[(&str, u32)]) -> String {
    let mut t = header(&[
        "preset",
        "sub-steps",
        "TV(u) x / y (N/s)",
        "e_r RMS x / y (mm)",
        "e_r max x / y (mm)",
    ]);
    for ((name, n), s) in names.iter().zip(s) {
        let [x, y] = &s.axes;
        t += &row([
            format!("`{name}`"),
            n.to_string(),
            format!(
                "{:.2} / {:.2}",
                x.u_total_variation_n_per_s, y.u_total_variation_n_per_s
            ),
            format!("{:.4} / {:.4}", x.e_r_rms_mm, y.e_r_rms_mm),
            format!("{:.4} / {:.4}", x.e_r_max_mm, y.e_r_max_mm),
        ]);
    }
    t
}

/// Mean, sample standard deviation, smallest and largest.
fn spread(v: &[f64]) -> (f64, f64, f64, f64) {
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
    let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    (mean, sd, lo, hi)
}

fn ensemble_table(torque: &[Summary], force: &[Summary]) -> String {
    let mut t = header(&[
        "drive holds over a period",
        "TV(u) x, mean / sd / range (N/s)",
        "TV(u) y, mean / sd (N/s)",
    ]);
    for (name, s) in [
        ("the motor torques (default)", torque),
        (
            "the Cartesian force u (`robot.drive_hold = \"force\"`)",
            force,
        ),
    ] {
        let tv = |i: usize| -> Vec<f64> {
            s.iter()
                .map(|s| s.axes[i].u_total_variation_n_per_s)
                .collect()
        };
        let (mx, sx, lo, hi) = spread(&tv(0));
        let (my, sy, _, _) = spread(&tv(1));
        t += &row([
            name.to_string(),
            format!("{mx:.1} / {sx:.1} / {lo:.1}-{hi:.1}"),
            format!("{my:.1} / {sy:.1}"),
        ]);
    }
    t
}

/// The sub-step counts compared with each preset's own (preset, sub-steps per period).
const SUBSTEPS: [(Preset, u32); 6] = [
    (Preset::Paper, 2),
    (Preset::Paper, 10),
    (Preset::Default, 2),
    (Preset::Default, 10),
    (Preset::Paper10k, 2),
    (Preset::Paper10k, 5),
];

/// Every case, in the order [`render`] splits them: the presets, f_d the other way for `default`
/// and `paper`, the five stress scenarios, the sub-steps, the two ensembles of the chaotic case.
fn cases() -> Vec<Config> {
    use robot_config::DesiredForce::{Estimated, Model};
    let with_force = |p: Preset, f: robot_config::DesiredForce| {
        let mut c = preset(p);
        c.controller.desired_force = f;
        c
    };
    let with_substeps = |p: Preset, n: u32| {
        let mut c = preset(p);
        c.timing.rk4_substeps = n;
        c
    };
    let mut cfgs: Vec<Config> = PRESETS.iter().map(|(_, p)| preset(*p)).collect();
    cfgs.push(with_force(Preset::Default, Model));
    cfgs.push(with_force(Preset::Paper, Estimated));
    cfgs.push(scenario(WALL_SENSED, |_| {}));
    cfgs.push(scenario(WALL_UNSENSED, |_| {}));
    cfgs.push(scenario(WALL_UNSENSED, unlimited));
    cfgs.push(scenario(VERTICAL_PAYLOAD, |_| {}));
    cfgs.push(scenario(VERTICAL_PAYLOAD, unlimited));
    cfgs.extend(SUBSTEPS.iter().map(|(p, n)| with_substeps(*p, *n)));
    for hold in [DriveHold::Torque, DriveHold::Force] {
        cfgs.extend(PERTURBATIONS.map(|k| vertical_paper(k, hold)));
    }
    cfgs
}

/// The whole generated block, markers included.
pub fn render() -> String {
    let desired = [
        "default, estimated (its default)",
        "default, model",
        "paper, model (its default)",
        "paper, estimated",
    ];
    let scenarios = [
        "`wall-sensed`",
        "`wall-unsensed`, 50 N m",
        "`wall-unsensed`, unlimited",
        "`vertical-payload`, 50 N m",
        "`vertical-payload`, unlimited",
    ];
    let substeps = SUBSTEPS;
    let cfgs = cases();
    let s = run_all(cfgs.into_iter().map(|cfg| Case { cfg }).collect());
    let (presets, rest) = s.split_at(PRESETS.len());
    let (alt, rest) = rest.split_at(2);
    let (stress, rest) = rest.split_at(scenarios.len());
    let (sub, rest) = rest.split_at(substeps.len());
    let (torque, force) = rest.split_at(PERTURBATIONS.count());
    let desired_runs = [
        presets[0].clone(),
        alt[0].clone(),
        presets[1].clone(),
        alt[1].clone(),
    ];
    let mut sub_runs = vec![sub[0].clone(), presets[1].clone(), sub[1].clone()];
    sub_runs.extend([sub[2].clone(), presets[0].clone(), sub[3].clone()]);
    sub_runs.extend([presets[3].clone(), sub[4].clone(), sub[5].clone()]);
    let default_substeps = preset(Preset::Default).timing.rk4_substeps;
    let substeps_10k = preset(Preset::Paper10k).timing.rk4_substeps;
    let sub_names = [
        ("paper", substeps[0].1),
        ("paper", default_substeps),
        ("paper", substeps[1].1),
        ("default", substeps[2].1),
        ("default", default_substeps),
        ("default", substeps[3].1),
        ("paper-10k", substeps_10k),
        ("paper-10k", substeps[4].1),
        ("paper-10k", substeps[5].1),
    ];
    format!(
        "{BEGIN}\n\n\
         The presets, {DURATION_S} s each, run on past any trip (`./target/release/simulate --preset P \
         --no-stop`); figures over the second half unless said:\n\n{}\n\
         f_d by the model against by the estimates (`controller.desired_force`):\n\n{}\n\
         The stress scenarios (`./target/release/simulate --config configs/<scenario>.toml --no-stop`; \"unlimited\": \
         `robot.torque_limited = false` and `safety.max_command_force = 10000`):\n\n{}\n\
         The integration's sub-steps per period (`timing.rk4_substeps`; {default_substeps} is the \
         default, {substeps_10k} in `paper-10k`):\n\n{}\n\
         `paper` in the vertical plane (`robot.gravity = true`), the viscous friction 0.2 + k 1e-5 N m \
         s/rad for k = -5..5 (11 runs per row):\n\n{}\n{END}\n",
        presets_table(presets),
        desired_force_table(&desired_runs, &desired),
        scenarios_table(stress, &scenarios),
        substeps_table(&sub_runs, &sub_names),
        ensemble_table(torque, force),
    )
}

/// `text` with its block (from the line [`BEGIN`] to the line [`END`]) replaced by `block`.
pub fn replace_block(text: &str, block: &str) -> Result<String, BlockError> {
    let (start, end) = block_span(text)?;
    Ok(format!("{}{block}{}", &text[..start], &text[end..]))
}

/// The generated block that `text` holds, markers included.
pub fn published_block(text: &str) -> Result<&str, BlockError> {
    let (start, end) = block_span(text)?;
    Ok(&text[start..end])
}

/// Byte span of the block: from the start of the BEGIN line to after the END line's newline.
fn block_span(text: &str) -> Result<(usize, usize), BlockError> {
    let start = text.find(BEGIN).ok_or(BlockError::NoMarker(BEGIN))?;
    let end_at = text[start..]
        .find(END)
        .map(|i| start + i)
        .ok_or(BlockError::NoMarker(END))?;
    let mut end = end_at + END.len();
    if text[end..].starts_with('\n') {
        end += 1;
    }
    Ok((start, end))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_block_is_replaced_between_its_markers_and_nothing_else_moves() {
        let text = format!("before\n{BEGIN}\nold\n{END}\nafter\n");
        let new = replace_block(&text, &format!("{BEGIN}\nnew\n{END}\n")).unwrap();
        assert_eq!(new, format!("before\n{BEGIN}\nnew\n{END}\nafter\n"));
        assert_eq!(
            published_block(&new).unwrap(),
            format!("{BEGIN}\nnew\n{END}\n")
        );
        assert!(matches!(
            published_block("no markers"),
            Err(BlockError::NoMarker(_))
        ));
    }
}
