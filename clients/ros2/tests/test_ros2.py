"""A ROS 2 controller flies the plant (issue 26): ros2-plant (ros2-client on RustDDS inside)
and clients/ros2/controller.py (rclpy on Fast DDS, from PyPI) in deterministic lockstep on
simulated time. Two flights of the same scenario give the same trace digest; the example
controller holds hover and follows the paper's helix; what the plant cannot fly is refused."""

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
PLANT = ROOT / "target" / "release" / "ros2-plant"
CONTROLLER = ROOT / "clients" / "ros2" / "controller.py"
# A domain of its own per flight: concurrent runs on one machine never hear each other.
DOMAINS = iter(range(40 + os.getpid() % 50, 233))


def one_trial(tmp_path, name, **replace):
    text = (ROOT / "scenarios" / f"{name}.toml").read_text()
    lines = []
    for line in text.splitlines():
        key = line.split("=")[0].strip()
        lines.append(f"{key} = {replace[key]}" if key in replace else line)
    path = tmp_path / f"{name}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def fly(scenario, tmp_path, tag):
    assert PLANT.is_file(), "cargo build --release -p quadhil-ros2 first"
    domain = str(next(DOMAINS))
    env = {**os.environ, "ROS_DOMAIN_ID": domain}
    trace, digest = tmp_path / f"{tag}.csv", tmp_path / f"{tag}.digest"
    plant = subprocess.Popen([str(PLANT), "--scenario", str(scenario), "--trace", str(trace), "--digest-file", str(digest)],
                             env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        controller = subprocess.run([sys.executable, str(CONTROLLER), "--timeout", "60"], env=env, capture_output=True, text=True, timeout=900)
        out, err = plant.communicate(timeout=120)
    finally:
        if plant.poll() is None:
            plant.kill()
    assert controller.returncode == 0, controller.stdout + controller.stderr
    assert plant.returncode == 0, out + err
    assert "0 dropped" in err and "0 malformed" in err, err
    with open(trace) as f:
        rows = list(csv.DictReader(f))
    judged = [line for line in err.splitlines() if "true position error max" in line]
    assert judged, err
    max_error = float(judged[0].split("max ")[1].split(" m")[0])
    return digest.read_text().strip(), rows, max_error


def test_two_flights_of_hover_give_the_same_digest_and_hold_the_point(tmp_path):
    scenario = one_trial(tmp_path, "hover", iterations=1)
    first, rows, max_error = fly(scenario, tmp_path, "a")
    second, _, again = fly(scenario, tmp_path, "b")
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
    _, rows, max_error = fly(scenario, tmp_path, "helix")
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
