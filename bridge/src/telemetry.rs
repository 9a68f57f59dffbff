//! Live telemetry of the plant node, over zenoh (docs/PROTOCOL.md, "Telemetry and status"):
//! a JSON [`Status`] put on `quadhil/<session>/telemetry` every `period` of simulated time, and
//! the latest one answered on the queryable `quadhil/<session>/status`.
//!
//! Telemetry only reads the run: it is fed the samples the plant already recorded, it puts with
//! congestion control `Drop` (a slow or stalled subscriber loses messages, never slows the
//! plant), and nothing it does reaches the lockstep's messages or the trace.

use crate::transport::zenoh::{base_config, set};
use crate::transport::TransportError;
use quadhil_controller::trajectory::Trajectory;
use quadhil_sim::{RunError, Timing};
use quadrotor::outputs::PlantOutputs;
use serde::{Deserialize, Serialize};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::pubsub::Publisher;
use zenoh::qos::CongestionControl;
use zenoh::query::Queryable;
use zenoh::Wait;

/// Where a run stands.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RunState {
    /// The plant waits for a controller.
    #[default]
    Waiting,
    /// A trial is under way.
    Running,
    /// Between trials: the controller learns.
    Learning,
    /// The controller said Shutdown: the run completed.
    Done,
    /// The run stopped with an error (`reason`).
    Failed,
}

/// One telemetry message, and the status query's answer: the one record both carry.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Status {
    /// Telemetry format version (this is 1).
    pub version: u32,
    pub session: String,
    pub scenario: String,
    pub state: RunState,
    pub trial: u32,
    pub step: u64,
    /// Simulated time of the sample [s].
    pub time: f64,
    /// True position [m] (world frame, z up).
    pub position: [f64; 3],
    /// The scenario's reference position at `time` [m].
    pub reference: [f64; 3],
    /// The largest of |x - x_ref|, |y - y_ref|, |z - z_ref| [m] (the measure of
    /// max_position_error in metrics) now, and its max over the trial so far.
    pub error: f64,
    pub max_error: f64,
    /// Trials completed, and the max error of the last one.
    pub trials_done: u32,
    pub last_trial_max_error: Option<f64>,
    /// Plant steps per wall-clock second, over the last telemetry period.
    pub steps_per_s: f64,
    /// Steps whose command was late, in the run so far (0 when not paced).
    pub late_steps: u64,
    /// Why the run failed (state `failed`).
    pub reason: Option<String>,
}

impl Status {
    /// The same status with its texts safe to print (they came over the network).
    pub fn printable(mut self) -> Status {
        let clean = |t: &mut String| *t = crate::text::printable(t).into_owned();
        clean(&mut self.session);
        clean(&mut self.scenario);
        if let Some(r) = self.reason.as_mut() {
            clean(r);
        }
        self
    }
}

/// The telemetry format version `Status::version` carries.
pub const TELEMETRY_VERSION: u32 = 1;

/// Default telemetry period: 20 ms of simulated time (50 Hz at real time).
pub const DEFAULT_PERIOD: Duration = Duration::from_millis(20);

/// The largest telemetry sample or status reply a watcher reads.
pub const MAX_STATUS_BYTES: usize = 64 * 1024;

pub fn telemetry_key(session: &str) -> String {
    format!("quadhil/{session}/telemetry")
}

pub fn status_key(session: &str) -> String {
    format!("quadhil/{session}/status")
}

