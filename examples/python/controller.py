#!/usr/bin/env python3
"""A quadrotor controller that is not ours: a PID position loop, a PD attitude loop and a hover
mixer, flying the quadhil plant over zenoh or iceoryx2. Written against docs/PROTOCOL.md only
and the quadhil_client package (pip install "./clients/python[iceoryx2]"); it needs nothing of
quadhil but the plant node to talk to.

    quadhil run scenarios/hover.toml --transport zenoh --controller external --session lab1 &
    python3 examples/python/controller.py --session lab1 --hover 0 0 1
    quadhil run scenarios/hover.toml --transport iceoryx2 --controller external --session lab2 &
    python3 examples/python/controller.py --transport iceoryx2 --session lab2 --hover 0 0 1

The plant tells the step and the trial length in its Hello; the reference is this controller's
own (--hover X Y Z or --circle CX CY CZ RADIUS RATE): fly the scenario's, and the plant's
judgement (metrics.csv, summary.json) measures it.
"""

import argparse
import math
import sys

from quadhil_client import ProtocolError, Session

# The vehicle this controller assumes (Table 1 of the paper, docs/MODEL.md).
MASS, GRAVITY, ARM = 1.0, 9.81, 0.25
THRUST_COEFF, DRAG_COEFF = 2.4525e-4, 4.905e-6
INERTIA = (4e-3, 4e-3, 8e-3)
MAX_ROTOR_SPEED = 200.0


class Reference:
    def __init__(self, hover=None, circle=None):
        self.hover, self.circle = hover, circle

    def at(self, t):
        """Position, velocity, acceleration at time t."""
        if self.circle:
            cx, cy, cz, r, w = self.circle
            s, c = math.sin(w * t), math.cos(w * t)
            return (cx + r * c, cy + r * s, cz), (-r * w * s, r * w * c, 0.0), (-r * w * w * c, -r * w * w * s, 0.0)
        return tuple(self.hover), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)


class Controller:
    """PID on position (an integral against steady wind), PD on attitude, and the inverse of
    the rotor layout of eq 6 (rotor 1 on +x, 2 on -y, 3 on -x, 4 on +y)."""

    KP, KD, KI = 6.0, 4.5, 3.0
    KP_ATT, KD_ATT = 400.0, 32.0
    KP_YAW, KD_YAW = 100.0, 20.0

    def __init__(self, reference, h):
        self.reference, self.h = reference, h
        self.integral = [0.0, 0.0, 0.0]

    def command(self, t, y):
        x, v = y[0:3], y[3:6]
        phi, theta, psi = y[6:9]
        p, q, r = y[9:12]
        pr, vr, ar = self.reference.at(t)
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
        tau_z = INERTIA[2] * (self.KP_YAW * (0.0 - psi) - self.KD_YAW * r)
        base = thrust / (4 * THRUST_COEFF)
        roll, pitch, yaw = tau_x / (2 * ARM * THRUST_COEFF), tau_y / (2 * ARM * THRUST_COEFF), tau_z / (4 * DRAG_COEFF)
        squares = (base - pitch + yaw, base - roll - yaw, base + pitch + yaw, base + roll - yaw)
        return [min(math.sqrt(max(s, 0.0)), MAX_ROTOR_SPEED) for s in squares]


def start_state(reference):
    p, v, _ = reference.at(0.0)
    hover = math.sqrt(MASS * GRAVITY / (4 * THRUST_COEFF))
    return list(p) + list(v) + [0.0] * 6 + [hover] * 4


def open_session(args):
    if args.transport == "iceoryx2":
        return Session.iceoryx2(args.session, timeout=args.timeout)
    return Session.zenoh(args.session, endpoint=args.endpoint, router=args.router, timeout=args.timeout)


def fly(args):
    reference = Reference(hover=args.hover, circle=args.circle)
    with open_session(args) as run:
        # The plant's Hello says the step and the trial length.
        plant = run.hello(wait=args.wait)
        print(f"controller.py: plant on session {args.session}: {plant.steps} steps of {plant.step_ns} ns, scenario {plant.digest[:6].hex()}", flush=True)
        for trial in range(args.trials):
            controller = Controller(reference, plant.step_s)
            run.start_trial(trial, start_state(reference))
            worst = 0.0
            for k in range(plant.steps + 1):
                m = run.state(trial, k)
                t = m["time_ns"] * 1e-9
                y = m["measured"]
                pr = reference.at(t)[0]
                worst = max(worst, max(abs(y[i] - pr[i]) for i in range(3)))
                if k < plant.steps:
                    run.command(trial, k, controller.command(t, y))
            run.end_trial(trial)
            print(f"controller.py: trial {trial}: max measured position error {worst:.4f} m", flush=True)
        if not run.shutdown():
            print("controller.py: warning: the plant did not confirm the end of the run", flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--session", required=True, help="the plant's --session")
    ap.add_argument("--transport", choices=["zenoh", "iceoryx2"], default="zenoh", help="the plant's --transport")
    ap.add_argument("--endpoint", default="tcp/127.0.0.1:7461", help="the plant's peer endpoint (zenoh)")
    ap.add_argument("--router", help="a zenoh router to connect to instead (client mode)")
    ap.add_argument("--hover", type=float, nargs=3, metavar=("X", "Y", "Z"))
    ap.add_argument("--circle", type=float, nargs=5, metavar=("CX", "CY", "CZ", "RADIUS", "RATE"))
    ap.add_argument("--trials", type=int, default=1)
    ap.add_argument("--timeout", type=float, default=5.0, help="longest silence of the plant [s]")
    ap.add_argument("--wait", type=float, default=60.0, help="how long to wait for the plant [s]")
    args = ap.parse_args()
    if not (args.hover or args.circle):
        args.hover = [0.0, 0.0, 1.0]
    try:
        fly(args)
    except ProtocolError as e:
        print(f"controller.py: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
