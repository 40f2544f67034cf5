//! `rigcal-ros2-publisher --config NODE.json`: started by `rigcal run`.
fn main() -> std::process::ExitCode {
    rigcal_runtime::node_main("rigcal-ros2-publisher", rigcal_ros2_publisher::run)
}
