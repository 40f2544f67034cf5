//! The reader keeps the recording contract (docs/recording.md) on files
//! that other writers make: the topic names the camera, the metadata record
//! may stand anywhere, chunks may be zstd or lz4, and sequence numbers that
//! repeat are refused, naming the stream and the message.

use std::collections::BTreeMap;
use std::path::Path;

use rigcal_messages::*;
use rigcal_recording::codec::encode::{self, Encoded};
use rigcal_recording::*;

fn frame(camera: &str, seq: u64, format: PixelFormat) -> (FrameHeader, Vec<u8>) {
    let h = FrameHeader::new(
        seq,
        1_000 + seq,
        CameraId::new(camera).unwrap(),
        4,
        2,
        format,
    );
    let pixels = (0..h.payload_len())
        .map(|i| (i as u64 + seq) as u8)
        .collect();
    (h, pixels)
}

fn pose(frame: PoseFrame, seq: u64) -> Pose {
    Pose {
        version: Pose::VERSION,
        frame: frame.code(),
        seq,
        stamp_ns: 2_000 + seq,
        position: [seq as f64, 0.5, 0.0],
        orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
        covariance: [0.0; 36],
    }
}

/// A session's worth of messages as rigcal encodes them.
fn messages() -> Vec<Encoded> {
    let mut out = Vec::new();
    for seq in 0..4u64 {
        let (h, px) = frame("rgb", seq, PixelFormat::Gray8);
        out.push(encode::encode_frame(&h, &px).unwrap());
        let (d, px) = frame("depth", seq, PixelFormat::Depth16);
        out.push(encode::encode_frame(&d, &px).unwrap());
        // Localization and odometry are numbered apart on one topic.
        out.push(encode::encode_pose(&pose(PoseFrame::Map, seq + 1)));
        out.push(encode::encode_pose(&pose(PoseFrame::Odom, seq + 1)));
    }
    out
}

struct Options {
    write: mcap::WriteOptions,
    metadata_after_messages: bool,
}

fn write_with(path: &Path, o: Options, msgs: &[Encoded]) {
    let mut w = o
        .write
        .profile("ros2")
        .create(std::io::BufWriter::new(
            std::fs::File::create(path).unwrap(),
        ))
        .unwrap();
    let metadata = mcap::records::Metadata {
        name: "rigcal".into(),
        metadata: BTreeMap::from([("pipeline.toml".to_string(), "[pipeline]\n".to_string())]),
    };
    if !o.metadata_after_messages {
        w.write_metadata(&metadata).unwrap();
    }
    let mut channels = BTreeMap::new();
    for m in msgs {
        let c = *channels.entry(m.topic.clone()).or_insert_with(|| {
            let s = w
                .add_schema(m.schema.name, "ros2msg", m.schema.text.as_bytes())
                .unwrap();
            w.add_channel(s, &m.topic, "cdr", &BTreeMap::new()).unwrap()
        });
        let header = mcap::records::MessageHeader {
            channel_id: c,
            sequence: m.sequence as u32,
            log_time: m.stamp_ns,
            publish_time: m.stamp_ns,
        };
        w.write_to_known_channel(&header, &m.cdr).unwrap();
    }
    if o.metadata_after_messages {
        w.write_metadata(&metadata).unwrap();
    }
    w.finish().unwrap();
}

fn plain() -> Options {
    Options {
        write: mcap::WriteOptions::new()
            .use_chunks(false)
            .compression(None),
        metadata_after_messages: false,
    }
}

#[test]
fn zstd_and_lz4_chunks_read_like_uncompressed_ones() {
    let dir = tempfile::tempdir().unwrap();
    let mut msgs = messages();
    // A flat 16-bit image compresses to far less than itself: the record
    // inside the chunk is longer than the whole compressed file.
    let h = FrameHeader::new(
        9,
        9,
        CameraId::new("depth").unwrap(),
        400,
        300,
        PixelFormat::Depth16,
    );
    msgs.push(encode::encode_frame(&h, &vec![7; h.payload_len()]).unwrap());
    let plain_path = dir.path().join("plain.mcap");
    write_with(&plain_path, plain(), &msgs);
    let want = read_recording(&plain_path).unwrap();
    assert_eq!(want.items.len(), msgs.len());
    for (name, compression) in [
        ("zstd", mcap::Compression::Zstd),
        ("lz4", mcap::Compression::Lz4),
    ] {
        let path = dir.path().join(format!("{name}.mcap"));
        let write = mcap::WriteOptions::new()
            .compression(Some(compression))
            .chunk_size(Some(256));
        let o = Options {
            write,
            metadata_after_messages: false,
        };
        write_with(&path, o, &msgs);
        let got = read_recording(&path).unwrap();
        assert!(
            std::fs::metadata(&path).unwrap().len() < 240_000,
            "{name}: not compressed"
        );
        assert_eq!(got.damage, None, "{name}");
        assert_eq!(got.items, want.items, "{name}");
        assert_eq!(got.pipeline_toml.as_deref(), Some("[pipeline]\n"), "{name}");
        let summary = read_summary(&path).unwrap().unwrap();
        assert_eq!(summary.messages, msgs.len() as u64, "{name}");
    }
}

