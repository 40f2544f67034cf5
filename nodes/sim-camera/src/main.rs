//! `rigcal-sim-camera`: the sim-camera node's standalone binary (`--config NODE.json`).
fn main() -> std::process::ExitCode {
    rigcal_runtime::node_main("rigcal-sim-camera", rigcal_sim_camera::run)
}
