//! `solver`: intrinsics per camera, camera-to-camera and camera-to-base
//! from corners, robot poses, lift states, sequencer commands and registered
//! depth; acknowledges every message it journaled (lockstep replay) and
//! publishes one `CalibrationResult` per camera plus the session summary.
//! An output named `progress` (also `CalibrationResult`) carries each
//! camera's running calibration while views come in (for the sequencer's
//! `solver` input). A service.

use rigcal_camera_model::CameraModel;
use serde::{Deserialize, Serialize};

use super::{Findings, Kind, NodeView};
use crate::graph::GraphErrorKind;
use crate::model::PortType;

/// The `params` of a solver node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverParams {
    /// Camera model of every camera (as `rigcal calibrate --model`).
    pub model: CameraModel,
    /// Hold k3 at zero.
    pub fix_k3: bool,
    /// Solve a camera once it has this many accepted views (None: at the end
    /// of the recording only).
    pub target_views: Option<usize>,
    /// Views need at least this many corners to be accepted.
    pub min_corners: usize,
    /// The camera whose base extrinsic is estimated directly and against
    /// which the others' camera-to-camera poses are given; a `Frame` input
    /// (Depth16) is depth registered to it. Default: the first of
    /// `[[cameras]]`.
    pub reference: Option<String>,
    /// Hand-held calibration from a live camera: corners are used only when
    /// the view differs from every one already taken by more than this (ROS
    /// camera_calibration's sample distance over X, Y, size and skew; ROS
    /// uses 0.2). 0: every view.
    pub min_view_distance: f64,
    /// Solve once every camera's coverage guidance says "good enough"
    /// (besides `target_views` and the end of the recording).
    pub until_good_enough: bool,
    /// The guidance's "good enough": projection uncertainty at most this
    /// over 90% of the image, pixels.
    pub good_enough_px: f64,
    /// ... and at least this many views.
    pub min_views: usize,
}

impl Default for SolverParams {
    fn default() -> Self {
        Self {
            model: CameraModel::Brown5,
            fix_k3: false,
            target_views: None,
            min_corners: 6,
            reference: None,
            min_view_distance: 0.0,
            until_good_enough: false,
            good_enough_px: 0.3,
            min_views: 10,
        }
    }
}

impl Kind for SolverParams {
    const OUTPUTS: &'static [PortType] = &[PortType::CalibrationResult, PortType::Ack];

    fn input_types(_port: &str) -> Result<&'static [PortType], &'static str> {
        Ok(&[
            PortType::Corners,
            PortType::Pose,
            PortType::LiftState,
            PortType::Command,
            PortType::Frame,
        ])
    }

    fn check(&self, node: &NodeView<'_>, findings: &mut Findings) {
        let id = node.id;
        if !node.has_input(PortType::Corners) {
            findings.missing_port(node, "input", PortType::Corners);
        }
        if !node
            .outputs
            .iter()
            .any(|o| o.spec.ty == PortType::CalibrationResult && o.name != "progress")
        {
            findings.missing_port(node, "output", PortType::CalibrationResult);
        }
        if let Some(o) = node
            .outputs
            .iter()
            .find(|o| o.name == "progress" && o.spec.ty != PortType::CalibrationResult)
        {
            findings.bad_param(
                format!("{id}.outputs.progress"),
                o.line,
                format!(
                    "the `progress` output carries the running calibrations (CalibrationResult), not {}",
                    o.spec.ty
                ),
            );
        }
        let robot = node.inputs.iter().find(|p| {
            matches!(
                p.ty,
                PortType::Pose | PortType::LiftState | PortType::Command
            )
        });
        if let (Some(p), false) = (robot, node.has_scene) {
            findings.push(
                format!("{id}.{}", p.port),
                p.line,
                GraphErrorKind::BadScene {
                    message: format!(
                        "robot poses, lift states and commands are used with the rig geometry, and this pipeline has no [scene] ({} input)",
                        p.ty
                    ),
                },
            );
        }
        let frames: Vec<_> = node
            .inputs
            .iter()
            .filter(|p| p.ty == PortType::Frame)
            .collect();
        if let Some(second) = frames.get(1) {
            findings.bad_param(
                format!("{id}.{}", second.port),
                second.line,
                "a solver takes one Frame input (the depth registered to its reference camera)",
            );
        }
        if !(self.min_view_distance >= 0.0 && self.min_view_distance <= 4.0) {
            findings.bad_param(
                format!("{id}.params.min_view_distance"),
                node.line,
                "min_view_distance is a sum of four differences of measures in 0..1: 0 to 4",
            );
        }
        if !(self.good_enough_px > 0.0 && self.good_enough_px.is_finite()) {
            findings.bad_param(
                format!("{id}.params.good_enough_px"),
                node.line,
                "good_enough_px must be a positive number of pixels",
            );
        }
        if let Some(r) = &self.reference {
            if !node.cameras.contains(r) {
                findings.unknown_camera(node, format!("{id}.params.reference"), node.line, r);
            }
        }
    }
}
