//! A run leaves the machine as it found it and hands its children only what their row says: no
//! descriptor the supervisor inherited (a caller's `flock`, a pipe) and none of the supervisor's own
//! variables reach a child; the service manager's socket works in the abstract namespace too, and
//! one that cannot be reached is said once and counted; no prefix lock outlives the runs that were
//! killed.

mod common;

use std::os::linux::net::SocketAddrExt as _;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::time::{Duration, Instant};

use common::*;

/// What `/proc/<pid>/fd` links to, per descriptor number.
fn descriptors(pid: i32) -> Vec<(String, String)> {
    let Ok(rd) = std::fs::read_dir(format!("/proc/{pid}/fd")) else {
        return Vec::new();
    };
    rd.flatten()
        .filter_map(|e| {
            let to = std::fs::read_link(e.path()).ok()?;
            Some((
                e.file_name().to_string_lossy().into_owned(),
                to.display().to_string(),
            ))
        })
        .collect()
}

/// The names of `/proc/<pid>/environ`'s variables.
fn environment(pid: i32) -> Vec<String> {
    let raw = std::fs::read(format!("/proc/{pid}/environ")).unwrap_or_default();
    (raw.split(|b| *b == 0))
        .filter_map(|v| v.split(|b| *b == b'=').next())
        .map(|n| String::from_utf8_lossy(n).into_owned())
        .filter(|n| !n.is_empty())
        .collect()
}

/// Datagrams received on the abstract socket `name` until `until` says stop or `limit` passes.
fn abstract_listener(name: &str) -> UnixDatagram {
    let addr = SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
    let sock = UnixDatagram::bind_addr(&addr).unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    sock
}

/// Waits for a datagram with the line `line` on `sock`, at most `limit`.
fn wait_line(sock: &UnixDatagram, line: &str, limit: Duration) -> bool {
    let t0 = Instant::now();
    let mut buf = [0u8; 4096];
    while t0.elapsed() < limit {
        if let Ok(n) = sock.recv(&mut buf)
            && String::from_utf8_lossy(&buf[..n])
                .lines()
                .any(|l| l == line)
        {
            return true;
        }
    }
    false
}

#[test]
fn a_child_holds_no_inherited_descriptor_nor_the_supervisors_variables_and_ready_reaches_an_abstract_socket()
 {
    let _g = serial();
    let prefix = unique_prefix("inherit");
    let lock = scratch(&format!("{prefix}l")).join("caller.lock");
    let name = format!("robot-stack-test-{prefix}");
    let sock = abstract_listener(&name);
    let notify = format!("@{name}");
    // The caller holds a flock on fd 7 and a pipe on fd 8, neither close-on-exec, as a shell or a
    // service wrapper may leave them.
    let script = r#"exec 7>>"$0" && flock 7 && exec 8< <(exec sleep 20) && exec "$@""#;
    let lock_arg = lock.to_str().unwrap();
    let wrapper = ["bash", "-c", script, lock_arg];
    let env = [("NOTIFY_SOCKET", notify.as_str()), ("LISTEN_FDS", "1")];
    let args = ["--duration", "30", "--live", "127.0.0.1:0", "--no-rt"];
    let run = Run::start_wrapped(&prefix, &wrapper, &args, &env, None);
    assert!(
        wait_line(&sock, "READY=1", Duration::from_secs(30)),
        "no READY=1 on the abstract socket {notify}\n{}",
        run.stderr()
    );
    let sup = run.pid();
    let held = descriptors(sup);
    let pipe = (held.iter().find(|(n, _)| n == "8"))
        .map(|(_, to)| to.clone())
        .unwrap_or_else(|| panic!("the set-up gave the supervisor no fd 8: {held:?}"));
    assert!(pipe.starts_with("pipe:"), "fd 8 is {pipe}");
    assert!(
        held.iter().any(|(n, to)| n == "7" && to == lock_arg),
        "the set-up gave the supervisor no fd 7 on the lock: {held:?}"
    );
    let children: Vec<(i32, String)> = (system_tests::processes_of(&prefix).into_iter())
        .filter(|(pid, _)| *pid != sup)
        .collect();
    let names: Vec<&str> = children.iter().map(|(_, c)| c.as_str()).collect();
    for want in [
        "plant-proc",
        "controller-proc",
        "estimator-proc",
        "live-proc",
    ] {
        assert!(names.contains(&want), "{want} not running: {names:?}");
    }
    for (pid, comm) in &children {
        let fds = descriptors(*pid);
        let leaked: Vec<&(String, String)> = (fds.iter())
            .filter(|(_, to)| *to == pipe || to == lock_arg)
            .collect();
        assert!(leaked.is_empty(), "{comm} holds {leaked:?} of the caller's");
        let env = environment(*pid);
        for v in rt::sys::SUPERVISOR_ONLY_ENV {
            assert!(!env.iter().any(|n| n == v), "{comm} has {v}");
        }
    }
    run.signal(rt::sys::SIGTERM);
    let mut run = run;
    run.expect_exit(0, Duration::from_secs(30));
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn an_unreachable_notify_socket_is_said_once_and_counted_in_the_report() {
    let _g = serial();
    let prefix = unique_prefix("nosock");
    let gone = scratch(&format!("{prefix}s")).join("no-such-socket");
    let env = [("NOTIFY_SOCKET", gone.to_str().unwrap())];
    let mut run = Run::start_with_env(&prefix, &["--duration", "2.5", "--no-rt"], &env);
    run.expect_exit(0, Duration::from_secs(60));
    let err = run.stderr();
    let said = (err.lines())
        .filter(|l| l.contains("the service manager's socket"))
        .count();
    assert_eq!(said, 1, "{err}");
    // READY=1 and STOPPING=1 at least; a STATUS= line a second besides, unless a stall ate one.
    let counted = run.report().counts.notify_failures;
    assert!(counted >= 2, "{counted} failures counted\n{err}");
    drop(run);
    assert_no_trace(&prefix, Duration::from_secs(2));
}

#[test]
fn no_prefix_lock_is_left_after_three_killed_runs_and_one_finished() {
    let _g = serial();
    let root = std::env::temp_dir().join(format!("robot-stack-{}", rt::sys::euid()));
    let lock_of = |p: &str| root.join(format!("prefix.{p}.lock"));
    let mut killed = Vec::new();
    for i in 0..3 {
        let prefix = unique_prefix(&format!("lockk{i}"));
        let mut run = Run::start(&prefix, &["--duration", "30", "--no-rt"]);
        wait_status_lines(&run, 1, Duration::from_secs(30));
        assert!(lock_of(&prefix).exists(), "a live run holds its lock");
        signal_group(&run, rt::sys::SIGKILL);
        run.wait(Duration::from_secs(10));
        let pids: Vec<i32> = processes_of(&prefix);
        wait_gone(&pids, Duration::from_secs(10));
        killed.push(prefix);
    }
    let prefix = unique_prefix("lockf");
    let (code, _, run) = run_to_end(&prefix, &["--duration", "0.5", "--no-rt"]);
    assert_eq!(code, Some(0), "{}", run.stderr());
    for p in killed.iter().chain([&prefix]) {
        assert!(!lock_of(p).exists(), "{} is left", lock_of(p).display());
    }
}
