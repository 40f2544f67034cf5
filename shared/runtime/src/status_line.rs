//! The line protocol between a node and the launcher: a node says it is
//! ready, how far it got and what it is doing by printing lines that start
//! with `@rigcal ` on its stdout; everything else it prints is log.
//!
//! Contract: [`StatusLine::to_line`] and [`StatusLine::parse`] are inverse
//! (a unit test round-trips every variant), and the runtime writes and the
//! launcher reads only through this type, so the two ends cannot drift.
//!
//! ```
//! use rigcal_runtime::StatusLine;
//! let line = StatusLine::Progress { done: 3, total: 26 }.to_line();
//! assert_eq!(line, "@rigcal progress 3 26");
//! assert_eq!(StatusLine::parse(&line), Some(StatusLine::Progress { done: 3, total: 26 }));
//! assert_eq!(StatusLine::parse("left frame 3: no board"), None);
//! ```

use std::io::Write;

/// The marker a protocol line starts with.
pub const PREFIX: &str = "@rigcal ";

/// One protocol line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StatusLine {
    /// The node's ports are open; the launcher starts the next node.
    Ready,
    /// Progress over the recording: `done` of `total` (0: not known).
    Progress {
        /// Items sent (or handled) so far.
        done: u64,
        /// Items in all; 0 when the length is not known up front.
        total: u64,
    },
    /// What the node is doing, for its status bar (`in=.. out=.. drops=..
    /// state=..`).
    Status(String),
    /// A named progress bar of the node's own (the sequencer's `runs` and
    /// `views`): `done` of `total`.
    Bar {
        /// The bar's name (one word).
        name: String,
        /// Done so far.
        done: u64,
        /// In all.
        total: u64,
    },
}

impl StatusLine {
    /// The line as the node prints it (without the newline).
    pub fn to_line(&self) -> String {
        match self {
            Self::Ready => format!("{PREFIX}ready"),
            Self::Progress { done, total } => format!("{PREFIX}progress {done} {total}"),
            Self::Status(s) => format!("{PREFIX}status {s}"),
            Self::Bar { name, done, total } => format!("{PREFIX}bar {name} {done} {total}"),
        }
    }

    /// The protocol line `line` is, or `None` when it is a log line (or a
    /// malformed protocol line, which the launcher shows as log).
    pub fn parse(line: &str) -> Option<Self> {
        let body = line.strip_prefix(PREFIX)?;
        let (word, rest) = body.split_once(' ').unwrap_or((body, ""));
        match word {
            "ready" if rest.is_empty() => Some(Self::Ready),
            "status" if !rest.is_empty() => Some(Self::Status(rest.to_string())),
            "bar" => {
                let mut it = rest.split(' ');
                match (it.next(), it.next(), it.next(), it.next()) {
                    (Some(name), Some(d), Some(t), None) if !name.is_empty() => {
                        match (d.parse(), t.parse()) {
                            (Ok(done), Ok(total)) => Some(Self::Bar {
                                name: name.to_string(),
                                done,
                                total,
                            }),
                            _ => None,
                        }
                    }
                    _ => None,
                }
            }
            "progress" => {
                let mut it = rest.split(' ').map(str::parse::<u64>);
                match (it.next(), it.next(), it.next()) {
                    (Some(Ok(done)), Some(Ok(total)), None) => Some(Self::Progress { done, total }),
                    _ => None,
                }
            }
            _ => None,
        }
    }

    /// Prints the line on stdout and flushes it (the launcher reads stdout
    /// through a pipe, which would otherwise buffer it).
    pub fn emit(&self) {
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "{}", self.to_line());
        let _ = out.flush();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_line_round_trips() {
        for l in [
            StatusLine::Ready,
            StatusLine::Progress { done: 0, total: 0 },
            StatusLine::Progress {
                done: 7,
                total: u64::MAX,
            },
            StatusLine::Status("in=3 out=2 drops=0 state=running".into()),
            StatusLine::Bar {
                name: "views".into(),
                done: 3,
                total: 30,
            },
        ] {
            assert_eq!(StatusLine::parse(&l.to_line()), Some(l));
        }
    }

    #[test]
    fn log_and_malformed_lines_are_not_protocol() {
        for l in [
            "",
            "ready",
            "@rigcal",
            "@rigcal ready now",
            "@rigcal status",
            "@rigcal progress 1",
            "@rigcal progress 1 x",
            "@rigcal progress 1 2 3",
            "@rigcal progress -1 2",
            "@rigcal bar views 1",
            "@rigcal bar views 1 2 3",
            "@rigcal hello",
        ] {
            assert_eq!(StatusLine::parse(l), None, "{l:?}");
        }
    }
}
