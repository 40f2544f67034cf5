//! Faults: stages killed mid-replay are restarted and lose nothing; a
//! killed run is cleaned up by the next; Ctrl-C stops cleanly.
//!
//! How fast a killed node is back, or a stopped run is gone, is printed,
//! not asserted: a timed assertion flakes on a loaded machine. The bounds
//! below (`HANG`) only catch a hang.

use std::process::Stdio;
use std::time::{Duration, Instant};

use rigcal_tests::*;

const T: Duration = Duration::from_secs(120);

/// A restart or a stop that takes longer than this is a hang, not a slow
/// machine (both take well under a second when the machine is idle).
const HANG: Duration = Duration::from_secs(30);

/// The default pipeline slowed to a camera-like rate, so a test can strike
/// in the middle.
fn slow_pipeline(sb: &Sandbox) -> std::path::PathBuf {
    let text = default_pipeline_with(&[(
        "ack_timeout_ms = 1500 }",
        "ack_timeout_ms = 800, min_interval_ms = 40 }",
    )]);
    sb.pipeline("slow.toml", &text)
}

fn undisturbed(sb: &Sandbox, pipeline: &std::path::Path) -> std::path::PathBuf {
    let out = sb.path("undisturbed");
    let o = sb.run_pipeline(&pipeline, &out, T);
    assert!(o.status.success(), "{}", stderr(&o));
    out
}

/// Kills the node `comm` once the solver journal has `at` lines; returns
/// how long the launcher took to have it running again (failing when it
/// is not back within `HANG`).
fn strike(launcher: u32, journal: &std::path::Path, at: usize, comm: &str) -> Duration {
    assert!(
        wait_until(T, || lines_in(journal) >= at),
        "journal never reached {at} lines"
    );
    let pids = children_named(launcher, comm);
    assert_eq!(pids.len(), 1, "{comm}: {pids:?}");
    kill(pids[0], libc::SIGKILL);
    let t0 = Instant::now();
    assert!(
        wait_until(HANG, || children_named(launcher, comm)
            .iter()
            .any(|p| *p != pids[0])),
        "{comm} was not restarted within {HANG:?}"
    );
    t0.elapsed()
}

#[test]
fn killed_detector_then_solver_are_restarted_and_lose_no_view() {
    let sb = Sandbox::new("faults");
    let pipeline = slow_pipeline(&sb);
    let reference = undisturbed(&sb, &pipeline);

    let out = sb.path("disturbed");
    let child = sb.spawn_pipeline(&pipeline, &out);
    let launcher = child.id();
    let journal = out.join(".run").join("solver.journal.jsonl");
    let detector_back = strike(launcher, &journal, 8, "rigcal-detector");
    eprintln!("restart latency: detector back after {detector_back:?}");
    let solver_back = strike(launcher, &journal, 18, "rigcal-solver");
    eprintln!("restart latency: solver back after {solver_back:?}");
    let o = wait_bounded(child, T);
    let log = stderr(&o);
    assert!(o.status.success(), "{log}");
    assert!(
        log.contains("node `detector` was killed by signal 9"),
        "{log}"
    );
    assert!(
        log.contains("node `solver` was killed by signal 9"),
        "{log}"
    );
    assert!(
        log.contains("[solver] resuming from"),
        "the restarted solver must reload its journal: {log}"
    );
    for cam in ["left", "right"] {
        let f = format!("{cam}/calibration.json");
        let (got, want) = (
            String::from_utf8(read(&out.join(&f))).unwrap(),
            String::from_utf8(read(&reference.join(&f))).unwrap(),
        );
        if got != want {
            let diff: Vec<String> = got
                .lines()
                .zip(want.lines())
                .filter(|(a, b)| a != b)
                .take(12)
                .map(|(a, b)| format!("  got {a}\n want {b}"))
                .collect();
            panic!(
                "{cam}: a killed stage changed the result:\n{}\nlog:\n{log}",
                diff.join("\n")
            );
        }
    }
}

