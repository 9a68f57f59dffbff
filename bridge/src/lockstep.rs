//! The deterministic lockstep over a transport, as two proxies the `quadhil-sim` runner drives:
//! on the plant node a [`RemoteController`] stands for the controller across the wire, on the
//! controller node a [`RemotePlant`] stands for the plant. The plant publishes state k, waits
//! for command k of the same trial, applies it and steps; nothing depends on arrival timing.
//! Every message carries trial and step; duplicates and stale messages are dropped (and
//! counted), a message from the future is a protocol error, and a peer silent past the timeout
//! ends the run with an error naming the peer, trial and step.

use crate::pacing::{DeadlineReport, Pacer, Pacing, Policy};
use crate::protocol::{DecodeError, Frame, Header, Judgement, Message, Plan, Role, RunTerms, SoFar, StartLimits, Trim, KIND_HELLO, REFERENCE_CHUNK, VERSION};
use crate::telemetry::Telemetry;
use crate::transport::Transport;
use quadhil_controller::learning::TrialMetrics;
use quadhil_controller::trajectory::ReferenceTable;
use quadhil_scenario::Setup;
use quadhil_sim::checkpoint::{Checkpoint, CheckpointFile};
use quadhil_sim::trace::TraceWriter;
use quadhil_sim::{Command, Controller, Exit, Learner, Observer, Plant, RunError, RunOutcome, Sample, Stop, StopReason, Timing, TrialStart};
use quadrotor::disturbance::XorShift;
use quadrotor::outputs::PlantOutputs;
use std::cell::Cell;
use std::rc::Rc;
use std::time::{Duration, Instant};

fn silent(peer: &str, trial: u32, step: u64, timeout: Duration) -> RunError {
    RunError::new(Exit::PeerSilent, format!("{peer} silent for {} ms at trial {trial}, step {step}", timeout.as_millis()))
}

fn protocol(message: String) -> RunError {
    RunError::new(Exit::Protocol, message)
}

/// How long the plant waits, after a trial, for the next TrialStart while the controller learns:
/// the message timeout plus this much per step of the trial (the fuzzy update of a 45 s trial
/// takes about 1 s here, 27 us per step; this leaves a margin of about 40).
pub const LEARNING_ALLOWANCE_PER_STEP: Duration = Duration::from_millis(1);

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
    /// Send the command of this step of the first trial twice (the copy arrives stale).
    DuplicateAt(u64),
    /// Lose the command of this step of the first trial (as a network would): only the
    /// re-send on a quiet link brings it to the plant.
    LoseAt(u64),
    /// Lose the controller's Shutdown at the end of the run (its answer to the plant's, or its
    /// own when it ends the run): only a re-send brings the end to the other side.
    LoseShutdown,
}

impl std::fmt::Display for Fault {
    /// The form `FromStr` reads back.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Fault::SilentAt(s) => write!(f, "silent-at:{s}"),
            Fault::WrongStepAt(s) => write!(f, "wrong-step-at:{s}"),
            Fault::DuplicateAt(s) => write!(f, "duplicate-at:{s}"),
            Fault::LoseAt(s) => write!(f, "lose-at:{s}"),
            Fault::LoseShutdown => write!(f, "lose-shutdown"),
        }
    }
}

impl std::str::FromStr for Fault {
    type Err = String;

    /// `silent-at:STEP`, `wrong-step-at:STEP`, `duplicate-at:STEP`, `lose-at:STEP` or
    /// `lose-shutdown`.
    fn from_str(s: &str) -> Result<Fault, String> {
        let usage = || format!("{s:?}: want silent-at:STEP, wrong-step-at:STEP, duplicate-at:STEP, lose-at:STEP or lose-shutdown");
        if s == "lose-shutdown" {
            return Ok(Fault::LoseShutdown);
        }
        let (kind, step) = s.split_once(':').ok_or_else(usage)?;
        let step: u64 = step.parse().map_err(|_| format!("{s:?}: STEP must be an integer"))?;
        match kind {
            "silent-at" => Ok(Fault::SilentAt(step)),
            "wrong-step-at" => Ok(Fault::WrongStepAt(step)),
            "duplicate-at" => Ok(Fault::DuplicateAt(step)),
            "lose-at" => Ok(Fault::LoseAt(step)),
            _ => Err(usage()),
        }
    }
}

#[derive(Clone, Debug, Default)]
pub struct NodeOptions {
    pub timeout: Duration,
    pub chaos: Option<Chaos>,
    pub fault: Option<Fault>,
    /// Plant: serve a controller that does not know the scenario (zero digest in its Hello:
    /// one not built with our crates, docs/PROTOCOL.md).
    pub any_controller: bool,
    /// Plant: pace the steps by the wall clock.
    pub pacing: Option<Pacing>,
    /// Plant: how long to wait for a controller to say Hello (default: `timeout`).
    pub first_contact: Option<Duration>,
    /// Ends the run at the next step boundary, or the wait under way (a signal, the launcher
    /// gone); the peer is told why.
    pub stop: Stop,
}

/// What one side's link saw besides the run's own messages: stale copies of the run dropped,
/// foreign messages (other nonces, undecodable bytes) dropped, and its own re-sends on a quiet
/// link. Never fatal, never used: reported at the end of each node and in summary.json.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct LinkCounts {
    pub stale: u64,
    pub foreign: u64,
    pub resent: u64,
    /// The peer's name and version, from its Hello (what an external run's summary names).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub peer: String,
}

/// What the plant side did: trials completed, samples recorded, the trace digest so far, stale
/// messages of the run and foreign messages (other nonces, garbage) dropped, and the failure.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PlantReport {
    pub trials: u32,
    pub samples: u64,
    pub digest: String,
    pub dropped: u64,
    pub foreign: u64,
    pub failure: Option<RunError>,
    /// The plant's own judgement of each trial against the scenario's trajectory (position and
    /// yaw; it does not know the attitude a controller tracks): what a run with a controller
    /// of another team is judged by.
    pub metrics: Vec<TrialMetrics>,
    /// A paced run's deadlines.
    pub deadlines: Option<DeadlineReport>,
    /// Times the plant re-sent its last message on a quiet link.
    pub resent: u64,
    /// Where the vehicle first came near the Euler-angle singularity (eq 7), if it did.
    pub singularity: Option<quadhil_sim::Singularity>,
    /// The controller's name and version, from its Hello.
    pub controller: String,
    /// Why the end of a completed run is uncertain: the controller never confirmed it.
    pub unconfirmed: Option<String>,
}

impl PlantReport {
    pub fn link(&self) -> LinkCounts {
        LinkCounts { stale: self.dropped, foreign: self.foreign, resent: self.resent, peer: self.controller.clone() }
    }
}

/// How long a node that reports an error keeps its endpoint open: shared-memory samples of a
/// publisher that is gone cannot be read, so leaving at once would lose the reason.
const ERROR_GRACE: Duration = Duration::from_millis(300);

