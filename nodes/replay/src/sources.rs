//! What there is to send: where a `source` path leads (a folder of images,
//! a session folder, an MCAP recording), the image files of each camera in
//! a folder, and a folder's poses file.
//!
//! Contract: nothing here orders messages or touches shared memory; a
//! source is only located and read, and every failure names the file (and
//! the line, in a poses file). Key design decision: a poses file is parsed
//! and checked completely up front ([`read_poses_file`]), so a bad value is
//! refused before anything is sent rather than in the middle of a run.
//!
//! ```
//! use rigcal_replay::wildcard_match;
//! assert!(wildcard_match("left*.jpg", "left01.jpg"));
//! assert!(!wildcard_match("left*.jpg", "right01.jpg"));
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rigcal_messages::{Pose, PoseFrame, WireType};

use crate::ReplayError;

/// Where a `source` path leads.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Source {
    /// A plain folder of images (with a file-name pattern per camera).
    Folder(PathBuf),
    /// An MCAP recording: the file itself, or a session folder's
    /// `session.mcap`.
    Recording(PathBuf),
}

impl Source {
    /// Locates `path`: a folder holding a session recording is that
    /// recording, any other folder is a folder of images, and a file must
    /// end in `.mcap`. The recording is not opened here.
    pub(crate) fn locate(path: &Path) -> Result<Self, ReplayError> {
        if !path.exists() {
            return Err(ReplayError::MissingSource {
                path: path.to_path_buf(),
            });
        }
        let session = rigcal_recording::session_recording(path);
        if path.is_dir() && session.is_none() {
            return Ok(Self::Folder(path.to_path_buf()));
        }
        let file = session.as_deref().unwrap_or(path);
        if file.extension().is_some_and(|e| e == "mcap") {
            return Ok(Self::Recording(file.to_path_buf()));
        }
        Err(ReplayError::UnknownSource {
            path: file.to_path_buf(),
        })
    }
}

/// `*` matches any run of characters; everything else literally.
pub fn wildcard_match(pattern: &str, name: &str) -> bool {
    fn m(p: &[u8], n: &[u8]) -> bool {
        match (p.first(), n.first()) {
            (None, None) => true,
            (Some(b'*'), _) => m(&p[1..], n) || (!n.is_empty() && m(p, &n[1..])),
            (Some(a), Some(b)) if a == b => m(&p[1..], &n[1..]),
            _ => false,
        }
    }
    m(pattern.as_bytes(), name.as_bytes())
}

/// The image files of each camera in `folder`: `(camera, files)` in the
/// order of `cameras`, each camera's files those whose name matches its
/// pattern ([`wildcard_match`]), in name order. A camera whose pattern
/// matches no file is an error.
pub(crate) fn folder_images(
    folder: &Path,
    cameras: &BTreeMap<String, String>,
) -> Result<Vec<(String, Vec<PathBuf>)>, ReplayError> {
    let mut names: Vec<String> = std::fs::read_dir(folder)
        .map_err(|source| ReplayError::Folder {
            path: folder.to_path_buf(),
            source,
        })?
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_file())
        .filter_map(|e| e.file_name().into_string().ok())
        .collect();
    names.sort();
    let mut per_camera = Vec::new();
    for (camera, pattern) in cameras {
        let files: Vec<PathBuf> = names
            .iter()
            .filter(|n| wildcard_match(pattern, n))
            .map(|n| folder.join(n))
            .collect();
        if files.is_empty() {
            return Err(ReplayError::NoImages {
                camera: camera.clone(),
                folder: folder.to_path_buf(),
                pattern: pattern.clone(),
            });
        }
        per_camera.push((camera.clone(), files));
    }
    Ok(per_camera)
}

/// One line of a poses file: a robot base pose as the `Pose` message has
/// it.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct PoseLine {
    /// `map` (localization) or `odom` (wheel odometry).
    frame: String,
    #[serde(default)]
    seq: Option<u64>,
    stamp_ns: u64,
    position: [f64; 3],
    orientation_xyzw: [f64; 4],
    #[serde(default)]
    covariance: Option<Vec<f64>>,
}

