//! The plant's side of a ROS 2 controller: a `quadhil_sim::Controller` that publishes each
//! step's measurement and waits for the command stamped with that step's time.
//!
//! **The lockstep rule.** Step k is simulated time `t_k = k * step` (integer nanoseconds). The
//! plant publishes `/clock` = t_k, then `/odom`, `/imu` and the reference (`/reference/pose`,
//! `/reference/twist`, `/reference/accel`), all stamped t_k, and holds the simulation until a
//! command stamped t_k arrives: a `/rotor_speed_command` (sensor_msgs/JointState) or a
//! `/thrust_torque_command` (geometry_msgs/WrenchStamped, mixed into rotor speeds by the
//! vehicle's own mixer); it holds that command over [t_k, t_k+1) and goes on. A command with
//! another stamp is dropped (counted): late ones are answers to an earlier step, early ones
//! cannot be. While it waits it publishes the same step again every `REPEAT` (the same
//! messages: a controller answers the repeat with the same command), so a controller that
//! joined late or lost a message catches up; nothing that arrives changes what a step
//! computes, so the trace is the same whatever the scheduling.
//!
//! **Pacing** (`--real-time`, as on the other links: `quadhil_bridge::pacing`) decides only when
//! a step is published. It starts once the controller has answered step 0 (a ROS node may take
//! seconds to come up). In lockstep the plant still waits for every command (bit-identical
//! traces, late steps counted); free-running, it waits until the step's deadline and otherwise
//! flies the newest command it has (the trace's `command_step` says which).

use crate::frames::{self, BODY_FRAME, WORLD_FRAME};
use crate::msgs::*;
use quadhil_bridge::pacing::{DeadlineReport, Pacer, Pacing, Policy};
use quadhil_controller::inner_loop::mix;
use quadhil_controller::learning::TrialMetrics;
use quadhil_controller::trajectory::ReferenceTable;
use quadhil_sim::{Command, Controller, Exit, RunError, Sample, Stop, TrialStart};
use quadrotor::dynamics::Params;
use quadrotor::outputs::PlantOutputs;
use ros2_client::dds::{Context, ContextOptions, Node, Publisher, Subscription};
use ros2_client::qos::{Durability, History, QosProfile, WhenFull};
use ros2_client::{MessageTypeName, Name, NodeName, NodeOptions};
use std::cell::Cell;
use std::rc::Rc;
use std::time::{Duration, Instant};

/// How often a waiting plant publishes its step again.
pub const REPEAT: Duration = Duration::from_millis(50);

/// Topic names, relative to the node's namespace (`/` by default: `/odom`, `/clock`, ...).
pub const CLOCK: &str = "clock";
pub const ODOM: &str = "odom";
pub const IMU: &str = "imu";
pub const REFERENCE_POSE: &str = "reference/pose";
pub const REFERENCE_TWIST: &str = "reference/twist";
pub const REFERENCE_ACCEL: &str = "reference/accel";
pub const COMMAND: &str = "rotor_speed_command";
pub const WRENCH_COMMAND: &str = "thrust_torque_command";
pub const STATUS: &str = "quadhil/status";

/// What the link was told to be.
#[derive(Clone, Debug)]
pub struct LinkOptions {
    pub domain_id: u16,
    /// How long the plant waits for the first command (a controller starting up).
    pub first_contact: Duration,
    /// How long it waits for any later one.
    pub timeout: Duration,
    /// Standard deviations the measurement carries (for the covariances): position [m],
    /// velocity [m/s], attitude [rad], rates [rad/s].
    pub noise: [f64; 4],
    /// A signal ends the wait for a command at once (the run ends as interrupted).
    pub stop: Stop,
    /// Wall-clock pacing (None: as fast as the controller answers).
    pub pacing: Option<Pacing>,
    /// The vehicle's own parameters, which its mixer uses to turn a thrust-and-torques command
    /// into rotor speeds (a flight stack's mixer knows its airframe; the controller need not).
    pub airframe: Params,
}

