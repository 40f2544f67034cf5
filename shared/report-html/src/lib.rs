//! The calibration report: one self-contained `report.html` per result,
//! its plots embedded as PNG data URIs (nothing is loaded from the network
//! when it is viewed), and the same plots as PNG files beside it.
//!
//! Contract of [`write_report`]`(dir)`:
//!
//! * `dir` holding a `calibration.json` (what `rigcal calibrate` writes):
//!   `dir/report.html` and `dir/report/*.png`.
//! * `dir` a pipeline's out dir (one subdirectory per camera with its
//!   `calibration.json`, and `summary.json`): `dir/report.html` covering
//!   every camera and the robot session (`dir/report/session-*.png`), and
//!   `dir/<camera>/report.html` with `dir/<camera>/report/*.png` for each
//!   camera.
//!
//! It only reads the result files: calibration.json and summary.json are
//! never written, and every file it writes goes through
//! [`rigcal_report::write_atomic`], so a failed report leaves the results as
//! they were. Older or partial files are reported as far as they go (a file
//! without `residuals` gets no residual plots, and the page says why); a
//! directory with nothing to report, or a calibration.json that is not JSON,
//! is an error naming the file.
//!
//! Plots per camera: residual vectors over the image, per-view RMS (removed
//! views marked), residual histogram against the Rayleigh density of the
//! solver's residual sigma, corner coverage of the sensor, projection
//! uncertainty (1 sigma, from the intrinsics covariance through the model's
//! Jacobian, with the area below 0.1 px outlined), the distortion field, and
//! one view before and after undistortion (its image found through the
//! file's `provenance`; see `before_after`).
//! Per robot session (summary.json with a `scene`): top-down and side views
//! of the rig, board poses, stations and cameras on the map, and the mount
//! of every method in the base frame with its 1-sigma ellipse.
//!
//! Key design decision: the plots are drawn by plotters into an RGB buffer
//! (pure Rust, text from the DejaVu Sans compiled in from `fonts/`) and
//! encoded with `image`; no system font or graphics library is needed.
//!
//! ```no_run
//! let written = rigcal_report_html::write_report(std::path::Path::new("out"))?;
//! for page in &written.html {
//!     println!("wrote {}", page.display());
//! }
//! # Ok::<(), rigcal_report_html::ReportHtmlError>(())
//! ```

mod before_after;
mod camera_plots;
mod draw;
mod html;
mod input;
mod scene_plots;
#[cfg(test)]
mod tests;

use std::path::{Path, PathBuf};

pub use input::{CALIBRATION_FILE, SUMMARY_FILE};

/// The page's file name, in the result dir.
pub const REPORT_FILE: &str = "report.html";
/// The folder of the PNG files, in the result dir.
pub const PLOT_DIR: &str = "report";

/// Why no report could be made. Each variant names the file or directory.
#[derive(Debug, thiserror::Error)]
pub enum ReportHtmlError {
    /// `dir` has no `calibration.json`, no camera subdirectory with one and
    /// no `summary.json`: nothing to report.
    #[error("{dir}: no calibration.json, no camera subdirectory with one and no summary.json: not a result directory")]
    NotAResultDir {
        /// The directory that was given.
        dir: PathBuf,
    },
    /// `path` could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// What the operating system reported.
        #[source]
        source: std::io::Error,
    },
    /// `path` is not a result file that can be reported (not JSON, or no
    /// `image_size`).
    #[error("{path}: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// Drawing the plot that was to go to `path` failed.
    #[error("{path}: cannot draw the plot: {message}")]
    Plot {
        /// The PNG file the plot was for.
        path: PathBuf,
        /// What the plotting library reported.
        message: String,
    },
    /// Writing a report file failed (the message names it).
    #[error(transparent)]
    Write(#[from] rigcal_report::ReportError),
}

