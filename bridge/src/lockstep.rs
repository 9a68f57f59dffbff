//! The deterministic lockstep over a transport, as two proxies the `quadhil-sim` runner drives:
//! on the plant node a [`RemoteController`] stands for the controller across the wire, on the
//! controller node a [`RemotePlant`] stands for the plant. The plant publishes state k, waits
//! for command k of the same trial, applies it and steps; nothing depends on arrival timing.
//! Every message carries trial and step; duplicates and stale messages are dropped (and
//! counted), a message from the future is a protocol error, and a peer silent past the timeout
//! ends the run with an error naming the peer, trial and step.

use crate::protocol::{Message, Role};
use crate::transport::Transport;
use quadhil_controller::learning::TrialMetrics;
use quadhil_scenario::Setup;
use quadhil_sim::trace::TraceWriter;
use quadhil_sim::{Controller, Learner, Observer, Plant, RunError, RunOutcome, Timing, TrialStart};
use quadrotor::disturbance::XorShift;
use quadrotor::outputs::PlantOutputs;
use std::time::Duration;

fn silent(peer: &str, trial: u32, step: u64, timeout: Duration) -> RunError {
    RunError { code: 3, message: format!("{peer} silent for {} ms at trial {trial}, step {step}", timeout.as_millis()) }
}

fn protocol(message: String) -> RunError {
    RunError { code: 4, message }
}

/// Timing perturbation for the determinism tests: a seeded random sleep before each reply
/// (controller) or each step (plant). It changes when things happen, never what.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Chaos {
    pub seed: u64,
    pub max_us: u64,
}

impl Chaos {
    /// Chaos of up to `max_us` (none for None or 0).
    pub fn new(seed: Option<u64>, max_us: Option<u64>) -> Option<Chaos> {
        max_us.filter(|&m| m > 0).map(|max_us| Chaos { seed: seed.unwrap_or(1), max_us })
    }

    fn sleep(&self, rng: &mut XorShift) {
        let us = rng.next_u64() % (self.max_us + 1);
        std::thread::sleep(Duration::from_micros(us));
    }

    fn rng(&self) -> XorShift {
        XorShift::from_state(self.seed | 1)
    }
}

/// Faults the controller can be told to commit, for the fault tests.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fault {
    /// Stop answering at this step of the first trial (but stay alive).
    SilentAt(u64),
    /// Send the command for step + 1 instead of step at this step of the first trial.
    WrongStepAt(u64),
}

impl std::fmt::Display for Fault {
    /// The form `FromStr` reads back.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Fault::SilentAt(s) => write!(f, "silent-at:{s}"),
            Fault::WrongStepAt(s) => write!(f, "wrong-step-at:{s}"),
        }
    }
}

impl std::str::FromStr for Fault {
    type Err = String;

    /// `silent-at:STEP` or `wrong-step-at:STEP`.
    fn from_str(s: &str) -> Result<Fault, String> {
        let usage = || format!("{s:?}: want silent-at:STEP or wrong-step-at:STEP");
        let (kind, step) = s.split_once(':').ok_or_else(usage)?;
        let step: u64 = step.parse().map_err(|_| format!("{s:?}: STEP must be an integer"))?;
        match kind {
            "silent-at" => Ok(Fault::SilentAt(step)),
            "wrong-step-at" => Ok(Fault::WrongStepAt(step)),
            _ => Err(usage()),
        }
    }
}

