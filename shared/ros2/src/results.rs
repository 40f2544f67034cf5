//! A calibration result as ROS 2 messages: one `sensor_msgs/msg/CameraInfo`
//! per camera and the transforms for `/tf_static`.
//!
//! Contract: a camera's CameraInfo goes on `/rigcal/<camera>/camera_info`
//! with `header.frame_id` = `camera_<id>` (the frame the transforms name).
//! The transforms are the result's extrinsics, one per (parent, child)
//! pair: the best estimate the files list for it, by [`METHOD_PREFERENCE`]
//! (`fused`, then `se3`, `stereo`, `hand_eye`, `paper`, then any other, in
//! file order among equals), `parent_from_child` as `tf2` reads it; rigcal's `base` frame is renamed to `base_frame`
//! (`base_link` by default). [`from_document`] reads one
//! `CalibrationResult` document (a calibration.json), [`from_result_dir`] a
//! finished result directory via `rigcal_export::read_result` plus each
//! camera's own calibration.json for its base extrinsics.

use std::path::Path;

use rigcal_recording::CameraInfo;
use rigcal_report::calibration::CalibrationFile;

use crate::messages::Transform;

/// The ROS 2 messages of a result.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ResultMessages {
    /// `(camera id, CameraInfo)` per camera.
    pub cameras: Vec<(String, CameraInfo)>,
    /// The static transforms.
    pub transforms: Vec<Transform>,
}

impl ResultMessages {
    /// Adds a transform unless its (parent, child) pair is already there.
    pub fn add_transform(&mut self, t: Transform) {
        if !self
            .transforms
            .iter()
            .any(|o| o.parent == t.parent && o.child == t.child)
        {
            self.transforms.push(t);
        }
    }

    /// Adds or replaces a camera's CameraInfo.
    pub fn set_camera(&mut self, id: String, info: CameraInfo) {
        match self.cameras.iter_mut().find(|(c, _)| *c == id) {
            Some(slot) => slot.1 = info,
            None => self.cameras.push((id, info)),
        }
    }
}

/// A result that could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ResultError {
    /// A document that is not a calibration.json.
    #[error("result of camera `{camera}` is not a calibration.json: {why}")]
    Document {
        /// The camera the header names.
        camera: String,
        /// serde's words.
        why: String,
    },
    /// A result directory rigcal_export could not read.
    #[error(transparent)]
    Export(#[from] rigcal_export::ExportError),
}

/// The topic of a camera's CameraInfo.
pub fn camera_info_topic(camera: &str) -> String {
    format!("/rigcal/{camera}/camera_info")
}

fn frame(name: &str, base_frame: &str) -> String {
    if name == "base" {
        base_frame.to_string()
    } else {
        name.to_string()
    }
}

/// The methods in the order `/tf_static` prefers them for one (parent,
/// child) pair: the robot's transform tree should carry the most accurate
/// estimate, never the paper's fixed-rotation one when a full solve exists.
pub const METHOD_PREFERENCE: [&str; 5] = ["fused", "se3", "stereo", "hand_eye", "paper"];

/// Where `method` stands in [`METHOD_PREFERENCE`] (unknown methods last).
pub fn method_rank(method: &str) -> usize {
    METHOD_PREFERENCE
        .iter()
        .position(|m| *m == method)
        .unwrap_or(METHOD_PREFERENCE.len())
}

fn add_entries(
    out: &mut ResultMessages,
    entries: &[rigcal_report::extrinsics::ExtrinsicEntry],
    base_frame: &str,
) {
    let mut ranked: Vec<_> = entries.iter().collect();
    // Stable: among entries of one rank, the files' order.
    ranked.sort_by_key(|e| method_rank(&e.method));
    for e in ranked {
        out.add_transform(Transform::from_matrix(
            &frame(&e.parent, base_frame),
            &frame(&e.child, base_frame),
            &e.matrix,
        ));
    }
}

/// One camera's result document (the `CalibrationResult` payload): its
/// CameraInfo and its extrinsic entries, added to `out`.
pub fn from_document(
    out: &mut ResultMessages,
    camera: &str,
    seq: u64,
    stamp_ns: u64,
    document: &[u8],
    base_frame: &str,
) -> Result<(), ResultError> {
    let file: CalibrationFile =
        serde_json::from_slice(document).map_err(|e| ResultError::Document {
            camera: camera.to_string(),
            why: e.to_string(),
        })?;
    let id = file.camera.clone().unwrap_or_else(|| camera.to_string());
    let info = CameraInfo {
        camera: format!("camera_{id}"),
        seq,
        stamp_ns,
        image_size: file.image_size,
        model: file.model.clone(),
        camera_matrix: file.camera_matrix,
        distortion: file.distortion.clone(),
    };
    out.set_camera(id, info);
    add_entries(out, &file.extrinsics, base_frame);
    Ok(())
}

