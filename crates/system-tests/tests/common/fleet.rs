//! The fleet tests' helpers: free endpoints, `stack-tools`, the run id a bridge publishes under.

use std::process::Command;
use std::time::Duration;

use super::*;
use serde_json::Value;

/// A TCP port of 127.0.0.1 free a moment ago, as a Zenoh endpoint.
pub fn free_endpoint() -> String {
    free_endpoint_of("tcp")
}

/// The same, for `protocol` (`tls`).
pub fn free_endpoint_of(protocol: &str) -> String {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    format!("{protocol}/127.0.0.1:{}", l.local_addr().unwrap().port())
}

/// A config naming the robot.
pub fn robot_config(prefix: &str, robot: &str) -> String {
    write_config(
        prefix,
        "fleet.toml",
        &format!("[fleet]\nrobot = \"{robot}\"\n"),
    )
    .display()
    .to_string()
}

/// `stack-tools ARGS`: exit code, stdout (bytes), stderr.
pub fn tools(args: &[&str]) -> (Option<i32>, Vec<u8>, String) {
    let out = Command::new(bin_dir().join("stack-tools"))
        .args(args)
        .output()
        .expect("stack-tools runs");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    (out.status.code(), out.stdout, err)
}

/// `stack-tools fleet --json --for S --connect E...`: the robots' rows.
pub fn fleet_json(for_s: f64, endpoints: &[&str]) -> Vec<Value> {
    fleet_answer(for_s, endpoints, &[])["robots"]
        .as_array()
        .cloned()
        .unwrap_or_default()
}

/// `stack-tools fleet --json --for S --connect E... EXTRA...`: the whole answer (exit 0 asserted).
pub fn fleet_answer(for_s: f64, endpoints: &[&str], extra: &[&str]) -> Value {
    let s = for_s.to_string();
    let mut args = vec!["fleet", "--json", "--for", s.as_str()];
    for e in endpoints {
        args.extend(["--connect", e]);
    }
    args.extend(extra);
    let (code, out, err) = tools(&args);
    assert_eq!(code, Some(0), "fleet: {err}");
    serde_json::from_slice(&out).unwrap_or_else(|e| panic!("{e}: {out:?}"))
}

/// The run id the bridge said it publishes under (`bridge-proc: on Zenoh as robot 'R', run ID (`).
pub fn bridged_run_id(run: &Run) -> String {
    wait_stderr(run, "on Zenoh as robot", 1, Duration::from_secs(30));
    let err = run.stderr();
    let line = err
        .lines()
        .find(|l| l.contains("on Zenoh as robot"))
        .unwrap();
    let id = line
        .split(", run ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .unwrap();
    ipc_types::RunId::parse(id)
        .unwrap_or_else(|e| panic!("{e}: {line}"))
        .to_string()
}

pub fn row<'a>(rows: &'a [Value], robot: &str) -> &'a Value {
    rows.iter()
        .find(|r| r["robot"] == robot)
        .unwrap_or_else(|| panic!("robot {robot} not in the fleet: {rows:?}"))
}
