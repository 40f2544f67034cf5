//! `sim-rig`: the simulated lift rig, a real HTTP server on the rig's
//! contract (`docs/lift-rig.md`) with motion at a configured speed between
//! end stops, on the run's clock, an encoder error per stop, and scheduled
//! faults. It has no ports: the `lift` bridge talks to it over HTTP and the
//! simulated camera asks it for the board's true height (`GET /sim/truth`).
//! Sim mode only; a service.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::{Findings, Kind, NodeView};
use crate::model::{Mode, PortType};

/// What a simulated fault does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SimFaultKind {
    /// Accepts the connection and never answers.
    NoAnswer,
    /// Answers every rig request with 500 (a motor driver fault).
    #[serde(rename = "http_500")]
    Http500,
    /// The lift stops at `at_mm` on its way while still reporting that it
    /// moves, until a `POST /stop`.
    Stall,
    /// Reports the height plus `offset_mm`.
    WrongHeight,
    /// Answers after `delay_ms` of wall time.
    Slow,
}

impl SimFaultKind {
    /// Every kind with its name (`kind = "..."`, `--fault NAME`,
    /// `POST /sim/fault?kind=NAME`).
    pub const ALL: [(SimFaultKind, &'static str); 5] = [
        (Self::NoAnswer, "no_answer"),
        (Self::Http500, "http_500"),
        (Self::Stall, "stall"),
        (Self::WrongHeight, "wrong_height"),
        (Self::Slow, "slow"),
    ];

    /// The kind's name.
    pub fn name(self) -> &'static str {
        Self::ALL
            .iter()
            .find(|(k, _)| *k == self)
            .map_or("?", |(_, n)| n)
    }

    /// The kind of a name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.iter().find(|(_, n)| *n == name).map(|(k, _)| *k)
    }
}

/// One fault of the simulated rig. Rig requests (the contract's endpoints,
/// not `/sim/...`) are counted from 1: the fault is armed once
/// `after_requests` of them were served, and then lasts `count` requests
/// (`None`: until `POST /sim/clear`). A stall instead triggers when the
/// armed lift reaches `at_mm` and lasts until `POST /stop`.
///
/// `{ kind = "http_500", after_requests = 30, count = 5 }` answers requests
/// 31 to 35 with 500; `{ kind = "stall", at_mm = 120 }` stalls the first
/// move that passes 120 mm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimFault {
    /// What the fault does.
    pub kind: SimFaultKind,
    /// Rig requests served before the fault is armed.
    #[serde(default)]
    pub after_requests: u64,
    /// Rig requests the fault lasts (not for `stall`); `None`: until cleared.
    #[serde(default)]
    pub count: Option<u64>,
    /// `stall`: the height the lift sticks at, mm (required).
    #[serde(default)]
    pub at_mm: Option<f64>,
    /// `wrong_height`: added to the reported height, mm (default 1000).
    #[serde(default)]
    pub offset_mm: Option<f64>,
    /// `slow`: delay before each answer, wall ms (default 1000).
    #[serde(default)]
    pub delay_ms: Option<u64>,
}

impl SimFault {
    /// `wrong_height`'s offset when none is given, mm.
    pub const DEFAULT_OFFSET_MM: f64 = 1000.0;
    /// `slow`'s delay when none is given, wall ms.
    pub const DEFAULT_DELAY_MS: u64 = 1000;

    /// A fault of `kind` from the start, lasting until cleared.
    pub fn new(kind: SimFaultKind) -> Self {
        Self {
            kind,
            after_requests: 0,
            count: None,
            at_mm: None,
            offset_mm: None,
            delay_ms: None,
        }
    }

