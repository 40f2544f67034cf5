//! `lift`: the lift bridge. It drives the calibration rig's lift over HTTP
//! (the contract in `docs/lift-rig.md`, implemented by the rig's firmware
//! and by the `sim-rig` kind), acts on the sequencer's `LiftTo` and
//! `LiftStop` commands, and publishes the lift's `LiftState`. Live and sim
//! modes; a service.
//!
//! Times: `timeout_ms` is wall time (an HTTP request's deadline); every
//! other duration is run time, on the run's clock.

use serde::{Deserialize, Serialize};

use super::{Findings, Kind, NodeView};
use crate::model::{Mode, PortType};

/// The rig's endpoint paths, relative to `base_url`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LiftPaths {
    /// `GET`: the rig's state.
    pub state: String,
    /// `POST`: drive to the upper end stop.
    pub ascend: String,
    /// `POST`: drive to the lower end stop.
    pub descend: String,
    /// `POST ?height_mm=H`: drive to height H.
    pub move_to: String,
    /// `POST`: stop where it is.
    pub stop: String,
}

impl Default for LiftPaths {
    fn default() -> Self {
        Self {
            state: "/state".into(),
            ascend: "/ascend".into(),
            descend: "/descend".into(),
            move_to: "/move".into(),
            stop: "/stop".into(),
        }
    }
}

impl LiftPaths {
    /// Every path with its key, in a fixed order.
    pub fn all(&self) -> [(&'static str, &str); 5] {
        [
            ("state", &self.state),
            ("ascend", &self.ascend),
            ("descend", &self.descend),
            ("move_to", &self.move_to),
            ("stop", &self.stop),
        ]
    }
}

/// The `params` of a lift node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LiftParams {
    /// The rig's base URL, `http://HOST[:PORT]` (port 80 when left out).
    pub base_url: String,
    /// The endpoint paths.
    pub paths: LiftPaths,
    /// Deadline of each HTTP request, wall ms.
    pub timeout_ms: u64,
    /// Poll the rig's state this often, run ms (never more often than every
    /// 10 ms of wall time).
    pub poll_ms: u64,
    /// A failed request is retried this many times before it is a fault.
    pub retries: u32,
    /// Wait between retries, run ms.
    pub retry_backoff_ms: u64,
    /// Lowest and highest height the lift may be at or be sent to, mm.
    pub height_range_mm: [f64; 2],
    /// A move has arrived when the rig is at rest within this of its target,
    /// mm; also the slack on `height_range_mm` for a reported height.
    pub tolerance_mm: f64,
    /// A moving lift must gain more than this much height ...
    pub stall_mm: f64,
    /// ... within this much run time (ms), or it has stalled.
    pub stall_ms: u64,
    /// A move must arrive within this much run time, ms.
    pub move_timeout_ms: u64,
    /// Publish the state at least this often, run ms.
    pub heartbeat_ms: u64,
}

impl Default for LiftParams {
    fn default() -> Self {
        Self {
            // The ESP-01's own access point serves at 192.168.4.1.
            base_url: "http://192.168.4.1:80".into(),
            paths: LiftPaths::default(),
            timeout_ms: 500,
            poll_ms: 100,
            retries: 2,
            retry_backoff_ms: 200,
            height_range_mm: [0.0, 300.0],
            tolerance_mm: 2.0,
            stall_mm: 1.0,
            stall_ms: 1_000,
            move_timeout_ms: 30_000,
            heartbeat_ms: 1_000,
        }
    }
}