/// What [`write_report`] wrote.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WrittenReport {
    /// Every `report.html`, the top-level one first.
    pub html: Vec<PathBuf>,
    /// Every PNG file.
    pub png: Vec<PathBuf>,
    /// What the report could not show, and why (a camera file that does not
    /// read, a file without residuals, a singular covariance, ...), as
    /// sentences; the pages say the same.
    pub notes: Vec<String>,
}

/// Writes the report of the result directory `dir` (see the crate docs for
/// the layout) and returns what it wrote.
pub fn write_report(dir: &Path) -> Result<WrittenReport, ReportHtmlError> {
    let results = input::read_results(dir)?;
    let mut written = WrittenReport::default();
    let mut sections = Vec::new();
    let mut cameras = results.cameras.clone();
    for camera in &mut cameras {
        let plot_dir = camera.dir.join(PLOT_DIR);
        let mut notes = Vec::new();
        let plots = camera_plots::plots(camera, &plot_dir, &mut notes)?;
        camera.notes.extend(notes);
        written.notes.extend(camera.notes.iter().cloned());
        sections.push(plots);
    }
    let sections: Vec<_> = cameras.iter().zip(sections).collect();
    let session_plots = match &results.session {
        Some(s) => {
            written.notes.extend(s.notes_for_report.iter().cloned());
            scene_plots::plots(s, &dir.join(PLOT_DIR))?
        }
        None => Vec::new(),
    };
    for bad in &results.unreadable {
        written.notes.push(bad.clone());
    }
    // PNG files first, then the pages: a page never refers to a missing file.
    let pipeline = results.is_pipeline();
    for (camera, plots) in &sections {
        for p in plots {
            let path = camera.dir.join(PLOT_DIR).join(&p.file_name);
            rigcal_report::write_atomic(&path, &p.png)?;
            written.png.push(path);
        }
    }
    for p in &session_plots {
        let path = dir.join(PLOT_DIR).join(&p.file_name);
        rigcal_report::write_atomic(&path, &p.png)?;
        written.png.push(path);
    }
    let top = html::page(&html::Page {
        dir,
        title: if pipeline {
            "rigcal calibration report".to_string()
        } else {
            format!("rigcal calibration report: {}", sections[0].0.id)
        },
        session: results
            .session
            .as_ref()
            .map(|s| (s, session_plots.as_slice())),
        cameras: &sections
            .iter()
            .map(|(c, p)| (*c, p.as_slice()))
            .collect::<Vec<_>>(),
        unreadable: &results.unreadable,
    });
    let top_path = dir.join(REPORT_FILE);
    rigcal_report::write_atomic(&top_path, top.as_bytes())?;
    written.html.push(top_path);
    if pipeline {
        for (camera, plots) in &sections {
            let page = html::page(&html::Page {
                dir: &camera.dir,
                title: format!("rigcal calibration report: {}", camera.id),
                session: None,
                cameras: &[(*camera, plots.as_slice())],
                unreadable: &[],
            });
            let path = camera.dir.join(REPORT_FILE);
            rigcal_report::write_atomic(&path, page.as_bytes())?;
            written.html.push(path);
        }
    }
    // The plot directories are the report's own: a PNG this report did not
    // write is from an earlier one (a plot that no longer applies, such as
    // the session views of a result re-solved without a scene) and would
    // be mistaken for part of this one. Removed only now, once the pages
    // that refer to what stays are written.
    let mut plot_dirs: Vec<PathBuf> = cameras.iter().map(|c| c.dir.join(PLOT_DIR)).collect();
    plot_dirs.push(dir.join(PLOT_DIR));
    plot_dirs.sort();
    plot_dirs.dedup();
    for d in plot_dirs {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in entries.flatten() {
            let path = e.path();
            if path.extension().is_some_and(|x| x == "png") && !written.png.contains(&path) {
                if let Err(err) = std::fs::remove_file(&path) {
                    written.notes.push(format!(
                        "could not remove the stale plot {}: {err}",
                        path.display()
                    ));
                }
            }
        }
    }
    Ok(written)
}
