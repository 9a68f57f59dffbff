//! The deterministic lockstep, one function per side. The plant publishes state k, waits for
//! command k of the same trial, applies it and steps; nothing depends on arrival timing. Every
//! message carries trial and step; duplicates and stale messages are dropped (and counted), a
//! message from the future is a protocol error, and a peer silent past the timeout ends the run
//! with an error naming the peer, trial and step.

use crate::fmu_host::FmuPlant;
use crate::protocol::{Message, Role};
use crate::trace::TraceWriter;
use crate::transport::Transport;
use quadhil_controller::learning::TrialMetrics;
use quadhil_controller::Measurement;
use quadhil_scenario::Setup;
use std::time::Duration;

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeError {
    /// Process exit code: 3 peer silent or gone, 4 protocol violation, 5 scenario mismatch,
    /// 1 anything else (FMU, files).
    pub code: u8,
    pub message: String,
}

impl NodeError {
    fn silent(peer: &str, trial: u32, step: u64, timeout: Duration) -> NodeError {
        NodeError { code: 3, message: format!("{peer} silent for {} ms at trial {trial}, step {step}", timeout.as_millis()) }
    }

    fn protocol(message: String) -> NodeError {
        NodeError { code: 4, message }
    }

    pub fn other(message: String) -> NodeError {
        NodeError { code: 1, message }
    }
}

impl std::fmt::Display for NodeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

/// Timing perturbation for the determinism tests: a seeded random sleep before each reply
/// (controller) or each step (plant). It changes when things happen, never what.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Chaos {
    pub seed: u64,
    pub max_us: u64,
}

