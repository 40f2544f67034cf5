//! [`Bridge`]: the lift bridge's logic as a pure state machine. It knows no
//! HTTP and no clock of its own: the caller hands it the run time (ns),
//! the sequencer's commands and the answers to the requests it asked for,
//! and it says which request to send next and which [`LiftState`] to
//! publish. The node (`nodes/lift`) is a loop around it; the tests drive it
//! against the simulated rig.
//!
//! What a published [`LiftState`] means:
//! - `Idle`: the rig is at rest at `height_mm` (its encoder's reading). A
//!   `LiftTo` has arrived when the state is `Idle` with
//!   `|height_mm - target| <= tolerance_mm`; the bridge publishes that
//!   state as soon as the rig reports it.
//! - `Moving`: the rig drives; `height_mm` is the last reading.
//! - `Fault`: `last_error` says why; `height_mm` is the last reading that
//!   was in range (NaN before the first). Two kinds of fault, cleared
//!   differently:
//!   - a *link* fault (the rig does not answer, answers 5xx or malformed
//!     JSON after every retry, reports a height outside the range or a
//!     motor fault) clears on the first normal answer;
//!   - a *move* fault (a `LiftTo` refused as out of range, a move command
//!     the rig refused or never took, a stall, a move that timed out or
//!     stopped short, a move cut off by a link fault) stays until the next
//!     `LiftTo` or `LiftStop`, so a sequencer never reads an aborted move
//!     as an arrival.
//!
//! Entering a fault sends `POST stop` once; so does `LiftStop`. Requests
//! that fail with a retryable error ([`RigError::is_retryable`]) are sent
//! again up to `retries` times, `retry_backoff` apart.
//!
//! Key design decision: a `LiftTo` at an end stop (within `tolerance_mm`)
//! is sent as `ascend` / `descend`, any other height as `move_to`, so the
//! paper's two-position firmware (ascend / descend only) runs the paper's
//! low/high procedure.

use std::collections::VecDeque;
use std::time::Duration;

use rigcal_messages::{Command, CommandKind, LiftMotion, LiftState, WireType, TEXT_CAPACITY};
use rigcal_pipeline::kinds::lift::LiftParams;
use rigcal_pipeline::Clock;

use crate::client::RigError;
use crate::contract::{RigRequest, RigState};

/// The bridge never polls more often than this much wall time.
pub const MIN_POLL_WALL: Duration = Duration::from_millis(10);

/// The bridge's settings, durations in run-time ns.
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeConfig {
    /// Lowest and highest height, mm.
    pub range_mm: [f64; 2],
    /// Arrival tolerance and slack on the range, mm.
    pub tolerance_mm: f64,
    /// Progress a moving lift must make within `stall_ns`, mm.
    pub stall_mm: f64,
    /// See `stall_mm`.
    pub stall_ns: u64,
    /// A move must arrive within this, ns.
    pub move_timeout_ns: u64,
    /// Poll period, ns.
    pub poll_ns: u64,
    /// Publish at least this often, ns.
    pub heartbeat_ns: u64,
    /// Retries of a failed request.
    pub retries: u32,
    /// Wait between retries, ns.
    pub retry_backoff_ns: u64,
}

const MS: u64 = 1_000_000;

impl BridgeConfig {
    /// The settings of a `lift` node on `clock`: the poll period is at
    /// least [`MIN_POLL_WALL`] of wall time, whatever the clock's rate.
    pub fn from_params(p: &LiftParams, clock: &Clock) -> Self {
        let floor = clock.run_duration(MIN_POLL_WALL).as_nanos() as u64;
        Self {
            range_mm: p.height_range_mm,
            tolerance_mm: p.tolerance_mm,
            stall_mm: p.stall_mm,
            stall_ns: p.stall_ms.saturating_mul(MS),
            move_timeout_ns: p.move_timeout_ms.saturating_mul(MS),
            poll_ns: p.poll_ms.saturating_mul(MS).max(floor),
            heartbeat_ns: p.heartbeat_ms.saturating_mul(MS),
            retries: p.retries,
            retry_backoff_ns: p.retry_backoff_ms.saturating_mul(MS),
        }
    }
}

