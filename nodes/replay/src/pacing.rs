//! When replay sends: the [`Pacer`], a pure state machine that is told the
//! time and says how long to wait.
//!
//! Contract: `recorded` pace sends each message when as much wall time has
//! passed since the first message as its stamp is after the first stamp,
//! divided by `speed`; `min_interval_ms` keeps at least that much wall time
//! between two sends in either pace; `lockstep` sends one message, then
//! waits for its [`Ack`] (same stream, camera and sequence number) and
//! sends it again whenever none came within `ack_timeout_ms`. Key design
//! decision: the pacer reads no clock and touches no port; the caller
//! passes every `Instant` in and does the sleeping, waiting and sending, so
//! the rules above are unit-tested without shared memory or real time.
//!
//! ```
//! use std::time::{Duration, Instant};
//! use rigcal_pipeline::{Pace, ReplayParams};
//! use rigcal_replay::Pacer;
//!
//! let params = ReplayParams { pace: Pace::Recorded, speed: 2.0, ..Default::default() };
//! let mut pacer = Pacer::new(&params);
//! let t0 = Instant::now();
//! assert_eq!(pacer.delay(1_000_000_000, t0), Duration::ZERO); // the first goes at once
//! pacer.sent(t0, None);
//! // 1 s of recording later, at speed 2: half a second after the first.
//! assert_eq!(pacer.delay(2_000_000_000, t0), Duration::from_millis(500));
//! ```

use std::time::{Duration, Instant};

use rigcal_messages::{Ack, AckStream, CameraId};
use rigcal_pipeline::{Pace, ReplayParams};

/// The acknowledgement that answers a sent message: its stream, its camera
/// (empty for streams other than [`AckStream::Frame`]) and its sequence
/// number.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AckKey {
    /// The acknowledged stream.
    pub stream: AckStream,
    /// The camera, for frames and corners; the default (empty) id
    /// otherwise.
    pub camera: CameraId,
    /// The message's sequence number in its stream.
    pub seq: u64,
}

impl AckKey {
    /// True when `ack` acknowledges the message this key names.
    pub fn matches(&self, ack: &Ack) -> bool {
        ack.stream() == Ok(self.stream) && ack.camera_id == self.camera && ack.seq == self.seq
    }
}

/// Replay's pacing (see the module docs): fed the stamp of each message
/// and the time, it says how long to wait before sending, and in lockstep
/// which acknowledgement to wait for and when to send again.
#[derive(Debug, Clone)]
pub struct Pacer {
    pace: Pace,
    speed: f64,
    min_interval: Duration,
    ack_timeout: Duration,
    /// The wall time and stamp of the first message: recorded pacing's
    /// origin.
    origin: Option<(Instant, u64)>,
    last_send: Option<Instant>,
    awaiting: Option<Awaiting>,
}

/// A lockstep message sent and not yet acknowledged.
#[derive(Debug, Clone, Copy)]
struct Awaiting {
    key: AckKey,
    /// When it was last sent (the first time or a resend).
    sent_at: Instant,
}

impl Pacer {
    /// The shortest wait [`Pacer::ack_wait`] asks for.
    pub const MIN_ACK_WAIT: Duration = Duration::from_millis(50);

    /// The pacing `params` ask for: `pace`, `speed`, `min_interval_ms` and
    /// `ack_timeout_ms`.
    pub fn new(params: &ReplayParams) -> Self {
        Self {
            pace: params.pace,
            speed: params.speed,
            min_interval: Duration::from_millis(params.min_interval_ms),
            ack_timeout: Duration::from_millis(params.ack_timeout_ms),
            origin: None,
            last_send: None,
            awaiting: None,
        }
    }

    /// How long to wait, from `now`, before sending the next message,
    /// stamped `stamp_ns`: until its recorded time (in recorded pace) and
    /// until `min_interval_ms` after the previous send, whichever is
    /// later. The first message asked about is recorded pacing's origin and
    /// waits for nothing; a stamp before the origin's is due at once.
    pub fn delay(&mut self, stamp_ns: u64, now: Instant) -> Duration {
        let mut due = now;
        if self.pace == Pace::Recorded {
            let (t0, first) = *self.origin.get_or_insert((now, stamp_ns));
            let after =
                Duration::from_nanos((stamp_ns.saturating_sub(first) as f64 / self.speed) as u64);
            due = due.max(t0 + after);
        }
        if let Some(last) = self.last_send {
            due = due.max(last + self.min_interval);
        }
        due - now
    }