/// A node's end of the lockstep: the transport, the run's nonce, and the count of messages that
/// were not for this run. Every message sent carries the nonce; every message received under
/// another nonce is dropped and counted (never fatal, never used), so a stranger or a second
/// node on the same session cannot change the run.
struct Link<'t> {
    t: &'t mut dyn Transport,
    me: Role,
    /// The run key every message after the Hellos carries (`protocol::run_key` of both sides'
    /// nonces; 0 until known).
    nonce: u64,
    /// The controller's nonce: the Hellos of the run (and a plant's Errors before the first
    /// message under the key) travel under it.
    hello_nonce: u64,
    /// Plant: a message under the key has arrived, so the controller has our Hello and the
    /// run is bound to it. Until then a new controller Hello replaces the pending one (a
    /// replayed Hello cannot hold the plant).
    bound: bool,
    /// Plant: its terms and whether it takes any scenario, to answer a controller's Hello, and
    /// the plan that follows its Hello.
    answer: Option<(RunTerms, bool)>,
    plan: Option<Plan>,
    /// Contradictions under the run key (`Witness`).
    witness: Witness,
    /// Messages under another nonce, and undecodable ones, dropped.
    foreign: u64,
    /// The peer already knows why the run stopped (it said so, or we told it).
    peer_knows: bool,
    /// The protocol version the peer spoke (ours, unless a Hello of another version is being
    /// refused: the refusal goes out in the peer's version, `Message::encode_for`).
    peer_version: u8,
    /// What we sent since we last heard a message of the run (the plant's TrialStart and State
    /// 0, say), all re-sent when nothing has gone out for `resend_after` while we wait: a
    /// message lost in a router outage is sent again once the link is back, and the copies the
    /// peer already had are dropped as stale. Never changes what either side computes.
    unanswered: Vec<Vec<u8>>,
    /// A message of the run arrived since the last send: the next send starts a new batch.
    heard: bool,
    /// When something last went out (a send or a re-send).
    sent_at: Instant,
    resend_after: Duration,
    /// The peer's name and version, from its Hello.
    peer_name: String,
    /// Times the last message was re-sent.
    pub resent: u64,
    /// Checked between the slices of every wait (`STOP_POLL`).
    stop: Stop,
}

/// The longest single wait on a transport: a stop request is seen within it, whatever the
/// timeout of the wait it is part of.
const STOP_POLL: Duration = Duration::from_millis(100);

/// How many recent States, Commands and TrialStarts a link remembers to catch contradictions.
const WITNESS: usize = 256;

/// The recent values of this run's States, Commands and TrialStarts by (kind, trial, step).
/// An honest peer's re-send is byte-identical, so a second message for the same place with
/// other values is a contradiction: someone who knows the run key forges (whichever of the two
/// came first, the run's results are void).
#[derive(Default)]
struct Witness {
    seen: std::collections::HashMap<(u8, u32, u64), Vec<u64>>,
    order: std::collections::VecDeque<(u8, u32, u64)>,
}

impl Witness {
    fn check(&mut self, m: &Message) -> Result<(), RunError> {
        let (place, values): ((u8, u32, u64), Vec<f64>) = match m {
            Message::Command { trial, step, rotor_speed } => ((4, *trial, *step), rotor_speed.to_vec()),
            Message::State { trial, step, outputs, measured, .. } => ((3, *trial, *step), [outputs.to_array(), measured.to_array()].concat()),
            Message::TrialStart { trial, initial } => ((2, *trial, 0), initial.to_array().to_vec()),
            _ => return Ok(()),
        };
        let bits: Vec<u64> = values.iter().map(|v| v.to_bits()).collect();
        match self.seen.get(&place) {
            Some(earlier) if *earlier != bits => Err(RunError::new(
                Exit::Tampered,
                format!(
                    "two different {}s for trial {}, step {} under the run key: someone who knows it forges messages (use a lab over QUIC: docs/SECURITY.md); this run's results are void",
                    m.name(),
                    place.1,
                    place.2
                ),
            )),
            Some(_) => Ok(()),
            None => {
                if self.order.len() == WITNESS {
                    if let Some(old) = self.order.pop_front() {
                        self.seen.remove(&old);
                    }
                }
                self.order.push_back(place);
                self.seen.insert(place, bits);
                Ok(())
            }
        }
    }
}

/// How many strangers' messages a wait past its deadline still reads through (`Link::poll`).
const MAX_DRAIN: u32 = 1024;

/// Fails with the interruption if a stop was asked for.
fn check_stop(stop: &Stop) -> Result<(), RunError> {
    match stop.requested() {
        Some(why) => Err(RunError::interrupted(why)),
        None => Ok(()),
    }
}

/// How long a link may be quiet before the last message is re-sent: a tenth of the timeout,
/// between 50 ms and 500 ms (so a healthy run never resends, an outage costs one period).
fn resend_period(timeout: Duration) -> Duration {
    (timeout / 10).clamp(Duration::from_millis(50), Duration::from_millis(500))
}

