//! Bad input: a clear message naming the file, key or node; a non-zero
//! exit; no panic; nothing already written damaged.

use std::time::Duration;

use rigcal_tests::*;

const T: Duration = Duration::from_secs(60);

fn fails(sb: &Sandbox, args: &[&str], expect: &[&str]) -> String {
    let o = sb.run(args, T);
    let log = stderr(&o);
    assert_eq!(
        o.status.code(),
        Some(1),
        "{args:?} must fail with exit 1:\n{log}"
    );
    assert!(!log.contains("panicked"), "{log}");
    for e in expect {
        assert!(log.contains(e), "{args:?}: stderr lacks {e:?}:\n{log}");
    }
    log
}

#[test]
fn bad_pipelines_executables_and_recordings_fail_clearly_without_damage() {
    let sb = Sandbox::new("bad");
    let out = sb.path("out");
    // A result from an earlier, good run must survive every failure below.
    let o = sb.run(&["run", "--out", out.to_str().unwrap()], T);
    assert!(o.status.success(), "{}", stderr(&o));
    let before = read(&out.join("left/calibration.json"));
    let o_s = out.to_str().unwrap();

    let malformed = sb.pipeline(
        "malformed.toml",
        &default_pipeline_with(&[("cols = 9", "cols = 9 9")]),
    );
    fails(
        &sb,
        &["run", malformed.to_str().unwrap(), "--out", o_s],
        &["malformed.toml:", "board.cols"],
    );
    let wrong_type = sb.pipeline(
        "wrong-type.toml",
        &default_pipeline_with(&[("queue_depth = 8", "queue_depth = \"eight\"")]),
    );
    fails(
        &sb,
        &["run", wrong_type.to_str().unwrap(), "--out", o_s],
        &["wrong-type.toml:", "queue_depth", "invalid type"],
    );
    let miswired = sb.pipeline(
        "miswired.toml",
        &default_pipeline_with(&[("result = \"solver/result\"", "result = \"solver/acks\"")]),
    );
    fails(
        &sb,
        &["check", miswired.to_str().unwrap()],
        &["miswired.toml:", "publisher.result", "produces Ack"],
    );

    let no_exe = sb.pipeline(
        "no-exe.toml",
        &default_pipeline_with(&[(
            "kind = \"detector\"",
            "kind = \"detector\"\nexec = \"rigcal-detector-nope\"",
        )]),
    );
    fails(
        &sb,
        &["run", no_exe.to_str().unwrap(), "--out", o_s],
        &["node `detector`", "rigcal-detector-nope", "not found"],
    );

    fails(
        &sb,
        &[
            "run",
            "--recording",
            "/nonexistent/session.mcap",
            "--out",
            o_s,
        ],
        &[
            "node `replay`",
            "/nonexistent/session.mcap",
            "does not exist",
        ],
    );
    let junk = sb.path("junk.mcap");
    std::fs::write(&junk, b"definitely not mcap").unwrap();
    fails(
        &sb,
        &["run", "--recording", junk.to_str().unwrap(), "--out", o_s],
        &["junk.mcap", "not an MCAP"],
    );
    let txt = sb.path("notes.txt");
    std::fs::write(&txt, b"hello").unwrap();
    fails(
        &sb,
        &["run", "--recording", txt.to_str().unwrap(), "--out", o_s],
        &["notes.txt", "neither a folder of images nor an .mcap"],
    );

    // A recording of another schema on a rigcal topic.
    let wrong = sb.path("wrong-schema.mcap");
    {
        let f = std::io::BufWriter::new(std::fs::File::create(&wrong).unwrap());
        let mut w = mcap_writer(f);
        let s = w
            .add_schema("std_msgs/msg/String", "ros2msg", b"string data\n")
            .unwrap();
        let c = w
            .add_channel(s, "/rigcal/left/image_raw", "cdr", &Default::default())
            .unwrap();
        w.write_to_known_channel(&mcap_header(c), &[0, 1, 0, 0, 1, 0, 0, 0, 0])
            .unwrap();
        w.finish().unwrap();
    }
    fails(
        &sb,
        &["run", "--recording", wrong.to_str().unwrap(), "--out", o_s],
        &[
            "wrong-schema.mcap",
            "/rigcal/left/image_raw",
            "std_msgs/msg/String",
        ],
    );

    assert_eq!(
        read(&out.join("left/calibration.json")),
        before,
        "a failed run damaged an earlier result"
    );
    assert!(sb.shm_leftovers().is_empty());
}

fn mcap_writer(
    f: std::io::BufWriter<std::fs::File>,
) -> mcap::Writer<std::io::BufWriter<std::fs::File>> {
    mcap::Writer::new(f).unwrap()
}

fn mcap_header(channel_id: u16) -> mcap::records::MessageHeader {
    mcap::records::MessageHeader {
        channel_id,
        sequence: 0,
        log_time: 0,
        publish_time: 0,
    }
}
