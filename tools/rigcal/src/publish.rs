//! `rigcal publish OUT_DIR (--connect ENDPOINT | --listen ENDPOINT) [--domain N]`:
//! a finished result to ROS 2 over zenoh (rmw_zenoh's format), as the
//! `ros2-publisher` node publishes it: each camera's CameraInfo on
//! `/rigcal/<camera>/camera_info` and the transforms on `/tf_static`, both
//! latched, kept available until Ctrl-C.
//!
//! Key design decision: `rigcal` links no zenoh, so this execs the helper
//! `rigcal-ros2-publish` (package `rigcal-ros2-publisher`) found next to
//! the `rigcal` executable or on `PATH`, as the launcher finds node
//! binaries, and says how to build it when it is not there.

use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::bail;

/// The helper's name.
const HELPER: &str = "rigcal-ros2-publish";

#[derive(clap::Args)]
pub struct PublishArgs {
    /// A finished result directory (`rigcal run`'s out dir).
    pub out_dir: PathBuf,
    /// zenoh endpoint to connect to (a router or the robot's peer), e.g.
    /// `tcp/192.168.1.10:7447`; repeatable.
    #[arg(long)]
    pub connect: Vec<String>,
    /// zenoh endpoint to listen on, e.g. `tcp/0.0.0.0:7448`; repeatable.
    #[arg(long)]
    pub listen: Vec<String>,
    /// ROS 2 domain id (`ROS_DOMAIN_ID`).
    #[arg(long, default_value_t = 0)]
    pub domain: u32,
    /// The tf name of rigcal's `base` frame.
    #[arg(long, default_value = "base_link")]
    pub base_frame: String,
}

/// Finds the helper and replaces this process with it.
pub fn run(args: PublishArgs) -> anyhow::Result<ExitCode> {
    if args.connect.is_empty() && args.listen.is_empty() {
        bail!("say where to publish: --connect tcp/HOST:PORT or --listen ENDPOINT");
    }
    let here = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(|p| p.to_path_buf()));
    let path_dirs: Vec<PathBuf> = std::env::var_os("PATH")
        .map(|v| std::env::split_paths(&v).collect())
        .unwrap_or_default();
    let Some(helper) = here
        .iter()
        .chain(&path_dirs)
        .map(|d| d.join(HELPER))
        .find(|p| p.is_file())
    else {
        bail!(
            "`rigcal publish` needs the helper `{HELPER}` next to rigcal or on PATH, and it is not built: \
             run `cargo build --release -p rigcal-ros2-publisher` (it links zenoh, which rigcal does not)"
        );
    };
    let mut cmd = std::process::Command::new(&helper);
    cmd.arg(&args.out_dir);
    for c in &args.connect {
        cmd.args(["--connect", c]);
    }
    for l in &args.listen {
        cmd.args(["--listen", l]);
    }
    cmd.args(["--domain", &args.domain.to_string()])
        .args(["--base-frame", &args.base_frame]);
    let err = cmd.exec();
    bail!("cannot run {}: {err}", helper.display())
}