impl<'t> Link<'t> {
    fn peer(&self) -> &'static str {
        if self.me == Role::Plant {
            "controller"
        } else {
            "plant"
        }
    }

    /// The nonce `m` travels under: Hellos under the controller's, the rest under the run key.
    fn nonce_for(&self, m: &Message) -> u64 {
        match m {
            Message::Hello { .. } => self.hello_nonce,
            // Before the key is known (or, on the plant, known to the controller) an Error goes
            // where the peer listens: under the controller's nonce.
            Message::Error { .. } if self.nonce == 0 || (self.me == Role::Plant && !self.bound) => self.hello_nonce,
            _ => self.nonce,
        }
    }

    /// A failed send means the peer's end is gone (shared memory or connection torn down).
    fn send(&mut self, m: &Message) -> Result<(), RunError> {
        let (trial, step) = m.position();
        let bytes = m.encode(self.nonce_for(m));
        let sent = self.t.send(&bytes);
        self.hold(bytes);
        sent.map_err(|e| {
            RunError::new(Exit::PeerSilent, format!("peer gone: cannot send {} at trial {trial}, step {step} over {}: {e}", m.name(), self.t.name()))
        })
    }

    /// Keeps `bytes` with what is unanswered, as if sent (the fault tests' lost messages).
    fn hold(&mut self, bytes: Vec<u8>) {
        if std::mem::take(&mut self.heard) {
            self.unanswered.clear();
        }
        self.unanswered.push(bytes);
        self.sent_at = Instant::now();
    }

    /// Ends the run from this side: Shutdown, then the peer's Shutdown that answers it (ours
    /// re-sent while we wait, as every message); false if no answer came within `wait`. What
    /// else arrives meanwhile is a stale copy (counted in `stale`). `lose`: the fault test's lost
    /// Shutdown, which only the re-send brings.
    fn end_run(&mut self, wait: Duration, lose: bool, stale: &mut u64) -> Result<bool, RunError> {
        if lose {
            self.hold(Message::Shutdown.encode(self.nonce));
        } else {
            self.send(&Message::Shutdown)?;
        }
        let deadline = Instant::now() + wait;
        loop {
            match self.poll(deadline)? {
                Some(Message::Shutdown) => return Ok(true),
                Some(_) => *stale += 1,
                None => return Ok(false),
            }
        }
    }

    /// Answers the peer's Shutdown with ours, and each repeat of it for a while: the peer waits
    /// for this answer (re-sending its Shutdown), so neither side's last message of a run is
    /// lost unnoticed. Ours may be lost too, so this side stays two re-send periods after the
    /// last Shutdown it heard (the peer's re-send comes within one), at most `timeout` in all
    /// (a flood of Shutdowns under the key cannot hold it). Best effort: the run is complete;
    /// a peer gone, an Error or a stop only ends the wait.
    /// `lose`: the fault test's lost answer (only the answer to the peer's re-send arrives).
    fn answer_end(&mut self, timeout: Duration, lose: bool, stale: &mut u64) {
        if lose {
            self.hold(Message::Shutdown.encode(self.nonce));
        } else if self.send(&Message::Shutdown).is_err() {
            return;
        }
        let (linger, until) = (self.resend_after * 2, Instant::now() + timeout);
        let mut deadline = (Instant::now() + linger).min(until);
        while let Ok(Some(m)) = self.poll(deadline) {
            match m {
                Message::Shutdown => {
                    if self.send(&Message::Shutdown).is_err() {
                        return;
                    }
                    deadline = (Instant::now() + linger).min(until);
                }
                _ => *stale += 1,
            }
        }
    }

    /// Tells the peer why we stop (best effort: it may be gone), once.
    fn tell(&mut self, trial: u32, step: u64, e: &RunError) {
        if self.peer_knows {
            return;
        }
        self.peer_knows = true;
        let m = Message::Error { trial, step, code: e.exit.code(), reason: e.message.clone() };
        if self.t.send(&m.encode_for(self.nonce_for(&m), self.peer_version)).is_ok() {
            std::thread::sleep(ERROR_GRACE);
        }
    }

    /// Fails with `e`, telling the peer first.
    fn fail(&mut self, trial: u32, step: u64, e: RunError) -> RunError {
        self.tell(trial, step, &e);
        e
    }

    /// The next message of this run, waiting at most `timeout` in all. Foreign messages are
    /// dropped and counted; a controller's Hello under another nonce (a second controller on
    /// the session) is told that a run is under way. An Error from the peer ends the run with
    /// its reason.
    fn recv(&mut self, trial: u32, step: u64, timeout: Duration) -> Result<Message, RunError> {
        self.poll(Instant::now() + timeout)?.ok_or_else(|| silent(self.peer(), trial, step, timeout))
    }

    /// The next message of this run before `deadline`, or None. Whenever nothing has gone out
    /// for `resend_after`, what is unanswered goes out again: neither a stranger's flood nor
    /// the peer's stale copies hold the re-send back, nor the deadline off.
    fn poll(&mut self, deadline: Instant) -> Result<Option<Message>, RunError> {
        // Past the deadline, what is already queued is still read, up to this many strangers'
        // messages (a late free-run command may sit behind a flood).
        let mut drain = MAX_DRAIN;
        loop {
            check_stop(&self.stop)?;
            let now = Instant::now();
            if now >= self.sent_at + self.resend_after {
                self.sent_at = now;
                // Best effort: while the link is down the send may fail; the deadline decides.
                let resent = self.unanswered.iter().filter(|bytes| self.t.send(bytes).is_ok()).count();
                self.resent += resent as u64;
            }
            let left = deadline.saturating_duration_since(now);
            let until_resend = (self.sent_at + self.resend_after).saturating_duration_since(now);
            let bytes = match self.t.recv(left.min(until_resend).min(STOP_POLL)) {
                Ok(Some(b)) => b,
                Ok(None) if Instant::now() >= deadline => return Ok(None),
                Ok(None) => continue,
                // A link that fails to receive is a peer gone (its shared memory, its session).
                Err(e) => return Err(RunError::new(Exit::PeerSilent, format!("the {} is gone: receiving over {}: {e}", self.peer(), self.t.name()))),
            };
            if let Some(message) = self.take(&bytes)? {
                return Ok(Some(message));
            }
            if Instant::now() >= deadline {
                drain -= 1;
                if drain == 0 {
                    return Ok(None);
                }
            }
        }
    }

    /// Bytes that do not decode but are the run's (under its key, or a peer's refusal in
    /// another protocol version under our Hello's nonce) end the run with what is wrong with
    /// them: a NaN in the peer's Command is the peer's fault, not a silence.
    fn malformed(&mut self, bytes: &[u8], e: &DecodeError) -> Result<(), RunError> {
        if let Some((version, Frame { nonce, message: Message::Error { code, reason, .. } })) = Message::decode_error_of_any_version(bytes) {
            if nonce == self.hello_nonce || (self.nonce != 0 && nonce == self.nonce) {
                self.peer_knows = true;
                let exit = if Exit::from_code(code) == Exit::Refused { Exit::Refused } else { Exit::Other };
                return Err(RunError::new(exit, format!("the {} speaks protocol version {version}, this node {VERSION}; it stopped: {reason}", self.peer())));
            }
        }
        match Header::peek(bytes) {
            Some(h) if h.version == VERSION && self.nonce != 0 && h.nonce == self.nonce => {
                // A non-finite rotor command is what a diverging controller sends: the verdict a
                // direct run of the same controller gets (its plant steps into a non-finite
                // state), so that no transport changes how a run ends. Anything else malformed
                // is a protocol error.
                let exit = if matches!(e, DecodeError::NotFinite { what: "Command", .. }) { Exit::Diverged } else { Exit::Protocol };
                Err(RunError::new(exit, format!("the {} sent a malformed message of this run at trial {}, step {}: {e}", self.peer(), h.trial, h.step)))
            }
            _ => Ok(()),
        }
    }

    /// The message in `bytes` if it is of this run; else counts it as foreign (answering a
    /// second controller's Hello with a refusal). An Error of this run ends it with its reason.
    fn take(&mut self, bytes: &[u8]) -> Result<Option<Message>, RunError> {
        let Frame { nonce, message } = match Message::decode(bytes) {
            Ok(frame) => frame,
            Err(e) => {
                self.malformed(bytes, &e)?;
                // Bytes that are not a message of ours at all.
                self.foreign += 1;
                return Ok(None);
            }
        };
        let of_run = self.nonce != 0 && nonce == self.nonce;
        let hello_nonce = nonce == self.hello_nonce;
        match message {
            // The peer stops. Under the key; the plant's also under the controller's nonce
            // (it could not know whether its Hello arrived).
            Message::Error { code, reason, trial: k, step: j } if of_run || (hello_nonce && self.me == Role::Controller) => {
                self.peer_knows = true;
                // A divergence, a refusal or an interruption keeps its meaning on this
                // side too; anything else is the peer's failure, not ours.
                let exit = match Exit::from_code(code) {
                    e @ (Exit::Diverged | Exit::Refused | Exit::Tampered | Exit::Interrupted(_)) => e,
                    _ => Exit::Other,
                };
                let at = if reason.starts_with("trial ") { String::new() } else { format!(" at trial {k}, step {j}") };
                Err(RunError::new(exit, format!("the {} stopped{at}: {reason}", self.peer())))
            }
            m if of_run => {
                self.bound = true;
                self.heard = true;
                self.witness.check(&m)?;
                Ok(Some(m))
            }
            // A repeated Hello of this run (the peer's re-send; ours answers on a quiet link).
            m @ Message::Hello { .. } if hello_nonce => Ok(Some(m)),
            Message::Hello { role: Role::Controller, terms, nonce: theirs, name } if self.me == Role::Plant && nonce != 0 && theirs == nonce => {
                self.foreign += 1;
                let Some((ours, any)) = self.answer else { return Ok(None) };
                let refuse = |reason: String| Message::Error { trial: 0, step: 0, code: Exit::Refused.code(), reason };
                if self.bound {
                    let _ = self.t.send(&refuse("a run is already under way on this session: use another --session".into()).encode(nonce));
                } else if let Err(e) = check_terms("controller", &terms, &ours, any) {
                    let _ = self.t.send(&refuse(e.message).encode(nonce));
                } else {
                    // The pending controller never used our Hello (a replay, or a controller
                    // that gave up): this one gets the run, with a nonce of ours made for it.
                    let plant = new_nonce();
                    self.hello_nonce = nonce;
                    self.nonce = crate::protocol::run_key(nonce, plant);
                    self.peer_name = name;
                    self.unanswered.clear();
                    self.send(&Message::Hello { role: Role::Plant, terms: ours, nonce: plant, name: node_name(Role::Plant) })?;
                    if let Some(plan) = self.plan {
                        self.send(&Message::Plan(plan))?;
                    }
                }
                Ok(None)
            }
            // Another run's message.
            _ => {
                self.foreign += 1;
                Ok(None)
            }
        }
    }
}

/// A fresh nonce: 64 bits from the operating system's random source, never 0 (the clock and
/// the process id, hashed, if that source fails). It does not enter the math; with the peer's
/// it makes the run key that tells this run's messages from any other's.
fn new_nonce() -> u64 {
    let mut b = [0u8; 8];
    if getrandom::fill(&mut b).is_ok() {
        return u64::from_le_bytes(b).max(1);
    }
    use std::hash::{BuildHasher, Hasher};
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u128(std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos()));
    h.write_u32(std::process::id());
    h.finish().max(1)
}

