//! README.md and docs/*.md name only files and module paths that exist.

use std::path::Path;

use system_tests::doc_paths::{check_docs, check_text, listing};

fn root() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

#[test]
fn every_file_and_module_path_the_docs_name_exists() {
    let stale = check_docs(root());
    assert!(
        stale.is_empty(),
        "the docs name what is not there:\n{}",
        listing(&stale)
    );
}

#[test]
fn a_stale_path_is_found_and_a_live_one_is_not() {
    let text = "\
        the old home `supervisor::stall` and `supervisor::recorder`\n\
        the live ones `rt::schedule::first_deadline`, `robot_config::processes`, `monitor::stall`\n\
        a file crates/supervisor/src/stall.rs that moved, and docs/DESIGN.md that did not\n\
        outside the workspace: `std::fs::File`, `libc::O_NOFOLLOW`\n";
    let names: Vec<String> = check_text(root(), "doc", text)
        .into_iter()
        .map(|s| format!("{}:{}", s.line, s.name))
        .collect();
    assert_eq!(
        names,
        [
            "1:supervisor::stall",
            "1:supervisor::recorder",
            "3:crates/supervisor/src/stall.rs"
        ]
    );
}
