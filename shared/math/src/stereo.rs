//! Camera-to-camera calibration: the relative pose of cameras that see the
//! board at the same time, refined jointly with both cameras' intrinsics.
//!
//! Each camera is first calibrated alone ([`crate::calibrate`]); the
//! relative pose starts from the chordal mean of the per-frame estimates
//! `camera0_from_camera1 = camera0_from_board * camera1_from_board^-1`. Then
//! one robust least-squares problem over both intrinsic vectors, the
//! relative pose and every frame's board pose (in camera 0) minimizes all
//! reprojection errors of both cameras, each whitened by that camera's
//! residual sigma from its own calibration, with the mono calibrations'
//! loss (a Cauchy loss is approximated by a Huber loss at the same scale). The covariance is the inverse
//! information at the solution, rescaled by the joint fit's reduced
//! chi-square.

use nalgebra::{DVector, Isometry3, Matrix6, Point3, Vector2, Vector6};

mod rectify;
pub use rectify::{stereo_rectify, StereoRectification};

use crate::calibrate::{
    calibrate, Calibration, CalibrationError, CalibrationOptions, ViewObservation,
};
use crate::extrinsics::{average_poses, AxisStdDev, Extrinsic, Method};
use crate::loss::RobustLoss;
use crate::lsq::{self, BlockProblem};
use crate::so3::perturb_left;
use crate::{Board, Camera};

/// Result of [`stereo_calibrate`].
#[derive(Debug, Clone)]
pub struct StereoCalibration {
    /// The cameras after the joint refinement.
    pub cameras: [Camera; 2],
    /// Standard deviations of each camera's parameters after the joint refinement.
    pub camera_std_devs: [Vec<f64>; 2],
    /// `camera0_from_camera1`, with covariance and per-axis sigma.
    pub extrinsic: Extrinsic,
    /// Baseline length (m) and its 1-sigma.
    pub baseline_m: f64,
    /// 1-sigma of `baseline_m`, metres.
    pub baseline_std_m: f64,
    /// Joint RMS reprojection error, pixels.
    pub rms_px: f64,
    /// Frames in the joint solve: those camera 0's own calibration used.
    pub frames_used: usize,
    /// The mono calibrations it started from.
    pub mono: [Calibration; 2],
}

/// Why a stereo calibration failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StereoError {
    /// One camera's own calibration failed.
    #[error("camera {camera}: {source}")]
    Mono {
        /// 0 or 1.
        camera: usize,
        /// Why its calibration failed.
        #[source]
        source: CalibrationError,
    },
    /// Too few frames that both cameras' own calibrations used (the
    /// relative pose starts from them).
    #[error("the cameras see the board together in {got} frames; stereo needs at least {need}")]
    TooFewCommonFrames {
        /// Common frames needed.
        need: usize,
        /// Common frames found.
        got: usize,
    },
    /// The two cameras' frame lists have different lengths (`camera 0, camera 1`).
    #[error("the frame lists differ in length ({0} vs {1}): frames must pair up by index")]
    Unpaired(usize, usize),
    /// The joint least squares found no finite cost or gave no valid camera.
    #[error("the joint refinement failed")]
    SolveFailed,
}

#[derive(Clone)]
struct State {
    params: [Vec<f64>; 2],
    camera0_from_camera1: Isometry3<f64>,
    camera0_from_board: Vec<Isometry3<f64>>,
}

struct Problem {
    model: [crate::CameraModel; 2],
    object: Vec<Point3<f64>>,
    /// (camera, frame, corner, pixel)
    obs: Vec<(usize, usize, usize, Vector2<f64>)>,
    sigma: [f64; 2],
    n_params: [usize; 2],
    block_params: Vec<Vec<usize>>,
    frames: usize,
}

impl Problem {
    fn rel_offset(&self) -> usize {
        self.n_params[0] + self.n_params[1]
    }

    fn frame_offset(&self, f: usize) -> usize {
        self.rel_offset() + 6 + 6 * f
    }
}

impl BlockProblem for Problem {
    type State = State;

    fn dimension(&self) -> usize {
        self.rel_offset() + 6 + 6 * self.frames
    }

    fn block_count(&self) -> usize {
        self.obs.len()
    }

    fn block_parameters(&self, block: usize) -> &[usize] {
        &self.block_params[block]
    }

    fn block_is_robust(&self, _block: usize) -> bool {
        true
    }

    fn residuals(&self, s: &State, block: usize, out: &mut Vec<f64>) -> bool {
        let (cam, frame, corner, px) = self.obs[block];
        let Ok(camera) = Camera::from_params(self.model[cam], &s.params[cam]) else {
            return false;
        };
        let board = s.camera0_from_board[frame];
        let pose = if cam == 0 {
            board
        } else {
            s.camera0_from_camera1.inverse() * board
        };
        let Some(u) = camera.project(&(pose * self.object[corner]).coords) else {
            return false;
        };
        out.push((u.x - px.x) / self.sigma[cam]);
        out.push((u.y - px.y) / self.sigma[cam]);
        true
    }