/// Whether the peer's terms fit ours: the same scenario digest and timing, where the peer
/// states them (zeros: any). A zero digest is taken only when `any` says so.
fn check_terms(peer: &str, theirs: &RunTerms, ours: &RunTerms, any: bool) -> Result<(), RunError> {
    let refused = |message: String| Err(RunError::new(Exit::Refused, message));
    if theirs.any_scenario() {
        if !any {
            return refused(format!(
                "the {peer} does not name a scenario (zero digest: a controller of another team?); start the plant with --any-controller to serve it"
            ));
        }
    } else if theirs.digest != ours.digest {
        return refused(format!("the {peer} runs a different scenario (digest {} vs ours {})", hex(&theirs.digest), hex(&ours.digest)));
    }
    if (theirs.step_ns != 0 && theirs.step_ns != ours.step_ns) || (theirs.steps != 0 && theirs.steps != ours.steps) {
        return refused(format!(
            "the {peer} wants steps of {} ns, {} per trial; this scenario has {} ns, {}",
            theirs.step_ns, theirs.steps, ours.step_ns, ours.steps
        ));
    }
    Ok(())
}

/// Opens the run: the controller says Hello first under a fresh nonce of its own; the plant
/// answers the first controller that does with its own terms and a fresh nonce of its own;
/// from then on both use the run key of the two (`protocol::run_key`). Each checks the
/// other's terms (`check_terms`).
fn handshake<'t>(
    t: &'t mut dyn Transport,
    me: Role,
    terms: RunTerms,
    plan: Option<Plan>,
    any: bool,
    timeout: Duration,
    stop: &Stop,
) -> Result<Link<'t>, RunError> {
    let peer = if me == Role::Plant { "controller" } else { "plant" };
    let deadline = Instant::now() + timeout;
    loop {
        check_stop(stop)?;
        let left = deadline.saturating_duration_since(Instant::now());
        match t.wait_for_peer(left.min(STOP_POLL)) {
            Ok(()) => break,
            Err(e) if Instant::now() >= deadline => {
                return Err(RunError::new(Exit::PeerSilent, format!("the {peer} did not appear over {} within {timeout:?}: {e}", t.name())))
            }
            Err(_) => {}
        }
    }
    let mut link = Link {
        t,
        me,
        nonce: 0,
        hello_nonce: 0,
        bound: false,
        answer: (me == Role::Plant).then_some((terms, any)),
        plan,
        witness: Witness::default(),
        foreign: 0,
        peer_knows: false,
        peer_version: VERSION,
        unanswered: vec![],
        heard: false,
        sent_at: Instant::now(),
        resend_after: resend_period(timeout),
        peer_name: String::new(),
        resent: 0,
        stop: stop.clone(),
    };
    if me == Role::Controller {
        let ours = new_nonce();
        link.hello_nonce = ours;
        link.send(&Message::Hello { role: me, terms, nonce: ours, name: node_name(me) })?;
        let (theirs, plant) = match link.recv(0, 0, timeout)? {
            Message::Hello { role: Role::Plant, terms, nonce, name } if nonce != 0 => {
                link.peer_name = name;
                (terms, nonce)
            }
            other => return Err(link.fail(0, 0, protocol(format!("expected Hello from the plant with its nonce, got {}", other.name())))),
        };
        link.nonce = crate::protocol::run_key(ours, plant);
        if let Err(e) = check_terms(peer, &theirs, &terms, any) {
            return Err(link.fail(0, 0, e));
        }
        return Ok(link);
    }
    // The plant has no nonce yet: the first controller's Hello (under its own nonce, which it
    // repeats in the payload) opens the run. A run already under way on this session shows as
    // a stream of its messages under one key with rising steps; anything less (one stray
    // message, a flood under made-up nonces) is dropped and counted, and the wait goes on.
    let deadline = Instant::now() + timeout;
    let mut other_run: Option<(u64, u64, u32)> = None;
    loop {
        check_stop(stop)?;
        let left = deadline.saturating_duration_since(Instant::now());
        let bytes = link.t.recv(left.min(STOP_POLL)).map_err(|e| RunError::other(format!("receiving from the controller: {e}")))?;
        let Some(bytes) = bytes else {
            if Instant::now() >= deadline {
                return Err(silent(peer, 0, 0, timeout));
            }
            continue;
        };
        match Message::decode(&bytes) {
            Ok(Frame { nonce, message: Message::Hello { role: Role::Controller, terms: theirs, nonce: said, name } }) if nonce != 0 && said == nonce => {
                link.hello_nonce = nonce;
                link.peer_name = name;
                if let Err(e) = check_terms(peer, &theirs, &terms, any) {
                    return Err(link.fail(0, 0, e));
                }
                let ours = new_nonce();
                link.nonce = crate::protocol::run_key(nonce, ours);
                link.send(&Message::Hello { role: me, terms, nonce: ours, name: node_name(me) })?;
                if let Some(plan) = plan {
                    link.send(&Message::Plan(plan))?;
                }
                return Ok(link);
            }
            Ok(Frame { nonce, message }) if nonce != 0 && !matches!(message, Message::Hello { .. }) => {
                link.foreign += 1;
                let step = message.position().1;
                other_run = match other_run {
                    Some((key, last, n)) if key == nonce && step > last => Some((key, step, n + 1)),
                    _ => Some((nonce, step, 1)),
                };
                if other_run.is_some_and(|(_, _, n)| n >= RUN_UNDER_WAY) {
                    return Err(RunError::new(
                        Exit::Refused,
                        format!(
                            "a run is already under way on this session ({RUN_UNDER_WAY} {}s and more under key {nonce:016x}, steps rising to {step}): use another --session",
                            message.name()
                        ),
                    ));
                }
                if Instant::now() >= deadline {
                    return Err(silent(peer, 0, 0, timeout));
                }
            }
            // A controller's Hello this plant cannot read (another protocol version, a bad
            // payload): the controller is told why, in its own version, and the plant stops as
            // for any refused Hello. Old clients hear it at once instead of timing out.
            Err(e) if Header::peek(&bytes).is_some_and(|h| h.kind == KIND_HELLO && h.nonce != 0) => {
                let Some(h) = Header::peek(&bytes) else { continue };
                link.hello_nonce = h.nonce;
                link.peer_version = h.version;
                let refusal = match e {
                    DecodeError::Version { theirs } => RunError::new(
                        Exit::Refused,
                        format!("the controller speaks protocol version {theirs}, this plant {VERSION} (docs/PROTOCOL.md): update one of the two"),
                    ),
                    e => RunError::new(Exit::Protocol, format!("the controller's Hello is malformed: {e}")),
                };
                return Err(link.fail(0, 0, refusal));
            }
            Ok(_) | Err(_) => {
                // A flood of strangers' bytes does not hold the deadline off.
                link.foreign += 1;
                if Instant::now() >= deadline {
                    return Err(silent(peer, 0, 0, timeout));
                }
            }
        }
    }
}

/// What a node says it is in its Hello.
fn node_name(me: Role) -> String {
    let node = if me == Role::Plant { "plant-node" } else { "controller-node" };
    format!("quadhil {node} {}", env!("CARGO_PKG_VERSION"))
}

/// How many messages of another run (one key, rising steps) a waiting plant takes as proof
/// that the session is in use: a run's 16 ms at 1 kHz, which no flood under made-up nonces or
/// stray copy gives.
const RUN_UNDER_WAY: u32 = 16;

fn hex(d: &[u8]) -> String {
    d.iter().take(6).map(|b| format!("{b:02x}")).collect()
}

