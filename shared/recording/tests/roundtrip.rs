//! Every wire type survives a recording; damage is survived and located.

use rigcal_messages::*;
use rigcal_recording::*;

fn sample_items() -> Vec<ReplayItem> {
    let cam = CameraId::new("left").unwrap();
    let mut items = Vec::new();
    for seq in 0..3u64 {
        let h = FrameHeader::new(seq, 1_000_000_000 * seq + 7, cam, 4, 3, PixelFormat::Gray8);
        items.push(ReplayItem::Frame {
            header: h,
            pixels: (0..12).map(|i| (i + seq) as u8).collect(),
        });
        let mut c = Corners::empty(&h, 3, 2);
        c.found = 1;
        c.count = 6;
        c.sharpness = 1.25;
        for (i, k) in c.corners.iter_mut().take(6).enumerate() {
            *k = Corner {
                x: i as f64 + 0.125,
                y: 2.5 * i as f64,
                quality: 0.5,
                valid: (i != 3) as u32,
            };
        }
        items.push(ReplayItem::Corners(Box::new(c)));
    }
    let d = FrameHeader::new(
        0,
        9,
        CameraId::new("depth").unwrap(),
        2,
        2,
        PixelFormat::Depth16,
    );
    items.push(ReplayItem::Frame {
        header: d,
        pixels: vec![1, 0, 2, 0, 3, 0, 4, 0],
    });
    // An encoded image is carried byte for byte (these bytes are not a
    // JPEG: the recording does not decode, replay does).
    items.push(ReplayItem::CompressedFrame {
        camera: cam,
        seq: 3,
        stamp_ns: 3_000_000_007,
        format: "jpeg".into(),
        data: vec![0xFF, 0xD8, 1, 2, 3, 0xFF, 0xD9],
    });
    let mut cov = [0.0; 36];
    cov[0] = 1e-4;
    items.push(ReplayItem::Pose(Pose {
        version: Pose::VERSION,
        frame: PoseFrame::Odom.code(),
        seq: 4,
        stamp_ns: 11,
        position: [1.0, 2.0, 0.0],
        orientation_xyzw: [0.0, 0.0, 0.6, 0.8],
        covariance: cov,
    }));
    let mut err = [0u8; TEXT_CAPACITY];
    err[..5].copy_from_slice(b"stall");
    items.push(ReplayItem::Lift(LiftState {
        version: LiftState::VERSION,
        motion: LiftMotion::Fault.code(),
        seq: 2,
        stamp_ns: 12,
        height_mm: 812.5,
        last_error_len: 5,
        last_error: err,
    }));
    items.push(ReplayItem::Command(Command {
        version: Command::VERSION,
        kind: CommandKind::LiftTo.code(),
        seq: 1,
        stamp_ns: 13,
        lift_height_mm: 900.0,
        waypoint: 3,
        _reserved: 0,
        x: 1.0,
        y: -2.0,
        yaw: 0.5,
    }));
    items.push(ReplayItem::Ack(Ack {
        version: Ack::VERSION,
        flags: 0,
        seq: 2,
        camera_id: cam,
    }));
    items.push(ReplayItem::Result {
        header: ResultHeader {
            version: ResultHeader::VERSION,
            encoding: ResultEncoding::Json.code(),
            seq: 0,
            stamp_ns: 14,
            camera_id: cam,
            flags: 0,
            ok: 1,
        },
        document: b"{\"rms_px\": 0.1}".to_vec(),
    });
    // The session summary is told from a camera's result by its flag.
    items.push(ReplayItem::Result {
        header: ResultHeader {
            version: ResultHeader::VERSION,
            encoding: ResultEncoding::Json.code(),
            seq: 1,
            stamp_ns: 15,
            camera_id: CameraId::new("summary").unwrap(),
            flags: FLAG_SUMMARY,
            ok: 1,
        },
        document: b"{\"extrinsics\": []}".to_vec(),
    });
    items
}