/// A `LiftState` with `last_error` filled from `error` (cut to
/// [`TEXT_CAPACITY`] bytes on a character boundary).
pub fn lift_state(
    seq: u64,
    stamp_ns: u64,
    motion: LiftMotion,
    height_mm: f64,
    error: Option<&str>,
) -> LiftState {
    let mut last_error = [0u8; TEXT_CAPACITY];
    let mut len = 0;
    if let Some(text) = error {
        len = text.len().min(TEXT_CAPACITY);
        while !text.is_char_boundary(len) {
            len -= 1;
        }
        last_error[..len].copy_from_slice(&text.as_bytes()[..len]);
    }
    LiftState {
        version: LiftState::VERSION,
        motion: motion.code(),
        seq,
        stamp_ns,
        height_mm,
        last_error_len: len as u32,
        last_error,
    }
}

/// A `LiftTo` under way.
#[derive(Debug, Clone, PartialEq)]
struct Move {
    target_mm: f64,
    started_ns: u64,
    /// The rig took the command (answered it normally): only then do its
    /// states say anything about this move.
    taken: bool,
    /// Height and time of the last progress of more than `stall_mm`.
    progress_mm: f64,
    progress_ns: u64,
}

/// A request handed out by [`Bridge::next_request`] and not yet answered.
#[derive(Debug, Clone, Copy, PartialEq)]
struct InFlight {
    request: RigRequest,
    /// 0 for the first try.
    attempt: u32,
}

/// The lift bridge's state machine; see the [module docs](self).
#[derive(Debug, Clone)]
pub struct Bridge {
    cfg: BridgeConfig,
    height_mm: f64,
    moving: bool,
    active: Option<Move>,
    /// Commands to send, in order (`Stop` first when there is one).
    queue: VecDeque<RigRequest>,
    in_flight: Option<InFlight>,
    /// A failed request to send again at `.1`.
    retry: Option<(InFlight, u64)>,
    next_poll_ns: u64,
    link_fault: Option<String>,
    move_fault: Option<String>,
    /// A state to publish now whatever changed (a command was answered).
    force_publish: bool,
    last_published: Option<(LiftMotion, Option<String>, u64)>,
    seq: u64,
}

impl Bridge {
    /// A bridge that polls the rig first thing.
    pub fn new(cfg: BridgeConfig, now_ns: u64) -> Self {
        Self {
            cfg,
            height_mm: f64::NAN,
            moving: false,
            active: None,
            queue: VecDeque::new(),
            in_flight: None,
            retry: None,
            next_poll_ns: now_ns,
            link_fault: None,
            move_fault: None,
            force_publish: false,
            last_published: None,
            seq: 0,
        }
    }

    /// The settings.
    pub fn config(&self) -> &BridgeConfig {
        &self.cfg
    }

    /// Acts on a sequencer command: `LiftTo` and `LiftStop`; every other
    /// kind (and an unknown code) is ignored. Returns whether it acted.
    pub fn command(&mut self, now_ns: u64, command: &Command) -> bool {
        match command.kind() {
            Ok(CommandKind::LiftTo) => {
                self.lift_to(now_ns, command.lift_height_mm);
                true
            }
            Ok(CommandKind::LiftStop) => {
                self.move_fault = None;
                self.active = None;
                self.queue.clear();
                self.queue.push_back(RigRequest::Stop);
                true
            }
            _ => false,
        }
    }

    /// Starts a move to `target_mm` (refused, as a move fault, outside the
    /// range).
    pub fn lift_to(&mut self, now_ns: u64, target_mm: f64) {
        let [lo, hi] = self.cfg.range_mm;
        let tol = self.cfg.tolerance_mm;
        self.queue.retain(|r| *r == RigRequest::Stop);
        if !(target_mm.is_finite() && (lo..=hi).contains(&target_mm)) {
            self.active = None;
            self.fail_move(format!(
                "LiftTo {target_mm} mm refused: outside the range [{lo}, {hi}] mm"
            ));
            return;
        }
        self.move_fault = None;
        self.active = Some(Move {
            target_mm,
            started_ns: now_ns,
            taken: false,
            progress_mm: self.height_mm,
            progress_ns: now_ns,
        });
        let request = if target_mm >= hi - tol {
            RigRequest::Ascend
        } else if target_mm <= lo + tol {
            RigRequest::Descend
        } else {
            RigRequest::MoveTo(target_mm)
        };
        self.queue.push_back(request);
    }

