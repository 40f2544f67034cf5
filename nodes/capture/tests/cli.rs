//! The binary's own contract (see `rigcal_runtime::testing::check_node_cli`).
//! Also makes `cargo test` build the binary that the pipeline tests in
//! `tests/` start.

#[test]
fn usage_and_bad_configs_are_clear_errors() {
    rigcal_runtime::testing::check_node_cli(env!("CARGO_BIN_EXE_rigcal-capture"));
}