    /// A fault from its kind's name and `key=value` pairs (the command
    /// line's `--fault stall:at_mm=120` and the control endpoint's query),
    /// validated.
    pub fn from_pairs<'a>(
        kind: &str,
        pairs: impl IntoIterator<Item = (&'a str, &'a str)>,
    ) -> Result<Self, String> {
        let k = SimFaultKind::from_name(kind).ok_or_else(|| {
            let names: Vec<&str> = SimFaultKind::ALL.iter().map(|(_, n)| *n).collect();
            format!("unknown fault kind {kind:?} (kinds: {})", names.join(", "))
        })?;
        let mut f = Self::new(k);
        for (key, value) in pairs {
            let bad = |what: &str| format!("fault {kind}: {key}={value:?} is not {what}");
            match key {
                "after_requests" => {
                    f.after_requests = value.parse().map_err(|_| bad("a count"))?
                }
                "count" => f.count = Some(value.parse().map_err(|_| bad("a count"))?),
                "at_mm" => f.at_mm = Some(value.parse().map_err(|_| bad("a height in mm"))?),
                "offset_mm" => {
                    f.offset_mm = Some(value.parse().map_err(|_| bad("a length in mm"))?)
                }
                "delay_ms" => {
                    f.delay_ms = Some(value.parse().map_err(|_| bad("a number of ms"))?)
                }
                _ => {
                    return Err(format!(
                        "fault {kind}: unknown key {key:?} (keys: after_requests, count, at_mm, offset_mm, delay_ms)"
                    ))
                }
            }
        }
        f.validate()?;
        Ok(f)
    }

    /// `KIND[:key=value,...]`, as `rigcal sim-rig --fault` takes it.
    pub fn parse_spec(spec: &str) -> Result<Self, String> {
        let (kind, rest) = spec.split_once(':').unwrap_or((spec, ""));
        let mut pairs = Vec::new();
        for pair in rest.split(',').filter(|p| !p.is_empty()) {
            let (k, v) = pair
                .split_once('=')
                .ok_or_else(|| format!("fault {spec:?}: {pair:?} is not key=value"))?;
            pairs.push((k, v));
        }
        Self::from_pairs(kind, pairs)
    }

    /// Rejects what the simulated rig cannot do: a stall without a height,
    /// keys that do not belong to the kind, non-finite numbers, `count = 0`.
    pub fn validate(&self) -> Result<(), String> {
        let kind = self.kind.name();
        let only = |key: &str, set: bool, owner: SimFaultKind| {
            if set && self.kind != owner {
                Err(format!("fault {kind}: {key} belongs to {}", owner.name()))
            } else {
                Ok(())
            }
        };
        only("at_mm", self.at_mm.is_some(), SimFaultKind::Stall)?;
        only(
            "offset_mm",
            self.offset_mm.is_some(),
            SimFaultKind::WrongHeight,
        )?;
        only("delay_ms", self.delay_ms.is_some(), SimFaultKind::Slow)?;
        if self.kind == SimFaultKind::Stall {
            match self.at_mm {
                None => return Err("fault stall needs at_mm (the height it sticks at)".into()),
                Some(h) if !h.is_finite() => {
                    return Err(format!("fault stall: at_mm = {h} is not finite"))
                }
                _ => {}
            }
            if self.count.is_some() {
                return Err("fault stall lasts until POST /stop: it takes no count".into());
            }
        }
        if self.count == Some(0) {
            return Err(format!("fault {kind}: count = 0 never happens"));
        }
        if let Some(o) = self.offset_mm {
            if !o.is_finite() {
                return Err(format!("fault {kind}: offset_mm = {o} is not finite"));
            }
        }
        Ok(())
    }
}

/// The `params` of a sim-rig node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimRigParams {
    /// Address to serve on, `IP:PORT` (port 0: any free port).
    pub listen: String,
    /// Travel speed, mm/s of run time.
    pub speed_mm_s: f64,
    /// The end stops: lowest and highest height, mm.
    pub height_range_mm: [f64; 2],
    /// Height at start, mm.
    pub start_mm: f64,
    /// Standard deviation of the reported height's error, drawn anew at
    /// every stop, mm.
    pub encoder_sigma_mm: f64,
    /// Seed of the encoder error.
    pub seed: u64,
    /// Scheduled faults.
    pub faults: Vec<SimFault>,
    /// A file to append every rig request served to, one JSON line each
    /// (run time, method, path, query, status, the state answered); `None`:
    /// no log. What a client did to the rig stays readable after the rig
    /// is gone (a run's last `POST /stop`, say).
    pub request_log: Option<PathBuf>,
}

impl Default for SimRigParams {
    fn default() -> Self {
        Self {
            listen: "127.0.0.1:18080".into(),
            speed_mm_s: 50.0,
            height_range_mm: [0.0, 300.0],
            start_mm: 0.0,
            encoder_sigma_mm: 0.1,
            seed: 1,
            faults: Vec::new(),
            request_log: None,
        }
    }
}

