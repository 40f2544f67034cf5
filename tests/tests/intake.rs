//! One intake: `rigcal run` and `rigcal solve-session` give byte-identical
//! files on the same recording (the solver params the recording's pipeline
//! carries included), and a recording damaged before its first message
//! ends the run with a clear error instead of hanging.

use std::path::Path;
use std::time::Duration;

use rigcal_tests::*;

const T: Duration = Duration::from_secs(300);

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    for e in walk(dir) {
        let rel = e.strip_prefix(dir).unwrap().to_string_lossy().into_owned();
        if rel.starts_with(".run") {
            continue;
        }
        out.push((rel, std::fs::read(&e).unwrap()));
    }
    out.sort();
    out
}

fn walk(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut v = Vec::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            v.extend(walk(&p));
        } else {
            v.push(p);
        }
    }
    v
}

/// The bundled stereo recording remade with the default pipeline whose
/// solver params are `params`, then solved both ways.
fn stereo_both_ways(tag: &str, params: &str) {
    let sb = Sandbox::new(tag);
    let text = std::fs::read_to_string(repo().join("pipeline.toml"))
        .unwrap()
        .replace("params = { model = \"brown5\" }", params)
        .replace(
            "data/opencv-stereo-640x480/stereo.mcap",
            sb.path("stereo.mcap").to_str().unwrap(),
        );
    let pipeline = sb.pipeline("pipeline.toml", &text);
    let rec = sb.path("stereo.mcap");
    let o = sb.run(
        &[
            "convert",
            "data/opencv-stereo-640x480",
            "--camera",
            "left=left*.jpg",
            "--camera",
            "right=right*.jpg",
            "--pipeline",
            pipeline.to_str().unwrap(),
            "--out",
            rec.to_str().unwrap(),
        ],
        T,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let run_out = sb.path("run");
    let o = sb.run_pipeline(&pipeline, &run_out, T);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let solve_out = sb.path("solve");
    let o = sb.run(
        &[
            "solve-session",
            "--recording",
            rec.to_str().unwrap(),
            "--out",
            solve_out.to_str().unwrap(),
        ],
        T,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (a, b) = (files(&run_out), files(&solve_out));
    assert!(!a.is_empty());
    assert_eq!(
        a.iter().map(|f| &f.0).collect::<Vec<_>>(),
        b.iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    for (x, y) in a.iter().zip(&b) {
        let run_bytes = if x.0.ends_with("calibration.json") {
            without_pipeline_file(&x.1, &pipeline, &y.1)
        } else {
            x.1.clone()
        };
        assert!(
            run_bytes == y.1,
            "{tag}: {} differs between run and solve-session",
            x.0
        );
    }
    println!("{tag}: {} files byte-identical", a.len());
}

/// The run's calibration.json without `provenance.pipeline`, checked to
/// name `pipeline`, the file it followed. `rigcal run PIPELINE` follows a
/// file, `solve-session --recording` (no `--pipeline`) the pipeline the
/// recording carries, which has no file: the provenance says so truthfully
/// and is the only difference allowed. The text followed must be the same
/// (`pipeline_text`, compared with the rest of the file byte for byte).
fn without_pipeline_file(run: &[u8], pipeline: &Path, solve: &[u8]) -> Vec<u8> {
    let mut v: serde_json::Value = serde_json::from_slice(run).unwrap();
    let s: serde_json::Value = serde_json::from_slice(solve).unwrap();
    assert!(
        s["provenance"].get("pipeline").is_none(),
        "solve-session followed no file"
    );
    let file = v["provenance"]
        .as_object_mut()
        .unwrap()
        // shift_remove: keep the other keys in their order.
        .shift_remove("pipeline")
        .expect("the run names its pipeline file");
    assert_eq!(file["path"], pipeline.to_str().unwrap());
    assert_eq!(
        file["bytes"].as_u64().unwrap() as usize,
        s["provenance"]["pipeline_text"].as_str().unwrap().len()
    );
    (serde_json::to_string_pretty(&v).unwrap() + "\n").into_bytes()
}

#[test]
fn stereo_run_and_solve_session_are_byte_identical_default() {
    stereo_both_ways("st_default", "params = { model = \"brown5\" }");
}

#[test]
fn stereo_run_and_solve_session_are_byte_identical_kb4() {
    stereo_both_ways("st_kb4", "params = { model = \"kb4\" }");
}

#[test]
fn stereo_run_and_solve_session_are_byte_identical_fix_k3() {
    stereo_both_ways("st_fixk3", "params = { model = \"brown5\", fix_k3 = true }");
}

/// Replay sends nothing before the damage: the solver publishes at once,
/// possibly before the publisher's listener exists. Ten runs, each bounded.
#[test]
fn a_recording_truncated_before_its_first_message_never_hangs() {
    let sb = Sandbox::new("trunc");
    let bytes = std::fs::read(repo().join("data/opencv-stereo-640x480/stereo.mcap")).unwrap();
    let rec = sb.path("trunc.mcap");
    std::fs::write(&rec, &bytes[..2600]).unwrap();
    for i in 0..10 {
        let out = sb.path(&format!("out{i}"));
        let o = sb.run(
            &[
                "run",
                "--recording",
                rec.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ],
            Duration::from_secs(60),
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success());
        assert!(err.contains("no view with a board"), "run {i}: {err}");
    }
}

/// A synthesized robot session (two cameras, depth, poses, lift,
/// commands), its own pipeline with the solver params `params`, solved by
/// `rigcal run PIPELINE --recording DIR` and by `solve-session --pipeline
/// PIPELINE`.
fn session_both_ways(tag: &str, params: &str) {
    let sb = Sandbox::new(tag);
    let dir = sb.synth_session("3", &["--cameras", "rgb,ir_left", "--runs", "2"]);
    let own = std::fs::read_to_string(dir.join("pipeline.toml")).unwrap();
    let default_params = "params = { model = \"brown5\", reference = \"rgb\" }";
    assert!(
        own.contains(default_params),
        "the session's solver params changed:\n{own}"
    );
    let pipeline = sb.pipeline("pipeline.toml", &own.replace(default_params, params));
    let run_out = sb.path("run");
    let o = sb.run(
        &[
            "run",
            pipeline.to_str().unwrap(),
            "--recording",
            dir.to_str().unwrap(),
            "--out",
            run_out.to_str().unwrap(),
        ],
        T,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let solve_out = sb.path("solve");
    let o = sb.run(
        &[
            "solve-session",
            "--recording",
            dir.join("session.mcap").to_str().unwrap(),
            "--pipeline",
            pipeline.to_str().unwrap(),
            "--out",
            solve_out.to_str().unwrap(),
        ],
        T,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (a, b) = (files(&run_out), files(&solve_out));
    assert!(
        a.iter().any(|f| f.0 == "summary.json"),
        "{:?}",
        a.iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    assert_eq!(
        a.iter().map(|f| &f.0).collect::<Vec<_>>(),
        b.iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    for (x, y) in a.iter().zip(&b) {
        assert!(
            x.1 == y.1,
            "{tag}: {} differs between run and solve-session",
            x.0
        );
    }
    let rgb = String::from_utf8_lossy(&a.iter().find(|f| f.0 == "rgb/calibration.json").unwrap().1)
        .into_owned();
    println!("{tag}: {} files byte-identical", a.len());
    if params.contains("kb4") {
        assert!(rgb.contains("\"model\": \"kb4\""), "{rgb}");
    }
}

#[test]
fn session_run_and_solve_session_are_byte_identical_default() {
    session_both_ways(
        "se_default",
        "params = { model = \"brown5\", reference = \"rgb\" }",
    );
}

#[test]
fn session_run_and_solve_session_are_byte_identical_kb4() {
    session_both_ways(
        "se_kb4",
        "params = { model = \"kb4\", reference = \"rgb\" }",
    );
}

#[test]
fn session_run_and_solve_session_are_byte_identical_fix_k3() {
    session_both_ways(
        "se_fixk3",
        "params = { model = \"brown5\", fix_k3 = true, reference = \"rgb\" }",
    );
}
