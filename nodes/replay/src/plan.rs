//! The ordered plan of what replay sends: every message of the source,
//! then one end-of-stream marker per configured camera.
//!
//! Contract: the order is a pure function of the source, the same on every
//! run; the publishing loop only walks it. Key design decision: a folder's
//! plan is computed up front (it is small: file names and poses), while a
//! recording's is streamed from its file as it is sent, so a recording
//! never has to fit in memory and is read once; its end markers are made
//! once the stream is exhausted, from what it held.
//!
//! ```no_run
//! # fn main() -> Result<(), rigcal_replay::ReplayError> {
//! let params = rigcal_pipeline::ReplayParams {
//!     source: "data/opencv-stereo-640x480/stereo.mcap".into(),
//!     ..Default::default()
//! };
//! let plan = rigcal_replay::plan(&params, &["left".into(), "right".into()])?;
//! for item in plan.items()? {
//!     println!("{} ns", item?.stamp_ns());
//! }
//! # Ok(()) }
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rigcal_pipeline::ReplayParams;
use rigcal_recording::TopicMap;

use crate::sources::{folder_images, read_poses_file, Source};
use crate::{ReplayError, ReplayItem};

/// One message to publish, in order. Frames of a folder are decoded lazily.
#[derive(Debug, Clone)]
pub enum Planned {
    /// An image file of `camera`, to decode and send as frame `seq`.
    ImageFile {
        /// The camera id, as configured for the folder.
        camera: String,
        /// The frame's sequence number: the file's index among the
        /// camera's files.
        seq: u64,
        /// The frame's stamp, ns: `seq` times `frame_interval_ms`.
        stamp_ns: u64,
        /// The image file.
        path: PathBuf,
    },
    /// A message read from a recording.
    Item(ReplayItem),
    /// The end of `camera`'s stream.
    EndOfStream {
        /// The camera whose stream ends.
        camera: String,
        /// One past the camera's last frame sequence number (0 for a
        /// camera that sent nothing).
        seq: u64,
        /// The stamp of the camera's last frame, ns, or the end of the
        /// recording for a camera that sent nothing.
        stamp_ns: u64,
    },
}

impl Planned {
    /// The message's stamp, ns (what recorded pacing paces by).
    pub fn stamp_ns(&self) -> u64 {
        match self {
            Self::ImageFile { stamp_ns, .. } | Self::EndOfStream { stamp_ns, .. } => *stamp_ns,
            Self::Item(i) => i.stamp_ns(),
        }
    }
}

/// The messages a folder source yields: cameras interleaved by index (left
/// 0, right 0, left 1, ...), then one end-of-stream per camera.
pub fn plan_folder(folder: &Path, params: &ReplayParams) -> Result<Vec<Planned>, ReplayError> {
    let per_camera = folder_images(folder, &params.cameras)?;
    let step = params.frame_interval_ms * 1_000_000;
    let longest = per_camera.iter().map(|(_, f)| f.len()).max().unwrap_or(0);
    let mut plan = Vec::new();
    for i in 0..longest {
        for (camera, files) in &per_camera {
            if let Some(path) = files.get(i) {
                plan.push(Planned::ImageFile {
                    camera: camera.clone(),
                    seq: i as u64,
                    stamp_ns: i as u64 * step,
                    path: path.clone(),
                });
            }
        }
    }
    if let Some(path) = &params.poses {
        // Poses go out in stamp order among the images; at one stamp the
        // pose first (a view belongs to the pose at or before it).
        let poses = read_poses_file(path)?;
        let mut merged = Vec::with_capacity(plan.len() + poses.len());
        let mut poses = poses.into_iter().peekable();
        for item in plan {
            while let Some(p) = poses.next_if(|p| p.stamp_ns <= item.stamp_ns()) {
                merged.push(Planned::Item(ReplayItem::Pose(p)));
            }
            merged.push(item);
        }
        merged.extend(poses.map(|p| Planned::Item(ReplayItem::Pose(p))));
        plan = merged;
    }
    for (camera, files) in &per_camera {
        plan.push(Planned::EndOfStream {
            camera: camera.clone(),
            seq: files.len() as u64,
            stamp_ns: files.len() as u64 * step,
        });
    }
    Ok(plan)
}

