//! Record and replay are ordinary nodes: record(replay(x)) holds the same
//! messages as x, and a damaged recording replays up to the damage.

use std::time::Duration;

use rigcal_recording::{read_recording, ReplayItem};
use rigcal_tests::*;

const T: Duration = Duration::from_secs(120);

fn record_pipeline(source: &str, recording: &std::path::Path) -> String {
    format!(
        r#"[pipeline]
name = "record"
mode = "replay"

[board]
cols = 9
rows = 6
square_m = 0.03

[[cameras]]
id = "left"
[[cameras]]
id = "right"

[nodes.replay]
kind = "replay"
params = {{ source = {source:?}, cameras = {{ left = "left*.jpg", right = "right*.jpg" }}, frame_interval_ms = 33, speed = 8.0 }}
outputs.left = {{ type = "Frame", max_bytes = 307200, queue_depth = 64, subscribers = 1 }}
outputs.right = {{ type = "Frame", max_bytes = 307200, queue_depth = 64, subscribers = 1 }}

[nodes.recorder]
kind = "recorder"
params = {{ path = {recording:?} }}
inputs = {{ left = "replay/left", right = "replay/right" }}
"#
    )
}

fn frames(items: &[ReplayItem]) -> Vec<(String, u64, u64, usize, u32)> {
    items
        .iter()
        .filter_map(|i| match i {
            ReplayItem::Frame { header, pixels } => Some((
                header.camera_id.as_str().to_string(),
                header.seq,
                header.stamp_ns,
                pixels.len(),
                header.width,
            )),
            _ => None,
        })
        .collect()
}

