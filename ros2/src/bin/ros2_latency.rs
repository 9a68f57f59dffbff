//! `ros2-latency`: the round trip of one lockstep step between the plant's side and a ROS 2
//! controller (`clients/ros2/echo.py`, rclpy, which answers each /odom with a
//! /rotor_speed_command of the same stamp), over either way of reaching ROS 2 that issue 26
//! weighs: DDS from the plant's own process (ros2-client on RustDDS, what `ros2-plant` does), or
//! zenoh through zenoh-plugin-ros2dds (the plant puts CDR on zenoh keys; the bridge speaks DDS).
//! Prints quantiles of the round trip as one JSON object (scripts/bench-ros2, docs/BENCHMARKS.md).

use byteorder::LittleEndian;
use clap::Parser;
use quadhil_ros2::msgs::{Header, JointState, Odometry, Time};
use ros2_client::dds::{Context, ContextOptions};
use ros2_client::qos::{History, QosProfile, WhenFull};
use ros2_client::{MessageTypeName, Name, NodeName, NodeOptions};
use std::process::ExitCode;
use std::time::{Duration, Instant};
use zenoh::Wait;

#[derive(Parser)]
#[command(name = "ros2-latency", about = "Round trip of one lockstep step to a ROS 2 echo node, over DDS or through the zenoh ROS 2 bridge")]
struct Args {
    /// Steps to time (after the warm-up ones).
    #[arg(long, default_value_t = 2000)]
    rounds: u64,
    /// Steps sent first and not timed (discovery, first allocations).
    #[arg(long, default_value_t = 200)]
    warmup: u64,
    /// The DDS domain (direct DDS only; the bridge has its own in its config).
    #[arg(long, default_value_t = 0)]
    domain_id: u16,
    /// Through the bridge: the zenoh endpoint of the zenohd that runs zenoh-plugin-ros2dds.
    #[arg(long, value_name = "ENDPOINT")]
    via_zenoh: Option<String>,
    /// How long to wait for each answer [ms].
    #[arg(long, default_value_t = 30_000)]
    timeout_ms: u64,
}

/// One side of the round trip: send step k's odometry, get the command stamped k.
trait Link {
    fn send(&mut self, odom: &Odometry) -> Result<(), String>;
    /// The stamp of the next command, if one came by `deadline`.
    fn receive(&mut self, deadline: Instant) -> Result<Option<u64>, String>;
}

struct Dds {
    _context: Context,
    _node: ros2_client::Node,
    odom: ros2_client::Publisher<Odometry>,
    command: ros2_client::Subscription<JointState>,
}

impl Dds {
    fn open(domain_id: u16) -> Result<Dds, String> {
        let context = Context::with_options(ContextOptions::new().domain_id(domain_id)).map_err(|x| format!("DDS: {x:?}"))?;
        let mut node =
            context.new_node(NodeName::new("/", "quadhil_latency").map_err(|x| format!("{x:?}"))?, NodeOptions::new()).map_err(|x| format!("node: {x:?}"))?;
        let qos = QosProfile::publisher_default().reliability_reliable(WhenFull::DEFAULT).history(History::KeepLast { depth: 10 });
        let name = |n: &str| Name::new("/", n).map_err(|x| format!("{x:?}"));
        let odom_topic = node.create_topic(&name("odom")?, MessageTypeName::new("nav_msgs", "Odometry"), &qos).map_err(|x| format!("{x:?}"))?;
        let command_topic =
            node.create_topic(&name("rotor_speed_command")?, MessageTypeName::new("sensor_msgs", "JointState"), &qos).map_err(|x| format!("{x:?}"))?;
        let odom = node.create_publisher(&odom_topic, None).map_err(|x| format!("{x:?}"))?;
        let command = node.create_subscription(&command_topic, None).map_err(|x| format!("{x:?}"))?;
        Ok(Dds { _context: context, _node: node, odom, command })
    }
}

impl Link for Dds {
    fn send(&mut self, odom: &Odometry) -> Result<(), String> {
        self.odom.publish(odom.clone()).map_err(|x| format!("publish: {x:?}"))
    }
    fn receive(&mut self, deadline: Instant) -> Result<Option<u64>, String> {
        while Instant::now() < deadline {
            if let Some((m, _)) = self.command.take().map_err(|x| format!("take: {x:?}"))? {
                return Ok(m.header.stamp.as_ns());
            }
            std::thread::yield_now();
        }
        Ok(None)
    }
}

