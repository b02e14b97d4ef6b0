//! The binary keeps the children's command-line contract (see `rt::child::check_cli_contract`).

#[test]
fn keeps_the_child_command_line_contract() {
    rt::child::check_cli_contract(env!("CARGO_BIN_EXE_plant-proc"));
}