/// A chunk compressed in a way no reader here knows: the error names the
/// file and the compression (it is not damage to solve around).
#[test]
fn an_unknown_chunk_compression_names_the_file_and_the_compression() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bz2.mcap");
    let rec = |op: u8, body: &[u8]| {
        let mut r = vec![op];
        r.extend_from_slice(&(body.len() as u64).to_le_bytes());
        r.extend_from_slice(body);
        r
    };
    let s = |t: &str| {
        let mut b = (t.len() as u32).to_le_bytes().to_vec();
        b.extend_from_slice(t.as_bytes());
        b
    };
    let mut file = mcap::MAGIC.to_vec();
    file.extend(rec(0x01, &[s("ros2"), s("test")].concat()));
    let mut chunk = Vec::new();
    chunk.extend_from_slice(&0u64.to_le_bytes()); // message_start_time
    chunk.extend_from_slice(&0u64.to_le_bytes()); // message_end_time
    chunk.extend_from_slice(&100u64.to_le_bytes()); // uncompressed_size
    chunk.extend_from_slice(&0u32.to_le_bytes()); // uncompressed_crc
    chunk.extend(s("bz2"));
    chunk.extend_from_slice(&4u64.to_le_bytes());
    chunk.extend_from_slice(b"BZh9");
    file.extend(rec(0x06, &chunk));
    file.extend(rec(0x0F, &0u32.to_le_bytes()));
    file.extend(rec(0x02, &[0u8; 20]));
    file.extend_from_slice(mcap::MAGIC);
    std::fs::write(&path, &file).unwrap();
    let e = read_recording(&path).unwrap_err().to_string();
    assert!(e.contains("bz2.mcap") && e.contains("\"bz2\""), "{e}");
}

#[test]
fn the_metadata_record_is_found_after_the_messages_with_or_without_a_summary() {
    let dir = tempfile::tempdir().unwrap();
    let msgs = messages();
    // With a summary: through its metadata index.
    let indexed = dir.path().join("indexed.mcap");
    let o = Options {
        metadata_after_messages: true,
        ..plain()
    };
    write_with(&indexed, o, &msgs);
    // Without one (footer 0, 0): by walking the records.
    let bare = dir.path().join("bare.mcap");
    let o = Options {
        write: mcap::WriteOptions::new()
            .use_chunks(false)
            .compression(None)
            .emit_summary_records(false)
            .emit_summary_offsets(false)
            .emit_statistics(false)
            .emit_metadata_indexes(false),
        metadata_after_messages: true,
    };
    write_with(&bare, o, &msgs);
    assert_eq!(read_summary(&bare).unwrap(), None, "bare has a summary");
    // And chunked (a metadata record is never inside a chunk).
    let chunked = dir.path().join("chunked.mcap");
    let o = Options {
        write: mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .emit_metadata_indexes(false),
        metadata_after_messages: true,
    };
    write_with(&chunked, o, &msgs);
    for path in [&indexed, &bare, &chunked] {
        let (info, stream) = open_recording(path).unwrap();
        assert_eq!(
            info.pipeline_toml.as_deref(),
            Some("[pipeline]\n"),
            "{}",
            path.display()
        );
        assert_eq!(stream.count(), msgs.len(), "{}", path.display());
    }
}