#[derive(Clone, Debug, Default)]
pub struct NodeOptions {
    pub timeout: Duration,
    pub chaos: Option<Chaos>,
    pub fault: Option<Fault>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct PlantReport {
    pub trials: u32,
    pub samples: u64,
    pub digest: String,
    pub dropped: u64,
}

/// A failed send means the peer's end is gone (shared memory or connection torn down).
fn send(t: &mut dyn Transport, m: &Message) -> Result<(), RunError> {
    let (trial, step) = match m {
        Message::State { trial, step, .. } | Message::Command { trial, step, .. } => (*trial, *step),
        Message::TrialStart { trial, .. } | Message::TrialEnd { trial } => (*trial, 0),
        _ => (0, 0),
    };
    t.send(&m.encode())
        .map_err(|e| RunError { code: 3, message: format!("peer gone: cannot send {} at trial {trial}, step {step} over {}: {e}", m.name(), t.name()) })
}

/// How long a node that reports an error keeps its endpoint open: shared-memory samples of a
/// publisher that is gone cannot be read, so leaving at once would lose the reason.
const ERROR_GRACE: Duration = Duration::from_millis(300);

/// Tells the peer why we stop (best effort: it may be gone).
fn tell(t: &mut dyn Transport, trial: u32, step: u64, e: &RunError) {
    if t.send(&Message::Error { trial, step, reason: e.message.clone() }.encode()).is_ok() {
        std::thread::sleep(ERROR_GRACE);
    }
}

fn receive(t: &mut dyn Transport, peer: &str, trial: u32, step: u64, timeout: Duration) -> Result<Message, RunError> {
    match t.recv(timeout) {
        Ok(Some(bytes)) => Message::decode(&bytes).map_err(|e| protocol(format!("malformed message from the {peer}: {e}"))),
        Ok(None) => Err(silent(peer, trial, step, timeout)),
        Err(e) => Err(RunError::other(format!("receiving from the {peer} over {}: {e}", t.name()))),
    }
}

fn handshake(t: &mut dyn Transport, me: Role, digest: [u8; 32], timeout: Duration) -> Result<(), RunError> {
    let peer = if me == Role::Plant { "controller" } else { "plant" };
    t.wait_for_peer(timeout).map_err(|e| RunError { code: 3, message: format!("the {peer} did not appear over {}: {e}", t.name()) })?;
    let hello = Message::Hello { role: me, digest };
    if me == Role::Controller {
        send(t, &hello)?;
    }
    match receive(t, peer, 0, 0, timeout)? {
        Message::Hello { role, digest: theirs } if role != me => {
            if theirs != digest {
                let e = RunError { code: 5, message: format!("the {peer} runs a different scenario (digest {} vs ours {})", hex(&theirs), hex(&digest)) };
                tell(t, 0, 0, &e);
                return Err(e);
            }
        }
        Message::Error { reason, .. } => return Err(RunError { code: 5, message: format!("the {peer} refused: {reason}") }),
        other => {
            let e = protocol(format!("expected Hello from the {peer}, got {}", other.name()));
            tell(t, 0, 0, &e);
            return Err(e);
        }
    }
    if me == Role::Plant {
        send(t, &hello)?;
    }
    Ok(())
}

fn hex(d: &[u8]) -> String {
    d.iter().take(6).map(|b| format!("{b:02x}")).collect()
}

/// The controller as the plant node sees it: the far end of the transport.
pub struct RemoteController<'t> {
    t: &'t mut dyn Transport,
    opts: NodeOptions,
    timing: Timing,
    next: u32,
    trial: u32,
    /// Stale messages dropped.
    pub dropped: u64,
    /// Where the run stands, for error reports.
    step: u64,
    /// The peer already knows why the run stopped (it said so, or we told it).
    peer_knows: bool,
    rng: Option<(Chaos, XorShift)>,
}

impl<'t> RemoteController<'t> {
    fn fail(&mut self, e: RunError) -> RunError {
        tell(self.t, self.trial, self.step, &e);
        self.peer_knows = true;
        e
    }

    fn peer_failed(&mut self, at: &str, reason: &str) -> RunError {
        self.peer_knows = true;
        RunError::other(format!("the controller failed {at}: {reason}"))
    }

    fn is_stale(&self, trial: u32, step: u64) -> bool {
        trial < self.trial || (trial == self.trial && step < self.step)
    }
}