    /// The request to send now, if any; the caller sends it and hands the
    /// result to [`Bridge::answer`] before asking again (one request at a
    /// time: `None` while one is unanswered).
    pub fn next_request(&mut self, now_ns: u64) -> Option<RigRequest> {
        if self.in_flight.is_some() {
            return None;
        }
        let next = if let Some((f, due)) = self.retry {
            if now_ns < due {
                return None;
            }
            self.retry = None;
            f
        } else if let Some(request) = self.queue.pop_front() {
            InFlight {
                request,
                attempt: 0,
            }
        } else if now_ns >= self.next_poll_ns {
            InFlight {
                request: RigRequest::State,
                attempt: 0,
            }
        } else {
            return None;
        };
        self.in_flight = Some(next);
        Some(next.request)
    }

    /// The answer to the request [`Bridge::next_request`] handed out.
    pub fn answer(&mut self, now_ns: u64, result: Result<RigState, RigError>) {
        let Some(f) = self.in_flight.take() else {
            return;
        };
        self.next_poll_ns = now_ns.saturating_add(self.cfg.poll_ns);
        match result {
            Ok(state) => {
                if f.request != RigRequest::State {
                    self.force_publish = true;
                    if let Some(m) = self.active.as_mut() {
                        if matches!(
                            f.request,
                            RigRequest::Ascend | RigRequest::Descend | RigRequest::MoveTo(_)
                        ) {
                            m.taken = true;
                            m.progress_ns = now_ns;
                            m.progress_mm = state.height_mm;
                        }
                    }
                }
                self.observe(now_ns, &state);
            }
            Err(e) if e.is_retryable() && f.attempt < self.cfg.retries => {
                let again = InFlight {
                    request: f.request,
                    attempt: f.attempt + 1,
                };
                self.retry = Some((again, now_ns.saturating_add(self.cfg.retry_backoff_ns)));
            }
            Err(e) => {
                let tries = f.attempt + 1;
                let why = if tries > 1 {
                    format!("{e} ({tries} tries)")
                } else {
                    e.to_string()
                };
                match f.request {
                    RigRequest::State | RigRequest::Stop => self.fail_link(why),
                    _ => {
                        self.active = None;
                        self.fail_move(why);
                    }
                }
            }
        }
    }

    /// A state the rig reported.
    fn observe(&mut self, now_ns: u64, state: &RigState) {
        let [lo, hi] = self.cfg.range_mm;
        let tol = self.cfg.tolerance_mm;
        let h = state.height_mm;
        if !(lo - tol..=hi + tol).contains(&h) {
            self.fail_link(format!(
                "rig reports {h:.1} mm, outside the range [{lo}, {hi}] mm"
            ));
            return;
        }
        if let Some(fault) = &state.fault {
            self.fail_link(format!("rig reports a fault: {fault}"));
            return;
        }
        self.link_fault = None;
        self.height_mm = h;
        self.moving = state.moving;
        let Some(m) = self.active.as_mut() else {
            return;
        };
        if !m.taken {
            return;
        }
        let target = m.target_mm;
        if !state.moving {
            if (h - target).abs() <= tol {
                self.active = None;
            } else {
                self.active = None;
                self.fail_move(format!(
                    "rig stopped at {h:.1} mm, short of the target {target} mm"
                ));
            }
            return;
        }
        if (h - m.progress_mm).abs() > self.cfg.stall_mm || !m.progress_mm.is_finite() {
            m.progress_mm = h;
            m.progress_ns = now_ns;
        }
        let since_progress = now_ns.saturating_sub(m.progress_ns);
        let since_start = now_ns.saturating_sub(m.started_ns);
        if since_progress > self.cfg.stall_ns {
            self.active = None;
            self.fail_move(format!(
                "stalled at {h:.1} mm: no progress of more than {} mm in {} ms (target {target} mm)",
                self.cfg.stall_mm,
                self.cfg.stall_ns / MS
            ));
        } else if since_start > self.cfg.move_timeout_ns {
            self.active = None;
            self.fail_move(format!(
                "target {target} mm not reached within {} ms (at {h:.1} mm)",
                self.cfg.move_timeout_ns / MS
            ));
        }
    }

