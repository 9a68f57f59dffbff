"""One controller's run with the plant, as docs/PROTOCOL.md ("The run") lays it out. The plant
tells the run: its Hello the timing, its Plan the trials, the stop rule and the start, the
Reference chunks the reference of every step; each trial starts when the controller asks for
it, the plant judges it in its TrialEnd and ends the run when its plan is done. Messages of
other runs are dropped, copies the plant re-sends are dropped as stale, and what this side
sent since it last heard the plant goes out again while it waits, as the plant's does.

    with Session.zenoh("lab1", name="my controller 1.0") as run:   # or Session.iceoryx2("lab1")
        plant = run.hello()                    # PlantTerms: step_ns, steps, digest, plan
        reference = run.reference()            # one row per step: position, velocity, ...
        for trial in run.trials():             # as many as the plant's plan allows
            start = run.start_trial(trial)     # where the plant starts it
            for step in range(plant.steps + 1):
                s = run.state(trial, step)     # s["measured"]: all a controller may use
                if step < plant.steps:
                    run.command(trial, step, rotor_speeds(s, reference[step]))
            judgement = run.end_trial(trial)   # the plant's: max |e|, RMS, verdict so far
        run.finish()                           # the end of the run, confirmed
"""

import random
import time
from dataclasses import dataclass, field

from . import __version__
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
class Plan:
    """The run the plant will fly (its Plan message)."""

    trials: int          # in the run in all
    first_trial: int     # a resumed run's first
    epsilon: float       # the run ends after the first trial within it (0: none) [m]
    reference_rows: int  # steps + 1
    start: list          # the start every trial shares (16 numbers, protocol.OUTPUTS order)
    limits: list         # the trim's: tilt [rad], rate [rad/s], rotor speed [rad/s]


@dataclass
class PlantTerms:
    """What the plant's Hello and Plan say: the scenario's digest, its trial timing, the plant's
    name and version, and the plan."""

    digest: bytes
    step_ns: int
    steps: int
    name: str = ""
    plan: Plan = field(default=None)

    @property
    def step_s(self):
        return self.step_ns * 1e-9


def resend_period(timeout):
    """How long nothing may go out while waiting before the unanswered messages go out again:
    a tenth of the timeout, between 50 ms and 500 ms (the plant's rule)."""
    return min(max(timeout / 10.0, 0.05), 0.5)


