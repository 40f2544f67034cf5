//! The detector node: every frame in, one `Corners` message out (a frame
//! without a board gives `found = 0`, which is data, not an error), carrying
//! the frame's sequence number and stamp.
//!
//! The logic is [`DetectorStep::process`], a pure function of the frame (no
//! clock, no IPC), wrapping `rigcal_detect::detect_chessboard` — the same
//! entry point `rigcal detect` and `rigcal calibrate` use, so the pipeline
//! sees exactly the corners the command line sees. [`run`] only moves frames
//! from the input ports to the step and the results to the output port.
//!
//! A partial board the detector cannot label alone (`NotFoundReason::Ambiguous`)
//! is published as an unlabelled grid (`FLAG_UNLABELLED_GRID`, see
//! `Corners::unlabelled_grid`): grid-local corners that a reader without
//! the flag sees as no corners; the session solve labels it from the
//! robot's pose (`rigcal_detect::label_with_hint`).
//!
//! End-of-stream markers are forwarded as `Corners` with the end flag so the
//! solver knows when a camera's recording ended.
//!
//! Two loops, chosen by the pipeline's mode:
//! * replay and sim: every frame is detected, batches of up to `threads`
//!   frames in parallel, results in arrival order (lockstep replay is
//!   deterministic and gives byte-identical results);
//! * live ([`live`]): a worker pool of `threads` over bounded crossbeam
//!   channels. When the cameras deliver faster than the pool detects, it
//!   keeps the latest frame per camera and counts the dropped ones instead
//!   of queueing ([`pool::LatestPerCamera`]); frames answering a capture
//!   request (`commands` input) are never dropped. Results leave per camera
//!   in sequence order. It logs the capture-to-corners latency and writes
//!   `<out_dir>/detector-stats.json` every few seconds and at stop.

use std::time::Duration;

use rigcal_detect::{detect_chessboard, rgb_to_gray, BoardSize, DetectorConfig, GrayImage};
use rigcal_messages::*;
use rigcal_pipeline::PortType;
use rigcal_runtime::{Runtime, RuntimeError, Wake};

pub mod live;
pub mod pool;

/// Why the detector node stopped.
#[derive(Debug, thiserror::Error)]
pub enum DetectorNodeError {
    /// Opening or using its ports failed.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    /// The pipeline's board is one the detector cannot look for.
    #[error("board {cols}x{rows}: {source}")]
    Board {
        /// Inner corners per row.
        cols: u32,
        /// Inner corners per column.
        rows: u32,
        /// Why.
        source: rigcal_detect::DetectError,
    },
}

impl rigcal_runtime::NodeError for DetectorNodeError {}

/// The detector as a step function.
pub struct DetectorStep {
    config: DetectorConfig,
    cols: u32,
    rows: u32,
}

impl DetectorStep {
    /// A detector for a board of `cols x rows` inner corners.
    pub fn new(cols: u32, rows: u32) -> Result<Self, DetectorNodeError> {
        let board = BoardSize::new(cols as usize, rows as usize)
            .map_err(|source| DetectorNodeError::Board { cols, rows, source })?;
        Ok(Self {
            config: DetectorConfig::new(board),
            cols,
            rows,
        })
    }

