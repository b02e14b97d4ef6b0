//! The supervisor runs one way down: no file imports a module on its floor or above
//! (docs/ARCHITECTURE.md, "The supervisor's layers").

use std::path::Path;

use system_tests::doc_paths::listing;
use system_tests::layers::{check_supervisor, check_text};

#[test]
fn every_import_of_the_supervisor_runs_down_its_layers() {
    let src = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../supervisor/src"));
    let up = check_supervisor(src);
    assert!(up.is_empty(), "imports that run back up:\n{}", listing(&up));
}

#[test]
fn an_import_up_or_sideways_is_found_and_one_down_or_in_a_comment_is_not() {
    let text = "\
use crate::report::thread::Status;
use crate::stack::health::ChildHealth;
// crate::run is named here in a comment only
let x = crate::record::Rec::Stop;
use crate::monitor::outbox::Event;
use my_crate::run::Thing;
";
    let found: Vec<(usize, String)> = check_text("monitor/mod.rs", "monitor", text)
        .into_iter()
        .map(|u| (u.line, u.to))
        .collect();
    assert_eq!(found, [(1, "report".to_string())]);
    let found: Vec<(usize, String)> = check_text("launch/mod.rs", "launch", text)
        .into_iter()
        .map(|u| (u.line, u.to))
        .collect();
    assert_eq!(
        found,
        [
            (1, "report".to_string()),
            (4, "record".to_string()),
            (5, "monitor".to_string())
        ]
    );
}
