//! The camera models rigcal calibrates, by name.
//!
//! Contract: [`CameraModel`] is the one list of model names in the
//! workspace. `pipeline.toml` (`model = "kb4"`), `rigcal calibrate --model`,
//! `calibration.json`'s `model` and the math crate's projection code all use
//! this type, so a name accepted in one place is accepted everywhere, and a
//! new model is added here once.
//!
//! Key design decision: this crate holds names and parameter layouts only,
//! no math, so the pipeline crate (linked by every node, which must not link
//! solver code) can type its `model` parameter without depending on
//! `rigcal-math`.
//!
//! ```
//! use rigcal_camera_model::CameraModel;
//! let m: CameraModel = "kb4".parse().unwrap();
//! assert_eq!(m, CameraModel::KannalaBrandt4);
//! assert_eq!(m.ros_distortion_model(), "equidistant");
//! assert!("brown6".parse::<CameraModel>().unwrap_err().contains("brown5, brown8 or kb4"));
//! ```

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// Which distortion model a camera uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub enum CameraModel {
    /// Brown-Conrady, OpenCV's default 5 coefficients `k1 k2 p1 p2 k3`.
    #[default]
    #[serde(rename = "brown5")]
    Brown5,
    /// OpenCV's rational model, `k1 k2 p1 p2 k3 k4 k5 k6`.
    #[serde(rename = "brown8")]
    Brown8,
    /// Kannala-Brandt (OpenCV fisheye), `k1 k2 k3 k4`.
    #[serde(rename = "kb4")]
    KannalaBrandt4,
}

impl CameraModel {
    /// Every model, in the order messages list them.
    pub const ALL: [CameraModel; 3] = [Self::Brown5, Self::Brown8, Self::KannalaBrandt4];

    /// The name used in pipeline.toml, on the command line and in result files.
    pub fn name(self) -> &'static str {
        match self {
            CameraModel::Brown5 => "brown5",
            CameraModel::Brown8 => "brown8",
            CameraModel::KannalaBrandt4 => "kb4",
        }
    }

    /// The model of a name, `None` for an unknown one.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.name() == name)
    }

    /// "brown5, brown8 or kb4", for messages.
    pub fn names_listed() -> String {
        let names: Vec<&str> = Self::ALL.iter().map(|m| m.name()).collect();
        match names.split_last() {
            Some((last, rest)) if !rest.is_empty() => format!("{} or {last}", rest.join(", ")),
            _ => names.join(""),
        }
    }

    /// Number of distortion coefficients.
    pub fn distortion_len(self) -> usize {
        match self {
            CameraModel::Brown5 => 5,
            CameraModel::Brown8 => 8,
            CameraModel::KannalaBrandt4 => 4,
        }
    }

    /// Number of parameters: 4 intrinsics + distortion.
    pub fn param_len(self) -> usize {
        4 + self.distortion_len()
    }

    /// Parameter names in parameter-vector order (`fx`, `fy`, `cx`, `cy`, `k1`, ...).
    pub fn param_names(self) -> &'static [&'static str] {
        match self {
            CameraModel::Brown5 => &["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"],
            CameraModel::Brown8 => &[
                "fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6",
            ],
            CameraModel::KannalaBrandt4 => &["fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4"],
        }
    }

    /// Index of a named parameter in the parameter vector.
    pub fn param_index(self, name: &str) -> Option<usize> {
        self.param_names().iter().position(|n| *n == name)
    }

    /// Whether the model has tangential terms `p1 p2` (at indices 6, 7).
    pub fn has_tangential(self) -> bool {
        matches!(self, CameraModel::Brown5 | CameraModel::Brown8)
    }

    /// The ROS `sensor_msgs/CameraInfo` `distortion_model` of this model.
    pub fn ros_distortion_model(self) -> &'static str {
        match self {
            CameraModel::Brown5 => "plumb_bob",
            CameraModel::Brown8 => "rational_polynomial",
            CameraModel::KannalaBrandt4 => "equidistant",
        }
    }
}

impl fmt::Display for CameraModel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for CameraModel {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        Self::from_name(s)
            .ok_or_else(|| format!("unknown camera model {s:?}: use {}", Self::names_listed()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn serde_names_are_the_names() {
        #[derive(Deserialize, Serialize)]
        struct Doc {
            model: CameraModel,
        }
        for m in CameraModel::ALL {
            let text = format!("model = {:?}\n", m.name());
            let doc: Doc = toml::from_str(&text).unwrap();
            assert_eq!(doc.model, m);
            assert_eq!(toml::to_string(&doc).unwrap(), text);
            assert_eq!(m.name().parse::<CameraModel>(), Ok(m));
            assert_eq!(m.param_names().len(), m.param_len());
        }
        let err = toml::from_str::<Doc>("model = \"brown6\"").err().unwrap();
        assert!(err.to_string().contains("brown5"), "{err}");
    }
}
