//! Bags recorded elsewhere (issue 12, "Bags"): a robot bag written by
//! tools nobody here wrote (tests/python/bags.py: rosbags' Jazzy message
//! definitions, mcap-ros2-support's CDR, the Python mcap writer's zstd and
//! lz4 chunks, MCAP sequence numbers left at 0), with a robot's topic
//! names and raw `sensor_msgs/msg/Image` frames of the bundled OpenCV
//! stereo images, calibrates through the replay node's `topics` map to the
//! same numbers as the bundled recording of the same images. The official
//! Python mcap reader decodes our own recordings (the bundled one, what
//! `rigcal convert` makes of the bags, and a recorder's recording of a run
//! with its `rigcal_msgs` types) to the values written. Bad bags (a
//! truncated one, a map naming a topic the bag lacks, a camera not in
//! `[[cameras]]` or of the wrong type, an encoding rigcal does not read)
//! are errors that name the topic or the file; nothing panics.
//!
//! The frames: each JPEG decoded once here, by the decoder rigcal itself
//! uses (the `image` crate), and handed to the Python writer as PGM, so
//! both recordings carry the very same pixels.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use rigcal_tests::*;

const T: Duration = Duration::from_secs(240);
const TEST: &str = "foreign_bags";

/// The test venv's Python, checked to have the bag packages: under CI a
/// venv without them fails the test (as a missing venv does), elsewhere
/// the test is skipped, saying so.
fn bag_python() -> Option<PathBuf> {
    let py = test_python(TEST)?;
    let o = Command::new(&py)
        .args(["-c", "import mcap, mcap_ros2, rosbags, zstandard, lz4"])
        .output()
        .expect("the test venv's python runs");
    if o.status.success() {
        return Some(py);
    }
    assert!(
        std::env::var_os("CI").is_none(),
        "{TEST}: {} lacks the bag packages ({}); .ci/python-venv installs them",
        py.display(),
        stderr(&o).trim()
    );
    eprintln!(
        "{TEST}: skipped: {} lacks mcap, mcap-ros2-support or rosbags; run .ci/python-venv",
        py.display()
    );
    None
}

fn python(py: &Path, args: &[&str]) -> std::process::Output {
    let script = repo().join("tests/python/bags.py");
    Command::new(py)
        .arg(&script)
        .args(args)
        .output()
        .expect("the test venv's python runs")
}

fn python_ok(py: &Path, args: &[&str]) {
    let o = python(py, args);
    assert!(
        o.status.success(),
        "bags.py {args:?}: {}{}",
        String::from_utf8_lossy(&o.stdout),
        stderr(&o)
    );
    println!("{}", String::from_utf8_lossy(&o.stdout).trim());
}

/// The bundled images as 8-bit PGMs, decoded as rigcal decodes them.
fn frames(sb: &Sandbox) -> PathBuf {
    let dir = sb.path("frames");
    std::fs::create_dir_all(&dir).unwrap();
    let data = repo().join("data/opencv-stereo-640x480");
    for e in std::fs::read_dir(&data).unwrap().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(stem) = name.strip_suffix(".jpg") else {
            continue;
        };
        let img = image::load_from_memory(&read(&e.path())).unwrap();
        // Grayscale JPEGs: rigcal-imageio takes them as luma, unconverted.
        assert!(!img.color().has_color(), "{name} is not grayscale");
        let g = img.to_luma8();
        let mut pgm = format!("P5\n{} {}\n255\n", g.width(), g.height()).into_bytes();
        pgm.extend_from_slice(g.as_raw());
        std::fs::write(dir.join(format!("{stem}.pgm")), pgm).unwrap();
    }
    dir
}