class Session:
    """A controller's end of one run over `link` (a ZenohLink or an Iceoryx2Link); `timeout` is
    the longest wait for the plant [s] (the scenario's timeout_ms), `name` what its Hello says."""

    def __init__(self, link, timeout=5.0, name=f"quadhil_client {__version__}"):
        self.link, self.timeout, self.name = link, timeout, name
        self.nonce = random.SystemRandom().getrandbits(64) or 1
        self.key = None
        self.plant = None
        self.unanswered, self.heard, self.sent_at = [], False, time.monotonic()
        self.judgement = None
        self.counts = {"stale": 0, "foreign": 0, "resent": 0}

    @classmethod
    def zenoh(cls, session, endpoint=None, router=None, config_file=None, **kw):
        return cls(ZenohLink(session, endpoint, router, config_file), **kw)

    @classmethod
    def iceoryx2(cls, session, **kw):
        return cls(Iceoryx2Link(session), **kw)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        self.link.close()

    def _send(self, data):
        if self.heard:
            self.unanswered, self.heard = [], False
        self.unanswered.append(data)
        self.sent_at = time.monotonic()
        self.link.send(data)

    def _next(self, timeout):
        """The next message of this run (under the run key, or the plant's Hello under our
        nonce), re-sending what is unanswered while nothing goes out; PlantSilent after `timeout` s."""
        deadline = time.monotonic() + timeout
        period = resend_period(self.timeout)
        while True:
            now = time.monotonic()
            if now >= deadline:
                raise PlantSilent(f"the plant was silent for {timeout} s")
            if now - self.sent_at >= period:
                for data in self.unanswered:
                    self.link.send(data)
                    self.counts["resent"] += 1
                self.sent_at = now
            data = self.link.receive(min(deadline - now, period))
            if data is None:
                continue
            try:
                m = qp.decode(data)
            except qp.ProtocolError:
                self.counts["foreign"] += 1
                continue
            ours = self.key is not None and m["nonce"] == self.key
            if not ours and not (m["nonce"] == self.nonce and m["kind"] in (qp.HELLO, qp.ERROR)):
                self.counts["foreign"] += 1
                continue
            if m["kind"] == qp.ERROR:
                raise PlantStopped(m["code"], m["reason"])
            self.heard = True
            return m

    def _expect(self, kind, trial=None, step=None, stale=()):
        """The next message of `kind` (and `trial`, `step` where given); stale copies (kinds in
        `stale`, or the same kind at an earlier place) are dropped, anything else is an error."""
        while True:
            m = self._next(self.timeout)
            place = (m["trial"] if trial is not None else None, m["step"] if step is not None else None)
            want = (trial, step)
            if m["kind"] == kind and place == want:
                return m
            if m["kind"] in stale or (m["kind"] == kind and place < want) or m["kind"] == qp.HELLO:
                self.counts["stale"] += 1
                continue
            raise qp.ProtocolError(f"expected {qp.KIND_NAMES[kind]}, got {m['name']} (trial {m['trial']}, step {m['step']})")

    def hello(self, wait=60.0, digest=bytes(32), step_ns=0, steps=0):
        """Says Hello until the plant answers (within `wait` s); returns its PlantTerms with
        its Plan. Zero digest and timing (the default) take whatever the plant runs: start it
        with `--any-controller` (`quadhil run --controller external` does)."""
        try:
            self.link.wait_for_plant(wait)
        except TimeoutError as e:
            raise PlantSilent(str(e)) from None
        deadline = time.monotonic() + wait
        while self.plant is None:
            self._send(qp.hello(self.nonce, digest, step_ns, steps, name=self.name))
            try:
                m = self._next(0.2)
            except PlantSilent:
                if time.monotonic() > deadline:
                    raise PlantSilent(f"no plant answered on this session within {wait} s") from None
                continue
            if m["kind"] == qp.HELLO and m["role"] == qp.ROLE_PLANT:
                self.key = qp.run_key(self.nonce, m["sender_nonce"])
                self.plant = PlantTerms(m["digest"], m["step_ns"], m["steps"], m["sender"])
        p = self._expect(qp.PLAN)
        if p["reference_rows"] != self.plant.steps + 1:
            raise qp.ProtocolError(f"the plant's plan has {p['reference_rows']} reference rows for a trial of {self.plant.steps} steps")
        self.plant.plan = Plan(p["trials"], p["first_trial"], p["epsilon"], p["reference_rows"], p["start"], p["limits"])
        return self.plant

    def reference(self):
        """The plan's reference, one row per step (steps + 1 rows), each 15 numbers
        (protocol.REFERENCE_ROW: position, velocity, acceleration, jerk, yaw and its rates)."""
        rows = []
        while len(rows) < self.plant.plan.reference_rows:
            self._send(qp.reference_request(self.key, len(rows)))
            m = self._expect(qp.REFERENCE, step=len(rows), stale=(qp.PLAN,))
            rows.extend(m["rows"])
        return rows

    def trials(self):
        """The trials of the plan, as the plant's judgements allow: from its first trial, one
        more while the last TrialEnd says another follows."""
        trial = self.plant.plan.first_trial
        while trial < self.plant.plan.trials:
            yield trial
            if self.judgement is None or self.judgement["trial"] != trial:
                raise qp.ProtocolError(f"trial {trial} was not ended (end_trial) before the next")
            if not self.judgement["another"]:
                return
            trial += 1

    def start_trial(self, trial, trim=None):
        """Ready for `trial`; `trim` (9 numbers, protocol.TRIM order: roll, pitch, body rates,
        rotor speeds) or None: the plan's start. Returns the state the plant starts it in."""
        self._send(qp.trial_request(self.key, trial, trim))
        return self._expect(qp.TRIAL_START, trial=trial, stale=(qp.PLAN, qp.REFERENCE, qp.STATE, qp.TRIAL_END))["initial"]

    def state(self, trial, step):
        """The plant's State `step` of `trial` as a dict ('truth', 'measured', 'time_ns')."""
        return self._expect(qp.STATE, trial=trial, step=step, stale=(qp.TRIAL_START,))

    def command(self, trial, step, rotor_speed):
        """Rotor speed commands w1..w4 [rad/s] for `step` of `trial` (the answer to its State)."""
        self._send(qp.command(self.key, trial, step, rotor_speed))

    def end_trial(self, trial):
        """The plant's judgement of `trial`: 'max_abs', 'rms' (x, y, z [m], yaw [rad]),
        'so_far' (protocol.SO_FAR) and 'another' (whether a trial follows)."""
        self.judgement = self._expect(qp.TRIAL_END, trial=trial, stale=(qp.STATE, qp.TRIAL_START))
        return self.judgement

    def finish(self):
        """The end of the run: the plant's Shutdown answered when its plan is done, else ours
        (ending early), confirmed by the plant's. Returns False, with the run complete, if the
        plant never confirmed ours (its exit and files then say whether it recorded the last trial)."""
        period = resend_period(self.timeout)
        if self.judgement is not None and not self.judgement["another"]:
            self._expect(qp.SHUTDOWN, stale=(qp.STATE, qp.TRIAL_END, qp.TRIAL_START))
            # Answer it, and every repeat for two re-send periods (the plant waits for ours).
            self._send(qp.shutdown(self.key))
            self.unanswered = []
            deadline = time.monotonic() + 2 * period
            while time.monotonic() < deadline:
                data = self.link.receive(deadline - time.monotonic())
                if data is not None and data[3:4] == bytes([qp.SHUTDOWN]):
                    self.link.send(qp.shutdown(self.key))
                    deadline = time.monotonic() + 2 * period
            return True
        self._send(qp.shutdown(self.key))
        try:
            self._expect(qp.SHUTDOWN, stale=(qp.STATE, qp.TRIAL_END, qp.TRIAL_START))
        except PlantSilent:
            return False
        return True
