//! [`SimRig`]: the simulated lift rig, a real HTTP server on 127.0.0.1 (or
//! any address) that serves the rig's contract ([`crate::contract`]) the
//! way the firmware does, plus control endpoints for tests and the
//! simulated camera (`/sim/fault`, `/sim/clear`, `/sim/truth`).
//!
//! Contract: the lift moves at `speed_mm_s` of *run* time (the [`Clock`]
//! it is given, so a fast clock makes it travel faster on the wall) between
//! the end stops `height_range_mm`. The height it reports carries an
//! encoder error drawn from N(0, `encoder_sigma_mm`) anew at every stop
//! (seeded: the same commands give the same readings); `GET /sim/truth`
//! answers the true height. Faults come from the params' schedule or from
//! `POST /sim/fault?kind=...` (see
//! [`SimFault`]); `/sim/...` requests are never faulted and never counted.
//!
//! Key design decision: the server is std's `TcpListener` with one accept
//! thread and [`WORKERS`] worker threads fed by a bounded channel, not a
//! framework: its threads are bounded whatever clients do, a connection
//! that must get no answer is parked (kept open, at most [`MAX_PARKED`])
//! instead of holding a thread, and dropping the [`SimRig`] stops and joins
//! every thread. Every answer closes its connection (`Connection: close`),
//! as an ESP-01 does.
//!
//! ```
//! use rigcal_liftrig::sim::SimRig;
//! use rigcal_pipeline::kinds::sim_rig::SimRigParams;
//! let params = SimRigParams { listen: "127.0.0.1:0".into(), ..Default::default() };
//! let rig = SimRig::start(&params, rigcal_pipeline::Clock::starting_now(100.0)).unwrap();
//! assert!(rig.url().starts_with("http://127.0.0.1:"));
//! assert_eq!(rig.truth().height_mm, 0.0);
//! ```

use std::io::{self, BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::Normal;
use rigcal_pipeline::kinds::lift::LiftPaths;
use rigcal_pipeline::kinds::sim_rig::{SimFault, SimFaultKind, SimRigParams};
use rigcal_pipeline::Clock;

use crate::contract::{sim, ErrorBody, RigState, Truth, HEIGHT_ARG};

/// Worker threads that answer requests.
pub const WORKERS: usize = 4;
/// Accepted connections waiting for a worker; more are closed unanswered.
const BACKLOG: usize = 16;
/// Connections held open without an answer (`no_answer`); the oldest is
/// closed when more come.
pub const MAX_PARKED: usize = 32;
/// How long a worker waits for a client's request, wall time.
const READ_TIMEOUT: Duration = Duration::from_secs(1);
/// Largest request head (request line and headers), bytes.
const MAX_HEAD_BYTES: usize = 8 * 1024;

/// Why the simulated rig could not start.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// Its params break a rule.
    #[error("sim-rig params: {0}")]
    Params(String),
    /// The address could not be bound.
    #[error("sim-rig: cannot listen on {listen}: {source}")]
    Bind {
        /// The address asked for.
        listen: String,
        /// The OS's error.
        source: io::Error,
    },
    /// A thread could not be started.
    #[error("sim-rig: cannot start a thread: {0}")]
    Thread(io::Error),
    /// The request log could not be opened.
    #[error("sim-rig: cannot open the request log {}: {source}", path.display())]
    RequestLog {
        /// The file.
        path: std::path::PathBuf,
        /// The OS's error.
        source: io::Error,
    },
}

/// A fault in the rig's schedule, with its progress.
#[derive(Debug, Clone)]
struct Armed {
    fault: SimFault,
    /// Armed once this many rig requests were served.
    armed_after: u64,
    /// Requests it has applied to.
    applied: u64,
}

impl Armed {
    /// Whether the fault applies to rig request number `n` (counted from 1).
    fn applies(&self, n: u64) -> bool {
        n > self.armed_after && self.fault.count.is_none_or(|c| self.applied < c)
    }
}