/// The controller as the plant node sees it: the far end of the transport. The plant tells the
/// run (its `plan`): it answers the controller's requests for the reference and for each trial,
/// judges every trial and ends the run when the plan is done.
pub struct RemoteController<'t> {
    link: Link<'t>,
    opts: NodeOptions,
    timing: Timing,
    plan: Plan,
    reference: ReferenceTable,
    next: u32,
    trial: u32,
    /// Stale messages of this run dropped.
    pub dropped: u64,
    /// Where the run stands, for error reports.
    step: u64,
    rng: Option<(Chaos, XorShift)>,
    pacer: Option<Pacer>,
    /// Free-run: the newest command received this trial (its step; None: the trial's start
    /// rotor speeds) and when a command last arrived.
    held: (Option<u64>, [f64; 4]),
    heard: Instant,
    /// What the observer records of the step just commanded: the step the applied command was
    /// computed for (-1: the trial's start rotor speeds), and the late steps so far.
    applied: Rc<Cell<(i64, u64)>>,
    /// The trials judged so far (the stop rule and the verdict so far).
    judged: Vec<TrialMetrics>,
    /// The plan goes on after the trial just ended.
    another: bool,
    /// The controller ended the run (its Shutdown instead of the next TrialRequest).
    ended_by_controller: bool,
}

/// The plan's limits on a trial's trim: roll and pitch within 30 degrees, body rates within
/// 3 rad/s (a start a vehicle can be held in; the paper helix's trim is 3 degrees), rotor
/// speeds up to the plant's maximum.
fn start_limits(max_rotor_speed: f64) -> StartLimits {
    StartLimits { tilt: 30f64.to_radians(), rate: 3.0, rotor_speed: max_rotor_speed }
}

/// The plan of `setup` for a run that starts at trial `first`: the scenario's trials and stop
/// rule, the start every trial shares (the reference's start position, velocity and yaw, level,
/// at rest, the rotors at the plant's hover speed), and the trim's limits.
pub fn plan_of(setup: &Setup, first: u32) -> Plan {
    let r = setup.reference.at(0);
    let params = &setup.plant.params;
    let start = PlantOutputs {
        position: r.position,
        velocity: r.velocity,
        attitude: [0.0, 0.0, r.yaw[0]],
        body_rates: [0.0; 3],
        rotor_speed: [params.hover_rotor_speed(); 4],
    };
    let learning = &setup.scenario.learning;
    Plan {
        trials: learning.iterations,
        first_trial: first,
        epsilon: learning.epsilon.unwrap_or(0.0),
        reference_rows: setup.reference.rows().len() as u64,
        start,
        limits: start_limits(params.max_rotor_speed),
    }
}

impl RemoteController<'_> {
    fn fail(&mut self, e: RunError) -> RunError {
        let (trial, step) = (self.trial, self.step);
        self.link.fail(trial, step, e)
    }

    fn is_stale(&self, trial: u32, step: u64) -> bool {
        trial < self.trial || (trial == self.trial && step < self.step)
    }

    /// The wait for a TrialRequest: the message timeout for the first, plus the learning
    /// allowance after a trial (the controller learns between TrialEnd and the next request).
    fn trial_wait(&self) -> Duration {
        if self.step == 0 && self.trial == self.next {
            self.opts.timeout
        } else {
            self.opts.timeout + LEARNING_ALLOWANCE_PER_STEP * u32::try_from(self.timing.steps).unwrap_or(u32::MAX)
        }
    }

    fn applied(&self, step: Option<u64>) {
        let late = self.pacer.as_ref().map_or(0, Pacer::late);
        self.applied.set((step.map_or(-1, |s| s as i64), late));
    }

    /// Answers a ReferenceRequest: the rows from `step` on, up to a chunk.
    fn answer_reference(&mut self, step: u64) -> Result<(), RunError> {
        let rows = self.reference.rows();
        let Some(from) = usize::try_from(step).ok().filter(|&s| s < rows.len()) else {
            return Err(self.fail(protocol(format!("the reference has {} rows (steps 0 to {}); asked for step {step}", rows.len(), rows.len() - 1))));
        };
        let chunk = rows[from..(from + REFERENCE_CHUNK).min(rows.len())].to_vec();
        self.link.send(&Message::Reference { step, rows: chunk })
    }

    /// Waits (lockstep) for the command of `step`.
    fn await_command(&mut self, step: u64) -> Result<[f64; 4], RunError> {
        let trial = self.trial;
        loop {
            match self.link.recv(trial, step, self.opts.timeout)? {
                Message::Command { trial: k, step: j, rotor_speed } if k == trial && j == step => return Ok(rotor_speed),
                other => self.unexpected(other, step)?,
            }
        }
    }

    /// Free-run: the command of `step` if it comes by its deadline, else the newest one held.
    fn command_by_deadline(&mut self, step: u64) -> Result<([f64; 4], Option<u64>), RunError> {
        let trial = self.trial;
        let deadline = self.pacer.as_ref().map_or_else(Instant::now, |p| p.deadline(step));
        loop {
            let Some(message) = self.link.poll(deadline)? else {
                if self.heard.elapsed() > self.opts.timeout {
                    return Err(silent("controller", trial, step, self.opts.timeout));
                }
                if let Some(p) = self.pacer.as_mut() {
                    p.missed();
                }
                return Ok((self.held.1, self.held.0));
            };
            match message {
                Message::Command { trial: k, step: j, rotor_speed } if k == trial && j == step => {
                    let now = Instant::now();
                    self.heard = now;
                    // Read after its deadline (it came at the last moment, or this thread was
                    // descheduled): the plant keeps its clock, so the held command flies and
                    // this one is held from now on, as for any late command.
                    if now > deadline {
                        let flown = self.held;
                        if let Some(p) = self.pacer.as_mut() {
                            p.missed();
                            p.arrived_late(step, now);
                        }
                        self.held = (Some(step), rotor_speed);
                        return Ok((flown.1, flown.0));
                    }
                    if let Some(p) = self.pacer.as_mut() {
                        p.answered(step, now);
                    }
                    return Ok((rotor_speed, Some(step)));
                }
                // A command that missed its deadline: the newest one is held from now on.
                Message::Command { trial: k, step: j, rotor_speed } if k == trial && j < step => {
                    let now = Instant::now();
                    self.heard = now;
                    if let Some(p) = self.pacer.as_mut() {
                        p.arrived_late(j, now);
                    }
                    if self.held.0.is_none_or(|h| j > h) {
                        self.held = (Some(j), rotor_speed);
                    }
                }
                other => self.unexpected(other, step)?,
            }
        }
    }

    /// Drops a stale message (and answers a request for the reference); anything else while a
    /// command is awaited breaks the protocol.
    fn unexpected(&mut self, m: Message, step: u64) -> Result<(), RunError> {
        let trial = self.trial;
        match m {
            Message::Command { trial: k, step: j, .. } if self.is_stale(k, j) => self.dropped += 1,
            Message::Command { trial: k, step: j, .. } => {
                return Err(self.fail(protocol(format!("command for trial {k}, step {j} while waiting for trial {trial}, step {step}"))))
            }
            // The controller repeated its request for this trial (or an earlier one) while it
            // waited for our TrialStart.
            Message::TrialRequest { trial: k, .. } if k <= trial => self.dropped += 1,
            Message::Hello { role: Role::Controller, .. } => self.dropped += 1,
            Message::ReferenceRequest { step: j } => self.answer_reference(j)?,
            other => return Err(self.fail(protocol(format!("expected Command {step} of trial {trial}, got {}", other.name())))),
        }
        Ok(())
    }
}

