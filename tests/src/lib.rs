//! Helpers for the pipeline tests: find the built binaries, run `rigcal`
//! in an isolated iceoryx2 prefix and root, find a run's node processes.
//!
//! The binaries are the release builds beside this test executable
//! (`target/release/`): `cargo test --release --workspace` builds them,
//! because every node crate has a CLI test of its own binary.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// The workspace root (the parent of `tests/`): where `rigcal` runs from,
/// so `pipeline.toml` and `data/` resolve as in the README.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// `target/release/`, where cargo put the binaries.
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.parent().and_then(Path::parent).unwrap().to_path_buf()
}

/// The built binary `name` (`rigcal`, `rigcal-replay`, ...) in
/// [`bin_dir`]; panics, saying how to build it, when it is not there.
pub fn bin(name: &str) -> PathBuf {
    let p = bin_dir().join(name);
    assert!(p.exists(), "{} is not built: run `cargo build --release --workspace` (cargo test --release --workspace builds it too)", p.display());
    p
}

/// A private iceoryx2 isolation and scratch directory for one test.
pub struct Sandbox {
    /// Scratch directory, deleted when the sandbox drops: holds the
    /// iceoryx2 root ([`Sandbox::iox_root`]) and what the test writes
    /// through [`Sandbox::path`].
    pub dir: tempfile::TempDir,
    /// iceoryx2 name prefix (`RIGCAL_IOX2_PREFIX`), unique per process and
    /// sandbox (`rt<pid>_<n>_<tag>_`), so tests running at once never share
    /// a service; the `/dev/shm` files starting with it are removed on drop.
    pub prefix: String,
}

static COUNTER: AtomicUsize = AtomicUsize::new(0);

