//! The bridge against the simulated rig over real HTTP on 127.0.0.1 (free
//! ports): normal moves, and every fault the issue names, each ending in
//! the expected `LiftState` within a bound derived from the configured
//! timeouts.

use std::io::{Read, Write};
use std::net::TcpListener;
use std::time::{Duration, Instant};

use rigcal_liftrig::bridge::{Bridge, BridgeConfig};
use rigcal_liftrig::client::{RigClient, RigError};
use rigcal_liftrig::contract::RigRequest;
use rigcal_liftrig::sim::SimRig;
use rigcal_messages::{LiftMotion, LiftState};
use rigcal_pipeline::kinds::lift::LiftParams;
use rigcal_pipeline::kinds::sim_rig::{SimFault, SimFaultKind, SimRigParams};
use rigcal_pipeline::Clock;

const TIMEOUT_MS: u64 = 200;
const RETRIES: u32 = 2;
const BACKOFF_MS: u64 = 50;
const POLL_MS: u64 = 20;

struct Harness {
    rig: SimRig,
    client: RigClient,
    bridge: Bridge,
    clock: Clock,
    states: Vec<LiftState>,
}

fn lift_params(url: String) -> LiftParams {
    LiftParams {
        base_url: url,
        timeout_ms: TIMEOUT_MS,
        poll_ms: POLL_MS,
        retries: RETRIES,
        retry_backoff_ms: BACKOFF_MS,
        stall_ms: 300,
        move_timeout_ms: 5_000,
        heartbeat_ms: 500,
        ..Default::default()
    }
}

fn sim_params() -> SimRigParams {
    SimRigParams {
        listen: "127.0.0.1:0".into(),
        speed_mm_s: 500.0,
        encoder_sigma_mm: 0.0,
        ..Default::default()
    }
}

fn harness(sim: SimRigParams, rate: f64, tune: impl FnOnce(&mut LiftParams)) -> Harness {
    let clock = Clock::starting_now(rate);
    let rig = SimRig::start(&sim, clock).unwrap();
    let mut p = lift_params(rig.url());
    tune(&mut p);
    let client = RigClient::new(
        &p.base_url,
        p.paths.clone(),
        Duration::from_millis(p.timeout_ms),
    )
    .unwrap();
    let bridge = Bridge::new(BridgeConfig::from_params(&p, &clock), clock.now_ns());
    Harness {
        rig,
        client,
        bridge,
        clock,
        states: Vec::new(),
    }
}

impl Harness {
    /// Runs the bridge's loop until a published state satisfies `want`;
    /// panics (with every state published so far) after `limit` of wall time.
    fn until(
        &mut self,
        limit: Duration,
        want: impl Fn(&LiftState) -> bool,
    ) -> (LiftState, Duration) {
        let t0 = Instant::now();
        let seen = self.states.len();
        loop {
            let mut got = Vec::new();
            rigcal_liftrig::pump::<()>(&mut self.bridge, &self.client, &self.clock, |s| {
                got.push(s);
                Ok(())
            })
            .unwrap();
            self.states.extend(got);
            if let Some(s) = self.states[seen..].iter().find(|s| want(s)) {
                return (*s, t0.elapsed());
            }
            assert!(
                t0.elapsed() < limit,
                "no wanted state within {limit:?}; published: {:#?}",
                self.states[seen..]
                    .iter()
                    .map(|s| (s.motion(), s.height_mm, s.last_error().map(str::to_string)))
                    .collect::<Vec<_>>()
            );
            let run = Duration::from_nanos(
                self.bridge
                    .next_wake_ns()
                    .saturating_sub(self.clock.now_ns()),
            );
            std::thread::sleep(
                self.clock
                    .wall_duration(run)
                    .clamp(Duration::from_millis(1), Duration::from_millis(10)),
            );
        }
    }