/// What the rig is doing; heights true (no encoder error), mm.
#[derive(Debug)]
struct Model {
    params: SimRigParams,
    clock: Clock,
    height_mm: f64,
    at_ns: u64,
    target_mm: Option<f64>,
    /// A stall holds the lift while it reports moving.
    stalled: bool,
    encoder_error_mm: f64,
    rng: ChaCha8Rng,
    normal: Option<Normal<f64>>,
    faults: Vec<Armed>,
    /// Rig requests served (not `/sim/...`).
    served: u64,
}

impl Model {
    fn new(params: &SimRigParams, clock: Clock) -> Self {
        let normal = (params.encoder_sigma_mm > 0.0)
            .then(|| Normal::new(0.0, params.encoder_sigma_mm).ok())
            .flatten();
        let mut m = Self {
            params: params.clone(),
            clock,
            height_mm: params.start_mm,
            at_ns: clock.now_ns(),
            target_mm: None,
            stalled: false,
            encoder_error_mm: 0.0,
            rng: ChaCha8Rng::seed_from_u64(params.seed),
            normal,
            faults: Vec::new(),
            served: 0,
        };
        for f in &params.faults {
            m.arm(f.clone(), f.after_requests);
        }
        m.draw_encoder_error();
        m
    }

    fn arm(&mut self, fault: SimFault, armed_after: u64) {
        self.faults.push(Armed {
            fault,
            armed_after,
            applied: 0,
        });
    }

    fn draw_encoder_error(&mut self) {
        self.encoder_error_mm = match self.normal {
            Some(n) => self.rng.sample(n),
            None => 0.0,
        };
    }

    /// The armed stall height, if a stall is armed.
    fn stall_at(&self) -> Option<f64> {
        self.faults
            .iter()
            .find(|a| a.fault.kind == SimFaultKind::Stall && self.served > a.armed_after)
            .and_then(|a| a.fault.at_mm)
    }

    /// Moves the lift to where it is at run time now.
    fn advance(&mut self) {
        let now = self.clock.now_ns().max(self.at_ns);
        let dt_s = (now - self.at_ns) as f64 * 1e-9;
        self.at_ns = now;
        let Some(target) = self.target_mm else {
            return;
        };
        if self.stalled {
            return;
        }
        let from = self.height_mm;
        let step = (self.params.speed_mm_s * dt_s).min((target - from).abs());
        let mut to = from + step * (target - from).signum();
        if let Some(at) = self.stall_at() {
            // The stall height lies on this step's way.
            if (from - at) * (to - at) <= 0.0 {
                to = at;
                self.stalled = true;
            }
        }
        self.height_mm = to;
        if !self.stalled && to == target {
            self.target_mm = None;
            self.draw_encoder_error();
        }
    }

    fn moving(&self) -> bool {
        self.target_mm.is_some()
    }

    fn truth(&mut self) -> Truth {
        self.advance();
        Truth {
            height_mm: self.height_mm,
            moving: self.moving(),
        }
    }

    fn state(&self, offset_mm: f64) -> RigState {
        RigState {
            height_mm: self.height_mm + self.encoder_error_mm + offset_mm,
            moving: self.moving(),
            target_mm: self.target_mm,
            fault: None,
        }
    }

    fn drive_to(&mut self, target: f64) {
        self.advance();
        if target != self.height_mm || self.stalled {
            self.target_mm = Some(target);
        }
    }

    fn stop(&mut self) {
        self.advance();
        let was_moving = self.moving();
        self.target_mm = None;
        if self.stalled {
            self.stalled = false;
            // The stall is spent: the motor is free again.
            self.faults.retain(|a| a.fault.kind != SimFaultKind::Stall);
        }
        if was_moving {
            self.draw_encoder_error();
        }
    }

    fn clear_faults(&mut self) {
        self.faults.clear();
        self.stalled = false;
    }

    /// Counts a rig request and says what the faults do to it.
    fn take_effects(&mut self) -> Effects {
        self.served += 1;
        let n = self.served;
        let mut e = Effects::default();
        for a in self.faults.iter_mut().filter(|a| a.applies(n)) {
            match a.fault.kind {
                SimFaultKind::NoAnswer => e.no_answer = true,
                SimFaultKind::Http500 => e.http_500 = true,
                SimFaultKind::Slow => {
                    e.delay_ms += a.fault.delay_ms.unwrap_or(SimFault::DEFAULT_DELAY_MS)
                }
                SimFaultKind::WrongHeight => {
                    e.offset_mm += a.fault.offset_mm.unwrap_or(SimFault::DEFAULT_OFFSET_MM)
                }
                SimFaultKind::Stall => continue,
            }
            a.applied += 1;
        }
        e
    }
}

