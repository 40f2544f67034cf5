//! rmw_zenoh's names: topic key expressions, DDS type names, liveliness
//! tokens and the QoS chunk.
//!
//! Contract (rmw_zenoh `design.md`, Jazzy and later): a topic's data goes on
//! `<domain>/<topic without its outer slashes>/<dds type>/<type hash>`, the
//! DDS type of `pkg/msg/Name` being `pkg::msg::dds_::Name_`. A node and each
//! of its publishers and subscribers hold a liveliness token
//! `@ros2_lv/<domain>/<zid>/<nid>/<id>/<NN|MP|MS>/<enclave>/<namespace>/<node>[/<topic>/<type>/<hash>/<qos>]`,
//! every `/` inside a chunk replaced by `%`; that is what `ros2 topic list`
//! and `ros2 node list` read.
//!
//! Key design decision: names are plain strings built here and nowhere
//! else, so the one place that must match rmw_zenoh byte for byte is small
//! and unit-tested against the examples of its design document.

/// A ROS 2 message type, `pkg/msg/Name` (e.g. `nav_msgs/msg/Odometry`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RosType {
    /// `pkg/msg/Name`.
    pub name: String,
}

/// Why a ROS 2 name was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NameError {
    /// A type not of the form `pkg/msg/Name`.
    #[error("ROS 2 type {0:?} is not of the form pkg/msg/Name")]
    BadType(String),
    /// A topic that is empty, not absolute or holds characters zenoh keys cannot.
    #[error(
        "ROS 2 topic {0:?} must start with `/` and hold no `*`, `$`, `?`, `#`, `//` or whitespace"
    )]
    BadTopic(String),
}

impl RosType {
    /// Checks `pkg/msg/Name`.
    pub fn new(name: &str) -> Result<Self, NameError> {
        let parts: Vec<&str> = name.split('/').collect();
        match parts.as_slice() {
            [pkg, "msg", msg] if !pkg.is_empty() && !msg.is_empty() => Ok(Self {
                name: name.to_string(),
            }),
            _ => Err(NameError::BadType(name.to_string())),
        }
    }

    /// The DDS type name rmw_zenoh puts in keys: `pkg::msg::dds_::Name_`.
    pub fn dds_name(&self) -> String {
        let (pkg_msg, msg) = self.name.rsplit_once('/').unwrap_or(("", &self.name));
        format!("{}::dds_::{msg}_", pkg_msg.replace('/', "::"))
    }
}

/// Checks a topic name (`/odom`, `/robot1/odom`).
pub fn check_topic(topic: &str) -> Result<(), NameError> {
    let bad = !topic.starts_with('/')
        || topic.len() < 2
        || topic.contains("//")
        || topic
            .chars()
            .any(|c| c.is_whitespace() || matches!(c, '*' | '$' | '?' | '#'));
    if bad {
        Err(NameError::BadTopic(topic.to_string()))
    } else {
        Ok(())
    }
}

/// The topic without one leading and one trailing `/`.
fn strip_slashes(topic: &str) -> &str {
    let t = topic.strip_prefix('/').unwrap_or(topic);
    t.strip_suffix('/').unwrap_or(t)
}

/// The data key expression `<domain>/<topic>/<dds type>/<hash>`.
pub fn topic_key(domain: u32, topic: &str, ty: &RosType, hash: &str) -> String {
    format!("{domain}/{}/{}/{hash}", strip_slashes(topic), ty.dds_name())
}

/// The key expression matching `topic`'s data of type `ty` under any type
/// hash (`<domain>/<topic>/<dds type>/*`): a subscriber listens on it to
/// report a peer whose hash differs instead of never hearing it.
pub fn topic_key_any_hash(domain: u32, topic: &str, ty: &RosType) -> String {
    format!("{domain}/{}/{}/*", strip_slashes(topic), ty.dds_name())
}

/// `/` to `%`, as rmw_zenoh mangles every chunk of a liveliness token.
pub fn mangle(s: &str) -> String {
    s.replace('/', "%")
}

