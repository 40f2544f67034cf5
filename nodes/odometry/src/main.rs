//! `rigcal-odometry --config NODE.json`: started by `rigcal run`.
fn main() -> std::process::ExitCode {
    rigcal_runtime::node_main("rigcal-odometry", rigcal_odometry::run)
}