impl Controller for RemoteController<'_> {
    fn computes_remotely(&self) -> bool {
        true
    }

    /// The plan's next trial, once the controller asks for it (answering its requests for the
    /// reference meanwhile); None when the plan is done or the controller ended the run.
    fn next_trial(&mut self) -> Result<Option<TrialStart>, RunError> {
        if !self.another {
            return Ok(None);
        }
        let wait = self.trial_wait();
        loop {
            let message =
                self.link.recv(self.next, 0, wait).map_err(|e| if e.exit == Exit::PeerSilent { silent("controller", self.next, 0, wait) } else { e })?;
            match message {
                Message::TrialRequest { trial, trim } if trial == self.next => {
                    let initial = match trim {
                        None => self.plan.start,
                        Some(t) => match t.apply(&self.plan.start, &self.plan.limits) {
                            Ok(s) => s,
                            Err(why) => return Err(self.fail(RunError::new(Exit::Refused, format!("the controller's request for trial {trial}: {why}")))),
                        },
                    };
                    self.link.send(&Message::TrialStart { trial, initial })?;
                    self.trial = trial;
                    self.step = 0;
                    self.next += 1;
                    self.held = (None, initial.rotor_speed);
                    self.heard = Instant::now();
                    if let Some(p) = self.pacer.as_mut() {
                        p.begin_trial();
                    }
                    return Ok(Some(TrialStart { trial, initial }));
                }
                Message::TrialRequest { trial, .. } if trial > self.next => {
                    return Err(self.fail(protocol(format!("the controller asked for trial {trial}; the plan's next is {}", self.next))))
                }
                Message::ReferenceRequest { step } => self.answer_reference(step)?,
                Message::Shutdown => {
                    self.ended_by_controller = true;
                    return Ok(None);
                }
                Message::TrialRequest { .. } | Message::Hello { role: Role::Controller, .. } => self.dropped += 1,
                Message::Command { trial, .. } if trial < self.next => self.dropped += 1,
                other => return Err(self.fail(protocol(format!("expected TrialRequest {}, got {}", self.next, other.name())))),
            }
        }
    }

    /// The trial starts where this side said in its TrialStart: nothing to take in.
    fn begin_trial(&mut self, _trial: u32, _start: &PlantOutputs) -> Result<(), RunError> {
        Ok(())
    }

    fn measure(&mut self, step: u64, sample: &Sample) -> Result<(), RunError> {
        self.step = step;
        if let Some(p) = self.pacer.as_mut() {
            p.start_step(step);
        }
        let time_ns = step * self.timing.step_ns;
        self.link.send(&Message::State { trial: self.trial, step, time_ns, outputs: sample.truth, measured: sample.measured })
    }

    fn command(&mut self, step: u64) -> Result<Command, RunError> {
        let free_run = self.pacer.as_ref().is_some_and(|p| p.pacing.policy == Policy::FreeRun);
        let (rotor_speed, applied) = if free_run {
            self.command_by_deadline(step)?
        } else {
            let u = self.await_command(step)?;
            if let Some(p) = self.pacer.as_mut() {
                p.answered(step, Instant::now());
            }
            (u, Some(step))
        };
        self.applied(applied);
        if let Some((chaos, rng)) = self.rng.as_mut() {
            chaos.sleep(rng);
        }
        Ok(Command { rotor_speed })
    }

    /// The final State, then the plant's judgement of the trial: the stop rule decides here
    /// whether another trial follows.
    fn end_trial(&mut self, last: &Sample, metrics: Option<&TrialMetrics>) -> Result<(), RunError> {
        let (trial, steps) = (self.trial, self.timing.steps);
        self.measure(steps, last)?;
        let Some(m) = metrics else {
            return Err(self.fail(RunError::other(format!("trial {trial} was not judged"))));
        };
        self.judged.push(m.clone());
        let epsilon = (self.plan.epsilon > 0.0).then_some(self.plan.epsilon);
        let so_far = quadhil_sim::evaluate::so_far(&self.judged, epsilon);
        self.another = so_far != SoFar::Converged && trial + 1 < self.plan.trials;
        let four = |v: &[f64; 6]| [v[0], v[1], v[2], v[3]];
        let judgement = Judgement { max_abs: four(&m.max_abs), rms: four(&m.rms), so_far, another: self.another };
        self.link.send(&Message::TrialEnd { trial, judgement })
    }
}

/// The plant side: serves the lockstep to one controller with `plant`, recording into `trace`
/// and publishing `telemetry` if given, until the plan is done (or the controller ends the
/// run). Any failure is told to the peer before it is returned.
pub fn serve_plant(
    setup: &Setup,
    plant: &mut dyn Plant,
    t: &mut dyn Transport,
    trace: &mut TraceWriter,
    opts: &NodeOptions,
    mut telemetry: Option<&mut Telemetry>,
) -> PlantReport {
    let timing = setup.timing();
    let terms = RunTerms { digest: setup.scenario.digest(), step_ns: timing.step_ns, steps: timing.steps };
    // A resumed trace continues after its complete trials: the plan starts there.
    let next = trace.digest.trials();
    let plan = plan_of(setup, next);
    let link = match handshake(t, Role::Plant, terms, Some(plan), opts.any_controller, opts.first_contact.unwrap_or(opts.timeout), &opts.stop) {
        Ok(link) => link,
        Err(e) => {
            if let Some(tm) = telemetry.as_deref_mut() {
                tm.finish(Some(&e));
            }
            return PlantReport { failure: Some(e), ..PlantReport::default() };
        }
    };
    let rng = opts.chaos.map(|c| (c, c.rng()));
    let applied = Rc::new(Cell::new((0, 0)));
    let mut remote = RemoteController {
        link,
        opts: opts.clone(),
        timing,
        plan,
        reference: setup.reference.clone(),
        next,
        trial: next,
        dropped: 0,
        step: 0,
        rng,
        pacer: opts.pacing.map(|p| Pacer::new(p, timing.step_ns)),
        held: (None, [0.0; 4]),
        heard: Instant::now(),
        applied: applied.clone(),
        judged: vec![],
        another: next < plan.trials,
        ended_by_controller: false,
    };
    let mut recorder = Recorder { trace, applied, telemetry: telemetry.as_deref_mut(), stop: opts.stop.clone() };
    let outcome = quadhil_sim::run(plant, &mut remote, timing, Some(&setup.reference), &mut recorder);
    let mut unconfirmed = None;
    match &outcome.failure {
        Some(e) => {
            let (trial, step) = (remote.trial, remote.step);
            remote.link.tell(trial, step, e);
        }
        None if remote.ended_by_controller => remote.link.answer_end(opts.timeout, false, &mut remote.dropped),
        None => {
            // The controller learns from the last trial before it answers.
            let wait = remote.trial_wait();
            if !matches!(remote.link.end_run(wait, false, &mut remote.dropped), Ok(true)) {
                unconfirmed = Some(format!("the controller did not confirm the end of the run within {} ms", wait.as_millis()));
            }
        }
    }
    if let Some(tm) = telemetry {
        tm.finish(outcome.failure.as_ref());
    }
    PlantReport {
        trials: outcome.trials,
        samples: trace.samples,
        digest: trace.digest.hex(),
        dropped: remote.dropped,
        foreign: remote.link.foreign,
        resent: remote.link.resent,
        failure: outcome.failure,
        metrics: outcome.metrics,
        deadlines: remote.pacer.as_ref().map(Pacer::report),
        singularity: outcome.singularity,
        controller: remote.link.peer_name.clone(),
        unconfirmed,
    }
}

/// The plant node's observer: every sample into the trace (digest and CSV), the state half
/// while the controller computes, flushed at the end of each trial; and the telemetry.
struct Recorder<'a> {
    trace: &'a mut TraceWriter,
    applied: Rc<Cell<(i64, u64)>>,
    telemetry: Option<&'a mut Telemetry>,
    stop: Stop,
}