    fn is_fault(&self) -> bool {
        self.link_fault.is_some() || self.move_fault.is_some()
    }

    /// Queues `stop` when the bridge enters a fault (once, not on every
    /// failed poll of a rig that stays silent).
    fn stop_on_entering_fault(&mut self, was_fault: bool) {
        if !was_fault && !self.queue.contains(&RigRequest::Stop) {
            self.queue.push_front(RigRequest::Stop);
        }
    }

    fn fail_link(&mut self, why: String) {
        let was = self.is_fault();
        if let Some(m) = self.active.take() {
            self.queue.retain(|r| *r == RigRequest::Stop);
            self.move_fault = Some(format!("move to {} mm aborted: {why}", m.target_mm));
        }
        self.link_fault = Some(why);
        self.stop_on_entering_fault(was);
    }

    fn fail_move(&mut self, why: String) {
        let was = self.is_fault();
        // A move command not yet sent must not start after the fault.
        self.queue.retain(|r| *r == RigRequest::Stop);
        self.move_fault = Some(why);
        self.stop_on_entering_fault(was);
    }

    /// What the lift is doing now and why it faulted, if it did.
    pub fn motion(&self) -> (LiftMotion, Option<&str>) {
        if let Some(why) = self.link_fault.as_deref().or(self.move_fault.as_deref()) {
            (LiftMotion::Fault, Some(why))
        } else if self.moving {
            (LiftMotion::Moving, None)
        } else {
            (LiftMotion::Idle, None)
        }
    }

    /// The last height in range the rig reported, mm (NaN before the first).
    pub fn height_mm(&self) -> f64 {
        self.height_mm
    }

    /// The state to publish now, if any: on a change of motion or fault
    /// text, after each answered command, and at least every heartbeat.
    pub fn publish(&mut self, now_ns: u64) -> Option<LiftState> {
        let (motion, why) = self.motion();
        let why = why.map(str::to_string);
        let due = match &self.last_published {
            None => true,
            Some((m, w, at)) => {
                *m != motion
                    || *w != why
                    || self.force_publish
                    || now_ns.saturating_sub(*at) >= self.cfg.heartbeat_ns
            }
        };
        if !due {
            return None;
        }
        self.force_publish = false;
        let state = lift_state(self.seq, now_ns, motion, self.height_mm, why.as_deref());
        self.seq += 1;
        self.last_published = Some((motion, why, now_ns));
        Some(state)
    }

