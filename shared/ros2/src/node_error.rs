//! Why a zenoh-speaking node stopped: the one error of the `odometry` and
//! `ros2-publisher` nodes and the bridge halves (`zenoh-tx`, `zenoh-rx`).
//!
//! Contract: the runtime's errors, zenoh's and ROS 2 naming errors
//! ([`Ros2Error`]: the session, a name, a type hash, a refused declaration
//! or put) and a config that is not the node's are told apart; each names
//! what failed. A node stopped by them exits non-zero and `rigcal run`
//! reports it (and restarts it where the pipeline says so).

use crate::node::Ros2Error;
use crate::session::SessionError;
use crate::type_hashes::TypeHashError;

/// Why a zenoh-speaking node stopped.
#[derive(Debug, thiserror::Error)]
pub enum ZenohNodeError {
    /// The runtime (iceoryx2 ports, the node's config).
    #[error(transparent)]
    Runtime(#[from] rigcal_runtime::RuntimeError),
    /// zenoh or a ROS 2 name.
    #[error(transparent)]
    Ros2(#[from] Ros2Error),
    /// The config is not this node's kind's, or lacks the port it needs.
    #[error("node `{node}` {what}")]
    Config {
        /// The node.
        node: String,
        /// What is wrong (`is not an odometry node`).
        what: String,
    },
}

impl ZenohNodeError {
    /// The config of `node` is wrong: `what` (`is not an odometry node`).
    pub fn config(node: &str, what: impl Into<String>) -> Self {
        Self::Config {
            node: node.to_string(),
            what: what.into(),
        }
    }
}

impl From<TypeHashError> for ZenohNodeError {
    fn from(e: TypeHashError) -> Self {
        Self::Ros2(Ros2Error::TypeHash(e))
    }
}

impl From<SessionError> for ZenohNodeError {
    fn from(e: SessionError) -> Self {
        Self::Ros2(Ros2Error::Session(e))
    }
}

impl rigcal_runtime::NodeError for ZenohNodeError {}