impl Chaos {
    fn sleep(&self, state: &mut u64) {
        // xorshift64*: a tiny deterministic generator, seeded per node.
        *state ^= *state >> 12;
        *state ^= *state << 25;
        *state ^= *state >> 27;
        let r = state.wrapping_mul(0x2545_f491_4f6c_dd1d);
        let us = if self.max_us == 0 { 0 } else { r % (self.max_us + 1) };
        std::thread::sleep(Duration::from_micros(us));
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
fn send(t: &mut dyn Transport, m: &Message) -> Result<(), NodeError> {
    let (trial, step) = match m {
        Message::State { trial, step, .. } | Message::Command { trial, step, .. } => (*trial, *step),
        Message::TrialStart { trial, .. } | Message::TrialEnd { trial } => (*trial, 0),
        _ => (0, 0),
    };
    t.send(&m.encode()).map_err(|e| NodeError {
        code: 3,
        message: format!("peer gone: cannot send {} at trial {trial}, step {step} over {}: {e}", m.name(), t.name()),
    })
}

/// How long a node that reports an error keeps its endpoint open: shared-memory samples of a
/// publisher that is gone cannot be read, so leaving at once would lose the reason.
const ERROR_GRACE: Duration = Duration::from_millis(300);

/// Tells the peer why we stop (best effort: it may be gone) and returns the error.
fn abort(t: &mut dyn Transport, trial: u32, step: u64, e: NodeError) -> NodeError {
    if t.send(&Message::Error { trial, step, reason: e.message.clone() }.encode()).is_ok() {
        std::thread::sleep(ERROR_GRACE);
    }
    e
}

fn receive(t: &mut dyn Transport, peer: &str, trial: u32, step: u64, timeout: Duration) -> Result<Message, NodeError> {
    match t.recv(timeout) {
        Ok(Some(bytes)) => Message::decode(&bytes).map_err(|e| NodeError::protocol(format!("malformed message from the {peer}: {e}"))),
        Ok(None) => Err(NodeError::silent(peer, trial, step, timeout)),
        Err(e) => Err(NodeError::other(format!("receiving from the {peer} over {}: {e}", t.name()))),
    }
}

fn handshake(t: &mut dyn Transport, me: Role, digest: [u8; 32], timeout: Duration) -> Result<(), NodeError> {
    let peer = if me == Role::Plant { "controller" } else { "plant" };
    t.wait_for_peer(timeout).map_err(|e| NodeError { code: 3, message: format!("the {peer} did not appear over {}: {e}", t.name()) })?;
    let hello = Message::Hello { role: me, digest };
    if me == Role::Controller {
        send(t, &hello)?;
    }
    match receive(t, peer, 0, 0, timeout)? {
        Message::Hello { role, digest: theirs } if role != me => {
            if theirs != digest {
                let e = NodeError { code: 5, message: format!("the {peer} runs a different scenario (digest {} vs ours {})", hex(&theirs), hex(&digest)) };
                return Err(abort(t, 0, 0, e));
            }
        }
        Message::Error { reason, .. } => return Err(NodeError { code: 5, message: format!("the {peer} refused: {reason}") }),
        other => return Err(abort(t, 0, 0, NodeError::protocol(format!("expected Hello from the {peer}, got {}", other.name())))),
    }
    if me == Role::Plant {
        send(t, &hello)?;
    }
    Ok(())
}

fn hex(d: &[u8]) -> String {
    d.iter().take(6).map(|b| format!("{b:02x}")).collect()
}

fn time_of(step: u64, step_ns: u64) -> (u64, f64) {
    let ns = step * step_ns;
    (ns, ns as f64 * 1e-9)
}

/// The plant side. Returns when the controller says Shutdown.
pub fn run_plant(setup: &Setup, fmu: &mut FmuPlant, t: &mut dyn Transport, trace: &mut TraceWriter, opts: &NodeOptions) -> Result<PlantReport, NodeError> {
    handshake(t, Role::Plant, setup.scenario.digest(), opts.timeout)?;
    let wind = setup.scenario.disturbance.wind();
    let steps = setup.steps as u64;
    let h = setup.step_ns as f64 * 1e-9;
    let mut report = PlantReport { trials: 0, samples: 0, digest: String::new(), dropped: 0 };
    let mut rng = opts.chaos.map_or(0, |c| c.seed | 1);
    let mut next_trial = 0u32;
    loop {
        let initial = match receive(t, "controller", next_trial, 0, opts.timeout)? {
            Message::TrialStart { trial, initial } if trial == next_trial => initial,
            Message::Shutdown => break,
            Message::Error { reason, trial, step } => return Err(NodeError::other(format!("the controller failed at trial {trial}, step {step}: {reason}"))),
            Message::TrialEnd { trial } | Message::TrialStart { trial, .. } | Message::Command { trial, .. } if trial < next_trial => {
                report.dropped += 1;
                continue;
            }
            other => return Err(abort(t, next_trial, 0, NodeError::protocol(format!("expected TrialStart {next_trial}, got {}", other.name())))),
        };
        let trial = next_trial;
        fmu.start_trial(&initial).map_err(|e| abort(t, trial, 0, NodeError::other(e)))?;
        for step in 0..=steps {
            let (ns, time) = time_of(step, setup.step_ns);
            let outputs = fmu.outputs().map_err(|e| abort(t, trial, step, NodeError::other(e)))?;
            send(t, &Message::State { trial, step, time_ns: ns, outputs })?;
            if step == steps {
                break;
            }
            // While the controller computes.
            trace.record_state(trial, step, time, &outputs).map_err(NodeError::other)?;
            let force = wind.force(time);
            let command = loop {
                match receive(t, "controller", trial, step, opts.timeout)? {
                    Message::Command { trial: k, step: j, rotor_speed } if k == trial && j == step => break rotor_speed,
                    Message::Command { trial: k, step: j, .. } if k < trial || (k == trial && j < step) => report.dropped += 1,
                    Message::Command { trial: k, step: j, .. } => {
                        let e = NodeError::protocol(format!("command for trial {k}, step {j} while waiting for trial {trial}, step {step}"));
                        return Err(abort(t, trial, step, e));
                    }
                    Message::Error { reason, .. } => return Err(NodeError::other(format!("the controller failed at trial {trial}, step {step}: {reason}"))),
                    other => return Err(abort(t, trial, step, NodeError::protocol(format!("expected Command {step} of trial {trial}, got {}", other.name())))),
                }
            };
            trace.record_command(&command).map_err(NodeError::other)?;
            if let Some(c) = opts.chaos {
                c.sleep(&mut rng);
            }
            fmu.step(time, h, &command, &force).map_err(|e| abort(t, trial, step, NodeError::other(e)))?;
        }
        trace.flush().map_err(NodeError::other)?;
        match receive(t, "controller", trial, steps, opts.timeout)? {
            Message::TrialEnd { trial: k } if k == trial => {}
            Message::Error { reason, .. } => return Err(NodeError::other(format!("the controller failed at the end of trial {trial}: {reason}"))),
            other => return Err(abort(t, trial, steps, NodeError::protocol(format!("expected TrialEnd {trial}, got {}", other.name())))),
        }
        report.trials += 1;
        next_trial += 1;
    }
    report.samples = trace.samples;
    report.digest = trace.digest.hex();
    Ok(report)
}

/// The SilentAt fault: keep listening without answering until the plant gives up (or we time
/// out ourselves), so the faulty node still ends on its own.
fn play_dead(t: &mut dyn Transport, timeout: Duration, step: u64) -> NodeError {
    let deadline = std::time::Instant::now() + timeout * 2;
    while std::time::Instant::now() < deadline {
        if let Ok(Some(bytes)) = t.recv(timeout) {
            if let Ok(Message::Error { reason, .. }) = Message::decode(&bytes) {
                return NodeError { code: 4, message: format!("fault injected: stopped answering at step {step}; the plant reported: {reason}") };
            }
        }
    }
    NodeError { code: 4, message: format!("fault injected: stopped answering at step {step}") }
}

/// The controller side: runs the scenario's iterations (or stops at epsilon) and returns the
/// metrics of each trial; `on_trial` sees each as it completes.
pub fn run_controller(setup: &Setup, t: &mut dyn Transport, opts: &NodeOptions, mut on_trial: impl FnMut(&TrialMetrics)) -> Result<Vec<TrialMetrics>, NodeError> {
    handshake(t, Role::Controller, setup.scenario.digest(), opts.timeout)?;
    let mut controller = setup.controller();
    let steps = setup.steps as u64;
    let mut rng = opts.chaos.map_or(0, |c| c.seed | 1);
    let mut all = Vec::new();
    for trial in 0..setup.scenario.learning.iterations {
        let initial = controller.initial_state();
        controller.begin_trial(&initial);
        send(t, &Message::TrialStart { trial, initial: initial.to_array() })?;
        let mut expected = 0u64;
        let metrics = loop {
            let (step, outputs) = match receive(t, "plant", trial, expected, opts.timeout)? {
                Message::State { trial: k, step, outputs, .. } if k == trial && step == expected => (step, outputs),
                Message::State { trial: k, step, .. } if k < trial || (k == trial && step < expected) => continue,
                Message::State { trial: k, step, .. } => {
                    let e = NodeError::protocol(format!("state for trial {k}, step {step} while waiting for trial {trial}, step {expected}"));
                    return Err(abort(t, trial, expected, e));
                }
                Message::Error { reason, .. } => return Err(NodeError::other(format!("the plant failed at trial {trial}, step {expected}: {reason}"))),
                other => return Err(abort(t, trial, expected, NodeError::protocol(format!("expected State {expected} of trial {trial}, got {}", other.name())))),
            };
            let m = Measurement::from_array(&outputs);
            if step == steps {
                break controller.end_trial(&m);
            }
            let out = controller.step(step as usize, &m);
            if let Some(c) = opts.chaos {
                c.sleep(&mut rng);
            }
            let mut reply_step = step;
            match opts.fault {
                Some(Fault::SilentAt(s)) if trial == 0 && step == s => return Err(play_dead(t, opts.timeout, step)),
                Some(Fault::WrongStepAt(s)) if trial == 0 && step == s => reply_step = step + 1,
                _ => {}
            }
            send(t, &Message::Command { trial, step: reply_step, rotor_speed: out.rotor_speed_command })?;
            expected += 1;
        };
        send(t, &Message::TrialEnd { trial })?;
        on_trial(&metrics);
        let done = setup.scenario.learning.epsilon.is_some_and(|eps| metrics.max_position_error() <= eps);
        all.push(metrics);
        if done {
            break;
        }
    }
    send(t, &Message::Shutdown)?;
    Ok(all)
}
