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

/// Polls `try_take` for up to `SPIN` (or `timeout`, if shorter); what it found, if anything.
pub fn spin<T>(timeout: Duration, mut try_take: impl FnMut() -> Result<Option<T>, String>) -> Result<Option<T>, String> {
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
    fn wait_for_peer(&mut self, timeout: Duration) -> Result<(), String>;
    fn send(&mut self, message: &[u8]) -> Result<(), String>;
    /// The next message, or None if none arrived within `timeout`.
    fn recv(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, String>;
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
pub fn open(scenario: &Scenario, side: Side, session: &str) -> Result<Box<dyn Transport>, String> {
    let t = &scenario.transport;
    match t.kind {
        TransportKind::Direct | TransportKind::InProcess => Err(format!("{} runs plant and controller in one process: nothing to open", t.kind)),
        TransportKind::Iceoryx2 => Ok(Box::new(iceoryx::IceoryxTransport::open(side, session, t.iceoryx2.wait)?)),
        TransportKind::Zenoh => {
            let mode = match t.zenoh.mode {
                ZenohMode::Peer => zenoh::Endpoints::Peer { endpoint: t.zenoh.endpoint.clone() },
                ZenohMode::Client => zenoh::Endpoints::Client { router: t.zenoh.router.clone() },
            };
            let patience = Duration::from_millis(t.timeout_ms);
            Ok(Box::new(zenoh::ZenohTransport::open(side, session, &mode, t.zenoh.config_file.as_deref(), t.zenoh.shared_memory, patience)?))
        }
    }
}
