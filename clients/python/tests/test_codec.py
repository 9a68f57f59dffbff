"""The codec against docs/PROTOCOL.md's worked examples (the same bytes the Rust and C codecs
are checked against): each decodes to its kind and encodes back to the documented bytes."""

import re
from pathlib import Path

import pytest

from quadhil_client import protocol as qp

DOC = Path(__file__).resolve().parents[3] / "docs" / "PROTOCOL.md"
CONTROLLER, PLANT = 0x0123456789ABCDEF, 0xFEDCBA9876543210


def examples():
    text = DOC.read_text()
    found = re.findall(r"<!-- example: (\w+) -->\n```text\n(.*?)```", text, re.S)
    return [(name, bytes.fromhex(body.replace("\n", " "))) for name, body in found]


def test_every_kind_has_an_example():
    names = {n for n, _ in examples()}
    assert set(qp.KIND_NAMES.values()) <= names, names


@pytest.mark.parametrize("name,data", examples())
def test_an_example_decodes_and_encodes_back(name, data):
    m = qp.decode(data)
    assert m["name"] == name
    assert qp.encode(m) == data
    want = CONTROLLER if name == "Hello" else qp.run_key(CONTROLLER, PLANT)
    assert m["nonce"] == want


def test_the_run_key_is_the_documented_one():
    assert f"it is {qp.run_key(CONTROLLER, PLANT):016x}, the key of the examples below" in DOC.read_text()


def test_malformed_messages_are_refused_with_what_is_wrong():
    key = qp.run_key(CONTROLLER, PLANT)
    good = qp.command(key, 0, 7, [100.0, 100.0, 100.0, 100.0])
    for data, why in [
        (b"XY" + good[2:], "not a quadhil message"),
        (good[:2] + b"\x03" + good[3:], "protocol version 3"),
        (good[:20], "shorter than the 32-byte header"),
        (good[:-1], "needs 32 payload bytes"),
        (good[:3] + b"\x2a" + good[4:], "unknown message kind 42"),
        (good[:32] + bytes.fromhex("000000000000f87f") + good[40:], "not finite"),
    ]:
        with pytest.raises(qp.ProtocolError, match=why):
            qp.decode(data)
    with pytest.raises(qp.ProtocolError, match="takes 4 numbers"):
        qp.command(key, 0, 0, [1.0, 2.0])


def test_a_long_reason_is_cut_at_a_character_and_an_escape_is_not_passed_on():
    m = qp.decode(qp.error(1, 4, "é" * 300))
    assert len(m["reason"].encode()) <= qp.MAX_REASON and m["reason"] == "é" * 200
    assert "\x1b" not in qp.decode(qp.error(1, 4, "\x1b[2Jdone"))["reason"]
    assert len(qp.error(1, 4, "x" * 1000)) == qp.MAX_MESSAGE


def test_the_new_kinds_round_trip_and_refuse_bad_counts():
    key = 7
    for data in [
        qp.plan(key, 10, 2, 1e-3, 45001, [0.0] * 16, [0.5, 3.0, 200.0]),
        qp.reference(key, 9, [[float(i) for i in range(15)]] * 2),
        qp.reference_request(key, 42),
        qp.trial_request(key, 3),
        qp.trial_request(key, 3, [0.0] * 5 + [100.0] * 4),
        qp.trial_end(key, 1, [1, 2, 3, 4], [0.5] * 4, 1, True),
        qp.hello(5, name="ctl é 1.0"),
    ]:
        assert qp.encode(qp.decode(data)) == data
    assert qp.decode(qp.hello(5, name="x" * 100))["sender"] == "x" * 64
    with pytest.raises(qp.ProtocolError, match="row count of 4"):
        qp.decode(qp.header(qp.REFERENCE, nonce=key) + bytes([4]) + bytes(480))
    bad = bytearray(qp.trial_end(key, 1, [0] * 4, [0] * 4, 0, False))
    bad[-1] = 2
    with pytest.raises(qp.ProtocolError, match="flag of 2"):
        qp.decode(bytes(bad))
