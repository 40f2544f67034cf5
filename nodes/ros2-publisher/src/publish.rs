//! `rigcal-ros2-publish OUT_DIR (--connect ENDPOINT | --listen ENDPOINT)...
//! [--domain N] [--base-frame NAME]`: publishes a finished result directory
//! to ROS 2 over zenoh as the `ros2-publisher` node does (latched
//! CameraInfo per camera, `/tf_static`) and keeps it available until
//! Ctrl-C. `rigcal publish` execs it (so `rigcal` links no zenoh).

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context};
use rigcal_pipeline::kinds::zenoh_session::ZenohSessionParams;
use rigcal_ros2::results::{from_result_dir, ResultPublisher};
use rigcal_ros2::{Ros2Node, TypeHashes};

const USAGE: &str = "usage: rigcal-ros2-publish OUT_DIR (--connect ENDPOINT | --listen ENDPOINT)... [--domain N] [--base-frame NAME] [--node-name NAME]";

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("rigcal publish: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> anyhow::Result<()> {
    let mut dir: Option<PathBuf> = None;
    let mut zenoh = ZenohSessionParams::default();
    let mut domain = 0u32;
    let mut base_frame = "base_link".to_string();
    let mut node_name = "rigcal_results".to_string();
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = |flag: &str| {
            args.next()
                .with_context(|| format!("{flag} needs a value ({USAGE})"))
        };
        match a.as_str() {
            "--connect" => zenoh.connect.push(value("--connect")?),
            "--listen" => zenoh.listen.push(value("--listen")?),
            "--domain" => {
                let v = value("--domain")?;
                domain = v
                    .parse()
                    .with_context(|| format!("--domain {v:?} is not a domain id"))?;
            }
            "--base-frame" => base_frame = value("--base-frame")?,
            "--node-name" => node_name = value("--node-name")?,
            "--help" | "-h" => {
                println!("{USAGE}");
                return Ok(());
            }
            s if s.starts_with('-') => bail!("unknown option {s:?} ({USAGE})"),
            s if dir.is_none() => dir = Some(PathBuf::from(s)),
            s => bail!("unexpected argument {s:?} ({USAGE})"),
        }
    }
    let Some(dir) = dir else {
        bail!("no OUT_DIR ({USAGE})")
    };
    if zenoh.connect.is_empty() && zenoh.listen.is_empty() {
        bail!("say where to publish: --connect tcp/HOST:PORT or --listen ENDPOINT ({USAGE})");
    }
    zenoh.validate().map_err(anyhow::Error::msg)?;
    let stamp = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    let messages = from_result_dir(&dir, stamp, &base_frame)?;
    let node = Ros2Node::open(&zenoh, domain, &node_name, TypeHashes::jazzy())?;
    let mut publisher = ResultPublisher::new(&node)?;
    publisher.publish(&messages, stamp)?;
    println!(
        "rigcal publish: {} on ROS 2 domain {domain} (zenoh id {}): {} CameraInfo ({}), {} transforms on /tf_static, latched; Ctrl-C to stop",
        dir.display(),
        node.session().zid(),
        messages.cameras.len(),
        messages
            .cameras
            .iter()
            .map(|(c, _)| rigcal_ros2::results::camera_info_topic(c))
            .collect::<Vec<_>>()
            .join(", "),
        messages.transforms.len()
    );
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .context("installing the Ctrl-C handler")?;
    }
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(50));
    }
    println!("rigcal publish: stopped");
    Ok(())
}
