//! `rigcal report RESULT_DIR`: the calibration report of a result
//! directory (see `rigcal_report_html` for what it writes and shows).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;

#[derive(clap::Args)]
pub struct ReportArgs {
    /// A result directory: one with a calibration.json (`rigcal calibrate
    /// --out`), or a pipeline's out dir (a subdirectory per camera, and
    /// summary.json).
    pub dir: PathBuf,
}

pub fn run(args: ReportArgs) -> anyhow::Result<ExitCode> {
    let written = rigcal_report_html::write_report(&args.dir)
        .with_context(|| format!("no report for {}", args.dir.display()))?;
    for note in &written.notes {
        eprintln!("rigcal report: note: {note}");
    }
    for page in &written.html {
        println!("{}", page.display());
    }
    eprintln!(
        "rigcal report: {} page(s), {} PNG plot(s)",
        written.html.len(),
        written.png.len()
    );
    Ok(ExitCode::SUCCESS)
}
