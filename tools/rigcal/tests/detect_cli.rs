//! `rigcal detect` on bad input: every image gets its own clear line, the
//! exit is non-zero only when nothing could be read, and nothing panics.

mod common;
use common::*;

use std::path::{Path, PathBuf};
use std::process::Output;

fn detect(args: &[&str], images: &[&Path]) -> Output {
    rigcal()
        .arg("detect")
        .args(args)
        .args(images)
        .output()
        .unwrap()
}

/// The line `rigcal detect` printed about `image`.
fn line_about<'a>(out: &'a str, image: &Path) -> &'a str {
    let name = image.to_str().unwrap();
    out.lines()
        .find(|l| l.starts_with(name))
        .unwrap_or_else(|| panic!("no line about {name}:\n{out}"))
}

#[test]
fn bad_images_are_named_one_by_one_and_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let path = |n: &str| dir.path().join(n);
    let good = repo().join("data/opencv-stereo-640x480/left01.jpg");
    std::fs::write(path("empty.png"), b"").unwrap();
    std::fs::write(path("notes.jpg"), b"not an image\n").unwrap();
    let jpeg = std::fs::read(&good).unwrap();
    std::fs::write(path("truncated.jpg"), &jpeg[..jpeg.len() / 3]).unwrap();
    image::GrayImage::from_pixel(1, 1, image::Luma([128]))
        .save(path("one.png"))
        .unwrap();
    // 16k x 16k, flat: a huge frame without a board.
    image::GrayImage::from_pixel(16_384, 16_384, image::Luma([128]))
        .save(path("huge.png"))
        .unwrap();
    let images = [
        path("empty.png"),
        path("notes.jpg"),
        path("truncated.jpg"),
        path("one.png"),
        path("huge.png"),
        good.clone(),
    ];
    let refs: Vec<&Path> = images.iter().map(PathBuf::as_path).collect();
    let o = detect(&["--board", "9x6"], &refs);
    let out = text(&o);
    assert!(o.status.success(), "some images were readable:\n{out}");
    assert!(!out.contains("panicked"), "{out}");
    assert!(line_about(&out, &path("empty.png")).contains("unreadable"));
    assert!(line_about(&out, &path("notes.jpg")).contains("unreadable"));
    // A truncated JPEG is refused, not decoded with grey filling the
    // missing rows (a board in the half that is there would be "found").
    assert!(
        line_about(&out, &path("truncated.jpg")).contains("truncated JPEG"),
        "{out}"
    );
    assert!(line_about(&out, &path("one.png")).contains("too small"));
    assert!(line_about(&out, &path("huge.png")).contains("not found"));
    assert!(line_about(&out, &good).contains("found 54/54"));

    // Nothing readable: non-zero, and said so.
    let o = detect(
        &["--board", "9x6"],
        &[&path("empty.png"), &path("notes.jpg")],
    );
    assert!(!o.status.success());
    assert!(text(&o).contains("no image could be read"), "{}", text(&o));
}

#[test]
fn a_board_larger_than_requested_is_not_labelled_as_the_smaller_one() {
    let good = repo().join("data/opencv-stereo-640x480/left01.jpg");
    let o = detect(&["--board", "7x5", "--json"], &[&good]);
    assert!(o.status.success(), "{}", text(&o));
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let view = &doc["views"][0];
    assert_eq!(view["found"], false, "{view}");
    assert!(
        view["corners"]
            .as_array()
            .unwrap()
            .iter()
            .all(|c| c.is_null()),
        "a 9x6 board must not give 7x5 corners: {view}"
    );
    let o = detect(&["--board", "7x5"], &[&good]);
    assert!(
        text(&o).contains("more corners than requested"),
        "{}",
        text(&o)
    );
    // A board size that cannot be.
    let o = detect(&["--board", "1x6"], &[&good]);
    assert!(!o.status.success());
    assert!(text(&o).contains("board"), "{}", text(&o));
}
