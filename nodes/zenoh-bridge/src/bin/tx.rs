//! `rigcal-zenoh-tx --config NODE.json`: started by `rigcal run`.
fn main() -> std::process::ExitCode {
    rigcal_runtime::node_main("rigcal-zenoh-tx", rigcal_zenoh_bridge::run_tx)
}
