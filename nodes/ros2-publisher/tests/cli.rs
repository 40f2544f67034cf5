//! The binaries' own contracts: usage, clear refusals, no panic.
use std::process::Command;

#[test]
fn node_cli_contract() {
    rigcal_runtime::testing::check_node_cli(env!("CARGO_BIN_EXE_rigcal-ros2-publisher"));
}

#[test]
fn publish_refuses_what_it_cannot_do_in_words() {
    let exe = env!("CARGO_BIN_EXE_rigcal-ros2-publish");
    let out = Command::new(exe)
        .arg("/nonexistent-result")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("--connect"), "{err}");
    let out = Command::new(exe)
        .args(["/nonexistent-result", "--listen", "tcp/127.0.0.1:0"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("/nonexistent-result") && !err.contains("panicked"),
        "{err}"
    );
}