impl Observer for Recorder<'_> {
    fn trial_started(&mut self, trial: u32) -> Result<(), RunError> {
        if let Some(t) = self.telemetry.as_deref_mut() {
            t.trial_started(trial);
        }
        Ok(())
    }

    fn state(&mut self, trial: u32, step: u64, time: f64, sample: &Sample) -> Result<(), RunError> {
        self.trace.record_state(trial, step, time, sample).map_err(RunError::from)?;
        if let Some(t) = self.telemetry.as_deref_mut() {
            t.sample(trial, step, &sample.truth, self.applied.get().1);
        }
        Ok(())
    }

    fn final_state(&mut self, trial: u32, step: u64, time: f64, sample: &Sample) -> Result<(), RunError> {
        self.trace.record_final(trial, step, time, sample).map_err(RunError::from)
    }

    fn command(&mut self, _trial: u32, _step: u64, command: &[f64; 4]) -> Result<(), RunError> {
        self.trace.record_applied(self.applied.get().0);
        self.trace.record_command(command).map_err(RunError::from)
    }

    fn trial_ended(&mut self, trial: u32, metrics: Option<&TrialMetrics>) -> Result<(), RunError> {
        if let Some(t) = self.telemetry.as_deref_mut() {
            t.trial_ended(trial);
        }
        self.trace.end_trial(metrics).map_err(RunError::from)
    }

    fn stop_requested(&mut self) -> Option<StopReason> {
        self.stop.requested()
    }
}

/// The caller's observer, stopped also by `stop`.
struct Stoppable<'a> {
    inner: &'a mut dyn Observer,
    stop: &'a Stop,
}

impl Observer for Stoppable<'_> {
    fn trial_started(&mut self, trial: u32) -> Result<(), RunError> {
        self.inner.trial_started(trial)
    }
    fn state(&mut self, trial: u32, step: u64, time: f64, sample: &Sample) -> Result<(), RunError> {
        self.inner.state(trial, step, time, sample)
    }
    fn final_state(&mut self, trial: u32, step: u64, time: f64, sample: &Sample) -> Result<(), RunError> {
        self.inner.final_state(trial, step, time, sample)
    }
    fn command(&mut self, trial: u32, step: u64, command: &[f64; 4]) -> Result<(), RunError> {
        self.inner.command(trial, step, command)
    }
    fn trial_ended(&mut self, trial: u32, metrics: Option<&TrialMetrics>) -> Result<(), RunError> {
        self.inner.trial_ended(trial, metrics)
    }
    fn stop_requested(&mut self) -> Option<StopReason> {
        self.stop.requested().or_else(|| self.inner.stop_requested())
    }
}

/// The plant as the controller node sees it: the far end of the transport, which tells the run.
pub struct RemotePlant<'t> {
    link: Link<'t>,
    opts: NodeOptions,
    trial: u32,
    expected: u64,
    rng: Option<(Chaos, XorShift)>,
    /// Stale messages of this run dropped (States already had, repeated Hellos).
    dropped: u64,
    /// The plant's last TrialEnd said no trial follows: it ends the run.
    plant_ends: bool,
    /// The end of the run was not confirmed within the timeout.
    unconfirmed: bool,
}

impl RemotePlant<'_> {
    fn fail(&mut self, e: RunError) -> RunError {
        let (trial, step) = (self.trial, self.expected);
        self.link.fail(trial, step, e)
    }

    /// The SilentAt fault: keep listening without answering until the plant gives up (or we
    /// time out ourselves), so the faulty node still ends on its own.
    fn play_dead(&mut self, step: u64) -> RunError {
        self.link.peer_knows = true;
        let deadline = Instant::now() + self.opts.timeout * 2;
        while Instant::now() < deadline {
            if let Err(e) = self.link.recv(self.trial, step, self.opts.timeout) {
                if e.exit != Exit::PeerSilent {
                    return protocol(format!("fault injected: stopped answering at step {step}; then: {}", e.message));
                }
            }
        }
        protocol(format!("fault injected: stopped answering at step {step}"))
    }

    /// Whether `m` is a copy of something the plant already told (it re-sends what we have not
    /// answered): its Hello and Plan, Reference chunks, earlier trials' messages.
    fn is_stale(&self, m: &Message) -> bool {
        match m {
            Message::Hello { role: Role::Plant, .. } | Message::Plan(_) | Message::Reference { .. } => true,
            Message::TrialStart { trial, .. } | Message::TrialEnd { trial, .. } => *trial < self.trial,
            Message::State { trial, step, .. } => *trial < self.trial || (*trial == self.trial && *step < self.expected),
            _ => false,
        }
    }

    /// The plan, after the handshake.
    fn plan(&mut self) -> Result<Plan, RunError> {
        loop {
            match self.link.recv(0, 0, self.opts.timeout)? {
                Message::Plan(plan) => return Ok(plan),
                Message::Hello { role: Role::Plant, .. } => self.dropped += 1,
                other => return Err(self.fail(protocol(format!("expected the plant's Plan, got {}", other.name())))),
            }
        }
    }

    /// The plan's reference, `rows` rows, chunk by chunk.
    fn reference(&mut self, step_ns: u64, rows: u64) -> Result<ReferenceTable, RunError> {
        let mut table = Vec::with_capacity(usize::try_from(rows).unwrap_or(0));
        while (table.len() as u64) < rows {
            let step = table.len() as u64;
            self.link.send(&Message::ReferenceRequest { step })?;
            loop {
                match self.link.recv(0, step, self.opts.timeout)? {
                    Message::Reference { step: j, rows: chunk } if j == step => {
                        table.extend(chunk);
                        break;
                    }
                    Message::Reference { step: j, .. } if j < step => self.dropped += 1,
                    m if self.is_stale(&m) => self.dropped += 1,
                    other => return Err(self.fail(protocol(format!("expected the Reference from step {step}, got {}", other.name())))),
                }
            }
        }
        table.truncate(usize::try_from(rows).unwrap_or(usize::MAX));
        ReferenceTable::from_rows(step_ns, table).ok_or_else(|| protocol("the plant's plan has no reference".into()))
    }
}

