"""The quadhil lockstep protocol, version 4, written from docs/PROTOCOL.md alone.

Every message is a 32-byte header and a payload, all little-endian:
magic "QH", version u8, kind u8, trial u32, step u64, time_ns u64, nonce u64.
The Hellos travel under the controller's nonce; every later message under the run key
(run_key below) of the controller's nonce and the one the plant's Hello carries.
"""

import hashlib
import struct

VERSION = 4
HEADER = struct.Struct("<2sBBIQQQ")  # 32 bytes
assert HEADER.size == 32

HELLO, TRIAL_START, STATE, COMMAND, TRIAL_END, SHUTDOWN, ERROR = range(1, 8)
ROLE_PLANT, ROLE_CONTROLLER = 1, 2

# The plant's output record, in wire order (16 f64).
OUTPUTS = ["x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r", "w1", "w2", "w3", "w4"]


class ProtocolError(Exception):
    pass


def header(kind, trial=0, step=0, time_ns=0, nonce=0):
    return HEADER.pack(b"QH", VERSION, kind, trial, step, time_ns, nonce)


def run_key(controller_nonce, plant_nonce):
    """The nonce of every message after the Hellos: the first 8 bytes of
    SHA-256("quadhil run key" || controller nonce || plant nonce), little-endian, never 0."""
    d = hashlib.sha256(b"quadhil run key" + struct.pack("<QQ", controller_nonce, plant_nonce)).digest()
    return max(1, struct.unpack("<Q", d[:8])[0])


def hello(nonce, digest=bytes(32), step_ns=0, steps=0):
    """A controller's Hello under its nonce (repeated in the payload): a zero digest and zero
    timing take whatever the plant runs."""
    return header(HELLO, nonce=nonce) + struct.pack("<B32sQQQ", ROLE_CONTROLLER, digest, step_ns, steps, nonce)


def trial_start(nonce, trial, initial):
    return header(TRIAL_START, trial=trial, nonce=nonce) + struct.pack("<16d", *initial)


def command(nonce, trial, step, rotor_speed):
    return header(COMMAND, trial=trial, step=step, nonce=nonce) + struct.pack("<4d", *rotor_speed)


def trial_end(nonce, trial):
    return header(TRIAL_END, trial=trial, nonce=nonce)


def shutdown(nonce):
    return header(SHUTDOWN, nonce=nonce)


def decode(data):
    """A message as a dict with 'kind', the header fields and the payload's; raises
    ProtocolError on anything malformed."""
    data = bytes(data)
    if len(data) < 3 or data[:2] != b"QH":
        raise ProtocolError("not a quadhil message")
    if data[2] != VERSION:
        raise ProtocolError(f"protocol version {data[2]}, this controller speaks {VERSION}")
    if len(data) < HEADER.size:
        raise ProtocolError("short header")
    _, _, kind, trial, step, time_ns, nonce = HEADER.unpack_from(data)
    body = data[HEADER.size:]
    m = {"kind": kind, "trial": trial, "step": step, "time_ns": time_ns, "nonce": nonce}
    if kind == HELLO:
        if len(body) != 57:
            raise ProtocolError("Hello of wrong length")
        m["role"], m["digest"], m["step_ns"], m["steps"], m["sender_nonce"] = struct.unpack("<B32sQQQ", body)
    elif kind == STATE:
        if len(body) != 256:
            raise ProtocolError("State of wrong length")
        values = struct.unpack("<32d", body)
        m["truth"], m["measured"] = values[:16], values[16:]
    elif kind == ERROR:
        if len(body) < 3:
            raise ProtocolError("Error without code")
        code, n = struct.unpack_from("<BH", body)
        m["code"], m["reason"] = code, body[3:3 + n].decode("utf-8", "replace")
    elif kind in (TRIAL_START, COMMAND, TRIAL_END, SHUTDOWN):
        pass  # the plant never sends these
    else:
        raise ProtocolError(f"unknown kind {kind}")
    return m
