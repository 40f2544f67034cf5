//! `rigcal calibrate`: intrinsics of one camera from images or corners.json.
//!
//! ```text
//! rigcal calibrate --board 9x6 --square 30mm [--model brown5|brown8|kb4] [--fix-k3] [--out DIR] IMAGES_OR_DIRS...
//! rigcal calibrate --corners corners.json [same options]
//! ```
//!
//! Writes `DIR/calibration.json` atomically, then the same result in the
//! other formats (`opencv.yaml`, `camera_info.yaml`, `kalibr.yaml`, see
//! `rigcal_export`), and prints a short summary. The result's provenance
//! lists every input file (the images, or the corners.json) with its
//! SHA-256.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use rigcal_math::aggregate::zscore_average;
use rigcal_math::calibrate::{
    calibrate, CalibrationOptions, FixedParameters, OutlierRejection, RobustLoss,
};
use rigcal_math::{Board, CameraModel, ViewObservation};
use rigcal_report::calibration::{
    aggregation_section, CalibrationFile, InputFile, Provenance, RunEntry,
};
use rigcal_report::corners::{CornerSet, CornersFile};

#[derive(clap::Args, Debug)]
pub struct CalibrateArgs {
    /// Inner corners of the chessboard, COLSxROWS (e.g. 9x6).
    #[arg(long, value_parser = parse_board_size)]
    pub board: Option<(usize, usize)>,
    /// Square size with unit: 30mm, 3cm or 0.03m.
    #[arg(long, value_parser = parse_length_m)]
    pub square: Option<f64>,
    /// Distortion model.
    #[arg(long, default_value = "brown5", value_parser = parse_model)]
    pub model: CameraModel,
    /// Hold k3 at zero (recommended for narrow lenses or few views).
    #[arg(long)]
    pub fix_k3: bool,
    /// Hold fx / fy at 1.
    #[arg(long)]
    pub fix_aspect: bool,
    /// Hold p1 = p2 = 0.
    #[arg(long)]
    pub zero_tangential: bool,
    /// Hold the principal point at the image centre.
    #[arg(long)]
    pub fix_principal_point: bool,
    /// Robust loss on corner residuals: none, huber:PX or cauchy:PX.
    #[arg(long, default_value = "none", value_parser = parse_loss)]
    pub loss: RobustLoss,
    /// Keep every corner and view (no iterative outlier rejection).
    #[arg(long)]
    pub no_outlier_rejection: bool,
    /// Also calibrate consecutive runs of N views separately and aggregate
    /// them as the paper does (z-score filter + mean), reported beside the
    /// joint solve.
    #[arg(long, value_name = "N")]
    pub run_size: Option<usize>,
    /// |z| above which a run's parameter is dropped in the aggregation.
    #[arg(long, default_value_t = 1.0)]
    pub zscore: f64,
    /// Camera id written into the result.
    #[arg(long)]
    pub camera: Option<String>,
    /// Output directory.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// Read corners from a corners.json file instead of detecting them.
    #[arg(long, conflicts_with = "inputs")]
    pub corners: Option<PathBuf>,
    /// Image files or directories of images.
    #[arg(value_name = "IMAGES_OR_DIRS")]
    pub inputs: Vec<PathBuf>,
}

pub(crate) fn parse_board_size(s: &str) -> Result<(usize, usize), String> {
    let (a, b) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("'{s}' is not COLSxROWS (e.g. 9x6)"))?;
    let cols: usize = a
        .trim()
        .parse()
        .map_err(|_| format!("'{a}' is not a corner count"))?;
    let rows: usize = b
        .trim()
        .parse()
        .map_err(|_| format!("'{b}' is not a corner count"))?;
    Board::new(cols, rows, 1.0).map_err(|e| e.to_string())?;
    Ok((cols, rows))
}

/// `30mm`, `3cm`, `0.03m` -> metres. A bare number is refused: a square size
/// off by 1000 silently scales every translation.
pub fn parse_length_m(s: &str) -> Result<f64, String> {
    let s = s.trim();
    let (num, scale) = if let Some(n) = s.strip_suffix("mm") {
        (n, 1e-3)
    } else if let Some(n) = s.strip_suffix("cm") {
        (n, 1e-2)
    } else if let Some(n) = s.strip_suffix('m') {
        (n, 1.0)
    } else {
        return Err(format!("'{s}' needs a unit: mm, cm or m (e.g. 30mm)"));
    };
    let v: f64 = num
        .trim()
        .parse()
        .map_err(|_| format!("'{s}' is not a length"))?;
    if !(v.is_finite() && v > 0.0) {
        return Err(format!("'{s}' must be positive"));
    }
    Ok(v * scale)
}

pub(crate) fn parse_model(s: &str) -> Result<CameraModel, String> {
    s.parse()
}

