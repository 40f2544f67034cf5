//! The on-robot procedure closed in simulation (`pipeline.sim.toml`): the
//! sequencer drives a simulated rig over real HTTP, a simulated base and
//! camera; the real detector, solver and publisher calibrate. Each test
//! runs one run of the procedure on its own free port, iceoryx2 prefix and
//! out directory, at a fast clock, bounded in time.

use std::path::Path;
use std::time::Duration;

use rigcal_tests::*;

/// `pipeline.sim.toml` for one run on a free port (at its 20x clock),
/// with replacements.
fn sim_pipeline(replacements: &[(&str, &str)]) -> String {
    let mut text = std::fs::read_to_string(repo().join("pipeline.sim.toml")).unwrap();
    let port = free_port().to_string();
    for (a, b) in [
        ("127.0.0.1:18080", format!("127.0.0.1:{port}")),
        ("runs = 15", "runs = 1".into()),
        ("clock_rate = 20.0", "clock_rate = 50.0".into()),
    ] {
        assert!(
            text.contains(a),
            "pipeline.sim.toml no longer contains {a:?}"
        );
        text = text.replace(a, &b);
    }
    for (a, b) in replacements {
        assert!(
            text.contains(a),
            "pipeline.sim.toml no longer contains {a:?}"
        );
        text = text.replace(a, b);
    }
    text
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_slice(&read(p)).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn reports<'a>(procedure: &'a serde_json::Value, kind: &str) -> Vec<&'a serde_json::Value> {
    procedure["reports"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["report"] == kind)
        .collect()
}

/// One closed loop at a time: each renders and detects frames on a clock
/// 20x the wall, and two at once on a 2-core machine would stretch the
/// render past the capture timeout.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn run_sim(tag: &str, text: &str) -> (Sandbox, std::path::PathBuf, std::process::Output) {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let sb = Sandbox::new(tag);
    let pipeline = sb.pipeline("sim.toml", text);
    let out = sb.path("out");
    let o = sb.run_pipeline(&pipeline, &out, Duration::from_secs(240));
    (sb, out, o)
}

#[test]
fn one_run_of_the_procedure_calibrates_the_camera_against_the_truth() {
    let (_sb, out, o) = run_sim("simok", &sim_pipeline(&[]));
    assert!(o.status.success(), "{}", stderr(&o));
    let procedure = json(&out.join("procedure.json"));
    let planned = procedure["progress"]["planned"].as_u64().unwrap();
    let accepted = reports(&procedure, "accepted").len() as u64;
    assert!(planned >= 20, "{procedure}");
    assert_eq!(accepted, planned, "{}", stderr(&o));
    // Turned views were planned and detected by the real detector.
    let turns = procedure["turns_deg"].as_array().unwrap();
    let turned = turns
        .iter()
        .filter(|t| t.as_array().unwrap().len() >= 2)
        .count();
    assert!(turned >= 4, "{turns:?}");
    let truth = json(&out.join("truth.json"));
    assert_eq!(truth["views"].as_array().unwrap().len() as u64, accepted);
    let cal = json(&out.join("rgb/calibration.json"));
    let fx = cal["camera_matrix"][0][0].as_f64().unwrap();
    let true_fx = truth["cameras"]["rgb"]["camera_matrix"][0][0]
        .as_f64()
        .unwrap();
    assert!(
        (fx - true_fx).abs() / true_fx < 0.01,
        "fx {fx} vs {true_fx}"
    );
    assert!(out.join("summary.json").exists());
    // The solver's running focal length reached the procedure (its
    // `progress` output): the last one is in the finished report and the
    // progress, close to the final solve's, and the target is reported
    // at most once, when it was met.
    let finished = reports(&procedure, "finished");
    let focal = &finished[0]["focal"];
    let (running_fx, running_sd) = (
        focal["fx_px"].as_f64().unwrap_or(f64::NAN),
        focal["fx_sd_px"].as_f64().unwrap_or(f64::NAN),
    );
    assert!(running_sd > 0.0 && running_sd < 20.0, "{procedure}");
    assert!(focal["views"].as_u64().unwrap() >= planned / 2, "{focal}");
    assert!(
        (running_fx - fx).abs() / fx < 0.01,
        "running fx {running_fx} vs {fx}"
    );
    assert_eq!(procedure["progress"]["focal"], *focal);
    let target = procedure["progress"]["target_fx_sd_px"].as_f64().unwrap();
    let met = reports(&procedure, "focal_target_met");
    assert!(met.len() <= 1, "{met:?}");
    if let Some(m) = met.first() {
        assert!(m["focal"]["fx_sd_px"].as_f64().unwrap() <= target, "{m}");
    } else {
        assert!(running_sd > target, "{procedure}");
    }
}