fn write_bag(py: &Path, sb: &Sandbox, frames: &Path, name: &str, extra: &[&str]) -> PathBuf {
    let bag = sb.path(&format!("{name}.mcap"));
    let manifest = sb.path(&format!("{name}.json"));
    let mut args = vec![
        "write",
        "--frames",
        frames.to_str().unwrap(),
        "--out",
        bag.to_str().unwrap(),
        "--manifest",
        manifest.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    python_ok(py, &args);
    bag
}

/// The default pipeline with the bag as source and its topic map.
fn bag_pipeline(bag: &Path, topics: &str, left_bytes: u32) -> String {
    default_pipeline_with(&[
        (
            "pace = \"lockstep\", ack_timeout_ms = 1500 }",
            &format!("pace = \"lockstep\", ack_timeout_ms = 1500, topics = {topics} }}"),
        ),
        (
            "outputs.left = { type = \"Frame\", max_bytes = 307200,",
            &format!("outputs.left = {{ type = \"Frame\", max_bytes = {left_bytes},"),
        ),
    ])
    .replace(
        &repo().join(BUNDLED_RECORDING).display().to_string(),
        &bag.display().to_string(),
    )
}

const TOPICS: &str = r#"{ "/camera/color/image_raw" = "left", "/camera/infra1/image_raw" = "right", "/odom" = "odom", "/amcl_pose" = "map" }"#;
/// For a bag whose poses are on /tf: no topic names a pose stream, so both
/// come from /tf.
const CAMERA_TOPICS: &str =
    r#"{ "/camera/color/image_raw" = "left", "/camera/infra1/image_raw" = "right" }"#;

fn without_provenance(bytes: Vec<u8>) -> Vec<u8> {
    let mut v: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
    if let Some(o) = v.as_object_mut() {
        o.shift_remove("provenance");
    }
    (serde_json::to_string_pretty(&v).unwrap() + "\n").into_bytes()
}

fn numbers(v: &serde_json::Value, key: &str) -> Vec<f64> {
    fn flat(v: &serde_json::Value, out: &mut Vec<f64>) {
        match v {
            serde_json::Value::Array(a) => a.iter().for_each(|x| flat(x, out)),
            x => out.push(x.as_f64().unwrap()),
        }
    }
    let mut out = Vec::new();
    flat(&v[key], &mut out);
    out
}

/// The calibration of each camera in `out` equals `reference`'s: K and the
/// distortion to 1e-9 relative, and the whole file but its provenance
/// (which names the recording) byte for byte.
fn same_calibration(what: &str, reference: &Path, out: &Path) {
    for cam in ["left", "right"] {
        let (a, b) = (
            read(&reference.join(cam).join("calibration.json")),
            read(&out.join(cam).join("calibration.json")),
        );
        let (va, vb): (serde_json::Value, serde_json::Value) = (
            serde_json::from_slice(&a).unwrap(),
            serde_json::from_slice(&b).unwrap(),
        );
        for key in ["camera_matrix", "distortion"] {
            let (x, y) = (numbers(&va, key), numbers(&vb, key));
            assert_eq!(x.len(), y.len(), "{what} {cam} {key}");
            let worst = x
                .iter()
                .zip(&y)
                .map(|(p, q)| {
                    if *p == 0.0 {
                        q.abs()
                    } else {
                        ((p - q) / p).abs()
                    }
                })
                .fold(0.0, f64::max);
            println!("{what} {cam} {key}: largest relative difference {worst:e}");
            assert!(worst <= 1e-9, "{what} {cam} {key}: {x:?} vs {y:?}");
        }
        assert!(
            without_provenance(a) == without_provenance(b),
            "{what} {cam}: calibration.json differs from the bundled recording's beyond its provenance"
        );
    }
}

#[test]
fn robot_bags_calibrate_like_our_recording_and_the_python_reader_reads_ours() {
    let Some(py) = bag_python() else { return };
    let sb = Sandbox::new("bags");
    let frames = frames(&sb);

    // The official reader on the bundled recording.
    python_ok(
        &py,
        &[
            "check-stereo",
            "--recording",
            repo().join(BUNDLED_RECORDING).to_str().unwrap(),
            "--images",
            repo().join("data/opencv-stereo-640x480").to_str().unwrap(),
        ],
    );

    let reference = sb.path("reference");
    let o = sb.run(
        &["run", "pipeline.toml", "--out", reference.to_str().unwrap()],
        T,
    );
    assert!(o.status.success(), "{}", stderr(&o));

    // (name, writer options, left frame bytes)
    let variants: [(&str, &[&str], u32); 3] = [
        (
            "zstd-mono8-topics",
            &[
                "--compression",
                "zstd",
                "--encoding",
                "mono8",
                "--poses",
                "topics",
            ],
            307200,
        ),
        (
            "lz4-rgb8-tf",
            &[
                "--compression",
                "lz4",
                "--encoding",
                "rgb8",
                "--poses",
                "tf",
            ],
            921600,
        ),
        (
            "zstd-yuv422-tf",
            &[
                "--compression",
                "zstd",
                "--encoding",
                "yuv422",
                "--poses",
                "tf",
            ],
            614400,
        ),
    ];
    for (i, (name, extra, left_bytes)) in variants.iter().enumerate() {
        let bag = write_bag(&py, &sb, &frames, name, extra);
        let topics = if name.ends_with("-topics") {
            TOPICS
        } else {
            CAMERA_TOPICS
        };
        // The topic map in the pipeline: rigcal run PIPELINE --recording BAG.
        // (yuv422 only converts here: two pipeline runs show the rest.)
        if i < 2 {
            let pipeline = sb.pipeline(
                &format!("{name}.toml"),
                &bag_pipeline(&bag, topics, *left_bytes),
            );
            let out = sb.path(&format!("out-{name}"));
            let o = sb.run(
                &[
                    "run",
                    pipeline.to_str().unwrap(),
                    "--recording",
                    bag.to_str().unwrap(),
                    "--out",
                    out.to_str().unwrap(),
                ],
                T,
            );
            assert!(o.status.success(), "{name}: {}", stderr(&o));
            same_calibration(name, &reference, &out);
        }
        // The same map for rigcal convert; the official reader decodes the
        // recording it makes to the values the bag held.
        // With poses on /tf no topic names a pose stream, so both come
        // from /tf.
        let converted = sb.path(&format!("{name}-converted.mcap"));
        let mut args = vec![
            "convert",
            bag.to_str().unwrap(),
            "--topic",
            "/camera/color/image_raw=left",
            "--topic",
            "/camera/infra1/image_raw=right",
        ];
        if name.ends_with("-topics") {
            args.extend(["--topic", "/odom=odom", "--topic", "/amcl_pose=map"]);
        }
        args.extend(["--out", converted.to_str().unwrap()]);
        let o = sb.run(&args, T);
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        println!("{}", String::from_utf8_lossy(&o.stdout).trim());
        python_ok(
            &py,
            &[
                "check-converted",
                "--recording",
                converted.to_str().unwrap(),
                "--manifest",
                sb.path(&format!("{name}.json")).to_str().unwrap(),
            ],
        );
    }
}

#[test]
fn bad_bags_are_clear_errors_naming_the_topic_or_the_file() {
    let Some(py) = bag_python() else { return };
    let sb = Sandbox::new("badbags");
    let frames = frames(&sb);
    let bag = write_bag(&py, &sb, &frames, "good", &["--compression", "zstd"]);

    // A camera mapped to a topic of odometry: refused before anything runs.
    let topics = r#"{ "/odom" = "left", "/camera/infra1/image_raw" = "right" }"#;
    let pipeline = sb.pipeline("odom-as-camera.toml", &bag_pipeline(&bag, topics, 307200));
    let o = sb.run(
        &[
            "run",
            pipeline.to_str().unwrap(),
            "--out",
            sb.path("o1").to_str().unwrap(),
        ],
        T,
    );
    let e = stderr(&o);
    println!("odom as a camera: {e}");
    assert!(!o.status.success());
    assert!(
        e.contains("/odom")
            && e.contains("camera `left`")
            && e.contains("nav_msgs/msg/Odometry")
            && e.contains("good.mcap"),
        "{e}"
    );
    assert!(!e.contains("panicked"), "{e}");

    // A topic the bag does not have (the robot has no second infrared
    // camera): refused before anything runs, naming it.
    let topics = TOPICS.replace("infra1", "infra2");
    let pipeline = sb.pipeline("missing-topic.toml", &bag_pipeline(&bag, &topics, 307200));
    let o = sb.run(
        &[
            "run",
            pipeline.to_str().unwrap(),
            "--out",
            sb.path("o2").to_str().unwrap(),
        ],
        T,
    );
    let e = stderr(&o);
    println!("missing topic: {e}");
    assert!(!o.status.success());
    assert!(
        e.contains("good.mcap")
            && e.contains("names /camera/infra2/image_raw (as camera `right`)")
            && e.contains("no message on it"),
        "{e}"
    );
    assert!(!e.contains("panicked"), "{e}");

    // A topic mapped to no camera of the pipeline: rigcal check and rigcal
    // run name the key.
    let pipeline = sb.pipeline(
        "unknown-camera.toml",
        &bag_pipeline(&bag, r#"{ "/camera/color/image_raw" = "rgb" }"#, 307200),
    );
    for command in ["check", "run"] {
        let o = sb.run(&[command, pipeline.to_str().unwrap()], T);
        let e = format!("{}{}", String::from_utf8_lossy(&o.stdout), stderr(&o));
        println!("unknown camera, rigcal {command}: {e}");
        assert!(!o.status.success());
        assert!(
            e.contains("replay.params.topics.\"/camera/color/image_raw\"")
                && e.contains("camera `rgb` is not in"),
            "{e}"
        );
    }

    let convert = |bag: &Path, out: &str| {
        sb.run(
            &[
                "convert",
                bag.to_str().unwrap(),
                "--topic",
                "/camera/color/image_raw=left",
                "--out",
                sb.path(out).to_str().unwrap(),
            ],
            T,
        )
    };

    // An encoding rigcal does not read.
    let bayer = write_bag(&py, &sb, &frames, "bayer", &["--encoding", "bayer_rggb8"]);
    let o = convert(&bayer, "bayer-converted.mcap");
    let e = stderr(&o);
    println!("bayer: {e}");
    assert!(!o.status.success());
    assert!(
        e.contains("bayer.mcap")
            && e.contains("/camera/color/image_raw")
            && e.contains("bayer_rggb8"),
        "{e}"
    );
    assert!(!sb.path("bayer-converted.mcap").exists());
    let pipeline = sb.pipeline("bayer.toml", &bag_pipeline(&bayer, TOPICS, 307200));
    let o = sb.run(
        &[
            "run",
            pipeline.to_str().unwrap(),
            "--out",
            sb.path("o3").to_str().unwrap(),
        ],
        T,
    );
    let e = stderr(&o);
    println!("bayer, replayed: {e}");
    assert!(!o.status.success());
    // The bag stays what it is: no restart replays it again.
    assert!(!e.contains("restarting node `replay`"), "{e}");
    assert!(
        e.contains("bayer.mcap")
            && e.contains("/camera/color/image_raw")
            && e.contains("bayer_rggb8"),
        "{e}"
    );
    assert!(!e.contains("panicked"), "{e}");

    // A truncated bag: convert refuses it, naming where it stopped; replay
    // replays up to the cut and says so.
    let bytes = read(&bag);
    let cut = sb.path("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let o = convert(&cut, "cut-converted.mcap");
    let e = stderr(&o);
    println!("truncated: {e}");
    assert!(!o.status.success());
    assert!(e.contains("cut.mcap") && e.contains("damaged"), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    let pipeline = sb.pipeline("cut.toml", &bag_pipeline(&cut, TOPICS, 307200));
    let out = sb.path("out-cut");
    let o = sb.run(
        &[
            "run",
            pipeline.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        T,
    );
    let e = stderr(&o);
    println!("truncated, replayed: status {:?}: {e}", o.status.code());
    assert!(
        e.contains("cut.mcap") && e.contains("replayed up to the damage"),
        "{e}"
    );
    assert!(!e.contains("panicked"), "{e}");
}

/// The official reader decodes what our recorder writes of a run, its own
/// `rigcal_msgs/msg/*` types included (from the schema texts the recording
/// carries), to the values our reader reads back: every corner of every
/// frame, every result document byte for byte, and the CameraInfo K of
/// each camera's calibration.json.
#[test]
fn the_python_reader_decodes_our_recorded_corners_results_and_camera_info() {
    let Some(py) = bag_python() else { return };
    let sb = Sandbox::new("pydump");
    let rec = sb.path("run.mcap");
    let mut text = default_pipeline_with(&[]);
    text += &format!(
        "\n[nodes.recorder]\nkind = \"recorder\"\nparams = {{ path = {:?} }}\ninputs = {{ corners = \"detector/corners\", result = \"solver/result\", left = \"replay/left\", right = \"replay/right\" }}\n",
        rec.display().to_string()
    );
    let p = sb.pipeline("p.toml", &text);
    let out = sb.path("out");
    let o = sb.run_pipeline(&p, &out, T);
    assert!(o.status.success(), "{}", stderr(&o));

    let o = python(&py, &["dump", "--recording", rec.to_str().unwrap()]);
    assert!(o.status.success(), "bags.py dump: {}", stderr(&o));
    let lines: Vec<serde_json::Value> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    // By topic and sequence: our reader drops a resend the recorder caught.
    let by_key: std::collections::BTreeMap<(String, u64), &serde_json::Value> = lines
        .iter()
        .map(|l| {
            let key = (
                l["topic"].as_str().unwrap().to_string(),
                l["sequence"].as_u64().unwrap(),
            );
            (key, l)
        })
        .collect();
    let stamp = |m: &serde_json::Value| {
        m["header"]["stamp"]["sec"].as_u64().unwrap() * 1_000_000_000
            + m["header"]["stamp"]["nanosec"].as_u64().unwrap()
    };
    let ours = rigcal_recording::read_recording(&rec).unwrap();
    assert_eq!(ours.damage, None);
    let (mut frames, mut corners, mut results) = (0, 0, 0);
    for item in &ours.items {
        match item {
            rigcal_recording::ReplayItem::Frame { header, pixels } => {
                let topic = format!("/rigcal/{}/image_raw", header.camera_id);
                let l = by_key[&(topic.clone(), header.seq)];
                let m = &l["msg"];
                assert_eq!(l["schema"], "sensor_msgs/msg/Image");
                assert_eq!(stamp(m), header.stamp_ns, "{topic} #{}", header.seq);
                assert_eq!(
                    (&m["width"], &m["height"], &m["step"], &m["encoding"]),
                    (
                        &header.width.into(),
                        &header.height.into(),
                        &header.stride.into(),
                        &"mono8".into()
                    )
                );
                assert_eq!(m["data"]["len"], pixels.len());
                assert_eq!(m["data"]["crc32"], crc32(pixels), "{topic} #{}", header.seq);
                frames += 1;
            }
            rigcal_recording::ReplayItem::Corners(c) => {
                let topic = format!("/rigcal/{}/corners", c.camera_id);
                let l = by_key[&(topic.clone(), c.frame_seq)];
                let m = &l["msg"];
                assert_eq!(l["schema"], "rigcal_msgs/msg/Corners");
                assert_eq!(stamp(m), c.stamp_ns, "{topic} #{}", c.frame_seq);
                assert_eq!(m["frame_seq"], c.frame_seq);
                assert_eq!(
                    (&m["image_width"], &m["image_height"]),
                    (&c.image_width.into(), &c.image_height.into())
                );
                assert_eq!(
                    (&m["board_cols"], &m["board_rows"]),
                    (&c.board_cols.into(), &c.board_rows.into())
                );
                assert_eq!(m["found"], c.found != 0);
                assert_eq!(m["partial"], c.partial != 0);
                assert_eq!(m["count"], c.count);
                assert_eq!(m["sharpness"].as_f64().unwrap(), c.sharpness as f64);
                let n = (c.board_cols * c.board_rows) as usize;
                let got = m["corners"].as_array().unwrap();
                assert_eq!(got.len(), n, "{topic} #{}", c.frame_seq);
                for (g, k) in got.iter().zip(&c.corners[..n]) {
                    assert_eq!(
                        (
                            g["x"].as_f64().unwrap(),
                            g["y"].as_f64().unwrap(),
                            g["quality"].as_f64().unwrap(),
                            g["valid"].as_bool().unwrap()
                        ),
                        (k.x, k.y, k.quality as f64, k.valid != 0),
                        "{topic} #{}",
                        c.frame_seq
                    );
                }
                corners += 1;
            }
            rigcal_recording::ReplayItem::Result { header, document } => {
                let l = lines
                    .iter()
                    .find(|l| {
                        l["schema"] == "rigcal_msgs/msg/CalibrationResult"
                            && l["msg"]["seq"] == header.seq
                            && l["msg"]["flags"] == header.flags
                            && l["topic"]
                                .as_str()
                                .unwrap()
                                .contains(header.camera_id.as_str())
                    })
                    .unwrap_or_else(|| panic!("no result {header:?} in the dump"));
                let m = &l["msg"];
                assert_eq!(stamp(m), header.stamp_ns);
                assert_eq!(m["ok"], header.ok != 0);
                let text = m["document"]["text"].as_str().unwrap();
                assert_eq!(text.as_bytes(), &document[..]);
                results += 1;
            }
            other => panic!("the recorder recorded only frames, corners and results: {other:?}"),
        }
    }
    let mut per_topic = std::collections::BTreeMap::<&str, usize>::new();
    for l in &lines {
        *per_topic.entry(l["topic"].as_str().unwrap()).or_default() += 1;
    }
    println!("dumped: {per_topic:?}");
    // 13 views of each camera (the recorder also takes the frames, so
    // replay waits for it, and it misses none of the corners either); a
    // result per camera and the summary.
    assert_eq!((frames, corners), (26, 26));
    assert!(results >= 3, "{results} results");
    // CameraInfo, beside each result: K as in calibration.json.
    for cam in ["left", "right"] {
        let cal: serde_json::Value =
            serde_json::from_slice(&read(&out.join(cam).join("calibration.json"))).unwrap();
        let info = lines
            .iter()
            .rev()
            .find(|l| l["topic"] == format!("/rigcal/{cam}/camera_info"))
            .unwrap_or_else(|| panic!("no camera_info of {cam}"));
        assert_eq!(info["schema"], "sensor_msgs/msg/CameraInfo");
        assert_eq!(
            numbers(&info["msg"], "k"),
            numbers(&cal, "camera_matrix"),
            "{cam}"
        );
        assert_eq!(
            numbers(&info["msg"], "d"),
            numbers(&cal, "distortion"),
            "{cam}"
        );
    }
    println!(
        "python mcap reader: {} messages decoded, {frames} frames, {corners} corners and {results} results as our reader reads them",
        lines.len()
    );
}

/// CRC-32 (IEEE, as Python's `zlib.crc32`).
fn crc32(data: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in data {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 {
                (c >> 1) ^ 0xEDB8_8320
            } else {
                c >> 1
            };
        }
    }
    !c
}
