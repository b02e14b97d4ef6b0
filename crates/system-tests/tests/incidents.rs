//! Field incidents kept as tests: every recording in `crates/system-tests/incidents/` (cut by
//! `stack-tools replay RUN --export T0..T1 FILE`) replays through today's cores bit for bit, and a
//! recorded safe stop trips again at the same tick with the same value. A change of the control law,
//! the estimator or a trigger that would have acted otherwise in one of them fails here.

use std::path::PathBuf;

use stack_tools::replay;

fn incidents() -> Vec<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("incidents");
    let mut all: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    all.sort();
    all
}

#[test]
fn every_kept_incident_replays_bit_for_bit() {
    let all = incidents();
    assert!(
        !all.is_empty(),
        "the repository keeps at least one incident"
    );
    for path in all {
        let name = path.display().to_string();
        let bytes = std::fs::read(&path).unwrap();
        assert!(bytes.len() < 400_000, "{name}: a fixture is kept small");
        let r = replay::replay(&bytes, &name, None).unwrap();
        assert!(r.all_equal(), "{}", r.text());
        assert!(r.cut.is_none(), "{}", r.text());
        let c = &r.controller;
        assert!(c.compared > 100 && c.gap.is_none(), "{}", r.text());
        assert!(
            r.estimator.compared > 10 && r.estimator.gap.is_none(),
            "{}",
            r.text()
        );
        if let Some(stop) = &r.triggers.recorded {
            assert_eq!(r.triggers.replayed.as_ref(), Some(stop), "{}", r.text());
        }
    }
}

#[test]
fn a_kept_incident_replayed_under_another_control_law_diverges() {
    // The kept incident (the controller stopped at 0.4 s, `CommandDeadlineMissed` 20 ticks later):
    // a what-if that changes the control law must change the command stream (this test can fail,
    // so the one above can).
    let path = incidents().into_iter().next().unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let w = replay::replay(
        &bytes,
        "incident",
        Some(("[controller]\nk1 = [60.0, 60.0]\n", "k1")),
    )
    .unwrap();
    assert!(!w.all_equal(), "{}", w.text());
    assert!(w.controller.first_divergence.is_some(), "{}", w.text());
}
