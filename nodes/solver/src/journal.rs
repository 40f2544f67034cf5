//! The journal: one JSON line per [`JournalEntry`], appended and flushed
//! before the message is acknowledged; reopened after a restart, it gives
//! back every entry, a torn last line (killed mid-write) skipped.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::SolverNodeError;

/// One journal line: the intake's entry (the message's identity, for
/// duplicates, and what the session solve takes from it).
pub type JournalEntry = rigcal_session::Entry;

/// The append-only journal of accepted messages.
pub struct Journal {
    path: PathBuf,
    file: std::fs::File,
}

impl Journal {
    /// Opens (creating) the journal and returns the entries already in it.
    /// A torn last line (the process died mid-write) is ignored.
    pub fn open(path: &Path) -> Result<(Self, Vec<JournalEntry>), SolverNodeError> {
        let err = |source| SolverNodeError::Journal {
            path: path.to_path_buf(),
            source,
        };
        let mut entries = Vec::new();
        if let Ok(text) = std::fs::read_to_string(path) {
            for line in text.lines() {
                if let Ok(e) = serde_json::from_str::<JournalEntry>(line) {
                    entries.push(e);
                }
            }
        }
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(err)?;
        Ok((
            Self {
                path: path.to_path_buf(),
                file,
            },
            entries,
        ))
    }

    /// Appends one entry and flushes it (one write call per line).
    pub fn append(&mut self, e: &JournalEntry) -> Result<(), SolverNodeError> {
        let mut line = serde_json::to_string(e).expect("journal entries serialize");
        line.push('\n');
        // One write call per line: a kill leaves at most one torn line.
        self.file
            .write_all(line.as_bytes())
            .and_then(|_| self.file.flush())
            .map_err(|source| SolverNodeError::Journal {
                path: self.path.clone(),
                source,
            })
    }
}