/// A finished result directory (`rigcal run`'s out dir): every camera's
/// CameraInfo, its base extrinsics and the camera pairs, stamped `stamp_ns`.
pub fn from_result_dir(
    dir: &Path,
    stamp_ns: u64,
    base_frame: &str,
) -> Result<ResultMessages, ResultError> {
    let (set, _format) = rigcal_export::read_result(dir)?;
    let mut out = ResultMessages::default();
    for (i, cam) in set.cameras.iter().enumerate() {
        let info = CameraInfo {
            camera: cam.frame(),
            seq: i as u64 + 1,
            stamp_ns,
            image_size: cam.image_size,
            model: cam.camera.model.name().to_string(),
            camera_matrix: cam.camera_matrix(),
            distortion: cam.camera.distortion_coefficients().to_vec(),
        };
        out.set_camera(cam.id.clone(), info);
        for path in [
            dir.join(&cam.id).join("calibration.json"),
            dir.join("calibration.json"),
        ] {
            let Ok(text) = std::fs::read(&path) else {
                continue;
            };
            if let Ok(file) = serde_json::from_slice::<CalibrationFile>(&text) {
                if file.camera.as_deref().is_none_or(|c| c == cam.id) {
                    add_entries(&mut out, &file.extrinsics, base_frame);
                }
            }
            break;
        }
    }
    for pair in &set.pairs {
        out.add_transform(Transform::from_matrix(
            &format!("camera_{}", pair.left),
            &format!("camera_{}", pair.right),
            &pair.left_from_right,
        ));
    }
    Ok(out)
}

/// The `summary` document (`FLAG_SUMMARY`): its `extrinsics` (the camera
/// pairs) added to `out`.
pub fn from_summary(
    out: &mut ResultMessages,
    document: &[u8],
    base_frame: &str,
) -> Result<(), ResultError> {
    #[derive(serde::Deserialize)]
    struct Summary {
        #[serde(default)]
        extrinsics: Vec<rigcal_report::extrinsics::ExtrinsicEntry>,
    }
    let s: Summary = serde_json::from_slice(document).map_err(|e| ResultError::Document {
        camera: "summary".into(),
        why: e.to_string(),
    })?;
    add_entries(out, &s.extrinsics, base_frame);
    Ok(())
}

/// Publishes a result's messages, latched: one CameraInfo publisher per
/// camera, one `/tf_static` publisher whose single (latched) message holds
/// every transform, as `tf2`'s static broadcaster does.
pub struct ResultPublisher<'a> {
    node: &'a crate::Ros2Node,
    cameras: Vec<(String, crate::Ros2Publisher)>,
    tf: crate::Ros2Publisher,
}

/// Latched, depth 1: what `/tf_static` and a result's CameraInfo use.
pub const LATCHED: crate::names::Qos = crate::names::Qos {
    depth: 1,
    transient_local: true,
};

impl<'a> ResultPublisher<'a> {
    /// Declares `/tf_static` on `node`.
    pub fn new(node: &'a crate::Ros2Node) -> Result<Self, crate::Ros2Error> {
        Ok(Self {
            node,
            cameras: Vec::new(),
            tf: node.publisher("/tf_static", "tf2_msgs/msg/TFMessage", LATCHED)?,
        })
    }

    /// Publishes (again) every camera's CameraInfo and the transforms.
    pub fn publish(&mut self, m: &ResultMessages, stamp_ns: u64) -> Result<(), crate::Ros2Error> {
        for (id, info) in &m.cameras {
            if !self.cameras.iter().any(|(c, _)| c == id) {
                let p = self.node.publisher(
                    &camera_info_topic(id),
                    "sensor_msgs/msg/CameraInfo",
                    LATCHED,
                )?;
                self.cameras.push((id.clone(), p));
            }
            let (_, p) = self
                .cameras
                .iter()
                .find(|(c, _)| c == id)
                .expect("declared above");
            p.put(crate::messages::camera_info_cdr(info))?;
        }
        if !m.transforms.is_empty() {
            self.tf
                .put(crate::messages::encode_tf_message(stamp_ns, &m.transforms))?;
        }
        Ok(())
    }
}