fn parse_loss(s: &str) -> Result<RobustLoss, String> {
    let (kind, arg) = s.split_once(':').unwrap_or((s, ""));
    let px = || -> Result<f64, String> {
        let v: f64 = arg
            .parse()
            .map_err(|_| format!("'{s}': the loss needs a scale in px, e.g. huber:1.0"))?;
        if v > 0.0 && v.is_finite() {
            Ok(v)
        } else {
            Err(format!("'{s}': the scale must be positive"))
        }
    };
    match kind {
        "none" => Ok(RobustLoss::None),
        "huber" => Ok(RobustLoss::Huber {
            threshold_px: px()?,
        }),
        "cauchy" => Ok(RobustLoss::Cauchy { scale_px: px()? }),
        _ => Err(format!(
            "unknown loss '{s}': use none, huber:PX or cauchy:PX"
        )),
    }
}

impl CalibrateArgs {
    pub fn options(&self) -> CalibrationOptions {
        CalibrationOptions {
            model: self.model,
            fix: FixedParameters {
                k3: self.fix_k3,
                aspect_ratio: self.fix_aspect,
                zero_tangential: self.zero_tangential,
                principal_point: self.fix_principal_point,
            },
            loss: self.loss,
            outliers: OutlierRejection {
                enabled: !self.no_outlier_rejection,
                ..OutlierRejection::default()
            },
            ..CalibrationOptions::default()
        }
    }
}

pub fn run(args: CalibrateArgs) -> anyhow::Result<ExitCode> {
    let set = load_corner_set(&args)?;
    let options = args.options();
    let source = args
        .corners
        .as_ref()
        .map_or_else(|| "the images".to_string(), |p| p.display().to_string());
    let cal = calibrate(&set.board, set.image_size, &set.views, &options)
        .with_context(|| format!("calibrating from {source}"))?;
    let mut file = CalibrationFile::new(&cal, &set.views, &options);
    file.set_model_fit(&rigcal_math::calibrate::misfit::assess_fit(
        &set.board, &set.views, &options, &cal, None,
    ));
    file.camera = args.camera.clone();
    if let Some(n) = args.run_size {
        file.aggregation = Some(aggregate_runs(&set, &options, n, args.zscore)?);
    }
    file.provenance = Some(provenance(&args)?);
    let id = file.camera.clone().unwrap_or_else(|| "camera".into());
    let report = rigcal_export::write_result_files(
        &args.out,
        &[(id, file.clone())],
        None,
        rigcal_export::Layout::Single,
    )?;
    let path = args.out.join(rigcal_export::files::CALIBRATION);
    print_summary(&file, &path);
    crate::export::finish(report)
}

/// Every input file, hashed: the corners.json, or each image given.
fn provenance(args: &CalibrateArgs) -> anyhow::Result<Provenance> {
    let files = match &args.corners {
        Some(p) => vec![p.clone()],
        None => crate::detect::expand_inputs(&args.inputs)?,
    };
    Ok(Provenance {
        pipeline: None,
        pipeline_text: None,
        inputs: files
            .iter()
            .map(|p| InputFile::of(p))
            .collect::<Result<_, _>>()?,
    })
}

fn load_corner_set(args: &CalibrateArgs) -> anyhow::Result<CornerSet> {
    if let Some(path) = &args.corners {
        let mut set = CornersFile::load(path)?;
        if let Some((cols, rows)) = args.board {
            if (cols, rows) != (set.board.cols(), set.board.rows()) {
                bail!(
                    "{}: the file's board is {}x{}, but --board says {cols}x{rows}",
                    path.display(),
                    set.board.cols(),
                    set.board.rows()
                );
            }
        }
        if let Some(square) = args.square {
            set.board = Board::new(set.board.cols(), set.board.rows(), square)?;
        }
        return Ok(set);
    }
    if args.inputs.is_empty() {
        bail!("give image files or directories, or --corners corners.json");
    }
    let (Some((cols, rows)), Some(square)) = (args.board, args.square) else {
        bail!("calibrating from images needs --board COLSxROWS and --square SIZE (e.g. --board 9x6 --square 30mm)");
    };
    let board = Board::new(cols, rows, square)?;
    detect_corner_set(&args.inputs, board, &args.out)
}