/// What the active faults do to one request.
#[derive(Debug, Default)]
struct Effects {
    no_answer: bool,
    http_500: bool,
    delay_ms: u64,
    offset_mm: f64,
}

/// What the threads share.
struct Shared {
    model: Mutex<Model>,
    paths: LiftPaths,
    stopping: AtomicBool,
    /// Wakes a worker's `slow` delay when the rig stops.
    stop_signal: (Mutex<()>, Condvar),
    parked: Mutex<Vec<TcpStream>>,
    /// `params.request_log`, open for appending; `None` once a write failed.
    request_log: Mutex<Option<RequestLog>>,
}

/// The request log's file.
struct RequestLog {
    path: std::path::PathBuf,
    file: std::fs::File,
}

/// One line of the request log.
#[derive(serde::Serialize)]
struct LoggedRequest<'a> {
    /// Run time of the answer, s.
    at_s: f64,
    method: &'a str,
    path: &'a str,
    query: String,
    /// `None`: no answer (`no_answer`).
    status: Option<u16>,
    /// The body answered (the state, or `{"error": ...}`).
    answer: Option<serde_json::Value>,
}

impl Shared {
    fn model(&self) -> MutexGuard<'_, Model> {
        // A worker that panicked left a consistent model (no invariant spans
        // a panic point): keep serving.
        self.model.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Waits `d` of wall time, or less when the rig stops.
    fn delay(&self, d: Duration) {
        let (lock, cv) = &self.stop_signal;
        let guard = lock.lock().unwrap_or_else(|e| e.into_inner());
        let _ = cv.wait_timeout_while(guard, d, |_| !self.stopping.load(Ordering::SeqCst));
    }

    /// Appends one rig request and its answer to the request log, if any.
    fn log_request(&self, r: &Request, answer: Option<&Answer>) {
        let mut log = self.request_log.lock().unwrap_or_else(|e| e.into_inner());
        let Some(l) = log.as_mut() else { return };
        let line = LoggedRequest {
            at_s: self.model().clock.now_ns() as f64 * 1e-9,
            method: &r.method,
            path: &r.path,
            query: r
                .query
                .iter()
                .map(|(k, v)| format!("{k}={v}"))
                .collect::<Vec<_>>()
                .join("&"),
            status: answer.map(|a| a.0),
            answer: answer.and_then(|a| serde_json::from_str(&a.1).ok()),
        };
        let text = serde_json::to_string(&line).unwrap_or_default() + "\n";
        if let Err(e) = l.file.write_all(text.as_bytes()) {
            // The rig serves on without its log; say so once.
            eprintln!(
                "sim-rig: cannot write the request log {}: {e}; no longer logging",
                l.path.display()
            );
            *log = None;
        }
    }

    fn park(&self, stream: TcpStream) {
        let mut parked = self.parked.lock().unwrap_or_else(|e| e.into_inner());
        if parked.len() >= MAX_PARKED {
            parked.remove(0);
        }
        parked.push(stream);
    }
}

/// The running simulated rig; dropping it stops the server and joins its
/// threads.
pub struct SimRig {
    addr: SocketAddr,
    shared: Arc<Shared>,
    threads: Vec<JoinHandle<()>>,
}

