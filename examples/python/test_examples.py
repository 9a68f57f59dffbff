"""The Python examples against the real plant node, over zenoh and iceoryx2: a controller nobody
compiled with our crates flies hover (the same trace over both links) and a slow circle; telemetry and status are read while a run is
under way, by this client, by watch.py and by `quadhil watch`.

Run by scripts/test after the workspace is built (target/release/quadhil)."""

import json
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
QUADHIL = ROOT / "target" / "release" / "quadhil"
LIMIT = 240  # s: nothing here may hang CI


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def quadhil():
    if not QUADHIL.is_file():
        subprocess.run(["cargo", "build", "--release", "-q", "-p", "quadhil"], cwd=ROOT, check=True)
    return QUADHIL


def start_plant(quadhil, scenario, out, session, port, *extra, transport="zenoh"):
    link = ["--transport", "zenoh", "--zenoh-endpoint", f"tcp/127.0.0.1:{port}"] if transport == "zenoh" else ["--transport", transport]
    cmd = [str(quadhil), "run", str(scenario), *link, "--session", session, "--out", str(out), "-q", *extra]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def fly_external(quadhil, tmp_path, scenario, tag, extra, transport="zenoh", plant_extra=()):
    """quadhil run --controller external, and controller.py flying the plant's plan; the summary."""
    port, session, out = free_port(), f"{tag}-{os.getpid()}", tmp_path / tag
    plant = start_plant(quadhil, ROOT / "scenarios" / scenario, out, session, port, "--controller", "external", *plant_extra, transport=transport)
    link = ["--endpoint", f"tcp/127.0.0.1:{port}"] if transport == "zenoh" else ["--transport", transport]
    ctrl = subprocess.run([sys.executable, str(HERE / "controller.py"), "--session", session, *link, *extra],
                          capture_output=True, text=True, timeout=LIMIT)
    plant_out, _ = plant.communicate(timeout=LIMIT)
    assert ctrl.returncode == 0, ctrl.stdout + ctrl.stderr + plant_out
    assert plant.returncode == 0, plant_out
    return json.loads((out / "summary.json").read_text()), out


def trace_errors(out, reference):
    """Max |position - reference| per trace row, from the plant's own trace."""
    rows = [l.split(",") for l in (out / "trace.csv").read_text().splitlines()]
    col = {name: i for i, name in enumerate(rows[0])}
    errors = []
    for r in rows[1:]:
        t = float(r[col["time"]])
        ref = reference(t)
        errors.append((t, max(abs(float(r[col[c]]) - ref[i]) for i, c in enumerate("xyz"))))
    return errors


def test_a_python_controller_flies_hover_reproducibly(quadhil, tmp_path):
    runs = [fly_external(quadhil, tmp_path, "hover.toml", f"hover-{k}", ["--trials", "2"]) for k in range(2)]
    (summary, out), (again, _) = runs
    # The controller ended the run after 2 of the plan's 5 trials; the plant names it.
    assert summary["controller"] == "external" and len(summary["iterations"]) == 2
    assert summary["client"].startswith("controller.py (quadhil_client "), summary
    # Stated bound: within 0.1 m all along against the 0.2 N side wind (measured: 0.027 m),
    # within 1 cm once the integrator has taken the wind (after 5 s; measured: 1.3 mm).
    errors = trace_errors(out, lambda t: (0.0, 0.0, 1.0))
    assert len(errors) > 100
    assert max(e for _, e in errors) < 0.1
    assert max(e for t, e in errors if t > 5.0) < 0.01
    assert summary["final_max_position_error"] < 0.1
    # The same controller and scenario: the same plant trace, bit for bit.
    assert summary["trace_digest"] and summary["trace_digest"] == again["trace_digest"]


def test_a_python_controller_flies_the_same_hover_over_iceoryx2(quadhil, tmp_path):
    """iceoryx2 from Python (its 0.10.0 wheel), as PROTOCOL.md says to open it: the same
    controller and scenario give the zenoh run's trace, bit for bit."""
    shm, _ = fly_external(quadhil, tmp_path, "hover.toml", "hover-iox", ["--trials", "1"], transport="iceoryx2")
    net, _ = fly_external(quadhil, tmp_path, "hover.toml", "hover-zenoh", ["--trials", "1"])
    assert shm["transport"] == "iceoryx2" and shm["controller"] == "external"
    assert shm["trace_digest"] and shm["trace_digest"] == net["trace_digest"]