/// Counts of what the link saw.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkCounts {
    pub commands: u64,
    /// Commands for another step than the one waited for.
    pub dropped: u64,
    /// Commands that were not four finite rotor speeds (or a finite thrust >= 0, torques, and
    /// no sideways force).
    pub malformed: u64,
    /// Of the commands, thrust-and-torques ones.
    pub wrenches: u64,
    pub repeats: u64,
}

struct Topics {
    clock: Publisher<Clock>,
    odom: Publisher<Odometry>,
    imu: Publisher<Imu>,
    pose: Publisher<PoseStamped>,
    twist: Publisher<TwistStamped>,
    accel: Publisher<TwistStamped>,
    status: Publisher<Text>,
    command: Subscription<JointState>,
    wrench: Subscription<WrenchStamped>,
}

/// What the plant publishes for one step, all stamped `ns`.
struct StepMessages {
    ns: u64,
    odom: Odometry,
    imu: Imu,
    pose: PoseStamped,
    twist: TwistStamped,
    accel: TwistStamped,
}

/// The ROS 2 controller, seen from the plant.
pub struct Ros2Controller {
    _context: Context,
    _node: Node,
    topics: Topics,
    options: LinkOptions,
    reference: ReferenceTable,
    step_ns: u64,
    initial: PlantOutputs,
    started: bool,
    /// The step's messages, ready to be published again while the plant waits.
    pending: Option<StepMessages>,
    contacted: bool,
    pub counts: LinkCounts,
    scenario: String,
    pacer: Option<Pacer>,
    /// Free-run: the newest command received (its step; None: the start's rotor speeds), and
    /// when a command last came.
    held: (Option<u64>, [f64; 4]),
    heard: Instant,
    /// The step the command just applied was computed for (-1: the start's rotor speeds), and
    /// the late steps so far.
    applied: Rc<Cell<(i64, u64)>>,
}

/// The vehicle's mixer: rotor speeds for a thrust-and-torques command (`force.z` the thrust,
/// `torque` the body torques, in `base_link`), each clipped to [0, the airframe's maximum] as
/// the rotor-speed command is; None for what it cannot fly: a non-finite value, a negative
/// thrust, or a sideways force (a quadrotor makes none: a controller asking for one has a
/// mistake in it, not a wish to round away).
pub fn rotor_speeds_for(airframe: &Params, w: &Wrench) -> Option<[f64; 4]> {
    let finite = [w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z].iter().all(|x| x.is_finite());
    let flyable = finite && w.force.x == 0.0 && w.force.y == 0.0 && w.force.z >= 0.0;
    flyable.then(|| mix(airframe, w.force.z, &nalgebra::Vector3::new(w.torque.x, w.torque.y, w.torque.z)))
}

/// A command as it came, for the step its stamp names.
enum Received {
    Valid(u64, [f64; 4]),
    /// Stamped, but not a command the plant can fly.
    Malformed(Option<u64>),
}

fn link_error(what: &str, e: impl std::fmt::Debug) -> RunError {
    RunError::new(Exit::Other, format!("ROS 2: {what}: {e:?}"))
}

/// Reliable, keep the last `depth`: a lockstep has one message per step in flight.
fn reliable(depth: usize) -> QosProfile {
    QosProfile::publisher_default().reliability_reliable(WhenFull::DEFAULT).history(History::KeepLast { depth })
}