#[test]
fn a_lift_that_stalls_and_comes_back_is_retried_and_the_views_are_kept() {
    // The rig stalls once mid-move; the bridge reports the fault, the
    // sequencer stops the rig, waits and retries.
    let text = sim_pipeline(&[(
        "encoder_sigma_mm = 0.1, seed = 1 }",
        "encoder_sigma_mm = 0.1, seed = 1, faults = [{ kind = \"stall\", at_mm = 100.0 }] }",
    )]);
    let (_sb, out, o) = run_sim("simstall", &text);
    assert!(o.status.success(), "{}", stderr(&o));
    let procedure = json(&out.join("procedure.json"));
    let faults = reports(&procedure, "fault");
    assert!(!faults.is_empty(), "{}", stderr(&o));
    assert!(
        faults[0]["then"].as_str().unwrap().starts_with("retry"),
        "{faults:?}"
    );
    let planned = procedure["progress"]["planned"].as_u64().unwrap();
    assert_eq!(reports(&procedure, "accepted").len() as u64, planned);
    assert!(out.join("rgb/calibration.json").exists());
}

#[test]
fn a_goal_never_reached_skips_the_waypoint_and_the_rest_is_solved() {
    let text = sim_pipeline(&[
        (
            "start = [0.0, 0.0, 0.0],",
            "start = [0.0, 0.0, 0.0], unreachable_waypoints = [2],",
        ),
        (
            "on_fault = \"retry\"",
            "on_fault = \"retry\"\nretries = 1\ngoal_timeout_ms = 20000\nfault_retry_ms = 1000",
        ),
    ]);
    let (_sb, out, o) = run_sim("simgoal", &text);
    assert!(o.status.success(), "{}", stderr(&o));
    let procedure = json(&out.join("procedure.json"));
    let skipped = reports(&procedure, "skipped");
    assert_eq!(skipped.len(), 1, "{skipped:?}");
    assert!(
        skipped[0]["reason"]
            .as_str()
            .unwrap()
            .contains("not reached"),
        "{skipped:?}"
    );
    let accepted = reports(&procedure, "accepted").len() as u64;
    let planned = procedure["progress"]["planned"].as_u64().unwrap();
    assert_eq!(accepted + skipped[0]["count"].as_u64().unwrap(), planned);
    assert!(out.join("rgb/calibration.json").exists());
}

#[test]
fn a_robot_that_drifts_during_the_capture_gets_that_capture_rejected() {
    let text = sim_pipeline(&[(
        "start = [0.0, 0.0, 0.0],",
        "start = [0.0, 0.0, 0.0], creep = [{ waypoint = 1, captures = 1, speed_mm_s = 40.0, duration_ms = 400 }],",
    )]);
    let (_sb, out, o) = run_sim("simdrift", &text);
    assert!(o.status.success(), "{}", stderr(&o));
    let procedure = json(&out.join("procedure.json"));
    let rejected = reports(&procedure, "rejected");
    assert_eq!(rejected.len(), 1, "{rejected:?}");
    assert!(
        rejected[0]["reason"].as_str().unwrap().contains("moved"),
        "{rejected:?}"
    );
    let planned = procedure["progress"]["planned"].as_u64().unwrap();
    assert_eq!(reports(&procedure, "accepted").len() as u64, planned);
    // The rejected capture's frames are not in the solve: one view per
    // accepted capture, though the camera rendered one more.
    let cal = json(&out.join("rgb/calibration.json"));
    assert_eq!(
        cal["views"].as_array().unwrap().len() as u64,
        planned,
        "{cal}"
    );
    let truth = json(&out.join("truth.json"));
    assert_eq!(truth["views"].as_array().unwrap().len() as u64, planned);
}

