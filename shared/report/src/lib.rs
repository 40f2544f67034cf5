//! rigcal's file formats and how they are written.
//!
//! * [`corners`]: `corners.json`, what `rigcal detect --json` writes and
//!   `rigcal calibrate --corners` reads.
//! * [`calibration`]: `calibration.json`, the result of a calibration.
//! * [`extrinsics`]: the `extrinsics` entries of calibration.json,
//!   summary.json and truth.json (a transform, its method and uncertainty).
//! * [`progress`]: the solver's running calibration during a session (its
//!   `progress` output), not a file.
//! * [`write_atomic`]: every result file is written to a temporary file in
//!   the same directory, synced and renamed over the target, so a crash never
//!   leaves a half-written calibration.

pub mod calibration;
pub mod corners;
pub mod extrinsics;
pub mod progress;

use std::io::Write;
use std::path::{Path, PathBuf};

/// An I/O or format error, naming the file.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// Reading or writing `path` failed (for [`write_atomic`]: creating the
    /// directory, writing or syncing the temporary file, or the rename).
    #[error("{path}: {source}")]
    Io {
        /// The file the operation was about (the target, not the temporary
        /// file).
        path: PathBuf,
        /// What the operating system reported.
        #[source]
        source: std::io::Error,
    },
    /// `path` was read but is not a valid document of its kind (bad JSON,
    /// a wrong corner count, a non-finite corner, an invalid board, ...).
    #[error("{path}: {message}")]
    Format {
        /// The file that was parsed (as the caller named it).
        path: PathBuf,
        /// What is wrong, naming the view or key where there is one.
        message: String,
    },
}

/// Write `bytes` to `path` atomically: temp file beside it, fsync, rename.
///
/// Missing parent directories are created; a path without a directory
/// writes into the current one. The temporary file is
/// `.<file name>.tmp-<pid>` in the target's directory (same file system, so
/// the rename is atomic), removed again on failure. Readers see either the
/// old file or the new one, never part of it. Two processes writing the same
/// path race like any rename: the last one wins, whole. A path without a
/// file name (`/`, `..`) is an [`ReportError::Io`] error, not a panic.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), ReportError> {
    let io = |source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&dir).map_err(io)?;
    let file_name = path
        .file_name()
        .ok_or_else(|| io(std::io::Error::other("path has no file name")))?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        file_name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)?;
        // Make the rename itself durable.
        if let Ok(d) = std::fs::File::open(&dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_replaces_and_leaves_no_temp_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub/calibration.json");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        let names: Vec<_> = std::fs::read_dir(p.parent().unwrap())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names.len(), 1, "{names:?}");
    }
}