    /// When the bridge next has something to do (a poll, a retry, a
    /// heartbeat), run-time ns; the caller may sleep until then unless a
    /// command arrives.
    pub fn next_wake_ns(&self) -> u64 {
        let heartbeat = self
            .last_published
            .as_ref()
            .map_or(0, |(_, _, at)| at.saturating_add(self.cfg.heartbeat_ns));
        let mut wake = self.next_poll_ns.min(heartbeat);
        if let Some((_, due)) = self.retry {
            wake = wake.min(due);
        }
        if !self.queue.is_empty() {
            wake = 0;
        }
        wake
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg() -> BridgeConfig {
        BridgeConfig {
            range_mm: [0.0, 300.0],
            tolerance_mm: 2.0,
            stall_mm: 1.0,
            stall_ns: 500 * MS,
            move_timeout_ns: 10_000 * MS,
            poll_ns: 100 * MS,
            heartbeat_ns: 1_000 * MS,
            retries: 1,
            retry_backoff_ns: 50 * MS,
        }
    }

    fn state(h: f64, moving: bool) -> Result<RigState, RigError> {
        Ok(RigState {
            height_mm: h,
            moving,
            target_mm: None,
            fault: None,
        })
    }

    fn command(kind: CommandKind, h: f64) -> Command {
        Command {
            lift_height_mm: h,
            ..Command::new(kind, 0, 0)
        }
    }

    #[test]
    fn end_stops_use_ascend_and_descend_and_a_move_arrives_idle() {
        let mut b = Bridge::new(cfg(), 0);
        assert_eq!(b.next_request(0), Some(RigRequest::State));
        b.answer(0, state(0.0, false));
        assert_eq!(b.publish(0).unwrap().motion(), Ok(LiftMotion::Idle));
        assert!(b.command(1, &command(CommandKind::LiftTo, 299.0)));
        assert_eq!(b.next_request(1), Some(RigRequest::Ascend));
        b.answer(2, state(0.0, true));
        assert_eq!(b.publish(2).unwrap().motion(), Ok(LiftMotion::Moving));
        b.lift_to(3, 1.0);
        assert_eq!(b.next_request(3), Some(RigRequest::Descend));
        b.answer(3, state(0.5, false));
        let s = b.publish(3).unwrap();
        assert_eq!((s.motion(), s.height_mm), (Ok(LiftMotion::Idle), 0.5));
        b.lift_to(4, 150.0);
        assert_eq!(b.next_request(4), Some(RigRequest::MoveTo(150.0)));
        assert!(!b.command(5, &command(CommandKind::CaptureNow, 0.0)));
    }

    #[test]
    fn a_poll_answered_before_the_command_is_not_an_early_stop() {
        let mut b = Bridge::new(cfg(), 0);
        assert_eq!(b.next_request(0), Some(RigRequest::State));
        b.lift_to(1, 150.0);
        b.answer(2, state(0.0, false));
        assert_eq!(b.motion().0, LiftMotion::Idle);
        assert_eq!(b.next_request(2), Some(RigRequest::MoveTo(150.0)));
    }

    #[test]
    fn out_of_range_targets_are_refused_with_a_stop_and_cleared_by_the_next_command() {
        let mut b = Bridge::new(cfg(), 0);
        b.lift_to(0, 500.0);
        let (m, why) = b.motion();
        assert_eq!(m, LiftMotion::Fault);
        assert_eq!(
            why.unwrap(),
            "LiftTo 500 mm refused: outside the range [0, 300] mm"
        );
        assert_eq!(b.next_request(0), Some(RigRequest::Stop));
        b.answer(0, state(10.0, false));
        assert_eq!(b.motion().0, LiftMotion::Fault, "a move fault stays");
        b.command(1, &command(CommandKind::LiftStop, 0.0));
        assert_eq!(b.motion().0, LiftMotion::Idle);
        b.lift_to(2, f64::NAN);
        assert!(b.motion().1.unwrap().contains("NaN mm refused"));
    }

    #[test]
    fn failures_are_retried_then_faulted_and_a_normal_answer_clears_a_link_fault() {
        let mut b = Bridge::new(cfg(), 0);
        let timeout = || {
            Err(RigError::Timeout {
                method: "GET",
                url: "http://rig/state".into(),
                timeout_ms: 100,
            })
        };
        assert_eq!(b.next_request(0), Some(RigRequest::State));
        b.answer(0, timeout());
        assert_eq!(b.motion().0, LiftMotion::Idle, "retrying");
        assert_eq!(b.next_request(10 * MS), None, "backing off");
        assert_eq!(b.next_request(50 * MS), Some(RigRequest::State));
        b.answer(50 * MS, timeout());
        let (m, why) = b.motion();
        assert_eq!(m, LiftMotion::Fault);
        assert_eq!(
            why.unwrap(),
            "GET http://rig/state: no answer within 100 ms (2 tries)"
        );
        assert!(b.publish(50 * MS).unwrap().height_mm.is_nan());
        assert_eq!(b.next_request(50 * MS), Some(RigRequest::Stop));
        b.answer(50 * MS, state(5.0, false));
        assert_eq!(b.motion(), (LiftMotion::Idle, None));
        assert_eq!(b.publish(50 * MS).unwrap().height_mm, 5.0);
    }

    #[test]
    fn a_4xx_is_not_retried() {
        let mut b = Bridge::new(cfg(), 0);
        b.lift_to(0, 100.0);
        assert_eq!(b.next_request(0), Some(RigRequest::MoveTo(100.0)));
        b.answer(
            0,
            Err(RigError::Status {
                method: "POST",
                url: "http://rig/move?height_mm=100".into(),
                status: 422,
                body: "outside the end stops".into(),
            }),
        );
        assert_eq!(
            b.motion().1.unwrap(),
            "POST http://rig/move?height_mm=100: HTTP 422: outside the end stops"
        );
        assert_eq!(b.next_request(0), Some(RigRequest::Stop));
    }

    #[test]
    fn a_lift_without_progress_stalls_and_a_slow_one_times_out() {
        let mut b = Bridge::new(cfg(), 0);
        b.lift_to(0, 200.0);
        b.next_request(0);
        b.answer(0, state(0.0, true));
        for t in [100, 200, 300, 400, 500] {
            b.next_request(t * MS);
            b.answer(t * MS, state(0.5, true));
            assert_eq!(b.motion().0, LiftMotion::Moving, "{t}");
        }
        b.next_request(600 * MS);
        b.answer(600 * MS, state(0.5, true));
        assert_eq!(
            b.motion().1.unwrap(),
            "stalled at 0.5 mm: no progress of more than 1 mm in 500 ms (target 200 mm)"
        );

        let mut b = Bridge::new(cfg(), 0);
        b.lift_to(0, 200.0);
        b.next_request(0);
        b.answer(0, state(0.0, true));
        let mut h = 0.0;
        let mut t = 0;
        while b.motion().0 == LiftMotion::Moving {
            t += 100;
            h += 1.5;
            b.next_request(t * MS);
            b.answer(t * MS, state(h, true));
        }
        assert_eq!(t, 10_100);
        assert!(b
            .motion()
            .1
            .unwrap()
            .starts_with("target 200 mm not reached within 10000 ms"));
    }

    #[test]
    fn heights_out_of_range_fault_and_abort_the_move() {
        let mut b = Bridge::new(cfg(), 0);
        b.lift_to(0, 200.0);
        b.next_request(0);
        b.answer(0, state(10.0, true));
        assert_eq!(b.next_request(100 * MS), Some(RigRequest::State));
        b.answer(100 * MS, state(1010.0, true));
        assert_eq!(
            b.motion().1.unwrap(),
            "rig reports 1010.0 mm, outside the range [0, 300] mm"
        );
        assert_eq!(b.publish(100 * MS).unwrap().height_mm, 10.0);
        assert_eq!(b.next_request(100 * MS), Some(RigRequest::Stop));
        b.answer(100 * MS, state(12.0, false));
        let (m, why) = b.motion();
        assert_eq!(m, LiftMotion::Fault);
        assert!(why
            .unwrap()
            .starts_with("move to 200 mm aborted: rig reports 1010.0 mm"));
    }

    #[test]
    fn states_are_published_on_change_and_heartbeat() {
        let mut b = Bridge::new(cfg(), 0);
        b.next_request(0);
        b.answer(0, state(0.0, false));
        assert_eq!(b.publish(0).unwrap().seq, 0);
        assert!(b.publish(500 * MS).is_none());
        assert_eq!(b.next_wake_ns(), 100 * MS);
        let s = b.publish(1_000 * MS).unwrap();
        assert_eq!((s.seq, s.stamp_ns), (1, 1_000 * MS));
    }

    #[test]
    fn error_texts_are_cut_on_a_char_boundary() {
        let long = "é".repeat(100);
        let s = lift_state(0, 0, LiftMotion::Fault, 0.0, Some(&long));
        assert_eq!(s.last_error_len, 120);
        assert_eq!(s.last_error().unwrap().chars().count(), 60);
        let s = lift_state(0, 0, LiftMotion::Fault, 0.0, Some(&format!("x{long}")));
        assert_eq!(s.last_error_len, 119);
    }
}
