//! The binary's own contract: usage on --help, a clear refusal without a
//! config, and a clear error naming the file for a bad one. (Also makes
//! `cargo test` build the binary that the pipeline tests in `tests/` start.)

use std::process::Command;

const EXE: &str = env!("CARGO_BIN_EXE_rigcal-publisher");

#[test]
fn usage_and_bad_configs_are_clear_errors() {
    let help = Command::new(EXE).arg("--help").output().unwrap();
    assert!(help.status.success());
    assert!(String::from_utf8_lossy(&help.stdout).contains("--config"));

    let none = Command::new(EXE).output().unwrap();
    assert_eq!(none.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&none.stderr).contains("missing --config"));

    let dir = std::env::temp_dir().join(format!("rigcal-publisher-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("node.json");
    std::fs::write(&bad, "{ not json").unwrap();
    let out = Command::new(EXE)
        .arg("--config")
        .arg(&bad)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("node.json") && stderr.contains("malformed"),
        "{stderr}"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    let missing = Command::new(EXE)
        .arg("--config")
        .arg(dir.join("nope.json"))
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&missing.stderr).contains("nope.json"));
    let _ = std::fs::remove_dir_all(&dir);
}