    /// Records that a message was sent at `now`; `ack` is the
    /// acknowledgement that answers it (`None`: nothing answers it, such
    /// as a message no output carries). In lockstep that acknowledgement is
    /// awaited from now on.
    pub fn sent(&mut self, now: Instant, ack: Option<AckKey>) {
        self.last_send = Some(now);
        self.awaiting = match (self.pace, ack) {
            (Pace::Lockstep, Some(key)) => Some(Awaiting { key, sent_at: now }),
            _ => None,
        };
    }

    /// The acknowledgement awaited before the next message may go out.
    pub fn awaiting(&self) -> Option<AckKey> {
        self.awaiting.map(|a| a.key)
    }

    /// Takes an acknowledgement in: true when it is the awaited one, which
    /// is then awaited no more. Any other (late duplicates, other streams)
    /// changes nothing.
    pub fn acknowledged(&mut self, ack: &Ack) -> bool {
        let hit = self.awaiting.is_some_and(|a| a.key.matches(ack));
        if hit {
            self.awaiting = None;
        }
        hit
    }

    /// How long, from `now`, to wait for the awaited acknowledgement
    /// before asking [`Pacer::resend_due`]: until the resend is due, but
    /// never less than [`Pacer::MIN_ACK_WAIT`], so a zero or elapsed
    /// timeout cannot make the caller spin (resends of one message are
    /// that far apart at least, unless other acknowledgements wake it).
    pub fn ack_wait(&self, now: Instant) -> Duration {
        self.awaiting
            .map(|a| (a.sent_at + self.ack_timeout).saturating_duration_since(now))
            .unwrap_or_default()
            .max(Self::MIN_ACK_WAIT)
    }