def test_a_python_controller_flies_a_slow_circle(quadhil, tmp_path):
    import math

    # The whole plan (`--iterations 2` of the scenario's 3: the plant's plan says 2), the
    # reference the plant's: the plant ends the run.
    summary, out = fly_external(quadhil, tmp_path, "circle.toml", "circle", [], plant_extra=("--iterations", "2"))
    assert len(summary["iterations"]) == 2 and summary["verdict"] == "not-converged", summary
    # Stated bound: 2 cm on a 1 m circle at 0.5 m/s (measured 3.9 mm).
    errors = trace_errors(out, lambda t: (math.cos(0.5 * t), math.sin(0.5 * t), 1.0))
    assert max(e for _, e in errors) < 0.02
    assert summary["final_max_position_error"] < 0.02


@pytest.mark.parametrize("scenario", sorted(p.name for p in (ROOT / "scenarios").glob("*.toml")))
def test_the_python_controller_flies_every_shipped_scenario_from_the_plan_alone(quadhil, tmp_path, scenario):
    """No scenario file on the client's side: the plant's plan and reference are all it flies
    by; the plant's judgement of its first trial is a finite number and the run ends done."""
    summary, _ = fly_external(quadhil, tmp_path, scenario, scenario.removesuffix(".toml"), ["--trials", "1"])
    assert summary["verdict"] not in ("failed", "diverged", "interrupted"), summary
    assert len(summary["iterations"]) == 1 and math.isfinite(summary["final_max_position_error"]), summary


def test_a_python_learning_controller_learns_across_the_plants_trials(quadhil, tmp_path):
    """learning.py flies circle.toml's 3 trials from the plant's plan and learns a feedforward
    between them: the plant's own judgement shows the RMS error falling, the same over both links."""
    runs = {}
    for transport in ["zenoh", "iceoryx2"]:
        port, session, out = free_port(), f"learn-{transport}-{os.getpid()}", tmp_path / f"learn-{transport}"
        plant = start_plant(quadhil, ROOT / "scenarios" / "circle.toml", out, session, port, "--controller", "external", transport=transport)
        link = ["--endpoint", f"tcp/127.0.0.1:{port}"] if transport == "zenoh" else ["--transport", transport]
        ctrl = subprocess.run([sys.executable, str(HERE / "learning.py"), "--session", session, *link], capture_output=True, text=True, timeout=LIMIT)
        plant_out, _ = plant.communicate(timeout=LIMIT)
        assert ctrl.returncode == 0 and plant.returncode == 0, ctrl.stdout + ctrl.stderr + plant_out
        runs[transport] = json.loads((out / "summary.json").read_text())
    summary = runs["zenoh"]
    rms = [max(i["rms"][axis] for axis in "xyz") for i in summary["iterations"]]
    # Measured: 1.05, 0.70, 0.59 mm.
    assert len(rms) == 3 and rms[2] < 0.7 * rms[0] and rms[1] < rms[0], rms
    assert summary["client"].startswith("learning.py"), summary
    assert summary["trace_digest"] == runs["iceoryx2"]["trace_digest"]


