//! Bags recorded elsewhere, read through a topic map: a robot's own topic
//! names and types, sequence numbers left at 0 as bag writers leave them,
//! zstd and lz4 chunks, base poses from `/tf`, and the bad cases (a camera
//! topic that carries no images, an unknown image encoding, no mapped
//! topic at all) as errors that name the topic and the file.

use std::collections::BTreeMap;
use std::path::Path;

use rigcal_recording::cdr::CdrWriter;
use rigcal_recording::codec::encode::encode_tf_message;
use rigcal_recording::*;

fn stamp(w: &mut CdrWriter, ns: u64, frame: &str) {
    w.i32((ns / 1_000_000_000) as i32);
    w.u32((ns % 1_000_000_000) as u32);
    w.string(frame);
}

fn image(ns: u64, encoding: &str, value: u8) -> Vec<u8> {
    let mut w = CdrWriter::new();
    stamp(&mut w, ns, "camera_color_optical_frame");
    w.u32(2);
    w.u32(3);
    w.string(encoding);
    w.u8(0);
    w.u32(9);
    w.bytes(&[value; 18]);
    w.finish()
}

fn odometry(ns: u64, x: f64) -> Vec<u8> {
    let mut w = CdrWriter::new();
    stamp(&mut w, ns, "odom");
    w.string("base_link");
    for v in [x, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0] {
        w.f64(v);
    }
    for _ in 0..(36 + 6 + 36) {
        w.f64(0.0);
    }
    w.finish()
}

fn tf(ns: u64, parent: &str, child: &str, x: f64) -> Vec<u8> {
    encode_tf_message(&[TransformStamped {
        stamp_ns: ns,
        parent: parent.into(),
        child: child.into(),
        translation: [x, 0.0, 0.0],
        rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
    }])
}

/// Writes `(topic, schema, cdr, log time)` messages, every `sequence` 0.
fn write_bag(
    path: &Path,
    compression: Option<mcap::Compression>,
    msgs: &[(&str, &str, Vec<u8>, u64)],
) {
    let mut w = mcap::WriteOptions::new()
        .compression(compression)
        .profile("ros2")
        .create(std::io::BufWriter::new(
            std::fs::File::create(path).unwrap(),
        ))
        .unwrap();
    let mut channels = BTreeMap::new();
    for (topic, schema, cdr, t) in msgs {
        let c = *channels.entry(topic.to_string()).or_insert_with(|| {
            let s = w.add_schema(schema, "ros2msg", b"").unwrap();
            w.add_channel(s, topic, "cdr", &BTreeMap::new()).unwrap()
        });
        let header = mcap::records::MessageHeader {
            channel_id: c,
            sequence: 0,
            log_time: *t,
            publish_time: *t,
        };
        w.write_to_known_channel(&header, cdr).unwrap();
    }
    w.finish().unwrap();
}

fn map(entries: &[(&str, &str)]) -> TopicMap {
    let e = entries
        .iter()
        .map(|(a, b)| (a.to_string(), b.to_string()))
        .collect();
    TopicMap::new(&e, "base_link").unwrap()
}

const IMAGE: &str = "sensor_msgs/msg/Image";
const ODOM: &str = "nav_msgs/msg/Odometry";
const TF: &str = "tf2_msgs/msg/TFMessage";

fn robot_bag() -> Vec<(&'static str, &'static str, Vec<u8>, u64)> {
    let mut m = Vec::new();
    for i in 0..3u64 {
        let t = 1_000_000_000 + i * 100_000_000;
        m.push(("/tf", TF, tf(t, "map", "odom", 10.0), t));
        m.push(("/tf", TF, tf(t, "odom", "base_link", i as f64), t));
        m.push(("/odom", ODOM, odometry(t, i as f64), t));
        m.push((
            "/camera/color/image_raw",
            IMAGE,
            image(t, "rgb8", i as u8),
            t,
        ));
        m.push(("/camera/infra1/image_raw", IMAGE, image(t, "mono8", 1), t));
    }
    m
}

fn describe(items: &[ReplayItem]) -> Vec<String> {
    items
        .iter()
        .map(|i| match i {
            ReplayItem::Frame { header, .. } => format!(
                "{}#{}@{} {:?}",
                header.camera_id,
                header.seq,
                header.stamp_ns,
                header.pixel_format().unwrap()
            ),
            ReplayItem::Pose(p) => format!(
                "{:?}#{}@{} x={}",
                p.frame().unwrap(),
                p.seq,
                p.stamp_ns,
                p.position[0]
            ),
            other => format!("{other:?}"),
        })
        .collect()
}

