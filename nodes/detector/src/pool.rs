//! The live detector's scheduling: which frames a worker pool detects when
//! the cameras deliver faster than it can, and in which order the results
//! go out.
//!
//! Contract:
//! * per camera at most one frame waits besides the protected ones: a newer
//!   frame replaces the waiting one, which is counted as dropped (the
//!   latest frame per camera, never a queue);
//! * a frame that answers a capture request is **protected**: never
//!   dropped, detected in order. The first frame of every camera stamped at
//!   or after a `CaptureNow` command's stamp answers it (the command's
//!   "take the next frame of every camera"), and so does every frame
//!   stamped within `window_ns` after the request. A waiting frame that
//!   already answers a request when the command arrives becomes protected
//!   then;
//! * cameras take turns for free workers (round robin), protected frames
//!   first within a camera;
//! * results leave per camera in sequence order ([`Reorder`]), whichever
//!   worker finishes first.
//!
//! Key design decision: the scheduler is generic over what it holds (`T`),
//! so the node can hold a waiting frame as a borrowed shared-memory sample
//! (no copy for a frame that may be dropped) and a protected one as an
//! owned copy (the subscriber may borrow only a couple of samples), and the
//! tests drive it with plain numbers.

use std::collections::{HashMap, VecDeque};

use rigcal_messages::CameraId;

#[derive(Debug)]
struct Lane<T> {
    protected: VecDeque<(u64, T)>,
    latest: Option<(u64, u64, T)>,
    /// The newest capture request (stamp) this camera answered.
    answered: u64,
}

impl<T> Default for Lane<T> {
    fn default() -> Self {
        Self {
            protected: VecDeque::new(),
            latest: None,
            answered: 0,
        }
    }
}

/// Latest frame per camera, protected capture frames (see the module docs).
#[derive(Debug)]
pub struct LatestPerCamera<T> {
    lanes: HashMap<CameraId, Lane<T>>,
    /// Capture request stamps, oldest first (the last few).
    requests: VecDeque<u64>,
    window_ns: u64,
    turn: usize,
    /// Frames replaced before a worker took them, per camera.
    pub dropped: HashMap<CameraId, u64>,
    /// Frames protected as answers to capture requests.
    pub protected_frames: u64,
}

impl<T> LatestPerCamera<T> {
    /// A scheduler protecting frames up to `window_ns` after a request.
    pub fn new(window_ns: u64) -> Self {
        Self {
            lanes: HashMap::new(),
            requests: VecDeque::new(),
            window_ns,
            turn: 0,
            dropped: HashMap::new(),
            protected_frames: 0,
        }
    }

    /// A `CaptureNow` stamped `stamp_ns`. A waiting frame that answers it
    /// becomes protected; `own` turns the held item into one that may be
    /// kept (a copy of a borrowed sample).
    pub fn capture_request(&mut self, stamp_ns: u64, own: &mut dyn FnMut(T) -> T) {
        self.requests.push_back(stamp_ns);
        while self.requests.len() > 64 {
            self.requests.pop_front();
        }
        for lane in self.lanes.values_mut() {
            if let Some((_, stamp, _)) = &lane.latest {
                if *stamp >= stamp_ns && lane.answered < stamp_ns {
                    let (seq, _, item) = lane.latest.take().expect("checked above");
                    lane.answered = stamp_ns;
                    lane.protected.push_back((seq, own(item)));
                    self.protected_frames += 1;
                }
            }
        }
    }

    /// Whether a frame of `camera` stamped `stamp_ns` answers a capture
    /// request (ask before [`Self::offer`], to own a protected item).
    /// Marks the request answered for that camera.
    pub fn wants_protection(&mut self, camera: CameraId, stamp_ns: u64) -> bool {
        let lane = self.lanes.entry(camera).or_default();
        let newest_due = self
            .requests
            .iter()
            .rev()
            .find(|&&r| r <= stamp_ns)
            .copied();
        match newest_due {
            Some(r) if r > lane.answered => {
                lane.answered = r;
                true
            }
            Some(r) => stamp_ns <= r.saturating_add(self.window_ns) && self.window_ns > 0,
            None => false,
        }
    }

    /// Offers a received frame. Returns the item it displaced (a waiting,
    /// unprotected frame of the same camera, counted as dropped); the
    /// caller releases it.
    pub fn offer(
        &mut self,
        camera: CameraId,
        seq: u64,
        stamp_ns: u64,
        item: T,
        protected: bool,
    ) -> Option<T> {
        let lane = self.lanes.entry(camera).or_default();
        let displaced = lane.latest.take().map(|(_, _, old)| old);
        if displaced.is_some() {
            *self.dropped.entry(camera).or_default() += 1;
        }
        if protected {
            self.protected_frames += 1;
            lane.protected.push_back((seq, item));
        } else {
            lane.latest = Some((seq, stamp_ns, item));
        }
        displaced
    }

    /// The next frame for a free worker: cameras in turn, protected frames
    /// first.
    pub fn next(&mut self) -> Option<(CameraId, u64, T)> {
        let n = self.lanes.len();
        for k in 0..n {
            let i = (self.turn + k) % n;
            let (&camera, lane) = self.lanes.iter_mut().nth(i).expect("i < len");
            let got = match lane.protected.pop_front() {
                Some((seq, item)) => Some((seq, item)),
                None => lane.latest.take().map(|(seq, _, item)| (seq, item)),
            };
            if let Some((seq, item)) = got {
                self.turn = i + 1;
                return Some((camera, seq, item));
            }
        }
        None
    }

    /// Frames waiting (protected and latest).
    pub fn waiting(&self) -> usize {
        self.lanes
            .values()
            .map(|l| l.protected.len() + l.latest.is_some() as usize)
            .sum()
    }

