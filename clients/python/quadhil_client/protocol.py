"""The quadhil lockstep protocol, version 4, as docs/PROTOCOL.md specifies it: every message
is a 32-byte header and a payload, all little-endian.

Header: magic "QH", version u8, kind u8, trial u32, step u64, time_ns u64, nonce u64. The
Hellos travel under the controller's nonce; every later message under the run key
(`run_key`) of the controller's nonce and the one the plant's Hello carries.

`encode_*` build the bytes of each kind; `decode` reads any kind back, checking what the
plant checks (lengths, magic, version, kind, role, finite numbers, the Error's UTF-8).
"""

import hashlib
import math
import struct

VERSION = 4
HEADER = struct.Struct("<2sBBIQQQ")
assert HEADER.size == 32
# The longest message (an Error with the longest reason): buffers are sized by it.
MAX_REASON = 400
MAX_MESSAGE = HEADER.size + 3 + MAX_REASON

HELLO, TRIAL_START, STATE, COMMAND, TRIAL_END, SHUTDOWN, ERROR = range(1, 8)
KIND_NAMES = {HELLO: "Hello", TRIAL_START: "TrialStart", STATE: "State", COMMAND: "Command",
              TRIAL_END: "TrialEnd", SHUTDOWN: "Shutdown", ERROR: "Error"}
ROLE_PLANT, ROLE_CONTROLLER = 1, 2

# The plant's output record, in wire order (16 f64): TrialStart and both halves of State.
OUTPUTS = ["x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r", "w1", "w2", "w3", "w4"]

_HELLO = struct.Struct("<B32sQQQ")  # role, digest, step_ns, steps, the sender's nonce


class ProtocolError(Exception):
    """Bytes that are not a message of this protocol, or a run that broke it."""


def header(kind, trial=0, step=0, time_ns=0, nonce=0, version=VERSION):
    return HEADER.pack(b"QH", version, kind, trial, step, time_ns, nonce)


def run_key(controller_nonce, plant_nonce):
    """The nonce of every message after the Hellos: the first 8 bytes of
    SHA-256("quadhil run key" || controller nonce || plant nonce), little-endian, never 0."""
    d = hashlib.sha256(b"quadhil run key" + struct.pack("<QQ", controller_nonce, plant_nonce)).digest()
    return max(1, struct.unpack("<Q", d[:8])[0])


def hello(nonce, digest=bytes(32), step_ns=0, steps=0, role=ROLE_CONTROLLER):
    """A Hello under `nonce` (repeated in the payload: the sender's own). A controller's zero
    digest and zero timing take whatever the plant runs."""
    return header(HELLO, nonce=nonce) + _HELLO.pack(role, digest, step_ns, steps, nonce)


def plant_hello(controller_nonce, plant_nonce, digest, step_ns, steps):
    """The plant's answer: under the controller's nonce, with its own in the payload."""
    return header(HELLO, nonce=controller_nonce) + _HELLO.pack(ROLE_PLANT, digest, step_ns, steps, plant_nonce)


def _floats(values, n, what):
    values = [float(v) for v in values]
    if len(values) != n:
        raise ProtocolError(f"{what} takes {n} numbers, got {len(values)}")
    return struct.pack(f"<{n}d", *values)


def trial_start(key, trial, initial):
    """The start state of `trial` (16 numbers, OUTPUTS order)."""
    return header(TRIAL_START, trial=trial, nonce=key) + _floats(initial, 16, "TrialStart")


def state(key, trial, step, time_ns, truth, measured):
    return header(STATE, trial=trial, step=step, time_ns=time_ns, nonce=key) + _floats(truth, 16, "State") + _floats(measured, 16, "State")


def command(key, trial, step, rotor_speed):
    """Rotor speed commands w1..w4 [rad/s] for `step` of `trial`."""
    return header(COMMAND, trial=trial, step=step, nonce=key) + _floats(rotor_speed, 4, "Command")


def trial_end(key, trial):
    return header(TRIAL_END, trial=trial, nonce=key)


def shutdown(key):
    return header(SHUTDOWN, nonce=key)


def error(key, code, reason, trial=0, step=0, version=VERSION):
    """The sender stops with exit `code`; `reason` is cut to 400 bytes of UTF-8."""
    r = reason.encode("utf-8")[:MAX_REASON].decode("utf-8", "ignore").encode("utf-8")
    return header(ERROR, trial=trial, step=step, nonce=key, version=version) + struct.pack("<BH", code, len(r)) + r