impl Controller for RemoteController<'_> {
    fn next_trial(&mut self) -> Result<Option<TrialStart>, RunError> {
        loop {
            match receive(self.t, "controller", self.next, 0, self.opts.timeout)? {
                Message::TrialStart { trial, initial } if trial == self.next => {
                    self.trial = trial;
                    self.step = 0;
                    self.next += 1;
                    return Ok(Some(TrialStart { trial, initial }));
                }
                Message::Shutdown => return Ok(None),
                Message::Error { reason, trial, step } => return Err(self.peer_failed(&format!("at trial {trial}, step {step}"), &reason)),
                Message::TrialEnd { trial } | Message::TrialStart { trial, .. } | Message::Command { trial, .. } if trial < self.next => self.dropped += 1,
                other => return Err(self.fail(protocol(format!("expected TrialStart {}, got {}", self.next, other.name())))),
            }
        }
    }

    fn measure(&mut self, step: u64, outputs: &PlantOutputs) -> Result<(), RunError> {
        self.step = step;
        let time_ns = step * self.timing.step_ns;
        send(self.t, &Message::State { trial: self.trial, step, time_ns, outputs: *outputs })
    }

    fn command(&mut self, step: u64) -> Result<[f64; 4], RunError> {
        let trial = self.trial;
        let rotor_speed = loop {
            match receive(self.t, "controller", trial, step, self.opts.timeout)? {
                Message::Command { trial: k, step: j, rotor_speed } if k == trial && j == step => break rotor_speed,
                Message::Command { trial: k, step: j, .. } if self.is_stale(k, j) => self.dropped += 1,
                Message::Command { trial: k, step: j, .. } => {
                    return Err(self.fail(protocol(format!("command for trial {k}, step {j} while waiting for trial {trial}, step {step}"))))
                }
                Message::Error { reason, .. } => return Err(self.peer_failed(&format!("at trial {trial}, step {step}"), &reason)),
                other => return Err(self.fail(protocol(format!("expected Command {step} of trial {trial}, got {}", other.name())))),
            }
        };
        if let Some((chaos, rng)) = self.rng.as_mut() {
            chaos.sleep(rng);
        }
        Ok(rotor_speed)
    }

    fn end_trial(&mut self, last: &PlantOutputs) -> Result<Option<TrialMetrics>, RunError> {
        let (trial, steps) = (self.trial, self.timing.steps);
        self.measure(steps, last)?;
        loop {
            match receive(self.t, "controller", trial, steps, self.opts.timeout)? {
                Message::TrialEnd { trial: k } if k == trial => return Ok(None),
                Message::Command { trial: k, step: j, .. } if self.is_stale(k, j) => self.dropped += 1,
                Message::Error { reason, .. } => return Err(self.peer_failed(&format!("at the end of trial {trial}"), &reason)),
                other => return Err(self.fail(protocol(format!("expected TrialEnd {trial}, got {}", other.name())))),
            }
        }
    }
}

/// The plant side: serves the lockstep to one controller with `plant`, recording into `trace`,
/// until the controller says Shutdown. Any failure is told to the peer before it is returned.
pub fn serve_plant(setup: &Setup, plant: &mut dyn Plant, t: &mut dyn Transport, trace: &mut TraceWriter, opts: &NodeOptions) -> Result<PlantReport, RunError> {
    handshake(t, Role::Plant, setup.scenario.digest(), opts.timeout)?;
    let mut remote = RemoteController {
        t,
        opts: opts.clone(),
        timing: setup.timing(),
        next: 0,
        trial: 0,
        dropped: 0,
        step: 0,
        peer_knows: false,
        rng: opts.chaos.map(|c| (c, c.rng())),
    };
    let mut recorder = Recorder(trace);
    match quadhil_sim::run(plant, &mut remote, setup.timing(), &mut recorder) {
        Ok(outcome) => Ok(PlantReport { trials: outcome.trials, samples: trace.samples, digest: trace.digest.hex(), dropped: remote.dropped }),
        Err(e) => {
            if !remote.peer_knows {
                tell(remote.t, remote.trial, remote.step, &e);
            }
            Err(e)
        }
    }
}

/// The plant node's observer: every sample into the trace (digest and CSV), the state half
/// while the controller computes, flushed at the end of each trial.
struct Recorder<'a>(&'a mut TraceWriter);

impl Observer for Recorder<'_> {
    fn state(&mut self, trial: u32, step: u64, time: f64, outputs: &PlantOutputs) -> Result<(), RunError> {
        self.0.record_state(trial, step, time, outputs).map_err(RunError::other)
    }

    fn command(&mut self, _trial: u32, _step: u64, command: &[f64; 4]) -> Result<(), RunError> {
        self.0.record_command(command).map_err(RunError::other)
    }

    fn trial_ended(&mut self, _trial: u32, _metrics: Option<&TrialMetrics>) -> Result<(), RunError> {
        self.0.flush().map_err(RunError::other)
    }
}

