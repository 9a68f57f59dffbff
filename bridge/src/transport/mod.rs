//! One small trait for every transport: send bytes to the peer, receive bytes with a timeout.
//! Each node owns one endpoint: the plant sends on "state" and receives on "command", the
//! controller the other way round.

pub mod channel;
pub mod iceoryx;
pub mod zenoh;

use std::time::Duration;

pub trait Transport {
    /// Blocks until the peer's receiving side exists (so nothing sent is lost), or fails after
    /// `timeout`.
    fn wait_for_peer(&mut self, timeout: Duration) -> Result<(), String>;
    fn send(&mut self, message: &[u8]) -> Result<(), String>;
    /// The next message, or None if none arrived within `timeout`.
    fn recv(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, String>;
    fn name(&self) -> String;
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