/// Detect the board in every image (with a progress bar), keep the images
/// where it was found (whole or partial), and say which were not usable.
/// The detected corners are written beside the result as `corners.json`, so
/// a calibration can be re-run or audited without detecting again.
fn detect_corner_set(inputs: &[PathBuf], board: Board, out: &Path) -> anyhow::Result<CornerSet> {
    let files = crate::detect::expand_inputs(inputs)?;
    if files.is_empty() {
        bail!(
            "no image files in {}",
            inputs
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let size = rigcal_detect::BoardSize::new(board.cols(), board.rows())?;
    let bar = indicatif::ProgressBar::new(files.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("detecting {bar:30} {pos}/{len} {msg}")
            .expect("valid template"),
    );
    let results = crate::detect::detect_files(&files, size, |r| {
        bar.set_message(r.name.clone());
        bar.inc(1);
    });
    bar.finish_and_clear();
    for r in &results {
        let usable = matches!(&r.outcome, crate::detect::FileOutcome::Detected { detection, .. } if detection.found || detection.partial);
        if !usable {
            eprintln!("  skipped {}", crate::detect::describe(r));
        }
    }
    let Some((mut doc, other_size)) = crate::detect::corners_file(&results, size, board.square_m())
    else {
        bail!("none of the {} images could be read", files.len());
    };
    for name in other_size {
        eprintln!("  skipped {name}: its size differs from the first image's");
    }
    doc.views.retain(|v| v.corners.iter().any(|c| c.is_some()));
    let json = serde_json::to_string_pretty(&doc)? + "\n";
    rigcal_report::write_atomic(&out.join("corners.json"), json.as_bytes())?;
    doc.validate()
        .map_err(|e| anyhow::anyhow!("detected corners: {e}"))
}

/// The paper's procedure: calibrate consecutive runs of `run_size` views
/// separately, then z-score-filter and average each parameter.
fn aggregate_runs(
    set: &CornerSet,
    options: &CalibrationOptions,
    run_size: usize,
    threshold: f64,
) -> anyhow::Result<rigcal_report::calibration::Aggregation> {
    if run_size < 3 {
        bail!("--run-size must be at least 3 views, got {run_size}");
    }
    let mut runs = Vec::new();
    let mut params = Vec::new();
    for chunk in set.views.chunks(run_size) {
        let views: Vec<ViewObservation> = chunk.to_vec();
        let names = views.iter().map(|v| v.name.clone()).collect();
        match calibrate(&set.board, set.image_size, &views, options) {
            Ok(c) => {
                params.push(c.camera.params());
                runs.push(RunEntry {
                    views: names,
                    params: Some(c.camera.params()),
                    rms_px: Some(c.rms_px),
                    error: None,
                });
            }
            Err(e) => runs.push(RunEntry {
                views: names,
                params: None,
                rms_px: None,
                error: Some(e.to_string()),
            }),
        }
    }
    let Some(filtered) = zscore_average(&params, threshold) else {
        bail!(
            "no run of {run_size} views could be calibrated: {:?}",
            runs.iter()
                .filter_map(|r| r.error.as_deref())
                .collect::<Vec<_>>()
        );
    };
    Ok(aggregation_section(
        options.model,
        run_size,
        threshold,
        runs,
        &filtered,
    ))
}

fn print_summary(file: &CalibrationFile, path: &Path) {
    let used = file.views.iter().filter(|v| v.used).count();
    // A null sigma (not determined by the data) prints as inf.
    let sd = |k: &str| {
        file.std_dev
            .get(k)
            .and_then(|v| v.as_f64())
            .unwrap_or(f64::INFINITY)
    };
    let k = &file.camera_matrix;
    println!(
        "{} camera, {}x{}, {} of {} views, {} corners, RMS {:.4} px",
        file.model,
        file.image_size[0],
        file.image_size[1],
        used,
        file.views.len(),
        file.solver.corners_used,
        file.rms_px
    );
    println!(
        "  fx = {:.3} +- {:.3}   fy = {:.3} +- {:.3}",
        k[0][0],
        sd("fx"),
        k[1][1],
        sd("fy")
    );
    println!(
        "  cx = {:.3} +- {:.3}   cy = {:.3} +- {:.3}",
        k[0][2],
        sd("cx"),
        k[1][2],
        sd("cy")
    );
    let names = &file.covariance.parameters[4..];
    let dist: Vec<String> = names
        .iter()
        .zip(&file.distortion)
        .map(|(n, v)| format!("{n} = {v:.5} +- {:.5}", sd(n)))
        .collect();
    println!("  {}", dist.join("   "));
    println!(
        "  projection uncertainty: {:.3} px at the centre, {:.3} px worst",
        file.projection_uncertainty.centre_px, file.projection_uncertainty.max_px
    );
    if !file.removed.is_empty() {
        println!("  removed {} outliers:", file.removed.len());
        for r in file.removed.iter().take(10) {
            match r.corner {
                Some(c) => println!("    {} corner {c}: {}", r.view, r.reason),
                None => println!("    {} (whole view): {}", r.view, r.reason),
            }
        }
    }
    if let Some(a) = &file.aggregation {
        println!(
            "  paper aggregation over {} runs of {} views: fx = {:.3}, fy = {:.3}, cx = {:.3}, cy = {:.3}",
            a.runs.len(),
            a.run_size,
            a.camera_matrix[0][0],
            a.camera_matrix[1][1],
            a.camera_matrix[0][2],
            a.camera_matrix[1][2]
        );
    }
    for w in &file.warnings {
        println!("  warning: {}", w.message);
    }
    println!("wrote {}", path.display());
}
