//! `rigcal`: the command line of the rigcal camera calibration product.
//!
//! Each subcommand lives in its own module with an `Args` struct and a
//! `run(args) -> anyhow::Result<ExitCode>`; `main` only parses and maps
//! errors to an exit code.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod calibrate;
mod check;
mod convert;
mod detect;
mod export;
mod guide;
mod publish;
mod report;
mod run;
mod sim_rig;
mod solve_session;
mod synth;
mod undistort;

#[derive(Parser)]
#[command(
    name = "rigcal",
    version,
    about = "Calibrate the cameras of a mobile robot"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Calibrate one camera from images or a corners.json file.
    Calibrate(calibrate::CalibrateArgs),
    /// Turn a folder of images (and poses), or a robot's MCAP bag, into an MCAP recording to replay.
    Convert(convert::ConvertArgs),
    /// Validate a pipeline.toml (syntax, types, graph) without running it.
    Check(check::CheckArgs),
    /// A result in another format: OpenCV, ROS camera_info, Kalibr or JSON.
    Export(export::ExportArgs),
    /// Find the chessboard in images; --json prints corners.json.
    Detect(detect::DetectArgs),
    /// Run a pipeline: one process per node, supervised, until the recording is solved.
    Run(run::RunArgs),
    /// Simulated data with ground truth (`rigcal synth session ...`).
    Synth(synth::SynthArgs),
    /// Solve a recorded calibration session offline (intrinsics, camera-to-camera, camera-to-base).
    SolveSession(solve_session::SolveSessionArgs),
    /// Serve a simulated lift rig over HTTP (for firmware developers and tests).
    SimRig(sim_rig::SimRigArgs),
    /// Coverage guidance for a hand-held calibration: what is covered, how well the camera is known, where to put the board next.
    Guide(guide::GuideArgs),
    /// Undistort images with a calibration (a stereo pair: rectified side by side).
    Undistort(undistort::UndistortArgs),
    /// Write report.html (plots embedded, and as PNGs) for a result directory.
    Report(report::ReportArgs),
    /// Publish a finished result to ROS 2 over zenoh (latched CameraInfo, /tf_static) until Ctrl-C.
    Publish(publish::PublishArgs),
}

fn main() -> ExitCode {
    // Like every Unix filter: a closed stdout (`rigcal detect | head`) ends
    // the process quietly instead of panicking in println!.
    // SAFETY: setting a signal disposition before any thread is started.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Calibrate(args) => calibrate::run(args),
        Command::Check(args) => check::run(args),
        Command::Convert(args) => convert::run(args),
        Command::Detect(args) => detect::run(args),
        Command::Export(args) => export::run(args),
        Command::Run(args) => run::run(args),
        Command::Synth(args) => synth::run(args),
        Command::SolveSession(args) => solve_session::run(args),
        Command::SimRig(args) => sim_rig::run(args),
        Command::Undistort(args) => undistort::run(args),
        Command::Guide(args) => guide::run(args),
        Command::Report(args) => report::run(args),
        Command::Publish(args) => publish::run(args),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            eprintln!("rigcal: error: {}", message(&err));
            ExitCode::FAILURE
        }
    }
}

/// The error and its causes, each said once: many of the libraries'
/// errors already end with their cause's text ("cannot read X: No such
/// file"), which `{:#}` would repeat.
fn message(err: &anyhow::Error) -> String {
    let mut text = err.to_string();
    for cause in err.chain().skip(1) {
        let cause = cause.to_string();
        if !text.contains(&cause) {
            text.push_str(": ");
            text.push_str(&cause);
        }
    }
    text
}
