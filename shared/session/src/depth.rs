//! Registered depth: [`sample_depth16`] reads the depth at each corner of
//! a Depth16 image, and [`DepthPairing`] pairs depth frames with the
//! reference camera's corners of the same frame (by sequence number),
//! whichever arrives first, bounded so a session without boards or without
//! depth does not grow.

use std::collections::BTreeMap;

use crate::Event;

/// Depth at each corner from a registered Depth16 image (little-endian
/// millimetres of camera z, 0 = no return), nearest pixel. Corners outside
/// the image or without a return get `None`; an image whose buffer does not
/// hold `width x height` samples gives `None` everywhere.
pub fn sample_depth16(
    pixels: &[u8],
    width: u32,
    height: u32,
    corners: &[Option<[f64; 2]>],
) -> Vec<Option<f64>> {
    let (w, h) = (width as usize, height as usize);
    let whole = w.checked_mul(h).and_then(|n| n.checked_mul(2)) == Some(pixels.len());
    corners
        .iter()
        .map(|c| {
            let [x, y] = (*c)?;
            if !whole || !(x.is_finite() && y.is_finite()) {
                return None;
            }
            let (u, v) = (x.round(), y.round());
            if u < 0.0 || v < 0.0 || u >= w as f64 || v >= h as f64 {
                return None;
            }
            let i = 2 * (v as usize * w + u as usize);
            let mm = u16::from_le_bytes([pixels[i], pixels[i + 1]]);
            (mm > 0).then_some(mm as f64 * 1e-3)
        })
        .collect()
}

/// Registered depth frames waiting for their corners, at most.
pub const MAX_PENDING_DEPTH: usize = 8;
/// Reference-camera frames whose corners wait for their depth, at most (a
/// session without depth must not grow by every frame).
pub const MAX_PENDING_CORNERS: usize = 64;

/// Pairs registered depth frames with the reference camera's corners of the
/// same frame (by sequence number), whichever arrives first, and gives the
/// [`Event::CornerDepth`] of the pair. Depth frames waiting for corners are
/// held, at most [`MAX_PENDING_DEPTH`] (the oldest is dropped: a frame whose
/// board was never found has no corners to come), and corners waiting for
/// depth at most [`MAX_PENDING_CORNERS`]. `T` is what the caller
/// wants back with a pair (the depth frame's id and stamp, say).
#[derive(Debug, Clone)]
pub struct DepthPairing<T> {
    camera: Option<String>,
    corners: BTreeMap<u64, Vec<Option<[f64; 2]>>>,
    pending: BTreeMap<u64, (T, u32, u32, Vec<u8>)>,
}

impl<T> DepthPairing<T> {
    /// `camera`: the reference camera the depth is registered to; `None`
    /// adopts the first camera whose corners arrive.
    pub fn new(camera: Option<String>) -> Self {
        Self {
            camera,
            corners: BTreeMap::new(),
            pending: BTreeMap::new(),
        }
    }

    /// The reference camera, once known.
    pub fn camera(&self) -> Option<&str> {
        self.camera.as_deref()
    }

    /// Corners of `camera`'s frame `seq`; the pair's event when this
    /// frame's depth came first.
    pub fn corners(
        &mut self,
        camera: &str,
        seq: u64,
        corners: &[Option<[f64; 2]>],
    ) -> Option<(T, Event)> {
        if self.camera.get_or_insert_with(|| camera.to_string()) != camera {
            return None;
        }
        match self.pending.remove(&seq) {
            Some((tag, w, h, pixels)) => Some((tag, self.event(seq, &pixels, w, h, corners))),
            None => {
                self.corners.insert(seq, corners.to_vec());
                while self.corners.len() > MAX_PENDING_CORNERS {
                    self.corners.pop_first();
                }
                None
            }
        }
    }

    /// A Depth16 frame of frame `seq`: the pair's event when its corners
    /// are here, otherwise held.
    pub fn depth(
        &mut self,
        tag: T,
        seq: u64,
        width: u32,
        height: u32,
        pixels: &[u8],
    ) -> Option<(T, Event)> {
        if let Some(corners) = self.corners.remove(&seq) {
            return Some((tag, self.event(seq, pixels, width, height, &corners)));
        }
        self.pending
            .insert(seq, (tag, width, height, pixels.to_vec()));
        while self.pending.len() > MAX_PENDING_DEPTH {
            self.pending.pop_first();
        }
        None
    }

    fn event(
        &self,
        seq: u64,
        pixels: &[u8],
        width: u32,
        height: u32,
        corners: &[Option<[f64; 2]>],
    ) -> Event {
        Event::CornerDepth {
            camera: self.camera.clone().unwrap_or_default(),
            frame_seq: seq,
            depth_m: sample_depth16(pixels, width, height, corners),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn depth_pairs_with_its_frame_whichever_comes_first_and_waits_bounded() {
        let pixels: Vec<u8> = (0..4 * 3).flat_map(|_| 1500u16.to_le_bytes()).collect();
        let corners = [Some([1.0, 1.0]), None];
        let depth_of = |e: &Event| match e {
            Event::CornerDepth {
                camera,
                frame_seq,
                depth_m,
            } => (camera.clone(), *frame_seq, depth_m.clone()),
            other => panic!("{other:?}"),
        };
        let mut p: DepthPairing<&str> = DepthPairing::new(None);
        // Depth first: held until the first camera's corners of its frame.
        assert!(p.depth("d7", 7, 4, 3, &pixels).is_none());
        let (tag, e) = p.corners("rgb", 7, &corners).unwrap();
        assert_eq!(tag, "d7");
        assert_eq!(depth_of(&e), ("rgb".into(), 7, vec![Some(1.5), None]));
        // Corners first; another camera's corners never pair.
        assert!(p.corners("ir", 8, &corners).is_none());
        assert!(p.corners("rgb", 8, &corners).is_none());
        assert_eq!(depth_of(&p.depth("d8", 8, 4, 3, &pixels).unwrap().1).1, 8);
        // Depth whose corners never come is dropped beyond the bound.
        for seq in 100..100 + MAX_PENDING_DEPTH as u64 + 1 {
            assert!(p.depth("x", seq, 4, 3, &pixels).is_none());
        }
        assert!(
            p.corners("rgb", 100, &corners).is_none(),
            "the oldest was dropped"
        );
        assert!(p.corners("rgb", 101, &corners).is_some());
    }
}