fn write(path: &std::path::Path, items: &[ReplayItem]) {
    let mut w = RecordingWriter::create(path, "[pipeline]\nname = \"x\"\n", "x").unwrap();
    for item in items {
        w.write_item(item).unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn every_type_round_trips_with_the_pipeline_in_metadata() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("all.mcap");
    let items = sample_items();
    write(&path, &items);
    let rec = read_recording(&path).unwrap();
    assert_eq!(rec.damage, None);
    assert_eq!(
        rec.pipeline_toml.as_deref(),
        Some("[pipeline]\nname = \"x\"\n")
    );
    assert_eq!(rec.items, items);
    // The summary counts them without reading them.
    let summary = read_summary(&path).unwrap().unwrap();
    assert_eq!(summary.messages, items.len() as u64);
    assert_eq!(summary.topics["/rigcal/left/image_raw"], 3);
}

#[test]
fn truncated_files_replay_up_to_the_damage_and_say_where() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("all.mcap");
    let items = sample_items();
    write(&path, &items);
    let bytes = std::fs::read(&path).unwrap();
    let cut_path = dir.path().join("cut.mcap");
    let mut saw_damage = 0;
    // Cut everywhere from just past the header to the end: never a panic,
    // always a prefix of the messages.
    for cut in (9..bytes.len()).step_by(7) {
        std::fs::write(&cut_path, &bytes[..cut]).unwrap();
        match read_recording(&cut_path) {
            Ok(rec) => {
                assert!(rec.items.len() <= items.len());
                assert_eq!(rec.items[..], items[..rec.items.len()], "cut at {cut}");
                if let Some(d) = &rec.damage {
                    saw_damage += 1;
                    assert!(d.contains("stopped"), "{d}");
                }
            }
            Err(e) => assert!(e.to_string().contains("cut.mcap"), "{e}"),
        }
    }
    assert!(saw_damage > 10);
    // A cut file has no summary: only reading it says what it holds.
    std::fs::write(&cut_path, &bytes[..bytes.len() - 3]).unwrap();
    assert_eq!(read_summary(&cut_path).unwrap(), None);
    // A cut in the middle names the last good message.
    std::fs::write(&cut_path, &bytes[..bytes.len() / 2]).unwrap();
    let rec = read_recording(&cut_path).unwrap();
    let d = rec.damage.unwrap();
    assert!(
        d.contains("stopped after message") && d.contains("/rigcal/"),
        "{d}"
    );
}

#[test]
fn wrong_schema_missing_and_foreign_files_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let e = read_recording(&dir.path().join("nope.mcap"))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("nope.mcap") && e.contains("does not exist"),
        "{e}"
    );
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"not an mcap file at all").unwrap();
    let e = read_recording(&junk).unwrap_err().to_string();
    assert!(e.contains("junk.mcap") && e.contains("not an MCAP"), "{e}");

    // A rigcal topic carrying another schema.
    let wrong = dir.path().join("wrong.mcap");
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(&wrong).unwrap(),
    ))
    .unwrap();
    let s = w
        .add_schema("std_msgs/msg/String", "ros2msg", b"string data\n")
        .unwrap();
    let c = w
        .add_channel(s, "/rigcal/left/image_raw", "cdr", &Default::default())
        .unwrap();
    w.write_to_known_channel(
        &mcap::records::MessageHeader {
            channel_id: c,
            sequence: 0,
            log_time: 0,
            publish_time: 0,
        },
        &[0, 1, 0, 0, 1, 0, 0, 0, 0],
    )
    .unwrap();
    w.finish().unwrap();
    drop(w);
    let e = read_recording(&wrong).unwrap_err().to_string();
    assert!(
        e.contains("/rigcal/left/image_raw")
            && e.contains("std_msgs/msg/String")
            && e.contains("sensor_msgs/msg/Image"),
        "{e}"
    );
    // The summary says the same without reading the message.
    let e = read_summary(&wrong).unwrap_err().to_string();
    assert!(
        e.contains("/rigcal/left/image_raw") && e.contains("std_msgs/msg/String"),
        "{e}"
    );
    assert!(read_summary(&junk)
        .unwrap_err()
        .to_string()
        .contains("not an MCAP"));
}

/// Corruption anywhere (flipped bytes, not just a cut): never a panic or an
/// unbounded allocation; the read either fails naming the file or yields
/// messages and, when it stops early, says where.
#[test]
fn corrupted_bytes_anywhere_never_panic() {
    use rand::{Rng, SeedableRng};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("all.mcap");
    write(&path, &sample_items());
    let bytes = std::fs::read(&path).unwrap();
    let bad = dir.path().join("bad.mcap");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let (mut read, mut damaged) = (0, 0);
    // RIGCAL_FUZZ_ROUNDS raises the count for a longer search.
    let rounds = std::env::var("RIGCAL_FUZZ_ROUNDS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1500);
    for _ in 0..rounds {
        let mut b = bytes.clone();
        for _ in 0..rng.random_range(1..=4) {
            let at = rng.random_range(8..b.len());
            // Length fields are the dangerous ones: often write 0xFF runs.
            if rng.random_bool(0.5) {
                let end = (at + 4).min(b.len());
                b[at..end].fill(0xFF);
            } else {
                b[at] ^= 1 << rng.random_range(0..8);
            }
        }
        std::fs::write(&bad, &b).unwrap();
        // The summary of a corrupt file is read or refused, never a panic.
        if let Err(e) = read_summary(&bad) {
            assert!(e.to_string().contains("bad.mcap"), "{e}");
        }
        match read_recording(&bad) {
            Ok(rec) => {
                read += 1;
                if let Some(d) = &rec.damage {
                    damaged += 1;
                    assert!(d.contains("stopped") || d.contains("corrupt"), "{d}");
                }
            }
            Err(e) => assert!(e.to_string().contains("bad.mcap"), "{e}"),
        }
    }
    assert!(
        read > 100 && damaged > 100,
        "read {read}, damaged {damaged}"
    );
}
