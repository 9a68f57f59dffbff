//! The scenario file's sections, as serde reads them.

pub use quadhil_controller::learning::Scheme;
use quadhil_controller::trajectory::Path;
use quadrotor::disturbance::Wind;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// The path to follow (kind = helix | hover | circle | figure8 | step).
    pub trajectory: Path,
    #[serde(default)]
    pub heading: Heading,
    pub timing: Timing,
    #[serde(default)]
    pub disturbance: Disturbance,
    /// FMU parameter overrides by FMU variable name (mass, inertia, thrust_coefficient, ...).
    #[serde(default)]
    pub plant: PlantSpec,
    #[serde(default)]
    pub controller: ControllerSpec,
    pub learning: LearningSpec,
    /// What the controller measures of the plant (default: perfect sensors).
    #[serde(default, skip_serializing_if = "SensorSpec::is_ideal")]
    pub sensor: SensorSpec,
    /// How late the plant applies the controller's commands (default: at once).
    #[serde(default, skip_serializing_if = "ActuatorSpec::is_ideal")]
    pub actuator: ActuatorSpec,
    #[serde(default)]
    pub transport: TransportSpec,
    #[serde(default)]
    pub output: OutputSpec,
}

/// psi_d(t) = psi + psi_rate t.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Heading {
    #[serde(default)]
    pub psi: f64,
    #[serde(default)]
    pub psi_rate: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Timing {
    /// Trial length [s].
    pub duration: f64,
    /// Control and communication step [s].
    pub step: f64,
}

/// The variants without parameters are written `{}`: serde's deny_unknown_fields does not
/// reach unit variants of an internally tagged enum, and a key such as `force` under
/// `kind = "none"` must be refused, not ignored.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Disturbance {
    None {},
    /// The paper's wind, section 5.
    PaperWind {},
    /// A constant world-frame force [N].
    Constant {
        force: [f64; 3],
    },
    /// Seeded turbulence around `mean`, rms `intensity` [N] per axis, up to `bandwidth` [rad/s];
    /// the same in every trial.
    Gust {
        seed: u64,
        #[serde(default)]
        mean: [f64; 3],
        intensity: f64,
        #[serde(default = "default_gust_bandwidth")]
        bandwidth: f64,
    },
}

impl Default for Disturbance {
    fn default() -> Self {
        Disturbance::None {}
    }
}

fn default_gust_bandwidth() -> f64 {
    5.0
}

impl Disturbance {
    /// The runtime form the plant uses.
    pub fn wind(&self) -> Wind {
        match self {
            Disturbance::None {} => Wind::None,
            Disturbance::PaperWind {} => Wind::Paper,
            Disturbance::Constant { force } => Wind::Constant(*force),
            Disturbance::Gust { seed, mean, intensity, bandwidth } => quadrotor::disturbance::gust(*seed, *mean, *intensity, *bandwidth, 24),
        }
    }
}

/// A scalar or an array parameter value.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ParamValue {
    Scalar(f64),
    Array(Vec<f64>),
}

