//! `rigcal-sim-rig --config NODE.json`: started by `rigcal run`.
fn main() -> std::process::ExitCode {
    rigcal_runtime::node_main("rigcal-sim-rig", rigcal_sim_rig::run)
}