/// CDR as DDS carries it: the encapsulation header (CDR, little endian), then the fields.
const CDR_LE: [u8; 4] = [0, 1, 0, 0];

struct Bridge {
    session: zenoh::Session,
    subscriber: zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
}

impl Bridge {
    fn open(endpoint: &str) -> Result<Bridge, String> {
        let mut c = zenoh::Config::default();
        for (key, value) in
            [("mode", r#""client""#.to_string()), ("connect/endpoints", format!(r#"["{endpoint}"]"#)), ("scouting/multicast/enabled", "false".into())]
        {
            c.insert_json5(key, &value).map_err(|x| format!("zenoh config {key}: {x}"))?;
        }
        let session = zenoh::open(c).wait().map_err(|x| format!("cannot reach {endpoint}: {x}"))?;
        // The bridge names a ROS topic /x as the zenoh key x.
        let subscriber = session.declare_subscriber("rotor_speed_command").wait().map_err(|x| format!("subscriber: {x}"))?;
        Ok(Bridge { session, subscriber })
    }
}

impl Link for Bridge {
    fn send(&mut self, odom: &Odometry) -> Result<(), String> {
        let mut bytes = CDR_LE.to_vec();
        bytes.extend(cdr_encoding::to_vec::<_, LittleEndian>(odom).map_err(|x| format!("CDR: {x}"))?);
        self.session.put("odom", bytes).wait().map_err(|x| format!("put: {x}"))
    }
    fn receive(&mut self, deadline: Instant) -> Result<Option<u64>, String> {
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            let Ok(Some(sample)) = self.subscriber.recv_timeout(left) else { return Ok(None) };
            let bytes = sample.payload().to_bytes();
            if let Some(body) = bytes.get(CDR_LE.len()..) {
                if let Ok((m, _)) = cdr_encoding::from_bytes::<JointState, LittleEndian>(body) {
                    return Ok(m.header.stamp.as_ns());
                }
            }
        }
    }
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    sorted.get(((sorted.len() as f64 - 1.0) * q).round() as usize).copied().unwrap_or(f64::NAN)
}

fn measure(link: &mut dyn Link, args: &Args) -> Result<Vec<f64>, String> {
    let step_ns = 1_000_000;
    let mut times = Vec::with_capacity(args.rounds as usize);
    let timeout = Duration::from_millis(args.timeout_ms);
    for k in 0..args.warmup + args.rounds {
        let want = k * step_ns;
        let odom =
            Odometry { header: Header { stamp: Time::from_ns(want), frame_id: "odom".into() }, child_frame_id: "base_link".into(), ..Odometry::default() };
        let sent = Instant::now();
        link.send(&odom)?;
        // The first answer may take discovery's time: the odometry is sent again until it comes.
        let mut resend = sent + Duration::from_millis(200);
        let deadline = sent + timeout;
        loop {
            match link.receive(resend.min(deadline))? {
                Some(ns) if ns == want => break,
                Some(_) => continue,
                None if Instant::now() >= deadline => return Err(format!("no answer to step {k} within {} ms", timeout.as_millis())),
                None => {
                    link.send(&odom)?;
                    resend = Instant::now() + Duration::from_millis(200);
                }
            }
        }
        if k >= args.warmup {
            times.push(sent.elapsed().as_secs_f64() * 1e6);
        }
    }
    Ok(times)
}

fn main() -> ExitCode {
    let args = Args::parse();
    let link: Result<Box<dyn Link>, String> = match &args.via_zenoh {
        None => Dds::open(args.domain_id).map(|l| Box::new(l) as Box<dyn Link>),
        Some(endpoint) => Bridge::open(endpoint).map(|l| Box::new(l) as Box<dyn Link>),
    };
    let result = link.and_then(|mut l| measure(l.as_mut(), &args));
    match result {
        Ok(mut times) => {
            times.sort_by(f64::total_cmp);
            let mean = times.iter().sum::<f64>() / times.len().max(1) as f64;
            let report = serde_json::json!({
                "link": if args.via_zenoh.is_some() { "zenoh-plugin-ros2dds" } else { "ros2-client" },
                "rounds": times.len(),
                "round_trip_us": {"mean": mean, "p50": quantile(&times, 0.5), "p90": quantile(&times, 0.9), "p99": quantile(&times, 0.99), "max": quantile(&times, 1.0)},
            });
            println!("{report}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("ros2-latency: {e}");
            ExitCode::from(1)
        }
    }
}