/// What a source will publish: a folder's messages (computed up front, a
/// pure function of the folder), or a recording streamed from its file (so
/// a recording never has to fit in memory, and is read once), followed by
/// one end-of-stream per configured camera.
#[derive(Debug, Clone)]
pub struct Plan {
    source: PlanSource,
    /// Messages the plan sends (the progress bar's length): known for a
    /// folder and for a finished recording (from its summary section);
    /// `None` for a recording without one (a recorder killed mid-write),
    /// whose length only reading it tells.
    pub total: Option<u64>,
}

#[derive(Debug, Clone)]
enum PlanSource {
    Items(Vec<Planned>),
    Recording {
        path: PathBuf,
        cameras: Vec<String>,
        /// The topic map of a bag recorded elsewhere (empty: a rigcal
        /// recording).
        map: TopicMap,
    },
}

impl Plan {
    /// True when the source is known to hold nothing to replay.
    pub fn is_empty(&self) -> bool {
        self.total == Some(0)
    }

    /// The messages in order. A recording is opened again: an error here
    /// means it changed since it was planned.
    pub fn items(&self) -> Result<PlanItems<'_>, ReplayError> {
        Ok(PlanItems(match &self.source {
            PlanSource::Items(v) => Items::Folder(v.iter()),
            PlanSource::Recording { path, cameras, map } => {
                let (_, stream) = rigcal_recording::open_recording_mapped(path, map)?;
                Items::Recording {
                    stream: Box::new(stream),
                    cameras,
                    last: BTreeMap::new(),
                    last_stamp_ns: 0,
                    ends: None,
                }
            }
        }))
    }
}

/// The messages of a [`Plan`], in order.
pub struct PlanItems<'a>(Items<'a>);

enum Items<'a> {
    Folder(std::slice::Iter<'a, Planned>),
    Recording {
        // Boxed: it holds the file's read buffer state.
        stream: Box<rigcal_recording::RecordingStream>,
        cameras: &'a [String],
        /// Per camera seen: one past its last sequence number, its last
        /// stamp.
        last: BTreeMap<String, (u64, u64)>,
        last_stamp_ns: u64,
        /// The end-of-stream markers, once the recording is read.
        ends: Option<std::vec::IntoIter<Planned>>,
    },
}

impl PlanItems<'_> {
    /// Where a damaged recording stopped (once the items are exhausted).
    pub fn damage(&self) -> Option<&str> {
        match &self.0 {
            Items::Recording { stream, .. } => stream.damage(),
            Items::Folder(_) => None,
        }
    }

    /// For a bag read through a topic map, once the items are exhausted:
    /// the first mapped topic it carried no message on (a bag without a
    /// summary; a finished one fails [`plan`] instead).
    pub fn missing_mapped_topic(&self) -> Option<rigcal_recording::RecordingError> {
        match &self.0 {
            Items::Recording { stream, .. } => stream.missing_mapped_topic(),
            Items::Folder(_) => None,
        }
    }
}

impl Iterator for PlanItems<'_> {
    type Item = Result<Planned, ReplayError>;

    fn next(&mut self) -> Option<Self::Item> {
        match &mut self.0 {
            Items::Folder(items) => items.next().cloned().map(Ok),
            Items::Recording {
                stream,
                cameras,
                last,
                last_stamp_ns,
                ends,
            } => {
                if let Some(ends) = ends {
                    return ends.next().map(Ok);
                }
                match stream.next() {
                    Some(Ok(item)) => {
                        if let Some(cam) = item.camera() {
                            let e = last.entry(cam.to_string()).or_insert((0, 0));
                            *e = (
                                e.0.max(item.seq().saturating_add(1)),
                                e.1.max(item.stamp_ns()),
                            );
                        }
                        *last_stamp_ns = (*last_stamp_ns).max(item.stamp_ns());
                        Some(Ok(Planned::Item(item)))
                    }
                    Some(Err(e)) => Some(Err(e.into())),
                    None => {
                        let mut list = end_markers(cameras, last, *last_stamp_ns).into_iter();
                        let first = list.next();
                        *ends = Some(list);
                        first.map(Ok)
                    }
                }
            }
        }
    }
}

