//! `rigcal detect`: find the chessboard in image files.
//!
//! ```text
//! rigcal detect --board 9x6 [--square 30mm] [--json] IMAGES_OR_DIRS...
//! ```
//!
//! Prints, per image, `found`, `partial` or `not found` with the corner
//! count and the reason. With `--json` the per-image lines go to standard
//! error and standard output gets the `corners.json` document
//! (`rigcal_report::corners`): `views[].name` is the file name, `corners`
//! row-major with `null` for missing corners, plus `found`, `partial`,
//! `sharpness` and `detect_ms` (time in the detector, decoding excluded).
//!
//! A file that cannot be read (missing, truncated, not an image, too large)
//! gets a message and is skipped; the exit status is non-zero only when no
//! image at all could be read. Directories are listed (not recursively) for
//! files with an image extension, in name order.
//!
//! [`detect_files`] is the same loop for other subcommands (`calibrate`).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{bail, Context};
use clap::Args;
use rigcal_detect::{detect_chessboard, BoardSize, Detection, DetectorConfig};
use rigcal_report::corners::{BoardSpec, CornersFile, CornersView};

/// Arguments of `rigcal detect`.
#[derive(Debug, Args)]
pub struct DetectArgs {
    /// Inner corners of the chessboard, COLSxROWS (e.g. 9x6).
    #[arg(long, value_parser = parse_board)]
    pub board: BoardSize,
    /// Square size written to the corners.json board (e.g. 30mm).
    #[arg(long, default_value = "30mm", value_parser = crate::calibrate::parse_length_m)]
    pub square: f64,
    /// Print the corners.json document to standard output.
    #[arg(long)]
    pub json: bool,
    /// Image files or directories of images.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
}

fn parse_board(s: &str) -> Result<BoardSize, String> {
    BoardSize::parse(s).ok_or_else(|| {
        format!("'{s}' is not a board size COLSxROWS with 2..64 inner corners each (e.g. 9x6)")
    })
}

/// What happened to one input file.
pub enum FileOutcome {
    /// Decoded and searched.
    Detected {
        detection: Detection,
        width: u32,
        height: u32,
        detect_ms: f64,
    },
    /// Could not be read as an image.
    Unreadable(String),
}

/// One input file and its outcome.
pub struct FileResult {
    pub path: PathBuf,
    pub name: String,
    pub outcome: FileOutcome,
}

/// Expand directories (non-recursive, sorted, image extensions only).
pub fn expand_inputs(inputs: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for input in inputs {
        if input.is_dir() {
            let mut files: Vec<PathBuf> = std::fs::read_dir(input)
                .with_context(|| format!("cannot list {}", input.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_file() && rigcal_imageio::has_image_extension(p))
                .collect();
            files.sort();
            out.extend(files);
        } else {
            out.push(input.clone());
        }
    }
    Ok(out)
}

/// Detect the board in every file; `report` is called after each one.
pub fn detect_files(
    files: &[PathBuf],
    board: BoardSize,
    mut report: impl FnMut(&FileResult),
) -> Vec<FileResult> {
    let config = DetectorConfig::new(board);
    let mut results = Vec::with_capacity(files.len());
    for path in files {
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| path.display().to_string());
        let outcome = match rigcal_imageio::read_gray(path).map_err(|e| e.to_string()) {
            Ok(gray) => {
                let start = Instant::now();
                let detection = detect_chessboard(&gray.view(), &config);
                let detect_ms = start.elapsed().as_secs_f64() * 1e3;
                FileOutcome::Detected {
                    detection,
                    width: gray.width as u32,
                    height: gray.height as u32,
                    detect_ms,
                }
            }
            Err(e) => FileOutcome::Unreadable(e),
        };
        let r = FileResult {
            path: path.clone(),
            name,
            outcome,
        };
        report(&r);
        results.push(r);
    }
    results
}