#[test]
fn a_robot_bag_reads_through_the_map_in_every_compression() {
    let dir = tempfile::tempdir().unwrap();
    let m = map(&[("/camera/color/image_raw", "rgb"), ("/odom", "odom")]);
    let mut first = None;
    for (name, c) in [
        ("plain", None),
        ("zstd", Some(mcap::Compression::Zstd)),
        ("lz4", Some(mcap::Compression::Lz4)),
    ] {
        let path = dir.path().join(format!("{name}.mcap"));
        write_bag(&path, c, &robot_bag());
        let summary = read_summary_mapped(&path, &m).unwrap().unwrap();
        // 3 images, 3 odometry, 6 /tf messages (an estimate of the poses).
        assert_eq!(summary.messages, 12, "{name}");
        let rec = read_recording_mapped(&path, &m).unwrap();
        assert_eq!(rec.damage, None, "{name}");
        assert_eq!(rec.ignored_topics, ["/camera/infra1/image_raw"], "{name}");
        let got = describe(&rec.items);
        // /tf gives the map poses only (the map names an odometry topic):
        // map -> odom composed with each odom -> base_link.
        assert_eq!(
            got[..5],
            [
                "Map#0@1000000000 x=10",
                "Odom#0@1000000000 x=0",
                "rgb#0@1000000000 Rgb8",
                "Map#1@1100000000 x=11",
                "Odom#1@1100000000 x=1",
            ],
            "{name}"
        );
        assert_eq!(got.len(), 9, "{name}");
        match &first {
            None => first = Some(rec.items),
            Some(f) => assert_eq!(f, &rec.items, "{name} reads like the plain file"),
        }
        // Without the map the bag is what it always was: no rigcal topics.
        let e = read_recording(&path).unwrap_err().to_string();
        assert!(e.contains("holds no rigcal topics"), "{e}");
    }
}

#[test]
fn bad_bags_are_errors_that_name_the_topic() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bag.mcap");
    write_bag(&path, Some(mcap::Compression::Zstd), &robot_bag());
    // A camera mapped to the odometry topic.
    let m = map(&[("/odom", "rgb")]);
    for e in [
        read_summary_mapped(&path, &m).unwrap_err().to_string(),
        read_recording_mapped(&path, &m).unwrap_err().to_string(),
    ] {
        assert!(
            e.contains("bag.mcap")
                && e.contains("/odom")
                && e.contains("camera `rgb`")
                && e.contains("nav_msgs/msg/Odometry"),
            "{e}"
        );
    }
    // An encoding rigcal cannot read.
    let bayer = dir.path().join("bayer.mcap");
    write_bag(
        &bayer,
        Some(mcap::Compression::Lz4),
        &[("/cam", IMAGE, image(5, "bayer_rggb8", 0), 5)],
    );
    let e = read_recording_mapped(&bayer, &map(&[("/cam", "rgb")]))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("bayer.mcap") && e.contains("/cam") && e.contains("bayer_rggb8"),
        "{e}"
    );
    // Nothing on the mapped topics.
    let e = read_recording_mapped(
        &path,
        &map(&[("/nothing", "rgb"), ("/x", "odom"), ("/y", "map")]),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("no message on the mapped topics (/nothing, /x, /y)")
            && e.contains("/camera/color/image_raw"),
        "{e}"
    );
    // A truncated bag: what is before the cut, and where it stopped.
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
    let m = map(&[("/camera/color/image_raw", "rgb")]);
    assert_eq!(read_summary_mapped(&cut, &m).unwrap(), None);
    let rec = read_recording_mapped(&cut, &m).unwrap();
    assert!(rec.damage.is_some(), "{:?}", rec.items.len());
}

#[test]
fn a_mapped_topic_the_bag_lacks_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bag.mcap");
    write_bag(&path, Some(mcap::Compression::Zstd), &robot_bag());
    // A typo in the map: /odm for /odom.
    let m = map(&[("/camera/color/image_raw", "rgb"), ("/odm", "odom")]);
    let e = read_summary_mapped(&path, &m).unwrap_err().to_string();
    assert!(
        e.contains("bag.mcap")
            && e.contains("names /odm (as the odom pose stream)")
            && e.contains("/odom"),
        "{e}"
    );
    // The stream (for a bag without a summary) says the same once it has
    // ended; what it read is kept.
    let (_, mut stream) = open_recording_mapped(&path, &m).unwrap();
    assert!(stream.missing_mapped_topic().is_none(), "not ended yet");
    let items = stream.by_ref().collect::<Result<Vec<_>, _>>().unwrap();
    // 3 frames and 3 map poses from /tf (the map names an odometry topic,
    // so /tf gives no odometry poses).
    assert_eq!(items.len(), 6);
    let e = stream.missing_mapped_topic().unwrap().to_string();
    assert!(e.contains("bag.mcap") && e.contains("/odm"), "{e}");
    // Every mapped topic present: no error.
    let m = map(&[("/camera/color/image_raw", "rgb"), ("/odom", "odom")]);
    assert!(read_summary_mapped(&path, &m).is_ok());
    let (_, mut stream) = open_recording_mapped(&path, &m).unwrap();
    stream.by_ref().for_each(|i| drop(i.unwrap()));
    assert!(stream.missing_mapped_topic().is_none());
}