    /// Frames dropped, all cameras.
    pub fn dropped_total(&self) -> u64 {
        self.dropped.values().sum()
    }
}

/// Releases results per camera in the order their frames were dispatched.
#[derive(Debug)]
pub struct Reorder<R> {
    lanes: HashMap<CameraId, VecDeque<(u64, Option<R>)>>,
}

impl<R> Default for Reorder<R> {
    fn default() -> Self {
        Self {
            lanes: HashMap::new(),
        }
    }
}

impl<R> Reorder<R> {
    /// Frame `seq` of `camera` went to a worker.
    pub fn dispatched(&mut self, camera: CameraId, seq: u64) {
        self.lanes.entry(camera).or_default().push_back((seq, None));
    }

    /// Its result came back; returns every result now due, in order.
    pub fn finished(&mut self, camera: CameraId, seq: u64, result: R) -> Vec<R> {
        let Some(lane) = self.lanes.get_mut(&camera) else {
            return vec![result];
        };
        match lane.iter_mut().find(|(s, r)| *s == seq && r.is_none()) {
            Some(slot) => slot.1 = Some(result),
            None => return vec![result],
        }
        let mut out = Vec::new();
        while lane.front().is_some_and(|(_, r)| r.is_some()) {
            if let Some((_, Some(r))) = lane.pop_front() {
                out.push(r);
            }
        }
        out
    }

    /// Frames at workers, all cameras.
    pub fn in_flight(&self) -> usize {
        self.lanes.values().map(|l| l.len()).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam(s: &str) -> CameraId {
        CameraId::new(s).unwrap()
    }

    #[test]
    fn a_busy_pool_keeps_the_latest_frame_per_camera_and_counts_drops() {
        let mut s = LatestPerCamera::<u64>::new(0);
        let (rgb, ir) = (cam("rgb"), cam("ir_left"));
        for seq in 1..=5 {
            let p = s.wants_protection(rgb, seq * 10);
            assert!(!p);
            let displaced = s.offer(rgb, seq, seq * 10, seq, p);
            assert_eq!(displaced, (seq > 1).then_some(seq - 1));
        }
        s.offer(ir, 7, 70, 7, false);
        assert_eq!(s.waiting(), 2);
        assert_eq!(s.dropped[&rgb], 4);
        assert_eq!(s.dropped_total(), 4);
        // Cameras take turns; each gives its latest frame.
        let mut got = vec![s.next().unwrap(), s.next().unwrap()];
        got.sort_by_key(|(c, s, _)| (c.as_str().to_string(), *s));
        assert_eq!(got, [(ir, 7, 7), (rgb, 5, 5)]);
        assert!(s.next().is_none());
    }

    #[test]
    fn frames_answering_a_capture_request_are_never_dropped() {
        let mut s = LatestPerCamera::<u64>::new(0);
        let rgb = cam("rgb");
        let ir = cam("ir_left");
        // Frames before the request are droppable.
        for seq in 1..=3 {
            let p = s.wants_protection(rgb, seq * 10);
            s.offer(rgb, seq, seq * 10, seq, p);
        }
        // ir's waiting frame stamped after the request becomes protected
        // when the command arrives (frames and commands race).
        let p = s.wants_protection(ir, 36);
        s.offer(ir, 1, 36, 100, p);
        let mut owned = Vec::new();
        s.capture_request(35, &mut |x| {
            owned.push(x);
            x
        });
        assert_eq!(owned, [100]);
        // rgb: the first frame at or after 35 is protected, the next ones
        // are not; a flood of later frames cannot displace it.
        assert!(s.wants_protection(rgb, 40));
        s.offer(rgb, 4, 40, 4, true);
        for seq in 5..=20 {
            let p = s.wants_protection(rgb, seq * 10);
            assert!(!p, "frame {seq}");
            s.offer(rgb, seq, seq * 10, seq, p);
        }
        // ir's protected frame is not re-answered by a later one.
        assert!(!s.wants_protection(ir, 50));
        let mut out = Vec::new();
        while let Some((c, seq, _)) = s.next() {
            out.push((c.as_str().to_string(), seq));
        }
        // rgb 3 was displaced by the protected 4; then only the latest, 20.
        assert!(out.contains(&("rgb".into(), 4)));
        assert!(out.contains(&("ir_left".into(), 1)));
        assert!(out.contains(&("rgb".into(), 20)));
        let rgb_order: Vec<u64> = out
            .iter()
            .filter(|(c, _)| c == "rgb")
            .map(|x| x.1)
            .collect();
        assert_eq!(rgb_order, [4, 20]);
        assert_eq!(s.protected_frames, 2);
        // A window protects every frame within it.
        let mut w = LatestPerCamera::<u64>::new(25);
        w.capture_request(100, &mut |x| x);
        assert!(w.wants_protection(rgb, 100));
        assert!(w.wants_protection(rgb, 110));
        assert!(w.wants_protection(rgb, 125));
        assert!(!w.wants_protection(rgb, 126));
    }

    #[test]
    fn results_leave_in_sequence_order_per_camera() {
        let mut r = Reorder::<u64>::default();
        let (a, b) = (cam("a"), cam("b"));
        r.dispatched(a, 1);
        r.dispatched(a, 2);
        r.dispatched(b, 9);
        assert_eq!(r.in_flight(), 3);
        assert!(r.finished(a, 2, 2).is_empty(), "2 waits for 1");
        assert_eq!(r.finished(b, 9, 9), [9]);
        assert_eq!(r.finished(a, 1, 1), [1, 2]);
        assert_eq!(r.in_flight(), 0);
    }
}