/// The plant as the controller node sees it: the far end of the transport.
pub struct RemotePlant<'t> {
    t: &'t mut dyn Transport,
    opts: NodeOptions,
    trial: u32,
    expected: u64,
    rng: Option<(Chaos, XorShift)>,
    peer_knows: bool,
}

impl RemotePlant<'_> {
    fn fail(&mut self, e: RunError) -> RunError {
        tell(self.t, self.trial, self.expected, &e);
        self.peer_knows = true;
        e
    }

    /// The SilentAt fault: keep listening without answering until the plant gives up (or we
    /// time out ourselves), so the faulty node still ends on its own.
    fn play_dead(&mut self, step: u64) -> RunError {
        self.peer_knows = true;
        let deadline = std::time::Instant::now() + self.opts.timeout * 2;
        while std::time::Instant::now() < deadline {
            if let Ok(Some(bytes)) = self.t.recv(self.opts.timeout) {
                if let Ok(Message::Error { reason, .. }) = Message::decode(&bytes) {
                    return protocol(format!("fault injected: stopped answering at step {step}; the plant reported: {reason}"));
                }
            }
        }
        protocol(format!("fault injected: stopped answering at step {step}"))
    }
}

impl Plant for RemotePlant<'_> {
    fn start_trial(&mut self, trial: u32, initial: &PlantOutputs) -> Result<(), RunError> {
        self.trial = trial;
        self.expected = 0;
        send(self.t, &Message::TrialStart { trial, initial: *initial })
    }

    fn outputs(&mut self, step: u64) -> Result<PlantOutputs, RunError> {
        let trial = self.trial;
        self.expected = step;
        loop {
            match receive(self.t, "plant", trial, step, self.opts.timeout)? {
                Message::State { trial: k, step: j, outputs, .. } if k == trial && j == step => return Ok(outputs),
                Message::State { trial: k, step: j, .. } if k < trial || (k == trial && j < step) => {}
                Message::State { trial: k, step: j, .. } => {
                    return Err(self.fail(protocol(format!("state for trial {k}, step {j} while waiting for trial {trial}, step {step}"))))
                }
                Message::Error { reason, .. } => {
                    self.peer_knows = true;
                    return Err(RunError::other(format!("the plant failed at trial {trial}, step {step}: {reason}")));
                }
                other => return Err(self.fail(protocol(format!("expected State {step} of trial {trial}, got {}", other.name())))),
            }
        }
    }

    fn step(&mut self, step: u64, _time: f64, _h: f64, command: &[f64; 4]) -> Result<(), RunError> {
        if let Some((chaos, rng)) = self.rng.as_mut() {
            chaos.sleep(rng);
        }
        let mut reply_step = step;
        match self.opts.fault {
            Some(Fault::SilentAt(s)) if self.trial == 0 && step == s => return Err(self.play_dead(step)),
            Some(Fault::WrongStepAt(s)) if self.trial == 0 && step == s => reply_step = step + 1,
            _ => {}
        }
        send(self.t, &Message::Command { trial: self.trial, step: reply_step, rotor_speed: *command })
    }

    fn end_trial(&mut self, trial: u32) -> Result<(), RunError> {
        send(self.t, &Message::TrialEnd { trial })
    }

    fn finish(&mut self) -> Result<(), RunError> {
        send(self.t, &Message::Shutdown)
    }
}

/// The controller side: runs the scenario's learning over the transport; `observer` sees each
/// trial's metrics as it completes. Any failure is told to the peer before it is returned.
pub fn drive_plant(setup: &Setup, t: &mut dyn Transport, opts: &NodeOptions, observer: &mut dyn Observer) -> Result<RunOutcome, RunError> {
    handshake(t, Role::Controller, setup.scenario.digest(), opts.timeout)?;
    let mut controller = setup.controller();
    let learning = &setup.scenario.learning;
    let mut learner = Learner::new(&mut controller, learning.iterations, learning.epsilon);
    let mut remote = RemotePlant { t, opts: opts.clone(), trial: 0, expected: 0, rng: opts.chaos.map(|c| (c, c.rng())), peer_knows: false };
    match quadhil_sim::run(&mut remote, &mut learner, setup.timing(), observer) {
        Ok(outcome) => Ok(outcome),
        Err(e) => {
            if !remote.peer_knows {
                tell(remote.t, remote.trial, remote.expected, &e);
            }
            Err(e)
        }
    }
}