    /// Runs the bridge's loop for `d` of wall time.
    fn run_for(&mut self, d: Duration) {
        let end = Instant::now() + d;
        while Instant::now() < end {
            let mut got = Vec::new();
            rigcal_liftrig::pump::<()>(&mut self.bridge, &self.client, &self.clock, |s| {
                got.push(s);
                Ok(())
            })
            .unwrap();
            self.states.extend(got);
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    fn idle(&mut self) -> LiftState {
        self.until(Duration::from_secs(2), is(LiftMotion::Idle)).0
    }

    fn lift_to(&mut self, h: f64) {
        let now = self.clock.now_ns();
        self.bridge.lift_to(now, h);
    }
}

fn is(m: LiftMotion) -> impl Fn(&LiftState) -> bool {
    move |s| s.motion() == Ok(m)
}

fn idle_at(h: f64, tol: f64) -> impl Fn(&LiftState) -> bool {
    move |s| s.motion() == Ok(LiftMotion::Idle) && (s.height_mm - h).abs() <= tol
}

fn fault_text(s: &LiftState) -> String {
    assert_eq!(s.motion(), Ok(LiftMotion::Fault));
    s.last_error().unwrap_or("").to_string()
}

/// The longest a failing request takes to become a fault: every try times
/// out, with the backoffs between, plus a poll period and slack for a
/// loaded machine.
fn fault_bound() -> Duration {
    let tries = u64::from(RETRIES) + 1;
    Duration::from_millis(tries * TIMEOUT_MS + u64::from(RETRIES) * BACKOFF_MS + POLL_MS + 700)
}

#[test]
fn moves_up_down_and_to_a_height_arrive_idle_at_the_target() {
    // A 20x clock: 300 mm at 50 mm/s is 6 s of run time, 0.3 s of wall.
    let mut h = harness(
        SimRigParams {
            speed_mm_s: 50.0,
            encoder_sigma_mm: 0.3,
            seed: 11,
            ..sim_params()
        },
        20.0,
        |p| p.move_timeout_ms = 20_000,
    );
    assert_eq!(h.idle().height_mm.round(), 0.0);
    let t_run = h.clock.now_ns();
    h.lift_to(300.0);
    h.until(Duration::from_secs(2), is(LiftMotion::Moving));
    let (up, wall) = h.until(Duration::from_secs(3), idle_at(300.0, 2.0));
    let run_s = (up.stamp_ns - t_run) as f64 * 1e-9;
    assert!(
        (6.0..7.5).contains(&run_s),
        "ascend took {run_s} s of run time"
    );
    assert!(wall < Duration::from_secs(2), "{wall:?}");
    assert_eq!(h.rig.truth().height_mm, 300.0);
    // The encoder error (sigma 0.3 mm) is in the reading, not the truth.
    assert!(up.height_mm != 300.0 && (up.height_mm - 300.0).abs() < 1.5);

    h.lift_to(0.0);
    h.until(Duration::from_secs(3), idle_at(0.0, 2.0));
    assert_eq!(h.rig.truth().height_mm, 0.0);

    h.lift_to(123.4);
    let (at, _) = h.until(Duration::from_secs(3), idle_at(123.4, 2.0));
    assert_eq!(h.rig.truth().height_mm, 123.4);
    assert_eq!(at.last_error(), None);
    // Stamps are the run clock's and strictly ordered.
    assert!(h
        .states
        .windows(2)
        .all(|w| w[0].stamp_ns <= w[1].stamp_ns && w[0].seq + 1 == w[1].seq));
}

#[test]
fn a_rig_that_does_not_answer_faults_within_the_timeouts_and_clears_when_it_answers_again() {
    let mut h = harness(sim_params(), 1.0, |_| {});
    h.idle();
    h.client.inject_fault("kind=no_answer").unwrap();
    let (s, took) = h.until(fault_bound(), is(LiftMotion::Fault));
    let text = fault_text(&s);
    assert_eq!(
        text,
        format!(
            "GET {}/state: no answer within {TIMEOUT_MS} ms (3 tries)",
            h.rig.url()
        )
    );
    assert!(took >= Duration::from_millis(3 * TIMEOUT_MS), "{took:?}");
    assert!(s.height_mm.round() == 0.0, "the last good height is kept");
    h.client.clear_faults().unwrap();
    let (back, took) = h.until(fault_bound(), is(LiftMotion::Idle));
    assert_eq!(back.last_error(), None);
    assert!(took < fault_bound(), "{took:?}");
}

#[test]
fn http_500s_are_retried_then_a_fault_naming_status_and_body() {
    let mut h = harness(sim_params(), 1.0, |_| {});
    h.idle();
    // Two 500s are absorbed by the retries: no fault.
    h.client.inject_fault("kind=http_500&count=2").unwrap();
    let served = h.rig.requests_served();
    while h.rig.requests_served() < served + 4 {
        h.run_for(Duration::from_millis(50));
    }
    assert!(h.states.iter().all(|s| s.motion() == Ok(LiftMotion::Idle)));

    h.client.inject_fault("kind=http_500").unwrap();
    let (s, took) = h.until(fault_bound(), is(LiftMotion::Fault));
    assert_eq!(
        fault_text(&s),
        format!(
            "GET {}/state: HTTP 500: motor driver fault (simulated http_500) (3 tries)",
            h.rig.url()
        )
    );
    assert!(took < fault_bound(), "{took:?}");
    h.client.clear_faults().unwrap();
    h.until(fault_bound(), is(LiftMotion::Idle));
}

#[test]
fn a_stall_mid_move_faults_and_stops_the_rig() {
    let stall_ms = 300;
    let mut h = harness(
        SimRigParams {
            speed_mm_s: 200.0,
            faults: vec![SimFault {
                at_mm: Some(120.0),
                ..SimFault::new(SimFaultKind::Stall)
            }],
            ..sim_params()
        },
        1.0,
        |p| p.stall_ms = stall_ms,
    );
    h.idle();
    h.lift_to(250.0);
    h.until(Duration::from_secs(1), is(LiftMotion::Moving));
    // 120 mm at 200 mm/s is 0.6 s, then stall_ms without progress.
    let (s, took) = h.until(
        Duration::from_millis(600 + stall_ms + 700),
        is(LiftMotion::Fault),
    );
    assert_eq!(
        fault_text(&s),
        "stalled at 120.0 mm: no progress of more than 1 mm in 300 ms (target 250 mm)"
    );
    assert!(
        took >= Duration::from_millis(600 + stall_ms - 50),
        "{took:?}"
    );
    // The bridge sent stop: the motor is off, the board at the stall.
    let deadline = Instant::now() + Duration::from_secs(1);
    while h.rig.truth().moving && Instant::now() < deadline {
        h.run_for(Duration::from_millis(30));
    }
    let truth = h.rig.truth();
    assert_eq!((truth.height_mm, truth.moving), (120.0, false));
    // A move fault stays until the next command, which then succeeds.
    h.run_for(Duration::from_millis(100));
    assert_eq!(h.bridge.motion().0, LiftMotion::Fault);
    h.lift_to(250.0);
    h.until(Duration::from_secs(2), idle_at(250.0, 2.0));
}

#[test]
fn a_height_outside_the_range_is_a_fault_until_the_rig_reports_a_sane_one() {
    let mut h = harness(sim_params(), 1.0, |_| {});
    h.idle();
    h.client
        .inject_fault("kind=wrong_height&offset_mm=500")
        .unwrap();
    let (s, took) = h.until(Duration::from_millis(POLL_MS + 500), is(LiftMotion::Fault));
    assert_eq!(
        fault_text(&s),
        "rig reports 500.0 mm, outside the range [0, 300] mm"
    );
    assert!(took < Duration::from_millis(POLL_MS + 500));
    assert_eq!(
        s.height_mm, 0.0,
        "the wrong height is not published as the height"
    );
    h.client.clear_faults().unwrap();
    let (back, _) = h.until(Duration::from_secs(1), is(LiftMotion::Idle));
    assert_eq!(back.height_mm, 0.0);
}

#[test]
fn slow_answers_within_the_timeout_are_fine_and_beyond_it_a_fault() {
    let mut h = harness(sim_params(), 1.0, |p| p.timeout_ms = 300);
    h.idle();
    h.client.inject_fault("kind=slow&delay_ms=100").unwrap();
    h.lift_to(200.0);
    let (_, took) = h.until(Duration::from_secs(3), idle_at(200.0, 2.0));
    // 0.4 s of travel, every answer 0.1 s late.
    assert!(took >= Duration::from_millis(400), "{took:?}");
    assert!(h.states.iter().all(|s| s.motion() != Ok(LiftMotion::Fault)));

    h.client.clear_faults().unwrap();
    h.client.inject_fault("kind=slow&delay_ms=600").unwrap();
    let bound = Duration::from_millis(3 * 300 + 2 * BACKOFF_MS + POLL_MS + 700);
    let (s, took) = h.until(bound, is(LiftMotion::Fault));
    assert_eq!(
        fault_text(&s),
        format!(
            "GET {}/state: no answer within 300 ms (3 tries)",
            h.rig.url()
        )
    );
    assert!(took < bound, "{took:?}");
    h.client.clear_faults().unwrap();
    h.until(Duration::from_secs(3), is(LiftMotion::Idle));
}

#[test]
fn a_move_cut_off_by_a_silent_rig_stays_a_fault_until_the_next_lift_to() {
    let mut h = harness(
        SimRigParams {
            speed_mm_s: 100.0,
            ..sim_params()
        },
        1.0,
        |_| {},
    );
    h.idle();
    h.lift_to(250.0);
    h.until(Duration::from_secs(1), is(LiftMotion::Moving));
    h.client.inject_fault("kind=no_answer").unwrap();
    let (s, _) = h.until(fault_bound(), is(LiftMotion::Fault));
    assert!(fault_text(&s).contains("no answer within 200 ms"), "{s:?}");
    h.client.clear_faults().unwrap();
    // The rig answers again: the link fault clears, the aborted move's stays.
    let (s, _) = h.until(fault_bound(), |s| {
        s.last_error()
            .is_some_and(|e| e.starts_with("move to 250 mm aborted"))
    });
    assert_eq!(s.motion(), Ok(LiftMotion::Fault));
    let text = fault_text(&s);
    assert!(text.contains("no answer within 200 ms (3 tries)"), "{text}");
    h.lift_to(250.0);
    let (done, _) = h.until(Duration::from_secs(4), idle_at(250.0, 2.0));
    assert_eq!(done.last_error(), None);
}

#[test]
fn a_lift_to_outside_the_range_is_refused_without_moving_the_rig() {
    let mut h = harness(sim_params(), 1.0, |_| {});
    h.idle();
    h.lift_to(301.0);
    let (s, _) = h.until(Duration::from_millis(200), is(LiftMotion::Fault));
    assert_eq!(
        fault_text(&s),
        "LiftTo 301 mm refused: outside the range [0, 300] mm"
    );
    h.run_for(Duration::from_millis(100));
    assert_eq!(h.rig.truth().height_mm, 0.0);
    // The rig itself refuses what it cannot reach (the bridge's range may
    // be wider than the rig's end stops).
    let err = h.client.send(RigRequest::MoveTo(400.0)).unwrap_err();
    assert_eq!(
        err.to_string(),
        format!(
            "POST {}/move?height_mm=400: HTTP 422: height_mm=400 is outside the end stops [0, 300] mm",
            h.rig.url()
        )
    );
    assert!(!err.is_retryable());
}

#[test]
fn transport_failures_are_typed_and_name_the_url() {
    // Nothing listening.
    let free = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = free.local_addr().unwrap().port();
    drop(free);
    let base = format!("http://127.0.0.1:{port}");
    let c = RigClient::new(&base, Default::default(), Duration::from_millis(300)).unwrap();
    let t = Instant::now();
    let err = c.send(RigRequest::State).unwrap_err();
    assert_eq!(
        err,
        RigError::Refused {
            method: "GET",
            url: format!("{base}/state")
        }
    );
    assert!(t.elapsed() < Duration::from_millis(300));

    // A server that answers garbage, then one that closes without answering.
    let server = TcpListener::bind("127.0.0.1:0").unwrap();
    let base = format!("http://{}", server.local_addr().unwrap());
    let answers = [
        "HTTP/1.1 200 OK\r\nContent-Length: 9\r\nConnection: close\r\n\r\nnot json!".to_string(),
        {
            let body = r#"{"height_mm":1e999,"moving":false}"#;
            format!(
                "HTTP/1.1 200 OK\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
                body.len()
            )
        },
        String::new(),
    ];
    let thread = std::thread::spawn(move || {
        for a in answers {
            let (mut s, _) = server.accept().unwrap();
            let mut buf = [0u8; 1024];
            let _ = s.read(&mut buf);
            let _ = s.write_all(a.as_bytes());
        }
    });
    let c = RigClient::new(&base, Default::default(), Duration::from_millis(500)).unwrap();
    let url = format!("{base}/state");
    match c.send(RigRequest::State).unwrap_err() {
        RigError::Malformed { url: u, detail, .. } => {
            assert_eq!(u, url);
            assert!(detail.contains("not json!"), "{detail}");
        }
        other => panic!("{other}"),
    }
    let err = c.send(RigRequest::State).unwrap_err();
    assert!(
        matches!(&err, RigError::Malformed { url: u, .. } | RigError::NonFinite { url: u, .. } if *u == url),
        "{err}"
    );
    let err = c.send(RigRequest::State).unwrap_err();
    assert!(
        matches!(&err, RigError::NoAnswer { url: u, .. } | RigError::Malformed { url: u, .. } if *u == url),
        "{err}"
    );
    assert!(err.is_retryable());
    thread.join().unwrap();
}

#[test]
fn the_true_height_moves_with_the_lift_and_the_server_stops_when_dropped() {
    let h = harness(sim_params(), 1.0, |_| {});
    let url = h.rig.url();
    h.client.send(RigRequest::MoveTo(100.0)).unwrap();
    std::thread::sleep(Duration::from_millis(100));
    let t = h.client.truth().unwrap();
    assert!(
        t.moving && t.height_mm > 10.0 && t.height_mm < 100.0,
        "{t:?}"
    );
    // Parked no-answer connections do not keep the server from stopping.
    h.client.inject_fault("kind=no_answer").unwrap();
    assert!(matches!(
        h.client.send(RigRequest::State),
        Err(RigError::Timeout { .. })
    ));
    let t0 = Instant::now();
    drop(h);
    assert!(
        t0.elapsed() < Duration::from_millis(1500),
        "{:?}",
        t0.elapsed()
    );
    let c = RigClient::new(&url, Default::default(), Duration::from_millis(300)).unwrap();
    assert!(matches!(
        c.send(RigRequest::State),
        Err(RigError::Refused { .. })
    ));
}

#[test]
fn the_request_log_holds_every_rig_request_and_its_answer() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("requests.jsonl");
    let rig = SimRig::start(
        &SimRigParams {
            request_log: Some(log.clone()),
            faults: vec![SimFault {
                after_requests: 2,
                count: Some(1),
                ..SimFault::new(SimFaultKind::Http500)
            }],
            ..sim_params()
        },
        Clock::starting_now(1.0),
    )
    .unwrap();
    let c = RigClient::new(&rig.url(), Default::default(), Duration::from_secs(2)).unwrap();
    c.send(RigRequest::MoveTo(150.0)).unwrap();
    c.send(RigRequest::Stop).unwrap();
    assert!(c.send(RigRequest::State).is_err());
    c.clear_faults().unwrap();
    drop(rig);
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    // `/sim/...` requests are not rig requests: not logged.
    assert_eq!(lines.len(), 3, "{lines:?}");
    let l = &lines[0];
    assert_eq!(
        (&l["method"], &l["path"], &l["query"], &l["status"]),
        (
            &"POST".into(),
            &"/move".into(),
            &"height_mm=150".into(),
            &200.into()
        )
    );
    assert_eq!(l["answer"]["moving"], true);
    assert_eq!(
        (&lines[1]["path"], &lines[1]["answer"]["moving"]),
        (&"/stop".into(), &false.into())
    );
    assert_eq!(lines[2]["status"], 500);
    assert!(lines[2]["answer"]["error"]
        .as_str()
        .unwrap()
        .contains("http_500"));
    let at: Vec<f64> = lines.iter().map(|l| l["at_s"].as_f64().unwrap()).collect();
    assert!(at.windows(2).all(|w| w[0] <= w[1]), "{at:?}");

    let missing = dir.path().join("no/such/dir/requests.jsonl");
    let err = SimRig::start(
        &SimRigParams {
            request_log: Some(missing.clone()),
            ..sim_params()
        },
        Clock::starting_now(1.0),
    )
    .err()
    .unwrap();
    assert!(
        err.to_string().contains(&missing.display().to_string()),
        "{err}"
    );
}
