//! zenoh transport: pub/sub with explicit endpoints and scouting off. Peer mode (the plant
//! listens, the controller connects) or client mode through a router (zenohd). Sync API only:
//! zenoh runs its own runtime threads, we never start tokio.

use super::{Side, Transport, TransportError};
use std::time::{Duration, Instant};
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::Sample;
use zenoh::{Session, Wait};

/// Where a node's zenoh session connects or listens.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Endpoints {
    /// Plant listens on `endpoint`, the controller connects to it.
    Peer { endpoint: String },
    /// Both connect to a router.
    Client { router: String },
}

pub struct ZenohTransport {
    // Field order matters for drop: ports before the session.
    publisher: Publisher<'static>,
    subscriber: Subscriber<FifoChannelHandler<Sample>>,
    session: Session,
    name: String,
}

pub fn set(config: &mut zenoh::Config, key: &str, value: &str) -> Result<(), TransportError> {
    config.insert_json5(key, value).map_err(|e| TransportError::Open(format!("zenoh config {key} = {value}: {e}")))
}

/// The zenoh config file `base` (TLS, credentials), or zenoh's defaults; zenoh's shared memory
/// off, whatever the file says (the lockstep turns it on only where the scenario asks, see
/// [`config`]): a session that accepts shared-memory buffers takes them from any peer.
pub fn base_config(base: Option<&str>) -> Result<zenoh::Config, TransportError> {
    let mut c = match base {
        Some(path) => {
            let mut c = zenoh::Config::from_file(path).map_err(|e| TransportError::Open(format!("zenoh config file {path}: {e}")))?;
            relative_to_file(&mut c, path)?;
            c
        }
        None => zenoh::Config::default(),
    };
    set(&mut c, "transport/shared_memory/enabled", "false")?;
    Ok(c)
}

/// The config keys that name files.
const FILE_KEYS: [&str; 6] = [
    "transport/link/tls/root_ca_certificate",
    "transport/link/tls/listen_private_key",
    "transport/link/tls/listen_certificate",
    "transport/link/tls/connect_private_key",
    "transport/link/tls/connect_certificate",
    "transport/auth/usrpwd/dictionary_file",
];

/// File names in a config file are relative to that file, not to the working directory, so
/// that a lab bundle (`quadhil lab-certs`) works wherever it is copied.
fn relative_to_file(c: &mut zenoh::Config, file: &str) -> Result<(), TransportError> {
    let dir = std::path::Path::new(file).parent().unwrap_or(std::path::Path::new(""));
    for key in FILE_KEYS {
        let Ok(json) = c.get_json(key) else { continue };
        let Ok(Some(name)) = serde_json::from_str::<Option<String>>(&json) else { continue };
        if std::path::Path::new(&name).is_relative() {
            let full = serde_json::to_string(&dir.join(&name).display().to_string())
                .map_err(|e| TransportError::Open(format!("zenoh config file {file}: {key}: {e}")))?;
            c.insert_json5(key, &full).map_err(|e| TransportError::Open(format!("zenoh config file {file}: {key}: {e}")))?;
        }
    }
    Ok(())
}

