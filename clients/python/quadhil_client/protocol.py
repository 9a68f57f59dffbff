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
PLAN, REFERENCE, REFERENCE_REQUEST, TRIAL_REQUEST = range(8, 12)
KIND_NAMES = {HELLO: "Hello", TRIAL_START: "TrialStart", STATE: "State", COMMAND: "Command",
              TRIAL_END: "TrialEnd", SHUTDOWN: "Shutdown", ERROR: "Error", PLAN: "Plan",
              REFERENCE: "Reference", REFERENCE_REQUEST: "ReferenceRequest", TRIAL_REQUEST: "TrialRequest"}
MAX_NAME = 64
# A reference row (15 f64): position, velocity, acceleration, jerk (x, y, z each), yaw and its
# first two derivatives; up to 3 rows in one Reference.
REFERENCE_ROW = ["x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "jx", "jy", "jz", "psi", "psi_rate", "psi_acceleration"]
REFERENCE_CHUNK = 3
# A TrialRequest's trim (9 f64): what of the plan's start a controller may ask for.
TRIM = ["phi", "theta", "p", "q", "r", "w1", "w2", "w3", "w4"]
SO_FAR = {0: "converged", 1: "not converged", 2: "diverging"}
ROLE_PLANT, ROLE_CONTROLLER = 1, 2

# The plant's output record, in wire order (16 f64): TrialStart and both halves of State.
OUTPUTS = ["x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r", "w1", "w2", "w3", "w4"]

_HELLO = struct.Struct("<B32sQQQ")  # role, digest, step_ns, steps, the sender's nonce; then the name
_PLAN = struct.Struct("<IIdQ16d3d")  # trials, first trial, epsilon, reference rows, start, limits
_TRIAL_END = struct.Struct("<8dBB")  # max |e| x y z yaw, RMS of each, verdict so far, another


class ProtocolError(Exception):
    """Bytes that are not a message of this protocol, or a run that broke it."""


def header(kind, trial=0, step=0, time_ns=0, nonce=0, version=VERSION):
    return HEADER.pack(b"QH", version, kind, trial, step, time_ns, nonce)


def run_key(controller_nonce, plant_nonce):
    """The nonce of every message after the Hellos: the first 8 bytes of
    SHA-256("quadhil run key" || controller nonce || plant nonce), little-endian, never 0."""
    d = hashlib.sha256(b"quadhil run key" + struct.pack("<QQ", controller_nonce, plant_nonce)).digest()
    return max(1, struct.unpack("<Q", d[:8])[0])


def _name(name):
    b = name.encode("utf-8")[:MAX_NAME].decode("utf-8", "ignore").encode("utf-8")
    return struct.pack("<B", len(b)) + b


def hello(nonce, digest=bytes(32), step_ns=0, steps=0, role=ROLE_CONTROLLER, name=""):
    """A Hello under `nonce` (repeated in the payload: the sender's own), naming its sender
    and version. A controller's zero digest and zero timing take whatever the plant runs."""
    return header(HELLO, nonce=nonce) + _HELLO.pack(role, digest, step_ns, steps, nonce) + _name(name)


def plant_hello(controller_nonce, plant_nonce, digest, step_ns, steps, name=""):
    """The plant's answer: under the controller's nonce, with its own in the payload."""
    return header(HELLO, nonce=controller_nonce) + _HELLO.pack(ROLE_PLANT, digest, step_ns, steps, plant_nonce) + _name(name)


def plan(key, trials, first_trial, epsilon, reference_rows, start, limits):
    """The plant's plan: `limits` = (tilt [rad], rate [rad/s], rotor speed [rad/s])."""
    return header(PLAN, nonce=key) + struct.pack("<IIdQ", trials, first_trial, epsilon, reference_rows) + _floats(start, 16, "Plan") + _floats(limits, 3, "Plan")


def reference(key, step, rows):
    """Reference rows (1 to 3, 15 numbers each) from `step` on."""
    if not 1 <= len(rows) <= REFERENCE_CHUNK:
        raise ProtocolError(f"a Reference carries 1 to {REFERENCE_CHUNK} rows, not {len(rows)}")
    return header(REFERENCE, step=step, nonce=key) + struct.pack("<B", len(rows)) + b"".join(_floats(r, 15, "Reference") for r in rows)


def reference_request(key, step):
    """Asks for the reference from `step` on."""
    return header(REFERENCE_REQUEST, step=step, nonce=key)


def trial_request(key, trial, trim=None):
    """Ready for `trial`; `trim` (9 numbers, TRIM order) or None: the plan's start as it is."""
    return header(TRIAL_REQUEST, trial=trial, nonce=key) + (b"" if trim is None else _floats(trim, 9, "TrialRequest"))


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


def trial_end(key, trial, max_abs, rms, so_far, another):
    """The plant's judgement of `trial`: max |e| and RMS of x, y, z [m], yaw [rad]."""
    return header(TRIAL_END, trial=trial, nonce=key) + _floats(max_abs, 4, "TrialEnd") + _floats(rms, 4, "TrialEnd") + struct.pack("<BB", so_far, int(another))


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
        n = body[_HELLO.size] if len(body) > _HELLO.size else 0
        _want(body, _HELLO.size + 1 + n, "Hello")
        m["role"], m["digest"], m["step_ns"], m["steps"], m["sender_nonce"] = _HELLO.unpack(body[:_HELLO.size])
        if m["role"] not in (ROLE_PLANT, ROLE_CONTROLLER):
            raise ProtocolError(f"Hello with unknown role {m['role']}")
        if n > MAX_NAME:
            raise ProtocolError(f"a Hello's name length of {n} is not allowed")
        try:
            m["sender"] = _printable(body[_HELLO.size + 1:].decode("utf-8"))
        except UnicodeDecodeError:
            raise ProtocolError("a Hello's name is not UTF-8") from None
    elif kind == PLAN:
        _want(body, _PLAN.size, "Plan")
        m["trials"], m["first_trial"], _, m["reference_rows"] = struct.unpack_from("<IIdQ", body)
        m["epsilon"] = _unpack_finite(body[8:16], 1, "Plan")[0]
        m["start"] = _unpack_finite(body[24:152], 16, "Plan (start)")
        m["limits"] = _unpack_finite(body[152:], 3, "Plan (limits)")
    elif kind == REFERENCE:
        n = body[0] if body else 0
        if not 1 <= n <= REFERENCE_CHUNK:
            raise ProtocolError(f"a Reference's row count of {n} is not allowed")
        _want(body, 1 + 120 * n, "Reference")
        m["rows"] = [_unpack_finite(body[1 + 120 * i:121 + 120 * i], 15, "Reference") for i in range(n)]
    elif kind == REFERENCE_REQUEST:
        _want(body, 0, "ReferenceRequest")
    elif kind == TRIAL_REQUEST:
        if body:
            _want(body, 72, "TrialRequest")
        m["trim"] = _unpack_finite(body, 9, "TrialRequest") if body else None
    elif kind == TRIAL_END:
        _want(body, _TRIAL_END.size, "TrialEnd")
        v = _unpack_finite(body[:64], 8, "TrialEnd")
        m["max_abs"], m["rms"] = v[:4], v[4:]
        so_far, another = body[64], body[65]
        if so_far not in SO_FAR:
            raise ProtocolError(f"a TrialEnd's verdict of {so_far} is not allowed")
        if another not in (0, 1):
            raise ProtocolError(f"a TrialEnd's another-trial flag of {another} is not allowed")
        m["so_far"], m["another"] = so_far, bool(another)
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
    elif kind == SHUTDOWN:
        _want(body, 0, "Shutdown")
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
        m["code"], m["reason"] = code, _printable(reason)
    return m


def _printable(text):
    # Whatever a peer says may end up on a terminal: never as escape sequences.
    return "".join(c if c.isprintable() else "?" for c in text)


def encode(m):
    """The bytes of a message dict as `decode` gives it (the inverse of decode)."""
    kind, key = m["kind"], m["nonce"]
    if kind == HELLO:
        body = _HELLO.pack(m["role"], m["digest"], m["step_ns"], m["steps"], m["sender_nonce"]) + _name(m["sender"])
        return header(HELLO, nonce=key) + body
    if kind == PLAN:
        return plan(key, m["trials"], m["first_trial"], m["epsilon"], m["reference_rows"], m["start"], m["limits"])
    if kind == REFERENCE:
        return reference(key, m["step"], m["rows"])
    if kind == REFERENCE_REQUEST:
        return reference_request(key, m["step"])
    if kind == TRIAL_REQUEST:
        return trial_request(key, m["trial"], m["trim"])
    if kind == TRIAL_START:
        return trial_start(key, m["trial"], m["initial"])
    if kind == STATE:
        return state(key, m["trial"], m["step"], m["time_ns"], m["truth"], m["measured"])
    if kind == COMMAND:
        return command(key, m["trial"], m["step"], m["rotor_speed"])
    if kind == TRIAL_END:
        return trial_end(key, m["trial"], m["max_abs"], m["rms"], m["so_far"], m["another"])
    if kind == SHUTDOWN:
        return shutdown(key)
    if kind == ERROR:
        return error(key, m["code"], m["reason"], m["trial"], m["step"])
    raise ProtocolError(f"unknown message kind {kind}")