    fn retract(&self, s: &State, d: &DVector<f64>) -> State {
        let mut n = s.clone();
        for (k, p) in n.params[0].iter_mut().enumerate() {
            *p += d[k];
        }
        for (k, p) in n.params[1].iter_mut().enumerate() {
            *p += d[self.n_params[0] + k];
        }
        let o = self.rel_offset();
        n.camera0_from_camera1 = perturb_left(
            &s.camera0_from_camera1,
            &Vector6::from_iterator(d.rows(o, 6).iter().cloned()),
        );
        for f in 0..self.frames {
            let o = self.frame_offset(f);
            n.camera0_from_board[f] = perturb_left(
                &s.camera0_from_board[f],
                &Vector6::from_iterator(d.rows(o, 6).iter().cloned()),
            );
        }
        n
    }

    fn retract_one(&self, s: &State, index: usize, step: f64) -> State {
        let mut n = s.clone();
        let rel = self.rel_offset();
        if index < self.n_params[0] {
            n.params[0][index] += step;
        } else if index < rel {
            n.params[1][index - self.n_params[0]] += step;
        } else {
            let mut d = Vector6::zeros();
            let (target, k) = if index < rel + 6 {
                (None, index - rel)
            } else {
                let f = (index - rel - 6) / 6;
                (Some(f), index - self.frame_offset(f))
            };
            d[k] = step;
            match target {
                None => n.camera0_from_camera1 = perturb_left(&s.camera0_from_camera1, &d),
                Some(f) => n.camera0_from_board[f] = perturb_left(&s.camera0_from_board[f], &d),
            }
        }
        n
    }

    fn step(&self, index: usize) -> f64 {
        // fx, fy, cx, cy are pixels (~1e3); distortion and pose tangents ~1.
        let k = if index < self.n_params[0] {
            Some(index)
        } else {
            index.checked_sub(self.n_params[0])
        };
        match k {
            Some(k) if index < self.rel_offset() && k < 4 => 1e-4,
            _ => 1e-7,
        }
    }
}

