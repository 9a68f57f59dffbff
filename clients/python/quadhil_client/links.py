"""The two links a controller can reach the plant node over, with one shape: `send(bytes)`,
`receive(timeout) -> bytes or None`, `close()`. docs/PROTOCOL.md ("Transports") says what each
must set; these set it.

- `ZenohLink`: zenoh (eclipse-zenoh 1.10.2), as a peer of the plant's listening endpoint or as
  a client of a router; the plant's messages arrive on quadhil/<session>/state, ours go to
  quadhil/<session>/command.
- `Iceoryx2Link`: shared memory on the plant's host (iceoryx2 0.10.x, the nodes' version), the
  same user: the nodes' root and prefix, `[u8]` slice services with history 0 and a subscriber
  buffer of 8, one event service per direction notified after each sample.
"""

import ctypes
import os
import queue
import time

from .protocol import MAX_MESSAGE

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7461"


def zenoh_config(endpoint=None, router=None, config_file=None):
    """A zenoh config for the plant: peer of its `endpoint` (default tcp/127.0.0.1:7461), or
    client of `router`; `config_file` (a lab bundle's, TLS and credentials) is the base."""
    import zenoh

    conf = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    if not config_file:
        conf.insert_json5("mode", '"client"' if router else '"peer"')
        conf.insert_json5("connect/endpoints", f'["{router or endpoint or DEFAULT_ENDPOINT}"]')
        conf.insert_json5("scouting/multicast/enabled", "false")
        if not router:
            # The plant's peer link is zenoh's low-latency transport without QoS: a peer
            # that does not say the same is not connected.
            conf.insert_json5("transport/unicast/lowlatency", "true")
            conf.insert_json5("transport/unicast/qos/enabled", "false")
    return conf


class ZenohLink:
    """Publishes on quadhil/<session>/command; the plant's messages queue up for `receive`."""

    def __init__(self, session, endpoint=None, router=None, config_file=None):
        import zenoh

        self._inbox = queue.Queue()
        self._zenoh = zenoh.open(zenoh_config(endpoint, router, config_file))
        prefix = f"quadhil/{session}"
        self._publisher = self._zenoh.declare_publisher(f"{prefix}/command")
        self._subscriber = self._zenoh.declare_subscriber(f"{prefix}/state", lambda sample: self._inbox.put(bytes(sample.payload)))

    def wait_for_plant(self, timeout):
        """zenoh delivers to a matched subscriber only: wait until the plant's is there (or
        `timeout` s: the Hello is repeated anyway)."""
        deadline = time.monotonic() + timeout
        while not self._publisher.matching_status.matching and time.monotonic() < deadline:
            time.sleep(0.01)

    def send(self, data):
        self._publisher.put(bytes(data))

    def receive(self, timeout):
        try:
            return self._inbox.get(timeout=max(timeout, 0.0))
        except queue.Empty:
            return None

    def close(self):
        self._zenoh.close()


class Iceoryx2Link:
    """A controller's end over shared memory: publishes on quadhil/<session>/command, reads
    quadhil/<session>/state. Needs the extra: pip install "quadhil_client[iceoryx2]"."""

    def __init__(self, session):
        import iceoryx2 as iox

        self._iox = iox
        iox.set_log_level_from_env_or(iox.LogLevel.Error)
        config = iox.config.global_config()
        uid = os.getuid()
        # The nodes' own root and prefix (the shared /tmp/iceoryx2/ is owner-only once used):
        # without these two the services are others, and the plant never hears a thing.
        config.global_cfg.root_path = iox.Path.new(f"/tmp/iceoryx2-{uid}/")
        config.global_cfg.prefix = iox.FileName.new(f"iox2_{uid}_")
        self._node = iox.NodeBuilder.new().config(config).create(iox.ServiceType.Ipc)
        command, state = f"quadhil/{session}/command", f"quadhil/{session}/state"
        self._command = self._pubsub(command)
        self._state = self._pubsub(state)
        command_event = self._node.service_builder(iox.ServiceName.new(command + "/event")).event().open_or_create()
        state_event = self._node.service_builder(iox.ServiceName.new(state + "/event")).event().open_or_create()
        self._publisher = self._command.publisher_builder().initial_max_slice_len(MAX_MESSAGE).create()
        self._subscriber = self._state.subscriber_builder().create()
        self._notifier = command_event.notifier_builder().create()
        self._listener = state_event.listener_builder().create()

    def _pubsub(self, topic):
        iox = self._iox
        # The payload type must be the nodes' `[u8]`: iceoryx2 type name "u8", dynamic size.
        builder = self._node.service_builder(iox.ServiceName.new(topic)).publish_subscribe(iox.Slice[ctypes.c_uint8])
        return builder.subscriber_max_buffer_size(8).history_size(0).open_or_create()

    def wait_for_plant(self, timeout):
        """A sample sent before the plant subscribes is lost: wait until it has."""
        deadline = time.monotonic() + timeout
        while self._command.dynamic_config.number_of_subscribers < 1:
            if time.monotonic() > deadline:
                raise TimeoutError(f"no plant subscribed to the iceoryx2 services within {timeout} s")
            time.sleep(0.01)

    def send(self, data):
        if len(data) > MAX_MESSAGE:
            raise ValueError(f"message of {len(data)} bytes exceeds {MAX_MESSAGE}")
        sample = self._publisher.loan_slice_uninit(len(data))
        ctypes.memmove(sample.payload_ptr, bytes(data), len(data))
        sample.assume_init().send()
        self._notifier.notify()

    def receive(self, timeout):
        deadline = time.monotonic() + timeout
        while True:
            sample = self._subscriber.receive()
            if sample is not None:
                payload = sample.payload()
                return ctypes.string_at(payload.data_ptr, payload.number_of_elements)
            if time.monotonic() >= deadline:
                return None
            time.sleep(0.0002)

    def close(self):
        for port in (self._publisher, self._subscriber, self._notifier, self._listener):
            port.delete()