impl ParamValue {
    pub fn values(&self) -> Vec<f64> {
        match self {
            ParamValue::Scalar(v) => vec![*v],
            ParamValue::Array(v) => v.clone(),
        }
    }
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct PlantSpec(pub BTreeMap<String, ParamValue>);

impl PlantSpec {
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

/// Controller settings; anything left out keeps the defaults of docs/MODEL.md.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSpec {
    #[serde(default)]
    pub scheme: Scheme,
    /// Backstepping (k1, k2) for x, y, z.
    pub position_gains: Option<[f64; 2]>,
    /// Backstepping (k1, k2) for roll and pitch.
    pub attitude_gains: Option<[f64; 2]>,
    /// Backstepping (k1, k2) for yaw.
    pub yaw_gains: Option<[f64; 2]>,
    pub max_tilt_deg: Option<f64>,
    /// Command filter bandwidth [rad/s].
    pub command_filter: Option<f64>,
    /// Base learning rate per channel (x, y, z, psi, theta, phi).
    pub base_rate: Option<[f64; 6]>,
    /// Largest fuzzy increment per channel.
    pub fuzzy_rate: Option<[f64; 6]>,
    /// Zero-phase Q-filter cut-off [Hz]; 0 switches it off.
    pub q_filter_hz: Option<f64>,
    /// "centroid" or "weighted-average".
    pub defuzzification: Option<quadhil_controller::fuzzy::Defuzzification>,
    /// The fuzzy sets' shape: { input_scale = 1.0, output_peaks = [0.0, 0.5, 1.0] }.
    pub fuzzy_sets: Option<quadhil_controller::fuzzy::FuzzySets>,
    /// "table-2" (the paper's) or "noise-floor" (ours: the rate falls as the error nears its noise floor).
    pub fuzzy_law: Option<quadhil_controller::fuzzy::FuzzyLaw>,
    pub learned_initial_trim: Option<bool>,
    /// Anticipation per channel [steps].
    pub shift: Option<[usize; 6]>,
    /// Where eq 18's de comes from: "measured" (velocities, Euler rates) or "differenced".
    pub error_rate: Option<quadhil_controller::learning::ErrorRate>,
    /// The rates hold for this many updates, then are scaled by later_rate.
    pub fast_updates: Option<u32>,
    pub later_rate: Option<f64>,
    /// Norm-optimal scheme: the input-change weight r relative to each channel's squared
    /// steady-state gain (slow errors shrink by weight / (1 + weight) per trial).
    pub norm_optimal_weight: Option<f64>,
    /// Norm-optimal scheme: the error weight of the trial's last `norm_optimal_terminal_steps`
    /// samples, which the learned input reaches least (1: as every other sample).
    pub norm_optimal_terminal_weight: Option<f64>,
    pub norm_optimal_terminal_steps: Option<u32>,
    /// The sensor delay the controller believes in [steps] (the [sensor] section says what it
    /// is): it learns from the error against the reference that many steps back.
    pub sensor_delay_steps: Option<usize>,
    /// Add the actuator delay each trial shows (reported rotor speeds against the commands) to
    /// the learning shift (the estimate is made and reported either way).
    pub estimate_actuator_delay: Option<bool>,
    /// `[controller.estimator]`: a Kalman filter between sensors and loop (kind = "kalman") and
    /// the noise it assumes; left out, the loop uses the measurement as it comes.
    pub estimator: Option<quadhil_controller::estimator::EstimatorConfig>,
    /// The controller's own model of the vehicle, by FMU parameter name (mass, inertia, ...):
    /// what it believes, which need not be what `[plant]` is. Left out: the FMU's defaults
    /// (Table 1), whatever `[plant]` says.
    #[serde(default, skip_serializing_if = "PlantSpec::is_empty")]
    pub model: PlantSpec,
}

/// The sensors: Gaussian noise (standard deviations), a position bias and a delay. Seeded: the
/// same scenario gives the same noise on every run and every transport (different per trial).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSpec {
    #[serde(default)]
    pub seed: u64,
    /// [m]
    #[serde(default)]
    pub position_noise: f64,
    /// [m/s]
    #[serde(default)]
    pub velocity_noise: f64,
    /// [rad]
    #[serde(default)]
    pub attitude_noise: f64,
    /// [rad/s]
    #[serde(default)]
    pub rate_noise: f64,
    /// [m], added to every position measurement
    #[serde(default)]
    pub position_bias: [f64; 3],
    /// The controller measures the state of this many steps ago.
    #[serde(default)]
    pub delay_steps: usize,
}

