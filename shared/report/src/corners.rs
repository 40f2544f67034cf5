//! `corners.json`: detected chessboard corners of a set of images.
//!
//! ```json
//! {"image_size": [640, 480],
//!  "board": {"cols": 9, "rows": 6, "square_m": 0.03},
//!  "views": [{"name": "left01.jpg", "corners": [[244.4, 94.1], null, ...],
//!             "found": true, "partial": false, "sharpness": 3.1, "detect_ms": 0.8}]}
//! ```
//!
//! `corners` has `cols * rows` entries in row-major order of the board
//! (`null` = not seen). `found`, `partial`, `sharpness` and `detect_ms` are
//! written by `rigcal detect` and optional on input.

use std::path::Path;

use nalgebra::Vector2;
use rigcal_math::{Board, ViewObservation};
use serde::{Deserialize, Serialize};

use crate::ReportError;

/// `board`: the chessboard the corners belong to. Unknown keys are errors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoardSpec {
    /// Inner corners per row (OpenCV's pattern width), at least 2.
    pub cols: usize,
    /// Inner corners per column, at least 2 (`cols * rows` at most 10000).
    pub rows: usize,
    /// Side of one square, metres; positive and finite.
    pub square_m: f64,
}

/// One image's corners. Unknown keys are errors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CornersView {
    /// The view's name (the image file name for `rigcal detect`); it names
    /// the view in calibration.json and in error messages.
    pub name: String,
    /// `cols * rows` entries in the board's row-major order (`row * cols +
    /// col`): `[u, v]` in pixels, OpenCV pixel convention (the centre of
    /// the top-left pixel is `(0, 0)`), or null where the corner was not
    /// seen. Positions must be finite; they are not checked against
    /// `image_size`.
    pub corners: Vec<Option<[f64; 2]>>,
    /// Written by `rigcal detect`: every corner was found. Ignored on input.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub found: Option<bool>,
    /// Written by `rigcal detect`: some corners were found and labelled
    /// without ambiguity, not all. Ignored on input.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub partial: Option<bool>,
    /// Written by `rigcal detect`: median 10-90 % edge width over the
    /// board, pixels (lower is sharper, about 1.3 in focus; see
    /// `rigcal_detect::Detection::sharpness`). Ignored on input.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sharpness: Option<f64>,
    /// Written by `rigcal detect`: wall time in the detector for this
    /// image, milliseconds, decoding excluded (differs from run to run).
    /// Ignored on input.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detect_ms: Option<f64>,
}

/// A whole corners.json document as written and read, before validation
/// ([`CornersFile::validate`] turns it into a [`CornerSet`]). Unknown keys
/// are errors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CornersFile {
    /// `[width, height]` of every view, pixels; both positive.
    pub image_size: [u32; 2],
    /// The board all views show.
    pub board: BoardSpec,
    /// One entry per image, in the order they are calibrated.
    pub views: Vec<CornersView>,
}

/// A validated corners file: the board, image size and views for the solver.
#[derive(Debug, Clone)]
pub struct CornerSet {
    /// The board, checked (at least 2x2, square size positive and finite).
    pub board: Board,
    /// `[width, height]` in pixels, both positive.
    pub image_size: [u32; 2],
    /// The views in file order, each with exactly `board.corner_count()`
    /// finite corners or `None`s; views without any corner are kept (the
    /// solver reports them as unused).
    pub views: Vec<ViewObservation>,
}

impl CornersFile {
    /// Parse and validate a corners.json document; `path` names it in errors.
    ///
    /// Malformed JSON, unknown keys and everything
    /// [`validate`](Self::validate) refuses are [`ReportError::Format`].
    pub fn parse(path: &Path, text: &str) -> Result<CornerSet, ReportError> {
        let fmt = |message: String| ReportError::Format {
            path: path.to_path_buf(),
            message,
        };
        let doc: CornersFile = serde_json::from_str(text)
            .map_err(|e| fmt(format!("not a corners.json document: {e}")))?;
        doc.validate().map_err(fmt)
    }

    /// Read, parse and validate a corners.json file.
    ///
    /// A file that cannot be read (or is not UTF-8) is [`ReportError::Io`];
    /// the rest as [`parse`](Self::parse).
    pub fn load(path: &Path) -> Result<CornerSet, ReportError> {
        let text = std::fs::read_to_string(path).map_err(|source| ReportError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(path, &text)
    }

    /// Check the document and turn it into solver input.
    ///
    /// Fails, with a message naming the view and corner where there is one,
    /// on an invalid board, a zero image side, a view whose corner count is
    /// not `cols * rows`, or a non-finite corner. The `rigcal detect` extras
    /// (`found`, `partial`, `sharpness`, `detect_ms`) are not looked at.
    pub fn validate(&self) -> Result<CornerSet, String> {
        let board = Board::new(self.board.cols, self.board.rows, self.board.square_m)
            .map_err(|e| format!("board: {e}"))?;
        let [w, h] = self.image_size;
        if w == 0 || h == 0 {
            return Err(format!("image_size must be positive, got [{w}, {h}]"));
        }
        let mut views = Vec::with_capacity(self.views.len());
        for v in &self.views {
            if v.corners.len() != board.corner_count() {
                return Err(format!(
                    "view '{}' has {} corner entries, the {}x{} board has {}",
                    v.name,
                    v.corners.len(),
                    board.cols(),
                    board.rows(),
                    board.corner_count()
                ));
            }
            let mut corners = Vec::with_capacity(v.corners.len());
            for (i, c) in v.corners.iter().enumerate() {
                corners.push(match c {
                    Some([x, y]) if x.is_finite() && y.is_finite() => Some(Vector2::new(*x, *y)),
                    Some(_) => return Err(format!("view '{}' corner {i} is not finite", v.name)),
                    None => None,
                });
            }
            views.push(ViewObservation {
                name: v.name.clone(),
                corners,
            });
        }
        Ok(CornerSet {
            board,
            image_size: self.image_size,
            views,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn doc(corners: &str) -> String {
        format!(
            r#"{{"image_size":[640,480],"board":{{"cols":2,"rows":2,"square_m":0.03}},"views":[{{"name":"a.png","corners":{corners}}}]}}"#
        )
    }

    #[test]
    fn valid_documents_parse() {
        let set =
            CornersFile::parse(Path::new("c.json"), &doc("[[1,2],null,[3,4],[5,6]]")).unwrap();
        assert_eq!(set.views[0].corners[1], None);
        assert_eq!(set.views[0].corners[2], Some(Vector2::new(3.0, 4.0)));
    }

    #[test]
    fn errors_name_the_file_and_view() {
        let e = CornersFile::parse(Path::new("c.json"), &doc("[[1,2],null,[3,4]]"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("c.json") && e.contains("'a.png'") && e.contains("has 3 corner entries"),
            "{e}"
        );
        let e = CornersFile::parse(Path::new("c.json"), &doc("[[1,2],null,[3,4],[5,1e999]]"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("c.json"), "{e}");
        let e = CornersFile::parse(Path::new("c.json"), "{\"image_size\":[1,2]")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("c.json") && e.contains("not a corners.json"),
            "{e}"
        );
        let e = CornersFile::parse(
            Path::new("c.json"),
            &doc("[[1,2],null,[3,4],[5,6]]").replace("0.03", "-1"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("square size"), "{e}");
    }
}
