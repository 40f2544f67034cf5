//! Test support shared by the node crates' own tests, the pipeline tests
//! and the benchmarks that run nodes outside `rigcal run`.

use std::path::Path;
use std::process::Command;

use rigcal_pipeline::{
    BoardSpec, Clock, Iceoryx2Isolation, Mode, NodeParams, ResolvedNode, RunContext,
};

/// The config the launcher would resolve for node `id` with `params`, run
/// in `run`: a live pipeline named "test" with a 9x6 board of 3 cm squares,
/// one camera `rgb`, no scene and no ports. Change what a test needs with
/// struct update syntax (`ResolvedNode { inputs, ..resolved_node(..) }`).
pub fn resolved_node(id: &str, params: NodeParams, run: RunContext) -> ResolvedNode {
    ResolvedNode {
        pipeline_name: "test".into(),
        pipeline_text: String::new(),
        node_id: id.into(),
        kind: params.kind(),
        mode: Mode::Live,
        params,
        board: BoardSpec {
            cols: 9,
            rows: 6,
            square_m: 0.03,
        },
        cameras: vec!["rgb".into()],
        scene: None,
        inputs: Vec::new(),
        outputs: Vec::new(),
        run,
    }
}

/// A run in `iceoryx2`'s isolation on `clock`, its out and run directories
/// `dir/out` and `dir/run`.
pub fn run_context(dir: &Path, iceoryx2: Iceoryx2Isolation, clock: Clock) -> RunContext {
    RunContext {
        run_id: "r".into(),
        out_dir: dir.join("out"),
        run_dir: dir.join("run"),
        iceoryx2,
        clock,
        inputs: Default::default(),
    }
}

/// A node binary's own contract: usage on `--help`, a clear refusal (exit 2)
/// without `--config`, and a clear error naming the file (exit 1, no panic)
/// for a malformed or missing config. `exe` is the path of the binary
/// (`env!("CARGO_BIN_EXE_...")`).
pub fn check_node_cli(exe: &str) {
    let help = Command::new(exe).arg("--help").output().unwrap();
    assert!(help.status.success());
    assert!(String::from_utf8_lossy(&help.stdout).contains("--config"));

    let none = Command::new(exe).output().unwrap();
    assert_eq!(none.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&none.stderr).contains("missing --config"));

    let name = std::path::Path::new(exe)
        .file_name()
        .map_or("node".into(), |n| n.to_string_lossy().into_owned());
    let dir = std::env::temp_dir().join(format!("{name}-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("node.json");
    std::fs::write(&bad, "{ not json").unwrap();
    let out = Command::new(exe)
        .arg("--config")
        .arg(&bad)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("node.json") && stderr.contains("malformed"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    let missing = Command::new(exe)
        .arg("--config")
        .arg(dir.join("nope.json"))
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&missing.stderr).contains("nope.json"));
    let _ = std::fs::remove_dir_all(&dir);
}