pub fn config(side: Side, mode: &Endpoints, base: Option<&str>, shared_memory: bool) -> Result<zenoh::Config, TransportError> {
    let mut c = base_config(base)?;
    if shared_memory {
        set(&mut c, "transport/shared_memory/enabled", "true")?;
        // Set up when the session opens, not at the first message (which would be late), and
        // used for every message: ours are 56 and 152 bytes, below zenoh's default threshold.
        set(&mut c, "transport/shared_memory/mode", r#""init""#)?;
        set(&mut c, "transport/shared_memory/transport_optimization/enabled", "true")?;
        set(&mut c, "transport/shared_memory/transport_optimization/message_size_threshold", "1")?;
    }
    set(&mut c, "scouting/multicast/enabled", "false")?;
    set(&mut c, "scouting/gossip/enabled", "false")?;
    // Retry fast when the other side is not up yet (the default waits 1, 2, 4 s...).
    set(&mut c, "connect/retry", r#"{ period_init_ms: 20, period_max_ms: 200, period_increase_factor: 1.5 }"#)?;
    match mode {
        Endpoints::Peer { endpoint } => {
            set(&mut c, "mode", r#""peer""#)?;
            let quoted = format!(r#"["{endpoint}"]"#);
            match side {
                Side::Plant => {
                    set(&mut c, "listen/endpoints", &quoted)?;
                    set(&mut c, "connect/endpoints", "[]")?;
                }
                Side::Controller => {
                    set(&mut c, "listen/endpoints", "[]")?;
                    set(&mut c, "connect/endpoints", &quoted)?;
                }
            }
            // Both peers agree on the low-latency transport (no fragmentation; our messages are small).
            set(&mut c, "transport/unicast/lowlatency", "true")?;
            set(&mut c, "transport/unicast/qos/enabled", "false")?;
        }
        Endpoints::Client { router } => {
            set(&mut c, "mode", r#""client""#)?;
            set(&mut c, "connect/endpoints", &format!(r#"["{router}"]"#))?;
        }
    }
    Ok(c)
}

impl ZenohTransport {
    /// In client mode a router that is not up yet is retried until `patience` runs out.
    pub fn open(
        side: Side,
        session_name: &str,
        mode: &Endpoints,
        config_file: Option<&str>,
        shared_memory: bool,
        patience: Duration,
    ) -> Result<Self, TransportError> {
        let deadline = Instant::now() + patience;
        let session = loop {
            let cfg = config(side, mode, config_file, shared_memory)?;
            match zenoh::open(cfg).wait() {
                Ok(s) => break s,
                Err(e) if Instant::now() >= deadline => return Err(TransportError::Open(format!("zenoh open ({mode:?}) for {patience:?}: {e}"))),
                Err(_) => std::thread::sleep(Duration::from_millis(100)),
            }
        };
        let (tx, rx) = side.topics(session_name);
        let publisher = session
            .declare_publisher(tx.clone())
            .congestion_control(CongestionControl::Block)
            .priority(Priority::RealTime)
            .express(true)
            .wait()
            .map_err(|e| TransportError::Open(format!("zenoh publisher {tx}: {e}")))?;
        let subscriber = session.declare_subscriber(rx.clone()).wait().map_err(|e| TransportError::Open(format!("zenoh subscriber {rx}: {e}")))?;
        let name = match mode {
            Endpoints::Peer { endpoint } => format!("zenoh peer {endpoint}"),
            Endpoints::Client { router } => format!("zenoh client via {router}"),
        };
        Ok(ZenohTransport { publisher, subscriber, session, name })
    }
}

impl Transport for ZenohTransport {
    fn wait_for_peer(&mut self, timeout: Duration) -> Result<(), TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            let matched = self.publisher.matching_status().wait().map_err(|e| TransportError::Receive(format!("zenoh matching status: {e}")))?.matching();
            if matched {
                return Ok(());
            }
            if Instant::now() >= deadline {
                return Err(TransportError::NoPeer(format!("no peer subscribed to {} within {timeout:?}", self.publisher.key_expr())));
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    fn send(&mut self, message: &[u8]) -> Result<(), TransportError> {
        self.publisher.put(message.to_vec()).wait().map_err(|e| TransportError::Send(format!("zenoh put: {e}")))
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TransportError> {
        // No spinning here (unlike the channel and iceoryx2): zenoh's own threads take the
        // message off the link after a kernel wake-up longer than `SPIN`, so a spin would only
        // burn the core they need (measured no faster, docs/BENCHMARKS.md).
        match self.subscriber.recv_timeout(timeout) {
            Ok(Some(sample)) => Ok(Some(sample.payload().to_bytes().into_owned())),
            Ok(None) => Ok(None),
            Err(e) => Err(TransportError::Receive(format!("zenoh receive: {e}"))),
        }
    }

    fn name(&self) -> String {
        self.name.clone()
    }

    fn zenoh(&self) -> Option<Session> {
        Some(self.session.clone())
    }
}