/// Every configured camera's end of stream: after its last frame, or, for
/// a camera the recording never showed, at the end of the recording (its
/// consumers still learn that nothing more will come, and the solver says
/// it had no views instead of waiting for ever).
fn end_markers(
    cameras: &[String],
    last: &BTreeMap<String, (u64, u64)>,
    last_stamp_ns: u64,
) -> Vec<Planned> {
    cameras
        .iter()
        .map(|camera| {
            let (seq, stamp_ns) = last.get(camera).copied().unwrap_or((0, last_stamp_ns));
            Planned::EndOfStream {
                camera: camera.clone(),
                seq,
                stamp_ns,
            }
        })
        .collect()
}

/// The plan of any source. A recording is not read here: a finished one's
/// summary section gives its length and is checked for wrong schemas; an
/// unfinished one is only opened (damage and schemas are found as it is
/// replayed).
pub fn plan(params: &ReplayParams, cameras: &[String]) -> Result<Plan, ReplayError> {
    let map = topic_map(params)?;
    match Source::locate(&params.source)? {
        Source::Folder(folder) if !map.is_empty() => Err(ReplayError::TopicsOfAFolder { folder }),
        Source::Folder(folder) => {
            let items = plan_folder(&folder, params)?;
            Ok(Plan {
                total: Some(items.len() as u64),
                source: PlanSource::Items(items),
            })
        }
        Source::Recording(path) => {
            // A recording of no messages plans nothing, not just end markers.
            // With /tf read, a message gives zero or more poses: the
            // length is not known up front.
            let summary = rigcal_recording::read_summary_mapped(&path, &map)?
                .filter(|s| !(map.reads_tf() && s.topics.contains_key("/tf")));
            let total = summary.map(|s| match s.messages {
                0 => 0,
                n => n.saturating_add(cameras.len() as u64),
            });
            Ok(Plan {
                total,
                source: PlanSource::Recording {
                    path,
                    cameras: cameras.to_vec(),
                    map,
                },
            })
        }
    }
}