#[test]
fn the_topic_names_the_camera_and_the_depth_stream() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("drivers.mcap");
    // frame_ids as ROS camera drivers fill them.
    let (mut h, px) = frame("rgb", 0, PixelFormat::Rgb8);
    h.camera_id = CameraId::new("camera_color_optical_frame").unwrap();
    let mut image = encode::encode_frame(&h, &px).unwrap();
    image.topic = "/rigcal/rgb/image_raw".into();
    let (mut d, px) = frame("depth", 0, PixelFormat::Depth16);
    d.camera_id = CameraId::new("camera_depth_optical_frame").unwrap();
    let mut depth = encode::encode_frame(&d, &px).unwrap();
    depth.topic = "/rigcal/depth/image_raw".into();
    let mut c = Corners::empty(&h, 9, 6);
    c.camera_id = CameraId::new("camera_color_optical_frame").unwrap();
    let mut corners = encode::encode_corners(&c).unwrap();
    corners.topic = "/rigcal/rgb/corners".into();
    write_with(&path, plain(), &[image, depth, corners]);
    let items = read_recording(&path).unwrap().items;
    let cameras: Vec<_> = items.iter().map(|i| i.camera().unwrap()).collect();
    assert_eq!(cameras, ["rgb", "depth", "rgb"]);

    // A 16-bit image on a camera's topic would be taken for depth: refused.
    let (d, px) = frame("rgb", 0, PixelFormat::Depth16);
    write_with(&path, plain(), &[encode::encode_frame(&d, &px).unwrap()]);
    let e = read_recording(&path).unwrap_err().to_string();
    assert!(
        e.contains("/rigcal/rgb/image_raw") && e.contains("16UC1") && e.contains("message 1"),
        "{e}"
    );
    // A camera topic whose camera is not an id.
    let (h, px) = frame("rgb", 0, PixelFormat::Gray8);
    let mut m = encode::encode_frame(&h, &px).unwrap();
    m.topic = "/rigcal/Front Camera/image_raw".into();
    write_with(&path, plain(), &[m]);
    let e = read_recording(&path).unwrap_err().to_string();
    assert!(
        e.contains("\"Front Camera\"") && e.contains("not a camera id"),
        "{e}"
    );
    let e = read_summary(&path).unwrap_err().to_string();
    assert!(e.contains("not a camera id"), "{e}");
    // Images on a driver's own topic are not rigcal's: nothing to read.
    let mut m = encode::encode_frame(&h, &px).unwrap();
    m.topic = "/camera/color/image_raw".into();
    write_with(&path, plain(), &[m]);
    let e = read_recording(&path).unwrap_err().to_string();
    assert!(
        e.contains("no rigcal topics") && e.contains("/camera/color/image_raw"),
        "{e}"
    );
}

#[test]
fn sequence_numbers_that_repeat_are_refused_and_resends_dropped() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("seq.mcap");
    // Every sequence left at 0, as an independent writer did.
    let mut zeros = messages();
    for m in &mut zeros {
        m.sequence = 0;
    }
    write_with(&path, plain(), &zeros);
    let e = read_recording(&path).unwrap_err().to_string();
    assert!(
        e.contains("seq.mcap")
            && e.contains("/rigcal/rgb/image_raw")
            && e.contains("sequence number 0")
            && e.contains("message 5"),
        "{e}"
    );
    // A stream that steps back.
    let mut back = messages();
    back.swap(0, 4); // rgb frame 1 before frame 0
    write_with(&path, plain(), &back);
    let e = read_recording(&path).unwrap_err().to_string();
    assert!(
        e.contains("/rigcal/rgb/image_raw")
            && e.contains("sequence number 0")
            && e.contains("had 1"),
        "{e}"
    );
    // Map and odometry poses number apart: the same number on the one
    // topic is fine, but not twice in one frame.
    let mut poses = vec![
        encode::encode_pose(&pose(PoseFrame::Map, 1)),
        encode::encode_pose(&pose(PoseFrame::Odom, 1)),
    ];
    let mut again = pose(PoseFrame::Odom, 1);
    again.position[1] = 9.0;
    poses.push(encode::encode_pose(&again));
    write_with(&path, plain(), &poses);
    let e = read_recording(&path).unwrap_err().to_string();
    assert!(
        e.contains("/rigcal/odom (odom poses)") && e.contains("message 3"),
        "{e}"
    );
    // A resend (the same message again, as a recorder of a lockstep run
    // catches it) is dropped.
    let mut resent = messages();
    let dup = resent[0].clone();
    resent.insert(1, dup);
    write_with(&path, plain(), &resent);
    let (_, mut stream) = open_recording(&path).unwrap();
    let n = stream.by_ref().map(|i| i.unwrap()).count();
    assert_eq!((n, stream.dropped_resends()), (messages().len(), 1));
}

#[test]
fn a_pose_frame_other_than_map_or_odom_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("pose.mcap");
    let mut p = pose(PoseFrame::Map, 1);
    p.frame = 7;
    write_with(&path, plain(), &[encode::encode_pose(&p)]);
    let e = read_recording(&path).unwrap_err().to_string();
    assert!(
        e.contains("/rigcal/odom") && e.contains("neither \"map\"") && e.contains("\"unknown\""),
        "{e}"
    );
}
