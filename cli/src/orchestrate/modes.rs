//! The three ways a run flies once it is planned and its directory locked: the dynamics in this
//! process (`direct`), the FMU in a thread (`in-process`), or plant and controller nodes as two
//! processes (`iceoryx2`, `zenoh`). Each writes the same files and gives the same digest; what
//! comes back is read from verified files (the digest chain, the checkpoint), never trusted.

use super::{Progress, Show, Start, CHAIN, DEADLINES, LEARNING};
use crate::error::CliError;
use crate::rundir::{IterationsFile, LinkSummary, RunRecord, TraceFile};
use quadhil_bridge::args::{ControllerKind, EXTERNAL_WAIT};
use quadhil_bridge::fmu_host::packaged_fmu;
use quadhil_bridge::lock::NODES_LOCK_FILE;
use quadhil_bridge::lockstep::{LearningFiles, NodeOptions};
use quadhil_bridge::pacing::DeadlineReport;
use quadhil_bridge::supervise::{run_processes, NodePrograms, Nodes};
use quadhil_controller::learning::{self, TrialMetrics};
use quadhil_scenario::{Setup, TransportKind, ZenohMode};
use quadhil_sim::checkpoint::{Checkpoint, CheckpointFile};
use quadhil_sim::trace::{hex, ChainLog, Line, Lines, TraceWriter, MEASURED_SUFFIX};
use quadhil_sim::{Exit, FileError, Learner, Observer, RunError, Sample, Stop, StopReason};
use quadrotor::outputs::{PlantOutputs, COMMAND_COLUMNS};
use std::path::Path;
use std::time::Duration;

/// What a run did this time (a resumed run's earlier trials are the caller's).
pub struct Outcome {
    pub metrics: Vec<TrialMetrics>,
    /// The trace digest after the last trial flown (meaningful only for a complete run).
    pub digest: String,
    pub failure: Option<RunError>,
    pub deadlines: Option<DeadlineReport>,
    pub link: Option<LinkSummary>,
    /// Where the run first reached the singularity (runs whose runner is in this process).
    pub singularity: Option<quadhil_sim::Singularity>,
}

/// Flies `setup` into `dir` from `start`, in its mode.
pub fn fly(setup: &Setup, dir: &Path, show: Show, record: &RunRecord, session: &str, stop: &Stop, start: &Start) -> Result<Outcome, CliError> {
    let progress = Progress::new(show, setup.scenario.learning.iterations, start.trials);
    let outcome = match setup.scenario.transport.kind {
        _ if record.controller == ControllerKind::Ros2 => ros2(setup, dir, &progress, stop, start, record, session, show.no_traces),
        TransportKind::Direct => direct(setup, dir, &progress, stop, start, show.no_traces),
        TransportKind::InProcess => in_process(setup, dir, &progress, stop, start, record, show.no_traces),
        TransportKind::Iceoryx2 | TransportKind::Zenoh => across_processes(setup, record, session, dir, &progress, stop, start, show.no_traces),
    };
    progress.finish();
    outcome
}

fn file_err(e: impl Into<CliError>) -> CliError {
    e.into()
}

/// The learning files of a run in `dir`, resuming from `start`.
fn learning_files(setup: &Setup, dir: &Path, start: &Start) -> LearningFiles {
    LearningFiles { checkpoint: Some(CheckpointFile { path: dir.join(LEARNING), scenario_digest: setup.scenario.digest() }), resume: start.checkpoint.clone() }
}

/// The plant's trace of a run in `dir`: the digest (continued from `start`) with its chain
/// logged after each trial, and the combined CSV at `csv` if given.
fn plant_trace(setup: &Setup, dir: &Path, csv: Option<&Path>, start: &Start) -> Result<TraceWriter, CliError> {
    let mut trace = TraceWriter::resume(csv, setup.scenario.output.decimation, start.trials, start.chain()).map_err(file_err)?;
    trace.log_chain(ChainLog::continuing(&dir.join(CHAIN), start.entry.as_ref()));
    Ok(trace)
}

