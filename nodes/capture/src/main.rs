//! `rigcal-capture --config NODE.json`: started by `rigcal run`.
fn main() -> std::process::ExitCode {
    rigcal_runtime::node_main("rigcal-capture", rigcal_capture::run)
}
