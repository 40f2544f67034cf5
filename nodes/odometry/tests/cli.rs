//! The binary's own contract: usage, a clear refusal without `--config`.
#[test]
fn cli_contract() {
    rigcal_runtime::testing::check_node_cli(env!("CARGO_BIN_EXE_rigcal-odometry"));
}
