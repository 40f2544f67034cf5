//! Starting one node process: its executable (this binary for built-in
//! kinds), its resolved config, its placement, its death with the launcher,
//! and the threads that read its stdout and stderr into the supervisor.

use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt;
use std::process::{Command, Stdio};
use std::time::Instant;

use anyhow::Context;
use crossbeam_channel::Sender;

use super::preflight::NodeExe;
use super::supervisor::{Event, State, Supervised};

pub(super) fn spawn(n: &mut Supervised, index: usize, tx: &Sender<Event>) -> anyhow::Result<()> {
    let mut cmd = match &n.exe {
        NodeExe::File(path) => Command::new(path),
        NodeExe::BuiltIn(kind) => {
            let mut c =
                Command::new(std::env::current_exe().context("locating the rigcal binary")?);
            c.args(["run", "--node", kind.as_str()]);
            c
        }
    };
    cmd.envs(n.scheduling.iter().map(|(k, v)| (k, v)));
    cmd.arg("--config")
        .arg(&n.config_path)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            // Die with the launcher, whatever kills it.
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
            // Own process group: Ctrl-C reaches the launcher, which forwards
            // it with a grace period, instead of hitting every node at once.
            libc::setpgid(0, 0);
            Ok(())
        });
    }
    let mut child = cmd
        .spawn()
        .with_context(|| format!("node `{}`: cannot start {:?}", n.id, n.exe))?;
    let stdout = child
        .stdout
        .take()
        .map(|s| Box::new(s) as Box<dyn std::io::Read + Send>);
    let stderr = child
        .stderr
        .take()
        .map(|s| Box::new(s) as Box<dyn std::io::Read + Send>);
    for stream in [stdout, stderr].into_iter().flatten() {
        let tx = tx.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stream).lines() {
                let Ok(text) = line else { break };
                if tx.send(Event::Line { node: index, text }).is_err() {
                    break;
                }
            }
        });
    }
    n.child = Some(child);
    n.state = State::Starting;
    n.started_at = Instant::now();
    n.bar.set_message("starting");
    Ok(())
}