impl SimRig {
    /// Validates `params`, binds `params.listen` (port 0: a free port) and
    /// serves on `clock`.
    pub fn start(params: &SimRigParams, clock: Clock) -> Result<Self, SimError> {
        params.validate().map_err(|errors| {
            SimError::Params(
                errors
                    .into_iter()
                    .map(|(_, e)| e)
                    .collect::<Vec<_>>()
                    .join("; "),
            )
        })?;
        let listener = TcpListener::bind(&params.listen).map_err(|source| SimError::Bind {
            listen: params.listen.clone(),
            source,
        })?;
        let addr = listener.local_addr().map_err(|source| SimError::Bind {
            listen: params.listen.clone(),
            source,
        })?;
        let request_log = match &params.request_log {
            Some(path) => Some(RequestLog {
                file: std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(path)
                    .map_err(|source| SimError::RequestLog {
                        path: path.clone(),
                        source,
                    })?,
                path: path.clone(),
            }),
            None => None,
        };
        let shared = Arc::new(Shared {
            model: Mutex::new(Model::new(params, clock)),
            paths: LiftPaths::default(),
            stopping: AtomicBool::new(false),
            stop_signal: (Mutex::new(()), Condvar::new()),
            parked: Mutex::new(Vec::new()),
            request_log: Mutex::new(request_log),
        });
        let mut rig = Self {
            addr,
            shared: shared.clone(),
            threads: Vec::new(),
        };
        let (tx, rx) = crossbeam_channel::bounded::<TcpStream>(BACKLOG);
        for i in 0..WORKERS {
            let rx = rx.clone();
            let shared = shared.clone();
            let t = std::thread::Builder::new()
                .name(format!("sim-rig-{i}"))
                .spawn(move || {
                    for stream in rx {
                        serve(&shared, stream);
                    }
                })
                .map_err(SimError::Thread)?;
            rig.threads.push(t);
        }
        let accept_shared = shared;
        let t = std::thread::Builder::new()
            .name("sim-rig-accept".into())
            .spawn(move || {
                for stream in listener.incoming() {
                    if accept_shared.stopping.load(Ordering::SeqCst) {
                        break;
                    }
                    // A full backlog closes the connection unanswered.
                    if let Ok(s) = stream {
                        let _ = tx.try_send(s);
                    }
                }
            })
            .map_err(SimError::Thread)?;
        rig.threads.push(t);
        Ok(rig)
    }

    /// The address it listens on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// `http://IP:PORT`, the base URL of a `lift` node.
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// The true height and motion, now.
    pub fn truth(&self) -> Truth {
        self.shared.model().truth()
    }

    /// Rig requests served so far (`/sim/...` not counted).
    pub fn requests_served(&self) -> u64 {
        self.shared.model().served
    }

    /// Injects `fault`, armed after `fault.after_requests` more requests.
    pub fn inject(&self, fault: SimFault) -> Result<(), String> {
        fault.validate()?;
        let mut m = self.shared.model();
        let after = m.served + fault.after_requests;
        m.advance();
        m.arm(fault, after);
        Ok(())
    }

    /// Clears every fault (a stalled lift drives on).
    pub fn clear_faults(&self) {
        let mut m = self.shared.model();
        m.advance();
        m.clear_faults();
    }
}

impl Drop for SimRig {
    fn drop(&mut self) {
        self.shared.stopping.store(true, Ordering::SeqCst);
        {
            let _guard = self.shared.stop_signal.0.lock();
            self.shared.stop_signal.1.notify_all();
        }
        // Wake the accept thread with a connection of our own.
        let mut wake = self.addr;
        if wake.ip().is_unspecified() {
            wake.set_ip(std::net::Ipv4Addr::LOCALHOST.into());
        }
        let _ = TcpStream::connect_timeout(&wake, Duration::from_secs(1));
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        self.shared
            .parked
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clear();
    }
}

/// One parsed request.
struct Request {
    method: String,
    path: String,
    query: Vec<(String, String)>,
}

impl Request {
    fn arg(&self, key: &str) -> Option<&str> {
        self.query
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }
}

