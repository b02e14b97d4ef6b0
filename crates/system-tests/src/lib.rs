//! Support for the system tests and the stack benchmarks: the processes of a run, and the seeded
//! generator of fault campaigns. The tests themselves live in tests/.

pub mod doc_paths;
pub mod layers;

use ipc_types::{RunId, RunPrefix};
use rand::SeedableRng;
use rand::rngs::StdRng;

/// The path of `configs/<name>.toml`: the repository's named scenarios, which the README's
/// commands and the tests share.
pub fn scenario_path(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../configs")
        .join(format!("{name}.toml"))
}

/// The configuration of the scenario `name`: its file over the default preset (or the preset it
/// names), validated.
pub fn scenario(name: &str) -> robot_config::Config {
    let path = scenario_path(name);
    robot_config::Config::load(robot_config::Preset::Default, Some(&path))
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Whether a command line (NUL-separated) belongs to a run of `prefix`: the supervisor's
/// `--prefix <prefix>`, or a child's `--run-id <prefix>_<nonce>`.
fn cmdline_of_prefix(args: &[String], prefix: &str) -> bool {
    args.windows(2).any(|w| {
        (w[0] == "--prefix" && w[1] == prefix)
            || (w[0] == "--run-id"
                && RunId::parse(&w[1]).is_ok_and(|r| r.prefix().as_str() == prefix))
    })
}

/// The directories where the shared-memory files of the runs of `prefix` can be: the system's
/// `/dev/shm`, and the private one of each live process of such a run (seen through
/// `/proc/<pid>/root`, which only root may follow).
pub fn shm_dirs_of(prefix: &str) -> Vec<std::path::PathBuf> {
    let ns = |pid: &str| std::fs::read_link(format!("/proc/{pid}/ns/mnt")).ok();
    let mut seen = vec![ns("self")];
    let mut dirs = vec![std::path::PathBuf::from("/dev/shm")];
    for (pid, _) in processes_of(prefix) {
        let theirs = ns(&pid.to_string());
        if theirs.is_some() && !seen.contains(&theirs) {
            seen.push(theirs);
            dirs.push(format!("/proc/{pid}/root/dev/shm").into());
        }
    }
    dirs
}

/// Shared-memory files of every run of `prefix` (as paths when in a private `/dev/shm`, see
/// [`shm_dirs_of`]; as names in the system's), and the private run directories of its runs (under
/// `<tmp>/robot-stack-*`).
pub fn files_of(prefix: &str) -> Vec<String> {
    let Ok(p) = RunPrefix::new(prefix) else {
        return Vec::new();
    };
    let mut v: Vec<String> = Vec::new();
    for (i, dir) in shm_dirs_of(prefix).into_iter().enumerate() {
        let Ok(rd) = std::fs::read_dir(&dir) else {
            continue;
        };
        for e in rd.flatten() {
            let n = e.file_name().to_string_lossy().into_owned();
            if RunId::of_file(&p, &n).is_some() {
                v.push(if i == 0 {
                    n
                } else {
                    dir.join(&n).display().to_string()
                });
            }
        }
    }
    let Ok(tmp) = std::fs::read_dir(std::env::temp_dir()) else {
        return v;
    };
    for base in tmp.flatten() {
        let name = base.file_name().to_string_lossy().into_owned();
        if !name.starts_with("robot-stack-") || name.starts_with("robot-stack-test") {
            continue;
        }
        let Ok(runs) = std::fs::read_dir(base.path()) else {
            continue;
        };
        for r in runs.flatten() {
            let first = std::fs::read_to_string(r.path().join("processes")).unwrap_or_default();
            let of_prefix = first
                .lines()
                .next()
                .and_then(|l| l.strip_prefix("run "))
                .and_then(|id| RunId::parse(id).ok())
                .is_some_and(|id| id.prefix() == &p);
            if of_prefix {
                v.push(r.path().display().to_string());
            }
        }
    }
    v
}

/// Live processes of a run of `prefix` (see `cmdline_of_prefix`): (pid, comm). Zombies are left out.
pub fn processes_of(prefix: &str) -> Vec<(i32, String)> {
    let Ok(all) = procfs::process::all_processes() else {
        return Vec::new();
    };
    all.flatten()
        .filter(|p| p.cmdline().is_ok_and(|c| cmdline_of_prefix(&c, prefix)))
        .filter_map(|p| {
            let stat = p.stat().ok()?;
            (stat.state != 'Z').then_some((p.pid, stat.comm))
        })
        .collect()
}

/// The seeded generator of a reproducible fault campaign.
pub fn campaign_rng(seed: u64) -> StdRng {
    StdRng::seed_from_u64(seed)
}

/// The command-line contract every child binary keeps (checked by each child's `tests/cli.rs`):
/// `--help` names every shared option, a missing `--run-id` is a usage error (exit 2), and an
/// unreadable config is refused naming its path (exit 1).
pub fn check_cli_contract(bin: &str) {
    use std::process::Command;
    let out = Command::new(bin)
        .arg("--help")
        .output()
        .expect("running --help");
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for opt in rt::child::ChildArgs::OPTIONS {
        assert!(text.contains(opt), "{opt} missing from --help:\n{text}");
    }
    let out = Command::new(bin)
        .output()
        .expect("running without arguments");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--run-id"));
    let out = Command::new(bin)
        .args([
            "--run-id",
            "cli_test_00000000",
            "--ipc-root",
            "/nonexistent",
            "--config",
            "/nonexistent/x.toml",
        ])
        .output()
        .expect("running with a missing config");
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/x.toml"));
}

/// The one-letter state of process `pid` (procfs's `/proc/<pid>/stat`), None once it is gone or
/// reaped.
pub fn proc_state(pid: i32) -> Option<char> {
    Some(procfs::process::Process::new(pid).ok()?.stat().ok()?.state)
}

/// The command line of process `pid` (procfs's `/proc/<pid>/cmdline`); empty once it is gone.
pub fn cmdline(pid: i32) -> Vec<String> {
    procfs::process::Process::new(pid)
        .and_then(|p| p.cmdline())
        .unwrap_or_default()
}
