//! What `cargo build --release` builds (the README's first command, the workspace's
//! `default-members`): every crate of the workspace but the fleet's two, and nothing of Zenoh, whose
//! 144 crates only the fleet's bridge and viewer need. Read from `cargo metadata`, the resolved
//! graph cargo builds from.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use serde_json::Value;

/// The crates that link Zenoh: the bridge (a child the fleet starts) and the viewer.
const FLEET_CRATES: [&str; 2] = ["bridge-proc", "stack-fleet"];

fn metadata() -> Value {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let out = std::process::Command::new(cargo)
        .current_dir(root)
        .args(["metadata", "--format-version", "1", "--offline", "--locked"])
        .output()
        .expect("running cargo metadata");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("cargo metadata's JSON")
}

/// The package names of `ids` (cargo's package ids), by the metadata's package list.
fn names(meta: &Value, ids: &[Value]) -> BTreeSet<String> {
    let by_id: BTreeMap<&str, &str> = (meta["packages"].as_array().unwrap().iter())
        .map(|p| (p["id"].as_str().unwrap(), p["name"].as_str().unwrap()))
        .collect();
    ids.iter()
        .map(|i| by_id[i.as_str().unwrap()].to_string())
        .collect()
}

/// Every package that building `roots` compiles: their normal and build dependencies, transitively
/// (dev-dependencies are the tests', not the build's).
fn built_from(meta: &Value, roots: &[Value]) -> BTreeSet<String> {
    let nodes: BTreeMap<&str, &Value> = (meta["resolve"]["nodes"].as_array().unwrap().iter())
        .map(|n| (n["id"].as_str().unwrap(), n))
        .collect();
    let mut seen: BTreeSet<&str> = BTreeSet::new();
    let mut todo: Vec<&str> = roots.iter().map(|r| r.as_str().unwrap()).collect();
    while let Some(id) = todo.pop() {
        if !seen.insert(id) {
            continue;
        }
        for d in nodes[id]["deps"].as_array().unwrap() {
            let kinds = d["dep_kinds"].as_array().unwrap();
            if kinds.iter().any(|k| k["kind"].as_str() != Some("dev")) {
                todo.push(d["pkg"].as_str().unwrap());
            }
        }
    }
    let ids: Vec<Value> = seen.into_iter().map(Value::from).collect();
    names(meta, &ids)
}

#[test]
fn the_first_command_builds_every_crate_but_the_fleets_and_nothing_of_zenoh() {
    let meta = metadata();
    let members = names(&meta, meta["workspace_members"].as_array().unwrap());
    let defaults = names(&meta, meta["workspace_default_members"].as_array().unwrap());
    let expected: BTreeSet<String> = (members.iter())
        .filter(|m| !FLEET_CRATES.contains(&m.as_str()))
        .cloned()
        .collect();
    assert_eq!(
        defaults, expected,
        "the workspace's default-members (Cargo.toml) must be every crate but {FLEET_CRATES:?}"
    );
    let built = built_from(&meta, meta["workspace_default_members"].as_array().unwrap());
    let zenoh: Vec<&String> = built.iter().filter(|n| n.starts_with("zenoh")).collect();
    assert!(
        zenoh.is_empty(),
        "`cargo build --release` would compile {zenoh:?}"
    );
    for f in FLEET_CRATES {
        assert!(!built.contains(f), "a default member depends on {f}");
    }
    // And the fleet's crates do link it (else this test proves nothing).
    let fleet_ids: Vec<Value> = (meta["packages"].as_array().unwrap().iter())
        .filter(|p| FLEET_CRATES.contains(&p["name"].as_str().unwrap()))
        .map(|p| p["id"].clone())
        .collect();
    assert!(built_from(&meta, &fleet_ids).contains("zenoh"));
}
