//! A process never outlives its owner, and every signal ends a run cleanly.
//!
//! - [`watch_signals`]: SIGINT, SIGTERM and SIGHUP are blocked in every thread and taken by one
//!   thread with `sigwait`, which turns the first into a [`Stop`] request (the run ends at the
//!   next step boundary, writes what it has and exits 130 or 143) and the second into an
//!   immediate exit. Nothing runs in a signal handler.
//! - [`hold_lifeline`] (a node started by a launcher): the kernel sends SIGTERM when the
//!   launcher dies (`PR_SET_PDEATHSIG`), and the node reads its stdin, a pipe whose other end
//!   only the launcher holds: a byte there is the signal the launcher was stopped by, the end of
//!   the pipe means the launcher is gone. Either stops the run; a node that has not ended
//!   [`GRACE`] after a stop request exits anyway.
//! - [`Lifeline`]: the launcher's end of that pipe.

use nix::sys::signal::{SigSet, Signal};
use quadhil_sim::{Stop, StopReason};
use std::io::{Read, Write};
use std::time::Duration;

/// How long a process may take from a stop request to its exit before it is ended by force: the
/// run stops at a step boundary and writes its files well within it.
pub const GRACE: Duration = Duration::from_millis(1500);

/// Why the signal watch or the lifeline could not be set up.
#[derive(Debug)]
pub enum LifelineError {
    /// Blocking the signals in this thread failed.
    SignalMask(nix::Error),
    /// `prctl(PR_SET_PDEATHSIG)` failed.
    DeathSignal(nix::Error),
    /// A thread could not be started.
    Thread(std::io::Error),
}

impl std::fmt::Display for LifelineError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LifelineError::SignalMask(e) => write!(f, "cannot block SIGINT, SIGTERM and SIGHUP: {e}"),
            LifelineError::DeathSignal(e) => write!(f, "cannot ask for SIGTERM when the launcher dies: {e}"),
            LifelineError::Thread(e) => write!(f, "cannot start the signal thread: {e}"),
        }
    }
}

impl std::error::Error for LifelineError {}

fn stop_signals() -> SigSet {
    let mut set = SigSet::empty();
    set.add(Signal::SIGINT);
    set.add(Signal::SIGTERM);
    set.add(Signal::SIGHUP);
    set
}

fn reason(sig: Signal) -> StopReason {
    match sig {
        Signal::SIGINT => StopReason::Interrupt,
        Signal::SIGHUP => StopReason::Hangup,
        _ => StopReason::Terminate,
    }
}

/// Takes SIGINT, SIGTERM and SIGHUP for `stop`. Call it first thing in `main`, before any thread
/// starts: threads inherit the blocked mask, so the signals reach only the watching thread (child
/// processes get a clean mask from std's spawn).
pub fn watch_signals(stop: &Stop) -> Result<(), LifelineError> {
    let set = stop_signals();
    set.thread_block().map_err(LifelineError::SignalMask)?;
    let stop = stop.clone();
    std::thread::Builder::new()
        .name("signals".into())
        .spawn(move || {
            while let Ok(sig) = set.wait() {
                let why = reason(sig);
                if stop.requested().is_some() {
                    // A second signal: the user means now.
                    std::process::exit(i32::from(quadhil_sim::Exit::Interrupted(why).code()));
                }
                stop.request(why);
            }
        })
        .map(drop)
        .map_err(LifelineError::Thread)
}

/// A node's side of the lifeline (see the module's doc): its stdin is the launcher's pipe.
pub fn hold_lifeline(stop: &Stop) -> Result<(), LifelineError> {
    nix::sys::prctl::set_pdeathsig(Signal::SIGTERM).map_err(LifelineError::DeathSignal)?;
    let reader = stop.clone();
    std::thread::Builder::new()
        .name("lifeline".into())
        .spawn(move || {
            let mut stdin = std::io::stdin().lock();
            let mut byte = [0u8; 1];
            // A launcher that started us and died before we got here has closed the pipe: the
            // first read already ends.
            let why = loop {
                match stdin.read(&mut byte) {
                    Ok(1) => match StopReason::from_signal_number(byte[0]) {
                        Some(r) => break r,
                        None => continue,
                    },
                    Ok(_) | Err(_) => break StopReason::OwnerGone,
                }
            };
            reader.request(why);
        })
        .map_err(LifelineError::Thread)?;
    arm_watchdog(stop)
}

/// Once a stop is requested, the process has `GRACE` to end on its own; then it exits with the
/// stop's code. What a stuck wait would keep it doing is not worth outliving the launcher for.
fn arm_watchdog(stop: &Stop) -> Result<(), LifelineError> {
    let stop = stop.clone();
    std::thread::Builder::new()
        .name("watchdog".into())
        .spawn(move || loop {
            if let Some(why) = stop.requested() {
                std::thread::sleep(GRACE);
                eprintln!("quadhil: still running {} ms after {why}: exiting", GRACE.as_millis());
                std::process::exit(i32::from(quadhil_sim::Exit::Interrupted(why).code()));
            }
            std::thread::sleep(Duration::from_millis(20));
        })
        .map(drop)
        .map_err(LifelineError::Thread)
}

/// The launcher's end of a child's lifeline: the child's stdin. Dropping it (or the launcher
/// dying) tells the child its owner is gone.
pub struct Lifeline(Option<std::process::ChildStdin>);

impl Lifeline {
    pub fn new(stdin: Option<std::process::ChildStdin>) -> Lifeline {
        Lifeline(stdin)
    }

    /// Tells the child why it must stop, then closes the pipe.
    pub fn stop(&mut self, why: StopReason) {
        if let Some(mut pipe) = self.0.take() {
            // Best effort: a child that already ended has closed its end.
            let _ = pipe.write_all(&[why.signal_number()]);
        }
    }
}

/// Runs a program's `main` with its signals taken by [`watch_signals`]: `body` gets the stop
/// they set. Call it before anything starts a thread.
pub fn with_signals(body: impl FnOnce(&Stop) -> std::process::ExitCode) -> std::process::ExitCode {
    let stop = Stop::new();
    if let Err(e) = watch_signals(&stop) {
        eprintln!("quadhil: {e}");
        return quadhil_sim::Exit::Other.into();
    }
    body(&stop)
}
