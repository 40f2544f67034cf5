//! `rigcal-sequencer`: the sequencer node's standalone binary (`--config NODE.json`).
fn main() -> std::process::ExitCode {
    rigcal_runtime::node_main("rigcal-sequencer", rigcal_sequencer::run)
}