/// A base URL `http://HOST[:PORT]` (an optional trailing `/`), split into
/// its host and port; the error says what is wrong with it.
pub fn parse_base_url(url: &str) -> Result<(String, u16), String> {
    let Some(rest) = url.strip_prefix("http://") else {
        return Err(format!(
            "base URL {url:?} must start with http:// (the rig speaks plain HTTP)"
        ));
    };
    let rest = rest.strip_suffix('/').unwrap_or(rest);
    if rest.contains('/') || rest.contains('?') || rest.contains('#') || rest.contains('@') {
        return Err(format!(
            "base URL {url:?} must be http://HOST[:PORT] (paths are the `paths` params)"
        ));
    }
    let (host, port) = match rest.rsplit_once(':') {
        Some((h, p)) => {
            let port = p.parse::<u16>().ok().filter(|&p| p > 0).ok_or_else(|| {
                format!("base URL {url:?}: port {p:?} is not a number in 1..=65535")
            })?;
            (h, port)
        }
        None => (rest, 80),
    };
    let host_ok = !host.is_empty()
        && host
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '.' || c == '-');
    if !host_ok {
        return Err(format!(
            "base URL {url:?}: host {host:?} is not a host name or IPv4 address"
        ));
    }
    Ok((host.to_string(), port))
}

/// Whether `[lo, hi]` is a finite, ordered range (`lo < hi`).
pub(crate) fn check_range(
    findings: &mut Findings,
    subject: String,
    line: usize,
    [lo, hi]: [f64; 2],
) {
    if !(lo.is_finite() && hi.is_finite() && lo < hi) {
        findings.bad_param(
            subject,
            line,
            format!("height_range_mm [{lo}, {hi}] must be finite with min < max"),
        );
    }
}

impl Kind for LiftParams {
    const MODES: &'static [Mode] = &[Mode::Live, Mode::Sim];
    const OUTPUTS: &'static [PortType] = &[PortType::LiftState];

    fn input_types(port: &str) -> Result<&'static [PortType], &'static str> {
        if port == "commands" {
            Ok(&[PortType::Command])
        } else {
            Err("accepts only a `commands` input (Command)")
        }
    }

    fn reaches(&self) -> Vec<(String, u16)> {
        parse_base_url(&self.base_url).into_iter().collect()
    }

    fn check(&self, node: &NodeView<'_>, findings: &mut Findings) {
        let id = node.id;
        let line = node.line;
        if !node.has_output(PortType::LiftState) {
            findings.missing_port(node, "output", PortType::LiftState);
        }
        if let Err(message) = parse_base_url(&self.base_url) {
            findings.bad_param(format!("{id}.params.base_url"), line, message);
        }
        for (key, path) in self.paths.all() {
            if !path.starts_with('/') || path.contains(['?', '#', ' ']) {
                findings.bad_param(
                    format!("{id}.params.paths.{key}"),
                    line,
                    format!("path {path:?} must start with / and hold no query"),
                );
            }
        }
        check_range(
            findings,
            format!("{id}.params.height_range_mm"),
            line,
            self.height_range_mm,
        );
        for (key, ms) in [
            ("timeout_ms", self.timeout_ms),
            ("poll_ms", self.poll_ms),
            ("stall_ms", self.stall_ms),
            ("move_timeout_ms", self.move_timeout_ms),
            ("heartbeat_ms", self.heartbeat_ms),
        ] {
            if ms == 0 {
                findings.bad_param(
                    format!("{id}.params.{key}"),
                    line,
                    format!("{key} must be > 0"),
                );
            }
        }
        for (key, mm) in [
            ("tolerance_mm", self.tolerance_mm),
            ("stall_mm", self.stall_mm),
        ] {
            if !(mm.is_finite() && mm > 0.0) {
                findings.bad_param(
                    format!("{id}.params.{key}"),
                    line,
                    format!("{key} must be a positive number of mm, got {mm}"),
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base_urls_are_http_host_and_port() {
        assert_eq!(
            parse_base_url("http://127.0.0.1:18080").unwrap(),
            ("127.0.0.1".into(), 18080)
        );
        assert_eq!(
            parse_base_url("http://rig.local/").unwrap(),
            ("rig.local".into(), 80)
        );
        for bad in [
            "https://rig:443",
            "rig:80",
            "http://",
            "http://rig:0",
            "http://rig:99999",
            "http://rig:80/api",
            "http://user@rig",
            "http://ri g",
        ] {
            let err = parse_base_url(bad).unwrap_err();
            assert!(err.contains(bad), "{err}");
        }
    }
}