impl Ros2Controller {
    pub fn open(scenario: &str, namespace: &str, reference: ReferenceTable, initial: PlantOutputs, options: LinkOptions) -> Result<Ros2Controller, RunError> {
        let context = Context::with_options(ContextOptions::new().domain_id(options.domain_id)).map_err(|e| link_error("cannot start DDS", e))?;
        let name = NodeName::new(namespace, "quadhil_plant").map_err(|e| link_error("node name", e))?;
        let mut node = context.new_node(name, NodeOptions::new()).map_err(|e| link_error("cannot create the node", e))?;
        let topic = |node: &mut Node, name: &str, package: &str, kind: &str, qos: &QosProfile| {
            // A name with a slash (reference/pose) is a base name in a deeper namespace.
            let (space, base) = match name.rsplit_once('/') {
                Some((prefix, base)) => (format!("{}/{prefix}", namespace.trim_end_matches('/')), base),
                None => (namespace.to_string(), name),
            };
            let n = Name::new(&space, base).map_err(|e| link_error(name, e))?;
            node.create_topic(&n, MessageTypeName::new(package, kind), qos).map_err(|e| link_error(name, e))
        };
        let qos = reliable(10);
        let latched = reliable(1).durability(Durability::TransientLocal);
        macro_rules! publisher {
            ($name:expr, $package:expr, $kind:expr, $qos:expr) => {{
                let t = topic(&mut node, $name, $package, $kind, $qos)?;
                node.create_publisher(&t, None).map_err(|e| link_error($name, e))?
            }};
        }
        let clock = publisher!(CLOCK, "rosgraph_msgs", "Clock", &reliable(1));
        let odom = publisher!(ODOM, "nav_msgs", "Odometry", &qos);
        let imu = publisher!(IMU, "sensor_msgs", "Imu", &qos);
        let pose = publisher!(REFERENCE_POSE, "geometry_msgs", "PoseStamped", &qos);
        let twist = publisher!(REFERENCE_TWIST, "geometry_msgs", "TwistStamped", &qos);
        let accel = publisher!(REFERENCE_ACCEL, "geometry_msgs", "AccelStamped", &qos);
        let status = publisher!(STATUS, "std_msgs", "String", &latched);
        let command_topic = topic(&mut node, COMMAND, "sensor_msgs", "JointState", &qos)?;
        let command = node.create_subscription(&command_topic, None).map_err(|e| link_error(COMMAND, e))?;
        let wrench_topic = topic(&mut node, WRENCH_COMMAND, "geometry_msgs", "WrenchStamped", &qos)?;
        let wrench = node.create_subscription(&wrench_topic, None).map_err(|e| link_error(WRENCH_COMMAND, e))?;
        let step_ns = reference.step_ns();
        let link = Ros2Controller {
            _context: context,
            _node: node,
            topics: Topics { clock, odom, imu, pose, twist, accel, status, command, wrench },
            pacer: options.pacing.map(|p| Pacer::new(p, step_ns)),
            held: (None, initial.rotor_speed),
            heard: Instant::now(),
            applied: Rc::new(Cell::new((-1, 0))),
            options,
            reference,
            step_ns,
            initial,
            started: false,
            pending: None,
            contacted: false,
            counts: LinkCounts::default(),
            scenario: scenario.to_string(),
        };
        link.status("waiting", 0, None)?;
        Ok(link)
    }

    /// `/quadhil/status`: JSON with the run's state (latched: a late joiner gets the last one).
    pub fn status(&self, state: &str, step: u64, detail: Option<&str>) -> Result<(), RunError> {
        let status = serde_json::json!({
            "scenario": self.scenario,
            "state": state,
            "step": step,
            "steps": self.reference.steps(),
            "step_ns": self.step_ns,
            "detail": detail,
        });
        self.topics.status.publish(Text { data: status.to_string() }).map_err(|e| link_error(STATUS, e))
    }

    /// What a trace records of each command: the step it was computed for (free-run), and
    /// the late steps so far (telemetry).
    pub fn applied_steps(&self) -> Rc<Cell<(i64, u64)>> {
        self.applied.clone()
    }

    /// The deadline accounting of a paced run.
    pub fn deadlines(&self) -> Option<DeadlineReport> {
        self.pacer.as_ref().map(Pacer::report)
    }

