//! The node kinds linked into the multi-call `rigcal` binary: `rigcal run
//! --node KIND --config NODE.json` runs one of them in this process, so
//! `cargo run -p rigcal -- run` works without building the standalone node
//! binaries. Kinds that are [`Build::ExecOnly`] (heavy dependencies: zenoh,
//! V4L2) are never listed here; the launcher starts their own executable.

use std::path::Path;
use std::process::ExitCode;

use rigcal_pipeline::NodeKind;

/// A node's entry point, as its standalone binary's `main` calls it.
type NodeMain = fn(&str, &Path) -> ExitCode;

/// The kinds this binary runs itself, with their entry points.
const BUILT_IN: &[(NodeKind, NodeMain)] = &[
    (NodeKind::Replay, |bin, config| {
        rigcal_runtime::node_main_with_config(bin, config, rigcal_replay::run)
    }),
    (NodeKind::Detector, |bin, config| {
        rigcal_runtime::node_main_with_config(bin, config, rigcal_detector::run)
    }),
    (NodeKind::Solver, |bin, config| {
        rigcal_runtime::node_main_with_config(bin, config, rigcal_solver::run)
    }),
    (NodeKind::Publisher, |bin, config| {
        rigcal_runtime::node_main_with_config(bin, config, rigcal_publisher::run)
    }),
    (NodeKind::Recorder, |bin, config| {
        rigcal_runtime::node_main_with_config(bin, config, rigcal_recorder::run)
    }),
    (NodeKind::Sequencer, |bin, config| {
        rigcal_runtime::node_main_with_config(bin, config, rigcal_sequencer::run)
    }),
    (NodeKind::SimRobot, |bin, config| {
        rigcal_runtime::node_main_with_config(bin, config, rigcal_sim_robot::run)
    }),
    (NodeKind::SimCamera, |bin, config| {
        rigcal_runtime::node_main_with_config(bin, config, rigcal_sim_camera::run)
    }),
    (NodeKind::Lift, |bin, config| {
        rigcal_runtime::node_main_with_config(bin, config, rigcal_lift::run)
    }),
    (NodeKind::SimRig, |bin, config| {
        rigcal_runtime::node_main_with_config(bin, config, rigcal_sim_rig::run)
    }),
];

/// Whether `rigcal run --node KIND` can run this kind in this binary.
pub fn is_built_in(kind: NodeKind) -> bool {
    BUILT_IN.iter().any(|(k, _)| *k == kind)
}

/// `rigcal run --node KIND --config NODE.json`: one node, in this process.
pub fn run_node(kind: &str, config: &Path) -> anyhow::Result<ExitCode> {
    let Some((kind, main)) =
        NodeKind::from_name(kind).and_then(|k| BUILT_IN.iter().find(|(b, _)| *b == k))
    else {
        anyhow::bail!(
            "node kind {kind:?} is not built into rigcal; run its own binary rigcal-{kind}"
        );
    };
    let bin = kind.default_exec();
    // Name the process like the standalone binary (ps, top, the tests).
    if let Ok(name) = std::ffi::CString::new(bin.clone()) {
        // SAFETY: PR_SET_NAME reads a NUL-terminated string we own.
        unsafe { libc::prctl(libc::PR_SET_NAME, name.as_ptr() as libc::c_ulong, 0, 0, 0) };
    }
    Ok(main(&bin, config))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rigcal_pipeline::Build;

    #[test]
    fn exec_only_kinds_are_never_linked_in() {
        for (kind, _) in BUILT_IN {
            assert_eq!(
                kind.build(),
                Build::MultiCall,
                "{kind} is exec-only but linked into rigcal"
            );
        }
    }

    #[test]
    fn every_multi_call_kind_is_linked_in() {
        for &kind in NodeKind::ALL {
            if kind.build() == Build::MultiCall {
                assert!(
                    is_built_in(kind),
                    "{kind} is multi-call but rigcal cannot run it"
                );
            }
        }
    }
}
