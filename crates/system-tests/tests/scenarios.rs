//! The stress scenarios of `configs/` in lockstep: the supervisor's own triggers trip where the real
//! stack would stop, the drive's saturation is reported, an unlimited drive tracks, the brake holds
//! the robot's weight, and the wall never pulls.

use ipc_types::DriveMode;
use plant_proc::environment::environment_force;
use plant_proc::{Plant, V2};
use robot_config::Config;
use sim::lockstep::{Lockstep, OnTrip, Run};
use sim::summary::Summary;
use system_tests::scenario;

fn run(cfg: &Config, secs: f64, on_trip: OnTrip) -> (Run, Summary) {
    let r = Lockstep::run(cfg, secs, on_trip);
    let s = Summary::of(cfg, &r);
    (r, s)
}

/// The drive of the paper's simulation: no torque limit, and no limit on the command either.
fn unlimited(mut cfg: Config) -> Config {
    cfg.robot.torque_limited = false;
    cfg.safety.max_command_force = 1e4;
    cfg
}

/// A wall the force sensor does not see: the TDE error saturates as contact begins (x_d,y passes
/// 0.62 m at about 5.24 s), and the lockstep stops there as the real stack does: the plant brakes,
/// is held, and the run ends early.
#[test]
fn the_unsensed_wall_trips_the_tde_error_trigger_as_contact_begins() {
    let cfg = scenario("wall-unsensed");
    let (r, s) = run(&cfg, 40.0, OnTrip::Stop);
    let t = s.would_trip.as_ref().expect("a trip");
    assert_eq!(t.reason, "TdeErrorSaturated", "{t:?}");
    assert!(t.value > t.limit && t.limit == cfg.safety.tde_error_limit);
    assert!((5.2..5.4).contains(&t.at_s), "tripped at {} s", t.at_s);
    let last = r.records.last().unwrap();
    assert_eq!(last.mode, DriveMode::Held.wire());
    assert!(last.t < t.at_s + 2.0, "ran on to {} s", last.t);
    assert!(!s.ended_running && !s.ran_on_after_trip);
}

/// Run on past the trip (`--no-stop`), the unsensed wall holds motor 1 at its limit for seconds,
/// which the summary reports and the triggers warn about; an unlimited drive never saturates.
#[test]
fn run_on_the_unsensed_wall_saturates_motor_1_and_says_for_how_long() {
    let cfg = scenario("wall-unsensed");
    let (r, s) = run(&cfg, 40.0, OnTrip::RunOn);
    assert_eq!(
        s.would_trip.as_ref().map(|t| t.reason.as_str()),
        Some("TdeErrorSaturated")
    );
    assert!(s.ran_on_after_trip && r.records.len() == 40_000);
    // Measured 6.68 s and 0.28 s.
    assert!(
        (5.0..8.5).contains(&s.saturated_s[0]),
        "motor 1 {} s",
        s.saturated_s[0]
    );
    assert!(s.saturated_s[1] < 1.0, "motor 2 {} s", s.saturated_s[1]);
    assert!(
        s.warnings.drive_saturation_warnings >= 1,
        "{:?}",
        s.warnings
    );
    let counted = r.records.iter().filter(|r| r.saturated_1 == 1).count() as f64 * 1e-3;
    assert!((counted - s.saturated_s[0]).abs() < 1e-9);

    let (_, u) = run(&unlimited(cfg), 40.0, OnTrip::RunOn);
    assert_eq!(u.saturated_s, [0.0, 0.0]);
    assert_eq!(u.warnings.drive_saturation_warnings, 0);
    assert!(u.ended_running);
    // The limited drive loses the trajectory by tens of mm; the unlimited one tracks.
    assert!(s.axes[0].e_r_max_mm > 30.0, "{}", s.axes[0].e_r_max_mm);
    assert!(u.axes[0].e_r_max_mm < 1.0, "{}", u.axes[0].e_r_max_mm);
}

