//! [`RigClient`]: the blocking HTTP client of the rig's contract
//! ([`crate::contract`]), on `ureq` without TLS.
//!
//! Contract: every request has a deadline (`timeout`, wall time, for the
//! whole exchange: connect, send, answer, body), so no call blocks longer
//! than that; every failure is a [`RigError`] that names the method and the
//! URL: nothing listening, no answer in time, a connection closed without an
//! answer, an HTTP 4xx/5xx with its status and body, malformed JSON, a
//! height that is not a finite number. It never panics on what the rig
//! sends.
//!
//! ```no_run
//! use rigcal_liftrig::client::RigClient;
//! use rigcal_liftrig::contract::RigRequest;
//! let client = RigClient::new("http://127.0.0.1:18080", Default::default(), std::time::Duration::from_millis(500)).unwrap();
//! let state = client.send(RigRequest::MoveTo(120.0)).unwrap();
//! assert!(state.moving || (state.height_mm - 120.0).abs() < 2.0);
//! ```

use std::io;
use std::time::Duration;

use rigcal_pipeline::kinds::lift::{parse_base_url, LiftPaths};
use serde::de::DeserializeOwned;

use crate::contract::{sim, ErrorBody, RigRequest, RigState, Truth, HEIGHT_ARG};

/// The most of an answer's body the client reads, bytes (a state is ~80).
const MAX_BODY_BYTES: u64 = 64 * 1024;
/// The most of an error body an error message quotes, characters.
const MAX_QUOTED_CHARS: usize = 200;

/// Why a request to the rig failed. Each names `METHOD URL`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RigError {
    /// Nothing accepts connections at the address.
    #[error("{method} {url}: connection refused (is the rig on and at this address?)")]
    Refused {
        /// `GET` or `POST`.
        method: &'static str,
        /// The full URL.
        url: String,
    },
    /// No complete answer within the deadline.
    #[error("{method} {url}: no answer within {timeout_ms} ms")]
    Timeout {
        /// `GET` or `POST`.
        method: &'static str,
        /// The full URL.
        url: String,
        /// The deadline, wall ms.
        timeout_ms: u64,
    },
    /// The connection failed or closed before an answer (reset, host not
    /// found, closed early).
    #[error("{method} {url}: no answer ({detail})")]
    NoAnswer {
        /// `GET` or `POST`.
        method: &'static str,
        /// The full URL.
        url: String,
        /// What the network stack said.
        detail: String,
    },
    /// The rig answered 4xx or 5xx.
    #[error("{method} {url}: HTTP {status}: {body}")]
    Status {
        /// `GET` or `POST`.
        method: &'static str,
        /// The full URL.
        url: String,
        /// The status code.
        status: u16,
        /// The body's `error` text (or the body itself, shortened).
        body: String,
    },
    /// The answer is not HTTP or not the contract's JSON.
    #[error("{method} {url}: malformed answer: {detail}")]
    Malformed {
        /// `GET` or `POST`.
        method: &'static str,
        /// The full URL.
        url: String,
        /// What is wrong with it.
        detail: String,
    },
    /// The answer's height is not a finite number.
    #[error("{method} {url}: height_mm = {height_mm} is not a finite number")]
    NonFinite {
        /// `GET` or `POST`.
        method: &'static str,
        /// The full URL.
        url: String,
        /// What it said.
        height_mm: f64,
    },
    /// The client's own configuration is wrong (a bad base URL or path).
    #[error("lift rig client: {0}")]
    Config(String),
}

impl RigError {
    /// Whether sending the same request again may succeed: everything but a
    /// 4xx (the rig refused the request itself) and a bad configuration.
    pub fn is_retryable(&self) -> bool {
        match self {
            Self::Status { status, .. } => *status >= 500,
            Self::Config(_) => false,
            _ => true,
        }
    }
}

/// A blocking client of one rig.
#[derive(Debug, Clone)]
pub struct RigClient {
    agent: ureq::Agent,
    base: String,
    paths: LiftPaths,
    timeout: Duration,
}

impl RigClient {
    /// A client of the rig at `base_url` (`http://HOST[:PORT]`), with every
    /// request bounded by `timeout` (wall time).
    pub fn new(base_url: &str, paths: LiftPaths, timeout: Duration) -> Result<Self, RigError> {
        let (host, port) = parse_base_url(base_url).map_err(RigError::Config)?;
        for (key, p) in paths.all() {
            if !p.starts_with('/') {
                return Err(RigError::Config(format!(
                    "path {key} = {p:?} must start with /"
                )));
            }
        }
        if timeout.is_zero() {
            return Err(RigError::Config("the request timeout must be > 0".into()));
        }
        let agent: ureq::Agent = ureq::Agent::config_builder()
            .timeout_global(Some(timeout))
            // 4xx/5xx are answers to read (status and body), not transport errors.
            .http_status_as_error(false)
            .build()
            .into();
        Ok(Self {
            agent,
            base: format!("http://{host}:{port}"),
            paths,
            timeout,
        })
    }

    /// `http://HOST:PORT`.
    pub fn base(&self) -> &str {
        &self.base
    }

    /// The full URL of a request.
    pub fn url(&self, request: RigRequest) -> String {
        let p = &self.paths;
        match request {
            RigRequest::State => format!("{}{}", self.base, p.state),
            RigRequest::Ascend => format!("{}{}", self.base, p.ascend),
            RigRequest::Descend => format!("{}{}", self.base, p.descend),
            RigRequest::MoveTo(h) => format!("{}{}?{HEIGHT_ARG}={h}", self.base, p.move_to),
            RigRequest::Stop => format!("{}{}", self.base, p.stop),
        }
    }

