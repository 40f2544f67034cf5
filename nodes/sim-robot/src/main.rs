//! `rigcal-sim-robot`: the sim-robot node's standalone binary (`--config NODE.json`).
fn main() -> std::process::ExitCode {
    rigcal_runtime::node_main("rigcal-sim-robot", rigcal_sim_robot::run)
}
