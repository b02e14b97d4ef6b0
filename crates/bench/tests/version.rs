//! Every binary says what it is: `--version` prints its own name, the workspace version and, in a
//! checkout, the commit it was built from.

fn version_of(bin: &std::path::Path) -> String {
    let out = std::process::Command::new(bin)
        .arg("--version")
        .output()
        .unwrap_or_else(|e| panic!("{}: {e}", bin.display()));
    assert!(out.status.success(), "{}", bin.display());
    String::from_utf8_lossy(&out.stdout).trim().to_string()
}

#[test]
fn every_binary_prints_its_name_version_and_commit() {
    let dir = std::path::Path::new(env!("CARGO_BIN_EXE_stack-bench"))
        .parent()
        .unwrap()
        .to_path_buf();
    let in_checkout = !rt::GIT_COMMIT.is_empty();
    // The stack's binaries are built beside this package's by `cargo test --workspace`.
    for name in [
        "stack-bench",
        "ipc-ping",
        "supervisor",
        "plant-proc",
        "controller-proc",
        "estimator-proc",
        "simulate",
        "stack-plot",
    ] {
        let bin = dir.join(name);
        assert!(
            bin.is_file(),
            "{} missing: `cargo test --release --workspace` builds it",
            bin.display()
        );
        let v = version_of(&bin);
        assert!(
            v.starts_with(&format!("{name} {}", env!("CARGO_PKG_VERSION"))),
            "{name}: {v}"
        );
        if in_checkout {
            assert!(
                v.ends_with(&format!("(git {})", rt::GIT_COMMIT)),
                "{name}: {v}"
            );
        }
    }
}