    /// At most one message from each command topic.
    fn take(&mut self) -> Result<Vec<Received>, RunError> {
        let mut got = Vec::with_capacity(2);
        if let Some((m, _)) = self.topics.command.take().map_err(|e| link_error(COMMAND, e))? {
            let stamp = m.header.stamp.as_ns();
            let rotor_speed = <[f64; 4]>::try_from(m.velocity.as_slice()).ok().filter(|w| w.iter().all(|x| x.is_finite()));
            got.push(match (stamp, rotor_speed) {
                (Some(ns), Some(w)) => Received::Valid(ns, w),
                (stamp, _) => Received::Malformed(stamp),
            });
        }
        if let Some((m, _)) = self.topics.wrench.take().map_err(|e| link_error(WRENCH_COMMAND, e))? {
            let stamp = m.header.stamp.as_ns();
            got.push(match (stamp, rotor_speeds_for(&self.options.airframe, &m.wrench)) {
                (Some(ns), Some(w)) => {
                    self.counts.wrenches += 1;
                    Received::Valid(ns, w)
                }
                (stamp, _) => Received::Malformed(stamp),
            });
        }
        Ok(got)
    }

    fn silent(&self, step: u64, limit: Duration) -> RunError {
        let what = if self.contacted { "no command" } else { "no ROS 2 controller answered" };
        RunError::new(Exit::PeerSilent, format!("{what} for step {step} (t = {} s) within {} ms", (step * self.step_ns) as f64 / 1e9, limit.as_millis()))
    }

    /// Lockstep: waits for the command of `step`, publishing the step again while it waits.
    fn await_command(&mut self, step: u64) -> Result<[f64; 4], RunError> {
        let want = step * self.step_ns;
        let limit = if self.contacted { self.options.timeout } else { self.options.first_contact };
        let start = Instant::now();
        let mut repeated = Instant::now();
        loop {
            // One message per topic per turn: a flood of wrong stamps still meets the stop and
            // the timeout.
            let got = self.take()?;
            let idle = got.is_empty();
            for r in got {
                match r {
                    Received::Valid(ns, rotor_speed) if ns == want => {
                        self.contacted = true;
                        self.counts.commands += 1;
                        return Ok(rotor_speed);
                    }
                    Received::Malformed(Some(ns)) if ns == want => self.counts.malformed += 1,
                    _ => self.counts.dropped += 1,
                }
            }
            if let Some(why) = self.options.stop.requested() {
                return Err(RunError::interrupted(why));
            }
            if start.elapsed() > limit {
                return Err(self.silent(step, limit));
            }
            if repeated.elapsed() >= REPEAT {
                self.publish_pending()?;
                self.counts.repeats += 1;
                repeated = Instant::now();
            }
            if idle {
                std::thread::sleep(Duration::from_micros(200));
            }
        }
    }

    /// Free-run: the command of `step` if it comes by the step's deadline, else the newest one
    /// held (and a late one is held from then on).
    fn command_by_deadline(&mut self, step: u64, deadline: Instant) -> Result<([f64; 4], Option<u64>), RunError> {
        let want = step * self.step_ns;
        loop {
            let got = self.take()?;
            let idle = got.is_empty();
            for r in got {
                let (ns, rotor_speed) = match r {
                    Received::Valid(ns, w) => (ns, w),
                    Received::Malformed(Some(ns)) if ns <= want => {
                        self.counts.malformed += 1;
                        continue;
                    }
                    Received::Malformed(_) => {
                        self.counts.dropped += 1;
                        continue;
                    }
                };
                let j = ns / self.step_ns;
                if ns > want || ns % self.step_ns != 0 || self.held.0.is_some_and(|h| j <= h) {
                    self.counts.dropped += 1;
                    continue;
                }
                let now = Instant::now();
                self.heard = now;
                self.counts.commands += 1;
                if ns == want && now <= deadline {
                    if let Some(p) = self.pacer.as_mut() {
                        p.answered(step, now);
                    }
                    self.held = (Some(step), rotor_speed);
                    return Ok((rotor_speed, Some(step)));
                }
                // Past its deadline: the plant keeps its clock, so this step flies the command
                // held before, and this one is held for the steps to come.
                if let Some(p) = self.pacer.as_mut() {
                    p.arrived_late(j, now);
                }
                let flown = std::mem::replace(&mut self.held, (Some(j), rotor_speed));
                if ns == want {
                    if let Some(p) = self.pacer.as_mut() {
                        p.missed();
                    }
                    return Ok((flown.1, flown.0));
                }
            }
            if let Some(why) = self.options.stop.requested() {
                return Err(RunError::interrupted(why));
            }
            if Instant::now() >= deadline {
                if self.heard.elapsed() > self.options.timeout {
                    return Err(self.silent(step, self.options.timeout));
                }
                if let Some(p) = self.pacer.as_mut() {
                    p.missed();
                }
                return Ok((self.held.1, self.held.0));
            }
            if idle {
                std::thread::sleep(Duration::from_micros(50).min(deadline.saturating_duration_since(Instant::now())));
            }
        }
    }