def test_telemetry_and_status_while_a_run_is_under_way(quadhil, tmp_path):
    scenario = tmp_path / "hover3.toml"
    scenario.write_text((ROOT / "scenarios" / "hover.toml").read_text().replace("duration = 10.0", "duration = 3.0").replace("iterations = 5", "iterations = 2"))
    # Unwatched and unpaced first: the digest telemetry must not change.
    port = free_port()
    plain = start_plant(quadhil, scenario, tmp_path / "plain", f"plain-{os.getpid()}", port)
    assert plain.wait(timeout=LIMIT) == 0, plain.stdout.read()
    reference = json.loads((tmp_path / "plain" / "summary.json").read_text())["trace_digest"]

    port, session = free_port(), f"watched-{os.getpid()}"
    endpoint = f"tcp/127.0.0.1:{port}"
    run = start_plant(quadhil, scenario, tmp_path / "watched", session, port, "--real-time", "1.0")
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", f'["{endpoint}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    deadline = time.monotonic() + 30
    while True:
        try:
            z = zenoh.open(conf)
            break
        except zenoh.ZError:
            assert time.monotonic() < deadline, "the plant never listened"
            time.sleep(0.1)
    messages = []
    z.declare_subscriber(f"quadhil/{session}/telemetry", lambda s: messages.append(json.loads(bytes(s.payload))))
    png = tmp_path / "watch.png"
    watch_py = subprocess.Popen([sys.executable, str(HERE / "watch.py"), "--session", session, "--endpoint", endpoint, "--png", str(png), "--seconds", "60"],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    watch_rs = subprocess.Popen([str(quadhil), "watch", session, "--connect", endpoint], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    # Mid-run, the status queryable answers with where the run stands.
    mid = None
    while mid is None and time.monotonic() < deadline:
        for reply in z.get(f"quadhil/{session}/status", timeout=2.0):
            if reply.ok is not None:
                s = json.loads(bytes(reply.ok.payload))
                if s["state"] == "running" and s["step"] > 0:
                    mid = s
        time.sleep(0.2)
    assert mid is not None, "no running status within 30 s"
    assert mid["session"] == session and mid["scenario"] == "hover" and len(mid["position"]) == 3
    assert run.wait(timeout=LIMIT) == 0, run.stdout.read()
    watched = json.loads((tmp_path / "watched" / "summary.json").read_text())
    z.close()
    # Telemetry: every 20 ms of simulated time, 2 trials of 3 s (150 per trial, and the ends).
    states = [m["state"] for m in messages]
    assert states.count("running") >= 250, len(messages)
    assert states[-1] == "done" and "learning" in states
    last = messages[-1]
    assert last["trials_done"] == 2 and last["last_trial_max_error"] == pytest.approx(watched["final_max_position_error"], rel=1e-12)
    steps = [(m["trial"], m["step"]) for m in messages if m["state"] == "running"]
    assert steps == sorted(steps)
    # Paced at real time: about 1000 steps per second.
    rates = [m["steps_per_s"] for m in messages if m["state"] == "running" and m["step"] > 100]
    assert 700 < sorted(rates)[len(rates) // 2] < 1300
    # Watching changed nothing: the digest of the unwatched, unpaced run.
    assert watched["trace_digest"] == reference
    assert watched["deadlines"]["bit_identical"] and watched["deadlines"]["steps"] == 2 * 3001
    # quadhil watch and watch.py saw the run to its end.
    rs, _ = watch_rs.communicate(timeout=LIMIT)
    assert watch_rs.returncode == 0 and "the run is done (2 trials)" in rs, rs
    py, _ = watch_py.communicate(timeout=LIMIT)
    assert watch_py.returncode == 0 and "done: 2 trials" in py, py
    assert png.is_file() and png.stat().st_size > 10_000


def test_an_old_version_client_hears_why_within_a_second(quadhil, tmp_path):
    """A controller of protocol version 3 is answered at once, in version 3, with both numbers;
    the plant exits 5 (refused) and summary.json says why."""
    from quadhil_client import Iceoryx2Link
    from quadhil_client import protocol as qp

    session, out = f"oldv-{os.getpid()}", tmp_path / "oldv"
    plant = start_plant(quadhil, ROOT / "scenarios" / "hover.toml", out, session, 0, "--controller", "external", transport="iceoryx2")
    link = Iceoryx2Link(session)
    try:
        link.wait_for_plant(60)
        old = bytearray(qp.hello(77))
        old[2] = 3
        link.send(bytes(old))
        answer = link.receive(1.0)
    finally:
        link.close()
    plant_out, _ = plant.communicate(timeout=LIMIT)
    assert answer is not None, "no answer within a second\n" + plant_out
    assert answer[2] == 3 and answer[3] == qp.ERROR and answer[32] == 5, answer[:36]
    reason = answer[35:].decode()
    assert "version 3" in reason and "this plant 4" in reason, reason
    assert plant.returncode == 5, plant_out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["verdict"] == "failed" and "version 3" in summary["error"], summary