/// A 2 kg payload in the vertical plane: the step trips the TDE error as it lands (10 s); run on,
/// motor 2 spends seconds at its limit (measured 5.66 s), and without the limit it never does and
/// the robot tracks within 0.2 mm RMS.
#[test]
fn a_2_kg_payload_in_the_vertical_plane_saturates_motor_2_and_the_summary_says_for_how_long() {
    let cfg = scenario("vertical-payload");
    assert!(cfg.robot.gravity);
    let (_, s) = run(&cfg, 40.0, OnTrip::RunOn);
    let t = s.would_trip.as_ref().expect("a trip");
    assert_eq!(t.reason, "TdeErrorSaturated");
    assert!((10.0..10.1).contains(&t.at_s), "{t:?}");
    assert!(
        (4.5..7.0).contains(&s.saturated_s[1]),
        "motor 2 {} s",
        s.saturated_s[1]
    );
    assert_eq!(s.saturated_s[0], 0.0);
    let (_, u) = run(&unlimited(cfg), 40.0, OnTrip::RunOn);
    assert_eq!(u.saturated_s, [0.0, 0.0]);
    for a in &u.axes {
        assert!(a.e_r_rms_mm < 0.2, "{a:?}");
    }
}

/// The controlled stop carries the robot's weight: stopped at the payload's trip in the vertical
/// plane, it decelerates and is held within a few mm of where it braked, instead of falling.
#[test]
fn the_brake_holds_the_robot_up_in_the_vertical_plane() {
    let cfg = scenario("vertical-payload");
    let (r, s) = run(&cfg, 40.0, OnTrip::Stop);
    let at = s.would_trip.as_ref().expect("a trip").at_s;
    let braked = r.records.iter().find(|r| r.t >= at).unwrap();
    let last = r.records.last().unwrap();
    assert_eq!(last.mode, DriveMode::Held.wire());
    let moved = ((last.x_x - braked.x_x).powi(2) + (last.x_y - braked.x_y).powi(2)).sqrt();
    assert!(
        moved < 0.02,
        "moved {moved} m between the brake and the hold"
    );
    assert!(last.t < at + 1.0, "held only at {} s", last.t);
}

/// The wall pushes, never pulls: its force is max(0, k penetration + d penetration rate), so a robot
/// leaving it fast feels no adhesion. Driven into a damped wall and pulled back out, the wall's
/// force on the robot is never toward the wall, while the damping alone would have pulled on the
/// way out.
#[test]
fn the_wall_never_pulls_the_robot_back() {
    let mut cfg = Config::default();
    cfg.scenario.wall = Some(robot_config::Wall {
        at_s: 0.0,
        y: 0.62,
        stiffness: 2e4,
        damping: 400.0,
        sensed: true,
    });
    let mut p = Plant::new(&cfg, V2::new(0.075, 0.60));
    let (mut pushed, mut would_pull) = (0.0f64, 0);
    for k in 0..4000 {
        // Up into the wall for 1 s, then pulled down hard.
        let u = if k < 1000 { [0.0, 60.0] } else { [0.0, -150.0] };
        let s = p.step(u);
        let env = environment_force(&cfg.environment, s.x, s.v);
        let wall = s.f_contact - env;
        assert!(wall.y <= 0.0, "t {}: the wall pulls with {} N", s.t, wall.y);
        assert_eq!(wall.x, 0.0);
        pushed = pushed.min(wall.y);
        let pen = s.x.y - 0.62;
        if pen > 0.0 && 2e4 * pen + 400.0 * s.v.y < 0.0 {
            would_pull += 1;
        }
    }
    assert!(pushed < -20.0, "the wall never pushed ({pushed} N)");
    assert!(
        would_pull > 0,
        "the robot never left the wall fast enough to test adhesion"
    );
}

/// The paper's literal values at 1 kHz limit-cycle: the TDE-error trigger trips as soon as it arms
/// (2 s), as a real-time run does.
#[test]
fn the_paper_preset_at_1_khz_trips_the_tde_error_trigger_once_it_arms() {
    let cfg = Config::preset(robot_config::Preset::Paper);
    let (_, s) = run(&cfg, 5.0, OnTrip::Stop);
    let t = s.would_trip.as_ref().expect("a trip");
    assert_eq!(t.reason, "TdeErrorSaturated");
    assert!(
        (cfg.safety.tde_arm_delay_s..cfg.safety.tde_arm_delay_s + 0.1).contains(&t.at_s),
        "{t:?}"
    );
    for preset in [
        robot_config::Preset::Default,
        robot_config::Preset::Vertical,
        robot_config::Preset::Paper10k,
    ] {
        let (_, s) = run(&Config::preset(preset), 40.0, OnTrip::Stop);
        assert!(s.would_trip.is_none(), "{preset}: {:?}", s.would_trip);
        assert!(s.ended_running);
    }
}
