//! `sim-camera`: simulated cameras for `mode = "sim"`. On every capture
//! request it renders the board from the robot's true pose (the sim
//! robot's `truth` output) and the lift's true height (asked of the
//! simulated rig over HTTP) through the true intrinsics and mount, and
//! publishes one `Frame` per camera on the ports the capture node will use
//! (plus registered depth of the first camera on a `depth` port, and with
//! `corner_noise_px` every camera's noisy true corners on a `corners`
//! port). On the procedure's finish it ends its streams and writes
//! `truth.json`.

use serde::{Deserialize, Serialize};

use super::{Findings, Kind, NodeView};
use crate::model::{Mode, PortType};
use crate::scene::PoseConfig;

/// One simulated camera's truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimCameraUnit {
    /// The camera id (one of `[[cameras]]`, and the name of its output).
    pub id: String,
    /// Lens model name (`brown5`, `brown8`, `kb4`).
    #[serde(default = "brown5")]
    pub model: String,
    /// fx, fy, cx, cy, pixels.
    pub intrinsics: [f64; 4],
    /// Distortion coefficients of `model`.
    #[serde(default)]
    pub distortion: Vec<f64>,
    /// `[width, height]`, pixels.
    pub image_size: [u32; 2],
    /// `rgb8` or `gray8`.
    #[serde(default = "rgb8")]
    pub format: String,
    /// This camera in the first camera's frame (identity for the first).
    #[serde(default)]
    pub first_from_this: Option<PoseConfig>,
}

fn brown5() -> String {
    "brown5".into()
}
fn rgb8() -> String {
    "rgb8".into()
}

/// The `params` of a sim-camera node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimCameraParams {
    /// The cameras; default: the first `[[cameras]]` id as an RGB camera
    /// like the synthetic sessions' (1280x720, f = 900 px).
    pub units: Vec<SimCameraUnit>,
    /// The first camera's true mount on the base (optical frame).
    pub mount: Option<PoseConfig>,
    /// Base URL of the simulated rig (its `/sim/truth` gives the board's
    /// true height).
    pub rig_url: String,
    /// Optical blur of the renders, pixels (Gaussian sigma).
    pub blur_sigma: f64,
    /// Sensor noise of the renders, grey levels (1 sigma).
    pub noise_sigma: f64,
    /// Relative depth noise of the `depth` output (1 sigma, e.g. 0.01).
    pub depth_noise: f64,
    /// Capture requests (counted from 1) rendered out of focus, to test
    /// the sequencer's sharpness check.
    pub blurred_captures: Vec<u32>,
    /// Seed of the render noise.
    pub seed: u64,
    /// With a `corners` output: every camera's true corners plus Gaussian
    /// noise of this many pixels (1 sigma) are published there with each
    /// capture (a corner-level simulation, no detector needed); corners
    /// outside the image are left out, so a board half out of view is a
    /// partial, labelled one.
    pub corner_noise_px: Option<f64>,
}

impl Default for SimCameraParams {
    fn default() -> Self {
        Self {
            units: Vec::new(),
            mount: None,
            rig_url: "http://127.0.0.1:18080".into(),
            blur_sigma: 0.8,
            noise_sigma: 2.0,
            depth_noise: 0.01,
            blurred_captures: Vec::new(),
            seed: 1,
            corner_noise_px: None,
        }
    }
}

impl Kind for SimCameraParams {
    const MODES: &'static [Mode] = &[Mode::Sim];
    const OUTPUTS: &'static [PortType] = &[PortType::Frame, PortType::Corners];

    fn input_types(port: &str) -> Result<&'static [PortType], &'static str> {
        match port {
            "commands" => Ok(&[PortType::Command]),
            "truth" => Ok(&[PortType::Pose]),
            _ => Err("accepts `commands` (Command) and `truth` (Pose) inputs"),
        }
    }

    fn reaches(&self) -> Vec<(String, u16)> {
        crate::kinds::lift::parse_base_url(&self.rig_url)
            .into_iter()
            .collect()
    }

    fn check(&self, node: &NodeView<'_>, findings: &mut Findings) {
        let p = |k: &str| format!("{}.params.{k}", node.id);
        for u in &self.units {
            if !node.cameras.contains(&u.id) {
                findings.unknown_camera(node, p("units"), node.line, &u.id);
            }
            if !u.intrinsics.iter().all(|v| v.is_finite())
                || u.intrinsics[0] <= 0.0
                || u.intrinsics[1] <= 0.0
            {
                findings.bad_param(
                    p("units"),
                    node.line,
                    format!(
                        "camera `{}`: intrinsics must be finite with positive focal lengths",
                        u.id
                    ),
                );
            }
            if u.image_size[0] == 0 || u.image_size[1] == 0 {
                findings.bad_param(
                    p("units"),
                    node.line,
                    format!("camera `{}`: image_size must not be zero", u.id),
                );
            }
            if u.format != "rgb8" && u.format != "gray8" {
                findings.bad_param(
                    p("units"),
                    node.line,
                    format!(
                        "camera `{}`: format \"{}\": use \"rgb8\" or \"gray8\"",
                        u.id, u.format
                    ),
                );
            }
            if u.model.parse::<crate::CameraModel>().is_err() {
                findings.bad_param(
                    p("units"),
                    node.line,
                    format!("camera `{}`: unknown model \"{}\"", u.id, u.model),
                );
            }
        }
        if !(self.blur_sigma.is_finite() && self.blur_sigma >= 0.0)
            || !(self.noise_sigma.is_finite() && self.noise_sigma >= 0.0)
            || !(self.depth_noise.is_finite() && self.depth_noise >= 0.0)
        {
            findings.bad_param(
                p("blur_sigma"),
                node.line,
                "blur_sigma, noise_sigma and depth_noise must be >= 0",
            );
        }
        let corners_out = node.outputs.iter().find(|o| o.spec.ty == PortType::Corners);
        match (corners_out, self.corner_noise_px) {
            (Some(o), None) => findings.bad_param(
                p("corner_noise_px"),
                o.line,
                "a Corners output needs corner_noise_px (the noise of the true corners it publishes)",
            ),
            (Some(o), Some(_)) if o.name != "corners" => findings.bad_param(
                format!("{}.outputs.{}", node.id, o.name),
                o.line,
                "the simulated corners go on an output named `corners`",
            ),
            (_, Some(s)) if !(s.is_finite() && s >= 0.0) => {
                findings.bad_param(p("corner_noise_px"), node.line, "must be >= 0 pixels")
            }
            _ => {}
        }
        if !(self.rig_url.starts_with("http://")) {
            findings.bad_param(
                p("rig_url"),
                node.line,
                format!("\"{}\" is not an http:// URL", self.rig_url),
            );
        }
        for port in ["commands", "truth"] {
            if !node.inputs.iter().any(|i| i.port == port) {
                findings.missing_port(
                    node,
                    if port == "commands" {
                        "`commands` input"
                    } else {
                        "`truth` input (the sim robot's)"
                    },
                    if port == "commands" {
                        PortType::Command
                    } else {
                        PortType::Pose
                    },
                );
            }
        }
        for o in node.outputs {
            if o.name != crate::DEPTH_STREAM
                && o.spec.ty == PortType::Frame
                && !node.cameras.contains(&o.name)
            {
                findings.unknown_camera(node, format!("{}.{}", node.id, o.name), o.line, &o.name);
            }
        }
        if node.outputs.is_empty() {
            findings.missing_port(node, "output per camera", PortType::Frame);
        }
    }
}
