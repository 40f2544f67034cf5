//! `rigcal-zenoh-rx --config NODE.json`: started by `rigcal run`.
fn main() -> std::process::ExitCode {
    rigcal_runtime::node_main("rigcal-zenoh-rx", rigcal_zenoh_bridge::run_rx)
}