/// The controller's side of a run in this process: iterations.csv, progress, the stop.
struct Iterations<'a> {
    file: IterationsFile,
    progress: &'a Progress,
    stop: &'a Stop,
    last: Option<f64>,
}

impl Observer for Iterations<'_> {
    fn state(&mut self, _trial: u32, step: u64, time: f64, _sample: &Sample) -> Result<(), RunError> {
        if step.is_multiple_of(2000) {
            self.progress.tick(time, self.last);
        }
        Ok(())
    }

    fn trial_ended(&mut self, _trial: u32, metrics: Option<&TrialMetrics>) -> Result<(), RunError> {
        if let Some(m) = metrics {
            self.file.add(m)?;
            self.progress.iteration(m);
            self.last = Some(m.max_position_error());
        }
        Ok(())
    }

    fn stop_requested(&mut self) -> Option<StopReason> {
        self.stop.requested()
    }
}

fn iterations<'a>(dir: &Path, progress: &'a Progress, stop: &'a Stop) -> Result<Iterations<'a>, CliError> {
    Ok(Iterations { file: IterationsFile::append(dir).map_err(file_err)?, progress, stop, last: None })
}

/// The plant's side of a direct run: the digest of every sample and the per-iteration traces.
/// A run with a core to spare hands them to a writer thread ([`TraceThread`]), which hashes and
/// formats them on the second core while the first flies. A run without one (a sweep's runs
/// share the cores, or the process has one, [`learning::spare_core`]) that writes no trace files
/// hashes each sample on its own thread: the hand-over (a copy of each sample into a batch) costs
/// about what the hash does, so the thread would only take a share of a core the other runs
/// need. One digest either way.
enum Traces {
    Inline(TraceWriter),
    Thread(TraceThread),
}

impl Traces {
    /// `digest` hashes every step, and unless `files` is false every `decimation`th step goes to
    /// traces/iteration-NNN.csv.
    fn start(setup: &Setup, dir: &Path, digest: TraceWriter, files: bool) -> Traces {
        if files || learning::spare_core() {
            Traces::Thread(TraceThread::start(setup, dir, digest, files))
        } else {
            Traces::Inline(digest)
        }
    }

    /// Waits for what is still being written and returns the digest.
    fn finish(self) -> Result<TraceWriter, RunError> {
        match self {
            Traces::Inline(digest) => Ok(digest),
            Traces::Thread(mut thread) => thread.finish(),
        }
    }
}

impl Observer for Traces {
    fn trial_started(&mut self, trial: u32) -> Result<(), RunError> {
        match self {
            Traces::Inline(_) => Ok(()),
            Traces::Thread(thread) => thread.trial_started(trial),
        }
    }

    fn state(&mut self, trial: u32, step: u64, time: f64, sample: &Sample) -> Result<(), RunError> {
        match self {
            Traces::Thread(thread) => thread.state(trial, step, time, sample),
            Traces::Inline(d) => Ok(d.record_state(trial, step, time, sample)?),
        }
    }

    fn command(&mut self, trial: u32, step: u64, command: &[f64; 4]) -> Result<(), RunError> {
        match self {
            Traces::Thread(thread) => thread.command(trial, step, command),
            Traces::Inline(d) => Ok(d.record_command(command)?),
        }
    }

    fn final_state(&mut self, trial: u32, step: u64, time: f64, sample: &Sample) -> Result<(), RunError> {
        match self {
            Traces::Thread(thread) => thread.final_state(trial, step, time, sample),
            Traces::Inline(d) => Ok(d.record_final(trial, step, time, sample)?),
        }
    }