#[test]
fn record_of_replay_holds_the_same_messages() {
    let sb = Sandbox::new("rec");
    let x = sb.path("x.mcap");
    let y = sb.path("y.mcap");
    let folder = repo().join("data/opencv-stereo-640x480");
    // x: the bundled images, recorded.
    let p1 = sb.pipeline("p1.toml", &record_pipeline(folder.to_str().unwrap(), &x));
    let o = sb.run(
        &[
            "run",
            p1.to_str().unwrap(),
            "--out",
            sb.path("o1").to_str().unwrap(),
        ],
        T,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    // y: x replayed and recorded again.
    let p2 = sb.pipeline("p2.toml", &record_pipeline(x.to_str().unwrap(), &y));
    let o = sb.run(
        &[
            "run",
            p2.to_str().unwrap(),
            "--out",
            sb.path("o2").to_str().unwrap(),
        ],
        T,
    );
    assert!(o.status.success(), "{}", stderr(&o));

    let rx = read_recording(&x).unwrap();
    let ry = read_recording(&y).unwrap();
    assert_eq!(rx.damage, None);
    assert_eq!(frames(&rx.items).len(), 26, "{:?}", frames(&rx.items));
    // Same messages (per camera, in order; the two cameras' interleaving
    // is the recorder's arrival order).
    for cam in ["left", "right"] {
        let pick = |items: &[ReplayItem]| -> Vec<ReplayItem> {
            items
                .iter()
                .filter(|i| i.camera() == Some(cam))
                .cloned()
                .collect()
        };
        assert_eq!(pick(&rx.items), pick(&ry.items), "{cam}");
    }
    // The recording carries the pipeline that made it.
    assert!(ry.pipeline_toml.unwrap().contains("name = \"record\""));
    // And x's frames are the images' pixels.
    let ReplayItem::Frame { header, pixels } = &rx
        .items
        .iter()
        .find(|i| i.camera() == Some("left"))
        .unwrap()
    else {
        panic!()
    };
    assert_eq!((header.width, header.height), (640, 480));
    assert_eq!(pixels.len(), 640 * 480);

    // The default pipeline (the bundled recording: the JPEGs as
    // CompressedImage) and x (the same images decoded and recorded raw)
    // give the same calibration.
    let a = sb.path("from-bundled");
    let b = sb.path("from-mcap");
    let o = sb.run(&["run", "--out", a.to_str().unwrap()], T);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = sb.run(
        &[
            "run",
            "--recording",
            x.to_str().unwrap(),
            "--out",
            b.to_str().unwrap(),
        ],
        T,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    for cam in ["left", "right"] {
        let f = format!("{cam}/calibration.json");
        // Two recordings: the provenance names each (its path and hash);
        // the calibration itself must be the same, byte for byte.
        assert!(
            without_provenance(&read(&a.join(&f))) == without_provenance(&read(&b.join(&f))),
            "{cam}: the raw recording calibrates differently from the compressed one"
        );
    }

    // Truncated: replays up to the damage and says where.
    let bytes = read(&x);
    let cut = sb.path("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let c = sb.path("from-cut");
    let o = sb.run(
        &[
            "run",
            "--recording",
            cut.to_str().unwrap(),
            "--out",
            c.to_str().unwrap(),
        ],
        T,
    );
    let log = stderr(&o);
    assert!(
        log.contains("cut.mcap") && log.contains("stopped after message"),
        "{log}"
    );
    assert!(!log.contains("panicked"), "{log}");
}

/// A recording from elsewhere (a ROS bag of a compressed camera topic) can
/// hold a JPEG cut short: that frame is skipped with a warning naming it,
/// and the run calibrates from the rest.
#[test]
fn a_broken_jpeg_in_a_recording_is_skipped_and_named() {
    let sb = Sandbox::new("badjpeg");
    let bundled = read_recording(&repo().join(BUNDLED_RECORDING)).unwrap();
    let path = sb.path("broken.mcap");
    let mut w = rigcal_recording::RecordingWriter::create(&path, "", "broken").unwrap();
    let mut cut = 0;
    for item in &bundled.items {
        let mut item = item.clone();
        if let ReplayItem::CompressedFrame {
            camera,
            seq: 4,
            data,
            ..
        } = &mut item
        {
            if camera.as_str() == "left" {
                data.truncate(data.len() / 2);
                cut += 1;
            }
        }
        w.write_item(&item).unwrap();
    }
    w.finish().unwrap();
    assert_eq!(cut, 1);
    let out = sb.path("out");
    let o = sb.run(
        &[
            "run",
            "--recording",
            path.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        T,
    );
    let log = stderr(&o);
    assert!(o.status.success(), "{log}");
    assert!(
        log.contains("skipping unreadable image left frame 4: truncated JPEG"),
        "{log}"
    );
    assert!(!log.contains("panicked"), "{log}");
    let views = |cam: &str| {
        let doc: serde_json::Value =
            serde_json::from_slice(&read(&out.join(cam).join("calibration.json"))).unwrap();
        doc["views"].as_array().unwrap().len()
    };
    assert_eq!((views("left"), views("right")), (12, 13));
}

/// A recording that lacks one of the pipeline's cameras: the camera it has
/// is calibrated and written, the run fails naming the missing one, and
/// the publisher is not restarted into waiting for ever.
#[test]
fn a_camera_missing_from_the_recording_fails_the_run_and_keeps_the_other() {
    let sb = Sandbox::new("onecam");
    let rec = sb.path("left-only.mcap");
    let data = repo().join("data/opencv-stereo-640x480");
    let o = sb.run(
        &[
            "convert",
            data.to_str().unwrap(),
            "--camera",
            "left=left*.jpg",
            "--out",
            rec.to_str().unwrap(),
        ],
        T,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let out = sb.path("out");
    let t0 = std::time::Instant::now();
    let o = sb.run(
        &[
            "run",
            "--recording",
            rec.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        T,
    );
    let log = stderr(&o);
    assert!(!o.status.success(), "{log}");
    assert!(
        log.contains("camera `right`: no view with a board was received")
            && log.contains("node `publisher` finished without all its results"),
        "{log}"
    );
    assert!(!log.contains("restarting node `publisher`"), "{log}");
    assert!(t0.elapsed() < Duration::from_secs(30), "{log}");
    assert!(out.join("left/calibration.json").is_file());
    assert!(out.join("summary.json").is_file());
}

#[test]
fn recorded_results_carry_camera_info_for_ros_tools() {
    let sb = Sandbox::new("caminfo");
    let rec = sb.path("results.mcap");
    let mut text = default_pipeline_with(&[]);
    text += &format!(
        "\n[nodes.recorder]\nkind = \"recorder\"\nparams = {{ path = {:?} }}\ninputs = {{ result = \"solver/result\" }}\n",
        rec.display().to_string()
    );
    let p = sb.pipeline("p.toml", &text);
    let out = sb.path("out");
    let o = sb.run_pipeline(&p, &out, T);
    assert!(o.status.success(), "{}", stderr(&o));
    let bytes = read(&rec);
    let stream = mcap::MessageStream::new(&bytes).unwrap();
    let mut seen = Vec::new();
    for m in stream {
        let m = m.unwrap();
        if !m.channel.topic.ends_with("/camera_info") {
            continue;
        }
        let schema = m.channel.schema.as_ref().unwrap();
        assert_eq!(schema.name, "sensor_msgs/msg/CameraInfo");
        let camera = m.channel.topic.split('/').nth(2).unwrap().to_string();
        let mut r = rigcal_recording::cdr::CdrReader::new(&m.data).unwrap();
        let (_sec, _nsec, frame_id) = (r.i32().unwrap(), r.u32().unwrap(), r.string().unwrap());
        assert_eq!(frame_id, camera);
        let (height, width) = (r.u32().unwrap(), r.u32().unwrap());
        assert_eq!(r.string().unwrap(), "plumb_bob");
        let n = r.seq_len(16).unwrap();
        let d: Vec<f64> = (0..n).map(|_| r.f64().unwrap()).collect();
        let k: Vec<f64> = (0..9).map(|_| r.f64().unwrap()).collect();
        let cal: serde_json::Value =
            serde_json::from_slice(&read(&out.join(&camera).join("calibration.json"))).unwrap();
        assert_eq!([width, height], [640, 480]);
        let want_k: Vec<f64> = cal["camera_matrix"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|row| row.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()))
            .collect();
        assert_eq!(k, want_k, "{camera}");
        let want_d: Vec<f64> = cal["distortion"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(d, want_d, "{camera}");
        seen.push(camera);
    }
    seen.sort();
    assert_eq!(seen, ["left", "right"]);
}

/// A calibration.json without its `provenance`, as the bytes it would be.
fn without_provenance(bytes: &[u8]) -> Vec<u8> {
    let mut v: serde_json::Value = serde_json::from_slice(bytes).unwrap();
    assert!(v
        .as_object_mut()
        .unwrap()
        .shift_remove("provenance")
        .is_some());
    (serde_json::to_string_pretty(&v).unwrap() + "\n").into_bytes()
}
