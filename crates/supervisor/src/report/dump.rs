//! `last_cycles.csv`: the cycles around a safe stop, as libfranka hands them over, written through the
//! `csv` crate from one row type. Every column names its quantity, its clock and its unit: `t_sim_s`
//! is simulated time; `*_wall_s` are seconds of CLOCK_MONOTONIC from arming, 6 decimals; `_n` newtons,
//! `_n_m` newton metres, `_m_per_s2` m/s^2. Modes and brake causes by name, and an `event` column
//! that marks the trigger's cycle. The command columns are empty for a cycle without a command.

use ipc_types::{BrakeCause, DriveMode};
use serde::Serialize;

use crate::monitor::observer::Ring;

/// One cycle: the plant's state and the command it applied (field order is column order).
#[derive(Serialize)]
struct Row {
    seq: u64,
    /// Simulated time, s, 6 decimals.
    t_sim_s: String,
    mode: &'static str,
    brake_cause: &'static str,
    x_x_m: f64,
    x_y_m: f64,
    v_x_m_per_s: f64,
    v_y_m_per_s: f64,
    f_x_n: f64,
    f_y_n: f64,
    tau_1_n_m: f64,
    tau_2_n_m: f64,
    u_applied_x_n: f64,
    u_applied_y_n: f64,
    /// The tick's deadline and the plant's wake-up.
    tick_wall_s: String,
    wake_wall_s: String,
    missed_commands: u64,
    miss_streak: u32,
    cmd_u_x_n: Option<f64>,
    cmd_u_y_n: Option<f64>,
    tde_error_x_m_per_s2: Option<f64>,
    tde_error_y_m_per_s2: Option<f64>,
    w_x_m_per_s2: Option<f64>,
    w_y_m_per_s2: Option<f64>,
    e_r_x_m: Option<f64>,
    e_r_y_m: Option<f64>,
    cmd_publish_wall_s: Option<String>,
    event: &'static str,
}

/// Seconds from arming of a CLOCK_MONOTONIC stamp, 6 decimals.
fn since(armed_ns: u64, ns: u64) -> String {
    let d = ns as i128 - armed_ns as i128;
    format!("{:.6}", d as f64 * 1e-9)
}

/// Writes the ring of the last cycles; stamps relative to `armed_ns`.
pub fn write_dump(f: &mut impl std::io::Write, ring: &Ring, armed_ns: u64) -> std::io::Result<()> {
    let mut w = csv::Writer::from_writer(f);
    let trigger = ring.trigger_seq();
    for c in ring.iter() {
        let (s, k) = (&c.state, c.command.as_ref());
        let cmd = |g: fn(&ipc_types::ControlCommand) -> f64| k.map(g);
        w.serialize(Row {
            seq: s.seq,
            t_sim_s: format!("{:.6}", s.t),
            mode: DriveMode::from_wire(s.mode).map_or("?", |m| m.name()),
            brake_cause: BrakeCause::from_wire(s.brake_cause).map_or("none", |b| b.name()),
            x_x_m: s.x[0],
            x_y_m: s.x[1],
            v_x_m_per_s: s.v[0],
            v_y_m_per_s: s.v[1],
            f_x_n: s.f_sensor[0],
            f_y_n: s.f_sensor[1],
            tau_1_n_m: s.tau[0],
            tau_2_n_m: s.tau[1],
            u_applied_x_n: s.u_applied[0],
            u_applied_y_n: s.u_applied[1],
            tick_wall_s: since(armed_ns, s.tick_ns),
            wake_wall_s: since(armed_ns, s.wake_ns),
            missed_commands: s.missed_commands,
            miss_streak: s.miss_streak,
            cmd_u_x_n: cmd(|k| k.u[0]),
            cmd_u_y_n: cmd(|k| k.u[1]),
            tde_error_x_m_per_s2: cmd(|k| k.tde_error[0]),
            tde_error_y_m_per_s2: cmd(|k| k.tde_error[1]),
            w_x_m_per_s2: cmd(|k| k.adaptive_gain[0]),
            w_y_m_per_s2: cmd(|k| k.adaptive_gain[1]),
            e_r_x_m: cmd(|k| k.admittance_error[0]),
            e_r_y_m: cmd(|k| k.admittance_error[1]),
            cmd_publish_wall_s: k.map(|k| since(armed_ns, k.publish_ns)),
            event: if trigger == Some(s.seq) {
                "trigger"
            } else {
                ""
            },
        })
        .map_err(std::io::Error::other)?;
    }
    w.flush()
}