impl Sandbox {
    /// A fresh sandbox; `tag` goes into the prefix, so leftovers in
    /// `/dev/shm` name the test that made them.
    pub fn new(tag: &str) -> Self {
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        Self {
            dir: tempfile::tempdir().unwrap(),
            prefix: format!("rt{}_{n}_{tag}_", std::process::id()),
        }
    }
    /// `p` inside the scratch directory (nothing is created).
    pub fn path(&self, p: &str) -> PathBuf {
        self.dir.path().join(p)
    }
    /// `<dir>/iox2`, the iceoryx2 root directory (`RIGCAL_IOX2_ROOT`).
    pub fn iox_root(&self) -> PathBuf {
        self.path("iox2")
    }
    /// `rigcal ARGS` with this sandbox's isolation.
    pub fn rigcal(&self, args: &[&str]) -> Command {
        let mut c = Command::new(bin("rigcal"));
        c.args(args)
            .current_dir(repo())
            .env("RIGCAL_IOX2_PREFIX", &self.prefix)
            .env("RIGCAL_IOX2_ROOT", self.iox_root())
            .stdin(Stdio::null());
        c
    }
    /// Runs `rigcal ARGS` to the end (bounded), returning its output.
    pub fn run(&self, args: &[&str], timeout: Duration) -> Output {
        let child = self
            .rigcal(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        wait_bounded(child, timeout)
    }
    /// `rigcal run PIPELINE --out OUT`, to the end (bounded).
    pub fn run_pipeline(&self, pipeline: &Path, out: &Path, timeout: Duration) -> Output {
        wait_bounded(self.spawn_pipeline(pipeline, out), timeout)
    }
    /// `rigcal run PIPELINE --out OUT`, started, its output piped.
    pub fn spawn_pipeline(&self, pipeline: &Path, out: &Path) -> Child {
        self.rigcal(&[
            "run",
            pipeline.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
    }
    /// Files this sandbox's prefix left in /dev/shm.
    pub fn shm_leftovers(&self) -> Vec<String> {
        std::fs::read_dir("/dev/shm")
            .map(|d| {
                d.flatten()
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .filter(|n| n.starts_with(&self.prefix))
                    .collect()
            })
            .unwrap_or_default()
    }
    /// `rigcal synth session --out <sandbox>/session --seed SEED ARGS`
    /// (bounded), checked to succeed; returns the session folder.
    pub fn synth_session(&self, seed: &str, args: &[&str]) -> PathBuf {
        let dir = self.path("session");
        let mut all = vec![
            "synth",
            "session",
            "--out",
            dir.to_str().unwrap(),
            "--seed",
            seed,
        ];
        all.extend_from_slice(args);
        let o = self.run(&all, Duration::from_secs(300));
        assert!(o.status.success(), "synth session: {}", stderr(&o));
        dir
    }
    /// Writes a pipeline file into the sandbox.
    pub fn pipeline(&self, name: &str, text: &str) -> PathBuf {
        let p = self.path(name);
        std::fs::write(&p, text).unwrap();
        p
    }
}

impl Drop for Sandbox {
    fn drop(&mut self) {
        for n in self.shm_leftovers() {
            let _ = std::fs::remove_file(Path::new("/dev/shm").join(n));
        }
    }
}

/// A TCP port on 127.0.0.1 that was free a moment ago.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Waits for `child` at most `timeout`, then kills it and fails.
pub fn wait_bounded(mut child: Child, timeout: Duration) -> Output {
    let t0 = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            return child.wait_with_output().unwrap();
        }
        if t0.elapsed() > timeout {
            let _ = child.kill();
            let out = child.wait_with_output().unwrap();
            panic!(
                "timed out after {timeout:?}\nstderr:\n{}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Pids of the processes whose parent is `parent` and whose name is `comm`.
pub fn children_named(parent: u32, comm: &str) -> Vec<u32> {
    let mut out = Vec::new();
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return out;
    };
    for e in entries.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            continue;
        };
        // pid (comm) state ppid ...
        let (Some(open), Some(close)) = (stat.find('('), stat.rfind(')')) else {
            continue;
        };
        let name = &stat[open + 1..close];
        let ppid = stat[close + 2..]
            .split(' ')
            .nth(1)
            .and_then(|v| v.parse::<u32>().ok());
        // The kernel keeps only the first 15 bytes of a process name.
        if name == &comm[..comm.len().min(15)] && ppid == Some(parent) {
            out.push(pid);
        }
    }
    out
}

/// Polls `f` every millisecond until it is true or `timeout` passes.
pub fn wait_until(timeout: Duration, mut f: impl FnMut() -> bool) -> bool {
    let t0 = Instant::now();
    while t0.elapsed() < timeout {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    false
}

/// Lines in a text file, 0 while it does not exist or cannot be read (for
/// polling a journal or log a running pipeline appends to).
pub fn lines_in(path: &Path) -> usize {
    std::fs::read_to_string(path)
        .map(|t| t.lines().count())
        .unwrap_or(0)
}

/// Sends `signal` (`libc::SIGKILL`, `libc::SIGINT`, ...) to `pid`; a
/// process that is already gone is not an error.
pub fn kill(pid: u32, signal: i32) {
    unsafe { libc::kill(pid as i32, signal) };
}

/// The bundled recording the default pipeline replays.
pub const BUNDLED_RECORDING: &str = "data/opencv-stereo-640x480/stereo.mcap";

/// The default pipeline's text with its recording made absolute, so a
/// copy works from anywhere, plus replacements.
pub fn default_pipeline_with(replacements: &[(&str, &str)]) -> String {
    let mut text = std::fs::read_to_string(repo().join("pipeline.toml")).unwrap();
    let source = format!("source = {BUNDLED_RECORDING:?}");
    assert!(
        text.contains(&source),
        "the default pipeline no longer replays {BUNDLED_RECORDING}"
    );
    text = text.replace(
        &source,
        &format!(
            "source = {:?}",
            repo().join(BUNDLED_RECORDING).display().to_string()
        ),
    );
    for (a, b) in replacements {
        assert!(
            text.contains(a),
            "the default pipeline no longer contains {a:?}"
        );
        text = text.replace(a, b);
    }
    text
}

/// The bytes of a file the test expects to exist; panics naming it.
pub fn read(p: &Path) -> Vec<u8> {
    std::fs::read(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// A finished process's stderr as text (invalid UTF-8 replaced).
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The test-only Python (`<workspace>/.venv-test/bin/python`, with OpenCV,
/// NumPy and PyYAML; made by `.ci/python-venv`), for checks against tools
/// nobody here wrote. `None`, after saying so on stderr, when it is missing
/// outside CI; under CI (the `CI` environment variable set) a missing venv
/// fails the test instead, so the check can never pass by not running.
pub fn test_python(test: &str) -> Option<PathBuf> {
    let p = repo().join(".venv-test/bin/python");
    if p.exists() {
        return Some(p);
    }
    assert!(
        std::env::var_os("CI").is_none(),
        "{test}: {} is missing; .ci/run makes it with .ci/python-venv",
        p.display()
    );
    eprintln!("{test}: skipped: no {}; run .ci/python-venv", p.display());
    None
}