/// The params' topic map, checked (empty without `topics`).
pub fn topic_map(params: &ReplayParams) -> Result<TopicMap, ReplayError> {
    TopicMap::new(&params.topics, &params.base_frame).map_err(|source| ReplayError::TopicMap {
        source_path: params.source.clone(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rigcal_messages::{CameraId, FrameHeader, PixelFormat};

    /// A recording is planned from its summary, streamed once, and ends
    /// every configured camera, also one it never showed.
    #[test]
    fn recording_plans_end_every_camera_and_survive_a_cut() {
        // "right" is configured but never recorded.
        let cameras = ["left".to_string(), "right".to_string()];
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.mcap");
        let mut w = rigcal_recording::RecordingWriter::create(&path, "", "t").unwrap();
        let left = CameraId::new("left").unwrap();
        for seq in 0..4u64 {
            let h = FrameHeader::new(seq, 10 + seq, left, 2, 1, PixelFormat::Gray8);
            w.write_frame(&h, &[seq as u8, 0]).unwrap();
        }
        w.finish().unwrap();
        let params = ReplayParams {
            source: path.clone(),
            ..ReplayParams::default()
        };
        let describe = |plan: &Plan| -> Vec<String> {
            plan.items()
                .unwrap()
                .map(|i| match i.unwrap() {
                    Planned::Item(i) => format!("{}#{}", i.camera().unwrap(), i.seq()),
                    Planned::EndOfStream {
                        camera,
                        seq,
                        stamp_ns,
                    } => format!("end {camera}#{seq}@{stamp_ns}"),
                    Planned::ImageFile { .. } => unreachable!(),
                })
                .collect()
        };
        let p = plan(&params, &cameras).unwrap();
        assert_eq!(p.total, Some(6));
        assert_eq!(
            describe(&p),
            [
                "left#0",
                "left#1",
                "left#2",
                "left#3",
                "end left#4@13",
                "end right#0@13"
            ]
        );

        // Cut: no summary, so no length up front; what is there replays,
        // the cameras still end, and the damage is told.
        let bytes = std::fs::read(&path).unwrap();
        let cut = dir.path().join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        let p = plan(
            &ReplayParams {
                source: cut,
                ..ReplayParams::default()
            },
            &cameras,
        )
        .unwrap();
        assert_eq!(p.total, None);
        let mut items = p.items().unwrap();
        let n = items.by_ref().count();
        assert!(n >= 2, "{n}");
        assert!(items.damage().unwrap().contains("stopped"));
    }

    #[test]
    fn folder_plans_interleave_cameras_and_end_each_stream() {
        let dir = tempfile::tempdir().unwrap();
        for n in ["left02.jpg", "left01.jpg", "right01.jpg", "notes.txt"] {
            std::fs::write(dir.path().join(n), b"x").unwrap();
        }
        let params = ReplayParams {
            source: dir.path().into(),
            cameras: [
                ("left".to_string(), "left*.jpg".to_string()),
                ("right".to_string(), "right*.jpg".to_string()),
            ]
            .into(),
            ..ReplayParams::default()
        };
        let plan = plan_folder(dir.path(), &params).unwrap();
        let desc: Vec<String> = plan
            .iter()
            .map(|p| match p {
                Planned::ImageFile {
                    camera, seq, path, ..
                } => format!(
                    "{camera}{seq}:{}",
                    path.file_name().unwrap().to_str().unwrap()
                ),
                Planned::EndOfStream { camera, seq, .. } => format!("{camera}-eos{seq}"),
                Planned::Item(_) => "item".into(),
            })
            .collect();
        assert_eq!(
            desc,
            [
                "left0:left01.jpg",
                "right0:right01.jpg",
                "left1:left02.jpg",
                "left-eos2",
                "right-eos1"
            ]
        );
        let bad = ReplayParams {
            cameras: [("c".to_string(), "none*".to_string())].into(),
            ..params
        };
        let e = plan_folder(dir.path(), &bad).unwrap_err().to_string();
        assert!(e.contains("camera `c`") && e.contains("none*"), "{e}");
    }

    #[test]
    fn a_poses_file_goes_out_among_the_images_by_stamp() {
        let dir = tempfile::tempdir().unwrap();
        for n in ["left01.jpg", "left02.jpg"] {
            std::fs::write(dir.path().join(n), b"x").unwrap();
        }
        let poses = dir.path().join("poses.jsonl");
        std::fs::write(
            &poses,
            "# map poses\n\
             {\"frame\": \"map\", \"stamp_ns\": 100000000, \"position\": [1, 2, 0], \"orientation_xyzw\": [0, 0, 0, 1]}\n\
             {\"frame\": \"odom\", \"stamp_ns\": 0, \"position\": [0, 0, 0], \"orientation_xyzw\": [0, 0, 0, 1]}\n",
        )
        .unwrap();
        let params = ReplayParams {
            source: dir.path().into(),
            cameras: [("left".to_string(), "left*.jpg".to_string())].into(),
            poses: Some(poses.clone()),
            ..ReplayParams::default()
        };
        let plan = plan_folder(dir.path(), &params).unwrap();
        let desc: Vec<String> = plan
            .iter()
            .map(|p| match p {
                Planned::ImageFile { seq, .. } => format!("img{seq}"),
                Planned::Item(ReplayItem::Pose(p)) => format!("pose{}@{}", p.frame, p.stamp_ns),
                Planned::EndOfStream { .. } => "eos".into(),
                Planned::Item(_) => "item".into(),
            })
            .collect();
        assert_eq!(desc, ["pose2@0", "img0", "pose1@100000000", "img1", "eos"]);
        // A bad poses file fails the plan (sources' tests say how).
        std::fs::write(&poses, "{\"frame\": \"base\"}\n").unwrap();
        let e = plan_folder(dir.path(), &params).unwrap_err().to_string();
        assert!(e.contains("poses.jsonl") && e.contains("line 1"), "{e}");
    }
}