impl SimRigParams {
    /// The params' own rules (also what `rigcal sim-rig` checks).
    pub fn validate(&self) -> Result<(), Vec<(&'static str, String)>> {
        let mut errors = Vec::new();
        if self.listen.parse::<SocketAddr>().is_err() {
            errors.push((
                "listen",
                format!("listen = {:?} is not IP:PORT", self.listen),
            ));
        }
        if !(self.speed_mm_s.is_finite() && self.speed_mm_s > 0.0) {
            errors.push((
                "speed_mm_s",
                format!("speed_mm_s must be positive, got {}", self.speed_mm_s),
            ));
        }
        let [lo, hi] = self.height_range_mm;
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            errors.push((
                "height_range_mm",
                format!("height_range_mm [{lo}, {hi}] must be finite with min < max"),
            ));
        } else if !(lo..=hi).contains(&self.start_mm) {
            errors.push((
                "start_mm",
                format!(
                    "start_mm = {} is outside height_range_mm [{lo}, {hi}]",
                    self.start_mm
                ),
            ));
        }
        if !(self.encoder_sigma_mm.is_finite() && self.encoder_sigma_mm >= 0.0) {
            errors.push((
                "encoder_sigma_mm",
                format!(
                    "encoder_sigma_mm must be >= 0, got {}",
                    self.encoder_sigma_mm
                ),
            ));
        }
        for f in &self.faults {
            if let Err(e) = f.validate() {
                errors.push(("faults", e));
            }
        }
        if errors.is_empty() {
            Ok(())
        } else {
            Err(errors)
        }
    }
}

impl Kind for SimRigParams {
    const MODES: &'static [Mode] = &[Mode::Sim];
    const OUTPUTS: &'static [PortType] = &[];

    fn input_types(_port: &str) -> Result<&'static [PortType], &'static str> {
        Err("has no inputs (the lift bridge talks to it over HTTP)")
    }

    fn resolve_paths(&mut self, abs: &dyn Fn(&Path) -> PathBuf) {
        self.request_log = self.request_log.as_deref().map(abs);
    }

    fn serves(&self) -> Option<SocketAddr> {
        self.listen.parse().ok()
    }

    fn check(&self, node: &NodeView<'_>, findings: &mut Findings) {
        if let Err(errors) = self.validate() {
            for (key, message) in errors {
                findings.bad_param(format!("{}.params.{key}", node.id), node.line, message);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fault_specs_parse_and_say_what_is_wrong() {
        let f = SimFault::parse_spec("http_500:after_requests=30,count=5").unwrap();
        assert_eq!(
            (f.kind, f.after_requests, f.count),
            (SimFaultKind::Http500, 30, Some(5))
        );
        let s = SimFault::parse_spec("stall:at_mm=120").unwrap();
        assert_eq!(s.at_mm, Some(120.0));
        assert_eq!(
            SimFault::parse_spec("no_answer").unwrap(),
            SimFault::new(SimFaultKind::NoAnswer)
        );
        for (spec, says) in [
            ("stall", "needs at_mm"),
            ("lava", "unknown fault kind \"lava\""),
            ("slow:delay=3", "unknown key \"delay\""),
            ("slow:at_mm=3", "at_mm belongs to stall"),
            ("http_500:count=0", "count = 0"),
            ("http_500:count=x", "count=\"x\" is not a count"),
            ("stall:at_mm=NaN", "not finite"),
            ("slow:300", "is not key=value"),
        ] {
            let err = SimFault::parse_spec(spec).unwrap_err();
            assert!(err.contains(says), "{spec}: {err}");
        }
    }

    #[test]
    fn serde_spells_fault_kinds_as_their_names() {
        for (k, name) in SimFaultKind::ALL {
            assert_eq!(serde_json::to_string(&k).unwrap(), format!("\"{name}\""));
            assert_eq!(SimFaultKind::from_name(name), Some(k));
        }
    }

    #[test]
    fn params_are_checked_by_key() {
        assert!(SimRigParams::default().validate().is_ok());
        let p = SimRigParams {
            listen: "localhost".into(),
            start_mm: 400.0,
            speed_mm_s: 0.0,
            ..Default::default()
        };
        let keys: Vec<&str> = p.validate().unwrap_err().iter().map(|e| e.0).collect();
        assert_eq!(keys, ["listen", "speed_mm_s", "start_mm"]);
    }
}