/// Reads a poses file: JSON lines of `{"frame": "map" | "odom", "seq"?,
/// "stamp_ns", "position": [x, y, z], "orientation_xyzw": [x, y, z, w],
/// "covariance"?: 36 values}`, blank lines and `#` comments allowed, sorted
/// by stamp. `seq` defaults to the line's index among poses of its frame.
/// Errors name the file and line; non-finite values are refused here
/// rather than sent.
pub fn read_poses_file(path: &Path) -> Result<Vec<Pose>, ReplayError> {
    let err = |message: String| ReplayError::Poses {
        path: path.to_path_buf(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
    let mut poses = Vec::new();
    let mut counts = [0u64; 2];
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let at = |m: String| err(format!("line {}: {m}", i + 1));
        let l: PoseLine = serde_json::from_str(line).map_err(|e| at(e.to_string()))?;
        let frame = match l.frame.as_str() {
            "map" => PoseFrame::Map,
            "odom" => PoseFrame::Odom,
            other => {
                return Err(at(format!(
                    "frame {other:?} is neither \"map\" nor \"odom\""
                )))
            }
        };
        let mut covariance = [0.0; 36];
        if let Some(c) = &l.covariance {
            if c.len() != 36 {
                return Err(at(format!("covariance has {} values, not 36", c.len())));
            }
            covariance.copy_from_slice(c);
        }
        if !l
            .position
            .iter()
            .chain(&l.orientation_xyzw)
            .chain(&covariance)
            .all(|v| v.is_finite())
        {
            return Err(at("a value is not finite".into()));
        }
        let n = &mut counts[(frame == PoseFrame::Odom) as usize];
        let seq = l.seq.unwrap_or(*n);
        *n += 1;
        poses.push(Pose {
            version: Pose::VERSION,
            frame: frame.code(),
            seq,
            stamp_ns: l.stamp_ns,
            position: l.position,
            orientation_xyzw: l.orientation_xyzw,
            covariance,
        });
    }
    poses.sort_by_key(|p| p.stamp_ns);
    Ok(poses)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wildcards() {
        assert!(wildcard_match("left*.jpg", "left01.jpg"));
        assert!(!wildcard_match("left*.jpg", "right01.jpg"));
        assert!(wildcard_match("*", ""));
        assert!(!wildcard_match("a*b", "ac"));
    }

    #[test]
    fn sources_are_located_by_what_the_path_is() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("nothing");
        let e = Source::locate(&missing).unwrap_err().to_string();
        assert!(e.contains("does not exist") && e.contains("nothing"), "{e}");
        assert_eq!(
            Source::locate(dir.path()).unwrap(),
            Source::Folder(dir.path().into())
        );
        let text = dir.path().join("notes.txt");
        std::fs::write(&text, b"x").unwrap();
        let e = Source::locate(&text).unwrap_err().to_string();
        assert!(e.contains("neither a folder of images nor"), "{e}");
        let mcap = dir.path().join("r.mcap");
        std::fs::write(&mcap, b"x").unwrap();
        assert_eq!(
            Source::locate(&mcap).unwrap(),
            Source::Recording(mcap.clone())
        );
        let session = dir.path().join("session");
        std::fs::create_dir(&session).unwrap();
        std::fs::write(session.join("session.mcap"), b"x").unwrap();
        assert_eq!(
            Source::locate(&session).unwrap(),
            Source::Recording(session.join("session.mcap"))
        );
    }

    #[test]
    fn bad_poses_lines_are_named_and_seq_counts_per_frame() {
        let dir = tempfile::tempdir().unwrap();
        let poses = dir.path().join("poses.jsonl");
        let pose = |frame: &str, stamp: u64| {
            format!("{{\"frame\": \"{frame}\", \"stamp_ns\": {stamp}, \"position\": [1, 2, 0], \"orientation_xyzw\": [0, 0, 0, 1]}}\n")
        };
        std::fs::write(
            &poses,
            format!(
                "# comment\n\n{}{}{}",
                pose("map", 20),
                pose("odom", 10),
                pose("map", 5)
            ),
        )
        .unwrap();
        let got: Vec<(u32, u64, u64)> = read_poses_file(&poses)
            .unwrap()
            .iter()
            .map(|p| (p.frame, p.seq, p.stamp_ns))
            .collect();
        let (map, odom) = (PoseFrame::Map.code(), PoseFrame::Odom.code());
        assert_eq!(got, [(map, 1, 5), (odom, 0, 10), (map, 0, 20)]);

        std::fs::write(&poses, format!("{}{}", pose("map", 0), pose("base", 0))).unwrap();
        let e = read_poses_file(&poses).unwrap_err().to_string();
        assert!(
            e.contains("poses.jsonl") && e.contains("line 2") && e.contains("base"),
            "{e}"
        );
        std::fs::write(&poses, "{\"frame\": \"map\", \"stamp_ns\": 0}\n").unwrap();
        let e = read_poses_file(&poses).unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("position"), "{e}");
        std::fs::write(
            &poses,
            "{\"frame\": \"map\", \"stamp_ns\": 0, \"position\": [1, 2, 0], \"orientation_xyzw\": [0, 0, 0, 1], \"covariance\": [1]}\n",
        )
        .unwrap();
        let e = read_poses_file(&poses).unwrap_err().to_string();
        assert!(e.contains("covariance has 1 values"), "{e}");
    }
}