    fn trial_ended(&mut self, trial: u32, metrics: Option<&TrialMetrics>) -> Result<(), RunError> {
        match self {
            Traces::Thread(thread) => thread.trial_ended(trial, metrics),
            Traces::Inline(d) => Ok(d.end_trial_with(&[0; 32], metrics)?),
        }
    }
}

/// The trace files' writer thread: the simulation's thread only copies each step into a batch;
/// the writer hashes the samples (in order: the digest is the same as in one thread) and formats
/// the CSV files, so the output runs on the second core while the first flies. At a trial's end
/// the runner waits until the writer has closed the trial's file and chain entry (the
/// checkpoint comes after them).
struct TraceThread {
    /// Steps not yet handed to the writer.
    batch: Vec<TraceRow>,
    pending: Option<(u32, u64, f64, Sample)>,
    to_writer: Option<std::sync::mpsc::SyncSender<TraceEvent>>,
    closed: std::sync::mpsc::Receiver<()>,
    writer: Option<std::thread::JoinHandle<Result<TraceWriter, FileError>>>,
}

/// One step as the trace records it.
struct TraceRow {
    trial: u32,
    step: u64,
    time: f64,
    sample: Sample,
    /// None for a trial's final sample (after its last step).
    command: Option<[f64; 4]>,
}

enum TraceEvent {
    TrialStarted(u32),
    Rows(Vec<TraceRow>),
    TrialEnded(Option<TrialMetrics>),
}

/// Steps per batch: about 1 MB, a few hand-overs per trial.
const TRACE_BATCH: usize = 4096;

impl TraceThread {
    /// Starts the writer: `digest` hashes every step, and unless `files` is false every
    /// `decimation`th step goes to traces/iteration-NNN.csv.
    fn start(setup: &Setup, dir: &Path, mut digest: TraceWriter, files: bool) -> TraceThread {
        let (tx, rx) = std::sync::mpsc::sync_channel::<TraceEvent>(4);
        let (closed_tx, closed) = std::sync::mpsc::sync_channel::<()>(1);
        let (dir, trajectory, decimation) = (dir.to_path_buf(), setup.trajectory.clone(), u64::from(setup.scenario.output.decimation));
        let writer = std::thread::spawn(move || -> Result<TraceWriter, FileError> {
            let mut file: Option<TraceFile> = None;
            for event in rx {
                match event {
                    TraceEvent::TrialStarted(trial) => {
                        if files {
                            file = Some(TraceFile::create(&dir, trial, &trajectory)?);
                        }
                    }
                    TraceEvent::Rows(rows) => {
                        for r in rows {
                            match &r.command {
                                Some(command) => {
                                    digest.record_state(r.trial, r.step, r.time, &r.sample)?;
                                    digest.record_command(command)?;
                                }
                                None => digest.record_final(r.trial, r.step, r.time, &r.sample)?,
                            }
                            // Every n-th sample, and the final one.
                            if let Some(f) = file.as_mut().filter(|_| r.command.is_none() || r.step.is_multiple_of(decimation)) {
                                f.row(r.time, &r.sample, &r.command.unwrap_or([f64::NAN; 4]))?;
                            }
                        }
                    }
                    TraceEvent::TrialEnded(metrics) => {
                        // The file is on its way to disk before the chain entry that names its rows.
                        let rows = match file.take() {
                            Some(f) => f.finish()?,
                            None => [0; 32],
                        };
                        digest.end_trial_with(&rows, metrics.as_ref())?;
                        let _ = closed_tx.send(());
                    }
                }
            }
            // A trial cut short (interrupted, failed) keeps its file as far as it went.
            if let Some(f) = file.take() {
                f.finish()?;
            }
            Ok(digest)
        });
        TraceThread { batch: Vec::with_capacity(TRACE_BATCH), pending: None, to_writer: Some(tx), closed, writer: Some(writer) }
    }

