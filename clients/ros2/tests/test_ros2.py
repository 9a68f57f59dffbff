"""A ROS 2 controller flies the plant (issue 26): ros2-plant (ros2-client on RustDDS inside)
and clients/ros2/controller.py (rclpy on Fast DDS, from PyPI) in deterministic lockstep on
simulated time. Two flights of the same scenario give the same trace digest; the example
controller holds hover and follows the paper's helix; what the plant cannot fly is refused."""

import csv
import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
PLANT = ROOT / "target" / "release" / "ros2-plant"
QUADHIL = ROOT / "target" / "release" / "quadhil"
CONTROLLER = ROOT / "clients" / "ros2" / "controller.py"
# A domain of its own per flight: concurrent runs on one machine never hear each other.
DOMAINS = iter(range(40 + os.getpid() % 50, 233))


def one_trial(tmp_path, name, append="", **replace):
    text = (ROOT / "scenarios" / f"{name}.toml").read_text() + append
    lines = []
    for line in text.splitlines():
        key = line.split("=")[0].strip()
        lines.append(f"{key} = {replace[key]}" if key in replace else line)
    path = tmp_path / f"{name}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def fly(scenario, tmp_path, tag, plant_args=(), controller_args=()):
    """ros2-plant flies `scenario` with controller.py; the digest, the trace rows, the plant's
    judgement of the true error and its log."""
    assert PLANT.is_file(), "cargo build --release -p quadhil-ros2 first"
    domain = str(next(DOMAINS))
    env = {**os.environ, "ROS_DOMAIN_ID": domain}
    trace, digest = tmp_path / f"{tag}.csv", tmp_path / f"{tag}.digest"
    plant = subprocess.Popen([str(PLANT), "--scenario", str(scenario), "--trace", str(trace), "--digest-file", str(digest), *plant_args],
                             env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        controller = subprocess.run([sys.executable, str(CONTROLLER), "--timeout", "60", *controller_args], env=env, capture_output=True, text=True, timeout=900)
        out, err = plant.communicate(timeout=120)
    finally:
        if plant.poll() is None:
            plant.kill()
    assert controller.returncode == 0, controller.stdout + controller.stderr
    assert plant.returncode == 0, out + err
    assert "0 dropped" in err and "0 malformed" in err, err
    with open(trace) as f:
        rows = list(csv.DictReader(f))
    return digest.read_text().strip(), rows, judged_max(err), err


def judged_max(err):
    judged = [line for line in err.splitlines() if "true position error max" in line]
    assert judged, err
    return float(judged[0].split("max ")[1].split(" m")[0])


def test_two_flights_of_hover_give_the_same_digest_and_hold_the_point(tmp_path):
    scenario = one_trial(tmp_path, "hover", iterations=1)
    first, rows, max_error, _ = fly(scenario, tmp_path, "a")
    second, _, again, _ = fly(scenario, tmp_path, "b")
    # The true error, judged by the plant: the same in both flights, a few cm at most (the wind's
    # first push, before the integral has learned it).
    assert max_error == again and max_error < 0.05, max_error
    assert first == second and len(first) == 64
    assert float(rows[-1]["time"]) == 10.0, "the whole flight, to the final sample"
    # Against the 0.2 N side wind the integral holds the point within a millimetre.
    last = rows[-1]
    error = max(abs(float(last["x"])), abs(float(last["y"])), abs(float(last["z"]) - 1.0))
    assert error < 1e-3, error


def test_the_paper_helix_is_followed(tmp_path):
    scenario = one_trial(tmp_path, "paper-helix", iterations=1)
    _, rows, max_error, _ = fly(scenario, tmp_path, "helix")
    assert float(rows[-1]["time"]) == 45.0, "the whole 45 s flown (the scenario keeps every 10th sample)"
    # The helix climbs and circles (the flight went somewhere), and the PID loop, reading only
    # the odometry and the reference topics, stays within 10 cm of it all along (the plant
    # judges the true error against its reference).
    xs = [float(r["x"]) for r in rows]
    zs = [float(r["z"]) for r in rows]
    assert max(xs) - min(xs) > 1.0 and zs[-1] - zs[0] > 1.0
    assert max_error < 0.1, max_error


def test_a_scenario_of_several_trials_is_refused(tmp_path):
    scenario = one_trial(tmp_path, "hover", iterations=5)
    run = subprocess.run([str(PLANT), "--scenario", str(scenario)], capture_output=True, text=True, timeout=60,
                         env={**os.environ, "ROS_DOMAIN_ID": str(next(DOMAINS))})
    assert run.returncode == 2, run.stderr
    assert "learning.iterations = 5" in run.stderr and "one trial" in run.stderr


def test_the_controller_in_docs_ros2_md_flies_the_plant(tmp_path):
    """The few lines of docs/ROS2.md, as they are written there, hold the altitude in lockstep."""
    text = (ROOT / "docs" / "ROS2.md").read_text()
    snippet = text.split("## A controller in a few lines")[1].split("```python")[1].split("```")[0]
    (tmp_path / "snippet.py").write_text(snippet)
    scenario = one_trial(tmp_path, "hover", iterations=1, duration=2.0)
    env = {**os.environ, "ROS_DOMAIN_ID": str(next(DOMAINS))}
    trace = tmp_path / "snippet.csv"
    controller = subprocess.Popen([sys.executable, str(tmp_path / "snippet.py")], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        plant = subprocess.run([str(PLANT), "--scenario", str(scenario), "--trace", str(trace)], env=env, capture_output=True, text=True, timeout=300)
    finally:
        controller.kill()
        controller.wait()
    assert plant.returncode == 0, plant.stderr
    with open(trace) as f:
        rows = list(csv.DictReader(f))
    assert float(rows[-1]["time"]) == 2.0
    assert all(abs(float(r["z"]) - 1.0) < 0.05 for r in rows), "the snippet holds the altitude"


def test_a_signal_ends_the_wait_for_a_controller_as_interrupted(tmp_path):
    """SIGTERM while the plant waits for its first command: it stops at once (exit 143), says
    why, and leaves a well-formed trace (its header: no step was completed, none half written)."""
    import signal
    import time
    scenario = one_trial(tmp_path, "hover", iterations=1)
    trace = tmp_path / "waiting.csv"
    plant = subprocess.Popen([str(PLANT), "--scenario", str(scenario), "--trace", str(trace)],
                             env={**os.environ, "ROS_DOMAIN_ID": str(next(DOMAINS))}, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(2.0)
    assert plant.poll() is None, "it waits for a controller (60 s by default)"
    plant.send_signal(signal.SIGTERM)
    _, err = plant.communicate(timeout=10)
    assert plant.returncode == 143, err
    assert "stopped: interrupted" in err, err
    with open(trace) as f:
        reader = csv.DictReader(f)
        rows = list(reader)
    assert reader.fieldnames[:3] == ["trial", "step", "time"] and rows == []


def test_quadhil_run_with_a_ros2_controller_writes_a_run_directory_with_the_same_digest(tmp_path):
    """`quadhil run FILE --controller ros2`: the plant in quadhil's process, the run directory as
    for any run (summary, iterations, traces, digest chain), and the digest of ros2-plant's flight."""
    scenario = one_trial(tmp_path, "hover", iterations=1, duration=2.0)
    alone, _, max_error, _ = fly(scenario, tmp_path, "alone")
    env = {**os.environ, "ROS_DOMAIN_ID": str(next(DOMAINS))}
    out = tmp_path / "run"
    # Watched as any plant node is: telemetry on a zenoh session of its own.
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{probe.getsockname()[1]}"
    session = f"ros2-{os.getpid()}"
    run = subprocess.Popen([str(QUADHIL), "run", "--quiet", "--no-plots", "--controller", "ros2", str(scenario), "--out", str(out),
                            "--telemetry-listen", endpoint, "--session", session], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    import time
    port, up = int(endpoint.rsplit(":", 1)[1]), time.monotonic()
    while True:  # the telemetry session listens before the plant waits for its controller
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            break
        except OSError:
            assert time.monotonic() - up < 30 and run.poll() is None, "the plant never listened for watchers"
            time.sleep(0.05)
    watch = subprocess.Popen([str(QUADHIL), "watch", session, "--connect", endpoint, "--silence", "120"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        controller = subprocess.run([sys.executable, str(CONTROLLER), "--timeout", "60"], env=env, capture_output=True, text=True, timeout=300)
        _, err = run.communicate(timeout=120)
        watched, _ = watch.communicate(timeout=60)
    finally:
        for p in (run, watch):
            if p.poll() is None:
                p.kill()
    assert controller.returncode == 0 and run.returncode == 0, controller.stdout + controller.stderr + err
    assert watch.returncode == 0 and "the run is done (1 trials)" in watched, watched
    summary = json.loads((out / "summary.json").read_text())
    assert summary["controller"] == "ros2" and "scheme" not in summary, summary
    assert summary["trace_digest"] == alone
    assert summary["iterations"][0]["max_position_error"] == pytest.approx(max_error, rel=1e-3)
    assert len((out / "iterations.csv").read_text().splitlines()) == 2
    with open(out / "traces" / "iteration-000.csv") as f:
        rows = list(csv.DictReader(f))
    assert float(rows[-1]["time"]) == 2.0
    assert len((out / "digest-chain.txt").read_text().splitlines()) == 1


def test_thrust_and_torques_fly_as_the_same_rotor_speeds_would(tmp_path):
    """/thrust_torque_command (geometry_msgs/WrenchStamped): the vehicle's mixer turns it into
    rotor speeds; the flight is the rotor-speed one up to the mixers' last bits, and repeatable."""
    scenario = one_trial(tmp_path, "hover", iterations=1, duration=2.0)
    _, _, by_speeds, _ = fly(scenario, tmp_path, "speeds")
    first, rows, by_wrench, err = fly(scenario, tmp_path, "wrench", controller_args=("--command", "wrench"))
    second, _, _, _ = fly(scenario, tmp_path, "wrench-again", controller_args=("--command", "wrench"))
    assert "2000 commands (2000 thrust-and-torques)" in err, err
    assert first == second
    assert by_wrench == pytest.approx(by_speeds, rel=1e-6)
    assert all(abs(float(r["z"]) - 1.0) < 0.05 for r in rows)


def test_real_time_pacing_keeps_the_lockstep_digest_and_free_run_holds_late_commands(tmp_path):
    """--real-time decides when a step is published, never what it computes: paced in lockstep
    the digest is the unpaced one; free-running, the plant flies the newest command it has when
    one is late, and the trace says which step each applied command was for."""
    # Every sample in the trace (hover has no [output]: the default keeps every 10th).
    scenario = one_trial(tmp_path, "hover", append="\n[output]\ndecimation = 1\n", iterations=1, duration=1.0)
    unpaced, _, _, _ = fly(scenario, tmp_path, "unpaced")
    paced, _, _, err = fly(scenario, tmp_path, "paced", plant_args=("--real-time", "1.0"))
    assert paced == unpaced
    assert "paced x1 lockstep" in err, err
    _, rows, max_error, err = fly(scenario, tmp_path, "free", plant_args=("--real-time", "0.5", "--pacing", "free-run"))
    line = [x for x in err.splitlines() if "paced x0.5 free-run" in x]
    assert line, err
    held = int(line[0].split(", ")[1].split(" flew")[0])
    applied = [int(r["command_step"]) for r in rows if r["command_step"] != "NaN"]
    steps = [int(r["step"]) for r in rows if r["command_step"] != "NaN"]
    # Each applied command is for its step or an earlier one, never a later one; as many steps
    # flew an older command as the plant counted held.
    assert all(a <= s for a, s in zip(applied, steps)), list(zip(applied, steps))[:20]
    assert len(steps) == 1000 and sum(a < s for a, s in zip(applied, steps)) == held
    assert max_error < 0.05, max_error


def test_the_latency_bench_times_round_trips_to_an_rclpy_echo(tmp_path):
    """ros2-latency (scripts/bench-ros2's probe) against clients/ros2/echo.py over DDS: every
    step answered with its own stamp, the quantiles ordered."""
    domain = str(next(DOMAINS))
    env = {**os.environ, "ROS_DOMAIN_ID": domain}
    echo = subprocess.Popen([sys.executable, str(ROOT / "clients" / "ros2" / "echo.py")], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        run = subprocess.run([str(ROOT / "target" / "release" / "ros2-latency"), "--domain-id", domain, "--rounds", "100", "--warmup", "20"],
                             capture_output=True, text=True, timeout=120)
    finally:
        echo.terminate()
        echo.wait(timeout=10)
    assert run.returncode == 0, run.stderr
    report = json.loads(run.stdout)
    assert report["link"] == "ros2-client" and report["rounds"] == 100
    q = report["round_trip_us"]
    assert 0 < q["p50"] <= q["p90"] <= q["p99"] <= q["max"], q