#[test]
fn a_rig_that_does_not_answer_aborts_under_the_abort_policy_and_keeps_what_was_taken() {
    let text = sim_pipeline(&[
        (
            "encoder_sigma_mm = 0.1, seed = 1 }",
            "encoder_sigma_mm = 0.1, seed = 1, faults = [{ kind = \"no_answer\", after_requests = 200 }] }",
        ),
        ("on_fault = \"retry\"", "on_fault = \"abort\""),
    ]);
    let (_sb, out, o) = run_sim("simabort", &text);
    assert!(o.status.success(), "{}", stderr(&o));
    let procedure = json(&out.join("procedure.json"));
    assert_eq!(reports(&procedure, "aborted").len(), 1, "{}", stderr(&o));
    let accepted = reports(&procedure, "accepted").len();
    assert!(accepted >= 1, "{}", stderr(&o));
    // The views taken before the fault are journaled and solved.
    assert!(out.join("rgb/calibration.json").exists(), "{}", stderr(&o));
}

#[test]
fn a_recorded_simulated_session_re_solves_offline_to_byte_identical_results() {
    let mut text = sim_pipeline(&[
        ("outputs.rgb = { type = \"Frame\", max_bytes = 2764800, queue_depth = 2, subscribers = 1 }", "outputs.rgb = { type = \"Frame\", max_bytes = 2764800, queue_depth = 2, subscribers = 2 }"),
        ("outputs.depth = { type = \"Frame\", max_bytes = 1843200, queue_depth = 2, subscribers = 1 }", "outputs.depth = { type = \"Frame\", max_bytes = 1843200, queue_depth = 2, subscribers = 2 }"),
        ("outputs.poses = { type = \"Pose\", queue_depth = 1024, subscribers = 2 }", "outputs.poses = { type = \"Pose\", queue_depth = 1024, subscribers = 3 }"),
        ("outputs.state = { type = \"LiftState\", queue_depth = 64, subscribers = 2 }", "outputs.state = { type = \"LiftState\", queue_depth = 64, subscribers = 3 }"),
        ("outputs.commands = { type = \"Command\", queue_depth = 64, subscribers = 4 }", "outputs.commands = { type = \"Command\", queue_depth = 64, subscribers = 5 }"),
    ]);
    text += "\n[nodes.recorder]\nkind = \"recorder\"\ninputs = { rgb = \"camera/rgb\", depth = \"camera/depth\", poses = \"robot/poses\", lift = \"lift/state\", commands = \"sequencer/commands\" }\n";
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let sb = Sandbox::new("simrec");
    let pipeline = sb.pipeline("sim.toml", &text);
    let out = sb.path("out");
    let o = sb.run_pipeline(&pipeline, &out, Duration::from_secs(240));
    assert!(o.status.success(), "{}", stderr(&o));
    let again = sb.path("again");
    let o = sb.run(
        &[
            "solve-session",
            "--recording",
            out.join("recording.mcap").to_str().unwrap(),
            "--pipeline",
            pipeline.to_str().unwrap(),
            "--out",
            again.to_str().unwrap(),
        ],
        Duration::from_secs(120),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    for f in ["rgb/calibration.json", "summary.json"] {
        let (live, offline) = (read(&out.join(f)), read(&again.join(f)));
        let live = if f.ends_with("calibration.json") {
            with_inputs_of(&live, &offline)
        } else {
            live
        };
        assert_eq!(
            String::from_utf8(live).unwrap(),
            String::from_utf8(offline).unwrap(),
            "{f} differs between the live run and the offline re-solve"
        );
    }
}

/// The live run's calibration.json with the offline re-solve's
/// `provenance.inputs`, checked to be what differs truthfully: the live
/// run read no recording (its views came from the simulated camera; it
/// wrote the recording meanwhile), the re-solve read that recording. All
/// the rest, the pipeline file and its text included, must be identical.
fn with_inputs_of(live: &[u8], offline: &[u8]) -> Vec<u8> {
    let mut v: serde_json::Value = serde_json::from_slice(live).unwrap();
    let o: serde_json::Value = serde_json::from_slice(offline).unwrap();
    assert_eq!(v["provenance"]["inputs"], serde_json::json!([]));
    assert!(o["provenance"]["inputs"][0]["path"]
        .as_str()
        .unwrap()
        .ends_with("recording.mcap"));
    v["provenance"]["inputs"] = o["provenance"]["inputs"].clone();
    (serde_json::to_string_pretty(&v).unwrap() + "\n").into_bytes()
}

/// The journal's reports of one kind, in order.
fn journaled(journal: &Path, kind: &str) -> Vec<serde_json::Value> {
    std::fs::read_to_string(journal)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|r| r["report"] == kind)
        .collect()
}