/// The corners.json document of the readable results. Views whose size
/// differs from the first readable image are left out (one document has one
/// image size); their names are returned.
pub fn corners_file(
    results: &[FileResult],
    board: BoardSize,
    square_m: f64,
) -> Option<(CornersFile, Vec<String>)> {
    let mut size = None;
    let mut views = Vec::new();
    let mut skipped = Vec::new();
    for r in results {
        let FileOutcome::Detected {
            detection,
            width,
            height,
            detect_ms,
        } = &r.outcome
        else {
            continue;
        };
        let s = *size.get_or_insert([*width, *height]);
        if s != [*width, *height] {
            skipped.push(r.name.clone());
            continue;
        }
        views.push(CornersView {
            name: r.name.clone(),
            corners: detection.grid(),
            found: Some(detection.found),
            partial: Some(detection.partial),
            sharpness: detection.sharpness,
            detect_ms: Some(*detect_ms),
        });
    }
    let image_size = size?;
    Some((
        CornersFile {
            image_size,
            board: BoardSpec {
                cols: board.cols(),
                rows: board.rows(),
                square_m,
            },
            views,
        },
        skipped,
    ))
}

/// One line per image, for people.
pub fn describe(r: &FileResult) -> String {
    match &r.outcome {
        FileOutcome::Unreadable(e) => format!("{}: unreadable: {}", r.path.display(), e.trim()),
        FileOutcome::Detected {
            detection: d,
            detect_ms,
            ..
        } => {
            let total = d.board.corner_count();
            let sharp = d
                .sharpness
                .map(|s| format!(", edge width {s:.2} px"))
                .unwrap_or_default();
            if d.found {
                format!(
                    "{}: found {}/{total} corners{sharp} ({detect_ms:.2} ms)",
                    r.path.display(),
                    d.corners.len()
                )
            } else if d.partial {
                format!(
                    "{}: partial {}/{total} corners{sharp} ({detect_ms:.2} ms)",
                    r.path.display(),
                    d.corners.len()
                )
            } else {
                let why = d.reason.map(|r| r.describe()).unwrap_or("no board");
                format!(
                    "{}: not found, 0/{total} corners: {why} ({detect_ms:.2} ms)",
                    r.path.display()
                )
            }
        }
    }
}

/// `rigcal detect`.
pub fn run(args: DetectArgs) -> anyhow::Result<ExitCode> {
    let files = expand_inputs(&args.inputs)?;
    if files.is_empty() {
        bail!(
            "no image files in {}",
            args.inputs
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let json = args.json;
    let results = detect_files(&files, args.board, |r| {
        let line = describe(r);
        if json {
            eprintln!("{line}");
        } else {
            println!("{line}");
        }
    });
    let readable = results
        .iter()
        .filter(|r| matches!(r.outcome, FileOutcome::Detected { .. }))
        .count();
    let found = results
        .iter()
        .filter(
            |r| matches!(&r.outcome, FileOutcome::Detected { detection, .. } if detection.found),
        )
        .count();
    let partial = results
        .iter()
        .filter(
            |r| matches!(&r.outcome, FileOutcome::Detected { detection, .. } if detection.partial),
        )
        .count();
    let summary = format!(
        "{} images: {found} found, {partial} partial, {} not found, {} unreadable",
        results.len(),
        readable - found - partial,
        results.len() - readable
    );
    if json {
        eprintln!("{summary}");
        if let Some((doc, skipped)) = corners_file(&results, args.board, args.square) {
            for name in skipped {
                eprintln!("{name}: left out of corners.json: its size differs from the first image's {:?}", doc.image_size);
            }
            println!("{}", serde_json::to_string_pretty(&doc)?);
        }
    } else {
        println!("{summary}");
    }
    if readable == 0 {
        eprintln!("rigcal detect: no image could be read");
        return Ok(ExitCode::FAILURE);
    }
    Ok(ExitCode::SUCCESS)
}