    fn publish_pending(&self) -> Result<(), RunError> {
        let Some(m) = &self.pending else { return Ok(()) };
        let t = &self.topics;
        t.clock.publish(Clock { clock: Time::from_ns(m.ns) }).map_err(|e| link_error(CLOCK, e))?;
        t.odom.publish(m.odom.clone()).map_err(|e| link_error(ODOM, e))?;
        t.imu.publish(m.imu.clone()).map_err(|e| link_error(IMU, e))?;
        t.pose.publish(m.pose.clone()).map_err(|e| link_error(REFERENCE_POSE, e))?;
        t.twist.publish(m.twist.clone()).map_err(|e| link_error(REFERENCE_TWIST, e))?;
        t.accel.publish(m.accel.clone()).map_err(|e| link_error(REFERENCE_ACCEL, e))
    }

    /// The step's messages from the measured outputs (never the truth: what a real vehicle's
    /// sensors would give its controller).
    fn messages(&self, step: u64, y: &PlantOutputs) -> StepMessages {
        let ns = step * self.step_ns;
        let header = |frame: &str| Header { stamp: Time::from_ns(ns), frame_id: frame.to_string() };
        let [pos_std, vel_std, att_std, rate_std] = self.options.noise;
        let orientation = frames::quaternion(&y.attitude);
        let odom = Odometry {
            header: header(WORLD_FRAME),
            child_frame_id: BODY_FRAME.to_string(),
            pose: PoseWithCovariance { pose: Pose { position: frames::vector(&y.position), orientation }, covariance: frames::covariance6(pos_std, att_std) },
            twist: TwistWithCovariance {
                twist: frames::body_twist(&y.attitude, &y.velocity, &y.body_rates),
                covariance: frames::covariance6(vel_std, rate_std),
            },
        };
        let imu = Imu {
            header: header(BODY_FRAME),
            orientation,
            orientation_covariance: frames::covariance3(Some(att_std)),
            angular_velocity: frames::vector(&y.body_rates),
            angular_velocity_covariance: frames::covariance3(Some(rate_std)),
            // No accelerometer in the sensor model: "not measured", as sensor_msgs/Imu says.
            linear_acceleration: Vector3::default(),
            linear_acceleration_covariance: frames::covariance3(None),
        };
        let r = self.reference.at(step as usize);
        let pose = PoseStamped {
            header: header(WORLD_FRAME),
            pose: Pose { position: frames::vector(&r.position), orientation: frames::quaternion(&[0.0, 0.0, r.yaw[0]]) },
        };
        let twist = TwistStamped {
            header: header(WORLD_FRAME),
            twist: Twist { linear: frames::vector(&r.velocity), angular: Vector3 { x: 0.0, y: 0.0, z: r.yaw[1] } },
        };
        let accel = TwistStamped {
            header: header(WORLD_FRAME),
            twist: Twist { linear: frames::vector(&r.acceleration), angular: Vector3 { x: 0.0, y: 0.0, z: r.yaw[2] } },
        };
        StepMessages { ns, odom, imu, pose, twist, accel }
    }
}

impl Controller for Ros2Controller {
    fn next_trial(&mut self) -> Result<Option<TrialStart>, RunError> {
        // One trial: sim time runs forward only (a ROS node with use_sim_time does not expect
        // its clock to jump back), so a run is one flight.
        if std::mem::replace(&mut self.started, true) {
            return Ok(None);
        }
        Ok(Some(TrialStart { trial: 0, initial: self.initial }))
    }

