#!/usr/bin/env python3
"""A quadrotor controller that is not ours: a PID position loop, a PD attitude loop and a hover
mixer, flying the quadhil plant over zenoh or iceoryx2. Written against docs/PROTOCOL.md only
and the quadhil_client package (pip install "./clients/python[iceoryx2]"); it needs nothing of
quadhil but the plant node to talk to, and no scenario file: the plant tells the run.

    quadhil run scenarios/circle.toml --transport zenoh --controller external --session lab1 &
    python3 examples/python/controller.py --session lab1
    quadhil run scenarios/hover.toml --transport iceoryx2 --controller external --session lab2 &
    python3 examples/python/controller.py --transport iceoryx2 --session lab2 --trials 1

The plant's Hello says the step and the trial length, its plan how many trials and its
reference where to fly at every step; the plant judges each trial (its TrialEnd, metrics.csv,
summary.json). --trials N ends the run after N trials if the plan is longer.
"""

import argparse
import math
import sys

from quadhil_client import ProtocolError, Session, __version__
from quadhil_client.protocol import SO_FAR

NAME = f"controller.py (quadhil_client {__version__})"

# The vehicle this controller assumes (Table 1 of the paper, docs/MODEL.md).
MASS, GRAVITY, ARM = 1.0, 9.81, 0.25
THRUST_COEFF, DRAG_COEFF = 2.4525e-4, 4.905e-6
INERTIA = (4e-3, 4e-3, 8e-3)
MAX_ROTOR_SPEED = 200.0


class Reference:
    """The plant's reference, one row per step (quadhil_client.protocol.REFERENCE_ROW)."""

    def __init__(self, rows):
        self.rows = rows

    def at(self, step):
        """Position, velocity, acceleration and yaw at `step`."""
        r = self.rows[min(step, len(self.rows) - 1)]
        return r[0:3], r[3:6], r[6:9], r[12]


class Controller:
    """PID on position (an integral against steady wind), PD on attitude, and the inverse of
    the rotor layout of eq 6 (rotor 1 on +x, 2 on -y, 3 on -x, 4 on +y)."""

    KP, KD, KI = 6.0, 4.5, 3.0
    KP_ATT, KD_ATT = 400.0, 32.0
    KP_YAW, KD_YAW = 100.0, 20.0

    def __init__(self, reference, h, feedforward=None):
        """`feedforward`: an acceleration per step [m/s^2, x y z] added to the reference's (a
        learning controller's, examples/python/learning.py)."""
        self.reference, self.h, self.feedforward = reference, h, feedforward
        self.integral = [0.0, 0.0, 0.0]

    def command(self, step, y):
        x, v = y[0:3], y[3:6]
        phi, theta, psi = y[6:9]
        p, q, r = y[9:12]
        pr, vr, ar, psi_r = self.reference.at(step)
        if self.feedforward is not None:
            ar = [ar[i] + self.feedforward[min(step, len(self.feedforward) - 1)][i] for i in range(3)]
        a = []
        for i in range(3):
            e = pr[i] - x[i]
            self.integral[i] += e * self.h
            a.append(ar[i] + self.KP * e + self.KD * (vr[i] - v[i]) + self.KI * self.integral[i])
        up = GRAVITY + a[2]
        # Desired roll and pitch from the horizontal acceleration, in the yaw frame (eq 5).
        ax = a[0] * math.cos(psi) + a[1] * math.sin(psi)
        ay = -a[0] * math.sin(psi) + a[1] * math.cos(psi)
        theta_d = math.atan2(ax, up)
        phi_d = math.atan2(-ay * math.cos(theta_d), up)
        thrust = MASS * up / max(math.cos(phi) * math.cos(theta), 0.5)
        tau_x = INERTIA[0] * (self.KP_ATT * (phi_d - phi) - self.KD_ATT * p)
        tau_y = INERTIA[1] * (self.KP_ATT * (theta_d - theta) - self.KD_ATT * q)
        tau_z = INERTIA[2] * (self.KP_YAW * (psi_r - psi) - self.KD_YAW * r)
        base = thrust / (4 * THRUST_COEFF)
        roll, pitch, yaw = tau_x / (2 * ARM * THRUST_COEFF), tau_y / (2 * ARM * THRUST_COEFF), tau_z / (4 * DRAG_COEFF)
        squares = (base - pitch + yaw, base - roll - yaw, base + pitch + yaw, base + roll - yaw)
        return [min(math.sqrt(max(s, 0.0)), MAX_ROTOR_SPEED) for s in squares]


def open_session(args, name=NAME):
    if args.transport == "iceoryx2":
        return Session.iceoryx2(args.session, timeout=args.timeout, name=name)
    return Session.zenoh(args.session, endpoint=args.endpoint, router=args.router, timeout=args.timeout, name=name)


def fly(args):
    with open_session(args) as run:
        plant = run.hello(wait=args.wait)
        plan = plant.plan
        print(f"controller.py: {plant.name} on session {args.session}: {plan.trials} trials of {plant.steps} steps of {plant.step_ns} ns, scenario {plant.digest[:6].hex()}", flush=True)
        reference = Reference(run.reference())
        for n, trial in enumerate(run.trials()):
            if args.trials is not None and n == args.trials:
                break
            controller = Controller(reference, plant.step_s)
            # The plan's start, level and at rest, with the rotors at the plant's hover speed.
            run.start_trial(trial)
            for k in range(plant.steps + 1):
                y = run.state(trial, k)["measured"]
                if k < plant.steps:
                    run.command(trial, k, controller.command(k, y))
            j = run.end_trial(trial)
            print(f"controller.py: trial {trial}: the plant's max position error {max(j['max_abs'][:3]):.4f} m ({SO_FAR[j['so_far']]})", flush=True)
        if not run.finish():
            print("controller.py: warning: the plant did not confirm the end of the run", flush=True)


def link_arguments(description):
    """The options of every example: where the plant is and how long to wait for it."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--session", required=True, help="the plant's --session")
    ap.add_argument("--transport", choices=["zenoh", "iceoryx2"], default="zenoh", help="the plant's --transport")
    ap.add_argument("--endpoint", default="tcp/127.0.0.1:7461", help="the plant's peer endpoint (zenoh)")
    ap.add_argument("--router", help="a zenoh router to connect to instead (client mode)")
    ap.add_argument("--timeout", type=float, default=5.0, help="longest silence of the plant [s]")
    ap.add_argument("--wait", type=float, default=60.0, help="how long to wait for the plant [s]")
    return ap


def run_example(program, fly, args):
    """`fly(args)`, a protocol error as exit 1 with its message."""
    try:
        fly(args)
    except ProtocolError as e:
        print(f"{program}: {e}", file=sys.stderr)
        return 1
    return 0


def main():
    ap = link_arguments(__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, help="end the run after this many trials (default: the plant's plan)")
    return run_example("controller.py", fly, ap.parse_args())


if __name__ == "__main__":
    sys.exit(main())