impl Plant for RemotePlant<'_> {
    /// Asks the plant for trial `trial` with the trim of `initial`; the plant's TrialStart says
    /// where it really starts.
    fn start_trial(&mut self, trial: u32, initial: &PlantOutputs) -> Result<PlantOutputs, RunError> {
        self.trial = trial;
        self.expected = 0;
        self.link.send(&Message::TrialRequest { trial, trim: Some(Trim::of(initial)) })?;
        loop {
            match self.link.recv(trial, 0, self.opts.timeout)? {
                Message::TrialStart { trial: k, initial } if k == trial => return Ok(initial),
                m if self.is_stale(&m) => self.dropped += 1,
                other => return Err(self.fail(protocol(format!("expected TrialStart {trial}, got {}", other.name())))),
            }
        }
    }

    fn outputs(&mut self, step: u64) -> Result<Sample, RunError> {
        let trial = self.trial;
        self.expected = step;
        loop {
            match self.link.recv(trial, step, self.opts.timeout)? {
                Message::State { trial: k, step: j, outputs, measured, .. } if k == trial && j == step => return Ok(Sample { truth: outputs, measured }),
                // The plant re-sends its TrialStart with State 0 while it waits.
                Message::TrialStart { trial: k, .. } if k == trial => self.dropped += 1,
                m if self.is_stale(&m) => self.dropped += 1,
                Message::State { trial: k, step: j, .. } => {
                    return Err(self.fail(protocol(format!(
                        "state for trial {k}, step {j} while waiting for trial {trial}, step {step}: States were lost (a free-running plant ran ahead of this controller: lower its --real-time) or the plant broke the protocol"
                    ))))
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
        let mut copies = 1;
        match self.opts.fault {
            Some(Fault::SilentAt(s)) if self.trial == 0 && step == s => return Err(self.play_dead(step)),
            Some(Fault::WrongStepAt(s)) if self.trial == 0 && step == s => reply_step = step + 1,
            Some(Fault::DuplicateAt(s)) if self.trial == 0 && step == s => copies = 2,
            Some(Fault::LoseAt(s)) if self.trial == 0 && step == s => {
                self.link.hold(Message::Command { trial: self.trial, step, rotor_speed: *command }.encode(self.link.nonce));
                return Ok(());
            }
            _ => {}
        }
        for _ in 0..copies {
            self.link.send(&Message::Command { trial: self.trial, step: reply_step, rotor_speed: *command })?;
        }
        Ok(())
    }

    /// The plant's judgement of the trial; whether another follows is the plant's to say.
    fn end_trial(&mut self, trial: u32) -> Result<bool, RunError> {
        let steps = self.expected;
        loop {
            match self.link.recv(trial, steps, self.opts.timeout)? {
                Message::TrialEnd { trial: k, judgement } if k == trial => {
                    self.plant_ends = !judgement.another;
                    return Ok(judgement.another);
                }
                Message::State { trial: k, step: j, .. } if k == trial && j <= steps => self.dropped += 1,
                Message::TrialStart { trial: k, .. } if k == trial => self.dropped += 1,
                m if self.is_stale(&m) => self.dropped += 1,
                other => return Err(self.fail(protocol(format!("expected TrialEnd {trial}, got {}", other.name())))),
            }
        }
    }

    /// The end of the run: the plant's Shutdown answered, when its plan is done; else ours (the
    /// controller stops early), confirmed by the plant's. A plant that never confirms ours (its
    /// answers lost, or it is gone after recording the run) is a warning, not a failure of the
    /// controller's run; an Error from the plant ends it as any Error does.
    fn finish(&mut self) -> Result<(), RunError> {
        let mut stale = 0;
        if self.plant_ends {
            loop {
                match self.link.recv(self.trial + 1, 0, self.opts.timeout)? {
                    Message::Shutdown => break,
                    m if self.is_stale(&m) || matches!(m, Message::TrialEnd { .. } | Message::State { .. }) => self.dropped += 1,
                    other => return Err(self.fail(protocol(format!("expected the plant's Shutdown, got {}", other.name())))),
                }
            }
            let lose = self.opts.fault == Some(Fault::LoseShutdown);
            self.link.answer_end(self.opts.timeout, lose, &mut stale);
        } else {
            let lose = self.opts.fault == Some(Fault::LoseShutdown);
            self.unconfirmed = !self.link.end_run(self.opts.timeout, lose, &mut stale)?;
        }
        self.dropped += stale;
        Ok(())
    }
}

/// The controller side's learning files: where to write the checkpoint after each trial, and
/// the verified checkpoint to resume from.
#[derive(Clone, Debug, Default)]
pub struct LearningFiles {
    pub checkpoint: Option<CheckpointFile>,
    pub resume: Option<Checkpoint>,
}

/// What the controller side did: the run's outcome and the foreign messages it dropped.
pub struct ControllerReport {
    pub outcome: RunOutcome,
    pub foreign: u64,
    /// Times the controller re-sent its last message on a quiet link.
    pub resent: u64,
    /// Stale messages of the run dropped.
    pub stale: u64,
    /// Why the end of a completed run is uncertain: the plant never confirmed the Shutdown.
    pub unconfirmed: Option<String>,
    /// The plant's name and version, from its Hello.
    pub plant: String,
}

impl ControllerReport {
    pub fn link(&self) -> LinkCounts {
        LinkCounts { stale: self.stale, foreign: self.foreign, resent: self.resent, peer: self.plant.clone() }
    }
}

/// The controller side: runs the scenario's learning over the transport; `observer` sees each
/// trial's metrics as it completes. Any failure is told to the peer.
pub fn drive_plant(setup: &Setup, t: &mut dyn Transport, opts: &NodeOptions, files: &LearningFiles, observer: &mut dyn Observer) -> ControllerReport {
    let failed = |e: RunError| ControllerReport {
        outcome: RunOutcome { failure: Some(e), ..RunOutcome::default() },
        foreign: 0,
        resent: 0,
        stale: 0,
        unconfirmed: None,
        plant: String::new(),
    };
    if let Some(from) = &files.resume {
        if from.scenario_digest != setup.scenario.digest() {
            return failed(RunError::new(Exit::Refused, "the checkpoint belongs to another scenario"));
        }
    }
    let timing = setup.timing();
    let terms = RunTerms { digest: setup.scenario.digest(), step_ns: timing.step_ns, steps: timing.steps };
    let link = match handshake(t, Role::Controller, terms, None, false, opts.timeout, &opts.stop) {
        Ok(link) => link,
        Err(e) => return failed(e),
    };
    let mut remote = RemotePlant {
        link,
        opts: opts.clone(),
        trial: 0,
        expected: 0,
        rng: opts.chaos.map(|c| (c, c.rng())),
        dropped: 0,
        plant_ends: false,
        unconfirmed: false,
    };
    let mut observer = Stoppable { inner: observer, stop: &opts.stop };
    // The plant tells the run: its plan and reference are what this controller flies (one
    // source of truth; for a scenario of the same digest they are the ones it would make).
    let told = (|| -> Result<_, RunError> {
        let plan = remote.plan()?;
        // One row per step and the final sample: a plan that says otherwise is not of this
        // scenario's timing (and its row count is never taken as a size to allocate).
        if plan.reference_rows != timing.steps + 1 {
            let e = protocol(format!("the plant's plan has {} reference rows for a trial of {} steps", plan.reference_rows, timing.steps));
            return Err(remote.fail(e));
        }
        let reference = remote.reference(timing.step_ns, plan.reference_rows)?;
        let mut controller = setup.controller();
        controller.follow(reference).map_err(|e| remote.fail(protocol(format!("the plant's reference: {e}"))))?;
        Ok((plan, controller))
    })();
    let (plan, mut controller) = match told {
        Ok(told) => told,
        Err(e) => {
            remote.link.tell(0, 0, &e);
            return ControllerReport { stale: remote.dropped, foreign: remote.link.foreign, resent: remote.link.resent, ..failed(e) };
        }
    };
    let mut learner = Learner::new(&mut controller, plan.trials, (plan.epsilon > 0.0).then_some(plan.epsilon));
    learner.checkpoint = files.checkpoint.clone();
    let resumed = match &files.resume {
        Some(from) => learner.resume(from).map(|()| from.trials),
        None => Ok(0),
    };
    let ready = resumed.and_then(|trials| {
        if trials == plan.first_trial {
            Ok(())
        } else {
            Err(RunError::new(Exit::Refused, format!("the plant's run starts at trial {}, this controller's learning at trial {trials}", plan.first_trial)))
        }
    });
    if let Err(e) = ready {
        remote.link.tell(0, 0, &e);
        return failed(e);
    }
    let reference = learner.controller.reference.clone();
    let outcome = quadhil_sim::run(&mut remote, &mut learner, timing, Some(&reference), &mut observer);
    if let Some(e) = &outcome.failure {
        let (trial, step) = (remote.trial, remote.expected);
        remote.link.tell(trial, step, e);
    }
    let unconfirmed = remote.unconfirmed.then(|| {
        format!(
            "the plant did not confirm the end of the run within {} ms: its own exit and files say whether it recorded the last trial",
            opts.timeout.as_millis()
        )
    });
    ControllerReport {
        outcome,
        foreign: remote.link.foreign,
        resent: remote.link.resent,
        stale: remote.dropped,
        unconfirmed,
        plant: remote.link.peer_name.clone(),
    }
}
