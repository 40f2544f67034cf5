//! `rigcal calibrate`: intrinsics of one camera from images or corners.json.

use std::process::ExitCode;

#[derive(clap::Args)]
pub struct CalibrateArgs {}

pub fn run(_args: CalibrateArgs) -> anyhow::Result<ExitCode> {
    anyhow::bail!("rigcal calibrate is being built")
}