def _unpack_finite(body, n, what):
    values = struct.unpack(f"<{n}d", body)
    for i, v in enumerate(values):
        if not math.isfinite(v):
            raise ProtocolError(f"{what} value {i} is not finite ({v})")
    return list(values)


def _want(body, n, what):
    if len(body) != n:
        raise ProtocolError(f"{what} needs {n} payload bytes, got {len(body)}")


def decode(data):
    """A message as a dict: 'kind', 'name', the header fields ('trial', 'step', 'time_ns',
    'nonce') and the payload's ('role', 'digest', 'step_ns', 'steps', 'sender_nonce';
    'initial'; 'truth', 'measured'; 'rotor_speed'; 'code', 'reason'). Raises ProtocolError on
    anything malformed; a message of another version raises it naming both numbers."""
    data = bytes(data)
    if len(data) < 3 or data[:2] != b"QH":
        raise ProtocolError("not a quadhil message")
    if data[2] != VERSION:
        raise ProtocolError(f"protocol version {data[2]}, this client speaks {VERSION}")
    if len(data) < HEADER.size:
        raise ProtocolError(f"message of {len(data)} bytes is shorter than the 32-byte header")
    _, _, kind, trial, step, time_ns, nonce = HEADER.unpack_from(data)
    body = data[HEADER.size:]
    if kind not in KIND_NAMES:
        raise ProtocolError(f"unknown message kind {kind}")
    m = {"kind": kind, "name": KIND_NAMES[kind], "trial": trial, "step": step, "time_ns": time_ns, "nonce": nonce}
    if kind == HELLO:
        _want(body, _HELLO.size, "Hello")
        m["role"], m["digest"], m["step_ns"], m["steps"], m["sender_nonce"] = _HELLO.unpack(body)
        if m["role"] not in (ROLE_PLANT, ROLE_CONTROLLER):
            raise ProtocolError(f"Hello with unknown role {m['role']}")
    elif kind == TRIAL_START:
        _want(body, 128, "TrialStart")
        m["initial"] = _unpack_finite(body, 16, "TrialStart")
    elif kind == STATE:
        _want(body, 256, "State")
        m["truth"] = _unpack_finite(body[:128], 16, "State")
        m["measured"] = _unpack_finite(body[128:], 16, "State (measured)")
    elif kind == COMMAND:
        _want(body, 32, "Command")
        m["rotor_speed"] = _unpack_finite(body, 4, "Command")
    elif kind in (TRIAL_END, SHUTDOWN):
        _want(body, 0, KIND_NAMES[kind])
    else:  # ERROR
        if len(body) < 3:
            raise ProtocolError(f"Error needs 3 payload bytes, got {len(body)}")
        code, n = struct.unpack_from("<BH", body)
        if n > MAX_REASON:
            raise ProtocolError(f"Error reason of {n} bytes exceeds {MAX_REASON}")
        _want(body, 3 + n, "Error")
        try:
            reason = body[3:].decode("utf-8")
        except UnicodeDecodeError:
            raise ProtocolError("Error reason is not UTF-8") from None
        # Whatever a peer says may end up on a terminal: never as escape sequences.
        m["code"], m["reason"] = code, "".join(c if c.isprintable() else "?" for c in reason)
    return m


def encode(m):
    """The bytes of a message dict as `decode` gives it (the inverse of decode)."""
    kind, key = m["kind"], m["nonce"]
    if kind == HELLO:
        body = _HELLO.pack(m["role"], m["digest"], m["step_ns"], m["steps"], m["sender_nonce"])
        return header(HELLO, nonce=key) + body
    if kind == TRIAL_START:
        return trial_start(key, m["trial"], m["initial"])
    if kind == STATE:
        return state(key, m["trial"], m["step"], m["time_ns"], m["truth"], m["measured"])
    if kind == COMMAND:
        return command(key, m["trial"], m["step"], m["rotor_speed"])
    if kind == TRIAL_END:
        return trial_end(key, m["trial"])
    if kind == SHUTDOWN:
        return shutdown(key)
    if kind == ERROR:
        return error(key, m["code"], m["reason"], m["trial"], m["step"])
    raise ProtocolError(f"unknown message kind {kind}")