    /// Corners of one frame. Malformed frames (payload shorter than the
    /// header says, unknown pixel format, depth images) give an empty result.
    pub fn process(&self, header: &FrameHeader, pixels: &[u8]) -> Corners {
        let mut out = Corners::empty(header, self.cols, self.rows);
        if header.is_end_of_stream() {
            return out;
        }
        let (w, h, stride) = (
            header.width as usize,
            header.height as usize,
            header.stride as usize,
        );
        let converted;
        let gray = match header.pixel_format() {
            Ok(PixelFormat::Gray8) => GrayImage::new(pixels, w, h, stride),
            Ok(PixelFormat::Rgb8) | Ok(PixelFormat::Bgr8) => {
                // Luma weights differ only in R/B order; swap for BGR.
                // Rows packed first: a bag's image rows may be padded.
                let packed = rows_packed(pixels, w * 3, h, stride);
                let rgb: Vec<u8> = if header.pixel_format() == Ok(PixelFormat::Bgr8) {
                    packed
                        .chunks_exact(3)
                        .flat_map(|p| [p[2], p[1], p[0]])
                        .collect()
                } else {
                    packed
                };
                match rgb_to_gray(&rgb, w, h) {
                    Ok(g) => {
                        converted = g;
                        GrayImage::new(
                            &converted.data,
                            converted.width,
                            converted.height,
                            converted.width,
                        )
                    }
                    Err(_) => return out,
                }
            }
            Ok(PixelFormat::Yuyv) => {
                let y: Vec<u8> = rows_packed(pixels, w * 2, h, stride)
                    .chunks_exact(2)
                    .map(|p| p[0])
                    .collect();
                converted = rigcal_detect::GrayBuffer {
                    data: y,
                    width: w,
                    height: h,
                };
                GrayImage::new(&converted.data, w, h, w)
            }
            Ok(PixelFormat::Depth16) | Err(_) => return out,
        };
        let Ok(gray) = gray else { return out };
        let detection = detect_chessboard(&gray, &self.config);
        out.found = detection.found as u32;
        out.partial = detection.partial as u32;
        out.sharpness = detection.sharpness.unwrap_or(0.0) as f32;
        for c in &detection.corners {
            let i = c.row * self.cols as usize + c.col;
            if let Some(slot) = out.corners.get_mut(i) {
                *slot = Corner {
                    x: c.x,
                    y: c.y,
                    quality: c.quality as f32,
                    valid: 1,
                };
            }
        }
        out.count = out.corners.iter().filter(|c| c.valid != 0).count() as u32;
        // An ambiguous partial board travels as an unlabelled grid, for the
        // session solve to label from its pose prior.
        if let Some(g) = &detection.unlabelled {
            out.set_unlabelled_grid(&grid_layout(g));
            out.sharpness = g.sharpness.unwrap_or(0.0) as f32;
        }
        out
    }
}

/// The wire form of an unlabelled grid (see `Corners::unlabelled_grid`).
pub fn grid_layout(g: &rigcal_detect::UnlabelledGrid) -> GridLayout {
    let mut corners = vec![None; g.rows * g.cols];
    for c in &g.corners {
        corners[c.row * g.cols + c.col] = Some((c.x, c.y));
    }
    GridLayout {
        rows: g.rows as u32,
        cols: g.cols as u32,
        dark_even: g.dark_even,
        sides: g.sides.map(|s| s.code()),
        corners,
    }
}

/// Corners of every frame of `batch`, in order; one scoped thread per frame
/// beyond the first when there are several.
fn detect_batch(
    step: &DetectorStep,
    batch: &[rigcal_runtime::SliceSample<FrameHeader>],
) -> Vec<Corners> {
    if batch.len() == 1 {
        return vec![step.process(batch[0].user_header(), batch[0].payload())];
    }
    let frames: Vec<(&FrameHeader, &[u8])> = batch
        .iter()
        .map(|s| (s.user_header(), s.payload()))
        .collect();
    std::thread::scope(|scope| {
        let workers: Vec<_> = frames[1..]
            .iter()
            .map(|&(h, p)| scope.spawn(move || step.process(h, p)))
            .collect();
        let mut out = vec![step.process(frames[0].0, frames[0].1)];
        for w in workers {
            // A panicking detector is a bug; surface it as the node's failure.
            out.push(w.join().unwrap_or_else(|e| std::panic::resume_unwind(e)));
        }
        out
    })
}

/// Copies `h` rows of `row_bytes` out of a strided buffer (short buffers
/// give fewer bytes; the converter then refuses them).
fn rows_packed(pixels: &[u8], row_bytes: usize, h: usize, stride: usize) -> Vec<u8> {
    let mut v = Vec::with_capacity(row_bytes * h);
    for y in 0..h {
        if let Some(row) = pixels.get(y * stride..y * stride + row_bytes) {
            v.extend_from_slice(row);
        }
    }
    v
}