    fn begin_trial(&mut self, _trial: u32, _start: &PlantOutputs) -> Result<(), RunError> {
        if let Some(p) = self.pacer.as_mut() {
            p.begin_trial();
        }
        Ok(())
    }

    fn measure(&mut self, step: u64, sample: &Sample) -> Result<(), RunError> {
        self.pending = Some(self.messages(step, &sample.measured));
        // The status changes once, when the flight begins (latched, not a message per step).
        if step == 0 {
            self.status("flying", step, None)?;
        }
        // The clock starts once the controller is there (see the module's comment).
        if let Some(p) = self.pacer.as_mut().filter(|_| self.contacted) {
            p.start_step(step);
        }
        self.publish_pending()
    }

    fn command(&mut self, step: u64) -> Result<Command, RunError> {
        let paced = self.pacer.as_ref().filter(|_| self.contacted).map(|p| (p.pacing.policy, p.deadline(step)));
        let (rotor_speed, applied) = match paced {
            Some((Policy::FreeRun, deadline)) => self.command_by_deadline(step, deadline)?,
            _ => {
                let was = self.contacted;
                let u = self.await_command(step)?;
                self.heard = Instant::now();
                self.held = (Some(step), u);
                if let Some(p) = self.pacer.as_mut().filter(|_| was) {
                    p.answered(step, self.heard);
                }
                (u, Some(step))
            }
        };
        let late = self.pacer.as_ref().map_or(0, Pacer::late);
        self.applied.set((applied.map_or(-1, |s| s as i64), late));
        Ok(Command { rotor_speed })
    }

    fn end_trial(&mut self, _last: &Sample, _metrics: Option<&TrialMetrics>) -> Result<(), RunError> {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_mixer_flies_what_a_quadrotor_can_and_refuses_the_rest() {
        let airframe = Params::default();
        let hover = airframe.mass * airframe.gravity;
        let level = |thrust: f64, torque: [f64; 3]| Wrench {
            force: Vector3 { x: 0.0, y: 0.0, z: thrust },
            torque: Vector3 { x: torque[0], y: torque[1], z: torque[2] },
        };
        let w = rotor_speeds_for(&airframe, &level(hover, [0.0; 3])).unwrap_or_default();
        assert!(w.iter().all(|x| (x - airframe.hover_rotor_speed()).abs() < 1e-9), "{w:?}");
        // A roll torque speeds rotor 4 (+y) and slows rotor 2 (-y), eq 6; a yaw torque the pair 1, 3.
        let roll = rotor_speeds_for(&airframe, &level(hover, [0.01, 0.0, 0.0])).unwrap_or_default();
        assert!(roll[3] > w[3] && roll[1] < w[1] && (roll[0] - w[0]).abs() < 1e-9, "{roll:?}");
        let yaw = rotor_speeds_for(&airframe, &level(hover, [0.0, 0.0, 1e-3])).unwrap_or_default();
        assert!(yaw[0] > w[0] && yaw[2] > w[2] && yaw[1] < w[1], "{yaw:?}");
        // Clipped as rotor speeds are.
        let full = rotor_speeds_for(&airframe, &level(1e6, [0.0; 3])).unwrap_or_default();
        assert_eq!(full, [airframe.max_rotor_speed; 4]);
        for bad in [
            Wrench { force: Vector3 { x: 0.1, y: 0.0, z: hover }, torque: Vector3::default() },
            Wrench { force: Vector3 { x: 0.0, y: -1e-9, z: hover }, torque: Vector3::default() },
            level(-1.0, [0.0; 3]),
            level(f64::NAN, [0.0; 3]),
            level(hover, [0.0, f64::INFINITY, 0.0]),
        ] {
            assert_eq!(rotor_speeds_for(&airframe, &bad), None, "{bad:?}");
        }
    }
}
