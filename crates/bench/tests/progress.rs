//! Long commands show their progress on a terminal, and only there: `stack-bench steal` run under a
//! pseudo-terminal (util-linux's `script`) draws its bar; with stderr a pipe, or with `-q`, not one
//! control character is written.

use std::process::Command;

const BENCH: &str = env!("CARGO_BIN_EXE_stack-bench");

/// stderr (and stdout) of `stack-bench ARGS` run on a pseudo-terminal.
fn on_a_terminal(args: &str) -> String {
    let out = Command::new("script")
        .args(["-qec", &format!("{BENCH} {args}"), "/dev/null"])
        .output()
        .expect("script (util-linux) runs");
    assert!(out.status.success(), "{out:?}");
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn a_bar_on_a_terminal_and_nothing_in_a_pipe_or_under_q() {
    let shown = on_a_terminal("steal --duration 2");
    assert!(shown.contains("stack-bench steal ["), "{shown:?}");
    assert!(shown.contains("/2 s"), "{shown:?}");
    let quiet = on_a_terminal("-q steal --duration 2");
    assert!(!quiet.contains("stack-bench steal ["), "{quiet:?}");
    let piped = Command::new(BENCH)
        .args(["steal", "--duration", "2"])
        .output()
        .unwrap();
    assert!(piped.status.success());
    for stream in [&piped.stderr, &piped.stdout] {
        assert!(
            !stream.iter().any(|b| *b == b'\r' || *b == 0x1b),
            "{:?}",
            String::from_utf8_lossy(stream)
        );
    }
    assert!(String::from_utf8_lossy(&piped.stdout).contains("ms stolen in all"));
}