/// Calibrate two cameras and their relative pose. `views[c][f]` is camera
/// `c`'s view of frame `f`; frames pair up by index (a frame one camera did
/// not see has all corners `None`).
pub fn stereo_calibrate(
    board: &Board,
    image_sizes: [[u32; 2]; 2],
    views: [&[ViewObservation]; 2],
    options: &CalibrationOptions,
) -> Result<StereoCalibration, StereoError> {
    if views[0].len() != views[1].len() {
        return Err(StereoError::Unpaired(views[0].len(), views[1].len()));
    }
    let mono0 = calibrate(board, image_sizes[0], views[0], options)
        .map_err(|source| StereoError::Mono { camera: 0, source })?;
    let mono1 = calibrate(board, image_sizes[1], views[1], options)
        .map_err(|source| StereoError::Mono { camera: 1, source })?;
    // Frames: those camera 0 used; the relative pose from frames both used.
    let mut frames = Vec::new();
    let mut rel = Vec::new();
    for f in 0..views[0].len() {
        if let Some(b0) = mono0.camera_from_board[f] {
            frames.push(f);
            if let Some(b1) = mono1.camera_from_board[f] {
                rel.push(b0 * b1.inverse());
            }
        }
    }
    const MIN_COMMON: usize = 3;
    if rel.len() < MIN_COMMON {
        return Err(StereoError::TooFewCommonFrames {
            need: MIN_COMMON,
            got: rel.len(),
        });
    }
    let start_rel = average_poses(&rel).expect("non-empty");
    let object = board.object_points();
    let mut obs = Vec::new();
    for (fi, &f) in frames.iter().enumerate() {
        for (cam, mono) in [&mono0, &mono1].iter().enumerate() {
            // Only the corners each mono calibration kept (its outliers stay out).
            for (ci, r) in mono.residuals[f].iter().enumerate() {
                if r.is_some() {
                    if let Some(px) = views[cam][f].corners[ci] {
                        obs.push((cam, fi, ci, px));
                    }
                }
            }
        }
    }
    let n_params = [
        mono0.camera.model.param_len(),
        mono1.camera.model.param_len(),
    ];
    let mut problem = Problem {
        model: [mono0.camera.model, mono1.camera.model],
        object,
        obs,
        sigma: [
            mono0.residual_sigma_px.max(1e-6),
            mono1.residual_sigma_px.max(1e-6),
        ],
        n_params,
        block_params: Vec::new(),
        frames: frames.len(),
    };
    let fixed: [Vec<bool>; 2] = [mono0.fixed.clone(), mono1.fixed.clone()];
    problem.block_params = problem
        .obs
        .iter()
        .map(|&(cam, frame, _, _)| {
            let mut p: Vec<usize> = if cam == 0 {
                (0..n_params[0]).filter(|&k| !fixed[0][k]).collect()
            } else {
                (0..n_params[1])
                    .filter(|&k| !fixed[1][k])
                    .map(|k| n_params[0] + k)
                    .collect()
            };
            if cam == 1 {
                p.extend(problem.rel_offset()..problem.rel_offset() + 6);
            }
            let fo = problem.frame_offset(frame);
            p.extend(fo..fo + 6);
            p
        })
        .collect();
    let state = State {
        params: [mono0.camera.params(), mono1.camera.params()],
        camera0_from_camera1: start_rel,
        camera0_from_board: frames
            .iter()
            .map(|&f| mono0.camera_from_board[f].expect("used"))
            .collect(),
    };
    // Fixed parameters get no information; pin them with a unit diagonal so
    // the information matrix stays invertible (their rows are otherwise empty).
    // The mono calibrations' loss carries over (in whitened units); outliers
    // they removed stay out.
    // lsq's residuals are whitened, so the pixel parameter is divided by
    // the larger sigma. A Cauchy loss becomes a Huber loss at the same scale
    // (as the module docs say), although lsq could now apply Cauchy itself:
    // switching would change every stereo result solved with --loss cauchy.
    let loss = match options.loss {
        RobustLoss::None => RobustLoss::None,
        RobustLoss::Huber { threshold_px }
        | RobustLoss::Cauchy {
            scale_px: threshold_px,
        } => RobustLoss::Huber {
            threshold_px: threshold_px / problem.sigma[0].max(problem.sigma[1]),
        },
    };
    let sol = lsq::solve(&problem, state, loss, 100).ok_or(StereoError::SolveFailed)?;
    let n = sol.information.nrows();
    let mut info = sol.information.clone();
    for i in 0..n {
        if info[(i, i)] == 0.0 {
            info[(i, i)] = 1.0;
        }
    }
    let dof = (sol.residual_count as f64 - n as f64).max(1.0);
    let chi2 = sol.sum_squares / dof;
    let cov = lsq::information_inverse(&info).map(|c| c * chi2);
    let o = problem.rel_offset();
    let cameras = [
        Camera::from_params(problem.model[0], &sol.state.params[0])
            .map_err(|_| StereoError::SolveFailed)?,
        Camera::from_params(problem.model[1], &sol.state.params[1])
            .map_err(|_| StereoError::SolveFailed)?,
    ];
    let x = sol.state.camera0_from_camera1;
    let (covariance, std_dev, baseline_std_m, camera_std_devs) = match &cov {
        Some(c) => {
            let c6 = Matrix6::from_fn(|i, j| c[(o + i, o + j)]);
            let sd = AxisStdDev::from_covariance(&c6, &x);
            let t = x.translation.vector;
            let u = t / t.norm();
            // Translation covariance in the parent frame: J = [-[t]x | I].
            let mut j = nalgebra::SMatrix::<f64, 3, 6>::zeros();
            j.fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&(-crate::so3::skew(&t)));
            j.fixed_view_mut::<3, 3>(0, 3)
                .copy_from(&nalgebra::Matrix3::identity());
            let ct = j * c6 * j.transpose();
            let b = (u.transpose() * ct * u)[(0, 0)].max(0.0).sqrt();
            let stds = |off: usize, len: usize, fx: &[bool]| -> Vec<f64> {
                (0..len)
                    .map(|k| {
                        if fx[k] {
                            0.0
                        } else {
                            c[(off + k, off + k)].max(0.0).sqrt()
                        }
                    })
                    .collect()
            };
            (
                Some(c6),
                sd,
                b,
                [
                    stds(0, n_params[0], &fixed[0]),
                    stds(n_params[0], n_params[1], &fixed[1]),
                ],
            )
        }
        None => (
            None,
            AxisStdDev::default(),
            f64::NAN,
            [vec![f64::NAN; n_params[0]], vec![f64::NAN; n_params[1]]],
        ),
    };
    let rms_px = {
        let mut sq = 0.0;
        let mut buf = Vec::new();
        for b in 0..problem.obs.len() {
            buf.clear();
            problem.residuals(&sol.state, b, &mut buf);
            let s = problem.sigma[problem.obs[b].0];
            sq += buf.iter().map(|r| (r * s).powi(2)).sum::<f64>();
        }
        (sq / problem.obs.len() as f64).sqrt()
    };
    let mut notes = vec![format!(
        "joint refinement of both cameras' intrinsics, the relative pose and {} board poses over {} frames seen together",
        frames.len(),
        rel.len()
    )];
    if !sol.converged {
        notes.push(format!("did not converge in {} iterations", sol.iterations));
    }
    Ok(StereoCalibration {
        cameras,
        camera_std_devs,
        extrinsic: Extrinsic {
            parent: "camera_0".into(),
            child: "camera_1".into(),
            method: Method::Stereo,
            parent_from_child: x,
            covariance,
            std_dev,
            notes,
        },
        baseline_m: x.translation.vector.norm(),
        baseline_std_m,
        rms_px,
        frames_used: frames.len(),
        mono: [mono0, mono1],
    })
}
