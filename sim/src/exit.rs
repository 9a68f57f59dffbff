//! How every program of the bench ends: the one map from what happened to a process exit code.
//! Each layer's error type says which `Exit` it is (`exit()`); only this file knows the numbers.
//! README's "Exit codes" table is `Exit::TABLE`, checked by a test (cli/tests/cli.rs).

use crate::stop::StopReason;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Exit {
    /// Done.
    Done,
    /// Anything else failed (the FMU, a file).
    Other,
    /// Bad input (a scenario file, a flag): nothing was run or written.
    Input,
    /// The peer is silent or gone (after `transport.timeout_ms`).
    PeerSilent,
    /// The peer broke the protocol.
    Protocol,
    /// Refused: the peer runs another scenario or timing, a controller without a digest and no
    /// `--any-controller`, or a run is already under way on the session.
    Refused,
    /// The plant's state became non-finite: verdict `diverged`.
    Diverged,
    /// The run directory is locked by another run, resume or plot (the holder is named).
    Busy,
    /// Two different messages of the run for one step (re-sends are byte-identical): someone
    /// who knows the run key forges messages. Verdict `tampered`; the run's results are void.
    Tampered,
    /// Stopped by a signal (or its launcher gone): verdict `interrupted`.
    Interrupted(StopReason),
}

impl Exit {
    /// The process exit code.
    pub fn code(self) -> u8 {
        match self {
            Exit::Done => 0,
            Exit::Other => 1,
            Exit::Input => 2,
            Exit::PeerSilent => 3,
            Exit::Protocol => 4,
            Exit::Refused => 5,
            Exit::Diverged => 6,
            Exit::Busy => 7,
            Exit::Tampered => 8,
            Exit::Interrupted(StopReason::Interrupt) => 130,
            Exit::Interrupted(StopReason::Terminate | StopReason::Hangup | StopReason::OwnerGone) => 143,
        }
    }

    /// The exit of a code another process reported (its exit status, an Error message, an
    /// error file): unknown codes are `Other`.
    pub fn from_code(code: u8) -> Exit {
        match code {
            0 => Exit::Done,
            2 => Exit::Input,
            3 => Exit::PeerSilent,
            4 => Exit::Protocol,
            5 => Exit::Refused,
            6 => Exit::Diverged,
            7 => Exit::Busy,
            8 => Exit::Tampered,
            130 => Exit::Interrupted(StopReason::Interrupt),
            143 => Exit::Interrupted(StopReason::Terminate),
            _ => Exit::Other,
        }
    }

    /// Every code with what it means, as README's table lists them.
    pub const TABLE: [(u8, &'static str); 11] = [
        (0, "done"),
        (1, "anything else failed (the FMU, a file)"),
        (2, "bad input (a scenario file, a flag): nothing was run or written"),
        (3, "the peer is silent or gone (after `transport.timeout_ms`)"),
        (4, "the peer broke the protocol"),
        (5, "refused: the peer runs another scenario or timing, a controller without a digest and no `--any-controller`, or a run is already under way on the session"),
        (6, "diverged"),
        (7, "busy: the run directory is locked by another run, resume or plot (the holder is named)"),
        (8, "tampered: two different messages of the run for one step, so someone who knows the run key forges messages (use TLS); the results are void"),
        (130, "interrupted by SIGINT (Ctrl-C): what was written is kept, summary.json says `interrupted`"),
        (143, "stopped by SIGTERM or SIGHUP (or the launcher died): the same"),
    ];

    pub fn is_interrupted(self) -> bool {
        matches!(self, Exit::Interrupted(_))
    }
}

impl From<Exit> for std::process::ExitCode {
    fn from(e: Exit) -> std::process::ExitCode {
        std::process::ExitCode::from(e.code())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_code_reads_back_as_itself_and_the_table_lists_each_once() {
        let all = [
            Exit::Done,
            Exit::Other,
            Exit::Input,
            Exit::PeerSilent,
            Exit::Protocol,
            Exit::Refused,
            Exit::Diverged,
            Exit::Busy,
            Exit::Tampered,
            Exit::Interrupted(StopReason::Interrupt),
            Exit::Interrupted(StopReason::Terminate),
        ];
        for e in all {
            assert_eq!(Exit::from_code(e.code()), e);
        }
        let codes: Vec<u8> = Exit::TABLE.iter().map(|(c, _)| *c).collect();
        assert_eq!(codes, all.iter().map(|e| e.code()).collect::<Vec<_>>());
        assert_eq!(Exit::Interrupted(StopReason::Hangup).code(), 143);
        assert_eq!(Exit::from_code(99), Exit::Other);
    }
}