/// Runs until SIGINT/SIGTERM (the launcher stops it when the run is over).
pub fn run(rt: Runtime) -> Result<(), DetectorNodeError> {
    let board = rt.config().board;
    let step = DetectorStep::new(board.cols, board.rows)?;
    let params = match &rt.config().params {
        rigcal_pipeline::NodeParams::Detector(p) => p.clone(),
        _ => Default::default(),
    };
    if rt.config().mode == rigcal_pipeline::Mode::Live {
        return live::run(&rt, step, &params);
    }
    let threads = params.threads.max(1);
    let mut inputs = Vec::new();
    for p in rt.config().inputs.clone() {
        if p.ty == PortType::Frame {
            inputs.push(rt.slice_input::<FrameHeader>(&p.port)?);
        }
    }
    let out_port = rt
        .config()
        .outputs
        .iter()
        .find(|p| p.ty == PortType::Corners)
        .map(|p| p.port.clone())
        .unwrap_or_default();
    let output = rt.output::<Corners>(&out_port)?;
    rt.report_ready();
    let listeners: Vec<_> = inputs.iter().map(|i| i.listener()).collect();
    loop {
        match rt.wait(&listeners, Duration::from_millis(500))? {
            Wake::Stop => break,
            Wake::Timeout => {}
            Wake::Ready(_) => {
                // Take what is waiting on every input (up to `threads`
                // frames), detect them in parallel, publish in arrival
                // order. The workers borrow the shared-memory payloads; no
                // pixel is copied.
                loop {
                    let mut batch = Vec::with_capacity(threads);
                    'fill: for input in &inputs {
                        while batch.len() < threads {
                            match input.receive()? {
                                Some(sample) => batch.push(sample),
                                None => continue 'fill,
                            }
                        }
                    }
                    if batch.is_empty() {
                        break;
                    }
                    for corners in detect_batch(&step, &batch) {
                        output.send(corners)?;
                    }
                }
            }
        }
        rt.report_status("running", false);
    }
    rt.report_status("stopped", true);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn end_of_stream_is_forwarded_and_bad_frames_are_empty() {
        let step = DetectorStep::new(9, 6).unwrap();
        let cam = CameraId::new("left").unwrap();
        let eos = FrameHeader::end_of_stream(26, 5, cam);
        let c = step.process(&eos, &[]);
        assert!(c.is_end_of_stream());
        assert_eq!((c.frame_seq, c.stamp_ns), (26, 5));
        // Header promises 640x480 but the payload is short: no panic, no board.
        let h = FrameHeader::new(3, 9, cam, 640, 480, PixelFormat::Gray8);
        let c = step.process(&h, &[0u8; 100]);
        assert_eq!((c.found, c.count, c.frame_seq), (0, 0, 3));
        let d = FrameHeader::new(4, 9, cam, 4, 4, PixelFormat::Depth16);
        assert_eq!(step.process(&d, &[0u8; 32]).found, 0);
    }

    #[test]
    fn finds_a_rendered_board_with_labels_and_subpixel_positions() {
        let board = BoardSize::new(9, 6).unwrap();
        let view = rigcal_detect::render::render_fronto_parallel(
            board,
            640,
            480,
            40.0,
            &rigcal_detect::render::RenderParams::clean(),
            7,
        );
        let img = &view.image;
        let h = FrameHeader::new(
            0,
            0,
            CameraId::new("c").unwrap(),
            img.width as u32,
            img.height as u32,
            PixelFormat::Gray8,
        );
        let step = DetectorStep::new(9, 6).unwrap();
        let c = step.process(&h, &img.data);
        assert_eq!((c.found, c.count), (1, 54));
        let t = view.corners[0].unwrap();
        assert!((c.corners[0].x - t[0]).hypot(c.corners[0].y - t[1]) < 0.1);
        // The same board as padded colour rows (a bag's step may exceed
        // width x 3): the same corners.
        for format in [PixelFormat::Rgb8, PixelFormat::Bgr8] {
            let stride = img.width * 3 + 5;
            let mut px = vec![0u8; stride * img.height];
            for (y, row) in img.data.chunks(img.width).enumerate() {
                for (x, &v) in row.iter().enumerate() {
                    px[y * stride + 3 * x..][..3].fill(v);
                }
            }
            let mut hc = FrameHeader::new(0, 0, h.camera_id, h.width, h.height, format);
            hc.stride = stride as u32;
            let cc = step.process(&hc, &px);
            assert_eq!((cc.found, cc.count), (1, 54), "{format:?}");
            assert!(
                cc.corners.iter().zip(&c.corners).all(|(a, b)| a == b),
                "{format:?}"
            );
        }
    }
}