/// Reads the request head (and discards a body), or says why not.
fn read_request(stream: &TcpStream) -> Result<Request, String> {
    let mut reader = BufReader::new(stream.take(MAX_HEAD_BYTES as u64 + 1));
    let mut line = String::new();
    reader
        .read_line(&mut line)
        .map_err(|e| format!("cannot read the request: {e}"))?;
    let mut parts = line.split_whitespace();
    let (Some(method), Some(target), Some(version)) = (parts.next(), parts.next(), parts.next())
    else {
        return Err(format!("bad request line {:?}", line.trim_end()));
    };
    if !version.starts_with("HTTP/1.") {
        return Err(format!("unsupported version {version:?}"));
    }
    let (method, target) = (method.to_string(), target.to_string());
    let mut content_length = 0usize;
    loop {
        let mut h = String::new();
        let n = reader
            .read_line(&mut h)
            .map_err(|e| format!("cannot read the headers: {e}"))?;
        if n == 0 {
            return Err("the request head is cut off or too long".into());
        }
        let h = h.trim_end();
        if h.is_empty() {
            break;
        }
        if let Some((k, v)) = h.split_once(':') {
            if k.eq_ignore_ascii_case("content-length") {
                content_length = v
                    .trim()
                    .parse()
                    .map_err(|_| format!("bad Content-Length {v:?}"))?;
            }
        }
    }
    if content_length > 0 {
        // The contract has no request bodies; read what fits and drop it.
        let mut sink = vec![0u8; content_length.min(MAX_HEAD_BYTES)];
        let _ = reader.read(&mut sink);
    }
    let (path, query) = target.split_once('?').unwrap_or((&target, ""));
    let query = query
        .split('&')
        .filter(|p| !p.is_empty())
        .map(|p| {
            let (k, v) = p.split_once('=').unwrap_or((p, ""));
            (k.to_string(), v.to_string())
        })
        .collect();
    Ok(Request {
        method,
        path: path.to_string(),
        query,
    })
}

/// An answer: status and JSON body.
struct Answer(u16, String);

impl Answer {
    fn json<T: serde::Serialize>(status: u16, value: &T) -> Self {
        Self(
            status,
            serde_json::to_string(value).unwrap_or_else(|_| "{}".into()),
        )
    }
    fn error(status: u16, text: impl Into<String>) -> Self {
        Self::json(status, &ErrorBody { error: text.into() })
    }
}

fn reason(status: u16) -> &'static str {
    match status {
        200 => "OK",
        400 => "Bad Request",
        404 => "Not Found",
        405 => "Method Not Allowed",
        422 => "Unprocessable Entity",
        500 => "Internal Server Error",
        _ => "Unknown",
    }
}

fn write_answer(mut stream: &TcpStream, Answer(status, body): Answer) {
    let head = format!(
        "HTTP/1.1 {status} {}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        reason(status),
        body.len()
    );
    let _ = stream
        .write_all(head.as_bytes())
        .and_then(|()| stream.write_all(body.as_bytes()))
        .and_then(|()| stream.flush());
}

/// Serves one connection (one request).
fn serve(shared: &Shared, stream: TcpStream) {
    if shared.stopping.load(Ordering::SeqCst) {
        return;
    }
    let _ = stream.set_read_timeout(Some(READ_TIMEOUT));
    let _ = stream.set_write_timeout(Some(READ_TIMEOUT));
    let request = match read_request(&stream) {
        Ok(r) => r,
        Err(why) => return write_answer(&stream, Answer::error(400, why)),
    };
    if request.path.starts_with("/sim/") {
        return write_answer(&stream, control(shared, &request));
    }
    let effects = shared.model().take_effects();
    if effects.no_answer {
        shared.log_request(&request, None);
        return shared.park(stream);
    }
    if effects.delay_ms > 0 {
        shared.delay(Duration::from_millis(effects.delay_ms));
    }
    let answer = if effects.http_500 {
        Answer::error(500, "motor driver fault (simulated http_500)")
    } else {
        rig_request(shared, &request, effects.offset_mm)
    };
    shared.log_request(&request, Some(&answer));
    write_answer(&stream, answer);
}

