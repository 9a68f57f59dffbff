//! One small trait for every transport: send bytes to the peer, receive bytes with a timeout.
//! Each node owns one endpoint: the plant sends on "state" and receives on "command", the
//! controller the other way round.

pub mod channel;
pub mod iceoryx;
pub mod zenoh;

use quadhil_scenario::{Scenario, TransportKind, ZenohMode};
use std::time::{Duration, Instant};

/// How long a receiver polls before it blocks in the kernel. A lockstep peer answers within a
/// few microseconds of work, and a blocked thread costs 30-40 us to wake on this VM (two per
/// round trip): spinning that long first keeps both sides on their cores. A peer slower than
/// this (a learning update, a remote controller) finds the receiver blocked, as before.
pub const SPIN: Duration = Duration::from_micros(50);

/// What a transport can fail at; each is one kind of end (`exit`).
#[derive(Debug)]
pub enum TransportError {
    /// This node's end could not be opened (a config, a name, a port in use, a router not up).
    Open(String),
    /// No peer appeared in time.
    NoPeer(String),
    /// A message could not be sent (the peer's end is gone; a message too large).
    Send(String),
    /// Receiving failed: the link is broken.
    Receive(String),
}

impl TransportError {
    pub fn exit(&self) -> quadhil_sim::Exit {
        match self {
            TransportError::Open(_) => quadhil_sim::Exit::Other,
            TransportError::NoPeer(_) | TransportError::Send(_) | TransportError::Receive(_) => quadhil_sim::Exit::PeerSilent,
        }
    }
}

impl std::fmt::Display for TransportError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TransportError::Open(e) | TransportError::NoPeer(e) | TransportError::Send(e) | TransportError::Receive(e) => f.write_str(e),
        }
    }
}

impl std::error::Error for TransportError {}

impl From<TransportError> for quadhil_sim::RunError {
    fn from(e: TransportError) -> quadhil_sim::RunError {
        quadhil_sim::RunError::new(e.exit(), e.to_string())
    }
}

/// Polls `try_take` for up to `SPIN` (or `timeout`, if shorter); what it found, if anything.
pub fn spin<T>(timeout: Duration, mut try_take: impl FnMut() -> Result<Option<T>, TransportError>) -> Result<Option<T>, TransportError> {
    let start = Instant::now();
    let limit = SPIN.min(timeout);
    loop {
        if let Some(m) = try_take()? {
            return Ok(Some(m));
        }
        if start.elapsed() >= limit {
            return Ok(None);
        }
        std::hint::spin_loop();
    }
}

pub trait Transport {
    /// Blocks until the peer's receiving side exists (so nothing sent is lost), or fails after
    /// `timeout`.
    fn wait_for_peer(&mut self, timeout: Duration) -> Result<(), TransportError>;
    fn send(&mut self, message: &[u8]) -> Result<(), TransportError>;
    /// The next message, or None if none arrived within `timeout`.
    fn recv(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TransportError>;
    fn name(&self) -> String;
    /// The zenoh session under this transport, if there is one: the plant's telemetry is
    /// published on it.
    fn zenoh(&self) -> Option<::zenoh::Session> {
        None
    }
}

/// Which way a node faces.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Side {
    Plant,
    Controller,
}

impl Side {
    /// (topic we send on, topic we receive on)
    pub fn topics(self, session: &str) -> (String, String) {
        let state = format!("quadhil/{session}/state");
        let command = format!("quadhil/{session}/command");
        match self {
            Side::Plant => (state, command),
            Side::Controller => (command, state),
        }
    }
}

/// Opens this node's end of the scenario's cross-process transport.
pub fn open(scenario: &Scenario, side: Side, session: &str) -> Result<Box<dyn Transport>, TransportError> {
    let t = &scenario.transport;
    match t.kind {
        TransportKind::Direct | TransportKind::InProcess => {
            Err(TransportError::Open(format!("{} runs plant and controller in one process: nothing to open", t.kind)))
        }
        TransportKind::Iceoryx2 => Ok(Box::new(iceoryx::IceoryxTransport::open(side, session, t.iceoryx2.wait)?)),
        TransportKind::Zenoh => {
            let mode = match t.zenoh.mode {
                ZenohMode::Peer => zenoh::Endpoints::Peer { endpoint: t.zenoh.endpoint.clone() },
                ZenohMode::Client => zenoh::Endpoints::Client { router: t.zenoh.router.clone() },
            };
            let patience = Duration::from_millis(t.timeout_ms);
            if let Some(w) = t.zenoh.link_warning() {
                let who = if side == Side::Plant { "plant" } else { "controller" };
                eprintln!("{who}: warning: {w}");
            }
            Ok(Box::new(zenoh::ZenohTransport::open(side, session, &mode, t.zenoh.config_file.as_deref(), t.zenoh.shared_memory, patience)?))
        }
    }
}