    fn send(&mut self, event: TraceEvent) -> Result<(), RunError> {
        let sent = self.to_writer.as_ref().is_some_and(|tx| tx.send(event).is_ok());
        if sent {
            return Ok(());
        }
        // The writer stopped: its error says why.
        Err(self.join().err().unwrap_or_else(|| RunError::other("the trace writer stopped")))
    }

    fn flush(&mut self) -> Result<(), RunError> {
        if self.batch.is_empty() {
            return Ok(());
        }
        let rows = std::mem::replace(&mut self.batch, Vec::with_capacity(TRACE_BATCH));
        self.send(TraceEvent::Rows(rows))
    }

    /// Hands over what is left, waits for the writer, and returns the digest.
    fn finish(&mut self) -> Result<TraceWriter, RunError> {
        self.flush()?;
        self.join()
    }

    fn join(&mut self) -> Result<TraceWriter, RunError> {
        self.to_writer = None;
        match self.writer.take().map(std::thread::JoinHandle::join) {
            Some(Ok(result)) => result.map_err(RunError::from),
            Some(Err(_)) => Err(RunError::other("the trace writer panicked")),
            None => Err(RunError::other("the trace writer already stopped")),
        }
    }
}

impl Observer for TraceThread {
    fn trial_started(&mut self, trial: u32) -> Result<(), RunError> {
        self.flush()?;
        self.send(TraceEvent::TrialStarted(trial))
    }

    fn state(&mut self, trial: u32, step: u64, time: f64, sample: &Sample) -> Result<(), RunError> {
        self.pending = Some((trial, step, time, *sample));
        Ok(())
    }

    fn command(&mut self, _trial: u32, _step: u64, command: &[f64; 4]) -> Result<(), RunError> {
        if let Some((trial, step, time, sample)) = self.pending.take() {
            self.batch.push(TraceRow { trial, step, time, sample, command: Some(*command) });
            if self.batch.len() >= TRACE_BATCH {
                self.flush()?;
            }
        }
        Ok(())
    }

    fn final_state(&mut self, trial: u32, step: u64, time: f64, sample: &Sample) -> Result<(), RunError> {
        self.batch.push(TraceRow { trial, step, time, sample: *sample, command: None });
        Ok(())
    }

    fn trial_ended(&mut self, _trial: u32, metrics: Option<&TrialMetrics>) -> Result<(), RunError> {
        self.flush()?;
        self.send(TraceEvent::TrialEnded(metrics.cloned()))?;
        if self.closed.recv().is_err() {
            return Err(self.join().err().unwrap_or_else(|| RunError::other("the trace writer stopped")));
        }
        Ok(())
    }
}

