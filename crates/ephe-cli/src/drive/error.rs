//! The ways the evaluators end a drive, typed: the command tells them apart (a signal exits
//! with 130, the shell's code for an interrupted command; every other error with 1), and a
//! caller of the library's `drive` can match on them instead of reading a message.

use super::MAX_REPLY_BYTES;

/// Why the evaluators stopped a drive. Each message says what happened and what to change;
/// the state keeps the last completed generation in every case, so `ephe drive` again
/// continues from there.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum DriveError {
    /// SIGINT, SIGTERM or SIGHUP arrived; the evaluators were shut down.
    #[error(
        "interrupted by a signal; the evaluators were shut down and the state keeps the last completed generation"
    )]
    Interrupted,
    /// An evaluator crashed or hung once more than `--max-restarts` allows.
    #[error("{why}; the evaluators were restarted {limit} times, the limit (--max-restarts)")]
    RestartLimit {
        /// What happened to the evaluator last.
        why: String,
        /// The limit, `--max-restarts`.
        limit: u32,
    },
    /// An evaluator printed a reply line longer than [`MAX_REPLY_BYTES`].
    #[error(
        "evaluator {worker} printed a line longer than {MAX_REPLY_BYTES} bytes; a reply is one JSON object on one line"
    )]
    ReplyTooLong {
        /// The evaluator's index.
        worker: usize,
    },
    /// An evaluator printed a line while no request was pending for it.
    #[error("evaluator {worker} printed {line:?} without being asked")]
    Unasked {
        /// The evaluator's index.
        worker: usize,
        /// The line (cut to 4 KiB).
        line: String,
    },
    /// Every evaluator's channel closed.
    #[error("every evaluator is gone")]
    AllGone,
}

impl DriveError {
    /// The exit code of an `ephe drive` that ends with this error: 130 for a signal (as a
    /// shell reports an interrupted command), 1 otherwise.
    pub fn exit_code(&self) -> i32 {
        match self {
            DriveError::Interrupted => 130,
            _ => 1,
        }
    }
}

/// The exit code of a command that failed with `error`: a drive's own (see
/// [`DriveError::exit_code`]) wherever in the chain it is, 1 for everything else.
pub fn exit_code(error: &anyhow::Error) -> i32 {
    error
        .chain()
        .find_map(|e| e.downcast_ref::<DriveError>())
        .map_or(1, DriveError::exit_code)
}

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::Context;

    #[test]
    fn a_signal_exits_with_130_through_any_context_and_the_rest_with_1() {
        let interrupted: anyhow::Error = DriveError::Interrupted.into();
        assert_eq!(exit_code(&interrupted), 130);
        let wrapped = Err::<(), _>(interrupted)
            .context("generation 3")
            .unwrap_err();
        assert_eq!(exit_code(&wrapped), 130);
        assert!(format!("{wrapped:#}").contains("interrupted by a signal"));
        let limit: anyhow::Error = DriveError::RestartLimit {
            why: "evaluator 0 exited while idle".into(),
            limit: 3,
        }
        .into();
        assert_eq!(exit_code(&limit), 1);
        assert_eq!(
            limit.downcast_ref::<DriveError>(),
            Some(&DriveError::RestartLimit {
                why: "evaluator 0 exited while idle".into(),
                limit: 3
            })
        );
        assert_eq!(exit_code(&anyhow::anyhow!("any other failure")), 1);
    }
}
