//! `rigcal export`: a result in another format.
//!
//! ```text
//! rigcal export --format opencv|ros|kalibr|json RESULT [--out DIR]
//! ```
//!
//! `RESULT` is a result directory (`rigcal calibrate`'s, or a run's with a
//! subdirectory per camera), a calibration.json, or an OpenCV, ROS or
//! Kalibr YAML that rigcal (or the tool itself) wrote. The files written
//! are the format's files of a result directory (`opencv.yaml`,
//! `camera_info.yaml`, `kalibr.yaml`, or `calibration.json`), laid out as
//! the source is (one camera: in `DIR`; several: `DIR/<camera>/...` with the
//! joint files at the top). `--out` defaults to `export-<format>` beside
//! the source (in the directory, for a directory), so the source's own
//! files are never replaced.
//!
//! JSON from JSON copies the files as they are (nothing to convert);
//! JSON from a YAML holds the intrinsics and the stereo transform only
//! (the YAML formats carry no uncertainty).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use rigcal_export::{files, read_result, Format, Layout, WriteReport};
use rigcal_report::calibration::InputFile;

/// The arguments of `rigcal export`.
#[derive(clap::Args, Debug)]
pub struct ExportArgs {
    /// The format to write: opencv, ros, kalibr or json.
    #[arg(long, value_parser = parse_format)]
    format: Format,
    /// Output directory (default: `export-<format>` beside RESULT).
    #[arg(long)]
    out: Option<PathBuf>,
    /// A result directory, a calibration.json, or an OpenCV / ROS / Kalibr YAML.
    #[arg(value_name = "RESULT")]
    result: PathBuf,
}

fn parse_format(s: &str) -> Result<Format, String> {
    Format::from_name(s)
        .ok_or_else(|| format!("unknown format '{s}': use opencv, ros, kalibr or json"))
}

/// Converts, prints what was written.
pub fn run(args: ExportArgs) -> anyhow::Result<ExitCode> {
    let (set, source_format) = read_result(&args.result)?;
    let out = args.out.clone().unwrap_or_else(|| {
        let base = if args.result.is_dir() {
            args.result.clone()
        } else {
            args.result
                .parent()
                .map(Path::to_path_buf)
                .unwrap_or_default()
        };
        base.join(format!("export-{}", args.format.name()))
    });
    let layout = if set.cameras.len() == 1 && set.pairs.is_empty() {
        Layout::Single
    } else {
        Layout::PerCamera
    };
    let report = match (args.format, source_format) {
        (Format::Json, Format::Json) => copy_json(&args.result, &out)?,
        (Format::Json, _) => {
            eprintln!(
                "note: {} carries no uncertainty: the calibration.json written holds the intrinsics{} only",
                args.result.display(),
                if set.pairs.is_empty() { "" } else { " and the stereo transform" }
            );
            let source = InputFile::of(&args.result)?;
            rigcal_export::json::write_minimal(&out, &set, layout, Some(source))
        }
        (f, _) => rigcal_export::write_formats(&out, &set, layout, &[f]),
    };
    if report.written.is_empty() && report.failed.is_empty() {
        anyhow::bail!(
            "{}: nothing to write as {} (a joint file needs two cameras calibrated together)",
            args.result.display(),
            args.format.name()
        );
    }
    finish(report)
}

/// calibration.json (and summary.json) copied as they are.
fn copy_json(result: &Path, out: &Path) -> anyhow::Result<WriteReport> {
    let mut report = WriteReport::default();
    let mut copy = |from: PathBuf, to: PathBuf| -> anyhow::Result<()> {
        let bytes =
            std::fs::read(&from).with_context(|| format!("cannot read {}", from.display()))?;
        rigcal_report::write_atomic(&to, &bytes)?;
        report.written.push(to);
        Ok(())
    };
    if !result.is_dir() {
        copy(result.to_path_buf(), out.join(files::CALIBRATION))?;
        return Ok(report);
    }
    if result.join(files::CALIBRATION).is_file() {
        copy(
            result.join(files::CALIBRATION),
            out.join(files::CALIBRATION),
        )?;
        return Ok(report);
    }
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(result)
        .with_context(|| format!("cannot read {}", result.display()))?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.join(files::CALIBRATION).is_file())
        .collect();
    dirs.sort();
    for d in dirs {
        let name = d
            .file_name()
            .expect("a directory entry has a name")
            .to_owned();
        copy(
            d.join(files::CALIBRATION),
            out.join(name).join(files::CALIBRATION),
        )?;
    }
    if result.join(files::SUMMARY).is_file() {
        copy(result.join(files::SUMMARY), out.join(files::SUMMARY))?;
    }
    Ok(report)
}

/// Prints a write's warnings (stderr) and files; every failed file is
/// named, and any failure is the command's error (what was written stays).
pub fn finish(report: WriteReport) -> anyhow::Result<ExitCode> {
    for w in &report.warnings {
        eprintln!("warning: {w}");
    }
    for p in &report.written {
        println!("wrote {}", p.display());
    }
    let failures = report.failures();
    match failures.as_slice() {
        [] => Ok(ExitCode::SUCCESS),
        [one] => anyhow::bail!("{one}"),
        many => anyhow::bail!(
            "{} files could not be written: {}",
            many.len(),
            many.join("; ")
        ),
    }
}