/// Both observers of a run whose plant and controller share this thread.
struct Both<'a, 'b>(&'a mut Traces, &'a mut Iterations<'b>);

impl Observer for Both<'_, '_> {
    fn trial_started(&mut self, trial: u32) -> Result<(), RunError> {
        self.0.trial_started(trial)?;
        self.1.trial_started(trial)
    }
    fn state(&mut self, trial: u32, step: u64, time: f64, sample: &Sample) -> Result<(), RunError> {
        self.0.state(trial, step, time, sample)?;
        self.1.state(trial, step, time, sample)
    }
    fn final_state(&mut self, trial: u32, step: u64, time: f64, sample: &Sample) -> Result<(), RunError> {
        self.0.final_state(trial, step, time, sample)?;
        self.1.final_state(trial, step, time, sample)
    }
    fn command(&mut self, trial: u32, step: u64, command: &[f64; 4]) -> Result<(), RunError> {
        self.0.command(trial, step, command)?;
        self.1.command(trial, step, command)
    }
    fn trial_ended(&mut self, trial: u32, metrics: Option<&TrialMetrics>) -> Result<(), RunError> {
        self.0.trial_ended(trial, metrics)?;
        self.1.trial_ended(trial, metrics)
    }
    fn stop_requested(&mut self) -> Option<StopReason> {
        self.1.stop_requested()
    }
}

/// Mode direct: the dynamics in this thread, no FMI.
fn direct(setup: &Setup, dir: &Path, progress: &Progress, stop: &Stop, start: &Start, no_traces: bool) -> Result<Outcome, CliError> {
    let mut traces = Traces::start(setup, dir, plant_trace(setup, dir, None, start)?, !no_traces);
    let mut iters = iterations(dir, progress, stop)?;
    let mut controller = setup.controller();
    let files = learning_files(setup, dir, start);
    let l = &setup.scenario.learning;
    let mut learner = Learner::new(&mut controller, l.iterations, l.epsilon);
    learner.checkpoint = files.checkpoint.clone();
    if let Some(c) = &files.resume {
        learner.resume(c)?;
    }
    let mut outcome = quadhil_sim::run(&mut setup.direct_plant(), &mut learner, setup.timing(), Some(&setup.reference), &mut Both(&mut traces, &mut iters));
    // An interrupted or failed trial's trace stays on disk as far as it went.
    let digest = match traces.finish() {
        Ok(writer) => writer.digest.hex(),
        Err(e) => {
            outcome.failure.get_or_insert(e);
            String::new()
        }
    };
    Ok(Outcome { metrics: outcome.metrics, digest, failure: outcome.failure, deadlines: None, link: None, singularity: outcome.singularity })
}

/// A ROS 2 controller (docs/ROS2.md): the dynamics in this thread and the files as in a direct
/// run, the controller a ROS 2 node on DDS that answers each step in lockstep.
#[allow(clippy::too_many_arguments)]
fn ros2(
    setup: &Setup,
    dir: &Path,
    progress: &Progress,
    stop: &Stop,
    start: &Start,
    record: &RunRecord,
    session: &str,
    no_traces: bool,
) -> Result<Outcome, CliError> {
    use quadhil_ros2::flight::{self, FlightOptions};
    let options = FlightOptions {
        domain_id: flight::domain_id(None)?,
        namespace: "/".into(),
        first_contact: EXTERNAL_WAIT,
        pacing: record.pacing.pacing_for(setup.step_ns)?,
        stop: stop.clone(),
    };
    eprintln!(
        "quadhil: the plant waits up to {} s for a ROS 2 controller on domain {} (ROS_DOMAIN_ID), topics /odom, /clock, /reference/* out, /rotor_speed_command in (docs/ROS2.md)",
        EXTERNAL_WAIT.as_secs(),
        options.domain_id
    );
    let mut telemetry = record.telemetry_listen.as_deref().map(|endpoint| flight::telemetry(setup, endpoint, session)).transpose()?;
    let mut traces = Traces::start(setup, dir, plant_trace(setup, dir, None, start)?, !no_traces);
    let mut iters = iterations(dir, progress, stop)?;
    let flown = flight::fly(setup, &options, None, telemetry.as_mut(), &mut Both(&mut traces, &mut iters));
    let finished = traces.finish();
    let mut flight = flown?;
    let digest = match finished {
        Ok(writer) => writer.digest.hex(),
        Err(e) => {
            flight.outcome.failure.get_or_insert(e);
            String::new()
        }
    };
    for line in flight.describe() {
        eprintln!("quadhil: ROS 2: {line}");
    }
    flight.announce(flight.outcome.failure.as_ref().map_or(Ok(digest.as_str()), Err), setup.steps as u64);
    if let Some(d) = &flight.deadlines {
        write_deadlines(dir, d)?;
    }
    let failure = flight.outcome.failure.take();
    Ok(Outcome {
        metrics: flight.judged.take().into_iter().collect(),
        digest,
        failure,
        deadlines: flight.deadlines.take(),
        link: None,
        singularity: flight.outcome.singularity,
    })
}

/// Mode in-process: the FMU in a plant thread, the controller here, the lockstep over channels.
fn in_process(setup: &Setup, dir: &Path, progress: &Progress, stop: &Stop, start: &Start, record: &RunRecord, no_traces: bool) -> Result<Outcome, CliError> {
    quadhil_bridge::log_sink::install("quadhil");
    let fmu = packaged_fmu(dir).map_err(file_err)?;
    let opts = NodeOptions { timeout: Duration::from_millis(setup.scenario.transport.timeout_ms), stop: stop.clone(), ..NodeOptions::default() };
    let plant_opts = NodeOptions { pacing: record.pacing.pacing_for(setup.step_ns)?, ..opts.clone() };
    let mut iters = iterations(dir, progress, stop)?;
    let csv = dir.join("trace.csv");
    let mut trace = plant_trace(setup, dir, (!no_traces).then_some(csv.as_path()), start)?;
    if plant_opts.pacing.is_some_and(|p| p.policy == quadhil_bridge::pacing::Policy::FreeRun) {
        trace = trace.with_command_steps();
    }
    let outcome = quadhil_bridge::in_process::run(setup, &fmu, trace, &plant_opts, &opts, &learning_files(setup, dir, start), &mut iters);
    split_trace(setup, dir, start.trials)?;
    let link = Some(LinkSummary { plant: Some(outcome.plant.link()), controller: Some(outcome.controller.link()) });
    let controller = outcome.controller.outcome;
    let failure = first_cause(controller.failure, outcome.plant.failure);
    let deadlines = outcome.plant.deadlines;
    if let Some(d) = &deadlines {
        write_deadlines(dir, d)?;
    }
    Ok(Outcome { metrics: controller.metrics, digest: outcome.plant.digest, failure, deadlines, link, singularity: controller.singularity })
}

/// Plant node and controller node as two processes; their files become the run directory's.
#[allow(clippy::too_many_arguments)]
fn across_processes(
    setup: &Setup,
    record: &RunRecord,
    session: &str,
    dir: &Path,
    progress: &Progress,
    stop: &Stop,
    start: &Start,
    no_traces: bool,
) -> Result<Outcome, CliError> {
    let path = |f: &str| dir.join(f).display().to_string();
    let external = record.controller == ControllerKind::External;
    let fmu = packaged_fmu(dir).map_err(file_err)?;
    let mut plant_extra = vec!["--chain-log".to_string(), path(CHAIN), "--deadlines".into(), path(DEADLINES), "--link-report".into(), path("plant-link.json")];
    plant_extra.extend(["--run-lock".into(), path(NODES_LOCK_FILE)]);
    plant_extra.extend(record.pacing.to_args());
    if let Some(endpoint) = &record.telemetry_listen {
        plant_extra.extend(["--telemetry-listen".into(), endpoint.clone()]);
    }
    if external {
        // The plant judges the trials itself: the controller is not ours to ask.
        plant_extra.extend(["--any-controller".into(), "--metrics".into(), path("metrics.csv")]);
        plant_extra.extend(["--wait-ms".into(), EXTERNAL_WAIT.as_millis().to_string()]);
        let t = &setup.scenario.transport;
        let at = match (t.kind, t.zenoh.mode) {
            (TransportKind::Zenoh, ZenohMode::Peer) => format!("zenoh, the plant listening on {}", t.zenoh.endpoint),
            (TransportKind::Zenoh, ZenohMode::Client) => format!("zenoh via the router {}", t.zenoh.router),
            _ => "iceoryx2".into(),
        };
        let after = if start.trials > 0 { format!(", from trial {}", start.trials) } else { String::new() };
        eprintln!("quadhil: the plant waits up to {} s for a controller on session {session:?} over {at}{after} (docs/PROTOCOL.md)", EXTERNAL_WAIT.as_secs());
    }
    let mut controller_extra = vec!["--checkpoint".to_string(), path(LEARNING), "--link-report".into(), path("controller-link.json")];
    controller_extra.extend(["--run-lock".into(), path(NODES_LOCK_FILE)]);
    // Through a lab: each node its own vehicle's identity (the router lets it use only that
    // vehicle's keys; a fleet's sessions end in /vK, a single run is vehicle 0).
    if let Some(lab) = &setup.scenario.transport.zenoh.lab {
        let k = quadhil_bridge::lab::vehicle_of(session).unwrap_or(0);
        let bundle = |role: &str| quadhil_bridge::args::lab_bundle(lab, &format!("{role}-v{k}")).display().to_string();
        plant_extra.extend(["--bundle".into(), bundle("plant")]);
        controller_extra.extend(["--bundle".into(), bundle("controller")]);
    }
    if start.trials > 0 {
        plant_extra.extend(["--resume-trials".into(), start.trials.to_string()]);
        controller_extra.extend(["--resume".into(), path(LEARNING)]);
    }
    // The nodes are this executable's own hidden subcommands: nothing else needs building.
    let resolved = dir.join("scenario.toml");
    let nodes = Nodes {
        programs: NodePrograms::this_executable().map_err(file_err)?,
        scenario_file: &resolved,
        session,
        timeout: Duration::from_millis(setup.scenario.transport.timeout_ms),
        fmu: Some(&fmu),
        out: dir,
        plant_extra,
        controller_extra,
        external_controller: external,
        trace: !no_traces,
    };
    let code = run_processes(&nodes, stop).map_err(file_err)?;
    // What the nodes did, from what they left, verified: the digest chain (and for an external
    // controller the plant's judgement in it), our controller's checkpoint.
    let (entries, damage) = ChainLog::verify(&dir.join(CHAIN)).map_err(|e| CliError::file(dir.join(CHAIN), e))?;
    let mut failure = damage.map(|d| RunError::other(d.to_string()));
    let metrics: Vec<TrialMetrics> = if external {
        entries.iter().skip(start.trials as usize).filter_map(|e| e.judgement.clone()).collect()
    } else {
        let learning = dir.join(LEARNING);
        match learning.is_file().then(|| Checkpoint::read(&learning, setup.steps, setup.scenario.learning.iterations)) {
            Some(Ok(c)) => c.metrics.into_iter().skip(start.trials as usize).collect(),
            Some(Err(e)) => {
                failure.get_or_insert(e.into());
                vec![]
            }
            None => vec![],
        }
    };
    let mut file = IterationsFile::append(dir).map_err(file_err)?;
    for m in &metrics {
        file.add(m).map_err(file_err)?;
        progress.iteration(m);
    }
    if !no_traces {
        split_trace(setup, dir, start.trials)?;
    }
    let digest = entries.last().map_or_else(|| hex(&start.chain()), |e| hex(&e.chain));
    let said = |node: &str| quadhil_bridge::node::read_error(&dir.join(format!("{node}.error")));
    if code != 0 {
        let cause = first_cause(said("controller"), said("plant")).unwrap_or_else(|| {
            RunError::new(Exit::from_code(code), format!("the plant and controller nodes failed (worst exit code {code}; their messages are above)"))
        });
        failure = Some(cause);
    } else if failure.is_none() {
        // Both nodes say they are done: the plant's digest must be the chain's.
        let told = std::fs::read_to_string(dir.join("digest.txt")).unwrap_or_default();
        if told.trim() != digest {
            failure = Some(RunError::other(format!("digest.txt ({}) is not the digest chain's last entry ({digest})", told.trim())));
        }
    }
    let read_link = |f: &str| quadhil_bridge::node::read_link(&dir.join(f));
    let link = Some(LinkSummary { plant: read_link("plant-link.json"), controller: read_link("controller-link.json") });
    // The nodes print a singularity warning themselves (their stderr is this one).
    Ok(Outcome { metrics, digest, failure, deadlines: read_deadlines(dir), link, singularity: None })
}

fn write_deadlines(dir: &Path, d: &DeadlineReport) -> Result<(), CliError> {
    let json = serde_json::to_string_pretty(d).map_err(|e| CliError::Other(e.to_string()))?;
    std::fs::write(dir.join(DEADLINES), json + "\n").map_err(|e| CliError::file(dir.join(DEADLINES), e))
}

/// What the plant node wrote of its deadlines (none when unpaced, or when it did not live to).
fn read_deadlines(dir: &Path) -> Option<DeadlineReport> {
    let text = std::fs::read_to_string(dir.join(DEADLINES)).ok()?;
    serde_json::from_str(&text).ok()
}

/// Of the two sides' failures, the one that says what happened: a divergence over anything, an
/// interruption over the other side's report of its peer stopping, else the controller's.
fn first_cause(controller: Option<RunError>, plant: Option<RunError>) -> Option<RunError> {
    match (controller, plant) {
        (_, Some(p)) if p.is_divergence() => Some(p),
        (Some(c), _) if c.is_divergence() || c.is_interruption() => Some(c),
        (_, Some(p)) if p.is_interruption() => Some(p),
        (Some(c), _) => Some(c),
        (None, p) => p,
    }
}

/// The plant's combined trace.csv into traces/iteration-NNN.csv (trials `from` on) with the
/// reference added, read by column name a line at a time (a trace of any size).
pub fn split_trace(setup: &Setup, dir: &Path, from: u32) -> Result<(), CliError> {
    let path = dir.join("trace.csv");
    if !path.is_file() {
        return Ok(());
    }
    let bad = |e: String| CliError::file(&path, e);
    let mut lines = Lines::open(&path).map_err(file_err)?;
    let Some(Line { text: header, .. }) = lines.next_line().map_err(file_err)? else { return Ok(()) };
    let columns: Vec<String> = header.split(',').map(str::to_string).collect();
    let at = |name: &str| columns.iter().position(|c| c == name).ok_or_else(|| bad(format!("no column {name:?}")));
    let (trial_col, time_col) = (at("trial")?, at("time")?);
    let outputs: Vec<usize> = PlantOutputs::columns().map(at).collect::<Result<_, _>>()?;
    let measured: Vec<usize> = PlantOutputs::columns().map(|c| at(&format!("{c}{MEASURED_SUFFIX}"))).collect::<Result<_, _>>()?;
    let commands: Vec<usize> = COMMAND_COLUMNS.iter().map(|c| at(c)).collect::<Result<_, _>>()?;
    let mut current: Option<(u32, TraceFile)> = None;
    let mut row = Vec::with_capacity(columns.len());
    while let Some(Line { number, text, complete }) = lines.next_line().map_err(file_err)? {
        row.clear();
        for v in text.split(',') {
            row.push(v.parse::<f64>().unwrap_or(f64::NAN));
        }
        if row.len() != columns.len() || row[trial_col].is_nan() {
            if !complete {
                break; // a last row cut mid-write
            }
            return Err(bad(format!("line {number}: not a trace row")));
        }
        let trial = row[trial_col] as u32;
        if trial < from {
            continue;
        }
        if current.as_ref().is_none_or(|(t, _)| *t != trial) {
            if let Some((_, f)) = current.take() {
                f.finish().map_err(file_err)?;
            }
            current = Some((trial, TraceFile::create(dir, trial, &setup.trajectory).map_err(file_err)?));
        }
        let truth = PlantOutputs::from_array(&std::array::from_fn(|k| row[outputs[k]]));
        let measured = PlantOutputs::from_array(&std::array::from_fn(|k| row[measured[k]]));
        let cmd = std::array::from_fn(|k| row[commands[k]]);
        if let Some((_, f)) = current.as_mut() {
            f.row(row[time_col], &Sample { truth, measured }, &cmd).map_err(file_err)?;
        }
    }
    if let Some((_, f)) = current {
        f.finish().map_err(file_err)?;
    }
    Ok(())
}
