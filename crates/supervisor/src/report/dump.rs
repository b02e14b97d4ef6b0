//! `last_cycles.csv`: the cycles around a safe stop, as libfranka hands them over. Named columns with
//! units, times in seconds from arming with a fixed number of decimals, modes and brake causes by
//! name, and an `event` column that marks the trigger's cycle.

use std::io::Write;

use ipc_types::{BrakeCause, DriveMode};

use crate::monitor::observer::Ring;

/// The header: every column with its unit.
pub const HEADER: &str = "seq,t_s,mode,brake_cause,x_x_m,x_y_m,v_x_m_per_s,v_y_m_per_s,f_x_n,f_y_n,\
tau_1_nm,tau_2_nm,u_applied_x_n,u_applied_y_n,tick_s,wake_s,missed_commands,miss_streak,\
cmd_u_x_n,cmd_u_y_n,tde_error_x_m_per_s2,tde_error_y_m_per_s2,w_x_m_per_s2,w_y_m_per_s2,\
e_r_x_m,e_r_y_m,cmd_publish_s,event";

/// Seconds from arming of a CLOCK_MONOTONIC stamp, 6 decimals (0 when there is no stamp).
fn since(armed_ns: u64, ns: u64) -> String {
    let d = ns as i128 - armed_ns as i128;
    format!("{:.6}", d as f64 * 1e-9)
}

/// Writes the ring of the last cycles; stamps relative to `armed_ns`.
pub fn write_dump(f: &mut impl Write, ring: &Ring, armed_ns: u64) -> std::io::Result<()> {
    writeln!(f, "{HEADER}")?;
    let trigger = ring.trigger_seq();
    for c in ring.iter() {
        let s = &c.state;
        write!(
            f,
            "{},{:.6},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            s.seq,
            s.t,
            DriveMode::from_wire(s.mode).map_or("?", |m| m.name()),
            BrakeCause::from_wire(s.brake_cause).map_or("none", |b| b.name()),
            s.x[0],
            s.x[1],
            s.v[0],
            s.v[1],
            s.f_sensor[0],
            s.f_sensor[1],
            s.tau[0],
            s.tau[1],
            s.u_applied[0],
            s.u_applied[1],
            since(armed_ns, s.tick_ns),
            since(armed_ns, s.wake_ns),
            s.missed_commands,
            s.miss_streak
        )?;
        match &c.command {
            Some(k) => write!(
                f,
                ",{},{},{},{},{},{},{},{},{}",
                k.u[0],
                k.u[1],
                k.tde_error[0],
                k.tde_error[1],
                k.adaptive_gain[0],
                k.adaptive_gain[1],
                k.admittance_error[0],
                k.admittance_error[1],
                since(armed_ns, k.publish_ns)
            )?,
            None => write!(f, ",,,,,,,,,")?,
        }
        let event = if trigger == Some(s.seq) {
            "trigger"
        } else {
            ""
        };
        writeln!(f, ",{event}")?;
    }
    Ok(())
}
