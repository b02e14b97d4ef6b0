//! The lockstep figures that docs/RESULTS.md publishes are the binary's, to the last digit: the
//! lockstep is deterministic, so any difference is a stale document or a changed science.

const RESULTS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/RESULTS.md");

#[test]
fn every_published_lockstep_figure_is_what_the_binary_computes() {
    let text = std::fs::read_to_string(RESULTS).expect("docs/RESULTS.md");
    let published = sim::results::published_block(&text).expect("the generated block's markers");
    let computed = sim::results::render();
    if let Some((line, was, is)) = sim::results_cmd::first_difference(published, &computed) {
        panic!(
            "docs/RESULTS.md's lockstep block differs from the binary's at its line {line}:\n  \
             published: {was}\n  computed:  {is}\n\
             regenerate it: ./target/release/simulate results --write docs/RESULTS.md"
        );
    }
}

#[test]
fn a_changed_figure_is_found_and_named() {
    let computed = "| e_r RMS (mm) | 0.0366 |\n";
    let edited = "| e_r RMS (mm) | 0.0367 |\n";
    let (line, was, is) = sim::results_cmd::first_difference(edited, computed).unwrap();
    assert_eq!(
        (line, was.as_str(), is.as_str()),
        (1, edited.trim_end(), computed.trim_end())
    );
    assert!(sim::results_cmd::first_difference(computed, computed).is_none());
}