/// What a liveliness token announces.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EntityKind {
    /// `NN`: a node.
    Node,
    /// `MP`: a message publisher.
    Publisher,
    /// `MS`: a message subscriber.
    Subscriber,
}

impl EntityKind {
    /// The token's entity chunk.
    pub fn code(self) -> &'static str {
        match self {
            Self::Node => "NN",
            Self::Publisher => "MP",
            Self::Subscriber => "MS",
        }
    }
}

/// The QoS of one endpoint, as far as rigcal sets it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// `KEEP_LAST` depth.
    pub depth: u32,
    /// Transient-local (latched) instead of volatile.
    pub transient_local: bool,
}

impl Qos {
    /// The token's QoS chunk: `<rel>:<dur>:<hist>,<depth>:<deadline>:<lifespan>:<liveliness>`,
    /// each component empty where it is rmw_zenoh's default (reliable,
    /// volatile, keep-last 42, infinite durations, automatic liveliness);
    /// transient-local is durability `1`.
    pub fn chunk(self) -> String {
        let durability = if self.transient_local { "1" } else { "" };
        let depth = if self.depth == 42 {
            String::new()
        } else {
            self.depth.to_string()
        };
        format!(":{durability}:,{depth}:,:,:,,")
    }
}

/// The node's part of every token: `@ros2_lv/<domain>/<zid>/<nid>/<id>/<kind>/<enclave>/<ns>/<node>`.
pub fn node_token(
    domain: u32,
    zid: &str,
    nid: u32,
    id: u32,
    kind: EntityKind,
    node: &str,
) -> String {
    format!(
        "@ros2_lv/{domain}/{zid}/{nid}/{id}/{}/%/%/{}",
        kind.code(),
        mangle(node)
    )
}

/// A publisher's or subscriber's token: the node part, then
/// `/<topic>/<dds type>/<hash>/<qos>`, all mangled.
#[allow(clippy::too_many_arguments)]
pub fn endpoint_token(
    domain: u32,
    zid: &str,
    nid: u32,
    id: u32,
    kind: EntityKind,
    node: &str,
    topic: &str,
    ty: &RosType,
    hash: &str,
    qos: Qos,
) -> String {
    format!(
        "{}/{}/{}/{}/{}",
        node_token(domain, zid, nid, id, kind, node),
        mangle(topic),
        mangle(&ty.dds_name()),
        mangle(hash),
        qos.chunk()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_and_tokens_match_rmw_zenoh_design_examples() {
        let string = RosType::new("std_msgs/msg/String").unwrap();
        assert_eq!(string.dds_name(), "std_msgs::msg::dds_::String_");
        let hash = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18";
        assert_eq!(
            topic_key(0, "/chatter", &string, hash),
            format!("0/chatter/std_msgs::msg::dds_::String_/{hash}")
        );
        assert_eq!(
            topic_key(0, "/robot1/chatter", &string, hash),
            format!("0/robot1/chatter/std_msgs::msg::dds_::String_/{hash}")
        );
        assert_eq!(
            node_token(
                0,
                "aac3178e146ba6f1fc6e6a4085e77f21",
                0,
                0,
                EntityKind::Node,
                "listener"
            ),
            "@ros2_lv/0/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
        );
        let qos = Qos {
            depth: 7,
            transient_local: false,
        };
        assert_eq!(
            endpoint_token(0, "8b20917502ee955ac4476e0266340d5c", 0, 10, EntityKind::Publisher, "talker", "/chatter", &string, hash, qos),
            format!("@ros2_lv/0/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/{hash}/::,7:,:,:,,")
        );
        assert_eq!(
            Qos {
                depth: 1,
                transient_local: true
            }
            .chunk(),
            ":1:,1:,:,:,,"
        );
    }

    #[test]
    fn bad_names_are_refused() {
        assert!(RosType::new("nav_msgs/Odometry").is_err());
        assert!(check_topic("odom").is_err());
        assert!(check_topic("/od*m").is_err());
        assert!(check_topic("/odom").is_ok());
    }
}