impl SensorSpec {
    pub fn is_ideal(&self) -> bool {
        *self == SensorSpec::default()
    }
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorSpec {
    /// A command acts this many steps after it was sent.
    #[serde(default)]
    pub delay_steps: usize,
}

impl ActuatorSpec {
    pub fn is_ideal(&self) -> bool {
        *self == ActuatorSpec::default()
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearningSpec {
    pub iterations: u32,
    /// Eq 21: stop once the max position error of a trial is below epsilon [m].
    pub epsilon: Option<f64>,
}

/// Where the plant runs and how the controller reaches it. serde and clap derive the same
/// kebab-case names (`direct`, `in-process`, `iceoryx2`, `zenoh`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum TransportKind {
    /// The dynamics called directly, no FMI, one thread: the fastest, and the reference.
    #[default]
    Direct,
    /// quadrotor.fmu hosted through the `fmi` crate, the controller in a second thread of the
    /// same process, the lockstep over channels.
    InProcess,
    /// Plant and controller nodes as two processes over iceoryx2 shared memory (same host).
    Iceoryx2,
    /// Plant and controller nodes over zenoh, peer to peer or through a router (any hosts).
    Zenoh,
}

/// Displays a value by the name clap derives for it (the same kebab-case serde writes).
macro_rules! display_by_value_name {
    ($($t:ty),*) => {$(
        impl std::fmt::Display for $t {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                match clap::ValueEnum::to_possible_value(self) {
                    Some(v) => f.write_str(v.get_name()),
                    None => write!(f, "{self:?}"),
                }
            }
        }
    )*};
}

display_by_value_name!(TransportKind, ZenohMode, WaitMode);

impl TransportKind {
    /// Whether the plant and the controller are separate processes.
    pub fn is_cross_process(self) -> bool {
        matches!(self, TransportKind::Iceoryx2 | TransportKind::Zenoh)
    }
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ZenohMode {
    /// Plant and controller talk directly; the plant listens, the controller connects.
    #[default]
    Peer,
    /// Both connect to a router (zenohd) at `router`.
    Client,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ZenohSpec {
    #[serde(default)]
    pub mode: ZenohMode,
    /// Peer mode: where the plant listens and the controller connects.
    #[serde(default = "default_peer_endpoint")]
    pub endpoint: String,
    /// Client mode: the router's endpoint.
    #[serde(default = "default_router")]
    pub router: String,
    /// A zenoh JSON5 config file to start from (explicit endpoints above still apply).
    pub config_file: Option<String>,
    /// Both nodes on one host: every lockstep message through zenoh's shared memory (the link
    /// carries only the notification). Off by default, and zenoh's shared memory stays off in
    /// every other session: docs/BENCHMARKS.md measured it no faster for messages this small.
    #[serde(default)]
    pub shared_memory: bool,
    /// A plain (tcp/) link to another host, which anyone on that network can read and forge:
    /// refused unless this says it is meant (`--insecure`). Loopback and Unix sockets need no
    /// such word; tls/ and quic/ are the secure links.
    #[serde(default)]
    pub insecure: bool,
    /// A `quadhil lab-certs` folder: the launcher gives vehicle K's plant node the bundle
    /// LAB/plant-vK and its controller LAB/controller-vK (client mode, through the lab's router).
    pub lab: Option<String>,
}

impl ZenohSpec {
    /// The endpoint the lockstep travels over: the plant's in peer mode, the router's in client
    /// mode.
    pub fn link(&self) -> &str {
        match self.mode {
            ZenohMode::Peer => &self.endpoint,
            ZenohMode::Client => &self.router,
        }
    }

    /// Whether the link is unencrypted and unauthenticated (tcp/ or udp/, as opposed to tls/,
    /// quic/ or a Unix socket).
    pub fn is_plain(&self) -> bool {
        matches!(self.link().split_once('/').map(|(proto, _)| proto), Some("tcp" | "udp"))
    }

    /// Whether the link stays on this host (127.0.0.0/8, ::1, localhost, a Unix socket).
    pub fn is_local(&self) -> bool {
        let Some((proto, rest)) = self.link().split_once('/') else { return false };
        if proto == "unixsock-stream" {
            return true;
        }
        let host = rest.rsplit_once(':').map_or(rest, |(h, _)| h);
        let host = host.trim_start_matches('[').trim_end_matches(']');
        host.eq_ignore_ascii_case("localhost") || host.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback())
    }

    /// What is wrong with the link, said at run time and listed in summary.json: what a plain
    /// link lets anyone who can reach it do, or that zenoh 1.10.2's tls/ link is the one that
    /// crashed under load (None on quic/, a Unix socket or shared memory).
    pub fn link_warning(&self) -> Option<String> {
        if self.is_plain() {
            let who = if self.is_local() { "any process on this host" } else { "anyone on the network who can reach it" };
            return Some(format!(
                "the zenoh link {} is plain TCP: {who} can read every State and Command of this run, learn its key from them, and inject or forge messages; use quic/ with a lab bundle (quadhil lab-certs, docs/SECURITY.md)",
                self.link()
            ));
        }
        self.link().starts_with("tls/").then(|| {
            format!(
                "the zenoh link {} is tls/: stock zenoh-link-tls 1.10.2 shares one stream between its reader and writer (upstream zenoh issue 2557) and crashed under an authenticated client's flood; this build's nodes carry a patched link (vendor/zenoh-link-tls), but a stock zenohd does not (run the router as zenoh-router --config); quic/ with the same certificates needs no patch (docs/SECURITY.md)",
                self.link()
            )
        })
    }
}

fn default_peer_endpoint() -> String {
    "tcp/127.0.0.1:7461".into()
}

fn default_router() -> String {
    "tcp/127.0.0.1:7447".into()
}

impl Default for ZenohSpec {
    fn default() -> Self {
        ZenohSpec {
            mode: ZenohMode::Peer,
            endpoint: default_peer_endpoint(),
            router: default_router(),
            config_file: None,
            shared_memory: false,
            insecure: false,
            lab: None,
        }
    }
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum WaitMode {
    /// Block on an iceoryx2 event (lowest CPU use).
    #[default]
    Event,
    /// Spin a while, then block (lowest latency).
    #[value(alias = "spin")]
    SpinThenBlock,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Iceoryx2Spec {
    #[serde(default)]
    pub wait: WaitMode,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransportSpec {
    #[serde(default)]
    pub kind: TransportKind,
    /// A peer silent this long ends the run with an error [ms].
    #[serde(default = "default_timeout_ms")]
    pub timeout_ms: u64,
    #[serde(default)]
    pub zenoh: ZenohSpec,
    #[serde(default)]
    pub iceoryx2: Iceoryx2Spec,
}

fn default_timeout_ms() -> u64 {
    5_000
}

impl Default for TransportSpec {
    fn default() -> Self {
        TransportSpec { kind: TransportKind::Direct, timeout_ms: default_timeout_ms(), zenoh: ZenohSpec::default(), iceoryx2: Iceoryx2Spec::default() }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputSpec {
    /// Where run directories go.
    #[serde(default = "default_output_dir")]
    pub dir: String,
    /// Keep every n-th sample in the trace files.
    #[serde(default = "default_decimation")]
    pub decimation: u32,
}

fn default_output_dir() -> String {
    "runs".into()
}

fn default_decimation() -> u32 {
    10
}

impl Default for OutputSpec {
    fn default() -> Self {
        OutputSpec { dir: default_output_dir(), decimation: default_decimation() }
    }
}
