#!/usr/bin/env python3
"""A learning controller that is not ours: controller.py's PID loop plus a per-step acceleration
feedforward learned from trial to trial (P-type iterative learning control with a lead and a
zero-phase smoothing), flying the plant's whole plan. It learns from its own measured errors of
each trial; the plant's TrialEnd after each trial says how well it flew (the plant's judgement)
and whether another trial follows.

    quadhil run scenarios/circle.toml --transport zenoh --controller external --session lab1 &
    python3 examples/python/learning.py --session lab1

Learning law, per axis and step k, after trial j (e: reference minus measured position):
    u_{j+1}(k) = smooth(u_j(k) + GAIN * e_j(k + LEAD))
"""

import sys

from controller import Controller, Reference, link_arguments, open_session, run_example

from quadhil_client import __version__
from quadhil_client.protocol import SO_FAR

# The error per trial at low frequency corrected about at once (the PID's position gain is 6 1/s^2),
# with a lead of 0.2 s for its lag (tuned on circle.toml: RMS 1.05 mm, 0.70, 0.59 over 3 trials);
# the smoothing keeps the learned input free of steps.
GAIN = 6.0
LEAD_S = 0.2
SMOOTH_S = 0.1


def smooth(u, half):
    """A centred moving average of half-width `half` steps (zero phase), per axis."""
    n = len(u)
    out = []
    sums = [[0.0, 0.0, 0.0]]
    for row in u:
        sums.append([sums[-1][i] + row[i] for i in range(3)])
    for k in range(n):
        lo, hi = max(0, k - half), min(n, k + half + 1)
        out.append([(sums[hi][i] - sums[lo][i]) / (hi - lo) for i in range(3)])
    return out


def learn(u, errors, lead, half):
    n = len(u)
    raw = [[u[k][i] + GAIN * errors[min(k + lead, len(errors) - 1)][i] for i in range(3)] for k in range(n)]
    return smooth(raw, half)


def fly(args):
    with open_session(args, name=f"learning.py (quadhil_client {__version__})") as run:
        plant = run.hello(wait=args.wait)
        reference = Reference(run.reference())
        h = plant.step_s
        lead, half = round(LEAD_S / h), round(SMOOTH_S / h)
        u = [[0.0, 0.0, 0.0] for _ in range(plant.steps)]
        judged = []
        for trial in run.trials():
            controller = Controller(reference, h, feedforward=u)
            run.start_trial(trial)
            errors = []
            for k in range(plant.steps + 1):
                y = run.state(trial, k)["measured"]
                p = reference.at(k)[0]
                errors.append([p[i] - y[i] for i in range(3)])
                if k < plant.steps:
                    run.command(trial, k, controller.command(k, y))
            j = run.end_trial(trial)
            judged.append(max(j["max_abs"][:3]))
            print(f"learning.py: trial {trial}: the plant's max position error {judged[-1]:.3e} m, RMS {max(j['rms'][:3]):.3e} m ({SO_FAR[j['so_far']]})", flush=True)
            if j["another"]:
                u = learn(u, errors, lead, half)
        if not run.finish():
            print("learning.py: warning: the plant did not confirm the end of the run", flush=True)
        print(f"learning.py: {len(judged)} trials, the plant's max position error from {judged[0]:.3e} to {judged[-1]:.3e} m", flush=True)


def main():
    return run_example("learning.py", fly, link_arguments(__doc__.splitlines()[0]).parse_args())


if __name__ == "__main__":
    sys.exit(main())