    /// Sends `request` and reads the rig's state from the answer.
    pub fn send(&self, request: RigRequest) -> Result<RigState, RigError> {
        let method = request.method();
        let url = self.url(request);
        let state: RigState = self.exchange(method, &url)?;
        if !state.height_mm.is_finite() {
            return Err(RigError::NonFinite {
                method,
                url,
                height_mm: state.height_mm,
            });
        }
        if let Some(t) = state.target_mm.filter(|t| !t.is_finite()) {
            return Err(RigError::Malformed {
                method,
                url,
                detail: format!("target_mm = {t} is not a finite number"),
            });
        }
        Ok(state)
    }

    /// The simulated rig's true height (`GET /sim/truth`; a real rig
    /// answers 404).
    pub fn truth(&self) -> Result<Truth, RigError> {
        self.exchange("GET", &format!("{}{}", self.base, sim::TRUTH))
    }

    /// Injects a fault into the simulated rig: `query` is
    /// `kind=KIND&key=value...` (`POST /sim/fault`).
    pub fn inject_fault(&self, query: &str) -> Result<(), RigError> {
        let url = format!("{}{}?{query}", self.base, sim::FAULT);
        self.exchange::<serde_json::Value>("POST", &url).map(|_| ())
    }

    /// Clears every fault of the simulated rig (`POST /sim/clear`).
    pub fn clear_faults(&self) -> Result<(), RigError> {
        let url = format!("{}{}", self.base, sim::CLEAR);
        self.exchange::<serde_json::Value>("POST", &url).map(|_| ())
    }

    /// One request, its answer's JSON parsed as `T`.
    fn exchange<T: DeserializeOwned>(
        &self,
        method: &'static str,
        url: &str,
    ) -> Result<T, RigError> {
        let result = if method == "GET" {
            self.agent.get(url).call()
        } else {
            self.agent.post(url).send_empty()
        };
        let mut response = result.map_err(|e| self.transport_error(method, url, e))?;
        let status = response.status().as_u16();
        let body = response
            .body_mut()
            .with_config()
            .limit(MAX_BODY_BYTES)
            .lossy_utf8(true)
            .read_to_string()
            .map_err(|e| self.transport_error(method, url, e))?;
        if !(200..300).contains(&status) {
            let text = serde_json::from_str::<ErrorBody>(&body)
                .map(|b| b.error)
                .unwrap_or_else(|_| body.trim().to_string());
            return Err(RigError::Status {
                method,
                url: url.to_string(),
                status,
                body: shorten(&text),
            });
        }
        serde_json::from_str(&body).map_err(|e| RigError::Malformed {
            method,
            url: url.to_string(),
            detail: format!("{e} in {:?}", shorten(&body)),
        })
    }

    fn transport_error(&self, method: &'static str, url: &str, e: ureq::Error) -> RigError {
        let url = url.to_string();
        let no_answer = |detail: String| RigError::NoAnswer {
            method,
            url: url.clone(),
            detail,
        };
        match e {
            ureq::Error::Timeout(_) => RigError::Timeout {
                method,
                url,
                timeout_ms: self.timeout.as_millis() as u64,
            },
            ureq::Error::Io(io) => match io.kind() {
                io::ErrorKind::ConnectionRefused => RigError::Refused { method, url },
                io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock => RigError::Timeout {
                    method,
                    url,
                    timeout_ms: self.timeout.as_millis() as u64,
                },
                _ => no_answer(io.to_string()),
            },
            ureq::Error::HostNotFound => no_answer("host not found".into()),
            ureq::Error::ConnectionFailed => no_answer("connection failed".into()),
            ureq::Error::Protocol(p) => RigError::Malformed {
                method,
                url,
                detail: format!("not HTTP: {p}"),
            },
            ureq::Error::BodyExceedsLimit(n) => RigError::Malformed {
                method,
                url,
                detail: format!("the body exceeds {n} bytes"),
            },
            other => no_answer(other.to_string()),
        }
    }
}

/// `text` cut to [`MAX_QUOTED_CHARS`] characters.
fn shorten(text: &str) -> String {
    match text.char_indices().nth(MAX_QUOTED_CHARS) {
        Some((i, _)) => format!("{}...", &text[..i]),
        None => text.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls_follow_the_paths_and_bad_config_is_refused() {
        let c = RigClient::new(
            "http://127.0.0.1:18080/",
            LiftPaths::default(),
            Duration::from_millis(100),
        )
        .unwrap();
        assert_eq!(c.url(RigRequest::State), "http://127.0.0.1:18080/state");
        assert_eq!(
            c.url(RigRequest::MoveTo(120.5)),
            "http://127.0.0.1:18080/move?height_mm=120.5"
        );
        let paths = LiftPaths {
            stop: "halt".into(),
            ..Default::default()
        };
        let err = RigClient::new("http://rig", paths, Duration::from_millis(1)).unwrap_err();
        assert!(err.to_string().contains("\"halt\""), "{err}");
        let err = RigClient::new("ftp://rig", LiftPaths::default(), Duration::from_millis(1))
            .unwrap_err();
        assert!(err.to_string().contains("ftp://rig"), "{err}");
    }

    #[test]
    fn long_bodies_are_shortened_on_a_char_boundary() {
        let s = "é".repeat(500);
        let short = shorten(&s);
        assert_eq!(short.chars().count(), MAX_QUOTED_CHARS + 3);
        assert_eq!(shorten("ok"), "ok");
    }
}
