//! iceoryx2 transport: publish-subscribe over shared memory, plus an event per direction so the
//! receiver can block instead of polling. Two wait modes: block on the event, or spin a little
//! first (lowest latency). Dead nodes of a crashed run are cleaned up when the next node starts
//! (iceoryx2's `cleanup_dead_nodes_on_creation`, on by default).

use super::{Side, Transport, TransportError};
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use quadhil_scenario::WaitMode as Wait;
use std::time::{Duration, Instant};

const MAX_MESSAGE: usize = 512;

pub struct IceoryxTransport {
    publisher: Publisher<ipc::Service, [u8], ()>,
    subscriber: Subscriber<ipc::Service, [u8], ()>,
    notifier: Notifier<ipc::Service>,
    listener: Listener<ipc::Service>,
    tx_service: PubSubFactory<ipc::Service, [u8], ()>,
    tx_event: EventFactory<ipc::Service>,
    _node: Node<ipc::Service>,
    wait: Wait,
}

/// iceoryx2's default root, shared by every user of a host; the first user's directories are
/// owner-only (0750), so a second user could not run at all. Each user gets a root and a file
/// prefix of their own instead (`/tmp/iceoryx2-<uid>/`, `/dev/shm/iox2_<uid>_*`), unless a config
/// file of iceoryx2's own set another root.
const DEFAULT_ROOT: &str = "/tmp/iceoryx2/";

/// The iceoryx2 config every node of this user uses (docs/PROTOCOL.md, "iceoryx2").
pub fn config() -> Result<Config, TransportError> {
    let mut c = Config::global_config().clone();
    if c.global.root_path().as_bytes() == DEFAULT_ROOT.as_bytes() {
        let uid = nix::unistd::getuid();
        let root = format!("/tmp/iceoryx2-{uid}/");
        c.global.set_root_path(&Path::new(root.as_bytes()).map_err(|e| TransportError::Open(format!("iceoryx2 root {root}: {e:?}")))?);
        let prefix = format!("iox2_{uid}_");
        c.global.prefix = FileName::new(prefix.as_bytes()).map_err(|e| TransportError::Open(format!("iceoryx2 prefix {prefix}: {e:?}")))?;
    }
    Ok(c)
}

fn name(s: &str) -> Result<ServiceName, TransportError> {
    ServiceName::new(s).map_err(|e| TransportError::Open(format!("iceoryx2 service name {s:?}: {e:?}")))
}

impl IceoryxTransport {
    pub fn open(side: Side, session: &str, wait: Wait) -> Result<Self, TransportError> {
        let open = |e: String| TransportError::Open(e);
        // Its default config notice is noise here; real problems come back as errors.
        set_log_level_from_env_or(LogLevel::Error);
        let node = NodeBuilder::new().config(&config()?).create::<ipc::Service>().map_err(|e| open(format!("iceoryx2 node: {e:?}")))?;
        let (tx, rx) = side.topics(session);
        let pubsub = |topic: &str| {
            node.service_builder(&name(topic)?)
                .publish_subscribe::<[u8]>()
                .subscriber_max_buffer_size(8)
                .history_size(0)
                .open_or_create()
                .map_err(|e| open(format!("iceoryx2 service {topic}: {e:?}")))
        };
        let event = |topic: &str| {
            let topic = format!("{topic}/event");
            node.service_builder(&name(&topic)?).event().open_or_create().map_err(|e| open(format!("iceoryx2 event {topic}: {e:?}")))
        };
        let tx_service = pubsub(&tx)?;
        let rx_service = pubsub(&rx)?;
        let tx_event = event(&tx)?;
        let rx_event = event(&rx)?;
        let publisher =
            tx_service.publisher_builder().initial_max_slice_len(MAX_MESSAGE).create().map_err(|e| open(format!("iceoryx2 publisher {tx}: {e:?}")))?;
        let subscriber = rx_service.subscriber_builder().create().map_err(|e| open(format!("iceoryx2 subscriber {rx}: {e:?}")))?;
        let notifier = tx_event.notifier_builder().create().map_err(|e| open(format!("iceoryx2 notifier: {e:?}")))?;
        let listener = rx_event.listener_builder().create().map_err(|e| open(format!("iceoryx2 listener: {e:?}")))?;
        Ok(IceoryxTransport { publisher, subscriber, notifier, listener, tx_service, tx_event, _node: node, wait })
    }

    fn try_take(&mut self) -> Result<Option<Vec<u8>>, TransportError> {
        match self.subscriber.receive().map_err(|e| TransportError::Receive(format!("iceoryx2 receive: {e:?}")))? {
            Some(sample) => Ok(Some(sample.payload().to_vec())),
            None => Ok(None),
        }
    }
}

impl Transport for IceoryxTransport {
    fn wait_for_peer(&mut self, timeout: Duration) -> Result<(), TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            let subscribers = self.tx_service.dynamic_config().number_of_subscribers();
            let listeners = self.tx_event.dynamic_config().number_of_listeners();
            if subscribers >= 1 && listeners >= 1 {
                return Ok(());
            }
            if Instant::now() >= deadline {
                return Err(TransportError::NoPeer(format!("no peer subscribed within {timeout:?} ({subscribers} subscribers, {listeners} listeners)")));
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    fn send(&mut self, message: &[u8]) -> Result<(), TransportError> {
        let failed = |e: String| TransportError::Send(e);
        if message.len() > MAX_MESSAGE {
            return Err(failed(format!("message of {} bytes exceeds {MAX_MESSAGE}", message.len())));
        }
        let sample = self.publisher.loan_slice_uninit(message.len()).map_err(|e| failed(format!("iceoryx2 loan: {e:?}")))?;
        let sample = sample.write_from_slice(message);
        sample.send().map_err(|e| failed(format!("iceoryx2 send: {e:?}")))?;
        self.notifier.notify().map_err(|e| failed(format!("iceoryx2 notify: {e:?}")))?;
        Ok(())
    }

    fn recv(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TransportError> {
        let deadline = Instant::now() + timeout;
        if self.wait == Wait::SpinThenBlock {
            if let Some(m) = super::spin(timeout, || self.try_take())? {
                return Ok(Some(m));
            }
        }
        loop {
            if let Some(m) = self.try_take()? {
                return Ok(Some(m));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            // Wakes on the peer's notify; the sample is then already in our buffer. A signal
            // (SIGSTOP/SIGCONT from Ctrl-Z and fg, a debugger, a cgroup freezer) interrupts the
            // wait: that is no error, wait again for what is left.
            match self.listener.timed_wait(|_| {}, deadline - now) {
                Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
                Err(e) => return Err(TransportError::Receive(format!("iceoryx2 wait: {e:?}"))),
            }
        }
    }

    fn name(&self) -> String {
        match self.wait {
            Wait::Event => "iceoryx2 (event wait)".into(),
            Wait::SpinThenBlock => "iceoryx2 (spin then block)".into(),
        }
    }
}
