//! A request to end a run at the next step boundary: a signal to the process, or its owner gone.
//! Whoever notices (a signal watcher, a lifeline reader) sets it; the runner and the lockstep's
//! waits read it. It never changes what a step computes, only whether another step is taken.

use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::Arc;

/// Why a run was asked to stop.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    /// SIGINT (Ctrl-C).
    Interrupt,
    /// SIGTERM.
    Terminate,
    /// SIGHUP (the terminal went away).
    Hangup,
    /// The process that started this one is gone (its lifeline closed).
    OwnerGone,
}

impl StopReason {
    /// The signal's number as the shell reports it (128 + this is the exit code convention).
    pub fn signal_number(self) -> u8 {
        match self {
            StopReason::Interrupt => 2,
            StopReason::Terminate | StopReason::OwnerGone => 15,
            StopReason::Hangup => 1,
        }
    }

    pub fn from_signal_number(n: u8) -> Option<StopReason> {
        match n {
            2 => Some(StopReason::Interrupt),
            15 => Some(StopReason::Terminate),
            1 => Some(StopReason::Hangup),
            _ => None,
        }
    }

    fn encode(self) -> u8 {
        match self {
            StopReason::Interrupt => 1,
            StopReason::Terminate => 2,
            StopReason::Hangup => 3,
            StopReason::OwnerGone => 4,
        }
    }

    fn decode(v: u8) -> Option<StopReason> {
        match v {
            1 => Some(StopReason::Interrupt),
            2 => Some(StopReason::Terminate),
            3 => Some(StopReason::Hangup),
            4 => Some(StopReason::OwnerGone),
            _ => None,
        }
    }
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            StopReason::Interrupt => "SIGINT",
            StopReason::Terminate => "SIGTERM",
            StopReason::Hangup => "SIGHUP",
            StopReason::OwnerGone => "its launcher is gone",
        })
    }
}

/// Shared by everything of one process that must stop together. Cloning shares it.
#[derive(Clone, Debug, Default)]
pub struct Stop(Arc<AtomicU8>);

impl Stop {
    pub fn new() -> Stop {
        Stop::default()
    }

    /// Asks for the stop; the first reason given is the one that stays.
    pub fn request(&self, why: StopReason) {
        let _ = self.0.compare_exchange(0, why.encode(), Ordering::SeqCst, Ordering::SeqCst);
    }

    /// Why a stop was asked for, if it was.
    pub fn requested(&self) -> Option<StopReason> {
        StopReason::decode(self.0.load(Ordering::Relaxed))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_reason_stays_and_clones_share_it() {
        let stop = Stop::new();
        let other = stop.clone();
        assert_eq!(stop.requested(), None);
        other.request(StopReason::Terminate);
        stop.request(StopReason::Interrupt);
        assert_eq!(stop.requested(), Some(StopReason::Terminate));
        for r in [StopReason::Interrupt, StopReason::Terminate, StopReason::Hangup] {
            assert_eq!(StopReason::from_signal_number(r.signal_number()), Some(r));
        }
    }
}
