//! `zenoh-tx` and `zenoh-rx`: the two halves of an edge over zenoh.
//! `zenoh-tx` reads one input (any type) from iceoryx2 and puts each
//! message on zenoh key `key`; `zenoh-rx` subscribes to `key` and sends
//! each message on its `out` output (the producer's type and QoS). The
//! launcher inserts a pair for every input with `transport = "zenoh"`
//! (`zenoh-tx-<consumer>-<port>` listening on the input's `endpoint`,
//! `zenoh-rx-<consumer>-<port>` connecting to it); on two hosts, each
//! host's pipeline names its half by hand. Services; exec-only
//! (`rigcal-zenoh-tx`, `rigcal-zenoh-rx`, package `rigcal-zenoh-bridge`).
//!
//! A message crosses as its exact bytes (both ends must be the same rigcal
//! build, which the key's type name checks), with the tx side's receive
//! time in the attachment, so the rx side reports the latency the bridge
//! adds.

use serde::{Deserialize, Serialize};

use super::zenoh_session::ZenohSessionParams;
use super::{Build, Findings, Kind, NodeView};
use crate::model::PortType;

/// The `params` of a zenoh-tx node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohTxParams {
    /// The zenoh key the edge's messages go on (without the type suffix).
    pub key: String,
    /// The zenoh session (the consumer's side connects to its `listen`).
    pub zenoh: ZenohSessionParams,
}

/// The `params` of a zenoh-rx node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohRxParams {
    /// The zenoh key to subscribe to (the tx side's `key`).
    pub key: String,
    /// The zenoh session.
    pub zenoh: ZenohSessionParams,
}

fn check_common(
    key: &str,
    zenoh: &ZenohSessionParams,
    node: &NodeView<'_>,
    findings: &mut Findings,
) {
    if key.is_empty() || key.contains(['*', '$', '?', '#']) || key.starts_with('/') {
        findings.bad_param(
            format!("{}.params.key", node.id),
            node.line,
            format!("zenoh key {key:?} must be a plain key (a/b/c, no wildcards)"),
        );
    }
    if let Err(e) = zenoh.validate() {
        findings.bad_param(format!("{}.params.zenoh", node.id), node.line, e);
    }
}

impl Kind for ZenohTxParams {
    const BUILD: Build = Build::ExecOnly {
        package: "rigcal-zenoh-bridge",
    };
    const OUTPUTS: &'static [PortType] = &[];

    fn input_types(_port: &str) -> Result<&'static [PortType], &'static str> {
        Ok(&PortType::ALL)
    }

    fn check(&self, node: &NodeView<'_>, findings: &mut Findings) {
        check_common(&self.key, &self.zenoh, node, findings);
        if node.inputs.len() != 1 {
            findings.missing_port(node, "input (exactly one)", PortType::Corners);
        }
    }

    fn resolve_paths(&mut self, abs: &dyn Fn(&std::path::Path) -> std::path::PathBuf) {
        self.zenoh.resolve_paths(abs);
    }
}

impl Kind for ZenohRxParams {
    const BUILD: Build = Build::ExecOnly {
        package: "rigcal-zenoh-bridge",
    };
    const OUTPUTS: &'static [PortType] = &PortType::ALL;

    fn input_types(_port: &str) -> Result<&'static [PortType], &'static str> {
        Err("has no inputs (it reads zenoh)")
    }

    fn check(&self, node: &NodeView<'_>, findings: &mut Findings) {
        check_common(&self.key, &self.zenoh, node, findings);
        if node.outputs.len() != 1 || node.outputs[0].name != "out" {
            findings.missing_port(node, "output `out` (exactly one)", PortType::Corners);
        }
    }

    fn resolve_paths(&mut self, abs: &dyn Fn(&std::path::Path) -> std::path::PathBuf) {
        self.zenoh.resolve_paths(abs);
    }
}
