//! A zenoh session from a node's `params.zenoh`.
//!
//! Contract: [`zenoh_config`] builds the `zenoh::Config` that
//! [`ZenohSessionParams`] describes: `config_file` first (zenoh's JSON5),
//! then `mode`, `listen` and `connect` endpoints, scouting (multicast and
//! gossip off unless `scouting = true`), then every `config` entry by key
//! path, so TLS and access control pass through untouched. A peer that is
//! not there yet, or goes away, is retried by zenoh in the background: the
//! session opens anyway and the node keeps running.

use rigcal_pipeline::kinds::zenoh_session::ZenohSessionParams;

/// Why a zenoh session could not be configured or opened.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// A key the config refused (the key and zenoh's words).
    #[error("zenoh config `{key}` = {value}: {why}")]
    Config {
        /// The key path.
        key: String,
        /// The JSON5 value.
        value: String,
        /// zenoh's message.
        why: String,
    },
    /// The config file could not be read or parsed.
    #[error("zenoh config file {path}: {why}")]
    File {
        /// The file.
        path: String,
        /// zenoh's message.
        why: String,
    },
    /// zenoh could not open the session (a port in use, a bad certificate).
    #[error("cannot open the zenoh session: {0}")]
    Open(String),
}

fn insert(c: &mut zenoh::Config, key: &str, json5: String) -> Result<(), SessionError> {
    c.insert_json5(key, &json5)
        .map_err(|e| SessionError::Config {
            key: key.to_string(),
            value: json5,
            why: e.to_string(),
        })
}

fn json(v: &impl serde::Serialize) -> String {
    serde_json::to_string(v).expect("config values serialize")
}

/// The zenoh config of `p`.
pub fn zenoh_config(p: &ZenohSessionParams) -> Result<zenoh::Config, SessionError> {
    let mut c = match &p.config_file {
        Some(path) => zenoh::Config::from_file(path).map_err(|e| SessionError::File {
            path: path.display().to_string(),
            why: e.to_string(),
        })?,
        None => zenoh::Config::default(),
    };
    insert(&mut c, "mode", json(&p.mode))?;
    if !p.listen.is_empty() {
        insert(&mut c, "listen/endpoints", json(&p.listen))?;
    }
    if !p.connect.is_empty() {
        insert(&mut c, "connect/endpoints", json(&p.connect))?;
    }
    insert(&mut c, "scouting/multicast/enabled", json(&p.scouting))?;
    insert(&mut c, "scouting/gossip/enabled", json(&p.scouting))?;
    // Latched publishers (zenoh-ext's AdvancedPublisher cache) need sample
    // timestamps; rmw_zenoh's default session config turns them on too.
    insert(
        &mut c,
        "timestamping/enabled",
        r#"{ "router": true, "peer": true, "client": true }"#.into(),
    )?;
    for (key, value) in &p.config {
        insert(&mut c, key, json(value))?;
    }
    Ok(c)
}

/// Opens the session of `p`.
pub fn open_session(p: &ZenohSessionParams) -> Result<zenoh::Session, SessionError> {
    use zenoh::Wait;
    let c = zenoh_config(p)?;
    zenoh::open(c)
        .wait()
        .map_err(|e| SessionError::Open(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_scouting_and_pass_through_keys_reach_the_config() {
        let mut p = ZenohSessionParams {
            listen: vec!["tcp/127.0.0.1:0".into()],
            connect: vec!["tcp/127.0.0.1:7447".into()],
            ..Default::default()
        };
        p.config.insert(
            "transport/link/tx/lease".into(),
            toml::Value::Integer(12000),
        );
        let c = zenoh_config(&p).unwrap();
        let connect = c.get_json("connect/endpoints").unwrap();
        assert!(connect.contains("127.0.0.1:7447"), "{connect}");
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert_eq!(c.get_json("scouting/gossip/enabled").unwrap(), "false");
        assert_eq!(c.get_json("transport/link/tx/lease").unwrap(), "12000");
        p.config
            .insert("no/such/key".into(), toml::Value::Boolean(true));
        let e = zenoh_config(&p).unwrap_err().to_string();
        assert!(e.contains("no/such/key"), "{e}");
    }

    /// The first TOML block after `heading` in `doc`.
    fn toml_after(doc: &str, heading: &str) -> toml::Table {
        let section = &doc[doc.find(heading).expect("the section")..];
        let start = section.find("```toml\n").expect("a toml block") + "```toml\n".len();
        let end = start + section[start..].find("```").expect("the block's end");
        section[start..end].parse().unwrap()
    }

    /// The locked-down setups the docs show (mutual TLS, access control)
    /// are ones zenoh accepts key by key.
    #[test]
    fn the_documented_locked_down_setups_are_valid_zenoh_configs() {
        let t = toml_after(
            include_str!("../../../docs/pipeline.md"),
            "A locked-down edge",
        );
        let edge: ZenohSessionParams = t["nodes"]["solver"]["inputs"]["corners"]["zenoh"]
            .clone()
            .try_into()
            .unwrap();
        let c = zenoh_config(&edge).unwrap();
        assert_eq!(c.get_json("access_control/enabled").unwrap(), "true");

        let t = toml_after(
            include_str!("../../../docs/ros2.md"),
            "## A locked-down robot",
        );
        let p: ZenohSessionParams = t["nodes"]["robot"]["params"]["zenoh"]
            .clone()
            .try_into()
            .unwrap();
        p.validate().unwrap();
        let c = zenoh_config(&p).unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"client\"");
        assert_eq!(
            c.get_json("transport/link/tls/enable_mtls").unwrap(),
            "true"
        );
        assert_eq!(c.get_json("access_control/enabled").unwrap(), "true");
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
    }
}
