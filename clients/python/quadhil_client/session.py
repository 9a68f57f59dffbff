"""One controller's run with the plant, as docs/PROTOCOL.md ("The run") lays it out: the
handshake, each trial's lockstep (State k in, Command k out), the end of the run; messages of
other runs are dropped, copies the plant re-sends are dropped as stale, and this side's last
message is re-sent while the link is quiet, as the plant's is.

    with Session.zenoh("lab1") as run:          # or Session.iceoryx2("lab1")
        plant = run.hello()                     # the plant's terms: step_ns, steps, digest
        for trial in range(3):
            run.start_trial(trial, start_state)
            for step in range(plant.steps + 1):
                s = run.state(trial, step)      # s["measured"]: all a controller may use
                if step < plant.steps:
                    run.command(trial, step, rotor_speeds(s))
            run.end_trial(trial)
        run.shutdown()                          # the plant confirms the end
"""

import random
import time
from dataclasses import dataclass

from . import protocol as qp
from .links import Iceoryx2Link, ZenohLink


class PlantSilent(qp.ProtocolError):
    """No message of the run came within the wait."""


class PlantStopped(qp.ProtocolError):
    """The plant ended the run with an Error: `code` is its exit code, `reason` says why."""

    def __init__(self, code, reason):
        super().__init__(f"the plant stopped (exit code {code}): {reason}")
        self.code, self.reason = code, reason


@dataclass
class PlantTerms:
    """What the plant's Hello says: the scenario's digest and its trial timing."""

    digest: bytes
    step_ns: int
    steps: int

    @property
    def step_s(self):
        return self.step_ns * 1e-9


def resend_period(timeout):
    """How long the link may be quiet before the last message goes out again: a tenth of the
    timeout, between 50 ms and 500 ms (the plant's rule)."""
    return min(max(timeout / 10.0, 0.05), 0.5)


class Session:
    """A controller's end of one run over `link` (a ZenohLink or an Iceoryx2Link)."""

    def __init__(self, link, timeout=5.0):
        self.link, self.timeout = link, timeout
        self.nonce = random.SystemRandom().getrandbits(64) or 1
        self.key = None
        self.plant = None
        self.last_sent = None
        self.counts = {"stale": 0, "foreign": 0, "resent": 0}

    @classmethod
    def zenoh(cls, session, endpoint=None, router=None, config_file=None, timeout=5.0):
        return cls(ZenohLink(session, endpoint, router, config_file), timeout)

    @classmethod
    def iceoryx2(cls, session, timeout=5.0):
        return cls(Iceoryx2Link(session), timeout)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        self.link.close()

    def _send(self, data):
        self.last_sent = data
        self.link.send(data)

    def _next(self, timeout, resend=True):
        """The next message of this run (under the run key, or the plant's Hello under our
        nonce), re-sending the last message on a quiet link; PlantSilent after `timeout` s."""
        deadline = time.monotonic() + timeout
        period = resend_period(self.timeout)
        quiet_since = time.monotonic()
        while True:
            now = time.monotonic()
            if now >= deadline:
                raise PlantSilent(f"the plant was silent for {timeout} s")
            if resend and self.last_sent is not None and now - quiet_since >= period:
                self.link.send(self.last_sent)
                self.counts["resent"] += 1
                quiet_since = now
            data = self.link.receive(min(deadline - now, period))
            if data is None:
                continue
            try:
                m = qp.decode(data)
            except qp.ProtocolError:
                self.counts["foreign"] += 1
                continue
            ours = m["nonce"] == self.key if self.key is not None else False
            if not ours and not (m["nonce"] == self.nonce and m["kind"] in (qp.HELLO, qp.ERROR)):
                self.counts["foreign"] += 1
                continue
            if m["kind"] == qp.ERROR:
                raise PlantStopped(m["code"], m["reason"])
            return m

    def hello(self, wait=60.0, digest=bytes(32), step_ns=0, steps=0):
        """Says Hello until the plant answers (within `wait` s); returns its PlantTerms. Zero
        digest and timing (the default) take whatever the plant runs: start it with
        `--any-controller` (`quadhil run --controller external` does)."""
        try:
            self.link.wait_for_plant(wait)
        except TimeoutError as e:
            raise PlantSilent(str(e)) from None
        deadline = time.monotonic() + wait
        while True:
            self._send(qp.hello(self.nonce, digest, step_ns, steps))
            try:
                m = self._next(0.2, resend=False)
            except PlantSilent:
                if time.monotonic() > deadline:
                    raise PlantSilent(f"no plant answered on this session within {wait} s") from None
                continue
            if m["kind"] == qp.HELLO and m["role"] == qp.ROLE_PLANT:
                self.key = qp.run_key(self.nonce, m["sender_nonce"])
                self.plant = PlantTerms(m["digest"], m["step_ns"], m["steps"])
                return self.plant

    def start_trial(self, trial, initial):
        """Trial `trial` (0, 1, ...; a resumed run continues from the plant's count) starting
        in `initial` (16 numbers, protocol.OUTPUTS order)."""
        self._send(qp.trial_start(self.key, trial, initial))

    def state(self, trial, step, timeout=None):
        """The plant's State `step` of `trial` as a dict ('truth', 'measured', 'time_ns');
        earlier States (the plant's re-sends) are dropped."""
        while True:
            m = self._next(self.timeout if timeout is None else timeout)
            if m["kind"] == qp.STATE and (m["trial"], m["step"]) == (trial, step):
                return m
            if (m["kind"] == qp.STATE and (m["trial"], m["step"]) < (trial, step)) or m["kind"] == qp.HELLO:
                self.counts["stale"] += 1
                continue
            raise qp.ProtocolError(f"expected State {step} of trial {trial}, got {m['name']} ({m['trial']}, {m['step']})")

    def command(self, trial, step, rotor_speed):
        """Rotor speed commands w1..w4 [rad/s] for `step` of `trial` (the answer to its State)."""
        self._send(qp.command(self.key, trial, step, rotor_speed))

    def end_trial(self, trial):
        self._send(qp.trial_end(self.key, trial))

    def shutdown(self):
        """Ends the run and waits for the plant's Shutdown that confirms it (re-sending ours
        on a quiet link); returns False, with the run complete, if no answer came within the
        timeout (the plant's exit and files then say whether it recorded the last trial)."""
        self._send(qp.shutdown(self.key))
        try:
            while self._next(self.timeout)["kind"] != qp.SHUTDOWN:
                self.counts["stale"] += 1
        except PlantSilent:
            return False
        return True
