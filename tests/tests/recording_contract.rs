//! A session written by an independent writer from docs/recording.md alone
//! (tests/contract/write_session.py: Python, stdlib only) solves the same
//! through the pipeline (`rigcal run --recording DIR`) and offline
//! (`rigcal solve-session`), and every defect that such sessions found is
//! a clear error or the right result, within a bounded time:
//! images and depth whose `frame_id` is a driver's optical frame, the
//! metadata record after the messages, zstd chunks, sequence numbers left
//! at 0.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use rigcal_tests::*;

/// Bounds every run: a hang fails the test instead of stalling it.
const T: Duration = Duration::from_secs(240);

/// The files a session solve writes for the Python session's one camera.
const RESULT_FILES: [&str; 2] = ["summary.json", "rgb/calibration.json"];

fn write_python_session(sb: &Sandbox) -> PathBuf {
    let dir = sb.path("session");
    let script = repo().join("tests/contract/write_session.py");
    let o = Command::new("python3")
        .arg(&script)
        .arg("--out")
        .arg(&dir)
        .output()
        .expect("python3 runs");
    assert!(
        o.status.success(),
        "{}: {}",
        script.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    println!("{}", String::from_utf8_lossy(&o.stdout).trim());
    dir
}

fn run(sb: &Sandbox, session: &Path, out: &Path) -> std::process::Output {
    sb.run(
        &[
            "run",
            "--recording",
            session.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        T,
    )
}

fn solve_session(sb: &Sandbox, recording: &Path, out: &Path) -> std::process::Output {
    sb.run(
        &[
            "solve-session",
            "--recording",
            recording.to_str().unwrap(),
            "--recorded-corners",
            "--out",
            out.to_str().unwrap(),
        ],
        T,
    )
}

/// The bytes of each result file, with where they differ when they do.
fn same_results(a: &Path, b: &Path) -> Result<(), String> {
    compare_results(a, b, false)
}

/// [`same_results`] for results of two different recordings of the same
/// messages: each calibration.json's provenance names its own recording,
/// everything else must be byte-identical.
fn same_results_but_provenance(a: &Path, b: &Path) -> Result<(), String> {
    compare_results(a, b, true)
}

fn without_provenance(bytes: Vec<u8>) -> Vec<u8> {
    let mut v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
    if let Some(o) = v.as_object_mut() {
        o.shift_remove("provenance");
    }
    (serde_json::to_string_pretty(&v).unwrap() + "\n").into_bytes()
}

fn compare_results(a: &Path, b: &Path, ignore_provenance: bool) -> Result<(), String> {
    let mut diffs = Vec::new();
    for f in RESULT_FILES {
        let (mut x, mut y) = (read(&a.join(f)), read(&b.join(f)));
        if ignore_provenance && f.ends_with("calibration.json") {
            (x, y) = (without_provenance(x), without_provenance(y));
        }
        if x != y {
            let line = String::from_utf8_lossy(&x)
                .lines()
                .zip(String::from_utf8_lossy(&y).lines())
                .enumerate()
                .find(|(_, (l, r))| l != r)
                .map(|(i, (l, r))| format!("line {}: {l:?} vs {r:?}", i + 1))
                .unwrap_or_else(|| "lengths differ".into());
            diffs.push(format!("{f}: {line}"));
        }
    }
    if diffs.is_empty() {
        Ok(())
    } else {
        Err(diffs.join("\n"))
    }
}

/// Rewrites a recording message by message with the mcap crate: `options`
/// for the container, `sequence` to renumber.
fn rewrite(src: &Path, dst: &Path, options: mcap::WriteOptions, sequence: impl Fn(u32) -> u32) {
    let bytes = read(src);
    let mut w = options
        .profile("ros2")
        .create(std::io::BufWriter::new(std::fs::File::create(dst).unwrap()))
        .unwrap();
    let (info, _) = rigcal_recording::open_recording(src).unwrap();
    w.write_metadata(&mcap::records::Metadata {
        name: "rigcal".into(),
        metadata: info.metadata,
    })
    .unwrap();
    let mut channels = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let c = *channels.entry(m.channel.id).or_insert_with(|| {
            let s = m.channel.schema.as_ref().unwrap();
            let sid = w.add_schema(&s.name, &s.encoding, &s.data).unwrap();
            w.add_channel(sid, &m.channel.topic, "cdr", &BTreeMap::new())
                .unwrap()
        });
        let header = mcap::records::MessageHeader {
            channel_id: c,
            sequence: sequence(m.sequence),
            log_time: m.log_time,
            publish_time: m.publish_time,
        };
        w.write_to_known_channel(&header, &m.data).unwrap();
    }
    w.finish().unwrap();
}

/// The session of an independent writer: the topic names the camera
/// (corners with `frame_id` `camera_color_optical_frame` on
/// /rigcal/rgb/corners, depth with `camera_depth_optical_frame`), the
/// metadata record comes after the messages and there is no summary. Both
/// commands solve it, to the same bytes.
#[test]
fn a_session_written_from_the_doc_alone_solves_the_same_both_ways() {
    let sb = Sandbox::new("pysession");
    let dir = write_python_session(&sb);
    let a = sb.path("run");
    let o = run(&sb, &dir, &a);
    let log = stderr(&o);
    assert!(o.status.success(), "{log}");
    let b = sb.path("solve");
    let o = solve_session(&sb, &dir.join("session.mcap"), &b);
    assert!(o.status.success(), "{}", stderr(&o));
    println!("{}", String::from_utf8_lossy(&o.stdout));
    if let Err(d) = same_results(&a, &b) {
        panic!("the pipeline and solve-session disagree on the Python session:\n{d}");
    }
    // The robot context and the depth were used: every camera-to-base
    // method ran, and the views are numbered by their frames.
    let summary: serde_json::Value =
        serde_json::from_slice(&read(&a.join("summary.json"))).unwrap();
    for method in ["paper", "se3", "fused"] {
        assert!(
            summary["extrinsics"]
                .as_array()
                .unwrap()
                .iter()
                .any(|e| e["method"] == method && e["child"] == "camera_rgb"),
            "no {method} in {summary:#}"
        );
    }
    let rgb: serde_json::Value =
        serde_json::from_slice(&read(&a.join("rgb/calibration.json"))).unwrap();
    let names: Vec<&str> = rgb["views"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v["name"].as_str().unwrap())
        .collect();
    assert_eq!(names.len(), 30, "{names:?}");
    assert_eq!((names[0], names[29]), ("rgb-0000", "rgb-0029"));

    // The same session in zstd chunks (rosbag2's default) solves to the
    // same bytes both ways.
    let zstd = sb.path("zstd");
    std::fs::create_dir_all(&zstd).unwrap();
    std::fs::copy(dir.join("pipeline.toml"), zstd.join("pipeline.toml")).unwrap();
    rewrite(
        &dir.join("session.mcap"),
        &zstd.join("session.mcap"),
        mcap::WriteOptions::new().compression(Some(mcap::Compression::Zstd)),
        |s| s,
    );
    let c = sb.path("run-zstd");
    let o = run(&sb, &zstd, &c);
    assert!(o.status.success(), "{}", stderr(&o));
    let d = sb.path("solve-zstd");
    let o = solve_session(&sb, &zstd.join("session.mcap"), &d);
    assert!(o.status.success(), "{}", stderr(&o));
    for out in [&c, &d] {
        if let Err(diff) = same_results_but_provenance(&a, out) {
            panic!(
                "{}: the zstd copy solves differently:\n{diff}",
                out.display()
            );
        }
    }
}

/// Sequence numbers all left at 0: both commands fail, naming the stream,
/// the message and the rule, instead of solving one view (`run`) or
/// naming every view `rgb-0000` (`solve-session`).
#[test]
fn sequence_numbers_left_at_zero_fail_both_commands_clearly() {
    let sb = Sandbox::new("seqzero");
    let dir = write_python_session(&sb);
    let zero = sb.path("zero");
    std::fs::create_dir_all(&zero).unwrap();
    std::fs::copy(dir.join("pipeline.toml"), zero.join("pipeline.toml")).unwrap();
    rewrite(
        &dir.join("session.mcap"),
        &zero.join("session.mcap"),
        mcap::WriteOptions::new()
            .use_chunks(false)
            .compression(None),
        |_| 0,
    );
    let o = run(&sb, &zero, &sb.path("run"));
    let log = stderr(&o);
    assert!(!o.status.success(), "{log}");
    assert!(
        log.contains("session.mcap")
            && log.contains("sequence number 0")
            && log.contains("Sequence numbers"),
        "{log}"
    );
    assert!(!log.contains("panicked"), "{log}");
    let o = solve_session(&sb, &zero.join("session.mcap"), &sb.path("solve"));
    let log = stderr(&o);
    assert!(!o.status.success(), "{log}");
    // Corners, lift states and commands carry their own numbers; the
    // depth frames are the first stream whose MCAP sequence repeats.
    assert!(
        log.contains("/rigcal/depth/image_raw") && log.contains("sequence number 0"),
        "{log}"
    );
}
