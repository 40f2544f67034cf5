//! What the launcher does when a node process exits: a pure function of the
//! node's restart policy, its lifecycle, how it exited and how often it was
//! restarted, so every case is a unit test and not a timing experiment.

use std::time::Duration;

use rigcal_pipeline::{Lifecycle, RestartPolicy};

/// How a node process ended, as far as the decision needs it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Exit {
    /// Exit code 0.
    pub success: bool,
    /// The node said its work is over without all its results
    /// (`rigcal_runtime::EXIT_FINISHED_INCOMPLETE`): a rerun cannot change
    /// the outcome.
    pub finished_incomplete: bool,
}

/// What to do with the node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Decision {
    /// Its work is done.
    Done,
    /// Start it again after `delay`; this is restart number `attempt`.
    Restart {
        /// 1 for the first restart.
        attempt: u32,
        /// Backoff before the start.
        delay: Duration,
    },
    /// It failed; `gave_up` when it would have been restarted but used up
    /// `max_restarts`.
    Fail {
        /// The restart budget is spent.
        gave_up: bool,
    },
}

/// Longest backoff between two starts of a node.
pub(super) const MAX_BACKOFF: Duration = Duration::from_secs(2);

/// The decision for a node that exited: `restarts` is how often it was
/// restarted so far, `backoff` the first restart delay (doubling per
/// restart up to [`MAX_BACKOFF`]).
pub(super) fn decide(
    policy: RestartPolicy,
    lifecycle: Lifecycle,
    exit: Exit,
    restarts: u32,
    max_restarts: u32,
    backoff: Duration,
) -> Decision {
    let wants_restart = !exit.finished_incomplete
        && match policy {
            RestartPolicy::Never => false,
            RestartPolicy::OnFailure => !exit.success,
            // A service that ended cleanly is restarted; a node that
            // finishes on its own and did is done.
            RestartPolicy::Always => !(exit.success && lifecycle == Lifecycle::FinishesOnItsOwn),
        };
    if exit.success && !wants_restart {
        return Decision::Done;
    }
    if wants_restart && restarts < max_restarts {
        let attempt = restarts + 1;
        let delay = backoff
            .saturating_mul(1 << (attempt - 1).min(5))
            .min(MAX_BACKOFF);
        return Decision::Restart { attempt, delay };
    }
    Decision::Fail {
        gave_up: wants_restart,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const OK: Exit = Exit {
        success: true,
        finished_incomplete: false,
    };
    const CRASH: Exit = Exit {
        success: false,
        finished_incomplete: false,
    };
    const INCOMPLETE: Exit = Exit {
        success: false,
        finished_incomplete: true,
    };
    const MS100: Duration = Duration::from_millis(100);

    fn d(policy: RestartPolicy, lifecycle: Lifecycle, exit: Exit, restarts: u32) -> Decision {
        decide(policy, lifecycle, exit, restarts, 5, MS100)
    }

    #[test]
    fn clean_exits() {
        use Lifecycle::*;
        use RestartPolicy::*;
        for lc in [FinishesOnItsOwn, Service] {
            assert_eq!(d(Never, lc, OK, 0), Decision::Done);
            assert_eq!(d(OnFailure, lc, OK, 0), Decision::Done);
        }
        assert_eq!(d(Always, FinishesOnItsOwn, OK, 0), Decision::Done);
        assert_eq!(
            d(Always, Service, OK, 0),
            Decision::Restart {
                attempt: 1,
                delay: MS100
            }
        );
    }

    #[test]
    fn crashes_restart_with_doubling_backoff_until_the_budget_is_spent() {
        use RestartPolicy::*;
        let lc = Lifecycle::Service;
        assert_eq!(d(Never, lc, CRASH, 0), Decision::Fail { gave_up: false });
        let delays: Vec<Duration> = (0..5)
            .map(|r| match d(OnFailure, lc, CRASH, r) {
                Decision::Restart { attempt, delay } => {
                    assert_eq!(attempt, r + 1);
                    delay
                }
                other => panic!("{other:?}"),
            })
            .collect();
        let ms: Vec<u128> = delays.iter().map(Duration::as_millis).collect();
        assert_eq!(ms, [100, 200, 400, 800, 1600]);
        assert_eq!(d(OnFailure, lc, CRASH, 5), Decision::Fail { gave_up: true });
        assert_eq!(d(Always, lc, CRASH, 5), Decision::Fail { gave_up: true });
        // The cap holds for long budgets and a large first delay.
        assert_eq!(
            decide(OnFailure, lc, CRASH, 40, 100, Duration::from_secs(1)),
            Decision::Restart {
                attempt: 41,
                delay: MAX_BACKOFF
            }
        );
    }

    #[test]
    fn a_node_that_finished_incomplete_is_never_restarted() {
        use RestartPolicy::*;
        for p in [Never, OnFailure, Always] {
            for lc in [Lifecycle::FinishesOnItsOwn, Lifecycle::Service] {
                assert_eq!(d(p, lc, INCOMPLETE, 0), Decision::Fail { gave_up: false });
            }
        }
    }

    #[test]
    fn no_budget_means_no_restart() {
        assert_eq!(
            decide(
                RestartPolicy::OnFailure,
                Lifecycle::Service,
                CRASH,
                0,
                0,
                MS100
            ),
            Decision::Fail { gave_up: true }
        );
    }
}
