"""The lockstep's iceoryx2 link from Python (pip `iceoryx2==0.10.0`, the version the nodes use),
as docs/PROTOCOL.md ("iceoryx2") specifies it: the same user and host as the plant node, the
node config's root and prefix of that user, `[u8]` slice services with history 0 and a
subscriber buffer of 8, one event service per direction notified after each sample."""

import ctypes
import os
import time

import iceoryx2 as iox

# The longest message (an Error with the longest reason): the publisher's slice length.
MAX_MESSAGE = 32 + 3 + 400


class Iceoryx2Link:
    """A controller's end: publishes on quadhil/<session>/command, reads quadhil/<session>/state."""

    def __init__(self, session):
        iox.set_log_level_from_env_or(iox.LogLevel.Error)
        config = iox.config.global_config()
        uid = os.getuid()
        # The nodes' own root and prefix (the shared /tmp/iceoryx2/ is owner-only once used):
        # without these two the services are others, and the plant never hears a thing.
        config.global_cfg.root_path = iox.Path.new(f"/tmp/iceoryx2-{uid}/")
        config.global_cfg.prefix = iox.FileName.new(f"iox2_{uid}_")
        self.node = iox.NodeBuilder.new().config(config).create(iox.ServiceType.Ipc)
        command, state = f"quadhil/{session}/command", f"quadhil/{session}/state"
        self.command = self._pubsub(command)
        self.state = self._pubsub(state)
        self.command_event = self.node.service_builder(iox.ServiceName.new(command + "/event")).event().open_or_create()
        self.state_event = self.node.service_builder(iox.ServiceName.new(state + "/event")).event().open_or_create()
        self.publisher = self.command.publisher_builder().initial_max_slice_len(MAX_MESSAGE).create()
        self.subscriber = self.state.subscriber_builder().create()
        self.notifier = self.command_event.notifier_builder().create()
        self.listener = self.state_event.listener_builder().create()

    def _pubsub(self, topic):
        # The payload type must be the nodes' `[u8]`: iceoryx2 type name "u8", dynamic size.
        builder = self.node.service_builder(iox.ServiceName.new(topic)).publish_subscribe(iox.Slice[ctypes.c_uint8])
        return builder.subscriber_max_buffer_size(8).history_size(0).open_or_create()

    def wait_for_plant(self, timeout):
        """A sample sent before the plant subscribes is lost: wait until it has."""
        deadline = time.monotonic() + timeout
        while self.command.dynamic_config.number_of_subscribers < 1:
            if time.monotonic() > deadline:
                raise TimeoutError(f"no plant subscribed within {timeout} s")
            time.sleep(0.01)

    def send(self, data):
        sample = self.publisher.loan_slice_uninit(len(data))
        ctypes.memmove(sample.payload_ptr, data, len(data))
        sample.assume_init().send()
        self.notifier.notify()

    def receive(self, timeout):
        """The next message's bytes, or None after `timeout` s."""
        deadline = time.monotonic() + timeout
        while True:
            sample = self.subscriber.receive()
            if sample is not None:
                payload = sample.payload()
                return ctypes.string_at(payload.data_ptr, payload.number_of_elements)
            if time.monotonic() >= deadline:
                return None
            time.sleep(0.0002)

    def close(self):
        for port in (self.publisher, self.subscriber, self.notifier, self.listener):
            port.delete()