#[test]
fn a_killed_run_is_cleaned_up_and_reported_by_the_next() {
    let sb = Sandbox::new("killrun");
    let pipeline = slow_pipeline(&sb);
    let out = sb.path("out");
    let child = sb
        .rigcal(&[
            "run",
            pipeline.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let launcher = child.id();
    let journal = out.join(".run").join("solver.journal.jsonl");
    assert!(wait_until(T, || lines_in(&journal) >= 5));
    let nodes: Vec<u32> = [
        "rigcal-replay",
        "rigcal-detector",
        "rigcal-solver",
        "rigcal-publisher",
    ]
    .iter()
    .flat_map(|c| children_named(launcher, c))
    .collect();
    assert_eq!(nodes.len(), 4);
    kill(launcher, libc::SIGKILL);
    let _ = wait_bounded(child, T);
    // The children die with the launcher (PR_SET_PDEATHSIG).
    assert!(wait_until(HANG, || nodes
        .iter()
        .all(|p| !std::path::Path::new(&format!("/proc/{p}")).exists()
            || std::fs::read_to_string(format!("/proc/{p}/stat"))
                .is_ok_and(|s| s.contains(") Z ")))));
    assert!(
        !sb.shm_leftovers().is_empty(),
        "a killed run leaves shared memory behind"
    );

    let o = sb.run_pipeline(&pipeline, &out, T);
    let log = stderr(&o);
    assert!(o.status.success(), "{log}");
    assert!(
        log.contains("removed stale iceoryx2 resources of an earlier run"),
        "{log}"
    );
    assert!(log.contains("dead node(s)"), "{log}");
    assert!(sb.shm_leftovers().is_empty(), "{:?}", sb.shm_leftovers());
    assert!(out.join("left/calibration.json").exists());
}

#[test]
fn ctrl_c_stops_every_node_gracefully() {
    let sb = Sandbox::new("sigint");
    let pipeline = slow_pipeline(&sb);
    let out = sb.path("out");
    let child = sb.spawn_pipeline(&pipeline, &out);
    let launcher = child.id();
    assert!(wait_until(T, || lines_in(
        &out.join(".run/solver.journal.jsonl")
    ) >= 4));
    let nodes: Vec<u32> = [
        "rigcal-replay",
        "rigcal-detector",
        "rigcal-solver",
        "rigcal-publisher",
    ]
    .iter()
    .flat_map(|c| children_named(launcher, c))
    .collect();
    kill(launcher, libc::SIGINT);
    let t0 = Instant::now();
    let o = wait_bounded(child, HANG);
    eprintln!(
        "stop latency: the run ended {:?} after Ctrl-C",
        t0.elapsed()
    );
    let log = stderr(&o);
    assert_eq!(o.status.code(), Some(130), "{log}");
    assert!(log.contains("interrupted"), "{log}");
    assert!(
        !log.contains("killing it"),
        "every node stops within the grace period: {log}"
    );
    for p in nodes {
        assert!(
            !std::path::Path::new(&format!("/proc/{p}")).exists(),
            "node {p} survived"
        );
    }
    assert!(sb.shm_leftovers().is_empty(), "{:?}", sb.shm_leftovers());
    // Stopped before the end: no result, and nothing half-written.
    assert!(!out.join("left/calibration.json").exists());
}

/// Ctrl-C while a node has not yet reported ready is an interruption (exit
/// 130), not "did not report ready", and nothing of the run is left.
#[test]
fn ctrl_c_while_starting_is_an_interruption() {
    use std::os::unix::fs::PermissionsExt;
    let sb = Sandbox::new("sigint-start");
    let never_ready = sb.path("never-ready.sh");
    std::fs::write(&never_ready, "#!/bin/sh\nexec sleep 30\n").unwrap();
    std::fs::set_permissions(&never_ready, std::fs::Permissions::from_mode(0o755)).unwrap();
    let exec = format!(
        "kind = \"detector\"\nexec = {:?}",
        never_ready.display().to_string()
    );
    let pipeline = sb.pipeline(
        "stuck.toml",
        &default_pipeline_with(&[("kind = \"detector\"", &exec)]),
    );
    let out = sb.path("out");
    let child = sb.spawn_pipeline(&pipeline, &out);
    let launcher = child.id();
    assert!(wait_until(T, || !children_named(launcher, "sleep").is_empty()));
    kill(launcher, libc::SIGINT);
    let o = wait_bounded(child, HANG);
    let log = stderr(&o);
    assert_eq!(o.status.code(), Some(130), "{log}");
    assert!(log.contains("interrupted while starting"), "{log}");
    assert!(!log.contains("did not report ready"), "{log}");
    assert!(sb.shm_leftovers().is_empty(), "{:?}", sb.shm_leftovers());
}
