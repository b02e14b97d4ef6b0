//! The binary keeps the children's command-line contract (`system_tests::check_cli_contract`). (Its presence
//! also makes `cargo test` build the binary, which the system tests in `crates/system-tests` start.)

#[test]
fn keeps_the_child_command_line_contract() {
    system_tests::check_cli_contract(env!("CARGO_BIN_EXE_bridge-proc"));
}
