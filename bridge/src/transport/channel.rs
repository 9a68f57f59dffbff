//! In-process transport: two std channels between threads. The reference the others must match.
//! A receiver spins (`transport::SPIN`) before it blocks: a sender then finds no thread to wake,
//! and a lockstep step costs its work, not two kernel wake-ups.

use super::{Transport, TransportError};
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError, Sender, TryRecvError};
use std::time::Duration;

pub struct ChannelTransport {
    tx: Sender<Vec<u8>>,
    rx: Receiver<Vec<u8>>,
    name: &'static str,
}

/// A connected pair: (plant end, controller end).
pub fn pair() -> (ChannelTransport, ChannelTransport) {
    let (to_controller, from_plant) = channel();
    let (to_plant, from_controller) = channel();
    (
        ChannelTransport { tx: to_controller, rx: from_controller, name: "in-process (plant)" },
        ChannelTransport { tx: to_plant, rx: from_plant, name: "in-process (controller)" },
    )
}

impl Transport for ChannelTransport {
    fn wait_for_peer(&mut self, _timeout: Duration) -> Result<(), TransportError> {
        Ok(())
    }

    fn send(&mut self, message: &[u8]) -> Result<(), TransportError> {
        self.tx.send(message.to_vec()).map_err(|_| TransportError::Send("the peer thread has gone".into()))
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TransportError> {
        let gone = || TransportError::Receive("the peer thread has gone".into());
        let start = std::time::Instant::now();
        let polled = super::spin(timeout, || match self.rx.try_recv() {
            Ok(m) => Ok(Some(m)),
            Err(TryRecvError::Empty) => Ok(None),
            Err(TryRecvError::Disconnected) => Err(gone()),
        })?;
        if polled.is_some() {
            return Ok(polled);
        }
        // What is left of `timeout` after the spin: a free-running plant's deadline is this.
        match self.rx.recv_timeout(timeout.saturating_sub(start.elapsed())) {
            Ok(m) => Ok(Some(m)),
            Err(RecvTimeoutError::Timeout) => Ok(None),
            Err(RecvTimeoutError::Disconnected) => Err(gone()),
        }
    }

    fn name(&self) -> String {
        self.name.into()
    }
}
