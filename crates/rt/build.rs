//! The git commit the stack was built from (empty outside a checkout), for every binary's
//! `--version`, the report and the recording.

fn git(args: &[&str]) -> Option<String> {
    std::process::Command::new("git")
        .args(args)
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
}

fn main() {
    let commit = git(&["rev-parse", "--short=12", "HEAD"]).unwrap_or_default();
    println!("cargo:rustc-env=ROBOT_STACK_GIT_COMMIT={commit}");
    // Rebuilt when HEAD moves (a checkout or a commit), in a clone or a worktree (whose HEAD is in
    // its own git directory, its branches in the common one); only paths that exist, or cargo
    // reruns always.
    let (dir, common) = (
        git(&["rev-parse", "--absolute-git-dir"]),
        git(&["rev-parse", "--path-format=absolute", "--git-common-dir"]),
    );
    let watched = [
        dir.as_ref().map(|d| format!("{d}/HEAD")),
        common.as_ref().map(|c| format!("{c}/refs/heads")),
        common.as_ref().map(|c| format!("{c}/packed-refs")),
    ];
    for p in watched.into_iter().flatten() {
        if std::path::Path::new(&p).exists() {
            println!("cargo:rerun-if-changed={p}");
        }
    }
}