/// The simulated rig's request log (complete lines only).
fn rig_requests(log: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(log)
        .unwrap_or_default()
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

#[test]
fn ctrl_c_mid_procedure_stops_the_rig_before_it_goes_and_keeps_the_views_accepted() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let sb = Sandbox::new("simint");
    let log = sb.path("rig-requests.jsonl");
    // A slower lift (10 mm/s: a 200 mm move is 20 s of run time, 0.4 s of
    // wall) so the signal can land while it moves.
    let text = sim_pipeline(&[
        (
            "speed_mm_s = 50.0, height_range_mm = [0.0, 300.0], encoder_sigma_mm = 0.1, seed = 1 }",
            &format!(
                "speed_mm_s = 10.0, height_range_mm = [0.0, 300.0], encoder_sigma_mm = 0.1, seed = 1, request_log = {:?} }}",
                log.display().to_string()
            ),
        ),
    ]);
    let pipeline = sb.pipeline("sim.toml", &text);
    let out = sb.path("out");
    let journal = out.join(".run/sequencer.journal.jsonl");
    let child = sb.spawn_pipeline(&pipeline, &out);
    let pid = child.id();
    let accepted_some = wait_until(Duration::from_secs(180), || {
        journaled(&journal, "accepted").len() >= 3
    });
    let moving = accepted_some
        && wait_until(Duration::from_secs(60), || {
            rig_requests(&log)
                .last()
                .is_some_and(|r| r["answer"]["moving"] == true)
        });
    let before = journaled(&journal, "accepted");
    let seen = rig_requests(&log).len();
    kill(pid, libc::SIGINT);
    let t0 = std::time::Instant::now();
    // Every node gets `grace_ms` (3 s) after its signal, the rig only after
    // its clients: well inside 20 s, or the stop is broken.
    let o = wait_bounded(child, Duration::from_secs(20));
    let took = t0.elapsed();
    let err = stderr(&o);
    assert!(accepted_some, "fewer than 3 views accepted\n{err}");
    assert!(moving, "the lift was never seen moving\n{err}");
    assert_eq!(o.status.code(), Some(130), "{err}");
    assert!(took < Duration::from_secs(10), "{took:?}\n{err}");

    // The rig got a stop after the signal, answered it at rest, and was
    // not driven again: the lift bridge stopped it before the rig went.
    let requests = rig_requests(&log);
    let stops: Vec<usize> = (seen..requests.len())
        .filter(|&i| requests[i]["method"] == "POST" && requests[i]["path"] == "/stop")
        .collect();
    let last_stop = *stops.last().unwrap_or_else(|| {
        panic!(
            "no POST /stop after the signal: {:#?}\n{err}",
            &requests[seen..]
        )
    });
    assert_eq!(requests[last_stop]["status"], 200, "{err}");
    assert_eq!(requests[last_stop]["answer"]["moving"], false, "{err}");
    assert!(
        requests[last_stop + 1..]
            .iter()
            .all(|r| r["method"] == "GET" && r["answer"]["moving"] == false),
        "the rig was driven after its stop: {:#?}",
        &requests[last_stop..]
    );
    assert!(!err.contains("could not stop the rig"), "{err}");
    let lift_stopped = err
        .find("[lift] lift: stopped the rig at")
        .unwrap_or_else(|| panic!("{err}"));
    let rig_gone = err
        .find("[rig] sim-rig: stopped serving at")
        .unwrap_or_else(|| panic!("{err}"));
    assert!(lift_stopped < rig_gone, "{err}");
    assert!(err[rig_gone..].contains("not moving"), "{err}");

    // The views accepted before the signal are journaled, first, as they
    // were, and procedure.json says the procedure was stopped.
    let after = journaled(&journal, "accepted");
    assert!(after.len() >= before.len(), "{after:?}");
    assert_eq!(after[..before.len()], before[..]);
    let aborted = journaled(&journal, "aborted");
    assert_eq!(aborted.len(), 1, "{aborted:?}");
    assert!(
        aborted[0]["reason"]
            .as_str()
            .unwrap()
            .starts_with("stopped"),
        "{aborted:?}"
    );
    let procedure = json(&out.join("procedure.json"));
    assert_eq!(reports(&procedure, "accepted").len(), after.len());
    assert_eq!(reports(&procedure, "aborted").len(), 1);
}