    /// True when the awaited message must be sent again: `ack_timeout_ms`
    /// passed since it was last sent. The caller sends it; the timeout
    /// then counts from `now`.
    pub fn resend_due(&mut self, now: Instant) -> bool {
        let timeout = self.ack_timeout;
        match &mut self.awaiting {
            Some(a) if now >= a.sent_at + timeout => {
                a.sent_at = now;
                true
            }
            _ => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: Duration = Duration::from_millis(1);
    const MS_NS: u64 = 1_000_000;

    fn pacer(pace: Pace, speed: f64, min_interval_ms: u64) -> Pacer {
        Pacer::new(&ReplayParams {
            pace,
            speed,
            min_interval_ms,
            ack_timeout_ms: 800,
            ..ReplayParams::default()
        })
    }

    /// Sends messages stamped `stamps_ms` (relative to a first stamp of
    /// 5 s) as the pacer says, sending as soon as allowed; returns when
    /// each went out, ms after the first.
    fn schedule(p: &mut Pacer, stamps_ms: &[u64]) -> Vec<u64> {
        let t0 = Instant::now();
        let mut now = t0;
        stamps_ms
            .iter()
            .map(|s| {
                now += p.delay(5_000 * MS_NS + s * MS_NS, now);
                p.sent(now, None);
                // Sending takes 1 ms.
                let at = (now - t0).as_millis() as u64;
                now += MS;
                at
            })
            .collect()
    }

    #[test]
    fn recorded_pace_follows_the_stamps_scaled_by_speed() {
        let stamps = [0, 100, 100, 350, 1000];
        assert_eq!(
            schedule(&mut pacer(Pace::Recorded, 1.0, 0), &stamps),
            [0, 100, 101, 350, 1000]
        );
        assert_eq!(
            schedule(&mut pacer(Pace::Recorded, 2.0, 0), &stamps),
            [0, 50, 51, 175, 500]
        );
        // A message behind its time goes at once, and later ones keep to
        // the first's origin (no drift).
        let mut p = pacer(Pace::Recorded, 1.0, 0);
        let t0 = Instant::now();
        assert_eq!(p.delay(0, t0), Duration::ZERO);
        assert_eq!(p.delay(100 * MS_NS, t0 + 300 * MS), Duration::ZERO);
        assert_eq!(p.delay(500 * MS_NS, t0 + 300 * MS), 200 * MS);
        // A stamp before the first is due at once.
        assert_eq!(p.delay(0, t0), Duration::ZERO);
    }

    #[test]
    fn min_interval_spaces_sends_in_either_pace() {
        assert_eq!(
            schedule(&mut pacer(Pace::Lockstep, 1.0, 40), &[0, 0, 0, 0]),
            [0, 40, 80, 120]
        );
        // Recorded: the later of the two rules.
        assert_eq!(
            schedule(&mut pacer(Pace::Recorded, 1.0, 40), &[0, 10, 100, 110]),
            [0, 40, 100, 140]
        );
        // Lockstep without a minimum: nothing waits.
        assert_eq!(
            schedule(&mut pacer(Pace::Lockstep, 1.0, 0), &[0, 1000, 5]),
            [0, 1, 2]
        );
    }

    fn key(seq: u64) -> AckKey {
        AckKey {
            stream: AckStream::Frame,
            camera: CameraId::new("left").unwrap(),
            seq,
        }
    }

    #[test]
    fn lockstep_waits_for_its_ack_and_resends_after_the_timeout() {
        let mut p = pacer(Pace::Lockstep, 1.0, 0);
        let t0 = Instant::now();
        p.sent(t0, Some(key(3)));
        assert_eq!(p.awaiting(), Some(key(3)));
        assert_eq!(p.ack_wait(t0), 800 * MS);
        assert_eq!(p.ack_wait(t0 + 300 * MS), 500 * MS);
        assert_eq!(p.ack_wait(t0 + 790 * MS), Pacer::MIN_ACK_WAIT);
        assert!(!p.resend_due(t0 + 799 * MS));
        assert!(p.resend_due(t0 + 800 * MS));
        // The timeout counts again from the resend.
        assert!(!p.resend_due(t0 + 900 * MS));
        assert_eq!(p.ack_wait(t0 + 900 * MS), 700 * MS);
        assert!(p.resend_due(t0 + 1600 * MS));
        assert_eq!(p.awaiting(), Some(key(3)));
        assert_eq!(p.ack_wait(t0 + 5000 * MS), Pacer::MIN_ACK_WAIT);
    }

    #[test]
    fn only_the_ack_of_the_sent_message_releases_lockstep() {
        let mut p = pacer(Pace::Lockstep, 1.0, 0);
        let t0 = Instant::now();
        p.sent(t0, Some(key(3)));
        let left = CameraId::new("left").unwrap();
        let right = CameraId::new("right").unwrap();
        for wrong in [
            Ack::new(AckStream::Frame, left, 2, 0),
            Ack::new(AckStream::Frame, left, 4, 0),
            Ack::new(AckStream::Frame, right, 3, 0),
            Ack::new(AckStream::Lift, left, 3, 0),
        ] {
            assert!(!p.acknowledged(&wrong), "{wrong:?}");
            assert_eq!(p.awaiting(), Some(key(3)));
        }
        assert!(p.acknowledged(&Ack::new(AckStream::Frame, left, 3, 0)));
        assert_eq!(p.awaiting(), None);
        assert!(!p.resend_due(t0 + 10_000 * MS));
        // A late duplicate of it changes nothing.
        assert!(!p.acknowledged(&Ack::new(AckStream::Frame, left, 3, 0)));
    }

    #[test]
    fn recorded_pace_awaits_no_ack() {
        let mut p = pacer(Pace::Recorded, 1.0, 0);
        let t0 = Instant::now();
        p.sent(t0, Some(key(0)));
        assert_eq!(p.awaiting(), None);
        assert!(!p.resend_due(t0 + 10_000 * MS));
        // Lockstep with nothing to acknowledge awaits nothing either.
        let mut p = pacer(Pace::Lockstep, 1.0, 0);
        p.sent(t0, None);
        assert_eq!(p.awaiting(), None);
    }
}
