//! The zenoh session every zenoh-speaking kind opens (`odometry`,
//! `ros2-publisher`, the bridges of `transport = "zenoh"` edges): where it
//! listens and connects, whether it scouts, and zenoh settings passed
//! through untouched (TLS, access control).
//!
//! Contract: `scouting = false` (the default) turns multicast and gossip
//! scouting off, so a session only talks to the endpoints it is given.
//! `config_file` is a zenoh JSON5 config read first; `config` entries are
//! then inserted key path by key path (`"transport/link/tls/root_ca_certificate"
//! = "/etc/rigcal/ca.pem"`, `access_control = { ... }`), so every zenoh
//! setting is reachable without rigcal naming it.
//!
//! Key design decision: this module only describes the session (no zenoh
//! here: building `rigcal` must not compile it); `rigcal-ros2` turns it into
//! a `zenoh::Config`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// `params.zenoh` of a zenoh-speaking node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ZenohSessionParams {
    /// zenoh's `mode`: `peer` (default), `client` or `router`.
    pub mode: String,
    /// Endpoints to connect to (`tcp/192.168.1.10:7447`, `tls/robot:7447`).
    pub connect: Vec<String>,
    /// Endpoints to listen on (`tcp/127.0.0.1:0`).
    pub listen: Vec<String>,
    /// Multicast and gossip scouting; off unless set.
    pub scouting: bool,
    /// A zenoh JSON5 config file read before the keys above are applied.
    pub config_file: Option<PathBuf>,
    /// zenoh config entries by key path, inserted after everything else
    /// (TLS certificates, `access_control`, timeouts).
    pub config: BTreeMap<String, toml::Value>,
}

impl Default for ZenohSessionParams {
    fn default() -> Self {
        Self {
            mode: "peer".into(),
            connect: Vec::new(),
            listen: Vec::new(),
            scouting: false,
            config_file: None,
            config: BTreeMap::new(),
        }
    }
}

impl ZenohSessionParams {
    /// Refuses what zenoh would refuse later, in words naming the key.
    pub fn validate(&self) -> Result<(), String> {
        if !matches!(self.mode.as_str(), "peer" | "client" | "router") {
            return Err(format!(
                "zenoh.mode must be \"peer\", \"client\" or \"router\", not {:?}",
                self.mode
            ));
        }
        for e in self.connect.iter().chain(&self.listen) {
            if !e.contains('/') {
                return Err(format!(
                    "zenoh endpoint {e:?} must be PROTOCOL/ADDRESS (tcp/127.0.0.1:7447)"
                ));
            }
        }
        if self.mode == "client" && self.connect.is_empty() {
            return Err("zenoh.mode = \"client\" needs zenoh.connect endpoints".into());
        }
        Ok(())
    }

    /// Makes `config_file` absolute.
    pub fn resolve_paths(&mut self, abs: &dyn Fn(&Path) -> PathBuf) {
        self.config_file = self.config_file.as_deref().map(abs);
    }
}