/// A zenoh peer session of its own for telemetry, listening on `endpoint` (scouting off),
/// starting from the zenoh config file `base` if given (TLS, credentials).
pub fn listen(endpoint: &str, base: Option<&str>) -> Result<zenoh::Session, TransportError> {
    let mut c = base_config(base)?;
    set(&mut c, "mode", r#""peer""#)?;
    set(&mut c, "listen/endpoints", &format!(r#"["{endpoint}"]"#))?;
    set(&mut c, "connect/endpoints", "[]")?;
    set(&mut c, "scouting/multicast/enabled", "false")?;
    zenoh::open(c).wait().map_err(|e| TransportError::Open(format!("telemetry session on {endpoint}: {e}")))
}

pub struct Telemetry {
    // Ports before anything else is dropped.
    publisher: Publisher<'static>,
    _queryable: Queryable<()>,
    shared: Arc<Mutex<Status>>,
    status: Status,
    trajectory: Trajectory,
    timing: Timing,
    every: u64,
    window: (Instant, u64),
    steps: u64,
    /// The session, held: dropping its last handle would close it (a telemetry session of its
    /// own has no other).
    _session: zenoh::Session,
}

impl Telemetry {
    /// Declares the publisher and the status queryable on `session`, publishing every
    /// `period` of simulated time (at least every step).
    pub fn declare(
        session: &zenoh::Session,
        name: &str,
        scenario: &str,
        trajectory: &Trajectory,
        timing: Timing,
        period: Duration,
    ) -> Result<Telemetry, TransportError> {
        let key = telemetry_key(name);
        let publisher = session
            .declare_publisher(key.clone())
            .congestion_control(CongestionControl::Drop)
            .wait()
            .map_err(|e| TransportError::Open(format!("zenoh publisher {key}: {e}")))?;
        let status = Status { version: TELEMETRY_VERSION, session: name.into(), scenario: scenario.into(), ..Status::default() };
        let shared = Arc::new(Mutex::new(status.clone()));
        let answer = shared.clone();
        let skey = status_key(name);
        let queryable = session
            .declare_queryable(skey.clone())
            .callback(move |query| {
                let json = answer.lock().map(|s| serde_json::to_vec(&*s).unwrap_or_default()).unwrap_or_default();
                // A querier that went away is not our failure.
                let _ = query.reply(query.key_expr().clone(), json).wait();
            })
            .wait()
            .map_err(|e| TransportError::Open(format!("zenoh queryable {skey}: {e}")))?;
        let every = (u64::try_from(period.as_nanos()).unwrap_or(u64::MAX) / timing.step_ns.max(1)).max(1);
        Ok(Telemetry {
            publisher,
            _queryable: queryable,
            shared,
            status,
            trajectory: trajectory.clone(),
            timing,
            every,
            window: (Instant::now(), 0),
            steps: 0,
            _session: session.clone(),
        })
    }

    fn publish(&mut self) {
        let now = Instant::now();
        let (since, steps) = self.window;
        let dt = now.duration_since(since).as_secs_f64();
        if dt > 0.0 && self.steps > steps {
            self.status.steps_per_s = (self.steps - steps) as f64 / dt;
        }
        self.window = (now, self.steps);
        if let Ok(mut s) = self.shared.lock() {
            s.clone_from(&self.status);
        }
        if let Ok(json) = serde_json::to_vec(&self.status) {
            // Dropped when the network is congested: telemetry never holds the plant up.
            let _ = self.publisher.put(json).wait();
        }
    }

    pub fn trial_started(&mut self, trial: u32) {
        self.status.state = RunState::Running;
        self.status.trial = trial;
        self.status.max_error = 0.0;
    }

    /// The plant's true sample at `step` of `trial`; `late` steps so far.
    pub fn sample(&mut self, trial: u32, step: u64, truth: &PlantOutputs, late: u64) {
        let time = self.timing.time(step);
        let r = self.trajectory.sample(time).position;
        let p = truth.position;
        let error = (0..3).map(|i| (p[i] - r[i]).abs()).fold(0.0, f64::max);
        let s = &mut self.status;
        s.max_error = if error.is_nan() || s.max_error.is_nan() { f64::NAN } else { s.max_error.max(error) };
        (s.trial, s.step, s.time, s.position, s.reference, s.error, s.late_steps) = (trial, step, time, p, r, error, late);
        self.steps += 1;
        if step.is_multiple_of(self.every) {
            self.publish();
        }
    }

    pub fn trial_ended(&mut self, _trial: u32) {
        let s = &mut self.status;
        s.trials_done += 1;
        s.last_trial_max_error = Some(s.max_error);
        s.state = RunState::Learning;
        self.publish();
    }

    /// The run is over: the last message says how it ended; a subscriber gets a moment to
    /// receive it before the session closes.
    pub fn finish(&mut self, failure: Option<&RunError>) {
        self.status.state = if failure.is_some() { RunState::Failed } else { RunState::Done };
        self.status.reason = failure.map(|e| e.message.clone());
        self.publish();
        if self.publisher.matching_status().wait().is_ok_and(|m| m.matching()) {
            std::thread::sleep(Duration::from_millis(200));
        }
    }
}

/// A read-only view of a session's telemetry and status, from any host that reaches the plant
/// (its peer endpoint) or the router: what `quadhil watch` shows.
pub struct Watcher {
    subscriber: zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    session: zenoh::Session,
    name: String,
}

impl Watcher {
    /// Connects in client mode to `endpoint` (a plant's listen endpoint or a router),
    /// starting from the zenoh config file `base` if given.
    pub fn connect(endpoint: &str, base: Option<&str>, name: &str) -> Result<Watcher, TransportError> {
        let mut c = base_config(base)?;
        set(&mut c, "mode", r#""client""#)?;
        set(&mut c, "connect/endpoints", &format!(r#"["{endpoint}"]"#))?;
        set(&mut c, "scouting/multicast/enabled", "false")?;
        let session = zenoh::open(c).wait().map_err(|e| TransportError::Open(format!("cannot reach {endpoint}: {e}")))?;
        let key = telemetry_key(name);
        let subscriber = session.declare_subscriber(key.clone()).wait().map_err(|e| TransportError::Open(format!("zenoh subscriber {key}: {e}")))?;
        Ok(Watcher { subscriber, session, name: name.into() })
    }

    /// The plant's answer to the status query, if one answers within `timeout`.
    pub fn status(&self, timeout: Duration) -> Result<Option<Status>, TransportError> {
        let replies = self.session.get(status_key(&self.name)).timeout(timeout).wait().map_err(|e| TransportError::Send(format!("status query: {e}")))?;
        while let Ok(reply) = replies.recv() {
            if let Ok(sample) = reply.result().map_err(|_| ()).and_then(|s| if s.payload().len() <= MAX_STATUS_BYTES { Ok(s) } else { Err(()) }) {
                if let Ok(s) = serde_json::from_slice::<Status>(&sample.payload().to_bytes()) {
                    return Ok(Some(s.printable()));
                }
            }
        }
        Ok(None)
    }

    /// The next telemetry message within `timeout` (undecodable ones are skipped).
    pub fn next(&self, timeout: Duration) -> Result<Option<Status>, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.subscriber.recv_timeout(left) {
                // A stranger's oversized sample is skipped unread (a Status is well under 1 KB).
                Ok(Some(sample)) if sample.payload().len() <= MAX_STATUS_BYTES => {
                    if let Ok(s) = serde_json::from_slice::<Status>(&sample.payload().to_bytes()) {
                        return Ok(Some(s.printable()));
                    }
                }
                Ok(Some(_)) => {}
                Ok(None) => return Ok(None),
                Err(e) => return Err(TransportError::Receive(format!("zenoh receive: {e}"))),
            }
        }
    }
}
