//! `rigcal-lift --config NODE.json`: started by `rigcal run`.
fn main() -> std::process::ExitCode {
    rigcal_runtime::node_main("rigcal-lift", rigcal_lift::run)
}
