//! `capture`: live V4L2 cameras. Each entry of `devices` is one video
//! device (`/dev/videoN`) published as one camera on the output named by
//! its `camera` (a registered depth device publishes on `depth`). The node
//! asks each device for `width`, `height`, `fourcc` and `fps`, takes what
//! the driver sets, and reports it. A service, live mode only, built only
//! as its own executable (`rigcal-capture`) so building `rigcal` never
//! compiles V4L2 code.
//!
//! `fake = true` replaces the devices by synthetic ones (a board rendered
//! once, cycled at `fps` in the device's fourcc): the capture path minus the
//! kernel, for benchmarks and for machines without cameras.

use serde::{Deserialize, Serialize};

use super::{Build, Findings, Kind, NodeView};
use crate::model::{Mode, PortType};

/// One video device of the capture node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaptureDevice {
    /// The device node, e.g. `/dev/video0` (ignored by `fake = true`).
    pub path: String,
    /// The camera id (one of `[[cameras]]` and the output's name), or
    /// `depth` for a registered depth stream.
    pub camera: String,
    /// Requested width, pixels (the driver may set another).
    pub width: u32,
    /// Requested height, pixels (the driver may set another).
    pub height: u32,
    /// Requested V4L2 fourcc: `YUYV`, `MJPG`, `GREY` (or `Y8`), `Z16`.
    pub fourcc: String,
    /// Requested frame rate, frames per second.
    #[serde(default = "thirty")]
    pub fps: u32,
    /// What YUYV and MJPEG frames are converted to: `rgb8` or `gray8`
    /// (GREY is always `gray8`, Z16 always `depth16`).
    #[serde(default = "rgb8")]
    pub format: String,
}

fn thirty() -> u32 {
    30
}
fn rgb8() -> String {
    "rgb8".into()
}

/// The fourccs the capture node converts.
pub const FOURCCS: &[&str] = &["YUYV", "MJPG", "GREY", "Y8", "Z16"];

/// The `params` of a capture node.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CaptureParams {
    /// The devices, one camera each.
    pub devices: Vec<CaptureDevice>,
    /// Synthetic devices instead of `/dev/video*` (see the module docs).
    pub fake: bool,
    /// Driver buffers per device (mmap streaming).
    pub buffers: u32,
    /// First delay before reopening a device that disappeared, ms; doubled
    /// on every failed attempt up to `reopen_max_ms`.
    pub reopen_initial_ms: u64,
    /// Longest delay between two reopen attempts, ms.
    pub reopen_max_ms: u64,
}

impl Default for CaptureParams {
    fn default() -> Self {
        Self {
            devices: Vec::new(),
            fake: false,
            buffers: 4,
            reopen_initial_ms: 100,
            reopen_max_ms: 5_000,
        }
    }
}

impl Kind for CaptureParams {
    const MODES: &'static [Mode] = &[Mode::Live];
    const BUILD: Build = Build::ExecOnly {
        package: "rigcal-capture",
    };
    const OUTPUTS: &'static [PortType] = &[PortType::Frame];

    fn input_types(_port: &str) -> Result<&'static [PortType], &'static str> {
        Err("has no inputs")
    }

    fn check(&self, node: &NodeView<'_>, findings: &mut Findings) {
        let p = |k: &str| format!("{}.params.{k}", node.id);
        if self.devices.is_empty() {
            findings.bad_param(p("devices"), node.line, "lists no device");
        }
        for d in &self.devices {
            if d.camera != crate::DEPTH_STREAM && !node.cameras.contains(&d.camera) {
                findings.unknown_camera(node, p("devices"), node.line, &d.camera);
            }
            if !FOURCCS.contains(&d.fourcc.as_str()) {
                findings.bad_param(
                    p("devices"),
                    node.line,
                    format!(
                        "camera `{}`: fourcc \"{}\": use one of {}",
                        d.camera,
                        d.fourcc,
                        FOURCCS.join(", ")
                    ),
                );
            }
            if d.width == 0 || d.height == 0 || d.fps == 0 {
                findings.bad_param(
                    p("devices"),
                    node.line,
                    format!("camera `{}`: width, height and fps must not be 0", d.camera),
                );
            }
            if d.format != "rgb8" && d.format != "gray8" {
                findings.bad_param(
                    p("devices"),
                    node.line,
                    format!(
                        "camera `{}`: format \"{}\": use \"rgb8\" or \"gray8\"",
                        d.camera, d.format
                    ),
                );
            }
            if !node.outputs.iter().any(|o| o.name == d.camera) {
                findings.missing_port(
                    node,
                    "output per device (named by its camera)",
                    PortType::Frame,
                );
            }
        }
        if self.buffers < 2
            || self.reopen_initial_ms == 0
            || self.reopen_max_ms < self.reopen_initial_ms
        {
            findings.bad_param(
                p("buffers"),
                node.line,
                "buffers must be >= 2 and 0 < reopen_initial_ms <= reopen_max_ms",
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::NodeKind;

    const PIPELINE: &str = r#"
[pipeline]
name = "robot"
mode = "live"
[board]
cols = 9
rows = 6
square_m = 0.03
[[cameras]]
id = "rgb"
[nodes.capture]
kind = "capture"
params = { devices = [{ path = "/dev/video0", camera = "rgb", width = 1280, height = 720, fourcc = "YUYV" }] }
outputs.rgb = { type = "Frame", max_bytes = 2764800, queue_depth = 2, subscribers = 1 }
[nodes.detector]
kind = "detector"
inputs = { rgb = "capture/rgb" }
outputs.corners = { type = "Corners", queue_depth = 8, subscribers = 1 }
[nodes.recorder]
kind = "recorder"
inputs = { corners = "detector/corners" }
"#;

    fn errors(text: &str) -> Vec<String> {
        match crate::parse(text, std::path::Path::new("robot.toml")) {
            Ok(_) => Vec::new(),
            Err(e) => vec![e.to_string()],
        }
    }

    #[test]
    fn a_capture_pipeline_checks_and_bad_devices_are_named() {
        assert_eq!(errors(PIPELINE), Vec::<String>::new());
        assert!(matches!(
            NodeKind::Capture.build(),
            super::Build::ExecOnly {
                package: "rigcal-capture"
            }
        ));
        let bad = PIPELINE.replace("\"YUYV\"", "\"NV12\"");
        let e = errors(&bad).join("\n");
        assert!(e.contains("fourcc \"NV12\""), "{e}");
        let bad = PIPELINE.replace("camera = \"rgb\"", "camera = \"ir\"");
        let e = errors(&bad).join("\n");
        assert!(
            e.contains("capture.params.devices: camera `ir` is not in [[cameras]] (rgb)"),
            "{e}"
        );
        let replay = PIPELINE.replace("mode = \"live\"", "mode = \"replay\"");
        let e = errors(&replay).join("\n");
        assert!(
            e.contains("capture: a capture node cannot run in replay mode"),
            "capture is live only: {e}"
        );
    }
}