/// The contract's endpoints.
fn rig_request(shared: &Shared, r: &Request, offset_mm: f64) -> Answer {
    let p = &shared.paths;
    let path = r.path.as_str();
    let known = [&p.state, &p.ascend, &p.descend, &p.move_to, &p.stop];
    if !known.iter().any(|k| k.as_str() == path) {
        return Answer::error(404, format!("no endpoint {path}"));
    }
    let want = if path == p.state { "GET" } else { "POST" };
    if r.method != want {
        return Answer::error(405, format!("{path} takes {want}, not {}", r.method));
    }
    let mut m = shared.model();
    let [lo, hi] = m.params.height_range_mm;
    if path == p.state {
        m.advance();
    } else if path == p.ascend {
        m.drive_to(hi);
    } else if path == p.descend {
        m.drive_to(lo);
    } else if path == p.stop {
        m.stop();
    } else {
        let Some(raw) = r.arg(HEIGHT_ARG) else {
            return Answer::error(400, format!("{path} needs ?{HEIGHT_ARG}=H"));
        };
        let Ok(h) = raw.parse::<f64>() else {
            return Answer::error(400, format!("{HEIGHT_ARG}={raw:?} is not a number"));
        };
        if !(h.is_finite() && (lo..=hi).contains(&h)) {
            return Answer::error(
                422,
                format!("{HEIGHT_ARG}={raw} is outside the end stops [{lo}, {hi}] mm"),
            );
        }
        m.drive_to(h);
    }
    Answer::json(200, &m.state(offset_mm))
}

/// `/sim/fault`, `/sim/clear`, `/sim/truth`.
fn control(shared: &Shared, r: &Request) -> Answer {
    let mut m = shared.model();
    match (r.method.as_str(), r.path.as_str()) {
        ("GET", sim::TRUTH) => Answer::json(200, &m.truth()),
        ("POST", sim::CLEAR) => {
            m.advance();
            m.clear_faults();
            Answer::json(200, &serde_json::json!({ "cleared": true }))
        }
        ("POST", sim::FAULT) => {
            let Some(kind) = r.arg("kind") else {
                return Answer::error(400, "/sim/fault needs ?kind=KIND");
            };
            let pairs = r
                .query
                .iter()
                .filter(|(k, _)| k != "kind")
                .map(|(k, v)| (k.as_str(), v.as_str()));
            match SimFault::from_pairs(kind, pairs) {
                Ok(f) => {
                    let after = m.served + f.after_requests;
                    m.advance();
                    m.arm(f, after);
                    Answer::json(200, &serde_json::json!({ "armed": kind }))
                }
                Err(e) => Answer::error(400, e),
            }
        }
        _ => Answer::error(404, format!("no control endpoint {} {}", r.method, r.path)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model(faults: Vec<SimFault>) -> Model {
        let params = SimRigParams {
            faults,
            encoder_sigma_mm: 0.0,
            ..Default::default()
        };
        Model::new(&params, Clock::wall())
    }

    #[test]
    fn scheduled_faults_arm_after_their_requests_and_last_their_count() {
        let mut m = model(vec![SimFault {
            after_requests: 2,
            count: Some(2),
            ..SimFault::new(SimFaultKind::Http500)
        }]);
        let hits: Vec<bool> = (0..6).map(|_| m.take_effects().http_500).collect();
        assert_eq!(hits, [false, false, true, true, false, false]);
    }

    #[test]
    fn a_stall_holds_the_lift_at_its_height_until_stop() {
        let mut m = model(vec![SimFault {
            at_mm: Some(120.0),
            ..SimFault::new(SimFaultKind::Stall)
        }]);
        m.take_effects();
        m.drive_to(300.0);
        m.at_ns -= 10_000_000_000; // 10 s at 50 mm/s would pass 120 mm
        m.advance();
        assert_eq!((m.height_mm, m.moving(), m.stalled), (120.0, true, true));
        m.stop();
        assert!(!m.moving() && !m.stalled && m.faults.is_empty());
        m.drive_to(300.0);
        m.at_ns -= 10_000_000_000;
        m.advance();
        assert_eq!((m.height_mm, m.moving()), (300.0, false));
    }

    #[test]
    fn encoder_errors_are_reproducible_per_seed() {
        let params = SimRigParams {
            encoder_sigma_mm: 0.5,
            seed: 7,
            ..Default::default()
        };
        let a = Model::new(&params, Clock::wall());
        let b = Model::new(&params, Clock::wall());
        assert_eq!(a.encoder_error_mm, b.encoder_error_mm);
        assert!(a.encoder_error_mm != 0.0 && a.encoder_error_mm.abs() < 3.0);
    }
}
