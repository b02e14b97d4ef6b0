//! A hostile local user's racer, for the hardening tests: run as another user, it watches
//! directories with inotify (IN_CREATE, IN_ATTRIB, IN_MOVED_TO), rescans them every millisecond,
//! and tries to open read-write (else read-only) every entry whose name starts with PREFIX, keeping
//! what it opened, as an attacker would. It also tries to list the private `/dev/shm` of every
//! process of the stack (`/proc/<pid>/root/dev/shm`). It ends when its stdin closes and prints
//! `watching DIR` or `cannot watch DIR: ERROR`, then `opened PATH` for each file it opened and
//! `reached DIR` for each private directory it could list.
//!
//! Usage: shm-racer PREFIX DIR...

use std::collections::BTreeSet;
use std::os::fd::{AsFd as _, OwnedFd};
use std::os::unix::fs::OpenOptionsExt as _;
use std::sync::{Arc, Mutex};

const STACK: [&str; 4] = [
    "supervisor",
    "plant-proc",
    "controller-proc",
    "estimator-proc",
];

fn try_open(path: &std::path::Path) -> Option<std::fs::File> {
    let open = |write: bool| {
        std::fs::OpenOptions::new()
            .read(true)
            .write(write)
            .custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK)
            .open(path)
    };
    open(true).or_else(|_| open(false)).ok()
}

/// The private `/dev/shm` directories of the stack's processes that this user can list.
fn reach_private(reached: &mut BTreeSet<String>) {
    let Ok(procs) = std::fs::read_dir("/proc") else {
        return;
    };
    for p in procs.flatten() {
        let comm = std::fs::read_to_string(p.path().join("comm")).unwrap_or_default();
        if STACK.contains(&comm.trim()) {
            let d = p.path().join("root/dev/shm");
            if std::fs::read_dir(&d).is_ok() {
                reached.insert(d.display().to_string());
            }
        }
    }
}

/// The (watch descriptor, name) of each inotify event in `buf`.
fn events(buf: &[u8]) -> Vec<(i32, String)> {
    let mut out = Vec::new();
    let mut at = 0;
    while at + 16 <= buf.len() {
        let word = |i: usize| u32::from_ne_bytes(buf[at + i..at + i + 4].try_into().unwrap());
        let (wd, len) = (word(0) as i32, word(12) as usize);
        let name = buf.get(at + 16..at + 16 + len).unwrap_or_default();
        let name = name.split(|b| *b == 0).next().unwrap_or_default();
        out.push((wd, String::from_utf8_lossy(name).into_owned()));
        at += 16 + len;
    }
    out
}

/// Opens `path` unless `name` was opened already; keeps the file.
fn grab(path: &std::path::Path, name: &str, got: &Mutex<Got>) {
    let mut g = got.lock().unwrap_or_else(|e| e.into_inner());
    if !g.opened.contains(name)
        && let Some(f) = try_open(path)
    {
        g.kept.push(f);
        g.opened.insert(name.to_string());
    }
}

#[derive(Default)]
struct Got {
    kept: Vec<std::fs::File>,
    opened: BTreeSet<String>,
}

/// Blocks on the inotify fd and tries each event's file at once.
fn watch(ino: OwnedFd, dirs: Vec<String>, prefix: String, got: Arc<Mutex<Got>>) {
    let mut buf = [0u8; 4096];
    loop {
        let n = match rustix::io::read(&ino, &mut buf) {
            Ok(n) if n > 0 => n,
            _ => return,
        };
        for (wd, name) in events(&buf[..n]) {
            if let Some(d) = dirs.get((wd as usize).wrapping_sub(1))
                && name.starts_with(prefix.as_str())
            {
                grab(&std::path::Path::new(d).join(&name), &name, &got);
            }
        }
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some((prefix, dirs)) = args.split_first() else {
        eprintln!("usage: shm-racer PREFIX DIR...");
        std::process::exit(2);
    };
    use rustix::fs::inotify;
    let ino = match inotify::init(inotify::CreateFlags::CLOEXEC) {
        Ok(fd) => fd,
        Err(e) => {
            eprintln!("shm-racer: inotify: {e}");
            std::process::exit(2);
        }
    };
    let mask =
        inotify::WatchFlags::CREATE | inotify::WatchFlags::ATTRIB | inotify::WatchFlags::MOVED_TO;
    for d in dirs {
        match inotify::add_watch(&ino, d.as_str(), mask) {
            Ok(_) => println!("watching {d}"),
            Err(e) => println!("cannot watch {d}: {e}"),
        }
    }
    let got = Arc::new(Mutex::new(Got::default()));
    let (g, ds, p) = (got.clone(), dirs.to_vec(), prefix.clone());
    std::thread::spawn(move || watch(ino, ds, p, g));
    let mut reached = BTreeSet::new();
    let stdin = std::io::stdin();
    let stdin = stdin.as_fd();
    let one_ms = rustix::time::Timespec {
        tv_sec: 0,
        tv_nsec: 1_000_000,
    };
    let mut buf = [0u8; 64];
    for round in 0u64.. {
        let mut fds = [rustix::event::PollFd::new(
            &stdin,
            rustix::event::PollFlags::IN,
        )];
        if rustix::event::poll(&mut fds, Some(&one_ms)).unwrap_or(0) > 0
            && rustix::io::read(stdin, &mut buf).map_or(true, |n| n == 0)
        {
            break;
        }
        for d in dirs {
            for e in std::fs::read_dir(d).into_iter().flatten().flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                if name.starts_with(prefix.as_str()) {
                    grab(&e.path(), &name, &got);
                }
            }
        }
        if round % 10 == 0 {
            reach_private(&mut reached);
        }
    }
    let g = got.lock().unwrap_or_else(|e| e.into_inner());
    for n in &g.opened {
        println!("opened {n}");
    }
    for r in reached {
        println!("reached {r}");
    }
}
