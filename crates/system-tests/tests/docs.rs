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

/// The panel types of Foxglove's (and Lichtblick's) panel registry that a layout can name. A layout
/// with any other type opens with "Unknown panel type" in that panel's place (so did `Log`: the Log
/// panel's type is `RosOut`).
const FOXGLOVE_PANEL_TYPES: [&str; 17] = [
    "3D",
    "DiagnosticStatusPanel",
    "DiagnosticSummary",
    "Gauge",
    "Image",
    "Indicator",
    "Parameters",
    "PieChart",
    "Plot",
    "Publish",
    "RawMessages",
    "RosOut",
    "SourceInfo",
    "StateTransitions",
    "Table",
    "TopicGraph",
    "Tab",
];

#[test]
fn the_shipped_foxglove_layout_names_only_foxglove_panels_each_with_its_config() {
    fn leaves<'a>(node: &'a serde_json::Value, out: &mut Vec<&'a str>) {
        match node {
            serde_json::Value::String(id) => out.push(id),
            serde_json::Value::Object(split) => {
                leaves(&split["first"], out);
                leaves(&split["second"], out);
            }
            other => panic!("a layout node is a panel id or a split: {other}"),
        }
    }
    let text = std::fs::read_to_string(root().join("docs/foxglove-layout.json")).unwrap();
    let layout: serde_json::Value = serde_json::from_str(&text).unwrap();
    let mut shown = Vec::new();
    leaves(&layout["layout"], &mut shown);
    let mut configured: Vec<&str> = layout["configById"]
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .collect();
    configured.sort_unstable();
    shown.sort_unstable();
    assert_eq!(shown, configured, "the panels shown and those configured");
    for id in shown {
        let (kind, _) = id.split_once('!').unwrap_or((id, ""));
        assert!(
            FOXGLOVE_PANEL_TYPES.contains(&kind),
            "panel {id}: Foxglove has no panel type {kind:?}"
        );
    }
}
