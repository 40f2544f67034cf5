//! `rigcal check [PIPELINE]`: parses and validates a pipeline.toml exactly as
//! `rigcal run` does (the same library function), and prints the graph.

use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct CheckArgs {
    /// The pipeline file.
    #[arg(default_value = "pipeline.toml")]
    pub pipeline: PathBuf,
}

pub fn run(args: CheckArgs) -> anyhow::Result<ExitCode> {
    let pipeline = match rigcal_pipeline::load(&args.pipeline) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("rigcal check: {e}");
            return Ok(ExitCode::FAILURE);
        }
    };
    println!(
        "{}: pipeline `{}` is valid ({} mode, board {}x{} @ {} m, cameras: {})",
        args.pipeline.display(),
        pipeline.name,
        pipeline.mode,
        pipeline.board.cols,
        pipeline.board.rows,
        pipeline.board.square_m,
        pipeline
            .cameras
            .iter()
            .map(|c| c.id.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    );
    for node in pipeline.active_nodes() {
        println!(
            "  {} ({}, exec {}, restart {:?})",
            node.id, node.kind, node.exec, node.restart
        );
        for i in &node.inputs {
            println!(
                "    <- {} = {}/{} [{}]",
                i.port, i.from_node, i.from_output, i.ty
            );
        }
        for o in &node.outputs {
            let bytes = o
                .spec
                .max_bytes
                .map(|b| format!(", max {b} B"))
                .unwrap_or_default();
            println!(
                "    -> {} [{}{}, queue {}, subscribers {}]",
                o.name, o.spec.ty, bytes, o.spec.queue_depth, o.spec.subscribers
            );
        }
    }
    let skipped: Vec<&str> = pipeline
        .nodes
        .iter()
        .filter(|n| !n.active)
        .map(|n| n.id.as_str())
        .collect();
    if !skipped.is_empty() {
        println!("  not in {} mode: {}", pipeline.mode, skipped.join(", "));
    }
    Ok(ExitCode::SUCCESS)
}
