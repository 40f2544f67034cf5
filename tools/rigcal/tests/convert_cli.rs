//! `rigcal convert`: the bundled recording is what it makes of the bundled
//! images, and bad input leaves nothing behind.

mod common;
use common::*;

use std::path::Path;
use std::process::Output;

fn convert(args: &[&str]) -> Output {
    rigcal()
        .current_dir(repo())
        .arg("convert")
        .args(args)
        .output()
        .unwrap()
}

/// The command `pipeline.toml`'s header gives, which made the bundled file.
#[test]
fn the_bundled_recording_is_the_conversion_of_the_bundled_images() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("stereo.mcap");
    let o = convert(&[
        "data/opencv-stereo-640x480",
        "--camera",
        "left=left*.jpg",
        "--camera",
        "right=right*.jpg",
        "--pipeline",
        "pipeline.toml",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("26 frames of 2 camera(s)"),
        "{}",
        text(&o)
    );
    let bundled = repo().join("data/opencv-stereo-640x480/stereo.mcap");
    assert!(
        std::fs::read(&out).unwrap() == std::fs::read(&bundled).unwrap(),
        "{} is not what `rigcal convert` makes of the images beside it and \
         pipeline.toml (which it holds as metadata): after changing either, \
         remake it with the command in pipeline.toml's header",
        bundled.display()
    );

    // Byte for byte: every JPEG is in the recording as it is on disk.
    let rec = rigcal_recording::read_recording(&out).unwrap();
    let first = rec
        .items
        .iter()
        .find_map(|i| match i {
            rigcal_recording::ReplayItem::CompressedFrame {
                camera,
                seq: 0,
                format,
                data,
                ..
            } if camera.as_str() == "right" => Some((format.clone(), data.clone())),
            _ => None,
        })
        .unwrap();
    assert_eq!(first.0, "jpeg");
    assert!(
        first.1 == std::fs::read(repo().join("data/opencv-stereo-640x480/right01.jpg")).unwrap()
    );
    let stored = rec.pipeline_toml.unwrap();
    assert_eq!(
        stored,
        std::fs::read_to_string(repo().join("pipeline.toml")).unwrap()
    );
}

#[test]
fn a_truncated_image_is_named_and_an_earlier_recording_is_kept() {
    let dir = tempfile::tempdir().unwrap();
    let images = dir.path().join("images");
    std::fs::create_dir(&images).unwrap();
    let src = repo().join("data/opencv-stereo-640x480");
    std::fs::copy(src.join("left01.jpg"), images.join("cam01.jpg")).unwrap();
    let jpeg = std::fs::read(src.join("left02.jpg")).unwrap();
    std::fs::write(images.join("cam02.jpg"), &jpeg[..jpeg.len() / 2]).unwrap();
    let out = dir.path().join("r.mcap");
    std::fs::write(&out, b"an earlier recording").unwrap();

    let o = convert(&[
        images.to_str().unwrap(),
        "--camera",
        "cam=cam*.jpg",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let t = text(&o);
    assert!(
        t.contains("cam02.jpg") && t.contains("truncated JPEG"),
        "{t}"
    );
    assert!(!t.contains("panicked"), "{t}");
    assert_eq!(std::fs::read(&out).unwrap(), b"an earlier recording");
    let left: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert_eq!(left.len(), 2, "a temporary file was left: {left:?}");

    // No image matches: the camera and pattern are named.
    let o = convert(&[
        images.to_str().unwrap(),
        "--camera",
        "cam=nothing*.png",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(text(&o).contains("nothing*.png"), "{}", text(&o));
    // Not CAMERA=PATTERN.
    let o = convert(&[
        images.to_str().unwrap(),
        "--camera",
        "cam",
        "--out",
        "x.mcap",
    ]);
    assert!(!o.status.success());
    assert!(text(&o).contains("CAMERA=PATTERN"), "{}", text(&o));
}

/// A bag through `--topic`: the bundled recording read as if recorded
/// elsewhere (its compressed image topics mapped to the cameras) converts
/// back to the same frames; wrong maps are errors naming the input.
#[test]
fn a_bag_converts_through_its_topic_map() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("mapped.mcap");
    let bundled = repo().join("data/opencv-stereo-640x480/stereo.mcap");
    let o = convert(&[
        bundled.to_str().unwrap(),
        "--topic",
        "/rigcal/left/image_raw/compressed=left",
        "--topic",
        "/rigcal/right/image_raw/compressed=right",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("26 frames and 0 poses from 2 mapped topic(s)"),
        "{}",
        text(&o)
    );
    let (a, b) = (
        rigcal_recording::read_recording(&bundled).unwrap(),
        rigcal_recording::read_recording(&out).unwrap(),
    );
    assert_eq!(a.items, b.items);

    let fails = |args: &[&str], wants: &[&str]| {
        let o = convert(args);
        let t = text(&o);
        assert!(!o.status.success(), "{args:?}: {t}");
        assert!(!t.contains("panicked"), "{t}");
        for w in wants {
            assert!(t.contains(w), "{args:?}: wanted {w:?} in {t}");
        }
    };
    let x = dir.path().join("x.mcap");
    let x = x.to_str().unwrap();
    let bag = bundled.to_str().unwrap();
    // A topic the bag does not have.
    fails(
        &[
            bag,
            "--topic",
            "/rigcal/left/image_raw/compressed=left",
            "--topic",
            "/camera/color/image_raw=rgb",
            "--out",
            x,
        ],
        &["stereo.mcap", "/camera/color/image_raw", "no message on it"],
    );
    // No camera id.
    fails(
        &[
            bag,
            "--topic",
            "/rigcal/left/image_raw/compressed=Left",
            "--out",
            x,
        ],
        &["\"Left\"", "neither a pose stream"],
    );
    // Images as a pose stream.
    fails(
        &[
            bag,
            "--topic",
            "/rigcal/left/image_raw/compressed=odom",
            "--out",
            x,
        ],
        &["stereo.mcap", "the odom pose stream", "CompressedImage"],
    );
    // --topic on a folder, --camera on a bag.
    fails(
        &[
            "data/opencv-stereo-640x480",
            "--topic",
            "/a=left",
            "--out",
            x,
        ],
        &["--topic maps the topics of an MCAP bag"],
    );
    fails(
        &[bag, "--camera", "left=left*.jpg", "--out", x],
        &["is a file"],
    );
    assert!(!Path::new(x).exists());
}
